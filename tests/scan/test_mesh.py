"""The grid mesh rule of the source (two triangles per quad, shortest diagonal, edge limit) and Poisson."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.errors import ReconstructionError
from asbuilt.scan.structured_light.mesh import grid_mesh, poisson_mesh


def _plane(h: int = 4, w: int = 5, z: float = 100.0) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    return np.dstack([xx, yy, np.full((h, w), z)])


def _normals(mesh) -> np.ndarray:  # type: ignore[no-untyped-def]
    v, f = mesh.vertices_mm, mesh.faces
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def test_full_grid_two_triangles_per_quad_facing_the_camera() -> None:
    mesh, index = grid_mesh(_plane())
    assert len(mesh.faces) == 2 * 3 * 4 and len(mesh.vertices_mm) == 20
    np.testing.assert_allclose(_normals(mesh), np.tile([0.0, 0.0, -1.0], (24, 1)), atol=1e-12)
    np.testing.assert_array_equal(index.ravel(), np.arange(20))
    assert mesh.to_trimesh().area == pytest.approx(12.0)


def test_shortest_diagonal_is_chosen() -> None:
    p = _plane(2, 2)
    p[1, 1, 2] += 0.8  # bottom-right corner pushed away: diagonal a-d gets longer than b-c
    mesh, _ = grid_mesh(p)
    edges = {tuple(sorted(e)) for f in mesh.faces for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
    assert (1, 2) in edges and (0, 3) not in edges
    p[1, 1, 2] -= 1.6
    p[0, 1, 2] += 0.8
    mesh, _ = grid_mesh(p)
    edges = {tuple(sorted(e)) for f in mesh.faces for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
    assert (0, 3) in edges


@pytest.mark.parametrize("missing", [(0, 0), (0, 1), (1, 0), (1, 1)])
def test_three_corners_make_one_triangle_facing_the_camera(missing: tuple[int, int]) -> None:
    p = _plane(2, 2)
    p[missing] = np.nan
    mesh, index = grid_mesh(p)
    assert len(mesh.faces) == 1 and index[missing] == -1
    np.testing.assert_allclose(_normals(mesh)[0], [0.0, 0.0, -1.0], atol=1e-12)


def test_edge_limit_cuts_depth_steps() -> None:
    p = _plane(6, 6)
    p[:, 3:, 2] += 50.0  # a step between columns 2 and 3
    mesh, _ = grid_mesh(p, focal_px=100.0, max_edge_factor=6.0)  # footprint 1 mm at z = 100: limit ~6 mm
    assert len(mesh.faces) == 2 * 5 * 2 + 2 * 5 * 2
    with pytest.raises(ReconstructionError):
        grid_mesh(np.full((3, 3, 3), np.nan))


def test_poisson_closes_a_sampled_sphere(rng: np.random.Generator) -> None:
    d = rng.normal(size=(4000, 3))
    points = 20.0 * d / np.linalg.norm(d, axis=1, keepdims=True) + [0.0, 0.0, 200.0]
    mesh = poisson_mesh(points, normals=(points - [0.0, 0.0, 200.0]) / 20.0, depth=6, density_quantile=0.0)
    tm = mesh.to_trimesh()
    r = np.linalg.norm(mesh.vertices_mm - [0.0, 0.0, 200.0], axis=1)
    assert tm.is_watertight and abs(np.median(r) - 20.0) < 0.3  # octree depth 6 over ~44 mm: 0.7 mm cells


def test_bands_of_rows_mesh_every_block_once(rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch) -> None:
    import asbuilt.scan.structured_light.mesh as mesh_module

    p = _plane(75, 40)
    p[rng.random((75, 40)) < 0.2] = np.nan
    valid = np.isfinite(p).all(axis=2)
    monkeypatch.setattr(mesh_module, "_BAND_ROWS", 10_000)
    whole, index = grid_mesh(p, workers=1)
    monkeypatch.setattr(mesh_module, "_BAND_ROWS", 8)  # 74 block rows: 10 bands, the last one short
    banded, index2 = grid_mesh(p, workers=3)
    np.testing.assert_array_equal(banded.faces, whole.faces)
    np.testing.assert_array_equal(index2, index)
    corners = valid[:-1, :-1].astype(int) + valid[:-1, 1:] + valid[1:, :-1] + valid[1:, 1:]
    assert len(whole.faces) == 2 * np.sum(corners == 4) + np.sum(corners == 3)
    assert len(np.unique(np.sort(whole.faces, axis=1), axis=0)) == len(whole.faces)
