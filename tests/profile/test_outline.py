"""Sub-pixel edge location along normals on an exactly anti-aliased, blurred disc."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.profile.fit import fit_circle
from asbuilt.profile.outline import linear_gray, luminance, normal_profiles, refine_ring, trace_regions


@pytest.mark.parametrize("blur", [0.5, 1.2])
def test_disc_edge_subpixel(blur: float, rng: np.random.Generator) -> None:
    import cv2

    h, w, k = 200, 240, 8
    cx, cy, r = 117.37, 96.81, 41.6
    yy, xx = np.mgrid[0:h * k, 0:w * k]
    inside = ((xx + 0.5) / k - 0.5 - cx) ** 2 + ((yy + 0.5) / k - 0.5 - cy) ** 2 < r * r
    lin = cv2.resize(np.where(inside, 0.15, 0.8).astype(np.float64), (w, h), interpolation=cv2.INTER_AREA)
    lin = cv2.GaussianBlur(lin, (0, 0), blur) + rng.normal(0, 0.005, (h, w))
    image = np.clip(np.rint(255 * np.clip(lin, 0, 1) ** (1 / 2.2)), 0, 255).astype(np.uint8)
    mask = np.zeros((h, w), np.uint8)
    cv2.circle(mask, (int(cx), int(cy)), int(r) - 1, 1, -1)  # a mask a pixel or two off
    (outer, _holes), = trace_regions(mask.astype(bool))
    pts, normals, ok = refine_ring(linear_gray(image), outer, inside_mask=mask.astype(bool), search_px=4)
    assert ok.mean() > 0.95
    f = fit_circle(pts[ok])
    # known biases of a curved edge: the blurred disc's half level lies sigma^2 / (2 r) inside, the two side
    # profiles (1 px along the tangent) see the edge 1 / (2 r) inside; plus 0.03 px for noise and sampling
    bound = 0.03 + blur**2 / (2 * r) + 1.0 / (2 * r)
    assert abs(f.radius_mm - r) < bound and np.allclose(f.center_mm, [cx, cy], atol=0.03)
    # normals point outwards
    assert np.mean(np.sum((pts - [cx, cy]) * normals, axis=1)) > 0


@pytest.mark.parametrize("shadow_px", [4.0, 6.0])
def test_cast_shadow_is_not_the_part(shadow_px: float, rng: np.random.Generator) -> None:
    """A grey part with its shadow on white paper (the paper's colour, 0.35x as bright) along one side:
    the mask includes the shadow, as a colour segmentation would; the edge must be the part's."""
    import cv2

    from asbuilt.profile.outline import linear_channels, refine_outline

    h, w, k = 160, 200, 8
    x0, x1, y0, y1 = 50.3, 150.6, 40.2, 120.7
    yy, xx = np.mgrid[0:h * k, 0:w * k]
    gx, gy = (xx + 0.5) / k - 0.5, (yy + 0.5) / k - 0.5
    part = (gx > x0) & (gx < x1) & (gy > y0) & (gy < y1)
    shadow = ~part & (gx > x0 + shadow_px) & (gx < x1 + shadow_px) & (gy > y0) & (gy < y1 + shadow_px)
    paper, metal = np.array([0.84, 0.88, 0.88]), np.array([0.40, 0.37, 0.36])  # linear BGR
    lin = np.where(part[..., None], metal, np.where(shadow[..., None], 0.35 * paper, paper))
    lin = cv2.resize(lin, (w, h), interpolation=cv2.INTER_AREA)
    lin = cv2.GaussianBlur(lin, (0, 0), 0.6) + rng.normal(0, 0.004, (h, w, 3))
    image = np.clip(np.rint(255 * np.clip(lin, 0, 1) ** (1 / 2.2)), 0, 255).astype(np.uint8)
    mask = np.zeros((h, w), bool)
    mask[round(y0) + 1:round(y1 + shadow_px), round(x0) + 1:round(x1 + shadow_px)] = True
    (outer, _), = trace_regions(mask)
    gray = linear_gray(image)
    assert linear_channels(image).shape == (h, w, 3)
    pts, _, ok, _ = refine_outline(linear_channels(image), outer, inside_mask=mask, search_px=8)
    p = pts[ok]
    right = p[(np.abs(p[:, 0] - x1) < 6) & (p[:, 1] > y0 + 6) & (p[:, 1] < y1 - 6)]
    bottom = p[(np.abs(p[:, 1] - y1) < 6) & (p[:, 0] > x0 + 6) & (p[:, 0] < x1 - 6)]
    left = p[(np.abs(p[:, 0] - x0) < 3) & (p[:, 1] > y0 + 6) & (p[:, 1] < y1 - 6)]
    assert len(right) > 40 and len(bottom) > 50 and len(left) > 40
    # half a pixel of the edge's own noise and sampling; the shadow would put it shadow_px further out
    assert abs(np.median(right[:, 0]) - x1) < 0.2 and abs(np.median(bottom[:, 1]) - y1) < 0.2
    assert abs(np.median(left[:, 0]) - x0) < 0.1  # the unshadowed edge stays where it was
    # the single-step rule (the half level between the window's ends) is fooled: this test can fail
    old, _, ok_old = refine_ring(gray, outer, inside_mask=mask, search_px=4)
    q = old[ok_old]
    q_right = q[(np.abs(q[:, 0] - x1 - shadow_px / 2) < 6) & (q[:, 1] > y0 + 6) & (q[:, 1] < y1 - 6)]
    assert np.median(q_right[:, 0]) - x1 > 0.5 * shadow_px


def test_hole_without_a_closed_edge_is_dropped(rng: np.random.Generator) -> None:
    """Two holes in the mask of a grey plate on white: a real round hole, and a disc of the mask over a
    patch where only half the disc (a bright half-disc: a reflection) differs from the metal. The first
    is a hole; the second's edge is missing over half its boundary, so it is not."""
    import cv2

    from asbuilt.profile.outline import linear_channels, longest_gap, subpixel_rings

    h, w = 200, 300
    paper, metal = np.array([0.84, 0.88, 0.88]), np.array([0.40, 0.37, 0.36])
    yy, xx = np.mgrid[0:h, 0:w]
    part = (xx > 30) & (xx < 270) & (yy > 30) & (yy < 170)
    real = (xx - 90.3) ** 2 + (yy - 100.2) ** 2 < 22.0**2
    patch = ((xx - 200.0) ** 2 + (yy - 100.0) ** 2 < 22.0**2) & (yy < 100.0)
    lin = np.where((part & ~real & ~patch)[..., None], metal, paper).astype(np.float64)
    lin = cv2.GaussianBlur(lin, (0, 0), 0.8) + rng.normal(0, 0.004, (h, w, 3))
    image = np.clip(np.rint(255 * np.clip(lin, 0, 1) ** (1 / 2.2)), 0, 255).astype(np.uint8)
    mask = part & ~real & ~((xx - 200.0) ** 2 + (yy - 100.0) ** 2 < 22.0**2)
    (outer, holes), = trace_regions(mask)
    assert len(holes) == 2
    _, kept = subpixel_rings(linear_channels(image), mask, outer, holes)
    assert len(kept) == 1 and abs(kept[0].points_px[:, 0].mean() - 90.3) < 1.0
    assert longest_gap(np.array([True, False, False, True, True, False])) == pytest.approx(2 / 6)
    assert longest_gap(np.array([False, True, True, False])) == pytest.approx(2 / 4)  # wraps around



def test_points_placed_by_colour_beyond_their_neighbours_are_left_out(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the edge is placed by colour alone (a shadow as bright as the part), a run of 1-3 points 1-2 px
    beyond the others (the colour's crossing of its half level jumping to another one, on fresh benchmark
    photo 6060/17: 11 such points set a side, width +0.87 %; +0.22 % without them) is left out. The same
    run placed by a luminance step, or lying inside its neighbours (the part's edge where they took a
    shadow's), is kept."""
    import asbuilt.profile.outline as outline

    mask = np.zeros((120, 160), bool)
    mask[20:100, 30:130] = True
    (contour, _), = trace_regions(mask)
    n = len(outline._oriented_ring(contour, 1.0, 1.5, mask)[0])
    shift = np.full(n, -1.0)
    shift[[40, 41, 42]] += 1.8  # out, placed by colour: left out
    shift[[100, 101]] -= 1.8  # in, placed by colour: kept
    shift[[160, 161, 162]] += 1.8  # out, a luminance step: kept
    by_colour = np.zeros(n, bool)
    by_colour[:150] = True
    monkeypatch.setattr(outline, "_part_edges", lambda *args, **kwargs: (shift.copy(), by_colour.copy()))
    monkeypatch.setattr(outline, "_consistent", lambda s, ok, **kwargs: ok.copy())  # the short-range test aside
    _, _, ok, _ = outline.refine_outline(np.zeros((120, 160), np.float32), contour, inside_mask=mask)
    assert not ok[[40, 41, 42]].any()
    assert ok[[100, 101, 160, 161, 162]].all() and ok.sum() == n - 3



def _part_with_sliver(rng: np.random.Generator, *, sliver_px: float, jpeg: bool = False
                      ) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float, float]]:
    """A grey part on a brown table with a shadow sliver (the table's colour, 0.4x as bright) ``sliver_px``
    wide beyond its right edge (the shadow of a hidden wall), blurred 1.2 px, with noise in each channel
    (PNG-like; ``jpeg``: stored as a 4:2:0 JPEG). Returns ``(image, mask, (x0, x1, y0, y1))``."""
    import cv2

    h, w, k = 160, 200, 8
    x0, x1, y0, y1 = 50.3, 150.6, 40.2, 120.7
    yy, xx = np.mgrid[0:h * k, 0:w * k]
    gx, gy = (xx + 0.5) / k - 0.5, (yy + 0.5) / k - 0.5
    part = (gx > x0) & (gx < x1) & (gy > y0) & (gy < y1)
    sliver = ~part & (gx < x1 + sliver_px) & (gx > x0) & (gy > y0) & (gy < y1)
    table, metal = np.array([0.18, 0.27, 0.35]), np.array([0.39, 0.38, 0.37])  # linear BGR
    lin = np.where(part[..., None], metal, np.where(sliver[..., None], 0.4 * table, table))
    lin = cv2.resize(lin, (w, h), interpolation=cv2.INTER_AREA)
    lin = cv2.GaussianBlur(lin, (0, 0), 1.2) + rng.normal(0, 0.004, (h, w, 3))
    image = np.clip(np.rint(255 * np.clip(lin, 0, 1) ** (1 / 2.2)), 0, 255).astype(np.uint8)
    if jpeg:
        image = cv2.imdecode(cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])[1], cv2.IMREAD_COLOR)
    mask = np.zeros((h, w), bool)
    mask[round(y0) + 1:round(y1), round(x0) + 1:round(x1)] = True
    return image, mask, (x0, x1, y0, y1)


