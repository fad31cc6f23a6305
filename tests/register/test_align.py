"""align_scan_to_cad: known-transform round trips on CAD parts, robustness, symmetry, failures.

Tolerances (derived, not tuned):
- noiseless: DESIGN §8 iterative bound 1e-6 mm, and 1e-6 mm / half-diagonal in rad — the final
  refinement runs on the exact triangles to 1e-8 x diagonal;
- noise σ: k = 5 times the RMS pose error predicted by the point-to-plane covariance
  (``predicted_pose_std``: σ² (JᵀJ)⁻¹ / 0.95 for Tukey's efficiency);
- outliers, partial scans, defects, a given initial pose: the issue's acceptance numbers
  (0.005 mm / 0.001°), which the robust kernel must meet on noiseless scans;
- symmetric parts: the pose is only defined up to the part's symmetry, so the test checks that the
  estimate maps the scan onto the CAD surface within the iterative bound.
"""

from __future__ import annotations

import subprocess
import sys
from types import ModuleType

import numpy as np
import pytest
import trimesh

from asbuilt import InputError, Mesh, PointCloud, RegistrationError, Rigid3
from asbuilt.register import AlignmentResult, MeshSurface, align_scan_to_cad

ITERATIVE_MM = 1e-6
ISSUE_MM, ISSUE_DEG = 0.005, 0.001
K_SIGMA = 5.0
N_SCAN = 12_000


def _scan(parts: ModuleType, cad: Mesh, rng: np.random.Generator, count: int = N_SCAN) -> tuple[np.ndarray, np.ndarray]:
    return parts.sample(cad, count, rng)


def _assert_exact(parts: ModuleType, cad: Mesh, result: AlignmentResult, scan_from_cad: Rigid3) -> None:
    dt, dr = parts.pose_error(result.cad_from_scan, scan_from_cad)
    assert dt <= ITERATIVE_MM and dr <= ITERATIVE_MM / MeshSurface(cad).radius_mm, (dt, dr)


def _assert_issue_bound(parts: ModuleType, result: AlignmentResult, scan_from_cad: Rigid3) -> None:
    dt, dr = parts.pose_error(result.cad_from_scan, scan_from_cad)
    assert dt <= ISSUE_MM and np.rad2deg(dr) <= ISSUE_DEG, (dt, np.rad2deg(dr))


@pytest.mark.parametrize("part", ["l_bracket", "plate_with_holes"])
def test_noiseless_random_pose_is_recovered_exactly(part: str, parts: ModuleType, rng: np.random.Generator) -> None:
    cad = getattr(parts, part)()
    points, _ = _scan(parts, cad, rng)
    scan_from_cad = Rigid3.random(rng, max_translation_mm=500.0)
    result = align_scan_to_cad(scan_from_cad.apply(points), cad, rng=rng)
    _assert_exact(parts, cad, result, scan_from_cad)
    assert result.fitness == 1.0 and result.rmse_mm <= ITERATIVE_MM
    assert not result.ambiguous and result.confidence > 0.9
    assert len(result.candidates) >= 26 and "pca" in result.method
    assert result.warnings == ()


def test_noisy_scan_within_predicted_error(parts: ModuleType, rng: np.random.Generator) -> None:
    sigma = 0.02
    cad = parts.l_bracket()
    points, normals = _scan(parts, cad, rng)
    scan_from_cad = Rigid3.random(rng)
    result = align_scan_to_cad(scan_from_cad.apply(points + rng.normal(0.0, sigma, points.shape)), cad, rng=rng)
    dt, dr = parts.pose_error(result.cad_from_scan, scan_from_cad)
    std_t, std_r = parts.predicted_pose_std(points, normals, sigma)
    assert dt <= K_SIGMA * std_t and dr <= K_SIGMA * std_r, (dt / std_t, dr / std_r)
    # inliers are within 3 σ: for Gaussian noise 99.7 % of the points, the RMS of those ~σ
    assert result.fitness == pytest.approx(0.997, abs=0.01)
    assert result.rmse_mm == pytest.approx(sigma, rel=0.1)


def test_bump_and_noise_do_not_drag_the_pose(parts: ModuleType, rng: np.random.Generator) -> None:
    cad = parts.plate_with_holes()
    points, normals = _scan(parts, cad, rng)
    bumped = parts.bump(points, normals, share=0.05, height_mm=0.5, rng=rng)
    scan_from_cad = Rigid3.random(rng)
    result = align_scan_to_cad(scan_from_cad.apply(bumped), cad, rng=rng)
    _assert_issue_bound(parts, result, scan_from_cad)
    assert result.fitness == pytest.approx(0.95, abs=0.02)


