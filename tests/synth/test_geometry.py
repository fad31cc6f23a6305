"""Rendered geometry against pinhole maths: points land on their pixels, planes render exact depth."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.frames import Rigid3
from asbuilt.geometry import CameraIntrinsics
from asbuilt.synth import (
    ArucoMarker,
    Material,
    PinholeCamera,
    Scene,
    SceneObject,
    SceneRaycaster,
    Table,
    box,
    pixel_grid,
    render_photo,
    sphere,
    table_pose,
)
from asbuilt.synth.raycast import BACKGROUND_ID, TABLE_ID

DIST = [-0.18, 0.06, 0.0011, -0.0007, -0.01]


def _box_scene() -> Scene:
    part = box(60.0, 40.0, 25.0)
    pose = Rigid3.from_rotvec([0.0, 0.0, 0.3], [5.0, -3.0, 0.0])
    return Scene((SceneObject.from_part(part, pose, material=Material(np.array([0.6, 0.3, 0.2]))),),
                 markers=(ArucoMarker(7, 30.0, table_pose(-70.0, 40.0, 0.2)),))


@pytest.mark.parametrize("dist", [[], DIST], ids=["pinhole", "distorted"])
def test_plane_at_known_distance_renders_exact_depth(dist: list[float], rng: np.random.Generator) -> None:
    height = 437.25
    intr = CameraIntrinsics.from_fov(160, 120, hfov_deg=60, dist=dist)
    cam = PinholeCamera.look_at(intr, [12.5, -7.0, height], [12.5, -7.0, 0.0], up=[0.0, 1.0, 0.0])
    render = render_photo(Scene(table=Table(Material(np.array([0.5, 0.5, 0.5])))), cam, supersample=1)
    depth = render.truth.depth_mm
    assert np.isfinite(depth).all()
    assert np.abs(depth / height - 1.0).max() <= 1e-9
    assert np.all(render.truth.object_id == TABLE_ID)
    np.testing.assert_allclose(render.truth.points_world_mm[..., 2], 0.0, atol=1e-9)
    np.testing.assert_allclose(render.truth.normals_world.reshape(-1, 3), [[0.0, 0.0, 1.0]] * depth.size)


@pytest.mark.parametrize("dist", [[], DIST], ids=["pinhole", "distorted"])
def test_rendered_points_project_to_their_pixel_centres(dist: list[float], rng: np.random.Generator) -> None:
    intr = CameraIntrinsics.from_fov(200, 150, hfov_deg=55, dist=dist)
    cam = PinholeCamera.look_at(intr, [120.0, -180.0, 260.0], [0.0, 0.0, 10.0])
    truth = render_photo(_box_scene(), cam, supersample=1).truth
    hit = truth.hit_mask
    assert (truth.object_id == 1).sum() > 1000 and (truth.object_id == TABLE_ID).sum() > 1000
    pixels = pixel_grid(200, 150).reshape(150, 200, 2)[hit]
    projected = cam.project(truth.points_world_mm[hit])
    assert np.abs(projected - pixels).max() <= 1e-6
    # depth is the camera-frame z of the point
    np.testing.assert_allclose(cam.depth_of(truth.points_world_mm[hit]), truth.depth_mm[hit], rtol=1e-12)
    # the box's hits lie exactly on its faces (float64 refinement of Open3D's float32 hits)
    part_pose = _box_scene().objects[0].world_from_object
    local = part_pose.inverse().apply(truth.points_world_mm[truth.object_id == 1])
    on_face = np.minimum.reduce([np.abs(np.abs(local[:, 0]) - 30.0), np.abs(np.abs(local[:, 1]) - 20.0),
                                 np.abs(local[:, 2] - 25.0)])
    assert on_face.max() <= 1e-9


@pytest.mark.parametrize("dist", [[], DIST], ids=["pinhole", "distorted"])
def test_known_points_land_at_their_projected_pixels(dist: list[float]) -> None:
    """A marker corner on the table and a sphere vertex facing the camera, hit through their projections."""
    intr = CameraIntrinsics.from_fov(320, 240, hfov_deg=60, dist=dist)
    cam = PinholeCamera.look_at(intr, [40.0, -150.0, 300.0], [0.0, 0.0, 0.0])
    ball = sphere(60.0, subdivisions=4)
    scene = Scene((SceneObject.from_part(ball, Rigid3(np.eye(3), np.array([-30.0, 20.0, 0.0]))),),
                  markers=(ArucoMarker(3, 40.0, table_pose(50.0, 30.0, -0.4)),))
    corners = np.asarray(scene.markers_truth()[0]["corners_world_mm"])
    vertices = scene.objects[0].world_from_object.apply(ball.mesh.vertices_mm)
    facing = vertices[(vertices - (-30.0, 20.0, 30.0)) @ (cam.center_world_mm - (-30.0, 20.0, 30.0)) > 0.8 * 30.0 *
                      np.linalg.norm(cam.center_world_mm - (-30.0, 20.0, 30.0))][:25]
    raycaster = SceneRaycaster(scene)
    for points, expected_id in ((corners, TABLE_ID), (facing, 1)):
        pixels = cam.project(points)
        origin, directions = cam.rays_world(pixels)
        hits = raycaster.cast(origin, directions)
        assert np.all(hits.object_id == expected_id)
        np.testing.assert_allclose(hits.points_world_mm, points, rtol=0, atol=1e-8)
        np.testing.assert_allclose(hits.t, cam.depth_of(points), rtol=1e-12)


def test_misses_and_occlusion() -> None:
    scene = Scene((SceneObject.from_part(box(20.0, 20.0, 20.0)),), table=Table(half_size_mm=np.array([100.0, 100.0])))
    rc = SceneRaycaster(scene)
    hits = rc.cast([0.0, 0.0, 100.0], [[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.5, 0.0, -1.0], [5.0, 0.0, -1.0]])
    np.testing.assert_array_equal(hits.object_id, [1, BACKGROUND_ID, TABLE_ID, BACKGROUND_ID])
    np.testing.assert_allclose(hits.t[[0, 2]], [80.0, 100.0], rtol=1e-12)
    assert np.isnan(hits.points_world_mm[1]).all() and hits.t[1] == np.inf
    # a segment through the box is blocked, one beside it is not; the table blocks a segment below it
    starts = np.array([[-50.0, 0.0, 10.0], [-50.0, 50.0, 10.0], [-50.0, 50.0, 10.0]])
    ends = np.array([[50.0, 0.0, 10.0], [50.0, 50.0, 10.0], [50.0, 50.0, -10.0]])
    np.testing.assert_array_equal(rc.occluded(starts, ends - starts, t_max=1.0), [True, False, True])
