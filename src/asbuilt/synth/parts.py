"""Parametric test parts: a watertight :class:`~asbuilt.geometry.Mesh` plus its true metric dimensions.

Every part lives in its own frame: millimetres, +z up, the part resting on the plane z = 0 with the
origin at the centre of its footprint, so ``world_from_object`` for a part lying on the table is a
rotation about +z and a translation in x, y.

Prismatic parts (box, cylinder, plates, bars, bracket) are extrusions of an exact planar profile,
built here without a boolean engine: the profile's vertices are placed exactly on the true outline
(on the circle for round features), the caps are triangulated with ``manifold3d.triangulate`` and
the walls join the two caps, so the mesh is watertight with outward normals and no rounding of the
vertices. A circle drawn with ``n`` segments is the inscribed polygon: its *chord error* (sagitta,
the largest distance between the true circle and the polygon) is ``r (1 - cos(pi / n))``; when
``segments`` is not given it is chosen so that the chord error stays below ``chord_error_mm``
(default 0.002 mm, e.g. 112 segments for r = 5 mm, 352 for r = 50 mm).

The dimensions are a JSON-ready ``dict`` of named mm values, plus ``top_profile``: the exact 2D
outline and holes seen from +z (object frame), as line/arc/circle primitives::

    {"outline": [{"kind": "line", "start_mm": [x, y], "end_mm": [x, y]},
                 {"kind": "arc", "center_mm": [x, y], "radius_mm": r, "start_angle_rad": a, "sweep_rad": s}],
     "holes": [[{"kind": "circle", "center_mm": [x, y], "radius_mm": r}], ...]}

:func:`profile_primitives` turns it into :mod:`asbuilt.geometry` values.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InvalidValueError
from asbuilt.geometry.mesh import Mesh
from asbuilt.geometry.profile import Arc2D, Circle2D, Line2D

__all__ = [
    "Part",
    "box",
    "chord_error",
    "cylinder",
    "extrude_profile",
    "l_bracket",
    "plate_with_holes",
    "profile_primitives",
    "rounded_plate",
    "segments_for_radius",
    "slotted_bar",
    "sphere",
]

DEFAULT_CHORD_ERROR_MM = 0.002


@dataclass(frozen=True, slots=True)
class Part:
    """A test part: its mesh (object frame, mm) and its true dimensions.

    Attributes
    ----------
    name : str
        The part's kind, e.g. ``"plate_with_holes"``.
    mesh : Mesh
        Watertight triangle mesh with outward normals, resting on z = 0.
    dimensions : dict
        JSON-ready named values in mm (keys end in ``_mm``, ``_mm2``, ``_mm3``), the tessellation
        used (``segments_per_circle``, ``chord_error_mm``) and ``top_profile`` (see the module notes).
    """

    name: str
    mesh: Mesh
    dimensions: dict[str, Any] = field(default_factory=dict)


def chord_error(radius_mm: float, segments: int) -> float:
    """Sagitta of a circle of ``radius_mm`` drawn as an inscribed ``segments``-gon (mm)."""
    return float(radius_mm * (1.0 - math.cos(math.pi / segments)))


def segments_for_radius(radius_mm: float, chord_error_mm: float = DEFAULT_CHORD_ERROR_MM) -> int:
    """Smallest multiple of 8 (at least 32) of segments whose chord error is at most ``chord_error_mm``."""
    _positive(radius_mm, "radius_mm")
    _positive(chord_error_mm, "chord_error_mm")
    ratio = min(chord_error_mm / radius_mm, 1.0)
    n = math.ceil(math.pi / math.acos(1.0 - ratio)) if ratio < 1.0 else 8
    return max(32, 8 * math.ceil(n / 8))


def _positive(value: float, name: str) -> float:
    if not (math.isfinite(value) and value > 0):
        raise InvalidValueError(f"{name}: must be finite and > 0, got {value}")
    return float(value)


def _signed_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _oriented(ring: npt.ArrayLike, *, ccw: bool, name: str) -> np.ndarray:
    r = np.asarray(ring, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] != 2 or r.shape[0] < 3:
        raise InvalidValueError(f"{name}: expected a ring of shape (N >= 3, 2), got {r.shape}")
    area = _signed_area(r)
    if area == 0.0:
        raise InvalidValueError(f"{name}: the ring has zero area")
    return r if (area > 0) == ccw else r[::-1].copy()


def extrude_profile(outline_mm: npt.ArrayLike, holes_mm: Sequence[npt.ArrayLike] = (), *, height_mm: float) -> Mesh:
    """Extrude a planar region along +z from z = 0 to ``height_mm`` into a watertight mesh.

    Parameters
    ----------
    outline_mm : (N, 2) float64
        Outer boundary (open ring, any orientation), mm.
    holes_mm : sequence of (M, 2) float64
        Holes inside the outline (open rings), mm. They must not touch each other or the outline.
    height_mm : float
        Extrusion height (> 0), mm.

    Returns
    -------
    Mesh
        Vertices exactly at the profile's points on both caps; outward normals.
    """
    import manifold3d

    _positive(height_mm, "height_mm")
    rings = [_oriented(outline_mm, ccw=True, name="outline_mm")]
    rings += [_oriented(h, ccw=False, name=f"holes_mm[{i}]") for i, h in enumerate(holes_mm)]
    pts = np.vstack(rings)
    n = pts.shape[0]
    tri = np.asarray(manifold3d.triangulate([np.ascontiguousarray(r) for r in rings]), dtype=np.int64)
    if tri.size == 0:
        raise InvalidValueError("extrude_profile: the profile could not be triangulated (self-intersecting?)")
    a, b, c = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    tri = np.where((cross < 0)[:, None], tri[:, ::-1], tri)
    vertices = np.vstack([np.column_stack([pts, np.zeros(n)]), np.column_stack([pts, np.full(n, float(height_mm))])])
    faces = [tri + n, tri[:, ::-1]]
    offset = 0
    for ring in rings:
        m = ring.shape[0]
        i = offset + np.arange(m)
        j = offset + (np.arange(m) + 1) % m
        faces.append(np.column_stack([i, j, j + n]))
        faces.append(np.column_stack([i, j + n, i + n]))
        offset += m
    return Mesh(vertices, np.vstack(faces))


# ----------------------------------------------------------------------------------------------
# profile primitives


def _line(p: Sequence[float], q: Sequence[float]) -> dict[str, Any]:
    return {"kind": "line", "start_mm": [float(p[0]), float(p[1])], "end_mm": [float(q[0]), float(q[1])]}


def _arc(center: Sequence[float], radius: float, start: float, sweep: float) -> dict[str, Any]:
    return {"kind": "arc", "center_mm": [float(center[0]), float(center[1])], "radius_mm": float(radius),
            "start_angle_rad": float(start), "sweep_rad": float(sweep)}


def _circle(center: Sequence[float], radius: float) -> dict[str, Any]:
    return {"kind": "circle", "center_mm": [float(center[0]), float(center[1])], "radius_mm": float(radius)}


def _polygon_loop(points: np.ndarray) -> list[dict[str, Any]]:
    return [_line(points[i], points[(i + 1) % len(points)]) for i in range(len(points))]


Primitive = Line2D | Arc2D | Circle2D


def profile_primitives(top_profile: dict[str, Any]) -> tuple[list[Primitive], list[list[Primitive]]]:
    """``(outline, holes)`` of a part's ``top_profile`` as :mod:`asbuilt.geometry` primitives (mm)."""

    def convert(item: dict[str, Any]) -> Primitive:
        kind = item.get("kind")
        if kind == "line":
            return Line2D(np.asarray(item["start_mm"]), np.asarray(item["end_mm"]))
        if kind == "arc":
            return Arc2D(np.asarray(item["center_mm"]), float(item["radius_mm"]), float(item["start_angle_rad"]),
                         float(item["sweep_rad"]))
        if kind == "circle":
            return Circle2D(np.asarray(item["center_mm"]), float(item["radius_mm"]))
        raise InvalidValueError(f"top_profile: unknown primitive kind {kind!r}")

    outline = [convert(p) for p in top_profile.get("outline", [])]
    holes = [[convert(p) for p in loop] for loop in top_profile.get("holes", [])]
    return outline, holes