def test_a_shadow_sliver_beside_an_edge_does_not_move_it_in_a_full_colour_photo(rng: np.random.Generator) -> None:
    """A shadow sliver under a pixel wide beyond an edge, once blurred, is no step of its own: it darkens the
    luminance just outside and moves its half level inwards. Located on the channel blind to the table's
    colour, the edge stays where it is (benchmark photo 3030/6: height -0.19 -> -0.03 %)."""
    image, mask, box = _part_with_sliver(rng, sliver_px=0.8)
    luminance_right, luminance_left = _right_and_left_edges(image, mask, box, full_colour=False)
    blind_right, blind_left = _right_and_left_edges(image, mask, box, full_colour=True)
    assert luminance_right < -0.25  # the defect: read inwards by the sliver
    assert abs(blind_right) < 0.1
    assert abs(blind_left - luminance_left) < 0.05  # no sliver: both channels agree


def _right_and_left_edges(image: np.ndarray, mask: np.ndarray, box: tuple[float, float, float, float], *,
                          full_colour: bool) -> tuple[float, float]:
    """Median outward error (px) of the right and the left edge located by :func:`refine_outline`."""
    from asbuilt.profile.outline import colour_at_full_resolution, linear_channels, refine_outline

    assert colour_at_full_resolution(image)
    x0, x1, y0, y1 = box
    (outer, _), = trace_regions(mask)
    pts, _, ok, _ = refine_outline(linear_channels(image), outer, inside_mask=mask, search_px=6,
                                   full_colour=full_colour)
    p = pts[ok]
    right = p[(np.abs(p[:, 0] - x1) < 4) & (p[:, 1] > y0 + 6) & (p[:, 1] < y1 - 6), 0]
    left = p[(np.abs(p[:, 0] - x0) < 4) & (p[:, 1] > y0 + 6) & (p[:, 1] < y1 - 6), 0]
    assert len(right) > 50 and len(left) > 50
    return float(np.median(right)) - x1, x0 - float(np.median(left))


