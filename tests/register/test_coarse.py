"""Coarse hypotheses: bounding box + centroid, the 24 principal-axes permutations, FPFH + RANSAC."""

from __future__ import annotations

import math
from types import ModuleType

import numpy as np
import pytest

from asbuilt import InputError, Rigid3
from asbuilt.register import MeshSurface, bbox_centroid_candidates, fpfh_ransac_candidates, principal_axes_candidates
from asbuilt.register.coarse import proper_axis_permutations

# the scan below is the CAD's own samples moved rigidly, so the right hypothesis is exact up to rounding
# (closed form on ~100 mm coordinates: 1e-9 * size, DESIGN §8)
CLOSED_FORM_MM = 1e-9 * 100.0


def test_proper_axis_permutations_are_the_cube_group() -> None:
    group = proper_axis_permutations()
    assert group.shape == (24, 3, 3)
    np.testing.assert_allclose(np.linalg.det(group), 1.0)
    assert len({m.astype(int).tobytes() for m in group}) == 24
    products = {(a @ b).astype(int).tobytes() for a in group for b in group}  # closed under composition
    assert products == {m.astype(int).tobytes() for m in group}


def test_bbox_centroid_recovers_a_pure_translation(parts: ModuleType, rng: np.random.Generator) -> None:
    cad = parts.l_bracket()
    points, _ = parts.sample(cad, 4000, rng)
    shift = rng.uniform(-100, 100, 3)
    candidates = bbox_centroid_candidates(points + shift, points)
    assert len(candidates) == 2
    for pose in candidates:
        np.testing.assert_allclose(pose.rotation, np.eye(3))
        np.testing.assert_allclose(pose.translation_mm, -shift, atol=CLOSED_FORM_MM)


def test_principal_axes_give_24_proper_poses_one_of_them_right(parts: ModuleType, rng: np.random.Generator) -> None:
    cad = parts.l_bracket()
    points, _ = parts.sample(cad, 4000, rng)
    scan_from_cad = Rigid3.random(rng)
    candidates = principal_axes_candidates(scan_from_cad.apply(points), points)
    assert len(candidates) == 24
    assert all(np.linalg.det(c.rotation) > 0 for c in candidates)
    distinct = {np.round(c.rotation, 6).tobytes() for c in candidates}
    assert len(distinct) == 24
    errors = [parts.pose_error(c, scan_from_cad) for c in candidates]
    best_mm, best_rad = min(errors)
    assert best_mm <= CLOSED_FORM_MM and best_rad <= CLOSED_FORM_MM / 50.0  # 50 mm: the part's half-size


def test_fpfh_ransac_finds_the_pose_within_its_inlier_distance(parts: ModuleType, rng: np.random.Generator) -> None:
    # RANSAC fits to voxel-subsampled correspondences accepted within 1.5 voxels: that is its accuracy
    cad = parts.l_bracket()
    surface = MeshSurface(cad)
    voxel = math.sqrt(surface.area_mm2 / 3000)
    points, _ = surface.sample(10_000, rng)
    dense, _ = surface.sample(20_000, rng)
    scan_from_cad = Rigid3.random(rng)
    candidates = fpfh_ransac_candidates(scan_from_cad.apply(points), dense, voxel_mm=voxel, n_runs=3, rng=rng)
    assert 1 <= len(candidates) <= 3
    moved = [np.sqrt(np.mean(np.sum((c.apply(scan_from_cad.apply(points)) - points) ** 2, axis=1))) for c in candidates]
    assert min(moved) <= 1.5 * voxel, moved


def test_coarse_inputs_are_checked() -> None:
    with pytest.raises(InputError, match="expected shape"):
        principal_axes_candidates(np.zeros((5, 2)), np.zeros((5, 3)))
    with pytest.raises(InputError, match="finite point"):
        principal_axes_candidates(np.full((5, 3), np.nan), np.zeros((5, 3)))
    with pytest.raises(InputError, match="voxel_mm"):
        fpfh_ransac_candidates(np.zeros((50, 3)), np.zeros((50, 3)), voxel_mm=0.0)