def _circle_points(center: Sequence[float], radius: float, segments: int) -> np.ndarray:
    angle = 2.0 * np.pi * np.arange(segments) / segments
    return np.column_stack([center[0] + radius * np.cos(angle), center[1] + radius * np.sin(angle)])


def _arc_points(center: Sequence[float], radius: float, start: float, sweep: float, segments: int) -> np.ndarray:
    """Points of an arc, both ends included, ``segments`` chords."""
    angle = start + sweep * np.arange(segments + 1) / segments
    return np.column_stack([center[0] + radius * np.cos(angle), center[1] + radius * np.sin(angle)])


def _rectangle(length: float, width: float) -> np.ndarray:
    hx, hy = length / 2.0, width / 2.0
    return np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])


def _finish(name: str, mesh: Mesh, dims: dict[str, Any]) -> Part:
    dims = {"part": name, **dims}
    return Part(name, mesh, dims)


def _check_holes_inside(outline: np.ndarray, holes: list[np.ndarray], names: list[str]) -> None:
    from shapely.geometry import Polygon

    shell = Polygon(outline)
    polys = [Polygon(h) for h in holes]
    for poly, name in zip(polys, names, strict=True):
        if not shell.contains(poly) or shell.exterior.distance(poly) <= 0.0:
            raise InvalidValueError(f"{name}: lies outside the part or touches its edge")
    for i in range(len(polys)):
        for j in range(i + 1, len(polys)):
            if polys[i].distance(polys[j]) <= 0.0:
                raise InvalidValueError(f"{names[i]} and {names[j]} overlap or touch")


