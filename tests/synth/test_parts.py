"""Parametric parts: watertight, outward normals, exact vertices, dimensions that match the mesh."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asbuilt.errors import InvalidValueError
from asbuilt.geometry import Arc2D, Circle2D, Line2D
from asbuilt.synth import parts

ALL_PARTS = [parts.box, parts.cylinder, parts.sphere, parts.plate_with_holes, parts.rounded_plate,
             parts.slotted_bar, parts.l_bracket]


@pytest.mark.parametrize("make", ALL_PARTS, ids=lambda f: f.__name__)
def test_part_is_watertight_with_outward_normals(make) -> None:
    part = make()
    mesh = part.mesh.to_trimesh()
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.volume > 0  # outward normals give a positive signed volume
    lo, _ = part.mesh.bounds_mm()
    assert lo[2] == 0.0  # resting on z = 0
    # the analytic volume differs from the mesh's by the tessellation only
    chord = part.dimensions.get("chord_error_mm", 0.0)
    for key in ("holes", "slots"):
        chord = max([chord] + [h["chord_error_mm"] for h in part.dimensions.get(key, [])])
    rel = abs(mesh.volume - part.dimensions["volume_mm3"]) / part.dimensions["volume_mm3"]
    # area error of an inscribed polygon <= perimeter * chord error; 2x margin for the sphere's caps
    bound = 2.0 * mesh.area * chord / part.dimensions["volume_mm3"] + 1e-12
    assert rel <= bound


@pytest.mark.parametrize("make", [parts.box, parts.l_bracket, parts.rounded_plate], ids=lambda f: f.__name__)
def test_polygonal_volume_is_exact(make) -> None:
    part = make()
    if part.name == "rounded_plate":
        part = parts.rounded_plate(corner_radius_mm=10.0, holes=())
        n = part.dimensions["segments_per_circle"]
        area = 100.0 * 60.0 - 4 * 100.0 + 100.0 * 0.5 * n * math.sin(2 * math.pi / n)
        assert part.mesh.to_trimesh().volume == pytest.approx(area * 5.0, rel=1e-12)
    else:
        assert part.mesh.to_trimesh().volume == pytest.approx(part.dimensions["volume_mm3"], rel=1e-12)


def test_plate_holes_vertices_lie_exactly_on_their_circles() -> None:
    holes = ((-30.0, -10.0, 8.0), (25.5, 12.25, 13.0))
    part = parts.plate_with_holes(100.0, 60.0, 5.0, holes)
    v = part.mesh.vertices_mm
    for (x, y, d), dims in zip(holes, part.dimensions["holes"], strict=True):
        r = np.hypot(v[:, 0] - x, v[:, 1] - y)
        on = r < d  # the hole's vertices (the plate corners are far away)
        assert on.sum() == 2 * dims["segments_per_circle"]
        np.testing.assert_allclose(r[on], d / 2.0, rtol=0, atol=1e-12)
        assert dims["chord_error_mm"] <= 0.002
    assert part.dimensions["thickness_mm"] == 5.0
    # through holes: the top cap has no triangle covering a hole centre
    top = part.mesh.triangles_mm[part.mesh.face_normals()[:, 2] > 0.5]
    for x, y, _ in holes:
        a, b, c = top[:, 0, :2] - (x, y), top[:, 1, :2] - (x, y), top[:, 2, :2] - (x, y)

        def cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
            return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]

        s1 = cross(b - a, -a)
        s2 = cross(c - b, -b)
        s3 = cross(a - c, -c)
        inside = ((s1 > 0) & (s2 > 0) & (s3 > 0)) | ((s1 < 0) & (s2 < 0) & (s3 < 0))
        assert not inside.any()


def test_segments_for_radius_meets_the_chord_error() -> None:
    for r in (0.5, 5.0, 50.0, 500.0):
        for tol in (0.01, 0.002, 0.0005):
            n = parts.segments_for_radius(r, tol)
            assert n % 8 == 0 and n >= 32
            assert parts.chord_error(r, n) <= tol
            assert n == 32 or parts.chord_error(r, n - 8) > tol


def test_top_profile_primitives() -> None:
    plate = parts.rounded_plate(100.0, 60.0, 5.0, 10.0, holes=((0.0, 0.0, 20.0),))
    outline, holes = parts.profile_primitives(plate.dimensions["top_profile"])
    assert [type(p) for p in outline] == [Arc2D, Line2D] * 4
    assert sum(p.length_mm for p in outline) == pytest.approx(2 * (100 + 60) - 8 * 10 + 2 * math.pi * 10, rel=1e-12)
    # the loop is closed: each primitive ends where the next starts
    ends = [p.end_mm for p in outline]
    starts = [p.start_mm for p in outline[1:] + outline[:1]]
    np.testing.assert_allclose(ends, starts, atol=1e-12)
    assert len(holes) == 1 and isinstance(holes[0][0], Circle2D) and holes[0][0].diameter_mm == 20.0
    bar = parts.slotted_bar()
    _, slots = parts.profile_primitives(bar.dimensions["top_profile"])
    length = sum(p.length_mm for p in slots[0])
    assert length == pytest.approx(2 * (40.0 - 10.0) + math.pi * 10.0, rel=1e-12)


def test_sphere_vertices_on_the_sphere() -> None:
    part = parts.sphere(40.0, subdivisions=3)
    r = np.linalg.norm(part.mesh.vertices_mm - (0.0, 0.0, 20.0), axis=1)
    np.testing.assert_allclose(r, 20.0, atol=1e-12)


@pytest.mark.parametrize(
    "call",
    [
        lambda: parts.box(-1.0, 2.0, 3.0),
        lambda: parts.plate_with_holes(50.0, 30.0, 3.0, ((24.0, 0.0, 5.0),)),  # pierces the edge
        lambda: parts.plate_with_holes(50.0, 30.0, 3.0, ((0.0, 0.0, 10.0), (4.0, 0.0, 10.0))),  # overlap
        lambda: parts.rounded_plate(40.0, 20.0, 3.0, 10.0),  # radius too large
        lambda: parts.slotted_bar(slots=((0.0, 0.0, 5.0, 10.0),)),  # shorter than wide
        lambda: parts.l_bracket(thickness_mm=100.0),
        lambda: parts.extrude_profile([[0, 0], [1, 1], [2, 2]], height_mm=1.0),  # zero area
    ],
)
def test_invalid_parts_raise(call) -> None:
    with pytest.raises(InvalidValueError):
        call()
