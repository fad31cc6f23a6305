"""Invariances and degenerate inputs: rigid motions, adaptive vs full supersampling, empty scenes, motions."""

from __future__ import annotations

import numpy as np

from asbuilt.frames import Rigid3
from asbuilt.geometry import CameraIntrinsics
from asbuilt.synth import (
    DirectionalLight,
    Material,
    PinholeCamera,
    PointLight,
    Scene,
    SceneObject,
    Table,
    box,
    conveyor,
    l_bracket,
    render_photo,
    turntable,
)

PLAIN = Table(Material(np.array([0.7, 0.7, 0.7])))


def _camera(eye: list[float], target: list[float], size: tuple[int, int] = (160, 120)) -> PinholeCamera:
    return PinholeCamera.look_at(CameraIntrinsics.from_fov(*size, hfov_deg=50, dist=[-0.08, 0.01, 0, 0, 0]),
                                 eye, target)


def test_moving_scene_and_camera_together_changes_nothing() -> None:
    """Turn everything about z and shift it in x, y (the table plane maps onto itself)."""
    motion = Rigid3.from_rotvec([0.0, 0.0, 0.7], [35.0, -20.0, 0.0])
    part = l_bracket()
    pose = Rigid3.from_rotvec([0.0, 0.0, 0.2], [5.0, 5.0, 0.0])
    light = np.array([100.0, -150.0, 500.0])
    camera = _camera([80.0, -160.0, 200.0], [0.0, 0.0, 15.0])
    a = render_photo(Scene((SceneObject.from_part(part, pose, material=Material(np.array([0.3, 0.4, 0.5]),
                                                                                  specular=0.3)),),
                           table=PLAIN, lights=(PointLight(light, 0.7),)), camera, supersample=3)
    moved_camera = PinholeCamera(camera.intrinsics, camera.cam_from_world @ motion.inverse())
    b = render_photo(Scene((SceneObject.from_part(part, motion @ pose, material=Material(np.array([0.3, 0.4, 0.5]),
                                                                                           specular=0.3)),),
                           table=PLAIN, lights=(PointLight(motion.apply(light), 0.7),)), moved_camera, supersample=3)
    np.testing.assert_array_equal(a.truth.object_id, b.truth.object_id)
    hit = a.truth.hit_mask
    np.testing.assert_allclose(b.truth.depth_mm[hit], a.truth.depth_mm[hit], rtol=1e-9)
    np.testing.assert_allclose(b.truth.points_world_mm[hit], motion.apply(a.truth.points_world_mm[hit]), atol=1e-9)
    assert np.abs(b.linear.astype(np.float64) - a.linear).max() < 1e-4


def test_adaptive_supersampling_matches_full_supersampling() -> None:
    scene = Scene((SceneObject.from_part(box(40.0, 30.0, 20.0), Rigid3.from_rotvec([0, 0, 0.4]),
                                         material=Material(np.array([0.2, 0.3, 0.6]))),),
                  table=PLAIN, lights=(DirectionalLight(np.array([0.3, -0.2, 1.0]), 0.6),))
    camera = _camera([50.0, -120.0, 150.0], [0.0, 0.0, 10.0])
    adaptive = render_photo(scene, camera, supersample=4)
    full = render_photo(scene, camera, supersample=4, adaptive=False)
    assert 0 < adaptive.supersampled_pixels < full.supersampled_pixels == 160 * 120
    # flat shading: pixels left at one sample equal the mean of their 16 samples
    assert np.abs(adaptive.linear.astype(np.float64) - full.linear).max() < 1e-6


def test_empty_views_render_the_background() -> None:
    camera = _camera([0.0, 0.0, 100.0], [0.0, 10.0, 200.0])  # looking up, away from the table
    render = render_photo(Scene(background_rgb=np.array([0.1, 0.2, 0.3])), camera)
    assert np.all(render.truth.object_id == -1) and np.isnan(render.truth.depth_mm).all()
    np.testing.assert_allclose(render.linear.reshape(-1, 3), [[0.3, 0.2, 0.1]] * (160 * 120), atol=1e-7)
    assert render.supersampled_pixels == 0
    nothing = render_photo(Scene(table=None, lights=()), _camera([0.0, -100.0, 100.0], [0.0, 0.0, 0.0]))
    assert np.all(nothing.image == 0)


def test_turntable_and_conveyor_frames_carry_their_poses() -> None:
    scene = Scene((SceneObject.from_part(box(30.0, 20.0, 10.0), material=Material(np.array([0.8, 0.2, 0.2]))),),
                  table=PLAIN)
    camera = _camera([0.0, -1.0, 250.0], [0.0, 0.0, 0.0])
    centroids = []
    for pose in turntable(4, sweep_deg=180.0) + conveyor(2, start_mm=-30.0, step_mm=60.0):
        truth = render_photo(scene.with_poses({1: pose}), camera, supersample=1).truth
        np.testing.assert_array_equal(truth.object_poses[1].as_matrix(), pose.as_matrix())
        mask = truth.mask(1)
        assert mask.sum() > 100
        centroids.append(truth.points_world_mm[mask].mean(axis=0))
    np.testing.assert_allclose([c[:2] for c in centroids[:4]], 0.0, atol=0.5)  # turns in place
    assert centroids[5][0] - centroids[4][0] > 55.0  # carried along +x
