"""Exact B-rep refinement: the tessellation's chord error must not show up as deviation."""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
import pytest

from asbuilt.compare import NominalSurface, face_statistics, signed_distances
from asbuilt.compare._exact import DECIDE_RANGE_MARGINS

bd = pytest.importorskip("build123d")

# Closed-form truths are met to 1e-9 x size; where OCCT's iterative solvers decide (points whose
# closest point is on a B-rep edge, B-spline faces) DESIGN §8 allows 1e-6 mm.
ATOL_ITERATIVE = 1e-6
RADIUS, HEIGHT = 20.0, 30.0  # the d = 40 cylinder (build123d centres it: z in [-15, 15])


def _cylinder_points(rng: np.random.Generator, n: int, radius: float) -> np.ndarray:
    theta = rng.uniform(0.0, 2.0 * np.pi, n)
    z = rng.uniform(-HEIGHT / 2, HEIGHT / 2, n)
    return np.column_stack([radius * np.cos(theta), radius * np.sin(theta), z])


def _sagitta(cad, kind_face: int, radius: float) -> float:
    """Largest distance between the true cylinder and its facets: R - (closest facet plane to the axis)."""
    tris = cad.mesh.triangles_mm[cad.face_ids == kind_face]
    normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return float(radius - np.abs(np.einsum("ij,ij->i", normals, tris[:, 0])).min())


def test_cylinder_exact_distances_remove_the_chord_error(make_cad, cylinder_sdf, rng: np.random.Generator) -> None:
    cad = make_cad(bd.Cylinder(RADIUS, HEIGHT), chordal_tolerance_mm=0.1)
    nominal = NominalSurface(cad)
    side = nominal.face_kinds.index("cylinder")
    sagitta = _sagitta(cad, side, RADIUS)
    assert sagitta > 0.02  # coarse on purpose: the facets are off the true surface by this much
    on_surface = _cylinder_points(rng, 20000, RADIUS)
    exact = signed_distances(on_surface, nominal)
    mesh_only = signed_distances(on_surface, cad, exact=False)
    assert exact.method == "exact" and mesh_only.method == "mesh"
    assert np.abs(exact.distance_mm).max() <= ATOL_ITERATIVE  # <= 1 µm required; far better
    # the mesh alone reads the chord error (the samples come within a hair of the facets' middles)
    assert np.abs(mesh_only.distance_mm).max() >= 0.9 * sagitta
    assert exact.refined.all()
    assert (exact.face_id == side).mean() > 0.95
    # offsets inside and outside, near the rims and on the caps: the closed-form signed distance
    points = np.vstack([
        _cylinder_points(rng, 4000, RADIUS + 0.1), _cylinder_points(rng, 4000, RADIUS - 0.1),
        _cylinder_points(rng, 2000, RADIUS + 1.0), _cylinder_points(rng, 2000, RADIUS - 3.0),
        rng.uniform([-22.0, -22.0, -17.0], [22.0, 22.0, 17.0], (4000, 3)),
    ])  # fmt: skip
    truth = cylinder_sdf(points, RADIUS, HEIGHT / 2)
    result = signed_distances(points, nominal)
    # exact within the range the OCCT path covers near B-rep edges; beyond it, within the chord
    near = np.abs(truth) <= DECIDE_RANGE_MARGINS * 2.0 * cad.chordal_tolerance_mm
    assert near.mean() > 0.8
    np.testing.assert_allclose(result.distance_mm[near], truth[near], rtol=0.0, atol=ATOL_ITERATIVE)
    np.testing.assert_allclose(np.linalg.norm(points - result.closest_mm, axis=1)[near], np.abs(truth[near]),
                               rtol=0.0, atol=ATOL_ITERATIVE)
    assert np.abs(result.distance_mm - truth).max() <= cad.chordal_tolerance_mm
    assert np.abs(signed_distances(points, cad, exact=False).distance_mm - truth).max() >= 0.5 * sagitta


def test_planes_faces_edges_corners(make_cad, box_sdf, rng: np.random.Generator) -> None:
    half = np.array([20.0, 15.0, 10.0])
    cad = make_cad(bd.Box(*(2 * half)), chordal_tolerance_mm=0.1)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    points = [rng.uniform(-half - 3.0, half + 3.0, (3000, 3))]
    for offset in (0.3, -0.3, 1e-4, -1e-4):
        points.append(corners * half + offset * corners)  # corner diagonals
        for axis in range(3):  # edge middles, pushed out along the two other axes
            push = corners.copy()
            push[:, axis] = 0.0
            points.append(push * half + offset * push)
    points = np.vstack(points)
    result = signed_distances(points, cad)
    np.testing.assert_allclose(result.distance_mm, box_sdf(points, half), rtol=0.0, atol=ATOL_ITERATIVE)
    assert result.refined.all()
    # each point near a face centre is attributed to that face
    centre = np.array([0.0, 0.0, 10.0 + 0.2])
    top = signed_distances(centre[None], cad)
    assert NominalSurface(cad).face_kinds[int(top.face_id[0])] == "plane"
    np.testing.assert_allclose(tuple(cad.faces[int(top.face_id[0])].center()), [0.0, 0.0, 10.0], atol=1e-9)


