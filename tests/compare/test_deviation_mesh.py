"""Signed distances to triangle meshes: sign convention, analytic truth, open meshes, the output contract."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.compare import DeviationResult, NominalSurface, signed_distances
from asbuilt.compare._closest import MeshQuery, closest_on_triangles
from asbuilt.errors import InputError, InvalidValueError
from asbuilt.frames import Rigid3
from asbuilt.geometry import Mesh, PointCloud
from asbuilt.synth.parts import sphere

HALF = np.array([20.0, 15.0, 10.0])  # box half-extents (mm)
SIZE = float(2.0 * np.linalg.norm(HALF))  # its diagonal
ATOL = 1e-9 * SIZE  # closed-form truth, float64 arithmetic (DESIGN §8, kind 1)
# Open3D picks the closest triangle in float32: where two triangles are equally close to within
# float32 resolution either may be named, and the float64 distances then differ by at most a few
# float32 ulps of the coordinates (centred on the mesh): 4 x eps32 x size.
ATOL_F32 = 4.0 * float(np.finfo(np.float32).eps) * SIZE


def _on_triangles(mesh: Mesh, count: int, rng: np.random.Generator, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Points inside triangles (barycentric coordinates >= margin) and those triangles' normals."""
    tri = mesh.triangles_mm
    pick = rng.integers(0, tri.shape[0], count)
    w = rng.dirichlet(np.ones(3), count) * (1.0 - 3.0 * margin) + margin
    points = np.einsum("nk,nkj->nj", w, tri[pick])
    return points, mesh.face_normals()[pick]


