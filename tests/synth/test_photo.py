"""Photo rendering: unbiased anti-aliased edges, shadows, sensor effects, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asbuilt.errors import InvalidValueError
from asbuilt.frames import Rigid3
from asbuilt.geometry import CameraIntrinsics
from asbuilt.synth import (
    DirectionalLight,
    Material,
    PaperSheet,
    PinholeCamera,
    PointLight,
    Scene,
    SceneObject,
    SensorNoise,
    Table,
    box,
    render_photo,
    table_pose,
)
from asbuilt.synth.raycast import TABLE_ID
from asbuilt.synth.shading import Tracer

WHITE = np.array([0.8, 0.8, 0.8])
DARK = np.array([0.05, 0.05, 0.05])
SUN = (DirectionalLight(np.array([0.0, 0.0, 1.0]), 0.7),)


def _top_camera(width: int = 320, height: int = 240) -> PinholeCamera:
    intr = CameraIntrinsics.from_fov(width, height, hfov_deg=40)
    return PinholeCamera.look_at(intr, [0.3, -0.2, 300.0], [0.3, -0.2, 0.0], up=[0.0, 1.0, 0.0])


def _edge_offset_px(image: np.ndarray, p_top: np.ndarray, p_bottom: np.ndarray) -> tuple[float, int]:
    """Largest distance (px) between the true edge line and the line fitted to the rows' 50 % crossings."""
    slope = (p_bottom[0] - p_top[0]) / (p_bottom[1] - p_top[1])
    intercept = p_top[0] - slope * p_top[1]
    rows = np.arange(math.ceil(min(p_top[1], p_bottom[1])) + 8, math.floor(max(p_top[1], p_bottom[1])) - 8)
    expected = slope * rows + intercept
    bright = float(np.median(image[rows, np.round(expected).astype(int) - 15]))
    dark = float(np.median(image[rows, np.round(expected).astype(int) + 15]))
    level = 0.5 * (bright + dark)
    found = []
    for y, x_true in zip(rows, expected, strict=True):
        x0 = round(x_true) - 5
        s = image[y, x0:x0 + 11] - level
        i = np.flatnonzero(np.sign(s[:-1]) != np.sign(s[1:]))
        assert i.size == 1, f"row {y}: no single crossing"
        found.append((x0 + i[0] + s[i[0]] / (s[i[0]] - s[i[0] + 1]), y))
    xy = np.asarray(found)
    fit = np.polyfit(xy[:, 1], xy[:, 0], 1)
    offset = np.abs(np.polyval(fit, rows) - expected).max() * math.cos(math.atan(slope))
    return float(offset), len(rows)


@pytest.mark.parametrize("kind", ["printed", "geometric"])
@pytest.mark.parametrize("blur", [0.0, 0.7])
@pytest.mark.parametrize("angle_deg", [4.0, 7.0])
def test_supersampled_edges_are_unbiased(kind: str, blur: float, angle_deg: float) -> None:
    """A slanted straight edge is located at its true position within 0.02 px.

    Dark on a white table seen from straight above (no distortion, linear response, no noise): a
    printed dark square, or the top face of a dark box (its sides are hidden from this camera).
    The 50 % crossing of each row (linear interpolation) wobbles by up to ~0.2 px with the edge's
    phase; a line fitted over ~100 rows must match the true edge to 0.02 px everywhere along it.
    """
    pose = table_pose(0.0, 0.0, math.radians(angle_deg))
    if kind == "printed":
        scene = Scene(table=Table(Material(WHITE)), markers=(PaperSheet((80.0, 80.0), pose, rgb=DARK),),
                      lights=SUN, ambient=0.3)
        z = 0.0
    else:
        scene = Scene((SceneObject.from_part(box(80.0, 80.0, 20.0), pose, material=Material(DARK)),),
                      table=Table(Material(WHITE)), lights=SUN, ambient=0.3)
        z = 20.0
    camera = _top_camera()
    render = render_photo(scene, camera, supersample=8, blur_sigma_px=blur)
    left_edge = pose.apply(np.array([[-40.0, 40.0, z], [-40.0, -40.0, z]]))
    top, bottom = camera.project(left_edge)
    offset, rows = _edge_offset_px(render.linear[..., 1].astype(np.float64), top, bottom)
    assert rows > 90
    assert offset <= 0.02
    assert 0 < render.supersampled_pixels < 0.05 * camera.width * camera.height


