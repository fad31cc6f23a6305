"""DXF / SVG / STEP / STL / macro exports of a profile, re-imported and compared (area to 1e-6)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from asbuilt.cad.sketch import catia_macro, dxf_bytes, freecad_macro, svg_text
from asbuilt.cad.solid import extrude_loops, intersect_silhouettes, solid_to_mesh
from asbuilt.geometry.profile import Arc2D, Circle2D, Line2D


def _profile() -> tuple[list, list]:  # type: ignore[type-arg]
    """A 100 x 60 plate with two rounded corners (r 10) and a hole of diameter 12."""
    r = 10.0
    outline = [Line2D(np.array([0.0, 0.0]), np.array([90.0, 0.0])),
               Arc2D(np.array([90.0, 10.0]), r, -math.pi / 2, math.pi / 2),
               Line2D(np.array([100.0, 10.0]), np.array([100.0, 50.0])),
               Arc2D(np.array([90.0, 50.0]), r, 0.0, math.pi / 2),
               Line2D(np.array([90.0, 60.0]), np.array([0.0, 60.0])),
               Line2D(np.array([0.0, 60.0]), np.array([0.0, 0.0]))]
    holes = [[Circle2D(np.array([40.0, 30.0]), 6.0)]]
    return outline, holes


AREA = 100 * 60 - 2 * (1 - math.pi / 4) * 100 - math.pi * 36


def test_dxf_reimport_area(tmp_path: Path) -> None:
    import ezdxf
    from ezdxf import units

    outline, holes = _profile()
    path = tmp_path / "p.dxf"
    path.write_bytes(dxf_bytes([(outline, holes)]))
    doc = ezdxf.readfile(path)
    assert doc.units == units.MM
    msp = doc.modelspace()
    kinds = sorted(e.dxftype() for e in msp)
    assert kinds == ["ARC", "ARC", "CIRCLE", "LINE", "LINE", "LINE", "LINE"]
    # exact area by Green's theorem over the entities as stored (the loop runs counter-clockwise, DXF arcs too)
    area = 0.0
    for e in msp.query("LINE"):
        (x1, y1), (x2, y2) = (e.dxf.start.x, e.dxf.start.y), (e.dxf.end.x, e.dxf.end.y)
        area += 0.5 * (x1 * y2 - x2 * y1)
    for e in msp.query("ARC"):
        (cx, cy), r = (e.dxf.center.x, e.dxf.center.y), e.dxf.radius
        a0, a1 = math.radians(e.dxf.start_angle), math.radians(e.dxf.end_angle)
        a1 = a1 if a1 > a0 else a1 + 2 * math.pi
        chord = cx * (math.sin(a1) - math.sin(a0)) - cy * (math.cos(a1) - math.cos(a0))
        area += 0.5 * (r * r * (a1 - a0) + r * chord)
    c = next(iter(msp.query("CIRCLE")))
    area -= math.pi * c.dxf.radius**2
    assert abs(area - AREA) / AREA < 1e-6


def test_step_and_stl_reimport(tmp_path: Path) -> None:
    from asbuilt.io import read_cad, read_mesh, write_mesh, write_step

    outline, holes = _profile()
    solid = extrude_loops(outline, holes, thickness_mm=5.0)
    write_step(tmp_path / "p.step", solid)
    part = read_cad(tmp_path / "p.step")
    assert abs(part.shape.volume - 5.0 * AREA) / (5.0 * AREA) < 1e-6
    top = max(part.shape.faces(), key=lambda f: f.center().Z if f.area > 1000 else -1)
    assert abs(top.area - AREA) / AREA < 1e-6
    mesh = solid_to_mesh(solid)
    write_mesh(tmp_path / "p.stl", mesh)
    tm = read_mesh(tmp_path / "p.stl").to_trimesh()
    tm.merge_vertices()  # STL stores every triangle's corners
    assert tm.is_watertight
    assert abs(tm.volume - 5.0 * AREA) / (5.0 * AREA) < 2e-3


def test_svg_and_macros_mention_every_primitive() -> None:
    outline, holes = _profile()
    svg = svg_text([(outline, holes)])
    assert svg.count(" A") >= 4 and 'fill-rule="evenodd"' in svg
    fc = freecad_macro(outline, holes, thickness_mm=5.0)
    assert fc.count("Part.LineSegment") == 4 and fc.count("Part.Arc") == 2 and fc.count("Part.Circle") == 1
    assert "pad.Length = 5.000000" in fc
    compile(fc, "part.FCMacro", "exec")
    cat = catia_macro(outline, holes, thickness_mm=5.0)
    assert cat.count("CreateLine") == 4 and cat.count("CreateCircle(") == 2 and "AddNewPad(sketch1, 5.000000)" in cat


def test_svg_frames_the_profile_not_the_circles_of_its_arcs() -> None:
    """A long edge fitted as a shallow arc (radius 1 m, 0.3 mm of sagitta over 50 mm): the drawing's box is the
    profile's, with its margin (the arc's whole circle made the drawing 2 m wide and the part a speck)."""
    import re

    radius, half = 1000.0, 25.0
    sweep = 2.0 * math.asin(half / radius)
    centre = np.array([0.0, 30.0 - math.sqrt(radius**2 - half**2)])  # chord from (25, 30) to (-25, 30)
    outline = [Line2D(np.array([-25.0, 0.0]), np.array([25.0, 0.0])),
               Line2D(np.array([25.0, 0.0]), np.array([25.0, 30.0])),
               Arc2D(centre, radius, math.pi / 2 - sweep / 2, sweep),
               Line2D(np.array([-25.0, 30.0]), np.array([-25.0, 0.0]))]
    box = [float(v) for v in re.search(r'viewBox="([^"]+)"', svg_text([(outline, [])])).group(1).split()]
    np.testing.assert_allclose(box, [-30.0, -5.0, 60.0, 30.0 + radius - math.sqrt(radius**2 - half**2) + 10.0],
                               atol=1e-3)


def test_silhouette_intersection_of_an_l_bracket() -> None:
    # front view (x, z): an L; top view (x, y): the 60 x 40 rectangle -> the L-bracket solid
    L = [np.array(p, float) for p in ([-30, -22.5], [30, -22.5], [30, -16.5], [-24, -16.5], [-24, 22.5], [-30, 22.5])]
    front = [Line2D(L[i], L[(i + 1) % 6]) for i in range(6)]
    R = [np.array(p, float) for p in ([-30, -20], [30, -20], [30, 20], [-30, 20])]
    top = [Line2D(R[i], R[(i + 1) % 4]) for i in range(4)]
    solid = intersect_silhouettes([(front, [], "front"), (top, [], "top")], depth_mm=200.0)
    area_l = 60 * 6 + 6 * 39
    assert abs(solid.volume - area_l * 40) / (area_l * 40) < 1e-6
