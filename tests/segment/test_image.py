"""Photo quality checks and GrabCut part segmentation on rendered photos."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from asbuilt.errors import ImageQualityError, SegmentationError
from asbuilt.segment.image import check_image_quality, segment_parts
from asbuilt.synth import PointLight, SensorNoise, photo_gauging_scene, render_photo


@pytest.fixture(scope="module")
def photo():  # type: ignore[no-untyped-def]
    scene, cam, layout = photo_gauging_scene(7, (640, 480))
    scene = dataclasses.replace(scene, lights=(PointLight(cam.center_world_mm, 0.5),))
    return cam, layout, render_photo(scene, cam, supersample=3, blur_sigma_px=0.6, noise=SensorNoise(3000.0, 4.0),
                                     gamma=2.2, rng=2)


def test_quality_passes_sharp_and_flags_blur_and_clipping(photo) -> None:  # type: ignore[no-untyped-def]
    import cv2

    _, _, render = photo
    q = check_image_quality(render.image)
    assert q.edge_sigma_px < 2.0 and q.clipped_pct < 1.0
    with pytest.raises(ImageQualityError, match="focus"):
        check_image_quality(cv2.GaussianBlur(render.image, (0, 0), 6.0))
    with pytest.raises(ImageQualityError, match="overexposed"):
        check_image_quality(cv2.convertScaleAbs(render.image, alpha=3.0))
    with pytest.raises(ImageQualityError, match="underexposed"):
        check_image_quality((render.image // 40).astype(np.uint8))


def test_segmentation_finds_the_plate(photo) -> None:  # type: ignore[no-untyped-def]
    from asbuilt.calibrate.markers import marker_mapping
    from asbuilt.calibrate.mat import MatLayout

    cam, layout, render = photo
    ref, _ = marker_mapping(render.image, MatLayout.from_dict(layout), intrinsics=cam.intrinsics)
    parts = segment_parts(render.image, exclude_px=ref.exclude_px, region_px=ref.region_px)
    assert len(parts) == 1
    truth = render.truth.object_id == 1
    iou = (parts[0].mask & truth).sum() / (parts[0].mask | truth).sum()
    assert iou > 0.96
    # the mask only has to be right to a few pixels (the outline is located at full resolution afterwards):
    # every wrong pixel lies within 3 px of the true boundary
    import cv2

    near = cv2.morphologyEx(truth.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((7, 7), np.uint8)).astype(bool)
    assert not ((parts[0].mask ^ truth) & ~near).any()


def test_grabcut_crop_keeps_a_part_far_from_the_seed(photo) -> None:  # type: ignore[no-untyped-def]
    """GrabCut runs on the box around the probably-part pixels: the same part is found with a crop
    margin as with the whole image."""
    from asbuilt.calibrate.markers import marker_mapping
    from asbuilt.calibrate.mat import MatLayout

    cam, layout, render = photo
    ref, _ = marker_mapping(render.image, MatLayout.from_dict(layout), intrinsics=cam.intrinsics)
    crop = segment_parts(render.image, exclude_px=ref.exclude_px, region_px=ref.region_px)
    whole = segment_parts(render.image, exclude_px=ref.exclude_px, region_px=ref.region_px, crop_margin=1.0)
    assert len(crop) == len(whole) == 1
    assert (crop[0].mask ^ whole[0].mask).sum() < 0.02 * whole[0].area_px


def test_part_at_border_and_nothing_to_segment(rng: np.random.Generator) -> None:
    image = np.full((200, 300, 3), 200, np.uint8) + rng.integers(0, 4, (200, 300, 3), dtype=np.uint8)
    with pytest.raises(SegmentationError, match=r"nothing|stands out"):
        segment_parts(image)
    image[60:140, 0:120] = (60, 70, 80)
    with pytest.raises(SegmentationError, match="border"):
        segment_parts(image)


def test_cast_shadow_stays_background() -> None:
    """A low side light throws the plate's shadow across the white mat: the shadow keeps the paper's
    chromaticity, so it must stay background (a luminance or Lab model takes much of it for the part)."""
    from asbuilt.calibrate.markers import marker_mapping
    from asbuilt.calibrate.mat import MatLayout

    scene, cam, layout = photo_gauging_scene(3, (960, 720))
    light = PointLight(np.array([700.0, -300.0, 500.0]), 0.8)  # ~35 degrees above the table
    scene = dataclasses.replace(scene, lights=(light,), ambient=0.2)
    render = render_photo(scene, cam, supersample=3, blur_sigma_px=0.8, noise=SensorNoise(3000.0, 4.0),
                          gamma=2.2, rng=5)
    ref, _ = marker_mapping(render.image, MatLayout.from_dict(layout), intrinsics=cam.intrinsics)
    parts = segment_parts(render.image, exclude_px=ref.exclude_px, region_px=ref.region_px)
    import cv2

    truth = render.truth.object_id == 1
    near = cv2.dilate(truth.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)  # the mask's 3 px latitude
    shadow = ~near & (render.truth.lit_by == 0)
    assert shadow.sum() > 0.05 * truth.sum()  # the test has teeth: a wide shadow
    mask = parts[0].mask
    assert (mask & shadow).sum() < 0.01 * shadow.sum()
    assert (mask & truth).sum() / (mask | truth).sum() > 0.97


@pytest.mark.parametrize("kind", ["uniform", "ties", "exponential"])
def test_upper_quantile_is_numpys_quantile(kind: str, rng: np.random.Generator) -> None:
    from asbuilt.segment.image import _upper_quantile

    for n in (1, 2, 7, 1000, 150_001):
        values = {"uniform": rng.random(n), "ties": rng.integers(0, 4, n),
                  "exponential": rng.exponential(size=n)}[kind].astype(np.float32)
        for q in (0.5, 0.99, 0.997, 0.99999):
            assert _upper_quantile(values, q) == pytest.approx(float(np.quantile(values, q)), rel=1e-7, abs=0)


def test_small_holes_are_filled_in_the_parts_box_as_in_the_whole_photo() -> None:
    import cv2

    from asbuilt.segment.image import _fill_small_holes

    mask = np.zeros((60, 80), bool)
    mask[0:40, 0:50] = True  # a part against the photo's corner
    mask[10:13, 10:13] = False  # a 9 px hole: filled
    mask[20:30, 20:30] = False  # a 100 px hole: kept
    mask[0:5, 40:45] = False  # a notch open to the photo's edge: kept
    count, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8))
    assert count == 2
    filled = _fill_small_holes(mask, 50, tuple(int(v) for v in stats[1, :4]))
    expected = mask.copy()
    expected[10:13, 10:13] = True
    assert np.array_equal(filled, expected)


def test_grabcut_box_leaves_out_thin_rims_far_from_the_part() -> None:
    """Rims 1-2 px wide of "probably part" (the printed border beside a marker's polygon) do not spread
    the box GrabCut works in; where there is nothing else, they make the box."""
    from asbuilt.segment.image import _grabcut_box

    probable = np.zeros((300, 400), bool)
    probable[120:160, 150:230] = True  # the part
    probable[10:90, 20] = True  # a rim 1 px wide
    probable[280:282, 300:390] = True  # and one 2 px wide
    assert _grabcut_box(probable, 10) == (110, 170, 140, 240)
    rims_only = probable.copy()
    rims_only[120:160, 150:230] = False
    assert _grabcut_box(rims_only, 10) == (0, 292, 10, 400)


def test_table_in_a_holes_shadow_is_seen_through() -> None:
    """GrabCut may close a small hole whose table is half in the hole's shadow: there a dark pixel's
    log-chromaticity lies several of the lit table's spreads off it (8 here), though far from the part's.
    Inside the part's outline such pixels open again; a band of the same colour on the outline itself
    (a mixed edge) and the part's own pixels stay."""
    from asbuilt.segment.image import _nearest, _seen_through

    rng = np.random.default_rng(4)
    h, w = 100, 120
    table, part = np.array([-0.34, 0.22]), np.array([0.03, -0.01])
    chroma = np.broadcast_to(table, (h, w, 2)).copy()
    fg = np.zeros((h, w), np.uint8)
    fg[20:80, 20:100] = 1  # GrabCut's part, the hole shut
    chroma[20:80, 20:100] = part
    yy, xx = np.mgrid[0:h, 0:w]
    hole = (yy - 50) ** 2 + (xx - 60) ** 2 < 10**2
    shadow_shift = np.array([0.04, -0.04])  # towards grey: the dark end of the log-chromaticity
    chroma[hole & (xx < 60)] = table  # the lit crescent
    chroma[hole & (xx >= 60)] = table + shadow_shift  # the hole's shadow on the table
    edge = (fg == 1) & (xx == 20)
    chroma[edge] = table + shadow_shift
    chroma += rng.normal(0.0, 0.002, chroma.shape)
    dist, dist_abs = _nearest(chroma.astype(np.float32), table[None, :], np.array([0.007]))
    assert np.median(dist[hole & (xx >= 60)]) > 6.0  # the lit table's 3-spread test alone misses the shadow
    opened = _seen_through(fg, chroma, dist, dist_abs, table[None, :], np.full((h, w), 100.0))
    assert opened[hole].mean() > 0.9
    assert not opened[edge].any()
    assert not opened[(fg == 1) & ~hole].any()


def test_specks_of_a_grey_part_near_the_tables_colour_stay_shut() -> None:
    """Grey metal on a grey table, as JPEG: the part's chromaticity scatters towards the table's, and specks of
    it come within the table's 3 spreads. Their mean lies a few of the part's own deviations off its colour,
    not ``PART_SCATTERS``: they stay part (they opened as 1-2 mm false holes on ``synth views`` photos)."""
    from asbuilt.segment.image import PART_SCATTERS, _nearest, _seen_through

    rng = np.random.default_rng(5)
    h, w = 100, 120
    table = np.array([0.02, 0.01])
    chroma = np.broadcast_to(table, (h, w, 2)).copy()
    fg = np.zeros((h, w), np.uint8)
    fg[20:80, 20:100] = 1
    chroma[20:80, 20:100] = table + np.array([0.04, 0.0]) + rng.normal(0.0, 0.01, (60, 80, 2))
    specks = np.zeros((h, w), bool)
    for y, x in ((30, 30), (40, 70), (55, 45), (65, 85), (70, 30)):
        specks[y:y + 5, x:x + 5] = True
    chroma[specks] = table + rng.normal(0.0, 0.002, (int(specks.sum()), 2))
    dist, dist_abs = _nearest(chroma.astype(np.float32), table[None, :], np.array([0.004]))
    assert (dist[specks] < 3.0).mean() > 0.9  # each pixel passes the table's test
    assert PART_SCATTERS > 0.04 / 0.01  # the specks' mean: ~3.4 of the part's median deviations off its colour
    brightness = np.full((h, w), 120.0) + rng.normal(0.0, 5.0, (h, w))  # the specks as bright as the face
    assert not _seen_through(fg, chroma, dist, dist_abs, table[None, :], brightness)[fg == 1].any()


@pytest.mark.parametrize(("half_axes", "lit"), [((5, 12), True), ((10, 18), False), ((13, 20), False)],
                         ids=["10x24 lit", "20x36 in shadow", "26x40 in shadow"])
def test_a_hole_too_small_for_the_working_image_is_opened(half_axes: tuple[int, int], lit: bool,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """A grey plate on a brown table, 4 MP, with the table seen through a hole at a tilt: a lens 20-26 x
    36-40 px in the hole's shadow (benchmark photo 8080/20 had one), or 10 x 24 px and lit (9090/5: a 4.2 mm
    hole in a 7.9 mm plate seen at 16 degrees). At the working image's ~0.5 MP it is a few
    half-part-coloured pixels and was filled as a speck; looked at again in the photo itself it opens. The
    small lens (219 px) opens too: 125 px of it pass the test there, under the 159 px of the smallest hole
    but over half of it (at 1.5 times the working resolution, as before, 21 px passed). The plate without
    the hole gets no hole, and the same mask as without that look."""
    import cv2

    from asbuilt.profile.outline import trace_regions

    h, w = 1728, 2304

    def photo(with_hole: bool) -> np.ndarray:
        image = np.empty((h, w, 3), np.uint8)
        image[:] = (62, 108, 150)  # brown table (BGR)
        cv2.rectangle(image, (700, 500), (1600, 1200), (128, 124, 122), -1)  # grey plate
        if with_hole:
            lens = np.zeros((h, w), np.uint8)
            cv2.ellipse(lens, (1000, 800), half_axes, 0, 0, 360, 1, -1)
            image[lens.astype(bool)] = (62, 108, 150) if lit else (22, 39, 54)  # the table, lit or in shadow
        noise = np.random.default_rng(0).normal(0.0, 2.0, image.shape)
        return np.clip(cv2.GaussianBlur(image, (0, 0), 1.0) + noise, 0, 255).astype(np.uint8)

    mask = segment_parts(photo(True))[0].mask
    _, holes = max(trace_regions(mask), key=lambda r: len(r[0]))
    assert len(holes) == 1
    centre = holes[0].reshape(-1, 2).mean(axis=0)
    assert np.linalg.norm(centre - [1000, 800]) < 4.0
    import asbuilt.segment.image as image_module

    monkeypatch.setattr(image_module, "RESCUE_MAX_WINDOWS", 0)
    assert not max(trace_regions(segment_parts(photo(True))[0].mask), key=lambda r: len(r[0]))[1]  # missed
    plain_before = segment_parts(photo(False))[0].mask
    monkeypatch.undo()
    plain = segment_parts(photo(False))[0].mask
    assert not max(trace_regions(plain), key=lambda r: len(r[0]))[1]
    assert np.array_equal(plain, plain_before)