def test_outliers_in_the_bounding_box_are_tolerated(parts: ModuleType, rng: np.random.Generator) -> None:
    cad = parts.l_bracket()
    points, _ = _scan(parts, cad, rng)
    lo, hi = points.min(axis=0), points.max(axis=0)
    outliers = rng.uniform(lo, hi, (N_SCAN // 4, 3))  # 20 % of all points
    scan_from_cad = Rigid3.random(rng)
    result = align_scan_to_cad(scan_from_cad.apply(np.vstack([points, outliers])), cad, rng=rng)
    _assert_issue_bound(parts, result, scan_from_cad)
    assert result.fitness == pytest.approx(0.8, abs=0.01)


@pytest.mark.parametrize("part", ["l_bracket", "plate_with_holes"])
def test_partial_scan_from_above(part: str, parts: ModuleType, rng: np.random.Generator) -> None:
    cad = getattr(parts, part)()
    points, normals = _scan(parts, cad, rng)
    seen = parts.partial(points, normals)
    scan_from_cad = Rigid3.random(rng)
    result = align_scan_to_cad(scan_from_cad.apply(points[seen]), cad, rng=rng)
    _assert_issue_bound(parts, result, scan_from_cad)
    assert result.fitness == 1.0


@pytest.mark.parametrize("part", ["cube", "cylinder", "box"])
def test_symmetric_parts_are_ambiguous_but_fit(part: str, parts: ModuleType, rng: np.random.Generator) -> None:
    cad = getattr(parts, part)()
    points, _ = _scan(parts, cad, rng, 6000)
    scan_from_cad = Rigid3.random(rng)
    scan = scan_from_cad.apply(points)
    result = align_scan_to_cad(scan, cad, rng=rng)
    assert result.ambiguous
    assert result.confidence < 0.5
    assert any("ambiguous" in w for w in result.warnings)
    assert parts.max_surface_distance(cad, result.cad_from_scan.apply(scan)) <= ITERATIVE_MM
    assert result.fitness == 1.0


def test_initial_pose_is_refined(parts: ModuleType, rng: np.random.Generator) -> None:
    cad = parts.l_bracket()
    points, _ = _scan(parts, cad, rng)
    scan_from_cad = Rigid3.random(rng)
    initial = Rigid3.from_rotvec(np.deg2rad([2.0, -1.0, 1.5]), [1.5, -1.0, 2.0]) @ scan_from_cad.inverse()
    result = align_scan_to_cad(scan_from_cad.apply(points), cad, initial=initial, rng=rng)
    _assert_exact(parts, cad, result, scan_from_cad)
    assert len(result.candidates) == 1 and result.candidate_sources == ("initial",)
    assert result.method.startswith("initial pose")


def test_no_align_keeps_identity_and_reports_the_fit(parts: ModuleType, rng: np.random.Generator) -> None:
    cad = parts.l_bracket()
    points, _ = _scan(parts, cad, rng, 3000)
    result = align_scan_to_cad(points + rng.normal(0.0, 0.01, points.shape), cad, no_align=True, rng=rng)
    assert np.array_equal(result.cad_from_scan.as_matrix(), np.eye(4))
    assert result.iterations == 0 and result.fitness > 0.99 and result.rmse_mm == pytest.approx(0.01, rel=0.1)
    with pytest.raises(RegistrationError, match="does not overlap") as info:
        align_scan_to_cad(points + 300.0, cad, no_align=True, rng=rng)
    assert info.value.hint is not None and "no-align" in info.value.hint


@pytest.mark.parametrize("other", ["sphere", "sheet"])
def test_a_different_object_is_a_registration_error(other: str, parts: ModuleType, rng: np.random.Generator) -> None:
    shape = trimesh.creation.icosphere(3, radius=25.0) if other == "sphere" else trimesh.creation.box((200, 150, 3))
    points, _ = parts.sample(Mesh.from_trimesh(shape), 5000, rng)
    with pytest.raises(RegistrationError, match="does not overlap its CAD") as info:
        align_scan_to_cad(points + 400.0, parts.l_bracket(), rng=rng)
    assert info.value.hint and info.value.exit_code == 7


def test_units_off_by_1000_get_a_units_hint(parts: ModuleType, rng: np.random.Generator) -> None:
    cad = parts.l_bracket()
    points, _ = _scan(parts, cad, rng, 3000)
    with pytest.raises(RegistrationError) as info:
        align_scan_to_cad(points * 1000.0, cad, rng=rng)
    assert info.value.hint is not None and "units" in info.value.hint


@pytest.mark.parametrize("points", [np.zeros((0, 3)), np.full((50, 3), np.nan), np.zeros((4, 3))])
def test_empty_or_nan_scans_are_input_errors(points: np.ndarray, parts: ModuleType) -> None:
    with pytest.raises(InputError, match="finite point"):
        align_scan_to_cad(points, parts.box())


def test_point_cloud_with_nan_rows_and_determinism(parts: ModuleType, rng: np.random.Generator) -> None:
    cad = parts.l_bracket()
    points, _ = _scan(parts, cad, rng, 4000)
    scan_from_cad = Rigid3.random(rng)
    scan = scan_from_cad.apply(points)
    scan[::7] = np.nan
    first = align_scan_to_cad(PointCloud(scan), cad, rng=42)
    second = align_scan_to_cad(scan, cad, rng=42)
    _assert_exact(parts, cad, first, scan_from_cad)
    np.testing.assert_allclose(first.cad_from_scan.as_matrix(), second.cad_from_scan.as_matrix(), atol=1e-12)
    assert first.fitness == second.fitness and first.method == second.method


def test_to_dict_has_the_inspection_contract_fields(parts: ModuleType, rng: np.random.Generator) -> None:
    cad = parts.l_bracket()
    points, _ = _scan(parts, cad, rng, 3000)
    out = align_scan_to_cad(points, cad, no_align=True).to_dict()
    assert {"scan_to_cad", "rmse_mm", "fitness", "ambiguous", "method"} <= set(out)
    assert np.array(out["scan_to_cad"]).shape == (4, 4) and isinstance(out["ambiguous"], bool)


def test_import_does_not_load_open3d() -> None:
    code = "import sys, asbuilt.register; print('open3d' in sys.modules, 'small_gicp' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "False False"
