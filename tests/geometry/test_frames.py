"""Rigid3: composition order, inverse, matrix round trips, look_at, validation."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt import InvalidValueError, Rigid3
from asbuilt.testing import assert_transform_close


def test_compose_reads_right_to_left(rng: np.random.Generator) -> None:
    c_from_b = Rigid3.random(rng)
    b_from_a = Rigid3.random(rng)
    points_a = rng.normal(size=(50, 3)) * 100
    c_from_a = c_from_b @ b_from_a
    np.testing.assert_allclose(c_from_a.apply(points_a), c_from_b.apply(b_from_a.apply(points_a)), atol=1e-9)
    np.testing.assert_allclose(c_from_a.as_matrix(), c_from_b.as_matrix() @ b_from_a.as_matrix(), atol=1e-12)


def test_inverse_and_matrix_round_trip(rng: np.random.Generator) -> None:
    b_from_a = Rigid3.random(rng, max_translation_mm=500)
    assert_transform_close(b_from_a @ b_from_a.inverse(), Rigid3.identity(), atol_mm=1e-9, atol_rad=1e-12)
    assert_transform_close(Rigid3.from_matrix(b_from_a.as_matrix()), b_from_a, atol_mm=0, atol_rad=0)
    assert_transform_close(Rigid3.from_matrix(b_from_a.to_list()), b_from_a, atol_mm=0, atol_rad=0)


def test_normals_rotate_without_translation(rng: np.random.Generator) -> None:
    b_from_a = Rigid3.random(rng)
    normals = rng.normal(size=(10, 3))
    np.testing.assert_allclose(b_from_a.apply_vectors(normals), normals @ b_from_a.rotation.T)


def test_angle_of_rotvec() -> None:
    assert Rigid3.from_rotvec([0.0, 0.0, 0.3]).angle_rad == pytest.approx(0.3, abs=1e-15)


def test_look_at_puts_target_on_optical_axis() -> None:
    eye = np.array([100.0, -400.0, 300.0])
    cam_from_world = Rigid3.look_at(eye, [10.0, 20.0, 0.0])
    target_cam = cam_from_world.apply([10.0, 20.0, 0.0])
    np.testing.assert_allclose(target_cam[:2], 0.0, atol=1e-12)
    assert target_cam[2] == pytest.approx(np.linalg.norm(eye - [10.0, 20.0, 0.0]))
    # world up (+z) appears upwards in the image: a point above the target has smaller image y
    above = cam_from_world.apply([10.0, 20.0, 50.0])
    assert above[1] / above[2] < 0
    np.testing.assert_allclose(cam_from_world.inverse().translation_mm, eye, atol=1e-12)


def test_look_at_rejects_degenerate_up() -> None:
    with pytest.raises(InvalidValueError, match="parallel"):
        Rigid3.look_at([0, 0, 100], [0, 0, 0], up=(0, 0, 1))


@pytest.mark.parametrize(
    ("rotation", "message"),
    [
        (np.diag([1.0, 1.0, -1.0]), "not a proper rotation"),
        (np.eye(3) * 2.0, "not a proper rotation"),
        (np.eye(2), r"expected shape \(3, 3\), got \(2, 2\)"),
    ],
)
def test_rejects_non_rigid(rotation: np.ndarray, message: str) -> None:
    with pytest.raises(InvalidValueError, match=message):
        Rigid3(rotation, np.zeros(3))


def test_rejects_bad_homogeneous_row() -> None:
    m = np.eye(4)
    m[3, 0] = 1.0
    with pytest.raises(InvalidValueError, match="last row"):
        Rigid3.from_matrix(m)


def test_apply_checks_shape() -> None:
    with pytest.raises(InvalidValueError, match=r"\(N, 3\)"):
        Rigid3.identity().apply(np.zeros((4, 2)))
