"""Fine registration: exact closest points, robust point-to-plane ICP, engines, failure modes.

Tolerances:
- noiseless on exact triangles: DESIGN §8 iterative bound, 1e-6 mm, and 1e-6 mm / half-diagonal in rad;
- noisy: k = 5 times the RMS error predicted by the point-to-plane covariance (``predicted_pose_std``);
- defect: the Tukey cutoff c = 4.685 σ_min lets defect points below c keep some weight; each pulls by
  at most c, so the pose moves by at most (defect share) · c times a geometry factor G = 3 (the
  share of the surface that constrains a direction may be as small as a third).
"""

from __future__ import annotations

from types import ModuleType

import numpy as np
import pytest
import trimesh

from asbuilt import InputError, Mesh, Rigid3
from asbuilt.register import MeshSurface, SampledSurface, refine, refine_batch
from asbuilt.register.icp import TUKEY_C

ITERATIVE_MM = 1e-6
K_SIGMA = 5.0
GEOMETRY_FACTOR = 3.0


def _perturbed(truth: Rigid3, rng: np.random.Generator, *, angle_deg: float, shift_mm: float) -> Rigid3:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    return Rigid3.from_rotvec(np.deg2rad(angle_deg) * axis, shift_mm * direction) @ truth


def test_closest_points_match_trimesh_and_sign_is_outward(parts: ModuleType, rng: np.random.Generator) -> None:
    # the plate's boolean tessellation has fans of thin coplanar triangles where Open3D alone names a
    # triangle that is not the closest (distances off by up to ~0.03 mm): the float64 re-solve fixes it
    cad = parts.plate_with_holes()
    surface = MeshSurface(cad)
    points, _ = surface.sample(2000, rng)
    queries = points + rng.normal(0.0, 0.5, points.shape)
    found = surface.closest_centered(queries - surface.origin_mm)
    _, expected, _ = trimesh.proximity.closest_point(cad.to_trimesh(), queries)
    np.testing.assert_allclose(found.distance_mm, expected, atol=1e-6)


@pytest.mark.parametrize("shift_mm", [0.1, -0.1])
def test_residual_sign_is_positive_outside(shift_mm: float, parts: ModuleType, rng: np.random.Generator) -> None:
    # DESIGN §4: a point 0.1 mm outside the material reads +0.1 mm, inside -0.1 mm. On a convex box the
    # moved point's closest triangle is its own or, at an edge, a neighbour with the same sign.
    surface = MeshSurface(parts.box())
    points, normals = surface.sample(5000, rng)
    found = surface.closest_centered(points + shift_mm * normals - surface.origin_mm)
    assert (np.sign(found.plane_mm) == np.sign(shift_mm)).all()
    own = np.einsum("ni,ni->n", found.normals, normals) > 0.999
    np.testing.assert_allclose(found.plane_mm[own], shift_mm, atol=1e-9)
    assert own.mean() > 0.95


def test_refine_noiseless_is_exact(parts: ModuleType, rng: np.random.Generator) -> None:
    cad = parts.l_bracket()
    points, _ = parts.sample(cad, 5000, rng)
    scan_from_cad = Rigid3.random(rng)
    start = _perturbed(scan_from_cad.inverse(), rng, angle_deg=2.0, shift_mm=2.0)
    result = refine(scan_from_cad.apply(points), cad, start)
    dt, dr = parts.pose_error(result.cad_from_scan, scan_from_cad)
    radius = MeshSurface(cad).radius_mm
    assert dt <= ITERATIVE_MM and dr <= ITERATIVE_MM / radius, (dt, dr)
    assert result.converged and result.fitness == 1.0 and result.rmse_mm <= ITERATIVE_MM
    assert result.engine == "exact"


def test_refine_far_from_origin_keeps_precision(parts: ModuleType, rng: np.random.Generator) -> None:
    # float32 inside Open3D: the CAD is centred before the cast, so a part 2 m from its origin fits as well
    offset = Rigid3(np.eye(3), [2000.0, -1500.0, 800.0])
    cad = parts.l_bracket().transformed(offset)
    points, _ = parts.sample(cad, 5000, rng)
    scan_from_cad = Rigid3.random(rng, max_translation_mm=3000.0)
    start = _perturbed(scan_from_cad.inverse(), rng, angle_deg=1.0, shift_mm=1.0)
    result = refine(scan_from_cad.apply(points), cad, start)
    residual = result.cad_from_scan @ scan_from_cad  # CAD-frame motion, measured about the part's centre
    centre = MeshSurface(cad).origin_mm
    moved = np.linalg.norm(residual.apply(centre) - centre)
    assert moved <= ITERATIVE_MM and residual.angle_rad <= ITERATIVE_MM / MeshSurface(cad).radius_mm


def test_refine_noise_within_predicted_error(parts: ModuleType, rng: np.random.Generator) -> None:
    sigma = 0.02
    cad = parts.l_bracket()
    points, normals = parts.sample(cad, 8000, rng)
    scan_from_cad = Rigid3.random(rng)
    noisy = points + rng.normal(0.0, sigma, points.shape)
    start = _perturbed(scan_from_cad.inverse(), rng, angle_deg=1.0, shift_mm=1.0)
    result = refine(scan_from_cad.apply(noisy), cad, start)
    dt, dr = parts.pose_error(result.cad_from_scan, scan_from_cad)
    std_t, std_r = parts.predicted_pose_std(points, normals, sigma)
    assert dt <= K_SIGMA * std_t and dr <= K_SIGMA * std_r, (dt / std_t, dr / std_r)
    assert result.sigma_mm == pytest.approx(sigma, rel=0.1)  # MAD of |d| estimates the noise


