"""Triangle meshes in millimetres."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from asbuilt.errors import InvalidValueError
from asbuilt.geometry._arrays import frozen_array, frozen_optional

if TYPE_CHECKING:
    from asbuilt.frames import Rigid3

__all__ = ["Mesh"]


@dataclass(frozen=True, slots=True)
class Mesh:
    """A triangle mesh.

    Attributes
    ----------
    vertices_mm : (V, 3) float64
        Vertex coordinates in mm, finite.
    faces : (F, 3) int64
        Vertex indices of each triangle, counter-clockwise seen from outside (normals point out).
    vertex_colors : (V, 3) uint8 or None
        RGB colour per vertex.
    """

    vertices_mm: np.ndarray
    faces: np.ndarray
    vertex_colors: np.ndarray | None = None

    def __post_init__(self) -> None:
        vertices = frozen_array(self.vertices_mm, "vertices_mm", (None, 3), owner="Mesh")
        faces = frozen_array(self.faces, "faces", (None, 3), dtype=np.int64, owner="Mesh")
        if faces.size and (faces.min() < 0 or faces.max() >= vertices.shape[0]):
            raise InvalidValueError(
                f"Mesh.faces: indices must lie in [0, {vertices.shape[0] - 1}], "
                f"got [{faces.min()}, {faces.max()}]"
            )
        colors = frozen_optional(
            self.vertex_colors, "vertex_colors", (vertices.shape[0], 3), dtype=np.uint8, owner="Mesh"
        )
        object.__setattr__(self, "vertices_mm", vertices)
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "vertex_colors", colors)

    @property
    def triangles_mm(self) -> np.ndarray:
        """(F, 3, 3) float64 corner coordinates of every triangle."""
        return self.vertices_mm[self.faces]

    def face_normals(self) -> np.ndarray:
        """(F, 3) unit normals (zero for degenerate triangles)."""
        t = self.triangles_mm
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, length, out=np.zeros_like(n), where=length > 0)

    def area_mm2(self) -> float:
        """Surface area in mm²."""
        t = self.triangles_mm
        return float(0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum())

    def bounds_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """(min (3,), max (3,)) of the vertices."""
        if self.vertices_mm.shape[0] == 0:
            raise InvalidValueError("Mesh: no vertices")
        return self.vertices_mm.min(axis=0), self.vertices_mm.max(axis=0)

    def transformed(self, b_from_a: Rigid3) -> Mesh:
        """The mesh moved by a rigid transform."""
        return Mesh(b_from_a.apply(self.vertices_mm), self.faces, self.vertex_colors)

    def to_trimesh(self) -> Any:
        """A ``trimesh.Trimesh`` (not processed: vertices and faces kept as they are)."""
        import trimesh

        mesh = trimesh.Trimesh(self.vertices_mm.copy(), self.faces.copy(), process=False)
        if self.vertex_colors is not None:
            mesh.visual.vertex_colors = np.column_stack(  # type: ignore[union-attr]
                [self.vertex_colors, np.full(len(self.vertex_colors), 255, np.uint8)]
            )
        return mesh

    @classmethod
    def from_trimesh(cls, mesh: Any) -> Mesh:
        """From a ``trimesh.Trimesh`` in mm (vertex colours kept when present)."""
        colors = None
        visual = getattr(mesh, "visual", None)
        if visual is not None and getattr(visual, "kind", None) == "vertex":
            colors = np.asarray(visual.vertex_colors)[:, :3]
        return cls(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64), colors)

    def to_open3d(self) -> Any:
        """A legacy ``open3d.geometry.TriangleMesh``."""
        import open3d as o3d

        mesh = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(np.array(self.vertices_mm)),
            o3d.utility.Vector3iVector(self.faces.astype(np.int32)),
        )
        if self.vertex_colors is not None:
            mesh.vertex_colors = o3d.utility.Vector3dVector(self.vertex_colors / 255.0)
        return mesh

    @classmethod
    def from_open3d(cls, mesh: Any) -> Mesh:
        """From a legacy ``open3d.geometry.TriangleMesh`` in mm."""
        colors = None
        if mesh.has_vertex_colors():
            colors = np.round(np.asarray(mesh.vertex_colors) * 255.0).astype(np.uint8)
        return cls(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.triangles, dtype=np.int64), colors)