# ----------------------------------------------------------------------------------------------
# the parts


def box(length_mm: float = 40.0, width_mm: float = 30.0, height_mm: float = 20.0) -> Part:
    """A rectangular block: ``length_mm`` along x, ``width_mm`` along y, ``height_mm`` along z."""
    length, width = _positive(length_mm, "length_mm"), _positive(width_mm, "width_mm")
    height = _positive(height_mm, "height_mm")
    outline = _rectangle(length, width)
    dims = {"length_mm": length, "width_mm": width, "height_mm": height,
            "volume_mm3": length * width * height,
            "top_profile": {"outline": _polygon_loop(outline), "holes": []}}
    return _finish("box", extrude_profile(outline, height_mm=height), dims)


def cylinder(diameter_mm: float = 30.0, height_mm: float = 20.0, *, segments: int | None = None,
             chord_error_mm: float = DEFAULT_CHORD_ERROR_MM) -> Part:
    """An upright cylinder standing on its base (axis = +z through the origin)."""
    diameter, height = _positive(diameter_mm, "diameter_mm"), _positive(height_mm, "height_mm")
    r = diameter / 2.0
    n = segments or segments_for_radius(r, chord_error_mm)
    dims = {"diameter_mm": diameter, "height_mm": height, "volume_mm3": math.pi * r * r * height,
            "segments_per_circle": n, "chord_error_mm": chord_error(r, n),
            "top_profile": {"outline": [_circle((0.0, 0.0), r)], "holes": []}}
    return _finish("cylinder", extrude_profile(_circle_points((0.0, 0.0), r, n), height_mm=height), dims)


