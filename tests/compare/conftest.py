"""Shared builders for the comparison tests: analytic signed distances and CAD parts from build123d."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from asbuilt.geometry import Mesh


def _box_sdf(points: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Signed distance to an axis-aligned box centred at the origin, positive outside (closed form)."""
    q = np.abs(points) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(q.max(axis=1), 0.0)
    return outside + inside


def _cylinder_sdf(points: np.ndarray, radius: float, half_height: float) -> np.ndarray:
    """Signed distance to an upright cylinder centred at the origin, positive outside (closed form)."""
    q = np.column_stack([np.hypot(points[:, 0], points[:, 1]) - radius, np.abs(points[:, 2]) - half_height])
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def _box_mesh(half: np.ndarray, *, drop_top: bool = False) -> Mesh:
    """A box as 12 outward triangles (10 without its +z face)."""
    corners = np.array([[x, y, z] for z in (-1, 1) for y in (-1, 1) for x in (-1, 1)], dtype=float) * half
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]  # -z +z -y +y -x +x
    faces = []
    for i, (a, b, c, d) in enumerate(quads):
        if drop_top and i == 1:
            continue
        faces += [(a, b, c), (a, c, d)]
    return Mesh(corners, np.array(faces))


@pytest.fixture(scope="session")
def make_cad() -> Callable[..., Any]:
    """``make_cad(shape, chordal_tolerance_mm, angular_tolerance_deg=30)`` -> CadPart (asbuilt's own tessellator)."""
    from asbuilt.cad.part import CadPart
    from asbuilt.io.cad import tessellate

    def make(shape: Any, chordal_tolerance_mm: float, angular_tolerance_deg: float = 30.0) -> CadPart:
        mesh, face_ids = tessellate(
            shape, chordal_tolerance_mm=chordal_tolerance_mm, angular_tolerance_deg=angular_tolerance_deg
        )
        return CadPart(shape, mesh, face_ids, tuple(shape.faces()), chordal_tolerance_mm, angular_tolerance_deg,
                       source="test")

    return make


def _occt_signed_distance(shape: Any, points: np.ndarray) -> np.ndarray:
    """Reference: OCCT's exact distance to the faces (BRepExtrema) and its inside test, point by point."""
    from OCP.BRep import BRep_Builder
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeVertex
    from OCP.BRepClass3d import BRepClass3d_SolidClassifier
    from OCP.BRepExtrema import BRepExtrema_DistShapeShape
    from OCP.gp import gp_Pnt
    from OCP.TopAbs import TopAbs_State
    from OCP.TopoDS import TopoDS_Compound

    faces = TopoDS_Compound()
    builder = BRep_Builder()
    builder.MakeCompound(faces)
    for face in shape.faces():
        builder.Add(faces, face.wrapped)
    out = np.empty(points.shape[0])
    for i, p in enumerate(points):
        vertex = BRepBuilderAPI_MakeVertex(gp_Pnt(*p)).Vertex()
        distance = BRepExtrema_DistShapeShape(vertex, faces).Value()
        state = BRepClass3d_SolidClassifier(shape.wrapped, gp_Pnt(*p), 1e-9).State()
        out[i] = -distance if state == TopAbs_State.TopAbs_IN else distance
    return out


@pytest.fixture(scope="session")
def box_sdf() -> Callable[..., np.ndarray]:
    """``box_sdf(points, half)``: closed-form signed distance to a centred box."""
    return _box_sdf


@pytest.fixture(scope="session")
def cylinder_sdf() -> Callable[..., np.ndarray]:
    """``cylinder_sdf(points, radius, half_height)``: closed-form signed distance to a centred cylinder."""
    return _cylinder_sdf


@pytest.fixture(scope="session")
def box_mesh() -> Callable[..., Mesh]:
    """``box_mesh(half, drop_top=False)``: a 12-triangle box mesh (open at +z with ``drop_top``)."""
    return _box_mesh


@pytest.fixture(scope="session")
def occt_sdf() -> Callable[..., np.ndarray]:
    """``occt_sdf(shape, points)``: OCCT reference signed distances (slow: ~1 ms a point)."""
    return _occt_signed_distance
