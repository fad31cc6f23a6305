"""The crease of a part's top face beside a narrow wall in view, fitted through the blur."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import ndtr

from asbuilt.profile.edge_model import edge_beside_shadow_band, edge_inside_dark_band, fit_crease


def _photo(crease_px: float, wall_px: float, sigma_px: float, rng: np.random.Generator) -> np.ndarray:
    """(80, 120, 3) linear BGR: top face (x < crease), wall band, table; a vertical edge blurred by sigma."""
    x = np.arange(120, dtype=np.float64)[None, :, None]
    top = np.array([0.30, 0.31, 0.33])
    wall = np.array([0.12, 0.12, 0.13])  # a dark wall ...
    table = np.array([0.06, 0.12, 0.17])  # ... beside a shadowed brown table of the same luminance
    u0 = ndtr((x - crease_px) / sigma_px)
    u1 = ndtr((x - crease_px - wall_px) / sigma_px)
    image = top * (1 - u0) + wall * (u0 - u1) + table * u1
    image = np.broadcast_to(image, (80, 120, 3)) + rng.normal(0, 0.003, (80, 120, 3))
    return image.astype(np.float32)


@pytest.mark.parametrize("wall_px", [1.0, 2.5, 3.5])
@pytest.mark.parametrize("start", ["crease", "foot"])
def test_crease_is_found_from_either_step(wall_px: float, start: str, rng: np.random.Generator) -> None:
    """Whether the step found was the crease or the wall's foot, the fit returns the crease (to 0.05 px, and
    to 0.15 px for a 1 px wall, where the wall's level, a shadow band's, the blur and the crease trade
    off against each other); read at the wrong height the side would be off by the wall's width. The
    foot differs from the wall only in colour, so a luminance step alone would not see it."""
    crease = 60.3
    image = _photo(crease, wall_px, 1.0, rng)
    y = np.arange(20.0, 60.0)
    x0 = crease + (0.4 if start == "crease" else wall_px - 0.3)
    points = np.column_stack([np.full(len(y), x0), y])
    normals = np.tile([1.0, 0.0], (len(y), 1))
    found, ok, sigma = fit_crease(image, points, normals, np.full(len(y), wall_px))
    assert ok.all()
    assert abs(float(np.median(found[:, 0])) - crease) < (0.15 if wall_px < 2 else 0.05)
    assert np.abs(found[:, 1] - y).max() < 1e-9
    assert 0.75 <= sigma <= 1.25


def _layered(levels: list[list[float]], edges_px: list[float], sigma_px: float, rng: np.random.Generator
             ) -> np.ndarray:
    """(80, 120, 3) float32 linear BGR: ``levels`` (K, 3) in turn along x, changing at the K - 1 vertical
    ``edges_px``, each blurred by ``sigma_px``, plus noise of 0.003."""
    x = np.arange(120, dtype=np.float64)[None, :, None]
    steps = [np.ones_like(x), *(ndtr((x - at) / sigma_px) for at in edges_px), np.zeros_like(x)]
    image = sum(np.array(level) * (steps[k] - steps[k + 1]) for k, level in enumerate(levels))
    return (np.broadcast_to(image, (80, 120, 3))
            + rng.normal(0, 0.003, (80, 120, 3))).astype(np.float32)


@pytest.mark.parametrize("shadow_px", [6.0, 7.0])
@pytest.mark.parametrize("start", ["crease", "foot"])
def test_crease_is_found_beside_a_wide_shadow(shadow_px: float, start: str, rng: np.random.Generator) -> None:
    """A bright top face, a 2.5 px dark wall, the part's shadow on the table 6-7 px wide, then the lit table
    (a light low beside the part, as on held-out benchmark photo 18, whose side came out 3 px off at both
    steps while shadows were tried only up to 4 px wide): the fit returns the crease from either step."""
    crease, wall_px = 40.3, 2.5
    image = _layered([[0.40, 0.42, 0.43], [0.14, 0.15, 0.15], [0.21, 0.22, 0.22], [0.74, 0.77, 0.78]],
                     [crease, crease + wall_px, crease + wall_px + shadow_px], 1.0, rng)  # top, wall, shadow, table
    y = np.arange(20.0, 60.0)
    x0 = crease + (0.0 if start == "crease" else wall_px + 1.0)
    points = np.column_stack([np.full(len(y), x0), y])
    found, ok, _ = fit_crease(image, points, np.tile([1.0, 0.0], (len(y), 1)), np.full(len(y), wall_px))
    assert ok.mean() > 0.9
    assert abs(float(np.median(found[ok, 0])) - crease) < 0.1


@pytest.mark.parametrize("shadow_px", [10.0, 13.0])
def test_crease_is_found_beside_a_shadow_wider_than_first_tried(shadow_px: float, rng: np.random.Generator) -> None:
    """A 1.4 px wall as dark as the shadow beyond it, 10-13 px wide (a side light at 35-55 degrees and a 3.5 mm
    part: benchmark photo 5050/11, whose side was read at the foot, 1.7 px in, height -0.50 %). With
    shadows tried up to 8 px wide, the 10 px one ran the crease to its range's end (refused), and the 13 px
    one, whose outer edge lies just past the first profile, put it 0.6 px out; fitted again with shadows
    every half pixel to 16 px, the crease is found from the step at the crease, to 0.15 px."""
    crease, wall_px = 40.3, 1.4
    image = _layered([[0.35, 0.36, 0.37], [0.16, 0.16, 0.17], [0.17, 0.17, 0.17], [0.64, 0.67, 0.68]],
                     [crease, crease + wall_px, crease + wall_px + shadow_px], 0.95, rng)  # top, wall, shadow, table
    y = np.arange(20.0, 60.0)
    points = np.column_stack([np.full(len(y), crease + 0.3), y])
    found, ok, _ = fit_crease(image, points, np.tile([1.0, 0.0], (len(y), 1)), np.full(len(y), wall_px))
    assert ok.mean() > 0.9
    assert abs(float(np.median(found[ok, 0])) - crease) < 0.15


def test_no_points() -> None:
    found, ok, _ = fit_crease(np.zeros((10, 10, 3), np.float32), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
    assert found.shape == (0, 2) and ok.shape == (0,)


def _mapping_from_far_above() -> object:
    """Pixels = mm on the table, camera 100 m above: every wall hidden."""
    from asbuilt.calibrate.plane import PlaneMapping

    return PlaneMapping(np.eye(3), 0.0, np.array([60.0, 40.0, 1e5]), True, None, "board", 1.0, 0.0, True)


@pytest.mark.parametrize(("shadow_level", "moved"), [(0.25, True), (0.78, False)])
def test_a_step_found_on_a_shadows_outer_edge_moves_onto_the_part(shadow_level: float, moved: bool,
                                                                    rng: np.random.Generator) -> None:
    """Where the wall is hidden nothing of the part lies beyond its edge: a step 3 px inside the one found,
    with a band darker than the table between them (the part's shadow), is the part's edge. A band as
    bright as the table (a light rim, not a shadow) moves nothing."""
    from asbuilt.profile.rectify import outline_to_mm

    x = np.arange(120, dtype=np.float64)[None, :]
    edge, outer = 60.3, 63.3
    u0, u1 = ndtr((x - edge) / 0.8), ndtr((x - outer) / 0.8)
    grey = 0.45 * (1 - u0) + shadow_level * (u0 - u1) + 0.8 * u1
    image = np.repeat(np.broadcast_to(grey, (80, 120))[..., None], 3, axis=2) + rng.normal(0, 0.003, (80, 120, 3))
    y = np.arange(20.0, 60.0)
    points = np.column_stack([np.full(len(y), outer), y])
    mm, on_top, _ = outline_to_mm(image.astype(np.float32), points, np.tile([1.0, 0.0], (len(y), 1)),
                               _mapping_from_far_above(), 5.0)  # type: ignore[arg-type]
    assert on_top.all()
    assert abs(float(np.median(mm[:, 0])) - (edge if moved else outer)) < 0.1


@pytest.mark.parametrize(("shadow_level", "moved"), [(0.40, True), (0.54, False)])
def test_a_point_placed_by_colour_in_a_grey_shadow_moves_onto_the_part(shadow_level: float, moved: bool,
                                                                       rng: np.random.Generator) -> None:
    """A grey part (0.55) beside its wide grey shadow on grey paper (a side light): a point placed by colour
    alone 5 px out in the shadow (noisy, JPEG-blurred colour did that on a fresh benchmark photo, +1.8 %)
    moves in onto the fall of brightness where the shadow starts. A shadow about as bright as the part
    (a fall under 15 %) moves nothing."""
    from asbuilt.profile.rectify import outline_to_mm

    x = np.arange(120, dtype=np.float64)[None, :]
    edge = 50.3
    u0 = ndtr((x - edge) / 0.9)
    grey = 0.55 * (1 - u0) + shadow_level * u0  # the shadow fills the rest of the window
    image = np.repeat(np.broadcast_to(grey, (80, 120))[..., None], 3, axis=2) + rng.normal(0, 0.003, (80, 120, 3))
    y = np.arange(20.0, 60.0)
    placed = edge + 5.0
    points = np.column_stack([np.full(len(y), placed), y])
    mm, on_top, _ = outline_to_mm(image.astype(np.float32), points, np.tile([1.0, 0.0], (len(y), 1)),
                               _mapping_from_far_above(), 5.0,  # type: ignore[arg-type]
                               by_colour=np.ones(len(y), bool))
    assert on_top.all()
    assert abs(float(np.median(mm[:, 0])) - (edge if moved else placed)) < 0.1


@pytest.mark.parametrize(("part", "moved"), [((0.34, 0.31, 0.30), True), ((0.05, 0.09, 0.12), True),
                                               ((0.31, 0.31, 0.31), False)])
def test_a_shadow_as_dark_as_the_part_is_told_from_it_by_colour(part: tuple[float, float, float], moved: bool,
                                                                rng: np.random.Generator) -> None:
    """A light beside the camera: the part's shadow is a band 2.5 px wide about as dark as the part (no
    brightness step at the part's edge), so the step found is the shadow's outer edge. The shadow keeps
    the table's colour and the part has its own: the point moves in onto the part's edge, to 0.2 px, for
    a grey part on white paper (colours 3° apart) and for a brown table beside a dark blue part. A part
    with the shadow's own colour (grey on grey) gives no cue and moves nothing."""
    from asbuilt.profile.rectify import outline_to_mm

    x = np.arange(120, dtype=np.float64)[None, :, None]
    edge, outer = 60.3, 62.8
    table = np.array([0.78, 0.80, 0.80]) if part[0] > 0.1 else np.array([0.30, 0.45, 0.60])
    shadow = table * (float(np.mean(part)) / float(np.mean(table)))
    u0, u1 = ndtr((x - edge) / 0.8), ndtr((x - outer) / 0.8)
    image = np.array(part) * (1 - u0) + shadow * (u0 - u1) + table * u1
    image = np.broadcast_to(image, (80, 120, 3)) + rng.normal(0, 0.003, (80, 120, 3))
    y = np.arange(20.0, 60.0)
    points = np.column_stack([np.full(len(y), outer + 0.2), y])
    mm, _, _ = outline_to_mm(image.astype(np.float32), points, np.tile([1.0, 0.0], (len(y), 1)),
                          _mapping_from_far_above(), 5.0)  # type: ignore[arg-type]
    assert abs(float(np.median(mm[:, 0])) - (edge if moved else outer + 0.2)) < 0.2


def test_crease_beside_a_wall_and_its_shadow(rng: np.random.Generator) -> None:
    """A 1.2 px wall followed by a 3 px shadow on the table (two lights: one lights the top face, the
    part shades the table beside the wall): the crease is still found, to 0.1 px."""
    x = np.arange(120, dtype=np.float64)[None, :, None]
    crease, wall, shadow = 60.3, 1.2, 3.0
    u0, u1, u2 = (ndtr((x - c) / 1.0) for c in (crease, crease + wall, crease + wall + shadow))
    top, side = np.array([0.28, 0.28, 0.28]), np.array([0.16, 0.16, 0.17])
    table = np.array([0.20, 0.29, 0.36])
    image = top * (1 - u0) + side * (u0 - u1) + 0.45 * table * (u1 - u2) + table * u2
    image = np.broadcast_to(image, (80, 120, 3)) + rng.normal(0, 0.003, (80, 120, 3))
    y = np.arange(20.0, 60.0)
    points = np.column_stack([np.full(len(y), crease + 0.3), y])
    found, ok, _ = fit_crease(image.astype(np.float32), points, np.tile([1.0, 0.0], (len(y), 1)),
                              np.full(len(y), wall))
    assert ok.mean() > 0.9
    assert abs(float(np.median(found[ok, 0])) - crease) < 0.1


def _hidden_side(image: np.ndarray, x0: float) -> tuple[np.ndarray, np.ndarray]:
    """The (40, 2) edge points of a vertical side at ``x0`` and their outward (+x) normals."""
    y = np.arange(20.0, 60.0)
    return np.column_stack([np.full(len(y), x0), y]), np.tile([1.0, 0.0], (len(y), 1))


@pytest.mark.parametrize("found_off_px", [-0.3, 0.0, 0.3])
def test_the_parts_edge_is_found_inside_a_wide_faint_shadow_band(found_off_px: float, rng: np.random.Generator
                                                                ) -> None:
    """A dark part, a 3.4 px shadow band 13 % darker than it, the lit table (a light beside the camera, as on
    benchmark photo 3030/10): from the step found, the band's outer edge (give or take 0.3 px), the points move
    in onto the part's edge."""
    edge, band_px = 40.3, 3.4
    image = _layered([[0.34, 0.35, 0.35], [0.30, 0.30, 0.31], [0.78, 0.80, 0.80]], [edge, edge + band_px], 1.0, rng)
    points, normals = _hidden_side(image, edge + band_px + found_off_px)
    found, moved = edge_inside_dark_band(image, points, normals)
    assert moved.mean() > 0.9
    assert abs(float(np.median(found[moved, 0])) - edge) < 0.25
    assert np.abs(found[:, 1] - points[:, 1]).max() < 1e-9


@pytest.mark.parametrize("found_off_px", [-0.2, 0.0])
def test_the_parts_edge_is_found_inside_a_five_pixel_shadow_band(found_off_px: float, rng: np.random.Generator
                                                                ) -> None:
    """A part, a 5 px shadow band 20 % darker than it, the lit table (a side light, as on fresh benchmark photo
    7777/1, whose side was read on the band's outer edge: height +1.49 %): the points move in onto the part's
    edge."""
    edge, band_px = 38.3, 5.0
    image = _layered([[0.34, 0.35, 0.35], [0.27, 0.28, 0.28], [0.78, 0.80, 0.80]], [edge, edge + band_px], 1.0, rng)
    points, normals = _hidden_side(image, edge + band_px + found_off_px)
    found, moved = edge_inside_dark_band(image, points, normals)
    assert moved.mean() > 0.9
    assert abs(float(np.median(found[moved, 0])) - edge) < 0.25


@pytest.mark.parametrize("inside", ["clean step", "shading", "band as dark as the part"])
def test_no_point_moves_without_a_band_darker_than_the_part(inside: str, rng: np.random.Generator) -> None:
    """A clean step, a part whose own shading darkens it by 5 % over its last 5 px, and a band as dark as the
    part (nothing tells them apart in brightness): the points stay where they were found."""
    edge = 43.7
    part, table = np.array([0.34, 0.35, 0.35]), [0.78, 0.80, 0.80]
    if inside == "band as dark as the part":
        image = _layered([part.tolist(), part.tolist(), table], [40.3, edge], 1.0, rng)
    else:
        image = _layered([part.tolist(), table], [edge], 1.0, rng)
        if inside == "shading":
            x = np.arange(image.shape[1], dtype=np.float64)
            image *= (1.0 - 0.05 * np.clip((x - (edge - 5.0)) / 5.0, 0.0, 1.0))[None, :, None].astype(np.float32)
    points, normals = _hidden_side(image, edge)
    found, moved = edge_inside_dark_band(image, points, normals)
    assert not moved.any()
    np.testing.assert_array_equal(found, points)


def _side_with_shadow(band_px: np.ndarray, shadow_share: float, rng: np.random.Generator) -> np.ndarray:
    """(len(band_px), 120, 3) float32 linear BGR: a part (x < 40.3), the shadow band its hidden wall casts
    ``band_px`` (one width per row) wide at ``shadow_share`` of the lit table's level, the lit table; blurred
    by 1 px, noise of 0.003."""
    x = np.arange(120, dtype=np.float64)[None, :, None]
    part, table = np.array([0.45, 0.46, 0.46]), np.array([0.78, 0.80, 0.80])
    u0 = ndtr((x - 40.3) / 1.0)
    u1 = ndtr((x - 40.3 - band_px[:, None, None]) / 1.0)
    image = part * (1 - u0) + shadow_share * table * (u0 - u1) + table * u1
    return (image + rng.normal(0, 0.003, image.shape)).astype(np.float32)


def _side(rows: int, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    y = np.arange(10.0, rows - 10.0)
    return np.column_stack([x[10:rows - 10], y]), np.tile([1.0, 0.0], (len(y), 1))


def test_the_parts_edge_beside_a_narrow_shadow_band_is_found_from_the_shadows_depth(rng: np.random.Generator
                                                                                    ) -> None:
    """A light beside the camera: a shadow 3.5 px wide beyond one stretch of the side (its level can be read,
    37 % of the table's) and 1 px wide beyond the rest, where the blurred band only dips and the step's
    half level lies 0.9 px inside the edge (benchmark photo 3030/16: a side read 1 px inside, width -0.22 %).
    With the shadow's depth read on the wide stretch, the narrow stretch moves out onto the edge; the wide
    one stays."""
    rows = 200
    band = np.where(np.arange(rows) < 100, 3.5, 1.0)
    image = _side_with_shadow(band, 0.37, rng)
    found_x = np.where(band > 2, 40.3, 40.3 - 0.9)
    points, normals = _side(rows, found_x)
    found, moved = edge_beside_shadow_band(image, points, normals)
    narrow = band[10:rows - 10] < 2
    assert moved[narrow].mean() > 0.8
    assert abs(float(np.median(found[narrow & moved, 0])) - 40.3) < 0.2
    assert np.mean(np.abs(found[~narrow, 0] - 40.3) < 0.3) > 0.9
    assert np.abs(found[:, 1] - points[:, 1]).max() < 1e-9


@pytest.mark.parametrize("case", ["all narrow", "shallow"])
def test_no_point_moves_without_a_wide_deep_shadow_to_read_its_depth(case: str, rng: np.random.Generator) -> None:
    """Without a stretch where the band is wide, or where the band is faint (80 % of the table: not a shadow
    whose depth is known), the bands' depth is not known and no point moves."""
    rows = 200
    band = np.full(rows, 1.0) if case == "all narrow" else np.where(np.arange(rows) < 100, 3.5, 1.0)
    image = _side_with_shadow(band, 0.37 if case == "all narrow" else 0.8, rng)
    points, normals = _side(rows, np.full(rows, 40.3 - 0.9))
    found, moved = edge_beside_shadow_band(image, points, normals)
    assert not moved.any()
    np.testing.assert_array_equal(found, points)
