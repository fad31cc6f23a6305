"""CAD surfaces prepared for closest-point queries, and the point samplers the alignment uses.

Two targets share one small protocol (``origin_mm``, ``radius_mm``, ``closest_centered``):

- :class:`MeshSurface` answers with the exact closest point on the CAD triangles (Open3D
  ``RaycastingScene``); only the triangle id comes from Open3D's float32 query, the residual used by
  the fit is recomputed in float64 from that triangle's plane.
- :class:`SampledSurface` answers with the nearest of a set of sampled CAD points and its normal
  (point-to-plane on samples, the classic ICP target).

All coordinates in millimetres.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from asbuilt.compare._closest import closest_on_triangles, z_order
from asbuilt.errors import InputError
from asbuilt.geometry.mesh import Mesh

__all__ = ["Closest", "MeshSurface", "SampledSurface", "Surface", "voxel_subsample"]


@dataclass(frozen=True, slots=True)
class Closest:
    """Closest points of a batch of queries (all arrays row-aligned with the queries).

    Attributes
    ----------
    normals : (M, 3) float64
        Unit outward normal of the surface at the closest point (the triangle's, or the sample's).
    plane_mm : (M,) float64
        Signed point-to-plane residual ``n · (q - foot)``, positive outside the material.
    distance_mm : (M,) float64
        Unsigned distance to the closest surface point (point-to-triangle for meshes).
    """

    normals: np.ndarray
    plane_mm: np.ndarray
    distance_mm: np.ndarray


class Surface(Protocol):
    """What the ICP needs from a target: a centring origin, a size, and closest points."""

    @property
    def origin_mm(self) -> np.ndarray:  # (3,) centre of the CAD's bounding box
        ...

    @property
    def radius_mm(self) -> float:  # half the bounding-box diagonal
        ...

    def closest_centered(self, queries_c: np.ndarray, *, exact: bool = True) -> Closest:  # relative to origin_mm
        ...


def _rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


class MeshSurface:
    """A CAD mesh ready for exact point-to-triangle closest-point queries.

    Parameters
    ----------
    mesh : Mesh
        The nominal CAD as triangles (mm), outward normals (counter-clockwise faces).

    Notes
    -----
    Open3D's ``RaycastingScene`` works in float32, whose resolution at 100 mm is ~1e-5 mm. The
    triangles are therefore moved so that the centre of the CAD's bounding box is the origin before
    the cast (resolution ~3e-6 mm at 50 mm from the centre), and the queries are made in that
    centred frame. The ICP residual is recomputed in float64 from the plane of the triangle Open3D
    names, so float32 only decides *which* triangle is closest, not the residual's value.
    """

    def __init__(self, mesh: Mesh) -> None:
        if mesh.faces.shape[0] == 0:
            raise InputError("CAD mesh has no triangles", hint="check that the CAD file was read correctly")
        lo, hi = mesh.bounds_mm()
        self.mesh = mesh
        self._origin = (lo + hi) / 2.0
        self._radius = float(np.linalg.norm(hi - lo) / 2.0)
        tri = mesh.vertices_mm[mesh.faces] - self._origin  # (F, 3, 3) centred, float64
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        double_area = np.linalg.norm(cross, axis=1)
        if not np.isfinite(self._radius) or self._radius <= 0.0 or double_area.sum() <= 0.0:
            raise InputError("CAD mesh has zero area", hint="the CAD must be a surface, not a point or a line")
        self._normals = np.divide(cross, double_area[:, None], out=np.zeros_like(cross), where=double_area[:, None] > 0)
        self._offsets = np.einsum("fi,fi->f", self._normals, tri[:, 0])
        self._face_area = 0.5 * double_area
        self.area_mm2 = float(self._face_area.sum())
        self._tri_c = tri
        self._scene: Any = None
        self._ring: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def origin_mm(self) -> np.ndarray:
        """(3,) float64 centre of the CAD's bounding box, the origin of the centred frame (mm)."""
        return self._origin

    @property
    def radius_mm(self) -> float:
        """Half the CAD's bounding-box diagonal (mm)."""
        return self._radius

    def _get_scene(self) -> Any:
        if self._scene is None:
            import open3d as o3d

            scene = o3d.t.geometry.RaycastingScene()
            # float32 in the centred frame: see the class notes
            vertices = np.ascontiguousarray(self.mesh.vertices_mm - self._origin, dtype=np.float32)
            scene.add_triangles(
                o3d.core.Tensor.from_numpy(vertices),
                o3d.core.Tensor.from_numpy(np.ascontiguousarray(self.mesh.faces, dtype=np.uint32)),
            )
            self._scene = scene
        return self._scene

    def closest_centered(self, queries_c: np.ndarray, *, exact: bool = True) -> Closest:
        """Closest points on the triangles for (M, 3) queries given relative to ``origin_mm``.

        With ``exact=False`` the float64 re-solve near edges (see below) is skipped: faster, and the
        distances of a few points near thin triangles may be too large by up to ~0.03 mm.
        """
        import open3d as o3d

        scene = self._get_scene()
        queries_c = np.asarray(queries_c, dtype=np.float64)
        # float32 relative to the CAD centre (see the class notes), in Z-order (a faster search; the
        # answers are put back in the queries' order)
        order = np.argsort(z_order(queries_c))
        answer = scene.compute_closest_points(
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(queries_c[order], dtype=np.float32))
        )
        face = np.empty(order.size, dtype=np.int64)
        face[order] = answer["primitive_ids"].numpy()
        uv = np.empty((order.size, 2), dtype=np.float32)
        uv[order] = answer["primitive_uvs"].numpy()
        foot_c = np.empty((order.size, 3), dtype=np.float32)
        foot_c[order] = answer["points"].numpy()
        distance = np.abs(np.einsum("mi,mi->m", self._normals[face], queries_c) - self._offsets[face])
        # Open3D's answer is exact inside a triangle. When it names an edge or a corner it is sometimes
        # not the closest triangle (seen on fans of thin coplanar triangles, off by up to ~0.03 mm), so
        # those queries are re-solved in float64 over the triangles around the named one.
        # Far from the surface (beyond 5 % of the half-diagonal) such an error does not matter: there the
        # float32 foot point gives the distance.
        edge = ~((uv[:, 0] > 0.0) & (uv[:, 1] > 0.0) & (uv.sum(axis=1) < 1.0))
        if edge.any():
            foot_distance = np.linalg.norm(queries_c[edge] - foot_c[edge], axis=1)
            distance[edge] = np.maximum(distance[edge], foot_distance)
            near = np.flatnonzero(edge)[foot_distance < 0.05 * self._radius]
            if exact and near.size:
                face[near], distance[near] = self._local_closest(queries_c[near], face[near])
        normals = self._normals[face]
        plane = np.einsum("mi,mi->m", normals, queries_c) - self._offsets[face]
        return Closest(normals, plane, np.maximum(distance, np.abs(plane)))

    def _local_closest(self, queries_c: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact float64 closest triangle among those sharing a vertex with ``faces`` (two rounds)."""
        if self._ring is None:
            from scipy.sparse import csr_matrix

            f = self.mesh.faces
            incidence = csr_matrix(
                (np.ones(f.size, dtype=np.int32), (np.repeat(np.arange(f.shape[0]), 3), f.ravel())),
                shape=(f.shape[0], self.mesh.vertices_mm.shape[0]),
            )
            ring = (incidence @ incidence.T).tocsr()
            ring.sort_indices()
            self._ring = (ring.indptr, ring.indices.astype(np.int64))
        indptr, indices = self._ring
        best_face = faces.copy()
        best = _point_triangle_distance(queries_c, self._tri_c[best_face])
        todo = np.arange(best_face.size)
        for _ in range(2):  # the second round only for the queries whose face changed in the first
            if todo.size == 0:
                break
            around = best_face[todo]
            counts = indptr[around + 1] - indptr[around]
            owner = np.repeat(todo, counts)
            offset = np.arange(owner.size) - np.repeat(np.cumsum(counts) - counts, counts)
            cand = indices[np.repeat(indptr[around], counts) + offset]
            dist = _point_triangle_distance(queries_c[owner], self._tri_c[cand])
            order = np.lexsort((dist, owner))
            first = np.ones(order.size, dtype=bool)
            first[1:] = owner[order][1:] != owner[order][:-1]
            pick = order[first]
            better = dist[pick] < best[owner[pick]]
            moved = owner[pick][better]
            best[moved] = dist[pick][better]
            best_face[moved] = cand[pick][better]
            todo = moved
        return best_face, best

    def sample(self, count: int, rng: np.random.Generator | int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Area-uniform random points on the CAD surface.

        Parameters
        ----------
        count : int
            Number of points.
        rng : numpy.random.Generator or int or None
            Randomness.

        Returns
        -------
        points_mm : (count, 3) float64
            Points on the triangles, in the CAD frame (mm).
        normals : (count, 3) float64
            Outward unit normals of the triangles they lie on.
        """
        gen = _rng(rng)
        cdf = np.cumsum(self._face_area)
        face = np.searchsorted(cdf, gen.uniform(0.0, cdf[-1], count), side="right")
        face = np.minimum(face, len(cdf) - 1)
        u, v = gen.uniform(size=(2, count))
        flip = u + v > 1.0
        u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
        tri = self._tri_c[face]
        points = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
        return points + self._origin, self._normals[face].copy()


class SampledSurface:
    """Sampled CAD points with normals as an ICP target (point-to-plane on the nearest sample).

    Parameters
    ----------
    points_mm : (M, 3) float64
        Points on the CAD surface (mm).
    normals : (M, 3) float64
        Their unit outward normals.
    workers : int
        Threads of the KD-tree queries (``-1``: all cores; ``1`` when another process may keep a core
        busy and the queries are small).
    """

    def __init__(self, points_mm: npt.ArrayLike, normals: npt.ArrayLike, *, workers: int = -1) -> None:
        from scipy.spatial import cKDTree

        points = np.asarray(points_mm, dtype=np.float64)
        normal = np.asarray(normals, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] < 3 or normal.shape != points.shape:
            raise InputError(
                f"SampledSurface: expected (M, 3) points (M >= 3) and normals of the same shape, "
                f"got {points.shape} and {normal.shape}"
            )
        if not (np.isfinite(points).all() and np.isfinite(normal).all()):
            raise InputError("SampledSurface: points and normals must be finite")
        lo, hi = points.min(axis=0), points.max(axis=0)
        self._origin = (lo + hi) / 2.0
        self._radius = float(np.linalg.norm(hi - lo) / 2.0)
        self.points_c = points - self._origin
        length = np.linalg.norm(normal, axis=1, keepdims=True)
        self.normals = np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)
        self._tree = cKDTree(self.points_c)
        self._workers = int(workers)

    @property
    def origin_mm(self) -> np.ndarray:
        """(3,) float64 centre of the samples' bounding box (mm)."""
        return self._origin

    @property
    def radius_mm(self) -> float:
        """Half the samples' bounding-box diagonal (mm)."""
        return self._radius

    def closest_centered(self, queries_c: np.ndarray, *, exact: bool = True) -> Closest:
        """Nearest sample and its normal for (M, 3) queries relative to ``origin_mm``."""
        _, index = self._tree.query(queries_c, workers=self._workers)
        normals = self.normals[index]
        plane = np.einsum("mi,mi->m", normals, queries_c - self.points_c[index])
        return Closest(normals, plane, np.abs(plane))


