"""Voxel neighbourhoods (counts, connected components) against a brute-force reference."""

import itertools

import numpy as np
import pytest
from scipy.sparse.csgraph import connected_components

from asbuilt.segment.cloud import VoxelGroups


@pytest.mark.parametrize("extent", [4, 12, 60])  # dense, medium and sparse grids
def test_neighbourhoods_match_brute_force(rng, extent):
    points = rng.uniform(0.0, extent, (2000, 3))
    include = rng.uniform(size=2000) < 0.8
    groups = VoxelGroups.of(points, include, 1.0)
    cells = np.floor(groups.centroids - points[include].min(axis=0)).astype(int)  # centroids lie in their cell
    index = {tuple(c): i for i, c in enumerate(cells)}
    offsets = list(itertools.product((-1, 0, 1), repeat=3))
    expected = [sum(groups.counts[index[n]] for o in offsets if (n := tuple(c + o)) in index) for c in cells]
    np.testing.assert_array_equal(groups.neighbourhood_counts(), expected)
    adjacency = np.zeros((len(cells),) * 2, dtype=bool)
    for i, c in enumerate(cells):
        for o in offsets:
            if (n := tuple(c + o)) in index:
                adjacency[i, index[n]] = True
    np.testing.assert_array_equal(groups.connected_components(), connected_components(adjacency, directed=False)[1])
