"""Exact point-to-B-rep refinement of mesh distances (planes, cylinders, cones, spheres, tori, others).

The mesh of a CAD part is off its true surfaces by up to the chordal tolerance (a cylinder drawn
with flat facets), and that error would show up as deviation. So every point whose closest triangle
belongs to B-rep face ``f`` is projected again onto the exact surface of ``f``.

Why hand-written code: OCCT (through OCP) has exact projections (``GeomAPI_ProjectPointOnSurf``,
``BRepExtrema_DistShapeShape``) but only one point per Python call (~7-70 µs each: a minute for a
million points), and Open3D has no exact surfaces at all. The five analytic surface kinds that
make up most mechanical parts are therefore projected here in closed form, vectorised in numpy;
OCCT is called point by point only for other surfaces (B-splines, ...) and for the few points whose
exact foot point may lie outside the trimmed face.

Which value a point gets:

1. The mesh answer (:class:`~asbuilt.compare._closest.MeshQuery`) gives the closest triangle, its
   face ``f`` and the mesh foot point.
2. The exact foot on the (untrimmed) surface of ``f`` is accepted when it is within a margin of
   ``2 x chordal tolerance`` of the mesh foot, the mesh foot is not within that margin of the
   boundary of ``f``'s triangle patch (where the true closest point may be on a neighbouring face
   or on a B-rep edge), and the exact and the mesh distance differ by less than the margin (the
   mesh is within the chordal tolerance of the surface, so the true distance is too).
3. Every other point within ``DECIDE_RANGE_MARGINS`` margins (1 mm at the default 0.01 mm chord)
   of the mesh is decided by OCCT, one by one: each face around the closest triangle is
   projected; a foot that ``BRepClass_FaceClassifier`` puts inside (or on) its face is a candidate,
   and where no inside foot is nearer, ``BRepExtrema_DistShapeShape`` gives the distance to the
   trimmed face (its closest point is then on a B-rep edge or vertex).
4. If none of that succeeds, or the point is farther (a defect, clutter, a bad pose: such points
   near B-rep edges took OCCT minutes by the million), the mesh value stays: its error is at most
   the chordal tolerance, under 1 % of such a distance.

Signs: an accepted exact value takes the sign of the exact surface's outward normal (the face's
parametric normal, flipped for ``TopAbs_REVERSED`` faces); a value measured to a B-rep edge takes
the mesh's pseudo-normal sign.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from asbuilt.compare._closest import MeshHits, MeshQuery, unique_pairs

__all__ = ["SURFACE_KINDS", "ExactFaces", "describe_faces"]

logger = logging.getLogger(__name__)

#: points farther than this many acceptance margins from the mesh keep the mesh value near B-rep edges
DECIDE_RANGE_MARGINS = 50.0

SURFACE_KINDS = ("plane", "cylinder", "cone", "sphere", "torus", "bezier", "bspline", "revolution",
                 "extrusion", "offset", "other")  # fmt: skip
_ANALYTIC = frozenset({"plane", "cylinder", "cone", "sphere", "torus"})


def _xyz(v: Any) -> np.ndarray:
    return np.array(v.Coord(), dtype=np.float64)


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", u, v)


@dataclass(frozen=True, slots=True)
class _Analytic:
    """Closed-form description of an elementary surface in its local axes (all float64, mm)."""

    kind: str
    origin: np.ndarray  # (3,)
    axes: np.ndarray  # (3, 3) rows X, Y, Z of the surface's gp_Ax3
    a: float  # radius (cylinder, sphere), reference radius (cone), major radius (torus)
    b: float  # semi-angle in rad (cone), minor radius (torus)

    def project(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Foot point on the untrimmed surface, the canonical unit normal there, and the signed distance.

        The canonical normal is +Z for a plane and points away from the axis / centre / tube centre for
        the others; its relation to the face's outward normal is settled once per face (``sign``).

        Parameters
        ----------
        p : (M, 3) float64

        Returns
        -------
        foot : (M, 3), normal : (M, 3), distance : (M,) — ``distance = (p - foot) · normal``.
        """
        x, _, z = self.axes
        local = p - self.origin
        if self.kind == "plane":
            d = local @ z
            return p - d[:, None] * z, np.broadcast_to(z, p.shape).copy(), d
        if self.kind == "sphere":
            rho = np.linalg.norm(local, axis=1)
            unit = np.divide(local, rho[:, None], out=np.broadcast_to(z, p.shape).copy(), where=rho[:, None] > 0.0)
            return self.origin + self.a * unit, unit, rho - self.a
        h = local @ z
        radial = local - h[:, None] * z
        rho = np.linalg.norm(radial, axis=1)
        r_unit = np.divide(radial, rho[:, None], out=np.broadcast_to(x, p.shape).copy(), where=rho[:, None] > 0.0)
        if self.kind == "cylinder":
            return self.origin + h[:, None] * z + self.a * r_unit, r_unit, rho - self.a
        if self.kind == "cone":
            # generator line in the (rho, h) half-plane: (a + v sin b, v cos b); normal (cos b, -sin b)
            cb, sb = np.cos(self.b), np.sin(self.b)
            d = (rho - self.a) * cb - h * sb
            rho_f = rho - d * cb
            h_f = h + d * sb
            normal = cb * r_unit - sb * z
            foot = self.origin + h_f[:, None] * z + rho_f[:, None] * r_unit
            beyond = rho_f < 0.0  # the foot would cross the axis: the apex is the closest point
            if beyond.any():
                apex = self.origin - (self.a / np.tan(self.b)) * z if sb != 0.0 else self.origin
                off = p[beyond] - apex
                dist = np.linalg.norm(off, axis=1)
                foot[beyond] = apex
                d = d.copy()
                d[beyond] = np.where(d[beyond] < 0.0, -dist, dist)
            return foot, normal, d
        if self.kind == "torus":
            tube = self.origin + self.a * r_unit
            off = p - tube
            dist = np.linalg.norm(off, axis=1)
            unit = np.divide(off, dist[:, None], out=r_unit.copy(), where=dist[:, None] > 0.0)
            return tube + self.b * unit, unit, dist - self.b
        raise ValueError(self.kind)  # pragma: no cover - kinds are fixed at construction