def test_colour_at_full_resolution_tells_a_png_from_a_half_resolution_jpeg(rng: np.random.Generator) -> None:
    from asbuilt.profile.outline import colour_at_full_resolution

    png, _, _ = _part_with_sliver(rng, sliver_px=0.8)
    jpeg, _, _ = _part_with_sliver(rng, sliver_px=0.8, jpeg=True)
    assert colour_at_full_resolution(png)
    assert not colour_at_full_resolution(jpeg)
    assert not colour_at_full_resolution(np.repeat(png[..., 1:2], 3, axis=2))  # grey: no colour at all
    assert not colour_at_full_resolution(png[..., 1])


def test_normal_profiles_of_no_points_are_empty() -> None:
    """No points give an empty (0, S[, C]) array of profiles, not an OpenCV error (it refuses an empty map)."""
    offsets = np.arange(-2.0, 2.25, 0.25)
    none = np.zeros((0, 2))
    assert normal_profiles(np.zeros((20, 30, 3), np.float32), none, none, offsets).shape == (0, 17, 3)
    assert normal_profiles(np.zeros((20, 30), np.float32), none, none, offsets).shape == (0, 17)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_luminance_weighs_linear_bgr_by_rec709(dtype: type, rng: np.random.Generator) -> None:
    """The luminance of a linear BGR image is 0.0722 B + 0.7152 G + 0.2126 R, in the image's float type; a grey
    (H, W) image is its own luminance."""
    image = rng.random((7, 5, 3)).astype(dtype)
    lum = luminance(image)
    assert lum.shape == (7, 5) and lum.dtype == dtype
    expected = 0.0722 * image[..., 0] + 0.7152 * image[..., 1] + 0.2126 * image[..., 2]
    np.testing.assert_allclose(lum, expected, rtol=1e-6, atol=1e-7)
    grey = image[..., 1]
    assert luminance(grey) is grey
