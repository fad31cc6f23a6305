"""Projector-camera calibration: rendered board views against the truth, the real kamino410 captures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from asbuilt.calibrate.board import BoardSpec
from asbuilt.errors import DetectionError, InputError
from asbuilt.scan.structured_light.calibrate import calibrate_procam, projector_corners
from asbuilt.scan.structured_light.capture import Capture, load_capture
from asbuilt.scan.structured_light.decode import DecodeOptions, decode_capture
from asbuilt.scan.structured_light.patterns import make_patterns, opencv_graycode_sequence
from asbuilt.synth import SensorNoise


@pytest.fixture(scope="module")
def board_views(rigs):  # type: ignore[no-untyped-def]
    camera, projector, setups = rigs.board_setups(views=4)
    seq = make_patterns("graycode+phase", 256, 160, phase_steps=6)
    captures = [Capture(seq, s.capture(seq.images(), grayscale=True, blur_sigma_px=0.6,
                                       noise=SensorNoise(5000.0, 1.0), rng=i).images) for i, s in enumerate(setups)]
    return camera, projector, setups, captures


def test_rendered_board_calibration_matches_the_truth(board_views) -> None:  # type: ignore[no-untyped-def]
    camera, projector, _, captures = board_views
    calib = calibrate_procam(captures, BoardSpec.parse("checker:8x6:18"))
    # the target for rendered views; at 320x240 the corners are ~22 px apart
    assert calib.rms_px["camera"] < 0.1 and calib.rms_px["projector"] < 0.1 and calib.rms_px["stereo"] < 0.1
    truth = projector.cam_from_world @ camera.cam_from_world.inverse()
    baseline = float(np.linalg.norm(truth.inverse().translation_mm))
    # four views of a 126 x 90 mm board at 400 mm: focal lengths to ~1 %, baseline to ~0.5 %
    assert abs(calib.baseline_mm - baseline) < 0.005 * baseline
    np.testing.assert_allclose(calib.camera.K[[0, 1], [0, 1]], camera.intrinsics.K[[0, 1], [0, 1]], rtol=0.01)
    np.testing.assert_allclose(calib.projector.K[[0, 1], [0, 1]], projector.intrinsics.K[[0, 1], [0, 1]], rtol=0.01)
    assert np.degrees((calib.projector_from_camera @ truth.inverse()).angle_rad) < 0.2
    assert calib.info["views_used"] == ["view 0", "view 1", "view 2", "view 3"]


def test_local_homographies_find_projector_corners(board_views) -> None:  # type: ignore[no-untyped-def]
    """The corner's projector pixel from the local homography against the renderer's exact map."""
    from asbuilt.scan.structured_light.calibrate import detect_board

    _, projector, setups, captures = board_views
    found = detect_board(captures[0].image("white"), BoardSpec.parse("checker:8x6:18"))
    assert found is not None
    cam_px, _ = found
    decoded = decode_capture(captures[0])
    proj_px, ok = projector_corners(decoded, cam_px, window_px=10)
    assert ok.all()
    # truth: project the corner's 3D point (where the camera ray hits the plate) into the projector
    board_truth = next(m for m in setups[0].truth.scene["markers"] if m["kind"] == "checkerboard")
    corners_world = np.asarray(board_truth["inner_corners_world_mm"])
    expected = projector.project(corners_world)
    err = np.linalg.norm(proj_px - expected, axis=1)
    # dominated by the camera corner error (~0.065 px RMS, see the calibration's camera RMS) scaled by
    # ~0.7 projector px per camera px: ~0.05 px; allow twice that, and 5x for the worst corner
    assert np.median(err) < 0.1 and err.max() < 0.3


def test_board_errors(board_views) -> None:  # type: ignore[no-untyped-def]
    _, _, _, captures = board_views
    with pytest.raises(DetectionError, match="not in: view 0") as info:
        calibrate_procam(captures[:2], BoardSpec.parse("checker:10x8:18"))
    assert "counts squares" in (info.value.hint or "")
    with pytest.raises(InputError, match="at least two board poses"):
        calibrate_procam(captures[:1], BoardSpec.parse("checker:8x6:18"))
    for bad in ("checker:7:18", "chess:7x5:18", "checker:8x6:-1", "charuco:5x7:30:40"):
        with pytest.raises(InputError, match="board"):
            BoardSpec.parse(bad)
    assert BoardSpec.parse("charuco:5x7:30:22").to_str() == "charuco:5x7:30:22:DICT_4X4_50"


@pytest.mark.data
def test_real_procam_captures_against_the_reference(shared_data: Path) -> None:
    """kamino410/procam-calibration, 2 of the author's 5 board poses (10x8 squares of 75 units)."""
    import cv2

    from asbuilt.scan.structured_light.triangulate import pixel_rays

    root = shared_data / "sl-kamino410-procam-graycode-calib" / "sample_data"
    if not root.is_dir():
        pytest.skip(f"{root} not found")
    seq = opencv_graycode_sequence(1024, 768)
    captures = [load_capture(root / f"capture_{i}", seq, check_extra=False) for i in (0, 1)]
    options = DecodeOptions(min_contrast=40 / 255)  # the author's black threshold
    board = BoardSpec.parse("checker:10x8:75")
    calib = calibrate_procam(captures, board, decode_options=options)
    ref = cv2.FileStorage(str(root / "calibration_result.xml"), cv2.FILE_STORAGE_READ)
    ref_camera = ref.getNode("cam_int").mat()
    # the camera agrees with the author's 5-pose result: focal length within 1 %, cy within 3 px
    np.testing.assert_allclose(calib.camera.K[[0, 1], [0, 1]], ref_camera[[0, 1], [0, 1]], rtol=0.01)
    assert abs(calib.camera.K[1, 2] - ref_camera[1, 2]) < 3.0
    assert calib.rms_px["stereo"] < 0.5  # the author's: 0.86 px
    # independent of any reference: the calibration rebuilds the board's 75-unit squares
    from asbuilt.scan.structured_light.calibrate import detect_board

    for capture in captures:
        found = detect_board(capture.image("white"), board)
        assert found is not None
        cam_px, _ = found
        proj_px, ok = projector_corners(decode_capture(capture, options), cam_px, window_px=20)
        assert ok.all()
        r = pixel_rays(calib.camera, cam_px)
        T = calib.projector_from_camera
        q = pixel_rays(calib.projector, proj_px) @ T.rotation
        c = -T.rotation.T @ T.translation_mm
        # closest point on each camera ray to its projector ray
        b, cc, rc, dc = (r * q).sum(1), (q * q).sum(1), r @ c, q @ c
        a = (r * r).sum(1)
        s = (rc * cc - b * dc) / (a * cc - b * b)
        X = (r * s[:, None]).reshape(7, 9, 3)
        spacing = np.concatenate([np.linalg.norm(np.diff(X, axis=1), axis=2).ravel(),
                                  np.linalg.norm(np.diff(X, axis=0), axis=2).ravel()])
        assert abs(spacing.mean() - 75.0) < 0.3 and spacing.std() < 0.6


def test_board_string_means_the_same_board_as_for_camera_calibration() -> None:
    """One board, one spec string and one type for ``asbuilt sl calibrate`` and ``asbuilt calibrate camera``:
    COLSxROWS counts squares."""
    from asbuilt.calibrate.board import BoardSpec as CameraBoard

    assert BoardSpec is CameraBoard
    board = BoardSpec.parse("checker:10x7:25")
    assert board.squares == (10, 7) and board.inner_corners == (9, 6)  # OpenCV's inner-corner pattern
    assert board.to_str() == "checker:10x7:25" and len(board.object_points()) == 54
    with pytest.raises(InputError, match="3x3 squares"):
        BoardSpec.parse("checker:2x5:25")