def sphere(diameter_mm: float = 30.0, *, subdivisions: int = 5) -> Part:
    """A sphere resting on z = 0 (centre at ``(0, 0, r)``), an icosphere with vertices exactly on it.

    ``subdivisions`` = 5 gives 20480 triangles; the chord error is reported in the dimensions.
    """
    import trimesh

    diameter = _positive(diameter_mm, "diameter_mm")
    r = diameter / 2.0
    ico = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    unit = np.asarray(ico.vertices, dtype=np.float64)
    unit = unit / np.linalg.norm(unit, axis=1, keepdims=True)
    faces = np.asarray(ico.faces, dtype=np.int64)
    edge = np.linalg.norm(unit[faces[:, 0]] - unit[faces[:, 1]], axis=1).max()
    mesh = Mesh(unit * r + np.array([0.0, 0.0, r]), faces)
    dims = {"diameter_mm": diameter, "center_mm": [0.0, 0.0, r], "volume_mm3": 4.0 / 3.0 * math.pi * r**3,
            "subdivisions": subdivisions,
            # largest distance sphere-to-facet: circumradius e / sqrt(3) of an equilateral facet of edge e
            "chord_error_mm": float(r * (1.0 - math.sqrt(1.0 - edge**2 / 3.0))),
            "top_profile": {"outline": [_circle((0.0, 0.0), r)], "holes": []}}
    return _finish("sphere", mesh, dims)


def plate_with_holes(length_mm: float = 120.0, width_mm: float = 80.0, thickness_mm: float = 6.0,
                     holes: Sequence[tuple[float, float, float]] = ((-35.0, -15.0, 8.0), (35.0, -15.0, 8.0),
                                                                    (-20.0, 18.0, 12.0), (25.0, 15.0, 16.0)),
                     *, segments: int | None = None, chord_error_mm: float = DEFAULT_CHORD_ERROR_MM) -> Part:
    """A rectangular plate with round through holes, the main part of photo gauging.

    Parameters
    ----------
    length_mm, width_mm, thickness_mm : float
        Plate size along x, y, z (mm).
    holes : sequence of (x_mm, y_mm, diameter_mm)
        Hole centres (plate frame, origin at the plate's centre) and diameters.
    segments : int, optional
        Segments per hole circle; by default from ``chord_error_mm`` for each hole.
    """
    length, width = _positive(length_mm, "length_mm"), _positive(width_mm, "width_mm")
    thickness = _positive(thickness_mm, "thickness_mm")
    outline = _rectangle(length, width)
    rings: list[np.ndarray] = []
    prims: list[list[dict[str, Any]]] = []
    hole_dims: list[dict[str, Any]] = []
    names: list[str] = []
    for i, (x, y, d) in enumerate(holes):
        r = _positive(float(d), f"holes[{i}] diameter") / 2.0
        n = segments or segments_for_radius(r, chord_error_mm)
        rings.append(_circle_points((x, y), r, n))
        prims.append([_circle((x, y), r)])
        hole_dims.append({"center_mm": [float(x), float(y)], "diameter_mm": 2.0 * r, "segments_per_circle": n,
                          "chord_error_mm": chord_error(r, n)})
        names.append(f"holes[{i}]")
    _check_holes_inside(outline, rings, names)
    area = length * width - sum(math.pi * (h["diameter_mm"] / 2.0) ** 2 for h in hole_dims)
    dims = {"length_mm": length, "width_mm": width, "thickness_mm": thickness, "holes": hole_dims,
            "area_mm2": area, "volume_mm3": area * thickness,
            "top_profile": {"outline": _polygon_loop(outline), "holes": prims}}
    return _finish("plate_with_holes", extrude_profile(outline, rings, height_mm=thickness), dims)