def test_edges_without_supersampling_are_not_located_as_well() -> None:
    """The edge test above has teeth: one sample per pixel misplaces the same edge by more."""
    pose = table_pose(0.0, 0.0, math.radians(4.0))
    scene = Scene(table=Table(Material(WHITE)), markers=(PaperSheet((80.0, 80.0), pose, rgb=DARK),), lights=SUN)
    camera = _top_camera()
    render = render_photo(scene, camera, supersample=1)
    top, bottom = camera.project(pose.apply(np.array([[-40.0, 40.0, 0.0], [-40.0, -40.0, 0.0]])))
    offset, _ = _edge_offset_px(render.linear[..., 1].astype(np.float64), top, bottom)
    assert offset > 0.03


def _segment_hits_box(p: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N,) bool: the segments p -> q (N, 3) cross the axis-aligned box [lo, hi] (slab test)."""
    d = q - p
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (lo - p) / d
        t1 = (hi - p) / d
    enter = np.nanmax(np.minimum(t0, t1), axis=1)
    leave = np.nanmin(np.maximum(t0, t1), axis=1)
    return (enter < leave) & (leave > 0.0) & (enter < 1.0)


def test_shadow_where_the_light_is_occluded() -> None:
    light = np.array([-200.0, 0.0, 300.0])
    part = box(40.0, 40.0, 40.0)
    scene = Scene((SceneObject.from_part(part, Rigid3(np.eye(3), np.array([30.0, 0.0, 0.0]))),),
                  table=Table(Material(WHITE)), lights=(PointLight(light, 0.7),), ambient=0.2)
    intr = CameraIntrinsics.from_fov(240, 180, hfov_deg=60)
    camera = PinholeCamera.look_at(intr, [30.0, -250.0, 350.0], [50.0, 0.0, 0.0])
    render = render_photo(scene, camera, supersample=1)
    truth = render.truth
    # table points whose segment to the light crosses the box, away from the shadow's outline
    table = truth.object_id == TABLE_ID
    p = truth.points_world_mm[table]
    q = np.broadcast_to(light, p.shape)
    lo, hi = np.array([10.0, -20.0, 0.0]), np.array([50.0, 20.0, 40.0])
    inner = _segment_hits_box(p, q, lo + 0.5, hi - 0.5)
    outer = _segment_hits_box(p, q, lo - 0.5, hi + 0.5)
    assert inner.sum() > 300 and (~outer).sum() > 3000
    lit = truth.lit_by[table] > 0
    assert not lit[inner].any()
    assert lit[~outer].all()
    np.testing.assert_array_equal(truth.shadow_mask[table], ~lit)
    # shadowed table points get the ambient light only: 0.8 * 0.2 = 0.16
    values = render.linear[..., 1][table]
    np.testing.assert_allclose(values[inner], 0.16, atol=1e-6)
    assert values[~outer].min() > 0.3


def test_same_seed_same_bytes_and_options(rng: np.random.Generator) -> None:
    scene = Scene((SceneObject.from_part(box(30.0, 20.0, 10.0), material=Material(np.array([0.4, 0.5, 0.6]),
                                                                                    specular=0.5,
                                                                                    texture="speckle",
                                                                                    texture_scale_mm=2.0)),))
    camera = PinholeCamera.look_at(CameraIntrinsics.from_fov(160, 120, hfov_deg=50, dist=[-0.1, 0.02, 0, 0, 0]),
                                   [40.0, -60.0, 120.0], [0.0, 0.0, 5.0])
    options = {"blur_sigma_px": 0.8, "noise": SensorNoise(1000.0, 3.0), "vignetting": 0.5, "gamma": 2.2,
               "jpeg_quality": 85}
    a = render_photo(scene, camera, rng=123, **options)
    b = render_photo(scene, camera, rng=np.random.default_rng(123), **options)
    c = render_photo(scene, camera, rng=124, **options)
    assert a.image.dtype == np.uint8 and a.image.shape == (120, 160, 3)
    assert a.image.tobytes() == b.image.tobytes()
    assert a.image.tobytes() != c.image.tobytes()
    np.testing.assert_array_equal(a.linear, c.linear)  # noise comes after the optics
    assert set(a.truth.masks) == {0, 1}
    np.testing.assert_array_equal(a.truth.mask(1), a.truth.object_id == 1)
    assert a.truth.scene["objects"][0]["dimensions"]["length_mm"] == 30.0


def test_vignetting_noise_and_channels() -> None:
    red = Material(np.array([0.6, 0.2, 0.1]))
    scene = Scene(table=Table(red), lights=(), ambient=1.0)
    camera = _top_camera(160, 120)
    flat = render_photo(scene, camera, supersample=1)
    np.testing.assert_allclose(flat.linear[60, 80], [0.1, 0.2, 0.6], atol=1e-6)  # BGR
    assert tuple(flat.image[60, 80]) == (26, 51, 153)
    vig = render_photo(scene, camera, supersample=1, vignetting=1.0)
    K = camera.intrinsics.K
    x, y = (0.0 - K[0, 2]) / K[0, 0], (0.0 - K[1, 2]) / K[1, 1]
    cos4 = (1.0 / (1.0 + x * x + y * y)) ** 2
    np.testing.assert_allclose(vig.linear[0, 0] / flat.linear[0, 0], cos4, rtol=1e-6)
    # Poisson–Gaussian noise: the spread of a flat patch matches the model within sampling error
    noise = SensorNoise(500.0, 2.0)
    noisy = render_photo(scene, camera, supersample=1, noise=noise, rng=5)
    g = noisy.image[..., 1].astype(np.float64) / 255.0
    n = g.size
    sigma = float(noise.sigma(np.array(0.2)))
    quantisation = 1.0 / 255.0 / math.sqrt(12.0)
    expected = math.sqrt(sigma**2 + quantisation**2)
    assert abs(g.std() / expected - 1.0) < 5.0 / math.sqrt(2.0 * n)
    assert abs(g.mean() - 0.2) < 5.0 * expected / math.sqrt(n) + 0.5 / 255.0


def test_texture_sticks_to_the_surface() -> None:
    material = Material(np.array([0.7, 0.6, 0.5]), texture="noise", texture_scale_mm=3.0, texture_seed=9)
    part = box(30.0, 30.0, 10.0)
    local = np.array([[1.0, 2.0, 10.0], [-7.5, 3.25, 10.0], [12.0, -11.0, 10.0]])
    albedo = []
    for pose in (Rigid3.identity(), Rigid3.from_rotvec([0.0, 0.0, 1.1], [40.0, -25.0, 0.0])):
        scene = Scene((SceneObject.from_part(part, pose, material=material),))
        tracer = Tracer(scene)
        world = pose.apply(local)
        hits = tracer.raycaster.cast(world + (0.0, 0.0, 50.0), np.tile([0.0, 0.0, -1.0], (3, 1)))
        albedo.append(tracer.surface(hits, np.tile([0.0, 0.0, -1.0], (3, 1))).albedo)
    np.testing.assert_allclose(albedo[0], albedo[1], rtol=0, atol=1e-12)
    assert np.ptp(albedo[0][:, 0]) > 0.01  # the texture does vary


@pytest.mark.parametrize("texture", ["noise", "checker", "speckle"])
def test_textures_are_deterministic_and_bounded(texture: str, rng: np.random.Generator) -> None:
    points = rng.uniform(-100, 100, (5000, 3))
    a = Material(texture=texture, texture_seed=1, texture_scale_mm=4.0)
    t = a.texture_value(points)
    assert t.min() >= 0.0 and t.max() <= 1.0 and t.std() > 0.05
    np.testing.assert_array_equal(t, Material(texture=texture, texture_seed=1, texture_scale_mm=4.0)
                                  .texture_value(points))
    assert not np.array_equal(t, Material(texture=texture, texture_seed=2, texture_scale_mm=4.0).texture_value(points))


def test_bad_options_raise() -> None:
    scene = Scene()
    camera = _top_camera(32, 24)
    with pytest.raises(InvalidValueError):
        render_photo(scene, camera, supersample=0)
    with pytest.raises(InvalidValueError):
        render_photo(scene, camera, vignetting=2.0)
    with pytest.raises(InvalidValueError):
        render_photo(scene, camera, jpeg_quality=0)
    with pytest.raises(InvalidValueError):
        Material(np.array([1.5, 0.0, 0.0]))
    with pytest.raises(InvalidValueError):
        Scene((SceneObject.from_part(box()), SceneObject.from_part(box())))  # same id twice
