"""Signed closest points on a triangle mesh: Open3D finds the triangle, float64 numpy does the rest.

Why hand-written code: Open3D's ``RaycastingScene`` is the fastest closest-point engine we have
(BVH, multi-threaded), but it works in float32 only and its ``compute_signed_distance`` decides the
sign by ray parity, which is wrong for a mesh that is not watertight. trimesh is float64 but ~40x
slower and its sign is the opposite of ours. So Open3D only answers *which triangle* is closest (in a
frame centred on the mesh, where float32 resolves ~3e-6 mm at 50 mm from the centre); the closest
point on that triangle is recomputed here in float64 (Ericson, *Real-Time Collision Detection*,
§5.1.5, vectorised), which also says whether it lies inside the triangle, on an edge or on a
vertex. The sign comes from the angle-weighted pseudo-normal of that feature (Bærentzen & Aanæs,
"Signed distance computation using the angle weighted pseudonormal", IEEE TVCG 2005): the dot
product of ``query - closest`` with the pseudo-normal of the closest feature has the sign of the
true inside/outside state on a closed, consistently oriented mesh, and it stays right near the
edges and corners of an open mesh where the normal of the closest face alone is not enough.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from asbuilt.errors import InputError
from asbuilt.geometry._arrays import unique_with_inverse
from asbuilt.geometry.mesh import Mesh

__all__ = ["FEATURE_NAMES", "MeshHits", "MeshQuery", "closest_on_triangles", "unique_pairs", "z_order"]

# feature codes of the closest point on a triangle (a, b, c)
INTERIOR = 0
EDGE_AB, EDGE_BC, EDGE_CA = 1, 2, 3
VERTEX_A, VERTEX_B, VERTEX_C = 4, 5, 6
FEATURE_NAMES = ("face", "edge", "edge", "edge", "vertex", "vertex", "vertex")


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", u, v)


def closest_on_triangles(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Closest point of each query on its own triangle, in float64, and the feature it lies on.

    Parameters
    ----------
    p, a, b, c : (M, 3) float64
        Queries and the corners of the triangle paired with each (mm).

    Returns
    -------
    foot : (M, 3) float64
        Closest point on the triangle (mm).
    feature : (M,) int8
        0 inside the triangle, 1/2/3 on edge ab/bc/ca, 4/5/6 on vertex a/b/c (Voronoi regions of the
        triangle, tested in Ericson's order so that every query gets exactly one).
    """
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = _dot(ab, ap)
    d2 = _dot(ac, ap)
    bp = p - b
    d3 = _dot(ab, bp)
    d4 = _dot(ac, bp)
    cp = p - c
    d5 = _dot(ab, cp)
    d6 = _dot(ac, cp)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4

    in_a = (d1 <= 0.0) & (d2 <= 0.0)
    in_b = (d3 >= 0.0) & (d4 <= d3)
    in_ab = (vc <= 0.0) & (d1 >= 0.0) & (d3 <= 0.0)
    in_c = (d6 >= 0.0) & (d5 <= d6)
    in_ac = (vb <= 0.0) & (d2 >= 0.0) & (d6 <= 0.0)
    in_bc = (va <= 0.0) & ((d4 - d3) >= 0.0) & ((d5 - d6) >= 0.0)
    feature = np.select(
        [in_a, in_b, in_ab, in_c, in_ac, in_bc],
        [VERTEX_A, VERTEX_B, EDGE_AB, VERTEX_C, EDGE_CA, EDGE_BC],
        default=INTERIOR,
    ).astype(np.int8)

    # barycentric weights (v on b, w on c) of the foot: inside the triangle from the areas; on an edge or a
    # vertex from that feature, computed for those queries only (a few %: 50 -> 39 ms at 262k queries)
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0.0, vb / denom, 0.0)
        w = np.where(denom != 0.0, vc / denom, 0.0)
        rest = np.flatnonzero(feature != INTERIOR)
        if rest.size:
            d1, d2, d3, d4, d5, d6 = (d[rest] for d in (d1, d2, d3, d4, d5, d6))
            t_ab = np.where(d1 - d3 != 0.0, d1 / (d1 - d3), 0.0)
            t_ac = np.where(d2 - d6 != 0.0, d2 / (d2 - d6), 0.0)
            s_bc = (d4 - d3) + (d5 - d6)
            t_bc = np.where(s_bc != 0.0, (d4 - d3) / s_bc, 0.0)
            f = feature[rest]
            v[rest] = np.select([f == EDGE_AB, f == EDGE_BC, f == VERTEX_B], [t_ab, 1.0 - t_bc, 1.0], 0.0)
            w[rest] = np.select([f == EDGE_CA, f == EDGE_BC, f == VERTEX_C], [t_ac, t_bc, 1.0], 0.0)
    foot = a + v[:, None] * ab + w[:, None] * ac
    return foot, feature


