"""CameraIntrinsics: projection against OpenCV, distortion round trips, validation messages."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from asbuilt import CameraIntrinsics, InvalidValueError

DIST = [0.12, -0.08, 0.0015, -0.001, 0.02]


def _camera(dist: list[float] = DIST) -> CameraIntrinsics:
    return CameraIntrinsics.from_fov(1920, 1200, hfov_deg=55.0, dist=dist)


def _points(rng: np.random.Generator, n: int = 2000) -> np.ndarray:
    return rng.uniform([-150, -100, 300], [150, 100, 700], (n, 3))


def test_project_matches_opencv(rng: np.random.Generator) -> None:
    cam = _camera()
    points = _points(rng)
    expected, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), cam.K, cam.dist)
    np.testing.assert_allclose(cam.project(points), expected.reshape(-1, 2), atol=1e-9)


def test_rational_model_matches_opencv(rng: np.random.Generator) -> None:
    cam = CameraIntrinsics.from_fov(640, 480, hfov_deg=70.0, dist=[0.2, -0.1, 0.001, 0.002, 0.01, 0.05, -0.02, 0.01])
    points = _points(rng)
    expected, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), cam.K, cam.dist)
    np.testing.assert_allclose(cam.project(points), expected.reshape(-1, 2), atol=1e-9)


@pytest.mark.parametrize("dist", [[], DIST])
def test_unproject_round_trip(rng: np.random.Generator, dist: list[float]) -> None:
    cam = _camera(dist)
    points = _points(rng)
    pixels = cam.project(points)
    np.testing.assert_allclose(cam.unproject(pixels, points[:, 2]), points, atol=1e-9 * 700)
    rays = cam.unproject(pixels)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(cam.project(rays * 500.0), pixels, atol=1e-9)


def test_undistort_points_is_ideal_projection(rng: np.random.Generator) -> None:
    cam = _camera()
    ideal = CameraIntrinsics(cam.K, [], cam.width, cam.height)
    points = _points(rng)
    np.testing.assert_allclose(cam.undistort_points(cam.project(points)), ideal.project(points), atol=1e-8)


def test_points_behind_camera_project_to_nan() -> None:
    px = _camera().project([[0.0, 0.0, -10.0], [0.0, 0.0, 0.0], [1.0, 2.0, 100.0]])
    assert np.isnan(px[:2]).all() and np.isfinite(px[2]).all()


def test_principal_point_is_pixel_centre_convention() -> None:
    cam = CameraIntrinsics.from_fov(640, 480, hfov_deg=60.0)
    np.testing.assert_allclose(cam.project([[0.0, 0.0, 100.0]]), [[319.5, 239.5]])
    doubled = cam.scaled(2.0)
    # the optical axis hits the same physical spot: the centre of a 1280x960 image
    np.testing.assert_allclose(doubled.project([[0.0, 0.0, 100.0]]), [[639.5, 479.5]])


def test_dict_round_trip() -> None:
    cam = _camera()
    again = CameraIntrinsics.from_dict(cam.to_dict())
    np.testing.assert_array_equal(again.K, cam.K)
    np.testing.assert_array_equal(again.dist, cam.dist)
    assert again.size == (1920, 1200)


def test_arrays_are_read_only() -> None:
    cam = _camera()
    with pytest.raises(ValueError, match="read-only"):
        cam.K[0, 0] = 1.0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"K": np.eye(2)}, r"CameraIntrinsics\.K: expected shape \(3, 3\), got \(2, 2\)"),
        ({"dist": [0.1, 0.2, 0.3]}, "expected 0, 4, 5 or 8 coefficients, got 3"),
        ({"K": [[-1, 0, 0], [0, 1, 0], [0, 0, 1]]}, "fx, fy > 0"),
        ({"K": [[np.nan, 0, 0], [0, 1, 0], [0, 0, 1]]}, "non-finite"),
        ({"width": 0}, "image size must be positive"),
    ],
)
def test_validation_names_field_and_shapes(kwargs: dict[str, object], message: str) -> None:
    base: dict[str, object] = {"K": np.diag([500.0, 500.0, 1.0]), "dist": [], "width": 640, "height": 480}
    base.update(kwargs)
    with pytest.raises(InvalidValueError, match=message):
        CameraIntrinsics(**base)  # type: ignore[arg-type]
