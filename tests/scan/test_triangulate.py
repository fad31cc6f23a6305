"""Triangulation against the renderer's exact correspondences, and with decoding noise."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.errors import CalibrationError, InputError
from asbuilt.frames import Rigid3
from asbuilt.scan.structured_light.capture import Capture
from asbuilt.scan.structured_light.decode import Decoded, decode_capture
from asbuilt.scan.structured_light.patterns import make_patterns
from asbuilt.scan.structured_light.triangulate import (
    ProCamCalibration,
    grid_outlier_mask,
    incidence_cosines,
    normalize_fast,
    triangulate,
)
from asbuilt.synth import SensorNoise


def _exact_decoded(rig, axes: tuple[str, ...]) -> Decoded:  # type: ignore[no-untyped-def]
    xy = np.asarray(rig.setup.projector_xy)
    valid = np.isfinite(xy).all(axis=2)
    z = np.zeros(valid.shape, dtype=bool)
    f = np.zeros(valid.shape, dtype=np.float32)
    px = xy[..., 0] if "x" in axes else np.full(valid.shape, np.nan)
    py = xy[..., 1] if "y" in axes else np.full(valid.shape, np.nan)
    return Decoded(px, py, valid, ~valid, z, z, z, z, f, f, f, axes, {}, (rig.projector.width, rig.projector.height))


def _calibration(rig) -> ProCamCalibration:  # type: ignore[no-untyped-def]
    return ProCamCalibration(rig.camera.intrinsics, rig.projector.intrinsics, rig.projector_from_camera)


def _truth_cam(rig) -> np.ndarray:  # type: ignore[no-untyped-def]
    p = np.asarray(rig.setup.truth.points_world_mm)
    return rig.camera.cam_from_world.apply(p.reshape(-1, 3)).reshape(p.shape)


# rows only (y) with a distorted projector: the fixed-point estimate of the column does not contract
# for a horizontal baseline (the column carries the depth), so that combination is not claimed
@pytest.mark.parametrize(("distortion", "axes"), [(False, ("x", "y")), (True, ("x", "y")), (False, ("x",)),
                                                  (True, ("x",)), (False, ("y",))])
def test_exact_correspondences_give_exact_points(rigs, distortion: bool, axes: tuple[str, ...]) -> None:  # type: ignore[no-untyped-def]
    rig = rigs.sphere_rig(distortion=distortion)
    decoded = _exact_decoded(rig, axes)
    tri = triangulate(decoded, _calibration(rig), min_angle_deg=0.0)
    truth = _truth_cam(rig)
    ok = tri.valid
    # rows (y only) are nearly parallel to the epipolar lines of this horizontal baseline: ill-conditioned
    if axes == ("y",):
        ok = ok & (tri.angle_rad > np.radians(5))
    assert ok.sum() > 0.95 * decoded.valid.sum() or axes == ("y",)
    err = np.linalg.norm(tri.points_mm[ok] - truth[ok], axis=1)
    # closed form; ray-plane with distortion iterates to ~1e-6 px; 1e-9 relative of ~400 mm otherwise
    atol = 2e-4 if (distortion and len(axes) == 1) else 1e-6
    assert err.max() < atol, err.max()
    assert tri.method == ("ray-ray" if len(axes) == 2 else f"ray-plane-{axes[0]}")


def test_rigid_motion_of_the_rig_frame_is_irrelevant(rig) -> None:  # type: ignore[no-untyped-def]
    """Points are in the camera frame: the same rig placed elsewhere in the world triangulates the same."""
    decoded = _exact_decoded(rig, ("x", "y"))
    a = triangulate(decoded, _calibration(rig))
    moved = Rigid3.from_rotvec([0.3, -0.2, 0.1], [10.0, 20.0, -5.0])
    world_camera = rig.camera.cam_from_world @ moved
    world_projector = rig.projector.cam_from_world @ moved
    calib = ProCamCalibration(rig.camera.intrinsics, rig.projector.intrinsics,
                              world_projector @ world_camera.inverse())
    b = triangulate(decoded, calib)
    np.testing.assert_allclose(a.points_mm[a.valid], b.points_mm[b.valid], atol=1e-9 * 400)


def test_noisy_decoding_error_follows_the_error_model(rig) -> None:  # type: ignore[no-untyped-def]
    seq = make_patterns("graycode+phase", 256, 160, phase_steps=8)
    out = rig.setup.capture(seq.images(), grayscale=True, blur_sigma_px=0.7, noise=SensorNoise(3000.0, 2.0),
                            gamma=2.2, rng=3)
    decoded = decode_capture(Capture(seq, out.images))
    calib = _calibration(rig)
    tri = triangulate(decoded, calib)
    keep = grid_outlier_mask(tri.points_mm, tri.valid, focal_px=calib.camera.K[0, 0])
    truth = _truth_cam(rig)
    ok = keep & np.isfinite(truth[..., 0]) & np.isfinite(out.projector_xy[..., 0])
    err = np.linalg.norm(tri.points_mm[ok] - truth[ok], axis=1)
    # error model: projector decoding error (median ~0.04 px measured on this rig) times the depth
    # sensitivity dz/dx_p = z^2 / (f_p * baseline): ~400^2 / (309 * 120) = 4.3 mm per projector px
    z = float(np.median(truth[ok][:, 2]))
    sensitivity = z * z / (calib.projector.K[0, 0] * calib.baseline_mm)
    x_err = np.abs(decoded.projector_x - out.projector_xy[..., 0])[ok]
    assert np.median(err) < 1.5 * sensitivity * np.median(x_err) + 1e-3
    assert np.mean(err < 1.0) > 0.99  # outliers removed by the grid filter
    assert keep.sum() > 0.9 * tri.valid.sum()


def test_size_mismatch_and_bad_calibration_files(rig) -> None:  # type: ignore[no-untyped-def]
    decoded = _exact_decoded(rig, ("x", "y"))
    calib = _calibration(rig)
    small = ProCamCalibration(rig.camera.intrinsics.scaled(0.5), rig.projector.intrinsics, calib.projector_from_camera)
    with pytest.raises(CalibrationError, match="calibrated at 160x120") as info:
        triangulate(decoded, small)
    assert "calibrate again" in (info.value.hint or "")
    wrong_projector = ProCamCalibration(rig.camera.intrinsics, rig.projector.intrinsics.scaled(2.0),
                                        calib.projector_from_camera)
    with pytest.raises(CalibrationError, match="patterns are 256x160"):
        triangulate(decoded, wrong_projector)
    again = ProCamCalibration.from_dict(calib.to_dict())
    np.testing.assert_array_equal(again.camera.K, calib.camera.K)
    assert abs(again.baseline_mm - calib.baseline_mm) < 1e-9
    with pytest.raises(InputError, match="missing 'projector'"):
        ProCamCalibration.from_dict({"camera": calib.camera.to_dict()})
    for key, value in (("info", "abc"), ("rms_px", {"camera": "abc"})):
        with pytest.raises(InputError, match="rms_px"):
            ProCamCalibration.from_dict({**calib.to_dict(), key: value})
    with pytest.raises(CalibrationError, match="no depth can be triangulated"):  # exit 8, not 9 at triangulation
        ProCamCalibration.from_dict({**calib.to_dict(), "projector_from_camera": np.eye(4).tolist()})


@pytest.mark.parametrize("axes", [("x", "y"), ("x",)])
def test_chunks_and_threads_do_not_change_the_points(rigs, monkeypatch: pytest.MonkeyPatch,  # type: ignore[no-untyped-def]
                                                     axes: tuple[str, ...]) -> None:
    import asbuilt.scan.structured_light.triangulate as triangulate_module

    rig = rigs.sphere_rig(distortion=True)
    decoded = _exact_decoded(rig, axes)
    calib = _calibration(rig)
    whole = triangulate(decoded, calib, workers=1)
    monkeypatch.setattr(triangulate_module, "_CHUNK", 1000)  # ~20 chunks, the last one short
    chunked = triangulate(decoded, calib, workers=3)
    for name in ("points_mm", "valid", "ray_gap_mm", "angle_rad"):
        np.testing.assert_array_equal(getattr(chunked, name), getattr(whole, name), err_msg=name)
    # the neighbourhood filters in bands of rows (one row of overlap): the same as in one piece
    monkeypatch.setattr(triangulate_module, "_BAND_ROWS", 10_000)
    keep = grid_outlier_mask(whole.points_mm, whole.valid, focal_px=calib.camera.K[0, 0], workers=1)
    cosines = incidence_cosines(whole.points_mm, calib, workers=1)
    monkeypatch.setattr(triangulate_module, "_BAND_ROWS", 7)  # 120 rows: 18 bands, the last one short
    np.testing.assert_array_equal(grid_outlier_mask(whole.points_mm, whole.valid, focal_px=calib.camera.K[0, 0],
                                                    workers=3), keep)
    for banded, single in zip(incidence_cosines(whole.points_mm, calib, workers=3), cosines, strict=True):
        np.testing.assert_array_equal(banded, single)
    assert np.isnan(cosines[0][[0, -1]]).all() and np.isnan(cosines[0][:, [0, -1]]).all()
    pixels = np.random.default_rng(0).uniform(0, 160, size=(250_000, 2))
    np.testing.assert_array_equal(normalize_fast(calib.camera, pixels, workers=3),
                                  normalize_fast(calib.camera, pixels, workers=1))


def test_grid_filter_counts_neighbours_on_both_sides() -> None:
    yy, xx = np.mgrid[0:5, 0:6].astype(np.float64)
    points = np.dstack([xx, yy, np.full(xx.shape, 100.0)])  # 1 mm apart at z = 100: footprint 1 mm at f = 100
    valid = np.ones(xx.shape, dtype=bool)
    valid[2, 3] = False
    points[0, 0, 2] = 130.0  # far from its neighbours
    keep = grid_outlier_mask(points, valid, focal_px=100.0, max_edge_factor=1.5, min_neighbors=8)
    # only interior pixels can have 8 close neighbours; those next to the hole or the far point have fewer
    expected = np.zeros(xx.shape, dtype=bool)
    expected[1:-1, 1:-1] = True
    expected[1:4, 2:5] = False
    expected[1, 1] = False
    np.testing.assert_array_equal(keep, expected)
    assert grid_outlier_mask(points, valid, focal_px=100.0, max_edge_factor=1.5, min_neighbors=3)[0, 1]
