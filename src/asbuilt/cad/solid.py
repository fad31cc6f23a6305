"""Solids from measured profiles (build123d / OCCT): extrusion, and intersection of extruded silhouettes.

A loop of :mod:`asbuilt.geometry` primitives (lines, arcs, one circle) becomes an exact OCCT wire
(``Edge.make_line``, ``Edge.make_three_point_arc``, ``Edge.make_circle``), the outline and hole wires a
planar face, and the face an extruded solid. Views of a part with a varying cross-section combine by
intersecting each view's silhouette extruded along its viewing direction (beyond the source, which
stops at uniform sections). build123d loads only when these functions run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from asbuilt.errors import ReconstructionError
from asbuilt.geometry.profile import Arc2D, Circle2D, Line2D

__all__ = ["extrude_loops", "face_from_loops", "intersect_silhouettes", "solid_to_mesh", "wire_from_loop"]

Primitive = Line2D | Arc2D | Circle2D


def wire_from_loop(loop: Sequence[Primitive]) -> Any:
    """A closed build123d ``Wire`` in the plane z = 0 from a loop of primitives (mm)."""
    from build123d import Edge, Wire

    edges = []
    for p in loop:
        if isinstance(p, Circle2D):
            from build123d import Plane

            edges.append(Edge.make_circle(float(p.radius_mm), Plane.XY.offset(0).shift_origin(
                (float(p.center_mm[0]), float(p.center_mm[1]), 0.0))))
        elif isinstance(p, Arc2D):
            mid = p.point_at(p.start_angle_rad + 0.5 * p.sweep_rad)
            edges.append(Edge.make_three_point_arc(_v(p.start_mm), _v(mid), _v(p.end_mm)))
        else:
            if p.length_mm > 0:
                edges.append(Edge.make_line(_v(p.start_mm), _v(p.end_mm)))
    try:
        wire = Wire(edges)
    except Exception as exc:  # OCCT raises its own types
        raise ReconstructionError(f"the profile does not form a closed wire ({exc})") from None
    if not wire.is_closed:
        raise ReconstructionError("the profile's primitives do not close into a loop",
                                  hint="the outline may be broken by the background; retake the photo")
    return wire


def _v(p: np.ndarray) -> tuple[float, float, float]:
    return (float(p[0]), float(p[1]), 0.0)


def face_from_loops(outline: Sequence[Primitive], holes: Sequence[Sequence[Primitive]] = ()) -> Any:
    """A planar build123d ``Face`` (z = 0): the outline minus the holes."""
    from build123d import Face

    outer = wire_from_loop(outline)
    inner = [wire_from_loop(h) for h in holes]
    try:
        face = Face(outer, inner)
    except Exception as exc:
        raise ReconstructionError(f"the profile cannot be turned into a face ({exc})") from None
    if face.area <= 0:
        raise ReconstructionError("the profile encloses no area")
    return face


def extrude_loops(outline: Sequence[Primitive], holes: Sequence[Sequence[Primitive]] = (), *,
                  thickness_mm: float) -> Any:
    """The profile extruded along +z from z = 0 to ``thickness_mm``: a build123d ``Solid``."""
    from build123d import extrude

    if not (math.isfinite(thickness_mm) and thickness_mm > 0):
        raise ReconstructionError(f"the extrusion thickness must be > 0 mm, got {thickness_mm}")
    solid = extrude(face_from_loops(outline, holes), amount=float(thickness_mm))
    return solid


def intersect_silhouettes(views: Sequence[tuple[Sequence[Primitive], Sequence[Sequence[Primitive]], str]],
                          *, depth_mm: float) -> Any:
    """Intersection of silhouettes extruded through a box of ``depth_mm`` along their view axes.

    ``views``: ``(outline, holes, axis)`` with ``axis`` ``"top"`` (profile in x, y; extruded along z),
    ``"front"`` (profile in x, z; along y) or ``"side"`` (profile in y, z; along x). Each profile is
    centred on its own axis: the part's centre must lie at the origin of every view's frame.
    """
    from build123d import Axis, Pos, extrude

    result = None
    for outline, holes, axis in views:
        face = face_from_loops(outline, holes)
        prism = Pos(0, 0, -depth_mm / 2.0) * extrude(face, amount=depth_mm)
        if axis == "front":
            prism = prism.rotate(Axis.X, 90)
        elif axis == "side":
            prism = prism.rotate(Axis.X, 90).rotate(Axis.Z, 90)
        elif axis != "top":
            raise ReconstructionError(f"unknown view axis {axis!r} (use top, front, side)")
        result = prism if result is None else result & prism
    if result is None or result.volume <= 0:
        raise ReconstructionError("the silhouettes do not intersect in a solid",
                                  hint="check that the views show the same part and are centred alike")
    return result


def solid_to_mesh(solid: Any, *, chordal_tolerance_mm: float = 0.01) -> Any:
    """Tessellate a solid (an :class:`asbuilt.geometry.Mesh`, watertight, outward)."""
    import trimesh

    from asbuilt.geometry import Mesh
    from asbuilt.io.cad import tessellate

    mesh, _ = tessellate(solid, chordal_tolerance_mm=chordal_tolerance_mm)
    tm = trimesh.Trimesh(mesh.vertices_mm, mesh.faces, process=False)
    tm.merge_vertices(digits_vertex=8)  # faces share their seams: weld them for a watertight STL
    return Mesh(np.asarray(tm.vertices, dtype=np.float64), np.asarray(tm.faces, dtype=np.int64))
