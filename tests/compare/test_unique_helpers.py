"""The fast uniques and groupings of the mesh preparation and the exact refinement give the plain answer."""

import numpy as np
import pytest

from asbuilt.compare._closest import _unique_rows, unique_pairs, z_order
from asbuilt.compare._exact import _groups


def test_unique_pairs_matches_numpy(rng):
    pairs = rng.integers(0, 40, (2000, 2))
    unique, inverse, counts = unique_pairs(pairs)
    expected, expected_inverse, expected_counts = np.unique(pairs, axis=0, return_inverse=True, return_counts=True)
    np.testing.assert_array_equal(unique, expected)
    np.testing.assert_array_equal(inverse, expected_inverse.reshape(-1))
    np.testing.assert_array_equal(counts, expected_counts)


def test_unique_pairs_empty():
    unique, inverse, counts = unique_pairs(np.zeros((0, 2), dtype=np.int64))
    assert unique.shape == (0, 2) and inverse.shape == (0,) and counts.shape == (0,)


def test_unique_rows_matches_numpy(rng):
    values = rng.integers(-3, 4, (2000, 3)) * 0.25 + 0.0
    values[:5] = [-0.0, 0.0, 1.0]  # -0.0 + 0.0 is 0.0: these five weld
    unique, inverse = _unique_rows(values + 0.0)
    expected, expected_inverse = np.unique(values + 0.0, axis=0, return_inverse=True)
    np.testing.assert_array_equal(unique, expected)
    np.testing.assert_array_equal(inverse, expected_inverse.reshape(-1))


@pytest.mark.parametrize("high", [150, 70_000])  # sorted as uint16, and as given
def test_groups_ascending_labels_rows_in_order(rng, high):
    labels = rng.integers(0, high, 5000)
    rows = rng.permutation(5000)
    groups = _groups(labels, rows)
    assert [label for label, _ in groups] == sorted(set(labels.tolist()))
    for label, members in groups:
        np.testing.assert_array_equal(members, rows[labels == label])  # in their original order


def test_z_order_interleaves_the_cells_bits(rng):
    # the corners of the unit cube: bit k of the key is axis k's half (x lowest), as in a Morton code
    corners = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], dtype=np.float64)
    np.testing.assert_array_equal(np.argsort(z_order(corners)), np.arange(8))
    assert z_order(corners)[7] == 2**30 - 1  # the far corner: every bit of the 10-bit cells set
    # neighbours get near keys: sorting by it keeps the points of one octant together
    points = rng.uniform(0.0, 1.0, (4000, 3))
    points[:8] = corners  # the box is then [0, 1] exactly, and 0.5 the middle of the grid
    octant = (points[:, 0] >= 0.5) + 2 * (points[:, 1] >= 0.5) + 4 * (points[:, 2] >= 0.5)
    ordered = octant[np.argsort(z_order(points))]
    assert np.count_nonzero(np.diff(ordered)) == 7
    assert z_order(np.zeros((0, 3))).shape == (0,)
