"""Structured-light captures: projector coordinates, shadows, pattern sampling, reuse of the ray cast."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.errors import InvalidValueError
from asbuilt.frames import Rigid3
from asbuilt.geometry import CameraIntrinsics
from asbuilt.synth import (
    Material,
    PinholeCamera,
    Scene,
    SceneObject,
    Table,
    box,
    pixel_grid,
    prepare_capture,
    render_projector_capture,
)
from asbuilt.synth.raycast import TABLE_ID

GREY = Material(np.array([0.5, 0.5, 0.5]))


def _rig(camera_dist: list[float] | None = None,
         projector_hfov_deg: float = 70.0) -> tuple[PinholeCamera, PinholeCamera]:
    camera = PinholeCamera.look_at(CameraIntrinsics.from_fov(160, 120, hfov_deg=50, dist=camera_dist or []),
                                   [0.0, -120.0, 400.0], [0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0])
    projector = PinholeCamera.look_at(CameraIntrinsics.from_fov(128, 96, hfov_deg=projector_hfov_deg),
                                      [150.0, -100.0, 380.0], [10.0, 0.0, 0.0], up=[0.0, 1.0, 0.0])
    return camera, projector


def _plane_homography(camera: PinholeCamera) -> np.ndarray:
    """H mapping table points (x, y, 1) to the camera's homogeneous pixels: K [r1 r2 t]."""
    R, t = camera.cam_from_world.rotation, camera.cam_from_world.translation_mm
    return camera.intrinsics.K @ np.column_stack([R[:, 0], R[:, 1], t])


def test_projector_coordinates_of_a_plane_follow_the_homography() -> None:
    camera, projector = _rig(projector_hfov_deg=40.0)
    setup = prepare_capture(Scene(table=Table(GREY)), camera, projector)
    H = _plane_homography(projector) @ np.linalg.inv(_plane_homography(camera))  # camera pixel -> projector pixel
    pixels = pixel_grid(160, 120)
    q = np.column_stack([pixels, np.ones(len(pixels))]) @ H.T
    expected = (q[:, :2] / q[:, 2:]).reshape(120, 160, 2)
    inside = ((expected[..., 0] >= -0.5) & (expected[..., 0] <= 127.5) & (expected[..., 1] >= -0.5)
              & (expected[..., 1] <= 95.5))
    assert inside.sum() > 5000 and (~inside).sum() > 100
    np.testing.assert_array_equal(setup.lit_mask, inside)
    assert np.abs(setup.projector_xy[inside] - expected[inside]).max() <= 1e-6
    assert np.isnan(setup.projector_xy[~inside]).all()
    assert not setup.shadow_mask.any()


def test_shadowed_pixels_are_unlit() -> None:
    """Table points hidden from the projector by a box: the segment to the projector's centre crosses it."""
    camera, projector = _rig([-0.05, 0.01, 0.0, 0.0, 0.0])
    part = box(50.0, 40.0, 40.0)
    scene = Scene((SceneObject.from_part(part, Rigid3(np.eye(3), np.array([-10.0, 10.0, 0.0])), material=GREY),),
                  table=Table(GREY))
    capture = render_projector_capture(scene, camera, projector, [np.full((96, 128), 255, np.uint8)], ambient=0.1,
                                       gain=0.8, supersample=1)
    truth = capture.truth
    table = truth.object_id == TABLE_ID
    p = truth.points_world_mm[table]
    centre = projector.center_world_mm

    def crosses(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        d = centre - p
        t0, t1 = (lo - p) / d, (hi - p) / d
        enter, leave = np.minimum(t0, t1).max(axis=1), np.maximum(t0, t1).min(axis=1)
        return (enter < leave) & (leave > 0.0) & (enter < 1.0)

    lo, hi = np.array([-35.0, -10.0, 0.0]), np.array([15.0, 30.0, 40.0])
    inner, outer = crosses(lo + 0.5, hi - 0.5), crosses(lo - 0.5, hi + 0.5)
    in_frustum = capture.lit_mask[table] | capture.shadow_mask[table]
    assert (inner & in_frustum).sum() > 100
    assert not capture.lit_mask[table][inner].any()
    assert capture.shadow_mask[table][inner & in_frustum].all()
    assert capture.lit_mask[table][~outer & in_frustum].all()
    assert np.isnan(capture.projector_xy[table][inner]).all()
    # under a white pattern a shadowed pixel gets the ambient light only: 0.5 * 0.1 -> 12.75 / 255
    image = capture.images[0]
    assert image.shape == (120, 160, 3) and image.dtype == np.uint8
    assert np.all(image[..., 1][table][inner & in_frustum] == 13)
    assert image[..., 1][table][~outer & in_frustum].min() > 50


def test_pattern_is_sampled_bilinearly_at_the_exact_projector_pixel() -> None:
    camera, projector = _rig()
    setup = prepare_capture(Scene(table=Table(GREY)), camera, projector, supersample=1)
    ramp = np.tile(np.arange(128, dtype=np.float64) / 127.0, (96, 1))  # linear in x: bilinear is exact
    linear = setup.linear(ramp, ambient=0.1, gain=0.8)
    lit = setup.lit_mask
    x = np.clip(setup.projector_xy[..., 0], 0.0, 127.0)
    to_projector = projector.center_world_mm - setup.truth.points_world_mm
    cos = to_projector[..., 2] / np.linalg.norm(to_projector, axis=2)  # the table's normal is +z
    expected = 0.5 * (0.1 + 0.8 * cos * x / 127.0)
    np.testing.assert_allclose(linear[..., 1][lit], expected[lit], rtol=1e-6)
    np.testing.assert_allclose(linear[..., 1][~lit], 0.05, rtol=1e-12)


def test_one_ray_cast_serves_a_whole_sequence(rng: np.random.Generator) -> None:
    camera, projector = _rig()
    scene = Scene((SceneObject.from_part(box(40.0, 40.0, 20.0), material=GREY),), table=Table(GREY))
    setup = prepare_capture(scene, camera, projector, supersample=3)
    assert setup.supersampled_pixels > 0 and setup.samples > 160 * 120
    stripes = [np.where((np.arange(128) // p) % 2 == 0, 255, 0).astype(np.uint8)[None, :].repeat(96, 0)
               for p in (4, 8, 16, 32)]
    capture = setup.capture(stripes, grayscale=True, rng=rng)
    assert len(capture.images) == 4 and all(im.shape == (120, 160) for im in capture.images)
    assert len({im.tobytes() for im in capture.images}) == 4
    direct = render_projector_capture(scene, camera, projector, stripes, grayscale=True, supersample=3, rng=1)
    np.testing.assert_array_equal(direct.images[2], setup.render(stripes[2], grayscale=True, rng=2))
    colour = setup.render(np.dstack([np.zeros((96, 128)), np.zeros((96, 128)), np.ones((96, 128))]))  # BGR: red
    assert colour[..., 2].max() > 100 and colour[..., 0].max() < 10
    with pytest.raises(InvalidValueError):
        setup.render(np.zeros((10, 10), np.uint8))