@pytest.mark.parametrize("offset", [0.1, -0.1])
def test_sphere_scanned_off_by_a_tenth_reads_it(make_cad, offset: float, rng: np.random.Generator) -> None:
    # the deviation sign test on the exact sphere: +0.1 mm too large reads +0.1, too small -0.1
    radius = 15.0
    cad = make_cad(bd.Sphere(radius), chordal_tolerance_mm=0.05)
    directions = rng.normal(size=(10000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    result = signed_distances(directions * (radius + offset), cad)
    np.testing.assert_allclose(result.distance_mm, offset, rtol=0.0, atol=ATOL_ITERATIVE)
    mesh_only = signed_distances(directions * (radius + offset), cad, exact=False)
    assert np.abs(mesh_only.distance_mm - offset).max() > 0.01  # the facets are off by their chord error


def test_hole_walls_keep_their_sign_within_the_chord_error(make_cad, rng: np.random.Generator) -> None:
    # a hole is a reversed (concave) cylinder face: a point 0.02 mm inside the hole is outside the
    # material (+0.02) even where it lies behind a facet of the hole's mesh, which cuts into the hole
    hole_radius = 8.0
    cad = make_cad(bd.Box(60, 40, 10) - bd.Cylinder(hole_radius, 10), chordal_tolerance_mm=0.1)
    nominal = NominalSurface(cad)
    wall = [i for i, kind in enumerate(nominal.face_kinds) if kind == "cylinder"]
    assert len(wall) == 1
    sagitta = _sagitta(cad, wall[0], hole_radius)
    delta = 0.02
    assert delta < sagitta  # so some of these points are on the wrong side of the facets
    theta = rng.uniform(0.0, 2.0 * np.pi, 4000)
    z = rng.uniform(-4.0, 4.0, 4000)
    ring = np.column_stack([np.cos(theta), np.sin(theta), np.zeros(4000)])
    in_hole = ring * (hole_radius - delta) + np.column_stack([0 * z, 0 * z, z])
    in_wall = ring * (hole_radius + delta) + np.column_stack([0 * z, 0 * z, z])
    np.testing.assert_allclose(signed_distances(in_hole, nominal).distance_mm, delta, atol=ATOL_ITERATIVE)
    np.testing.assert_allclose(signed_distances(in_wall, nominal).distance_mm, -delta, atol=ATOL_ITERATIVE)
    assert (signed_distances(in_hole, cad, exact=False).distance_mm < 0).any()


def _bracket():
    with bd.BuildPart() as part:
        bd.Box(60, 40, 20)
        bd.fillet(part.edges().filter_by(bd.Axis.Z), radius=5)
        bd.Hole(8)
        with bd.Locations((20, 0, 10)):
            bd.Cone(6, 3, 8, align=(bd.Align.CENTER, bd.Align.CENTER, bd.Align.MIN))
        with bd.Locations((-20, 0, 10)):
            bd.Sphere(6)
    return part.part


def _loft():
    with bd.BuildPart() as part:
        with bd.BuildSketch():
            bd.Circle(10)
        with bd.BuildSketch(bd.Plane.XY.offset(20)):
            bd.Ellipse(14, 7)
        bd.loft()
    return part.part


@pytest.mark.parametrize("name", ["bracket", "torus", "loft"])
def test_every_surface_kind_matches_occt(name: str, make_cad, occt_sdf, rng: np.random.Generator) -> None:
    # planes, cylinders (convex and a hole), cones, spheres, tori and a B-spline, against OCCT's own
    # exact distance (BRepExtrema) and inside test, on points scattered around the surface
    shape = {"bracket": _bracket, "torus": lambda: bd.Torus(20, 5), "loft": _loft}[name]()
    cad = make_cad(shape, chordal_tolerance_mm=0.05, angular_tolerance_deg=20.0)
    tri = cad.mesh.triangles_mm
    pick = rng.integers(0, tri.shape[0], 300)
    w = rng.dirichlet(np.ones(3), 300)
    normals = cad.mesh.face_normals()[pick]
    points = np.einsum("nk,nkj->nj", w, tri[pick]) + normals * rng.normal(0.0, 0.5, (300, 1))
    points += rng.normal(0.0, 0.2, points.shape)
    result = signed_distances(points, cad)
    np.testing.assert_allclose(result.distance_mm, occt_sdf(shape, points), rtol=0.0, atol=ATOL_ITERATIVE)
    kinds = set(NominalSurface(cad).face_kinds)
    expected = {"bracket": {"plane", "cylinder", "cone", "sphere"}, "torus": {"torus"}, "loft": {"bspline"}}[name]
    assert expected <= kinds


@pytest.mark.parametrize("name", ["bracket", "loft"])
def test_threads_give_the_values_of_one_thread(name: str, make_cad, rng: np.random.Generator) -> None:
    # blocks of 50 points measured by 4 threads at once share the OCCT projectors and classifiers of
    # the B-spline and trimmed faces (points off the edges take that path): same values as one thread
    shape = {"bracket": _bracket, "loft": _loft}[name]()
    nominal = NominalSurface(make_cad(shape, chordal_tolerance_mm=0.05, angular_tolerance_deg=20.0))
    low, high = nominal.mesh.bounds_mm()
    points = rng.uniform(low - 3.0, high + 3.0, (1500, 3))
    one = signed_distances(points, nominal, chunk=50, workers=1)
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # threads swap every few bytecodes, inside a projection's sequence of calls
    try:
        four = signed_distances(points, nominal, chunk=50, workers=4)
    finally:
        sys.setswitchinterval(interval)
    assert np.array_equal(one.distance_mm, four.distance_mm)
    assert np.array_equal(one.closest_mm, four.closest_mm)
    assert np.array_equal(one.refined, four.refined)
    assert (~one.refined).sum() < one.refined.sum()  # the exact faces gave most values


def test_face_statistics_use_exact_areas(make_cad, rng: np.random.Generator) -> None:
    from asbuilt.compare import Tolerance

    cad = make_cad(bd.Cylinder(RADIUS, HEIGHT), chordal_tolerance_mm=0.1)
    nominal = NominalSurface(cad)
    points = _cylinder_points(rng, 2000, RADIUS + 0.05)
    result = signed_distances(points, nominal)
    rows = face_statistics(result, nominal, tolerance=Tolerance.symmetric(0.1))
    assert [r["surface_type"] for r in rows] == nominal.face_kinds
    side = nominal.face_kinds.index("cylinder")
    assert rows[side]["area_mm2"] == pytest.approx(2 * np.pi * RADIUS * HEIGHT, rel=1e-12)
    assert rows[side]["count"] == 2000 and rows[side]["verdict"] == "pass"
    assert rows[side]["mean_mm"] == pytest.approx(0.05, abs=ATOL_ITERATIVE)
    caps = [r for r in rows if r["surface_type"] == "plane"]
    assert all(r["count"] == 0 and r["verdict"] is None and r["mean_mm"] is None for r in caps)
    assert all(r["area_mm2"] == pytest.approx(np.pi * RADIUS**2, rel=1e-12) for r in caps)
    again = face_statistics(signed_distances(points, cad, exact=False), cad)  # from the CadPart itself
    assert [r["surface_type"] for r in again] == nominal.face_kinds


def test_points_far_off_an_edge_keep_the_mesh_value(make_cad, box_sdf, monkeypatch: pytest.MonkeyPatch,
                                                    rng: np.random.Generator) -> None:
    """Beyond the OCCT path's range the mesh value stays (within the chord): a bad pose cannot take minutes."""
    from asbuilt.compare import _exact

    half = np.array([20.0, 15.0, 10.0])
    cad = make_cad(bd.Box(*(2 * half)), chordal_tolerance_mm=0.01)
    decided: list[int] = []
    original = _exact.ExactFaces._decide

    def counting(self: Any, points: np.ndarray, tri: np.ndarray, mesh_d: np.ndarray) -> Any:
        decided.append(len(points))
        return original(self, points, tri, mesh_d)

    monkeypatch.setattr(_exact.ExactFaces, "_decide", counting)
    # round the edges and corners, 3-6 mm out: the closest points are on B-rep edges and vertices
    direction = rng.normal(size=(2000, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    corner = np.sign(direction) * half
    points = corner + rng.uniform(3.0, 6.0, (2000, 1)) * np.abs(direction) * np.sign(direction)
    result = signed_distances(points, NominalSurface(cad))
    assert sum(decided) == 0
    np.testing.assert_allclose(result.distance_mm, box_sdf(points, half), rtol=0.0, atol=cad.chordal_tolerance_mm)