def z_order(points: np.ndarray, bits: int = 10) -> np.ndarray:
    """(N,) uint32 Morton (Z-order) key of (N, 3) finite float points on a 2**bits grid over about their bounding box.

    Sorting queries by it puts neighbouring points next to each other: Open3D's BVH searches run
    ~20-25 % faster on them than on a shuffled scan (the walk down the tree stays in cache).
    """
    if points.shape[0] == 0:
        return np.zeros(0, dtype=np.uint32)
    # the box of a strided subsample is enough for an order (a column-wise min/max over a million rows
    # costs as much as the rest); points outside it go to the grid's border cells
    sample = points[:: max(1, points.shape[0] // 4096)]
    lo = sample.min(axis=0)
    span = np.maximum(sample.max(axis=0) - lo, 1e-300)
    cells = np.clip((points - lo) * ((2**bits) / span), 0.0, 2**bits - 1).astype(np.uint32)
    # every cell index with its bits spread three apart, from a table (one lookup per axis)
    values = np.arange(2**bits, dtype=np.uint32)
    spread = np.zeros(2**bits, dtype=np.uint32)
    for bit in range(bits):
        spread |= ((values >> bit) & 1) << (3 * bit)
    return spread[cells[:, 0]] | (spread[cells[:, 1]] << 1) | (spread[cells[:, 2]] << 2)


def unique_pairs(pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``np.unique(pairs, axis=0, return_inverse=True, return_counts=True)`` for non-negative int pairs.

    Same answer, in the same (lexicographic) order, from a 1-D unique of ``a * width + b``: numpy sorts
    rows as structured records, ~10x slower (0.3 s for the 340k edge slots of a 114k-triangle mesh).

    Parameters
    ----------
    pairs : (K, 2) int64, values >= 0

    Returns
    -------
    unique : (U, 2) int64, inverse : (K,) int64, counts : (U,) int64
    """
    pairs = np.asarray(pairs, dtype=np.int64)
    width = int(pairs[:, 1].max()) + 1 if pairs.size else 1
    keys, inverse, counts = unique_with_inverse(pairs[:, 0] * width + pairs[:, 1])
    return np.column_stack([keys // width, keys % width]), inverse, counts


def _unique_rows(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(values, axis=0, return_inverse=True)`` for (N, 3) float64 without NaN, by one lexsort.

    Same rows in the same order; numpy's row-wise unique sorts structured records, several times slower.
    """
    order = np.lexsort(values.T[::-1])  # first column primary, as np.unique(axis=0)
    ordered = values[order]
    new = np.ones(len(order), dtype=bool)
    new[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    inverse = np.empty(len(order), dtype=np.int64)
    inverse[order] = np.cumsum(new) - 1
    return ordered[new], inverse


def _unit_rows(v: np.ndarray) -> np.ndarray:
    length = np.linalg.norm(v, axis=1, keepdims=True)
    return np.divide(v, length, out=np.zeros_like(v), where=length > 0.0)


def _sum_rows(index: np.ndarray, values: np.ndarray, count: int) -> np.ndarray:
    """Sum (K, 3) ``values`` into ``count`` bins by ``index`` (bincount per column: fast and ordered)."""
    return np.column_stack([np.bincount(index, weights=values[:, k], minlength=count) for k in range(3)])


@dataclass(frozen=True, slots=True)
class MeshHits:
    """Closest-point answers for a batch of finite queries (row-aligned).

    Attributes
    ----------
    triangle_id : (M,) int64
        Closest triangle (index into the original mesh's faces).
    feature : (M,) int8
        Where on it: see :func:`closest_on_triangles`.
    foot_mm : (M, 3) float64
        Closest point (mm, original frame).
    distance_mm : (M,) float64
        Signed distance, positive outside the material (pseudo-normal sign).
    """

    triangle_id: np.ndarray
    feature: np.ndarray
    foot_mm: np.ndarray
    distance_mm: np.ndarray


class MeshQuery:
    """A mesh prepared for signed closest-point queries (welding, pseudo-normals, Open3D scene).

    Parameters
    ----------
    mesh : Mesh
        Nominal surface, triangles counter-clockwise seen from outside. Triangle soups (STL) are
        welded by exact vertex position first, so that edges and vertices are shared. Zero-area
        triangles are left out of the search (they never are the unique closest triangle).

    Raises
    ------
    InputError
        No triangles, or all of zero area.
    """

    def __init__(self, mesh: Mesh) -> None:
        if mesh.faces.shape[0] == 0:
            raise InputError("the nominal mesh has no triangles", hint="check that the CAD file was read correctly")
        self.mesh = mesh
        lo, hi = mesh.bounds_mm()
        self.origin_mm = (lo + hi) / 2.0
        self.size_mm = float(np.linalg.norm(hi - lo))
        # weld by exact position (+0.0 turns -0.0 into 0.0 so that both weld)
        unique, inverse = _unique_rows(mesh.vertices_mm + 0.0)
        self.vertices_c = unique - self.origin_mm  # centred float64 corners
        tri = inverse[mesh.faces]  # (F, 3) welded vertex indices
        self.tri = tri
        corners = self.vertices_c[tri]
        cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        double_area = np.linalg.norm(cross, axis=1)
        self.area_mm2 = 0.5 * double_area
        valid = double_area > (1e-12 * max(self.size_mm, 1e-300)) ** 2
        if not valid.any():
            raise InputError("the nominal mesh has zero area", hint="the CAD must be a surface, not points or lines")
        self.face_normals = _unit_rows(cross)
        # dual basis of each triangle's edges ab, ac: (p - a) . dual = the barycentric weights (v on b, w on
        # c) of p's projection onto the triangle's plane (zero for zero-area triangles, never searched)
        ab, ac = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
        g11, g12, g22 = _dot(ab, ab), _dot(ab, ac), _dot(ac, ac)
        gram = np.where(valid, g11 * g22 - g12 * g12, 1.0)[:, None]
        self.dual_b = np.where(valid[:, None], (g22[:, None] * ab - g12[:, None] * ac) / gram, 0.0)
        self.dual_c = np.where(valid[:, None], (g11[:, None] * ac - g12[:, None] * ab) / gram, 0.0)
        n_faces = tri.shape[0]
        n_vertices = unique.shape[0]

        # edges: ab, bc, ca of every triangle, keyed by their sorted welded vertex pair
        pairs = np.stack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]], axis=1).reshape(-1, 2)
        key = np.sort(pairs, axis=1)
        _, edge_index, edge_count = unique_pairs(key)
        self.tri_edges = edge_index.reshape(n_faces, 3)  # edge id of ab, bc, ca
        self.edge_face_count = edge_count
        face_of_slot = np.repeat(np.arange(n_faces), 3)
        # edge pseudo-normal: sum of the adjacent face normals (boundary edge: its only face)
        self.edge_normals = _sum_rows(edge_index, self.face_normals[face_of_slot], edge_count.shape[0])

        # vertex pseudo-normal: face normals weighted by the triangle's angle at the vertex
        angles = np.empty((n_faces, 3))
        for k in range(3):
            u = corners[:, (k + 1) % 3] - corners[:, k]
            v = corners[:, (k + 2) % 3] - corners[:, k]
            angles[:, k] = np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), _dot(u, v))
        weighted = (angles[:, :, None] * self.face_normals[:, None, :]).reshape(-1, 3)
        self.vertex_normals = _sum_rows(tri.reshape(-1), weighted, n_vertices)

        # the (up to) two triangles on each edge, for the walk in `closest`
        slot_order = np.argsort(edge_index, kind="stable")
        first = np.searchsorted(edge_index[slot_order], np.arange(edge_count.shape[0]))
        self.edge_tris = np.full((edge_count.shape[0], 2), -1, dtype=np.int64)
        self.edge_tris[:, 0] = face_of_slot[slot_order[first]]
        two = edge_count >= 2
        self.edge_tris[two, 1] = face_of_slot[slot_order[first[two] + 1]]
        self._valid = valid
        self._scene_ids = np.flatnonzero(valid)
        self._scene = self._build_scene()

    def _build_scene(self) -> Any:
        """Open3D's ``RaycastingScene`` of the valid triangles, its search structure built (one query)."""
        import open3d as o3d

        tensor: Any = o3d.core.Tensor  # its stubs do not know numpy arrays
        scene = o3d.t.geometry.RaycastingScene()
        # float32 in the centred frame (see the module notes); zero-area triangles left out
        scene.add_triangles(
            tensor(np.asarray(self.vertices_c, dtype=np.float32)),
            tensor(np.asarray(self.tri[self._scene_ids], dtype=np.uint32)),
        )
        # Open3D builds the BVH at the first query: here, so that the preparation is all in the constructor
        scene.compute_closest_points(tensor(np.zeros((1, 3), dtype=np.float32)))
        return scene

    def closest(self, points_mm: np.ndarray) -> MeshHits:
        """Signed closest points of (M, 3) finite float64 queries in the mesh's frame (mm)."""
        import open3d as o3d

        tensor: Any = o3d.core.Tensor
        q = points_mm - self.origin_mm
        answer = self._scene.compute_closest_points(tensor(np.asarray(q, dtype=np.float32)))
        tri_id = self._scene_ids[answer["primitive_ids"].numpy().astype(np.int64)]
        # Most queries project into the inside of their triangle: the foot is that projection and the signed
        # distance the height above the face, both in float64 from one corner, the face normal and the dual
        # basis (400k queries: 0.95 -> 0.80 s, Open3D's search 0.55 s of it). The others, whose closest point
        # is on an edge or a corner, are solved in full and may move to a neighbouring triangle (see _walk).
        relative = q - self.vertices_c[self.tri[tri_id, 0]]
        v = _dot(relative, self.dual_b[tri_id])
        w = _dot(relative, self.dual_c[tri_id])
        normal = self.face_normals[tri_id]
        height = _dot(relative, normal)
        foot = q - height[:, None] * normal
        distance = np.where(height < 0.0, height, np.abs(height))  # a point on the face counts as outside
        feature = np.zeros(q.shape[0], dtype=np.int8)
        rest = np.flatnonzero(~((v >= 0.0) & (w >= 0.0) & (v + w <= 1.0)))
        if rest.size:
            q_rest = q[rest]
            corners = self.vertices_c[self.tri[tri_id[rest]]]  # (R, 3, 3)
            foot_rest, feature_rest = closest_on_triangles(q_rest, corners[:, 0], corners[:, 1], corners[:, 2])
            tri_rest, foot_rest, feature_rest = self._walk(q_rest, tri_id[rest], foot_rest, feature_rest)
            offset = q_rest - foot_rest
            sign = np.sign(_dot(offset, self.pseudo_normals(tri_rest, feature_rest)))
            tri_id[rest], foot[rest], feature[rest] = tri_rest, foot_rest, feature_rest
            distance[rest] = np.linalg.norm(offset, axis=1) * np.where(sign < 0.0, -1.0, 1.0)
        return MeshHits(tri_id, feature, foot + self.origin_mm, distance)

    def _walk(
        self, q: np.ndarray, tri_id: np.ndarray, foot: np.ndarray, feature: np.ndarray, max_steps: int = 64
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Move to a neighbouring triangle while that one's float64 closest point is nearer.

        Open3D decides in float32, and on the long slivers CAD tessellators make of planar faces its
        choice can be off by ~0.01 mm (seen on a 12k-triangle plate). The named triangle is then
        next to the right one, and its float64 closest point lies on the shared edge or corner:
        stepping across that edge (or the two edges at that corner) while the distance drops fixes it.
        """
        d2 = np.einsum("ij,ij->i", q - foot, q - foot)
        active = np.flatnonzero(feature != INTERIOR)
        for _ in range(max_steps):
            if not active.size:
                break
            moved = np.zeros(active.size, dtype=bool)
            f = feature[active]
            # edges to cross: the foot's edge, or both edges at the foot's corner
            slots = [np.where(f >= VERTEX_A, f - VERTEX_A, f - EDGE_AB),
                     np.where(f >= VERTEX_A, (f - VERTEX_A + 2) % 3, -1)]
            for slot in slots:
                use = slot >= 0
                rows = active[use]
                if not rows.size:
                    continue
                edge = self.tri_edges[tri_id[rows], slot[use]]
                pair = self.edge_tris[edge]
                other = np.where(pair[:, 0] == tri_id[rows], pair[:, 1], pair[:, 0])
                ok = (other >= 0) & self._valid[np.maximum(other, 0)]
                rows, other = rows[ok], other[ok]
                if not rows.size:
                    continue
                corners = self.vertices_c[self.tri[other]]
                f2, feat2 = closest_on_triangles(q[rows], corners[:, 0], corners[:, 1], corners[:, 2])
                dd = np.einsum("ij,ij->i", q[rows] - f2, q[rows] - f2)
                better = dd < d2[rows] * (1.0 - 1e-12)
                r = rows[better]
                tri_id[r], foot[r], feature[r], d2[r] = other[better], f2[better], feat2[better], dd[better]
                moved[np.isin(active, r)] = True
            active = active[moved & (feature[active] != INTERIOR)]
        return tri_id, foot, feature

    def pseudo_normals(self, tri_id: np.ndarray, feature: np.ndarray) -> np.ndarray:
        """(M, 3) pseudo-normal (not unit) of the feature ``feature`` of triangle ``tri_id``."""
        normal = self.face_normals[tri_id].copy()
        on_edge = (feature >= EDGE_AB) & (feature <= EDGE_CA)
        if on_edge.any():
            normal[on_edge] = self.edge_normals[self.tri_edges[tri_id[on_edge], feature[on_edge] - EDGE_AB]]
        on_vertex = feature >= VERTEX_A
        if on_vertex.any():
            normal[on_vertex] = self.vertex_normals[self.tri[tri_id[on_vertex], feature[on_vertex] - VERTEX_A]]
        return normal