def test_tukey_ignores_a_bump_that_drags_plain_least_squares(parts: ModuleType, rng: np.random.Generator) -> None:
    share, height = 0.05, 0.5
    cad = parts.l_bracket()
    points, normals = parts.sample(cad, 8000, rng)
    bumped = parts.bump(points, normals, share=share, height_mm=height, rng=rng)
    scan_from_cad = Rigid3.random(rng)
    start = _perturbed(scan_from_cad.inverse(), rng, angle_deg=1.0, shift_mm=1.0)
    bound = GEOMETRY_FACTOR * share * TUKEY_C * 1e-3  # min_sigma_mm default 1e-3
    radius = MeshSurface(cad).radius_mm
    robust = refine(scan_from_cad.apply(bumped), cad, start)
    dt, dr = parts.pose_error(robust.cad_from_scan, scan_from_cad)
    assert dt <= bound and dr <= bound / radius, (dt, dr, bound)
    assert robust.fitness == pytest.approx(1.0 - share, abs=0.02)  # the bump's points are not inliers
    plain = refine(scan_from_cad.apply(bumped), cad, start, kernel="none")
    dt_plain, _ = parts.pose_error(plain.cad_from_scan, scan_from_cad)
    assert dt_plain > 10.0 * bound  # the defect matters, so the test above means something


@pytest.mark.parametrize("engine", ["open3d", "small_gicp"])
def test_sample_based_engines_converge(engine: str, parts: ModuleType, rng: np.random.Generator) -> None:
    # Point-to-plane against samples is exact on planes but biased near edges, where a scan point's
    # nearest sample (and, for small_gicp, its estimated normal) belongs to the other face: such an
    # engine is held to one sample spacing, sqrt(area / samples). Only the exact engine reaches µm.
    cad = parts.l_bracket()
    surface = MeshSurface(cad)
    samples = 50_000
    spacing = float(np.sqrt(surface.area_mm2 / samples))
    points, _ = parts.sample(cad, 5000, rng)
    scan_from_cad = Rigid3.random(rng)
    start = _perturbed(scan_from_cad.inverse(), rng, angle_deg=1.0, shift_mm=1.0)
    result = refine(
        scan_from_cad.apply(points), surface, start, engine=engine, target_samples=samples, rng=rng  # type: ignore[arg-type]
    )
    dt, dr = parts.pose_error(result.cad_from_scan, scan_from_cad)
    assert dt <= spacing and dr <= spacing / surface.radius_mm, (dt, dr, spacing)
    assert result.engine == engine


def test_batch_equals_single_and_sampled_target_works(parts: ModuleType, rng: np.random.Generator) -> None:
    cad = parts.l_bracket()
    surface = MeshSurface(cad)
    points, _ = parts.sample(cad, 3000, rng)
    scan_from_cad = Rigid3.random(rng)
    scan = scan_from_cad.apply(points)
    starts = [_perturbed(scan_from_cad.inverse(), rng, angle_deg=1.0, shift_mm=1.0) for _ in range(3)]
    batch = refine_batch(scan, surface, starts)
    for start, result in zip(starts, batch, strict=True):
        single = refine(scan, surface, start)
        np.testing.assert_allclose(result.cad_from_scan.as_matrix(), single.cad_from_scan.as_matrix(), atol=1e-12)
    sampled = SampledSurface(*surface.sample(50_000, rng))
    result = refine(scan, sampled, starts[0])
    dt, _ = parts.pose_error(result.cad_from_scan, scan_from_cad)
    assert dt <= 0.005


def test_nan_rows_are_ignored_and_reported_as_nan(parts: ModuleType, rng: np.random.Generator) -> None:
    cad = parts.l_bracket()
    points, _ = parts.sample(cad, 2000, rng)
    points[::10] = np.nan
    result = refine(points, cad, Rigid3.identity())
    assert np.isnan(result.residuals_mm[::10]).all() and not result.inliers[::10].any()
    assert np.isfinite(result.residuals_mm[1::10]).all()
    assert result.fitness == 1.0


@pytest.mark.parametrize(
    ("points", "message"),
    [
        (np.zeros((0, 3)), "0 finite point"),
        (np.full((100, 3), np.nan), "0 finite point"),
        (np.zeros((10, 2)), r"expected shape \(N, 3\)"),
    ],
)
def test_degenerate_scans_are_input_errors(points: np.ndarray, message: str, parts: ModuleType) -> None:
    with pytest.raises(InputError, match=message):
        refine(points, parts.box())


def test_empty_cad_and_unknown_engine_are_input_errors(parts: ModuleType) -> None:
    with pytest.raises(InputError, match="no triangles"):
        refine(np.zeros((10, 3)), Mesh(np.zeros((3, 3)), np.zeros((0, 3), dtype=np.int64)))
    with pytest.raises(InputError, match="unknown engine"):
        refine(np.random.default_rng(0).normal(size=(10, 3)), parts.box(), engine="pcl")  # type: ignore[arg-type]
