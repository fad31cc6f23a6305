"""CPU ray casting against a scene: the objects' meshes (Open3D ``RaycastingScene``) and the table plane.

Open3D intersects in float32; every hit is refined in float64 by intersecting the ray with the plane
of the triangle it hit (found by its triangle id), so hit distances and points are exact to ~1e-12
relative (the choice *which* triangle is hit near a silhouette stays float32: ~1e-7 relative). The
table z = 0 is intersected analytically in float64.

``open3d`` is imported only when a :class:`SceneRaycaster` is built.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InvalidValueError
from asbuilt.synth.scene import Scene

__all__ = ["BACKGROUND_ID", "TABLE_ID", "RayHits", "SceneRaycaster"]

BACKGROUND_ID = -1
TABLE_ID = 0
_INVALID = np.uint32(0xFFFFFFFF)


@dataclass(frozen=True, slots=True)
class RayHits:
    """First hits of N rays.

    Attributes
    ----------
    t : (N,) float64
        Hit distance in units of each ray's direction length (inf where nothing is hit).
    points_world_mm : (N, 3) float64
        Hit points (NaN where nothing is hit).
    normals_world : (N, 3) float64
        Outward unit normal of the surface hit (the mesh's face normal; +z for the table), NaN where none.
    object_id : (N,) int32
        -1 nothing, 0 the table, >= 1 the object's id.
    triangle_id : (N,) int64
        Index of the triangle hit in the object's mesh (-1 for the table and for misses).
    """

    t: np.ndarray
    points_world_mm: np.ndarray
    normals_world: np.ndarray
    object_id: np.ndarray
    triangle_id: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        """(N,) bool: something was hit."""
        return self.object_id >= TABLE_ID

    def __len__(self) -> int:
        return int(self.t.shape[0])


def _as_rays(origins: npt.ArrayLike, directions: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    o = np.asarray(origins, dtype=np.float64)
    o = np.broadcast_to(o.reshape(-1, 3) if o.ndim == 2 else o.reshape(1, 3), d.shape)
    return o, d


class SceneRaycaster:
    """Casts rays against a :class:`~asbuilt.synth.scene.Scene` (objects and table).

    Parameters
    ----------
    scene : Scene
        Its objects are placed in the world once, here.
    """

    def __init__(self, scene: Scene) -> None:
        import open3d as o3d

        self.scene = scene
        self._o3d = o3d
        self._rc: Any = o3d.t.geometry.RaycastingScene()
        self._object_ids: list[int] = []
        self._v0: list[np.ndarray] = []
        self._normals: list[np.ndarray] = []
        self._lookup: dict[int, int] = {}
        for obj in scene.objects:
            vertices = obj.world_from_object.apply(obj.mesh.vertices_mm)
            faces = obj.mesh.faces
            tri = vertices[faces]
            n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            length = np.linalg.norm(n, axis=1, keepdims=True)
            n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
            gid = self._rc.add_triangles(o3d.core.Tensor.from_numpy(np.ascontiguousarray(vertices, dtype=np.float32)),
                                         o3d.core.Tensor.from_numpy(np.ascontiguousarray(faces, dtype=np.uint32)))
            self._lookup[int(gid)] = len(self._object_ids)
            self._object_ids.append(obj.object_id)
            self._v0.append(tri[:, 0].copy())
            self._normals.append(n)
        self._has_meshes = bool(scene.objects)
        scale = 1.0
        for v0 in self._v0:
            scale = max(scale, float(np.abs(v0).max()))
        self.epsilon_mm = 1e-3 * max(1.0, scale / 1000.0)
        """Offset along the normal for rays leaving a surface (shadow and projector rays), mm."""

    # ------------------------------------------------------------------------------------------

    def _table_t(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        t = np.full(len(d), np.inf)
        table = self.scene.table
        if table is None:
            return t
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = -o[:, 2] / d[:, 2]
        ok = np.isfinite(tt) & (tt > 0.0)
        if table.half_size_mm is not None:
            t_ok = np.where(ok, tt, 0.0)
            x = o[:, 0] + t_ok * d[:, 0]
            y = o[:, 1] + t_ok * d[:, 1]
            ok &= (np.abs(x) <= table.half_size_mm[0]) & (np.abs(y) <= table.half_size_mm[1])
        t[ok] = tt[ok]
        return t

    def _o3d_rays(self, o: np.ndarray, d: np.ndarray) -> Any:
        rays = np.empty((len(d), 6), dtype=np.float32)
        rays[:, :3] = o
        rays[:, 3:] = d
        return self._o3d.core.Tensor.from_numpy(rays)

    def cast(self, origins: npt.ArrayLike, directions: npt.ArrayLike) -> RayHits:
        """First hits of rays ``origins + t * directions`` (t > 0).

        Parameters
        ----------
        origins : (N, 3) or (3,) float64
            Ray origins in the world (mm).
        directions : (N, 3) float64
            Directions, any non-zero length (``t`` is measured in their length).
        """
        o, d = _as_rays(origins, directions)
        n = len(d)
        t = np.full(n, np.inf)
        object_id = np.full(n, BACKGROUND_ID, dtype=np.int32)
        triangle_id = np.full(n, -1, dtype=np.int64)
        normals = np.full((n, 3), np.nan)
        if n and self._has_meshes:
            result = self._rc.cast_rays(self._o3d_rays(o, d))
            geometry = result["geometry_ids"].numpy()
            primitive = result["primitive_ids"].numpy().astype(np.int64)
            t_hit = result["t_hit"].numpy().astype(np.float64)
            for gid, index in self._lookup.items():
                sel = np.flatnonzero(geometry == gid)
                if sel.size == 0:
                    continue
                tri = primitive[sel]
                nrm = self._normals[index][tri]
                denom = np.einsum("ij,ij->i", nrm, d[sel])
                with np.errstate(divide="ignore", invalid="ignore"):
                    refined = np.einsum("ij,ij->i", nrm, self._v0[index][tri] - o[sel]) / denom
                good = np.isfinite(refined) & (np.abs(denom) > 1e-12) & (refined > 0.0)
                t[sel] = np.where(good, refined, t_hit[sel])
                object_id[sel] = self._object_ids[index]
                triangle_id[sel] = tri
                normals[sel] = nrm
        t_table = self._table_t(o, d)
        table_wins = t_table < t
        t[table_wins] = t_table[table_wins]
        object_id[table_wins] = TABLE_ID
        triangle_id[table_wins] = -1
        normals[table_wins] = (0.0, 0.0, 1.0)
        hit = object_id >= TABLE_ID
        points = np.full((n, 3), np.nan)
        points[hit] = o[hit] + t[hit, None] * d[hit]
        return RayHits(t, points, normals, object_id, triangle_id)

    def occluded(self, origins: npt.ArrayLike, directions: npt.ArrayLike, *, t_max: float = np.inf) -> np.ndarray:
        """(N,) bool: something lies on ``origins + t * directions`` for ``0 < t < t_max``.

        For a segment to a point, pass ``directions = point - origins`` and ``t_max = 1``.
        """
        o, d = _as_rays(origins, directions)
        out = np.zeros(len(d), dtype=bool)
        if len(d) == 0:
            return out
        if self._has_meshes:
            far = float(t_max) if np.isfinite(t_max) else float("inf")
            out = self._rc.test_occlusions(self._o3d_rays(o, d), tnear=0.0, tfar=far).numpy().astype(bool)
        if self.scene.table is not None:
            out |= self._table_t(o, d) < t_max
        return out

    def offset_points(self, points_world_mm: np.ndarray, normals_world: np.ndarray,
                      towards: np.ndarray) -> np.ndarray:
        """Move surface points by ``epsilon_mm`` along their normal, to the side of ``towards`` (N, 3) directions."""
        side = np.sign(np.einsum("ij,ij->i", normals_world, towards))
        side[side == 0] = 1.0
        return points_world_mm + (self.epsilon_mm * side)[:, None] * normals_world

    def visible_from(self, points_world_mm: np.ndarray, normals_world: np.ndarray,
                     eye_mm: npt.ArrayLike) -> np.ndarray:
        """(N,) bool: the segment from each surface point (offset along its normal) to ``eye_mm`` is free."""
        eye = np.asarray(eye_mm, dtype=np.float64).reshape(3)
        if points_world_mm.shape[0] == 0:
            return np.zeros(0, dtype=bool)
        if not np.isfinite(points_world_mm).all():
            raise InvalidValueError("SceneRaycaster.visible_from: points must be finite (select the hits first)")
        towards = eye[None, :] - points_world_mm
        start = self.offset_points(points_world_mm, normals_world, towards)
        return ~self.occluded(start, eye[None, :] - start, t_max=1.0)
