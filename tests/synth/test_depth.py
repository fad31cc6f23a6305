"""Depth rendering: sigma = k z^2 noise, invalid edges and grazing angles, quantisation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asbuilt.errors import InvalidValueError
from asbuilt.frames import Rigid3
from asbuilt.geometry import CameraIntrinsics
from asbuilt.synth import DepthNoise, PinholeCamera, Scene, SceneObject, box, render_depth


def _down_camera(height_mm: float, width: int = 160, rows: int = 120) -> PinholeCamera:
    intr = CameraIntrinsics.from_fov(width, rows, hfov_deg=50)
    return PinholeCamera.look_at(intr, [0.0, 0.0, height_mm], [0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0])


def test_noise_follows_k_z_squared(rng: np.random.Generator) -> None:
    """On planes at 400 and 800 mm the depth error's spread is k z^2 with k = 2e-6 /mm (0.32 and 1.28 mm).

    The relative standard error of a standard deviation estimated from N independent samples is
    1 / sqrt(2 N); N = 19200 pixels, so 5 standard errors is 2.6 %. Quantisation (0.02 mm steps) adds
    a variance of 0.02^2 / 12, 0.03 % of the smaller sigma^2. The mean error is within 5 sigma / sqrt(N).
    """
    k = 2e-6
    noise = DepthNoise(sigma_coeff_per_mm=k, depth_scale_mm=0.02, edge_jump_mm=10.0)
    for z in (400.0, 800.0):
        render = render_depth(Scene(), _down_camera(z), noise=noise, color=False, rng=rng)
        assert render.valid.all()
        error = render.depth_mm - render.truth.depth_mm
        n = error.size
        sigma = k * z * z
        assert abs(error.std() / sigma - 1.0) < 5.0 / math.sqrt(2.0 * n)
        assert abs(error.mean()) < 5.0 * sigma / math.sqrt(n)
        np.testing.assert_allclose(render.depth_raw * 0.02, render.depth_mm, rtol=0, atol=1e-9)


def test_exact_depth_without_noise() -> None:
    render = render_depth(Scene(), _down_camera(500.0), noise=None, color=False)
    np.testing.assert_allclose(render.depth_mm, 500.0, rtol=1e-12)
    assert render.depth_raw.dtype == np.uint16 and np.all(render.depth_raw == 500)


def test_invalid_at_depth_edges_and_grazing_angles(rng: np.random.Generator) -> None:
    scene = Scene((SceneObject.from_part(box(60.0, 60.0, 40.0), Rigid3.from_rotvec([0, 0, 0.3])),))
    intr = CameraIntrinsics.from_fov(200, 150, hfov_deg=60)
    camera = PinholeCamera.look_at(intr, [0.0, -260.0, 300.0], [0.0, 0.0, 20.0])
    render = render_depth(scene, camera, noise=DepthNoise(sigma_coeff_per_mm=1e-6, grazing_deg=70.0), rng=rng)
    truth = render.truth
    # every pixel on the box's outline against the table (a depth jump > 2 mm + 2 %) is invalid
    oid = truth.object_id
    boundary = np.zeros_like(render.valid)
    boundary[:, :-1] |= (oid[:, :-1] == 1) & (oid[:, 1:] == 0) & (np.abs(np.diff(truth.depth_mm, axis=1)) > 20.0)
    boundary[:-1, :] |= (oid[:-1, :] == 1) & (oid[1:, :] == 0) & (np.abs(np.diff(truth.depth_mm, axis=0)) > 20.0)
    assert boundary.sum() > 20
    assert not render.valid[boundary].any()
    assert render.edge_mask[boundary].all()
    # grazing: the angle between line of sight and normal exceeds 70 degrees exactly where flagged
    sight = truth.points_world_mm - camera.center_world_mm
    cos = np.abs(np.einsum("ijk,ijk->ij", sight, truth.normals_world)) / np.linalg.norm(sight, axis=2)
    hit = truth.hit_mask
    np.testing.assert_array_equal(render.grazing_mask[hit], cos[hit] < math.cos(math.radians(70.0)))
    assert render.grazing_mask.sum() > 10
    assert not render.valid[render.grazing_mask].any()
    interior = hit & ~render.edge_mask & ~render.grazing_mask
    assert render.valid[interior].all()
    assert render.color is not None and render.color.image.shape == (150, 200, 3)
    np.testing.assert_array_equal(render.color.truth.depth_mm, truth.depth_mm)


def test_disparity_quantisation(rng: np.random.Generator) -> None:
    noise = DepthNoise(sigma_coeff_per_mm=0.0, disparity_step_px=0.125, baseline_mm=50.0, depth_scale_mm=0.02)
    scene = Scene((SceneObject.from_part(box(100.0, 100.0, 37.3)),))
    camera = _down_camera(700.0)
    render = render_depth(scene, camera, noise=noise, color=False, rng=rng)
    fb = camera.intrinsics.K[0, 0] * 50.0
    d = fb / render.depth_mm[render.valid]
    steps = d / 0.125
    assert render.valid.mean() > 0.9
    np.testing.assert_allclose(steps, np.round(steps), atol=2e-3)  # the 0.02 mm depth units blur it slightly
    assert np.abs(render.depth_mm - render.truth.depth_mm)[render.valid].max() <= 0.5 * 0.125 * 700.0**2 / fb * 1.01


def test_dropout_and_bad_parameters(rng: np.random.Generator) -> None:
    render = render_depth(Scene(), _down_camera(400.0), noise=DepthNoise(dropout=0.25), color=False, rng=rng)
    n = render.valid.size
    assert abs((~render.valid).mean() - 0.25) < 5.0 * math.sqrt(0.25 * 0.75 / n)
    with pytest.raises(InvalidValueError):
        DepthNoise(grazing_deg=0.0)
    with pytest.raises(InvalidValueError):
        DepthNoise(depth_scale_mm=-1.0)