def _groups(labels: np.ndarray, rows: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """``rows`` grouped by their ``labels`` (both (M,)): [(label, rows with it)], labels ascending.

    One sort instead of a comparison of every row with every distinct label (faces x points). Labels
    in [0, 65535] (face ids of any usual part) are sorted as uint16, where numpy's stable sort is a
    radix sort (~15x faster than for int64, same order).
    """
    if labels.size == 0:
        return []
    small = labels.min() >= 0 and labels.max() <= np.iinfo(np.uint16).max
    order = np.argsort(labels.astype(np.uint16) if small else labels, kind="stable")
    values, starts = np.unique(labels[order], return_index=True)
    ends = np.append(starts[1:], order.size)
    return [(int(v), rows[order[a:b]]) for v, a, b in zip(values, starts, ends, strict=True)]


def _surface_kind(type_name: str) -> str:
    return {
        "GeomAbs_Plane": "plane", "GeomAbs_Cylinder": "cylinder", "GeomAbs_Cone": "cone",
        "GeomAbs_Sphere": "sphere", "GeomAbs_Torus": "torus", "GeomAbs_BezierSurface": "bezier",
        "GeomAbs_BSplineSurface": "bspline", "GeomAbs_SurfaceOfRevolution": "revolution",
        "GeomAbs_SurfaceOfExtrusion": "extrusion", "GeomAbs_OffsetSurface": "offset",
    }.get(type_name, "other")  # fmt: skip


def describe_faces(faces: Any) -> tuple[list[str], np.ndarray]:
    """Surface kind (one of :data:`SURFACE_KINDS`) and exact area (mm², ``BRepGProp``) of each face."""
    from OCP.BRepAdaptor import BRepAdaptor_Surface
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    kinds: list[str] = []
    areas = np.zeros(len(faces))
    for index, face in enumerate(faces):
        topods = getattr(face, "wrapped", face)
        kinds.append(_surface_kind(BRepAdaptor_Surface(topods).GetType().name))
        props = GProp_GProps()
        BRepGProp.SurfaceProperties_s(topods, props)
        areas[index] = props.Mass()
    return kinds, areas


def _analytic_of(adaptor: Any, kind: str) -> _Analytic:
    if kind == "plane":
        prim, a, b = adaptor.Plane(), 0.0, 0.0
    elif kind == "cylinder":
        prim = adaptor.Cylinder()
        a, b = prim.Radius(), 0.0
    elif kind == "cone":
        prim = adaptor.Cone()
        a, b = prim.RefRadius(), prim.SemiAngle()
    elif kind == "sphere":
        prim = adaptor.Sphere()
        a, b = prim.Radius(), 0.0
    else:
        prim = adaptor.Torus()
        a, b = prim.MajorRadius(), prim.MinorRadius()
    ax = prim.Position()
    axes = np.array([_xyz(ax.XDirection()), _xyz(ax.YDirection()), _xyz(ax.Direction())])
    return _Analytic(kind, _xyz(ax.Location()), axes, float(a), float(b))


class ExactFaces:
    """The B-rep faces of a CAD part prepared for exact distances.

    Parameters
    ----------
    faces : sequence of build123d Face or OCP TopoDS_Face
        The B-rep faces (index = face id).
    face_ids : (F,) int64
        B-rep face of every triangle of the query's mesh.
    query : MeshQuery
        The prepared tessellation.
    chordal_tolerance_mm : float
        Largest distance between a triangle and its face (mm); sets the acceptance margin.
    """

    def __init__(self, faces: Any, face_ids: np.ndarray, query: MeshQuery, chordal_tolerance_mm: float) -> None:
        from OCP.BRep import BRep_Tool
        from OCP.BRepAdaptor import BRepAdaptor_Surface
        from OCP.BRepTools import BRepTools
        from OCP.TopAbs import TopAbs_Orientation

        self.query = query
        self.face_ids = np.asarray(face_ids, dtype=np.int64)
        self.topods = [getattr(f, "wrapped", f) for f in faces]
        self.margin_mm = 2.0 * float(chordal_tolerance_mm) + 1e-9 * query.size_mm
        self.analytic: list[_Analytic | None] = []
        self.sign = np.ones(len(self.topods))
        self._surfaces: list[Any] = []
        self._adaptors: list[Any] = []
        self._uv_bounds: list[tuple[float, float, float, float]] = []
        self._analysis: dict[int, Any] = {}
        self._projectors: dict[int, Any] = {}
        # the projectors and surface analyses keep state between calls (a projection is several calls):
        # threads measuring blocks side by side (signed_distances) take turns at them
        self._occt_lock = threading.Lock()
        tri_area = query.area_mm2
        self.kinds, self.area_mm2 = describe_faces(self.topods)
        for index, face in enumerate(self.topods):
            adaptor = BRepAdaptor_Surface(face)
            kind = self.kinds[index]
            self._adaptors.append(adaptor)
            self._surfaces.append(BRep_Tool.Surface_s(face))
            self._uv_bounds.append(tuple(BRepTools.UVBounds_s(face)))
            reversed_ = face.Orientation() == TopAbs_Orientation.TopAbs_REVERSED
            analytic = _analytic_of(adaptor, kind) if kind in _ANALYTIC else None
            self.analytic.append(analytic)
            if analytic is None:
                self.sign[index] = -1.0 if reversed_ else 1.0
                continue
            # parametric normal dU x dV at the middle of the face's UV box against the canonical one
            u0, u1, v0, v1 = self._uv_bounds[index]
            point, du, dv = self._d1(index, 0.5 * (u0 + u1), 0.5 * (v0 + v1))
            _, canonical, _ = analytic.project(point[None])
            s = 1.0 if float(np.cross(du, dv) @ canonical[0]) >= 0.0 else -1.0
            self.sign[index] = -s if reversed_ else s
            # cross-check with the tessellation's outward triangles (they come from the same orientation)
            tris = np.flatnonzero(self.face_ids == index)
            if tris.size:
                centroid = query.vertices_c[query.tri[tris]].mean(axis=1) + query.origin_mm
                _, normal, _ = analytic.project(centroid)
                agreement = float(np.sum(tri_area[tris] * _dot(query.face_normals[tris], normal)))
                if agreement * self.sign[index] < 0.0:
                    logger.warning("B-rep face %d: its orientation disagrees with its triangles; the "
                                   "triangles' orientation is used", index)
                    self.sign[index] = -self.sign[index]
        self._prepare_boundaries()

    # ------------------------------------------------------------------------------------------
    # topology of the triangle patches

    def _prepare_boundaries(self) -> None:
        q = self.query
        n_faces = q.tri.shape[0]
        slot_face = np.repeat(self.face_ids, 3)
        edge = q.tri_edges.reshape(-1)
        n_edges = q.edge_face_count.shape[0]
        lo = np.full(n_edges, np.iinfo(np.int64).max)
        hi = np.full(n_edges, -1)
        np.minimum.at(lo, edge, slot_face)
        np.maximum.at(hi, edge, slot_face)
        # an edge bounds its patch when it is open, non-manifold or between two B-rep faces
        edge_boundary = (q.edge_face_count != 2) | (lo != hi)
        self.tri_edge_boundary = edge_boundary[q.tri_edges]  # (F, 3)
        n_vertices = q.vertices_c.shape[0]
        vertex_boundary = np.zeros(n_vertices, dtype=bool)
        ends = np.stack([q.tri[:, [0, 1]], q.tri[:, [1, 2]], q.tri[:, [2, 0]]], axis=1)  # (F, 3, 2)
        vertex_boundary[ends[self.tri_edge_boundary].reshape(-1)] = True
        self.tri_vertex_boundary = vertex_boundary[q.tri]  # (F, 3)
        self.tri_boundary = self.tri_edge_boundary.any(axis=1) | self.tri_vertex_boundary.any(axis=1)  # (F,)
        # lines of the triangles' edges for the quick test of `_near_boundary`: the in-plane unit normal
        # of edge k (corner k to k + 1) and its offset, so that |foot . n_k - c_k| is the distance of a
        # foot point in the triangle's plane to that edge's line (zero-area triangles: 0, always tested)
        corners = q.vertices_c[q.tri]  # (F, 3, 3)
        along = corners[:, [1, 2, 0]] - corners
        across = np.cross(q.face_normals[:, None, :], along)
        length = np.linalg.norm(across, axis=2, keepdims=True)
        self._edge_line_normal = np.divide(across, length, out=np.zeros_like(across), where=length > 0.0)
        self._edge_line_offset = np.einsum("fki,fki->fk", self._edge_line_normal, corners)
        # B-rep faces around each vertex (CSR), the candidates of the OCCT path
        pairs = unique_pairs(np.column_stack([q.tri.reshape(-1), slot_face]))[0]
        self._ring_start = np.searchsorted(pairs[:, 0], np.arange(n_vertices + 1))
        self._ring_faces = pairs[:, 1]
        # other analytic B-rep faces touching each triangle's corners: the faces that may be nearer
        # than the triangle's own face where the mesh's choice is ambiguous (within the chordal tolerance)
        corner = q.tri.reshape(-1)
        counts = self._ring_start[corner + 1] - self._ring_start[corner]
        owner = np.repeat(np.repeat(np.arange(n_faces), 3), counts)
        starts = np.repeat(self._ring_start[corner], counts)
        within = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        neighbour = self._ring_faces[starts + within]
        analytic = np.array([a is not None for a in self.analytic] + [False], dtype=bool)
        keep = (neighbour != self.face_ids[owner]) & analytic[neighbour]
        pairs = unique_pairs(np.column_stack([owner[keep], neighbour[keep]]))[0]
        rank = np.arange(pairs.shape[0]) - np.searchsorted(pairs[:, 0], pairs[:, 0])
        width = int(rank.max()) + 1 if rank.size else 0
        self.tri_neighbours = np.full((n_faces, width), -1, dtype=np.int64)
        self.tri_neighbours[pairs[:, 0], rank] = pairs[:, 1]

    def _near_boundary(self, tri: np.ndarray, foot_c: np.ndarray) -> np.ndarray:
        """(M,) bool: the mesh foot is within the margin of its patch's boundary (edge or vertex).

        Parameters
        ----------
        tri : (M,) int64
            Triangle of each foot point.
        foot_c : (M, 3) float64
            Foot point on that triangle, in the query's centred frame (mm).
        """
        q = self.query
        near = np.zeros(tri.shape[0], dtype=bool)
        # only triangles with a boundary edge or corner can be near the boundary. On CAD tessellations
        # that is almost every point (planar faces are fans of slivers whose corners all lie on the
        # face's boundary), so a quick test goes first: the distance to an edge is at least that to
        # its line, and the distance to a corner at least that to both lines through it. Only the
        # points that pass it (~1 %) get the exact test.
        rows = np.flatnonzero(self.tri_boundary[tri])
        tri = tri[rows]
        to_line = np.abs(np.einsum("rki,ri->rk", self._edge_line_normal[tri], foot_c[rows])
                         - self._edge_line_offset[tri])
        close = to_line <= self.margin_mm * (1.0 + 1e-6)  # the slack covers the rounding of both tests
        # corner k is where edges k - 1 and k meet
        maybe = (close & self.tri_edge_boundary[tri]).any(axis=1) | \
            (close & close[:, [2, 0, 1]] & self.tri_vertex_boundary[tri]).any(axis=1)
        rows, tri = rows[maybe], tri[maybe]
        a = q.vertices_c[q.tri[tri]]  # (R, 3, 3): corner k of each triangle
        ab = a[:, [1, 2, 0]] - a  # edge k runs from corner k to corner k + 1
        ap = foot_c[rows, None, :] - a
        t = np.clip(np.einsum("rki,rki->rk", ap, ab) / np.maximum(np.einsum("rki,rki->rk", ab, ab), 1e-300), 0.0, 1.0)
        off_edge = ap - t[:, :, None] * ab
        m2 = self.margin_mm**2
        near_edge = (np.einsum("rki,rki->rk", off_edge, off_edge) <= m2) & self.tri_edge_boundary[tri]
        near_vertex = (np.einsum("rki,rki->rk", ap, ap) <= m2) & self.tri_vertex_boundary[tri]
        near[rows] = near_edge.any(axis=1) | near_vertex.any(axis=1)
        return near

    # ------------------------------------------------------------------------------------------
    # OCCT helpers (one point per call)

    def _d1(self, index: int, u: float, v: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        from OCP.gp import gp_Pnt, gp_Vec

        point, du, dv = gp_Pnt(), gp_Vec(), gp_Vec()
        self._adaptors[index].D1(u, v, point, du, dv)
        return _xyz(point), _xyz(du), _xyz(dv)

    def _project_general(self, index: int, p: np.ndarray) -> tuple[np.ndarray, float] | None:
        """Exact foot and signed distance on a non-analytic surface (``GeomAPI_ProjectPointOnSurf``)."""
        from OCP.GeomAPI import GeomAPI_ProjectPointOnSurf
        from OCP.gp import gp_Pnt

        with self._occt_lock:
            proj = self._projectors.get(index)
            if proj is None:
                from OCP.Extrema import Extrema_ExtAlgo

                # built once per face (its search structure is what costs); ~45 µs per point afterwards
                proj = self._projectors[index] = GeomAPI_ProjectPointOnSurf()
                proj.Init(self._surfaces[index], *self._uv_bounds[index], Extrema_ExtAlgo.Extrema_ExtAlgo_Tree)
            proj.Perform(gp_Pnt(*p))
            if not proj.IsDone() or proj.NbPoints() == 0:
                return None
            u, v = proj.LowerDistanceParameters()
        foot, du, dv = self._d1(index, u, v)
        normal = np.cross(du, dv)
        length = float(np.linalg.norm(normal))
        distance = float(np.linalg.norm(p - foot))
        if length == 0.0:
            return None
        side = float((p - foot) @ normal) * self.sign[index]
        return foot, distance if side >= 0.0 else -distance

    def _inside(self, index: int, foot: np.ndarray) -> bool:
        """Is a point of the (untrimmed) surface inside or on the trimmed face? (UV classification)

        ``BRepClass_FaceClassifier`` given a 3D point answers IN for points well outside a face (it
        projects onto the face's parameter box first), so the point's (u, v) are computed and the 2D
        classifier asked, with periodic parameters brought into the face's range.
        """
        from OCP.BRepClass import BRepClass_FaceClassifier
        from OCP.gp import gp_Pnt, gp_Pnt2d
        from OCP.ShapeAnalysis import ShapeAnalysis_Surface
        from OCP.TopAbs import TopAbs_State

        tol = 1e-7 * max(self.query.size_mm, 1.0)
        with self._occt_lock:
            analysis = self._analysis.get(index)
            if analysis is None:
                analysis = self._analysis[index] = ShapeAnalysis_Surface(self._surfaces[index])
            u, v = analysis.ValueOfUV(gp_Pnt(*foot), tol).Coord()
        adaptor = self._adaptors[index]
        u0, _, v0, _ = self._uv_bounds[index]
        if adaptor.IsUPeriodic():
            period = adaptor.UPeriod()
            u = u0 + (u - u0) % period
            if u - u0 > period - 1e-12:
                u -= period
        if adaptor.IsVPeriodic():
            period = adaptor.VPeriod()
            v = v0 + (v - v0) % period
            if v - v0 > period - 1e-12:
                v -= period
        classifier = BRepClass_FaceClassifier()
        classifier.Perform(self.topods[index], gp_Pnt2d(u, v), tol)
        return classifier.State() in (TopAbs_State.TopAbs_IN, TopAbs_State.TopAbs_ON)

    def _trimmed_distance(self, index: int, p: np.ndarray) -> tuple[np.ndarray, float] | None:
        """Unsigned distance to the trimmed face and its closest point (``BRepExtrema_DistShapeShape``)."""
        from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeVertex
        from OCP.BRepExtrema import BRepExtrema_DistShapeShape
        from OCP.gp import gp_Pnt

        vertex = BRepBuilderAPI_MakeVertex(gp_Pnt(*p)).Vertex()
        dist = BRepExtrema_DistShapeShape(vertex, self.topods[index])
        if not dist.IsDone() or dist.NbSolution() == 0:
            return None
        return _xyz(dist.PointOnShape2(1)), float(dist.Value())

    def _on_patch(self, foot_mm: np.ndarray, face: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
        """Is each exact foot point on the triangle patch of its face, and is it clearly off the mesh?

        Returns (on, off): ``on`` — the mesh there is within the margin, belongs to ``face`` and is not
        near the patch's boundary (the foot is inside the trimmed face); ``off`` — no triangle is
        within the margin (the foot lies on the surface's extension, outside every face).
        """
        q = self.query
        again = q.closest(foot_mm)
        close = np.abs(again.distance_mm) <= self.margin_mm
        on = close & (self.face_ids[again.triangle_id] == face)
        on &= ~self._near_boundary(again.triangle_id, again.foot_mm - q.origin_mm)
        return on, ~close

    def _acceptable(
        self, points_mm: np.ndarray, hits: MeshHits, face: np.ndarray, exact_d: np.ndarray, exact_foot: np.ndarray
    ) -> np.ndarray:
        """(M,) bool: the exact value can be taken without asking OCCT (module notes, 2.).

        ``exact_d`` and ``exact_foot`` are updated in place where an adjacent face is nearer.
        """
        q = self.query
        margin = self.margin_mm
        mesh_d = hits.distance_mm
        with np.errstate(invalid="ignore"):
            ok = np.abs(np.abs(exact_d) - np.abs(mesh_d)) <= margin  # False where exact_d is NaN
            # far from the surface both must agree on the side too (else it is not the same surface)
            ok &= (np.sign(exact_d) == np.sign(mesh_d)) | (np.abs(mesh_d) <= margin)
        ok &= ~self._near_boundary(hits.triangle_id, hits.foot_mm - q.origin_mm)
        near_foot = np.linalg.norm(exact_foot - hits.foot_mm, axis=1) <= margin
        # deep points: the exact foot moves sideways by |d| x (facet-to-surface angle); it is still on
        # this face's patch if the mesh there is within the margin and belongs to the same face
        second = np.flatnonzero(ok & ~near_foot)
        if second.size:
            near_foot[second] = self._on_patch(exact_foot[second], face[second])[0]
        ok &= near_foot
        # an adjacent face whose untrimmed surface is nearer than the own face: near the medial axis the
        # mesh's choice of face may be wrong by up to the chordal tolerance. Its foot on the patch: it is
        # the nearer face; clearly off the mesh: it is not a candidate; in between: ask OCCT.
        # (each point has one neighbour per column k, so the faces of one column are checked in one query)
        neighbours = self.tri_neighbours[hits.triangle_id]
        for k in range(neighbours.shape[1]):
            candidates = np.flatnonzero(ok & (neighbours[:, k] >= 0))
            nearer_rows, nearer_foot, nearer_d = [], [], []
            for index, rows in _groups(neighbours[candidates, k], candidates):
                analytic = self.analytic[index]
                assert analytic is not None  # neighbours are analytic by construction
                foot_g, _, d_g = analytic.project(points_mm[rows])
                d_g = d_g * self.sign[index]
                nearer = np.abs(d_g) < np.abs(exact_d[rows])
                nearer_rows.append(rows[nearer])
                nearer_foot.append(foot_g[nearer])
                nearer_d.append(d_g[nearer])
            if not nearer_rows or not sum(r.size for r in nearer_rows):
                continue
            rows, foot_g, d_g = np.concatenate(nearer_rows), np.concatenate(nearer_foot), np.concatenate(nearer_d)
            on, off = self._on_patch(foot_g, neighbours[rows, k])
            exact_d[rows[on]] = d_g[on]
            exact_foot[rows[on]] = foot_g[on]
            ok[rows[~on & ~off]] = False
        return ok

    def _project(self, index: int, points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact foot (M, 3) and signed distance (M,) on the untrimmed surface of face ``index``; NaN on failure."""
        analytic = self.analytic[index]
        if analytic is not None:
            foot, _, d = analytic.project(points_mm)
            return foot, d * self.sign[index]
        foot = np.full(points_mm.shape, np.nan)
        d = np.full(points_mm.shape[0], np.nan)
        for i, p in enumerate(points_mm):  # B-splines and other surfaces: OCCT, one point at a time
            answer = self._project_general(index, p)
            if answer is not None:
                foot[i], d[i] = answer
        return foot, d

    def _decide(self, points_mm: np.ndarray, tri: np.ndarray, mesh_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The careful path (module notes, 3.) for (M, 3) points: signed distance and foot, NaN if undecided."""
        q = self.query
        m = points_mm.shape[0]
        # candidate (point, face) pairs: the own face and every face touching the triangle's corners
        corner = q.tri[tri].reshape(-1)
        counts = self._ring_start[corner + 1] - self._ring_start[corner]
        row = np.repeat(np.repeat(np.arange(m), 3), counts)
        within = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        face = self._ring_faces[np.repeat(self._ring_start[corner], counts) + within]
        pairs = unique_pairs(np.column_stack([np.concatenate([np.arange(m), row]),
                                              np.concatenate([self.face_ids[tri], face])]))[0]
        row, face = pairs[:, 0], pairs[:, 1]
        foot = np.full((row.shape[0], 3), np.nan)
        d = np.full(row.shape[0], np.nan)
        for index, sel in _groups(face, np.arange(face.size)):
            foot[sel], d[sel] = self._project(index, points_mm[row[sel]])
        finite = np.isfinite(d)
        inside = np.zeros(row.shape[0], dtype=bool)
        on, off = self._on_patch(np.where(finite[:, None], foot, 0.0), face)
        inside[finite] = on[finite]
        # near a trimmed boundary: OCCT's classifier (~70 µs a call), nearest foot of each point first. A
        # foot farther than a known inside one is never taken (the nearest inside foot is, the first in
        # pair order on a tie), nor does it lead to a trimmed distance below (that face's untrimmed surface
        # is already farther), so it is not classified.
        known = np.full(m, np.inf)
        np.minimum.at(known, row[inside], np.abs(d[inside]))
        ask = np.flatnonzero(finite & ~on & ~off)
        for i in ask[np.lexsort((np.abs(d[ask]), row[ask]))]:
            if abs(d[i]) <= known[row[i]] and self._inside(int(face[i]), foot[i]):
                inside[i] = True
                known[row[i]] = abs(d[i])
        best = np.full(m, np.inf)
        best_d = np.full(m, np.nan)
        best_foot = np.full((m, 3), np.nan)
        for i in np.flatnonzero(inside):
            if abs(d[i]) < best[row[i]]:
                best[row[i]], best_d[row[i]], best_foot[row[i]] = abs(d[i]), d[i], foot[i]
        # faces whose foot is outside them: the distance to the trimmed face is reached on its boundary
        for i in np.flatnonzero(~inside):
            r = row[i]
            if finite[i] and abs(d[i]) >= best[r]:
                continue  # the trimmed face is never nearer than its untrimmed surface
            trimmed = self._trimmed_distance(int(face[i]), points_mm[r])
            if trimmed is not None and trimmed[1] < best[r]:
                best[r] = trimmed[1]
                best_d[r] = trimmed[1] if mesh_d[r] >= 0.0 else -trimmed[1]
                best_foot[r] = trimmed[0]
        return best_d, best_foot

    def refine(self, points_mm: np.ndarray, hits: MeshHits) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact signed distances for finite points whose mesh answer is ``hits``.

        Returns
        -------
        distance_mm : (M,) float64
            Signed, positive outside.
        foot_mm : (M, 3) float64
            Closest point on the exact surface (the mesh's where the mesh value was kept).
        refined : (M,) bool
            True where the exact surface gave the value.
        """
        m = points_mm.shape[0]
        face = self.face_ids[hits.triangle_id]
        exact_d = np.full(m, np.nan)
        exact_foot = np.full((m, 3), np.nan)
        for index, rows in _groups(face, np.arange(m)):
            exact_foot[rows], exact_d[rows] = self._project(index, points_mm[rows])
        accept = self._acceptable(points_mm, hits, face, exact_d, exact_foot)
        slow = np.flatnonzero(~accept & (np.abs(hits.distance_mm) <= DECIDE_RANGE_MARGINS * self.margin_mm))
        if slow.size:
            logger.debug("exact refinement: %d of %d points near B-rep edges decided by OCCT", slow.size, m)
            exact_d[slow], exact_foot[slow] = self._decide(points_mm[slow], hits.triangle_id[slow],
                                                           hits.distance_mm[slow])
            with np.errstate(invalid="ignore"):
                # the mesh is within the chordal tolerance of the surface, so is the true distance
                accept[slow] = np.abs(np.abs(exact_d[slow]) - np.abs(hits.distance_mm[slow])) <= self.margin_mm
        distance = np.where(accept, exact_d, hits.distance_mm)
        foot = np.where(accept[:, None], exact_foot, hits.foot_mm)
        return distance, foot, accept
