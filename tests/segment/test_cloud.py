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


def test_strays_beside_an_edge_are_flagged_by_their_deviation_but_a_step_of_deviation_is_not(
        rng: np.random.Generator) -> None:
    from asbuilt.segment import stray_point_mask

    n = 20000
    # a top face (z = 0, x < 0) and a side face (x = 0, z < 0) meet at an edge along y; the top face's
    # half y > 0 stands 0.2 mm proud as a whole: a sharp step of deviation with no stray in it
    top = np.column_stack([rng.uniform(-10.0, 0.0, n), rng.uniform(-10.0, 10.0, n), np.zeros(n)])
    side = np.column_stack([np.zeros(n), rng.uniform(-10.0, 10.0, n), rng.uniform(-10.0, 0.0, n)])
    top_deviation = np.where(top[:, 1] > 0.0, 0.2, 0.0) + rng.normal(0.0, 0.005, n)
    side_deviation = rng.normal(0.0, 0.005, n)
    top[:, 2] += top_deviation
    side[:, 0] += side_deviation
    # strays 0.3 mm inside both faces, 1 mm apart along the edge: their neighbours lie on both faces
    strays = np.column_stack([np.full(8, -0.3), np.linspace(-9.0, -1.0, 8), np.full(8, -0.3)])
    points = np.vstack([top, side, strays])
    deviation = np.concatenate([top_deviation, side_deviation, np.full(8, -0.3)])
    everything = np.ones(len(points), dtype=bool)
    by_shape = stray_point_mask(points, everything)
    flagged = stray_point_mask(points, everything, deviation_mm=deviation)
    assert by_shape[-8:].mean() <= 0.5  # no plane fits two faces: the geometric test misses them
    assert flagged[-8:].all()
    # every point tested: the deviation test adds none of the faces', at the step or anywhere else
    np.testing.assert_array_equal(flagged[:-8], by_shape[:-8])


def test_a_sparse_side_face_whose_deviation_steps_at_the_edge_keeps_its_points_given_the_normals(
        rng: np.random.Generator) -> None:
    from asbuilt.segment import stray_point_mask

    n, m = 20000, 400
    # a dense top face at 0 and a side face seen 50x more sparsely, shrunk to -0.12 mm: near the edge its
    # points have top points for most of their neighbours
    top = np.column_stack([rng.uniform(-10.0, 0.0, n), rng.uniform(-10.0, 10.0, n), rng.normal(0.0, 0.005, n)])
    side_deviation = -0.12 + rng.normal(0.0, 0.005, m)
    side = np.column_stack([side_deviation, rng.uniform(-10.0, 10.0, m), rng.uniform(-10.0, 0.0, m)])
    strays = np.column_stack([np.full(8, -0.3), np.linspace(-9.0, -1.0, 8), np.full(8, -0.3)])
    points = np.vstack([top, side, strays])
    deviation = np.concatenate([top[:, 2], side_deviation, np.full(8, -0.3)])
    normal = np.repeat([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], [n, m, 8], axis=0)
    unusual = np.abs(deviation) > 0.05  # as the pipeline picks them: the side face and the strays
    by_shape = stray_point_mask(points, unusual)
    blind = stray_point_mask(points, unusual, deviation_mm=deviation)
    seeing = stray_point_mask(points, unusual, deviation_mm=deviation, surface_normal=normal)
    assert (blind & ~by_shape)[n:n + m].sum() >= 12  # compared with the top's points, the side's edge reads as strays
    assert (seeing & ~by_shape)[n:n + m].sum() <= 8  # on their own face (points with no two of it near still go)
    assert seeing[-8:].all() and not (seeing & ~by_shape)[:n].any()


def test_the_peak_of_a_small_sharp_bump_stands_apart_from_no_neighbour(rng: np.random.Generator) -> None:
    from asbuilt.segment import stray_point_mask

    xy = rng.uniform(-20.0, 20.0, (40000, 2))
    height = 0.1 * np.exp(-((np.linalg.norm(xy, axis=1) / 0.5) ** 2))  # noiseless, 0.5 mm wide, 0.2 mm spacing
    points = np.column_stack([xy, height])
    everything = np.ones(len(points), dtype=bool)
    np.testing.assert_array_equal(stray_point_mask(points, everything, deviation_mm=height),
                                  stray_point_mask(points, everything))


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
