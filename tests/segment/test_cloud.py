"""Scan clean-up: outliers, support plane and clutter are excluded by mask, the part is kept."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from asbuilt.errors import InputError
from asbuilt.segment import clean_scan, crop_box_mask, fit_support_plane, main_cluster_mask


def _part_on_table(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A box 60x40x30 standing on a 300x300 table (z = 0), with 5 % outliers and a clutter blob.

    Returns the points and labels: 0 part, 1 table, 2 outlier, 3 clutter.
    """
    box = trimesh.creation.box((60.0, 40.0, 30.0))
    box.apply_translation((0.0, 0.0, 15.0))
    part, face = trimesh.sample.sample_surface_even(box, 6000, seed=1)
    part = part[box.face_normals[face][:, 2] > -0.5]  # the bottom face rests on the table: not seen
    table = np.column_stack([rng.uniform(-150, 150, (12000, 2)), rng.normal(0.0, 0.02, 12000)])
    table = table[~((np.abs(table[:, 0]) < 30) & (np.abs(table[:, 1]) < 20))]
    outliers = rng.uniform([-150, -150, 0], [150, 150, 100], (int(0.05 * len(part)), 3))
    clutter = rng.normal([110.0, 110.0, 10.0], 3.0, (300, 3))
    points = np.vstack([part, table, outliers, clutter])
    labels = np.repeat([0, 1, 2, 3], [len(part), len(table), len(outliers), len(clutter)])
    return points, labels


def test_clean_scan_keeps_part_excludes_rest(rng: np.random.Generator) -> None:
    points, labels = _part_on_table(rng)
    points[5] = np.nan
    result = clean_scan(points, rng=rng)
    part = labels == 0
    part_kept = result.keep[part].mean()
    other_excluded = 1.0 - result.keep[~part].mean()
    assert part_kept >= 0.98  # the bound for part points kept
    assert other_excluded >= 0.95  # ... and for clutter excluded
    assert not result.keep[5] and result.reasons["nan"] == 1
    assert result.support_plane is not None
    np.testing.assert_allclose(np.abs(result.support_plane.normal), [0, 0, 1], atol=1e-3)
    assert len(result.keep) == len(points)


def test_noiseless_table_under_a_part_is_found_and_its_band_holds_the_table(rng: np.random.Generator) -> None:
    """On a noiseless table the refit's band is only the 1e-6 mm floor wide, while the walls' bottom
    points within the RANSAC radius lift the least-squares plane by more than that: the plane must be
    moved onto the table's points (this raised an IndexError on an empty band)."""
    points, labels = _part_on_table(rng)
    table = labels == 1
    points[table, 2] = 0.0
    plane = fit_support_plane(points[labels <= 1], threshold_mm=2.0, rng=rng)
    assert plane is not None
    assert plane.inlier_mask[table[labels <= 1]].all()
    assert abs(plane.offset_mm) < 1e-6 and abs(abs(plane.normal[2]) - 1.0) < 1e-12
    assert plane.inlier_mask[labels[labels <= 1] == 0].mean() < 0.01  # the walls' bottom millimetres stay


def test_flat_face_of_part_alone_is_not_a_support_plane(rng: np.random.Generator) -> None:
    box = trimesh.creation.box((100.0, 80.0, 10.0))
    points, _ = trimesh.sample.sample_surface_even(box, 8000, seed=2)
    assert fit_support_plane(points, threshold_mm=0.5, rng=rng) is None


def _plate_seen_from_above(rng: np.random.Generator) -> np.ndarray:
    """A 100x80x5 plate (top at z = 5) with a 20x10 boss: its top and sides, as a scanner above sees them."""
    plate = trimesh.creation.box((100.0, 80.0, 5.0))
    plate.apply_translation((0.0, 0.0, 2.5))
    boss = trimesh.creation.box((20.0, 10.0, 4.0))
    boss.apply_translation((-20.0, 10.0, 7.0))
    points = []
    for mesh, count in ((plate, 20000), (boss, 6000)):
        sampled, face = trimesh.sample.sample_surface_even(mesh, count, seed=3)
        points.append(sampled[mesh.face_normals[face][:, 2] > -0.5])
    return np.vstack(points) + rng.normal(0.0, 0.01, (sum(len(p) for p in points), 3))


def test_plate_top_face_is_not_a_support_plane_even_with_outliers(rng: np.random.Generator) -> None:
    part = _plate_seen_from_above(rng)
    outliers = rng.uniform([-50, -40, 0], [50, 40, 12], (int(0.02 * len(part)), 3))
    result = clean_scan(np.vstack([part, outliers]), rng=rng)
    assert result.support_plane is None
    assert result.keep[:len(part)].mean() >= 0.99