def _rounded_rectangle(length: float, width: float, radius: float,
                       per_corner: int) -> tuple[np.ndarray, list[dict[str, Any]]]:
    hx, hy = length / 2.0, width / 2.0
    corners = [((hx - radius, -hy + radius), -np.pi / 2), ((hx - radius, hy - radius), 0.0),
               ((-hx + radius, hy - radius), np.pi / 2), ((-hx + radius, -hy + radius), np.pi)]
    arcs = [_arc_points(center, radius, start, np.pi / 2, per_corner) for center, start in corners]
    prims: list[dict[str, Any]] = []
    for k, (center, start) in enumerate(corners):
        prims.append(_arc(center, radius, start, np.pi / 2))
        prims.append(_line(arcs[k][-1], arcs[(k + 1) % 4][0]))
    return np.vstack(arcs), prims


def rounded_plate(length_mm: float = 100.0, width_mm: float = 60.0, thickness_mm: float = 5.0,
                  corner_radius_mm: float = 10.0, holes: Sequence[tuple[float, float, float]] = ((0.0, 0.0, 20.0),),
                  *, segments: int | None = None, chord_error_mm: float = DEFAULT_CHORD_ERROR_MM) -> Part:
    """A plate with rounded corners (quarter arcs of ``corner_radius_mm``) and optional round holes.

    ``holes`` are ``(x_mm, y_mm, diameter_mm)`` in the plate frame (origin at the centre).
    """
    length, width = _positive(length_mm, "length_mm"), _positive(width_mm, "width_mm")
    thickness = _positive(thickness_mm, "thickness_mm")
    radius = _positive(corner_radius_mm, "corner_radius_mm")
    if 2.0 * radius >= min(length, width):
        raise InvalidValueError(f"corner_radius_mm: {radius} mm is too large for a {length} x {width} mm plate")
    n = segments or segments_for_radius(radius, chord_error_mm)
    outline, prims = _rounded_rectangle(length, width, radius, max(2, n // 4))
    rings: list[np.ndarray] = []
    hole_prims: list[list[dict[str, Any]]] = []
    hole_dims: list[dict[str, Any]] = []
    names: list[str] = []
    for i, (x, y, d) in enumerate(holes):
        r = _positive(float(d), f"holes[{i}] diameter") / 2.0
        m = segments or segments_for_radius(r, chord_error_mm)
        rings.append(_circle_points((x, y), r, m))
        hole_prims.append([_circle((x, y), r)])
        hole_dims.append({"center_mm": [float(x), float(y)], "diameter_mm": 2.0 * r, "segments_per_circle": m,
                          "chord_error_mm": chord_error(r, m)})
        names.append(f"holes[{i}]")
    _check_holes_inside(outline, rings, names)
    area = length * width - (4.0 - math.pi) * radius**2 - sum(math.pi * (h["diameter_mm"] / 2) ** 2 for h in hole_dims)
    dims = {"length_mm": length, "width_mm": width, "thickness_mm": thickness, "corner_radius_mm": radius,
            "holes": hole_dims, "area_mm2": area, "volume_mm3": area * thickness,
            "segments_per_circle": 4 * max(2, n // 4), "chord_error_mm": chord_error(radius, 4 * max(2, n // 4)),
            "top_profile": {"outline": prims, "holes": hole_prims}}
    return _finish("rounded_plate", extrude_profile(outline, rings, height_mm=thickness), dims)


def _stadium(cx: float, cy: float, length: float, width: float,
             segments: int) -> tuple[np.ndarray, list[dict[str, Any]]]:
    """A slot along x: overall ``length`` (end to end) and ``width``; semicircular ends."""
    r = width / 2.0
    half = length / 2.0 - r
    right = _arc_points((cx + half, cy), r, -np.pi / 2, np.pi, segments // 2)
    left = _arc_points((cx - half, cy), r, np.pi / 2, np.pi, segments // 2)
    ring = np.vstack([right, left])
    prims = [_arc((cx + half, cy), r, -np.pi / 2, np.pi), _line(right[-1], left[0]),
             _arc((cx - half, cy), r, np.pi / 2, np.pi), _line(left[-1], right[0])]
    return ring, prims


def slotted_bar(length_mm: float = 150.0, width_mm: float = 30.0, thickness_mm: float = 8.0,
                slots: Sequence[tuple[float, float, float, float]] = ((-40.0, 0.0, 40.0, 10.0),
                                                                      (40.0, 0.0, 30.0, 12.0)),
                *, segments: int | None = None, chord_error_mm: float = DEFAULT_CHORD_ERROR_MM) -> Part:
    """A rectangular bar with slots along x.

    ``slots`` are ``(x_mm, y_mm, length_mm, width_mm)``: centre, overall length end to end (> width)
    and width of each slot, whose ends are semicircles of diameter ``width_mm``.
    """
    length, width = _positive(length_mm, "length_mm"), _positive(width_mm, "width_mm")
    thickness = _positive(thickness_mm, "thickness_mm")
    outline = _rectangle(length, width)
    rings: list[np.ndarray] = []
    prims: list[list[dict[str, Any]]] = []
    slot_dims: list[dict[str, Any]] = []
    names: list[str] = []
    for i, (x, y, sl, sw) in enumerate(slots):
        sw = _positive(float(sw), f"slots[{i}] width")
        if not float(sl) > sw:
            raise InvalidValueError(f"slots[{i}]: length {sl} mm must exceed width {sw} mm")
        n = segments or segments_for_radius(sw / 2.0, chord_error_mm)
        ring, p = _stadium(float(x), float(y), float(sl), sw, n)
        rings.append(ring)
        prims.append(p)
        slot_dims.append({"center_mm": [float(x), float(y)], "length_mm": float(sl), "width_mm": sw,
                          "segments_per_circle": n, "chord_error_mm": chord_error(sw / 2.0, n)})
        names.append(f"slots[{i}]")
    _check_holes_inside(outline, rings, names)
    area = length * width - sum((s["length_mm"] - s["width_mm"]) * s["width_mm"] + math.pi * (s["width_mm"] / 2) ** 2
                                for s in slot_dims)
    dims = {"length_mm": length, "width_mm": width, "thickness_mm": thickness, "slots": slot_dims,
            "area_mm2": area, "volume_mm3": area * thickness,
            "top_profile": {"outline": _polygon_loop(outline), "holes": prims}}
    return _finish("slotted_bar", extrude_profile(outline, rings, height_mm=thickness), dims)


def l_bracket(length_mm: float = 60.0, width_mm: float = 40.0, height_mm: float = 45.0,
              thickness_mm: float = 6.0) -> Part:
    """An L-shaped bracket: a base ``length_mm`` (x) by ``width_mm`` (y) by ``thickness_mm``, and an
    upright flange ``height_mm`` tall (overall) and ``thickness_mm`` thick at the -x end."""
    length, width = _positive(length_mm, "length_mm"), _positive(width_mm, "width_mm")
    height, t = _positive(height_mm, "height_mm"), _positive(thickness_mm, "thickness_mm")
    if t >= min(length, height):
        raise InvalidValueError(f"thickness_mm: {t} mm must be smaller than the length and the height")
    hx = length / 2.0
    # L profile in the (x, z) plane, counter-clockwise, extruded along the profile's normal
    profile = np.array([[-hx, 0.0], [hx, 0.0], [hx, t], [-hx + t, t], [-hx + t, height], [-hx, height]])
    flat = extrude_profile(profile, height_mm=width)  # (u, v, w) = (x, z, extrusion)
    u, v, w = flat.vertices_mm.T
    vertices = np.column_stack([u, width / 2.0 - w, v])  # rotation (u, v, w) -> (u, -w, v), then centred in y
    mesh = Mesh(vertices, flat.faces)
    area_side = length * t + (height - t) * t
    dims = {"length_mm": length, "width_mm": width, "height_mm": height, "thickness_mm": t,
            "volume_mm3": area_side * width,
            "front_profile": {"outline": _polygon_loop(profile), "holes": []},
            "top_profile": {"outline": _polygon_loop(_rectangle(length, width)), "holes": []}}
    return _finish("l_bracket", mesh, dims)
