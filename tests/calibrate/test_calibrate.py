"""Mat layouts and files, ArUco rectification against rendered truth, circle stickers, boards."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from asbuilt.calibrate.board import BoardSpec, board_mapping, square_sizes_mm
from asbuilt.calibrate.circle import circle_mapping
from asbuilt.calibrate.markers import detect_mat_markers, marker_mapping, marker_patch, refine_marker_corners
from asbuilt.calibrate.mat import MatLayout, mat_layout, mat_pdf, mat_svg
from asbuilt.errors import DetectionError, InputError
from asbuilt.profile.outline import EDGE_BIAS_PX, linear_gray
from asbuilt.synth import PointLight, SensorNoise, photo_gauging_scene, render_photo


@pytest.fixture(scope="module")
def mat_photo():  # type: ignore[no-untyped-def]
    scene, cam, layout = photo_gauging_scene(5, (640, 480))
    scene = dataclasses.replace(scene, lights=(PointLight(cam.center_world_mm, 0.5),))
    render = render_photo(scene, cam, supersample=4, blur_sigma_px=0.6, noise=SensorNoise(3000.0, 4.0), gamma=2.2,
                          rng=3)
    return scene, cam, layout, render


def test_layout_round_trip_and_validation() -> None:
    layout = mat_layout("A4")
    assert len(layout.ids) == 8 and layout.size_mm == (297.0, 210.0)
    again = MatLayout.from_dict(layout.to_dict())
    np.testing.assert_array_equal(again.corners_mm, layout.corners_mm)
    with pytest.raises(InputError, match="dictionary"):
        MatLayout.from_dict({"dictionary": "DICT_NOPE", "markers": []})
    with pytest.raises(InputError, match="corners_mm"):
        MatLayout.from_dict({"dictionary": "DICT_4X4_50", "markers": [{"id": 0, "corners_mm": [[0, 0]]}]})
    square = [[0, 0], [30, 0], [30, 30], [0, 30]]
    # each message names the field that is wrong (a bad id or a bad corner used to say "needs 'id' and 'corners_mm'")
    for marker, message in (({"id": "a", "corners_mm": square}, r"markers\[0\]\.id: expected an integer 0\.\.49"),
                            ({"id": 50, "corners_mm": square}, r"markers\[0\]\.id: .* got 50"),
                            ({"id": 0, "corners_mm": [[0, 0], [30, 0], ["x", 30], [0, 30]]},
                             r"markers\[0\]\.corners_mm: expected 4 \[x, y\] pairs of numbers"),
                            ({"corners_mm": square}, r"markers\[0\] needs 'id' and 'corners_mm'")):
        with pytest.raises(InputError, match=message):
            MatLayout.from_dict({"dictionary": "DICT_4X4_50", "markers": [marker]})
    integral = MatLayout.from_dict({"dictionary": "DICT_4X4_50", "markers": [{"id": 7.0, "corners_mm": square}]})
    assert integral.ids == (7,)


def test_mat_files_have_true_size() -> None:
    layout = mat_layout("A3")
    pdf = mat_pdf(layout)
    assert pdf.startswith(b"%PDF")
    box = pdf.split(b"/MediaBox")[1].split(b"]")[0].strip(b" [").split()
    w_pt, h_pt = float(box[2]), float(box[3])
    assert math.isclose(w_pt, 420.0 / 25.4 * 72, rel_tol=1e-4) and math.isclose(h_pt, 297.0 / 25.4 * 72, rel_tol=1e-4)
    svg = mat_svg(layout)
    assert 'width="420.000mm"' in svg and svg.count("<path") >= len(layout.ids)


def test_aruco_mapping_matches_truth(mat_photo) -> None:  # type: ignore[no-untyped-def]
    _scene, cam, layout, render = mat_photo
    ref, notes = marker_mapping(render.image, MatLayout.from_dict(layout), intrinsics=cam.intrinsics)
    assert notes == [] and ref.mapping.rectified and len(ref.exclude_px) == 8
    # two table points 200 mm apart: their distance through the mapping
    world = np.array([[-100.0, -20.0, 0.0], [100.0, 30.0, 0.0]])
    mm = ref.mapping.to_plane(cam.project(world), 0.0)
    true = float(np.linalg.norm(world[1] - world[0]))
    assert abs(np.linalg.norm(mm[1] - mm[0]) - true) / true < 5e-4  # 0.05 % at 0.64 mm/px
    np.testing.assert_allclose(ref.mapping.camera_center_mm[2], cam.center_world_mm[2], rtol=5e-3)
    # a layout listing fewer markers than are on the mat: the others are named (it may be the wrong layout)
    one = {**layout, "markers": layout["markers"][:1]}
    _, notes_one = marker_mapping(render.image, MatLayout.from_dict(one), intrinsics=cam.intrinsics)
    assert any("not in the layout" in note for note in notes_one)
    # a point on a plane 6 mm up maps through the camera centre
    up = np.array([[20.0, 10.0, 6.0], [60.0, -30.0, 6.0]])
    mm_up = ref.mapping.to_plane(cam.project(up), 6.0)
    assert abs(np.linalg.norm(mm_up[1] - mm_up[0]) - np.linalg.norm(up[1] - up[0])) < 0.05


def test_marker_corners_refined_on_a_patch_are_those_of_the_whole_photo(mat_photo) -> None:  # type: ignore[no-untyped-def]
    """The corners refined on a marker's patch of the luminance (what :func:`marker_mapping` does) are
    those refined on the whole photo's, also for a marker whose patch the photo's border cuts."""
    _scene, cam, _layout, render = mat_photo
    found = detect_mat_markers(render.image, "DICT_4X4_50")
    whole = linear_gray(render.image)
    assert len(found) >= 4
    for corners in found.values():
        patch, origin = marker_patch(render.image, corners)
        assert patch.shape[0] < render.image.shape[0] / 2
        on_patch = refine_marker_corners(linear_gray(patch), corners, cam.intrinsics, origin_px=origin)
        on_whole = refine_marker_corners(whole, corners, cam.intrinsics)
        assert on_patch is not None and on_whole is not None
        np.testing.assert_allclose(on_patch, on_whole, atol=1e-3)
    # a marker 5 px from the photo's left and top edges: its patch starts at the border
    corners = np.array([[5.0, 5.0], [45.0, 5.0], [45.0, 45.0], [5.0, 45.0]])
    patch, origin = marker_patch(render.image, corners)
    assert origin == (0, 0) and patch.shape[:2] == (58, 58)


def test_no_markers_is_a_detection_error(rng: np.random.Generator) -> None:
    image = rng.integers(90, 110, (240, 320, 3), dtype=np.uint8)
    with pytest.raises(DetectionError, match="no ArUco marker"):
        marker_mapping(image, mat_layout("A4"))


def _disc_image(center: tuple[float, float], radius: float, *, size: tuple[int, int] = (480, 640),
                k: int = 8, grain: float = 0.0, covered_below: float | None = None) -> np.ndarray:
    """A red disc on grey paper (or, with ``grain``, a tan table whose brightness varies by that share in
    blotches a few pixels wide), box-filtered exactly by k x k supersampling, sRGB-ish gamma 2.2. With
    ``covered_below``, a grey part lies over everything below that row (a slanted edge through it)."""
    import cv2

    h, w = size
    yy, xx = np.mgrid[0:h * k, 0:w * k]
    xs, ys = (xx + 0.5) / k - 0.5, (yy + 0.5) / k - 0.5
    inside = (xs - center[0]) ** 2 + (ys - center[1]) ** 2 < radius**2
    background = np.array([0.6, 0.6, 0.6])
    if grain:
        noise = cv2.GaussianBlur(np.random.default_rng(5).normal(0, 1, (h, w)), (0, 0), 3.0)
        noise = cv2.resize(noise / noise.std(), (w * k, h * k), interpolation=cv2.INTER_LINEAR)
        background = np.array([0.30, 0.42, 0.52]) * np.clip(1.0 + grain * noise, 0.2, None)[..., None]
    lin = np.where(inside[..., None], np.array([0.04, 0.05, 0.75]), background)
    if covered_below is not None:
        part = ys - covered_below > 0.3 * (xs - center[0])
        lin = np.where(part[..., None], np.array([0.40, 0.40, 0.42]), lin)
    lin = cv2.resize(lin, (w, h), interpolation=cv2.INTER_AREA)
    lin = cv2.GaussianBlur(lin, (0, 0), 0.7)
    return np.clip(np.rint(255 * lin ** (1 / 2.2)), 0, 255).astype(np.uint8)


def test_circle_sticker_scale() -> None:
    image = _disc_image((301.3, 222.7), 40.25)
    ref, circle, _ = circle_mapping(image, 20.0)
    # 20 mm over 80.5 px
    assert abs(ref.mapping.mm_per_px - 20.0 / 80.5) / (20.0 / 80.5) < 1e-3
    np.testing.assert_allclose(circle.center_px, [301.3, 222.7], atol=0.02)
    assert not ref.mapping.rectified and ref.mapping.method == "circle"
    # the scale's uncertainty holds both ends' systematic edge offset, which the ellipse's residuals do not show
    rel = ref.mapping.uncertainty_mm_per_px / ref.mapping.mm_per_px
    assert 2.0 * EDGE_BIAS_PX / 80.5 <= rel < 2.0 * EDGE_BIAS_PX / 80.5 + 1e-3


def test_circle_sticker_on_a_grainy_table() -> None:
    """On a table whose grain changes its brightness by +-35 %, the red channel's edge wobbles by ~1 px
    with the grain; the sticker's edge is taken on the colour combination blind to the table's colour
    (where the grain vanishes), and the scale stays within 0.05 %."""
    image = _disc_image((301.3, 222.7), 100.25, grain=0.35)
    ref, circle, _ = circle_mapping(image, 20.0)
    assert abs(ref.mapping.mm_per_px - 20.0 / 200.5) / (20.0 / 200.5) < 5e-4
    assert circle.residual_px < 0.1


def test_a_sticker_partly_under_the_part() -> None:
    """A grey part lies over a third of the sticker's edge: that stretch of the red blob's boundary is the
    part's edge, inside the circle. It is left out (with a warning) and the scale stays within 0.1 %;
    an ellipse through every edge point came out 2.2 % small on a held-out benchmark photo, and ~5 % here.
    Covered over more than half its edge, the sticker gives no scale."""
    image = _disc_image((301.3, 222.7), 100.25, grain=0.35, covered_below=222.7 + 50.0)
    ref, circle, notes = circle_mapping(image, 20.0)
    assert 0.25 < circle.covered_share < 0.5
    assert abs(ref.mapping.mm_per_px - 20.0 / 200.5) / (20.0 / 200.5) < 1e-3
    assert any("covered" in note for note in notes)
    assert not any("elliptical" in note for note in notes)
    with pytest.raises(DetectionError):
        circle_mapping(_disc_image((301.3, 222.7), 100.25, grain=0.35, covered_below=222.7 - 15.0), 20.0)


def test_circle_missing_or_wrong_colour() -> None:
    grey = np.full((200, 200, 3), 128, np.uint8)
    with pytest.raises(DetectionError, match="circular reference"):
        circle_mapping(grey, 20.0)
    with pytest.raises(DetectionError):
        circle_mapping(_disc_image((100, 100), 30, size=(200, 200)), 20.0, color="green")
    with pytest.raises(InputError):
        circle_mapping(grey, 20.0, color="nocolour")


def test_board_spec_parse() -> None:
    spec = BoardSpec.parse("charuco:5x7:40:20:DICT_6X6_250")
    assert spec.squares == (5, 7) and spec.marker_mm == 20 and spec.to_str() == "charuco:5x7:40:20:DICT_6X6_250"
    for bad in ("checker:9:25", "checker:2x2:25", "charuco:5x7:20:30", "disc:5x5:5"):
        with pytest.raises(InputError):
            BoardSpec.parse(bad)


@pytest.mark.data
def test_real_charuco_square_sizes(shared_data) -> None:  # type: ignore[no-untyped-def]
    from asbuilt.geometry.camera import CameraIntrinsics
    from asbuilt.io import read_image

    folder = shared_data / "calib-opencv-charuco-aruco"
    if not folder.is_dir():
        pytest.skip("calib-opencv-charuco-aruco not present")
    import cv2

    fs = cv2.FileStorage(str(folder / "tutorial_camera_charuco.yml"), cv2.FILE_STORAGE_READ)
    K, dist = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat().ravel()
    image = read_image(folder / "choriginal.jpg")
    spec = BoardSpec.parse("charuco:5x7:40:20:DICT_6X6_250")
    intr = CameraIntrinsics(K, dist, image.shape[1], image.shape[0])
    ref, _ = board_mapping(image, spec, intrinsics=intr)
    sizes = square_sizes_mm(ref, image, spec)
    assert len(sizes) > 10 and abs(np.median(sizes) - 40.0) < 0.2