def _point_triangle_distance(q: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(M,) float64 distances of points q (M, 3) to triangles tri (M, 3, 3)."""
    foot, _ = closest_on_triangles(q, tri[:, 0], tri[:, 1], tri[:, 2])
    return np.asarray(np.linalg.norm(q - foot, axis=1))


def voxel_subsample(
    points_mm: np.ndarray,
    voxel_mm: float,
    *,
    max_points: int | None = None,
    rng: np.random.Generator | int | None = None,
) -> np.ndarray:
    """Indices of one original point per occupied voxel (no averaging), optionally capped.

    Unlike Open3D's ``voxel_down_sample`` no point is moved: averaging points in a voxel puts them
    inside the material at edges and corners, which would read as deviation.

    Parameters
    ----------
    points_mm : (N, 3) float64
        Finite points (mm).
    voxel_mm : float
        Edge of the voxel grid (mm), > 0.
    max_points : int, optional
        Keep at most this many of the selected points (a random subset).
    rng : numpy.random.Generator or int or None
        Which point represents a voxel, and which voxels survive the cap.

    Returns
    -------
    (K,) int64
        Indices into ``points_mm``.
    """
    gen = _rng(rng)
    n = points_mm.shape[0]
    order = gen.permutation(n)
    cells = np.floor((points_mm[order] - points_mm.min(axis=0)) / voxel_mm).astype(np.int64)
    # one int64 key per cell, ordered as the cells' rows are (numpy's row-wise unique sorts records, ~5x slower)
    span = cells.max(axis=0) + 1
    _, first = np.unique((cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2], return_index=True)
    index = order[first]
    if max_points is not None and index.size > max_points:
        index = gen.choice(index, size=max_points, replace=False)
    return np.sort(index)