def _shell_points(rng: np.random.Generator) -> np.ndarray:
    """Points at faces, edges and corners of the box, inside and outside, plus a random shell."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    offsets = np.array([0.3, -0.3, 2.0, -2.0, 1e-4, -1e-4])
    out = []
    for s in signs:
        corner = s * HALF
        for o in offsets:
            out.append(corner + o * s)  # along the corner's diagonal (outside: the vertex region)
            for axis in range(3):  # along each edge at its middle, pushed out along both other axes
                edge = corner.copy()
                edge[axis] = 0.0
                push = s.copy()
                push[axis] = 0.0
                out.append(edge + o * push)
                face = np.zeros(3)
                face[axis] = corner[axis]
                out.append(face + o * s * np.eye(3)[axis] + 0.37 * np.roll(s, 1) * np.roll(HALF, 1) * 0.5)
    random = rng.uniform(-HALF - 3.0, HALF + 3.0, (3000, 3))
    return np.vstack([np.array(out), random])


def test_sphere_scanned_too_large_reads_positive(rng: np.random.Generator) -> None:
    # the deviation sign test (DESIGN §8): outward offsets read +, inward -; keep the points away from
    # triangle edges (barycentric >= 0.15) so that the offset triangle stays the closest one
    part = sphere(40.0, subdivisions=4)
    points, normals = _on_triangles(part.mesh, 5000, rng, margin=0.15)
    for offset in (0.1, -0.1):
        result = signed_distances(points + offset * normals, part.mesh)
        np.testing.assert_allclose(result.distance_mm, offset, rtol=0.0, atol=1e-9 * 40.0)
    assert result.method == "mesh"
    assert (result.face_id == -1).all()


def test_box_faces_edges_corners_match_closed_form(box_mesh, box_sdf, rng: np.random.Generator) -> None:
    points = _shell_points(rng)
    result = signed_distances(points, box_mesh(HALF))
    np.testing.assert_allclose(result.distance_mm, box_sdf(points, HALF), rtol=0.0, atol=ATOL)
    # the foot points are on the box and at the reported distance
    np.testing.assert_allclose(np.linalg.norm(points - result.closest_mm, axis=1), np.abs(result.distance_mm),
                               rtol=0.0, atol=ATOL)
    assert np.all(np.abs(result.closest_mm) <= HALF + ATOL)
    assert set(np.unique(result.feature)) <= set(range(7))
    assert {0, 4, 5, 6} & set(np.unique(result.feature))  # faces and corners were both exercised


def test_open_box_keeps_right_signs(box_mesh, box_sdf, rng: np.random.Generator) -> None:
    # a box without its top face (not watertight): near the remaining edges and corners, inside and
    # outside, the sign and value are those of the closed box wherever the missing face is not nearer
    closed = box_sdf(points := _shell_points(rng), HALF)
    keep = (HALF[2] - points[:, 2]) > np.abs(closed) + 1e-6
    points, closed = points[keep], closed[keep]
    assert (closed < 0).sum() > 500 and (closed > 0).sum() > 500
    result = signed_distances(points, box_mesh(HALF, drop_top=True))
    assert np.array_equal(np.sign(result.distance_mm), np.sign(closed))
    np.testing.assert_allclose(result.distance_mm, closed, rtol=0.0, atol=ATOL)


def _wedge() -> Mesh:
    """A prism whose cross-section is a 20-degree wedge: a sharp convex edge along z at x = 30."""
    length, half_height = 30.0, 10.0
    w = length * np.tan(np.radians(10.0))
    xy = np.array([[length, 0.0], [0.0, w], [0.0, -w]])
    vertices = np.vstack([np.column_stack([xy, np.full(3, -half_height)]),
                          np.column_stack([xy, np.full(3, half_height)])])
    faces = np.array([[2, 1, 0], [4, 5, 3], [4, 3, 0], [1, 4, 0], [5, 4, 1], [2, 5, 1], [3, 5, 2], [0, 3, 2]])
    return Mesh(vertices, faces)


def test_sharp_edge_signs_need_pseudo_normals() -> None:
    # outside points around a 20-degree edge: the normal of the closest *face* gives the wrong sign
    # for many of them, the edge's pseudo-normal gives the right one (and inside points stay inside)
    mesh = _wedge()
    phi = np.radians(np.linspace(-79.0, 79.0, 400))  # the edge's Voronoi region is |phi| < 80 deg
    outside = np.column_stack([30.0 + 0.5 * np.cos(phi), 0.5 * np.sin(phi), np.linspace(-5.0, 5.0, 400)])
    inside = np.column_stack([np.linspace(20.0, 29.9, 50), np.zeros(50), np.zeros(50)])
    points = np.vstack([outside, inside])
    normals = mesh.face_normals()
    tri = mesh.triangles_mm
    plane = np.einsum("fj,ij->if", normals, points) - np.einsum("fj,fj->f", normals, tri[:, 0])
    truth = np.where((plane < 0.0).all(axis=1), -1.0, 1.0)  # convex: inside iff behind every face
    result = signed_distances(points, mesh)
    assert np.array_equal(np.sign(result.distance_mm), truth)
    np.testing.assert_allclose(np.abs(result.distance_mm[:400]), 0.5, rtol=0.0, atol=1e-9 * 60.0)  # edge distance
    hits = MeshQuery(mesh).closest(points)
    naive = np.sign(np.einsum("ij,ij->i", points - hits.foot_mm, normals[hits.triangle_id]))
    assert (naive != truth).sum() > 40  # the test does discriminate


def test_closest_on_triangle_regions() -> None:
    a, b, c = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    cases = {  # query -> (feature, foot)
        (0.2, 0.2, 1.0): (0, (0.2, 0.2, 0.0)),
        (0.5, -1.0, 0.3): (1, (0.5, 0.0, 0.0)),
        (1.0, 1.0, -2.0): (2, (0.5, 0.5, 0.0)),
        (-1.0, 0.5, 0.0): (3, (0.0, 0.5, 0.0)),
        (-1.0, -1.0, 1.0): (4, (0.0, 0.0, 0.0)),
        (2.0, -0.5, 0.0): (5, (1.0, 0.0, 0.0)),
        (-0.5, 2.0, 0.0): (6, (0.0, 1.0, 0.0)),
    }
    p = np.array(list(cases))
    n = len(cases)
    foot, feature = closest_on_triangles(p, np.tile(a, (n, 1)), np.tile(b, (n, 1)), np.tile(c, (n, 1)))
    assert feature.tolist() == [v[0] for v in cases.values()]
    np.testing.assert_allclose(foot, np.array([v[1] for v in cases.values()]), atol=1e-15)


def test_nan_rows_stay_nan_in_input_order(box_mesh, rng: np.random.Generator) -> None:
    points = rng.uniform(-25.0, 25.0, (200, 3))
    with_nan = points.copy()
    holes = [0, 17, 18, 199]
    with_nan[holes] = np.nan
    with_nan[5, 1] = np.nan  # one NaN coordinate makes the whole row missing
    result = signed_distances(with_nan, box_mesh(HALF))
    missing = np.zeros(200, dtype=bool)
    missing[[*holes, 5]] = True
    assert len(result) == 200
    assert np.array_equal(np.isnan(result.distance_mm), missing)
    assert np.isnan(result.closest_mm[missing]).all()
    assert (result.triangle_id[missing] == -1).all() and (result.feature[missing] == -1).all()
    assert np.array_equal(result.valid_mask, ~missing)
    reference = signed_distances(points[~missing], box_mesh(HALF))
    assert np.array_equal(result.distance_mm[~missing], reference.distance_mm)


def test_bad_inputs_raise_clear_errors(box_mesh) -> None:
    mesh = box_mesh(HALF)
    with pytest.raises(InputError, match="no points"):
        signed_distances(np.empty((0, 3)), mesh)
    with pytest.raises(InputError, match="all 3 scan points are NaN"):
        signed_distances(np.full((3, 3), np.nan), mesh)
    with pytest.raises(InvalidValueError, match="infinite"):
        signed_distances(np.array([[0.0, 0.0, np.inf]]), mesh)
    with pytest.raises(InvalidValueError, match=r"expected shape \(N, 3\)"):
        signed_distances(np.zeros((4, 2)), mesh)
    with pytest.raises(InvalidValueError, match="chunk"):
        signed_distances(np.zeros((4, 3)), mesh, chunk=0)
    with pytest.raises(InvalidValueError, match="workers"):
        signed_distances(np.zeros((4, 3)), mesh, workers=0)
    with pytest.raises(InvalidValueError, match="Mesh or a CadPart"):
        signed_distances(np.zeros((4, 3)), "box.stl")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="no triangles"):
        signed_distances(np.zeros((4, 3)), Mesh(np.zeros((3, 3)), np.empty((0, 3), dtype=np.int64)))
    with pytest.raises(InputError, match="zero area"):
        signed_distances(np.zeros((4, 3)), Mesh(np.zeros((3, 3)), np.array([[0, 1, 2]])))


def test_one_point_and_point_cloud_input(box_mesh) -> None:
    result = signed_distances(PointCloud(np.array([[0.0, 0.0, 12.0]])), box_mesh(HALF))
    assert isinstance(result, DeviationResult)
    np.testing.assert_allclose(result.distance_mm, [2.0], atol=ATOL)
    np.testing.assert_allclose(result.closest_mm, [[0.0, 0.0, 10.0]], atol=ATOL)


def test_deterministic_and_independent_of_chunking(box_mesh, rng: np.random.Generator) -> None:
    points = rng.uniform(-25.0, 25.0, (1000, 3))
    nominal = NominalSurface(box_mesh(HALF))
    first = signed_distances(points, nominal)
    again = signed_distances(points, box_mesh(HALF))
    small = signed_distances(points, nominal, chunk=7)
    for other in (again, small):
        assert np.array_equal(first.distance_mm, other.distance_mm)
        assert np.array_equal(first.closest_mm, other.closest_mm)
        assert np.array_equal(first.triangle_id, other.triangle_id)


def test_rigid_motion_moves_feet_and_keeps_distances(box_mesh, rng: np.random.Generator) -> None:
    points = _shell_points(rng)
    motion = Rigid3.random(rng, max_translation_mm=100.0)
    mesh = box_mesh(HALF)
    base = signed_distances(points, mesh)
    moved = signed_distances(motion.apply(points), mesh.transformed(motion))
    # the moved mesh is no longer centred at the origin: float32 resolution grows with the offset
    atol = ATOL_F32 * (1.0 + 2.0 * np.linalg.norm(motion.translation_mm) / SIZE)
    np.testing.assert_allclose(moved.distance_mm, base.distance_mm, rtol=0.0, atol=atol)
    # the closest point is unique outside a convex body (inside, points on the medial planes have several),
    # but it is ill-conditioned: a foot a distance e away on the surface is farther by only e²/(2d), so a
    # distance known to atol places the foot to sqrt(2 d atol)
    out = base.distance_mm > 0.0
    foot_error = np.linalg.norm(moved.closest_mm[out] - motion.apply(base.closest_mm[out]), axis=1)
    assert np.all(foot_error <= np.sqrt(2.0 * base.distance_mm[out] * atol) + atol)


def test_an_inside_out_closed_mesh_is_turned_around_with_a_warning(box_mesh, box_sdf,
                                                                    rng: np.random.Generator) -> None:
    from asbuilt.errors import AsbuiltWarning

    mesh = box_mesh(HALF)
    inside_out = Mesh(mesh.vertices_mm, mesh.faces[:, ::-1])
    points = _shell_points(rng)
    with pytest.warns(AsbuiltWarning, match="inside out"):
        surface = NominalSurface(inside_out)
    np.testing.assert_allclose(signed_distances(points, surface).distance_mm, box_sdf(points, HALF),
                               rtol=0.0, atol=ATOL)
    np.testing.assert_array_equal(surface.mesh.faces, mesh.faces)
    # triangles oriented unlike each other (two flipped): the volume tells nothing, taken as it is
    mixed_faces = mesh.faces.copy()
    mixed_faces[:2] = mixed_faces[:2, ::-1]
    mixed = Mesh(mesh.vertices_mm, mixed_faces)
    np.testing.assert_array_equal(NominalSurface(mixed).mesh.faces, mixed_faces)
    # an open mesh has no volume to tell in from out: taken as it is, whichever way it faces
    open_mesh = box_mesh(HALF, drop_top=True)
    flipped_open = Mesh(open_mesh.vertices_mm, open_mesh.faces[:, ::-1])
    np.testing.assert_array_equal(NominalSurface(flipped_open).mesh.faces, flipped_open.faces)


def test_triangle_soup_is_welded(box_mesh, box_sdf, rng: np.random.Generator) -> None:
    # an STL-like soup (no shared vertices) has the same edges and corners once welded: same answers
    mesh = box_mesh(HALF, drop_top=True)
    soup = Mesh(mesh.triangles_mm.reshape(-1, 3), np.arange(mesh.faces.size).reshape(-1, 3))
    points = _shell_points(rng)
    np.testing.assert_array_equal(signed_distances(points, soup).distance_mm,
                                  signed_distances(points, mesh).distance_mm)


def test_zero_area_triangles_are_ignored(box_mesh, box_sdf, rng: np.random.Generator) -> None:
    mesh = box_mesh(HALF)
    sliver = np.vstack([mesh.faces, [[0, 0, 1], [2, 3, 3]]])  # two collapsed triangles
    points = _shell_points(rng)
    result = signed_distances(points, Mesh(mesh.vertices_mm, sliver))
    np.testing.assert_allclose(result.distance_mm, box_sdf(points, HALF), rtol=0.0, atol=ATOL)
    assert result.triangle_id.max() < 12


def test_sign_convention_pinned_against_open3d_and_trimesh(rng: np.random.Generator) -> None:
    # DESIGN §4: ours is + outside; Open3D's compute_signed_distance agrees, trimesh's is the opposite
    import open3d as o3d
    import trimesh

    mesh = sphere(30.0, subdivisions=3).mesh
    centre = np.array([0.0, 0.0, 15.0])
    directions = rng.normal(size=(300, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    points = centre + directions * rng.uniform(10.0, 20.0, (300, 1))
    ours = signed_distances(points, mesh).distance_mm
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices_mm.astype(np.float32)),
                        o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    theirs = scene.compute_signed_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()
    tm = trimesh.proximity.signed_distance(mesh.to_trimesh(), points)
    keep = np.abs(ours) > 1e-3
    assert np.array_equal(np.sign(ours[keep]), np.sign(theirs[keep]))
    assert np.array_equal(np.sign(ours[keep]), -np.sign(tm[keep]))
    # float32 engine: agreement to a few float32 ulps of the 45 mm coordinates
    np.testing.assert_allclose(ours, theirs, rtol=0.0, atol=8.0 * float(np.finfo(np.float32).eps) * 45.0)
    np.testing.assert_allclose(ours, -tm, rtol=0.0, atol=1e-9 * 45.0)


def test_sliver_fan_is_measured_exactly(rng: np.random.Generator) -> None:
    # CAD tessellators cut planar faces into long slivers; Open3D's float32 choice of triangle is
    # then often a neighbour of the right one (off by up to ~0.1 mm here): the float64 walk across
    # edges must land on the closest triangle. Truth: points above a flat 120 x 80 face at height z.
    import open3d as o3d

    n = 300
    xs, ys = np.linspace(-60.0, 60.0, n), np.linspace(-40.0, 40.0, n)
    ring = np.vstack([np.column_stack([xs, np.full(n, -40.0)]), np.column_stack([np.full(n - 2, 60.0), ys[1:-1]]),
                      np.column_stack([xs[::-1], np.full(n, 40.0)]),
                      np.column_stack([np.full(n - 2, -60.0), ys[::-1][1:-1]])])
    faces = np.array([[0, i, i + 1] for i in range(1, len(ring) - 1)])  # a fan from one corner
    mesh = Mesh(np.column_stack([ring, np.zeros(len(ring))]), faces)
    points = np.column_stack([rng.uniform(-59.0, 59.0, 20000), rng.uniform(-39.0, 39.0, 20000),
                              rng.normal(0.0, 0.05, 20000)])
    result = signed_distances(points, mesh)
    np.testing.assert_allclose(result.distance_mm, points[:, 2], rtol=0.0, atol=1e-9 * 150.0)
    # without the walk: the float64 distance on the triangle Open3D names
    query = MeshQuery(mesh)
    answer = query._scene.compute_closest_points(
        o3d.core.Tensor((points - query.origin_mm).astype(np.float32)))
    named = query._scene_ids[answer["primitive_ids"].numpy().astype(np.int64)]
    corners = query.vertices_c[query.tri[named]]
    foot, _ = closest_on_triangles(points - query.origin_mm, corners[:, 0], corners[:, 1], corners[:, 2])
    raw = np.linalg.norm(points - query.origin_mm - foot, axis=1)
    assert (raw - np.abs(points[:, 2])).max() > 1e-3  # the test does discriminate
