"""Ray generation: exact pinhole + Brown–Conrady geometry."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.frames import Rigid3
from asbuilt.geometry import CameraIntrinsics
from asbuilt.synth import PinholeCamera, pixel_grid

DISTORTIONS = {
    "none": [],
    "brown5": [-0.21, 0.09, 0.0012, -0.0008, -0.02],
    "rational8": [-0.3, 0.12, 0.001, 0.0005, -0.01, 0.05, -0.02, 0.004],
}


@pytest.mark.parametrize("name", DISTORTIONS)
def test_rays_round_trip_to_their_pixels(name: str, rng: np.random.Generator) -> None:
    intr = CameraIntrinsics.from_fov(640, 480, hfov_deg=70, dist=DISTORTIONS[name])
    cam = PinholeCamera(intr, Rigid3.random(rng))
    pixels = np.vstack([pixel_grid(640, 480)[::97], rng.uniform([-0.5, -0.5], [639.5, 479.5], (500, 2)),
                        [[-0.5, -0.5], [639.5, 479.5], [0, 479], [639, 0]]])
    rays = cam.rays_cam(pixels)
    assert np.all(rays[:, 2] == 1.0)
    np.testing.assert_allclose(intr.project(rays), pixels, rtol=0, atol=1e-9)
    # the same through the world frame, with rays scaled to any depth
    origin, directions = cam.rays_world(pixels)
    depth = rng.uniform(50.0, 5000.0, len(pixels))
    world = origin + depth[:, None] * directions
    np.testing.assert_allclose(cam.project(world), pixels, rtol=0, atol=1e-9)
    np.testing.assert_allclose(cam.depth_of(world), depth, rtol=1e-12)


@pytest.mark.parametrize("name", DISTORTIONS)
def test_normalized_matches_camera_intrinsics(name: str, rng: np.random.Generator) -> None:
    intr = CameraIntrinsics.from_fov(320, 240, hfov_deg=60, dist=DISTORTIONS[name])
    cam = PinholeCamera(intr, Rigid3.identity())
    pixels = rng.uniform([0, 0], [319, 239], (300, 2))
    np.testing.assert_allclose(cam.normalized(pixels), intr.normalize_pixels(pixels), rtol=0, atol=1e-12)


def test_camera_pose_and_json() -> None:
    intr = CameraIntrinsics.from_fov(160, 120, hfov_deg=50, dist=[-0.1, 0.01, 0, 0, 0])
    cam = PinholeCamera.look_at(intr, [100.0, -200.0, 300.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(cam.center_world_mm, [100.0, -200.0, 300.0], atol=1e-12)
    centre = cam.project([[0.0, 0.0, 0.0]])[0]
    np.testing.assert_allclose(centre, intr.K[:2, 2], atol=1e-9)
    back = PinholeCamera.from_dict(cam.to_dict())
    np.testing.assert_array_equal(back.intrinsics.K, cam.intrinsics.K)
    np.testing.assert_array_equal(back.cam_from_world.as_matrix(), cam.cam_from_world.as_matrix())
    assert set(cam.to_dict()) == {"K", "dist", "size", "cam_from_world"}


def test_pixel_grid_order() -> None:
    g = pixel_grid(3, 2)
    np.testing.assert_array_equal(g, [[0, 0], [1, 0], [2, 0], [0, 1], [1, 1], [2, 1]])
    np.testing.assert_array_equal(pixel_grid(3, 4, slice(2, 3)), [[0, 2], [1, 2], [2, 2]])