def test_sparse_table_under_a_plate_is_found_behind_the_plate_top(rng: np.random.Generator) -> None:
    # the plate's top holds more points than the table: RANSAC's first plane is the top, rejected
    part = _plate_seen_from_above(rng)
    table = np.column_stack([rng.uniform(-70, 70, (9000, 2)), rng.normal(0.0, 0.01, 9000)])
    table = table[~((np.abs(table[:, 0]) < 50) & (np.abs(table[:, 1]) < 40))]
    result = clean_scan(np.vstack([part, table]), rng=rng)
    assert result.support_plane is not None
    np.testing.assert_allclose(np.abs(result.support_plane.normal), [0, 0, 1], atol=1e-3)
    assert abs(result.support_plane.offset_mm) < 0.02  # the walls meet the table: their feet sit in its band
    assert result.keep[:len(part)].mean() >= 0.98 and not result.keep[len(part):].any()


def test_main_cluster_largest_and_central(rng: np.random.Generator) -> None:
    # dense uniform blobs (spacing ~1 mm), 100 mm apart
    big = rng.uniform(-5.0, 5.0, (1000, 3))
    small = rng.uniform(-3.0, 3.0, (200, 3)) + [100.0, 0.0, 0.0]
    near_centre = rng.uniform(-3.0, 3.0, (200, 3)) + [5.0, 60.0, 0.0]
    points = np.vstack([big, small])
    largest = main_cluster_mask(points, eps_mm=3.0)
    np.testing.assert_array_equal(largest, np.arange(1200) < 1000)
    two = np.vstack([small, near_centre, rng.uniform(-3.0, 3.0, (150, 3)) + [-100.0, 100.0, 0.0]])
    central = main_cluster_mask(two, eps_mm=3.0, choose="central")
    assert central[200:400].all() and not central[:200].any() and not central[400:].any()


def test_crop_box(rng: np.random.Generator) -> None:
    points = rng.uniform(-10, 10, (100, 3))
    mask = crop_box_mask(points, [-5, -5, -5], [5, 5, 5])
    np.testing.assert_array_equal(mask, np.all(np.abs(points) <= 5, axis=1))
    with pytest.raises(InputError, match="must exceed min"):
        crop_box_mask(points, [0, 0, 0], [0, 1, 1])


def test_all_nan_scan_is_input_error() -> None:
    with pytest.raises(InputError, match="no valid"):
        clean_scan(np.full((10, 3), np.nan))


def test_stray_points_near_a_surface_are_flagged_but_a_smooth_bump_is_not(rng: np.random.Generator) -> None:
    from asbuilt.segment import stray_point_mask

    xy = rng.uniform(-20.0, 20.0, (20000, 2))
    z = 0.3 * np.exp(-((np.linalg.norm(xy, axis=1) / 4.0) ** 2)) + rng.normal(0.0, 0.005, len(xy))
    surface = np.column_stack([xy, z])
    strays = np.column_stack([rng.uniform(-15.0, 15.0, (40, 2)), rng.choice([-1.0, 1.0], 40) * 0.4])
    strays = np.vstack([strays, strays + [0.2, 0.0, 0.0]])  # in pairs, each the other's neighbour
    points = np.vstack([surface, strays])
    flagged = stray_point_mask(points, np.ones(len(points), dtype=bool))
    assert flagged[len(surface):].mean() >= 0.95
    assert flagged[:len(surface)].mean() < 0.004  # all tested here; the pipeline tests unusual ones only
    nothing = stray_point_mask(points, np.zeros(len(points), dtype=bool))
    assert not nothing.any()


def test_voxel_groups_count_the_neighbourhood() -> None:
    from asbuilt.segment import VoxelGroups

    grid = np.stack(np.meshgrid(*[np.arange(5.0)] * 3, indexing="ij"), axis=-1).reshape(-1, 3) + 0.5
    lonely = np.array([[20.5, 20.5, 20.5]])
    points = np.vstack([grid, lonely])
    groups = VoxelGroups.of(points, np.ones(len(points), dtype=bool), 1.0)
    counts = groups.neighbourhood_counts()
    per_point = counts[groups.group]
    assert per_point[-1] == 1  # alone in its 3x3x3 block
    centre = np.flatnonzero((grid == 2.5).all(axis=1))[0]
    assert per_point[centre] == 27 and per_point[0] == 8  # inside the cube / at its corner
    np.testing.assert_allclose(groups.centroids[groups.group], points)
