"""CAD: STEP/IGES read with their units, tessellation within the stated chordal tolerance, face ids right."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from asbuilt.cad import CadPart
from asbuilt.errors import InputError, InvalidValueError, UnitsWarning
from asbuilt.io import read_cad, tessellate, write_mesh, write_step

Writer = Callable[[str, bytes], Path]

BOX = (40.0, 30.0, 20.0)  # mm
HOLE_RADIUS = 6.0  # mm, through the box along z


@pytest.fixture(scope="module")
def box_with_hole() -> Any:
    import build123d as bd

    return bd.Box(*BOX) - bd.Cylinder(HOLE_RADIUS, BOX[2])


@pytest.fixture(scope="module")
def step_file(tmp_path_factory: pytest.TempPathFactory, box_with_hole: Any) -> Path:
    path = tmp_path_factory.mktemp("cad") / "block.step"
    write_step(path, box_with_hole)
    return path


def _exact_area_volume() -> tuple[float, float, float]:
    """(area of the cylindrical face, total area, volume) of the box with the hole, in mm² and mm³."""
    a, b, c = BOX
    r = HOLE_RADIUS
    hole_wall = 2.0 * math.pi * r * c
    area = 2.0 * (a * b + a * c + b * c) - 2.0 * math.pi * r**2 + hole_wall
    volume = a * b * c - math.pi * r**2 * c
    return hole_wall, area, volume


def test_step_round_trip_volume_and_area(step_file: Path) -> None:
    tol = 0.01
    part = read_cad(step_file, chordal_tolerance_mm=tol, angular_tolerance_deg=20.0)
    assert isinstance(part, CadPart) and part.source == "block.step" and part.units == "mm"
    assert part.n_faces == 7 and part.chordal_tolerance_mm == tol
    hole_wall, area, volume = _exact_area_volume()
    assert part.shape.volume == pytest.approx(volume, rel=1e-12)
    tri = part.mesh.to_trimesh()
    assert tri.is_watertight and tri.is_winding_consistent
    # Every triangle corner lies on the surface and every triangle within `tol` of it, so the mesh
    # differs from the solid by at most a shell of thickness `tol` over the curved face. The hole's
    # outline is an inscribed polygon of sag <= tol: the wall's area shrinks and the two caps' areas
    # grow, each by a relative amount below 2 tol / r (4/3 tol / r for the disc, to first order).
    assert abs(tri.volume - volume) <= tol * hole_wall
    assert tri.volume > volume  # inscribed chords of a hole leave more material
    caps = 2.0 * math.pi * HOLE_RADIUS**2
    assert abs(part.mesh.area_mm2() - area) <= 2.0 * tol / HOLE_RADIUS * (hole_wall + caps)


def test_face_ids_cover_faces_and_map_to_the_right_ones(step_file: Path) -> None:
    from build123d import GeomType

    part = read_cad(step_file, chordal_tolerance_mm=0.01, angular_tolerance_deg=20.0)
    assert part.face_ids.shape == (part.mesh.faces.shape[0],) and part.face_ids.dtype == np.int64
    assert set(np.unique(part.face_ids)) == set(range(part.n_faces))
    corners = part.mesh.triangles_mm  # (F, 3, 3); the box is centred at the origin, the hole on the z axis
    for index, face in enumerate(part.faces):
        tris = corners[part.triangles_of_face(index)]
        if face.geom_type == GeomType.CYLINDER:
            radius = np.hypot(tris[..., 0], tris[..., 1])
            np.testing.assert_allclose(radius, HOLE_RADIUS, atol=1e-7)
        else:
            assert face.geom_type == GeomType.PLANE
            n = face.normal_at()
            normal = np.array([n.X, n.Y, n.Z])
            offsets = tris.reshape(-1, 3) @ normal
            np.testing.assert_allclose(offsets, offsets[0], atol=1e-9)  # all corners on the face's plane


@pytest.mark.parametrize("tol", [0.05, 0.005])
def test_cylinder_chord_error_is_the_stated_one(tol: float) -> None:
    """Corners on the true cylinder; edge midpoints and centroids within `tol` inside it; and the
    tolerance is really what sets the mesh: OCCT keeps a margin (its worst sag is about half the
    deflection asked for, measured here), so the worst sag must exceed a third of it."""
    import build123d as bd

    radius, height = 25.0, 10.0
    mesh, face_ids = tessellate(bd.Cylinder(radius, height), chordal_tolerance_mm=tol, angular_tolerance_deg=60.0)
    faces = bd.Cylinder(radius, height).faces()
    wall = next(i for i, f in enumerate(faces) if f.geom_type == bd.GeomType.CYLINDER)
    tris = mesh.triangles_mm[face_ids == wall]
    assert tris.shape[0] > 0
    np.testing.assert_allclose(np.hypot(tris[..., 0], tris[..., 1]), radius, atol=1e-9 * radius)
    midpoints = (tris + np.roll(tris, 1, axis=1)) / 2.0
    samples = np.concatenate([midpoints.reshape(-1, 3), tris.mean(axis=1)])
    sag = radius - np.hypot(samples[:, 0], samples[:, 1])
    assert sag.min() >= -1e-9
    assert sag.max() <= tol
    assert sag.max() > tol / 3.0


def test_tessellate_welds_a_closed_solid() -> None:
    import build123d as bd

    sphere = bd.Sphere(10.0)
    mesh, face_ids = tessellate(sphere, chordal_tolerance_mm=0.01)
    tri = mesh.to_trimesh()
    assert tri.is_watertight
    assert tri.volume == pytest.approx(4.0 / 3.0 * math.pi * 1000.0, rel=0.01)
    assert (face_ids == 0).all()
    with pytest.raises(InvalidValueError, match="chordal_tolerance_mm"):
        tessellate(sphere, chordal_tolerance_mm=0.0)
    with pytest.raises(InvalidValueError, match="build123d Shape"):
        tessellate("not a shape")


# --------------------------------------------------------------------------------------------- units


@pytest.mark.parametrize(("units", "marker"), [("in", b"INCH"), ("m", b"SI_UNIT($,.METRE.)")])
def test_step_units_are_written_and_honoured(tmp_path: Path, box_with_hole: Any, units: str, marker: bytes) -> None:
    path = tmp_path / f"block_{units}.step"
    write_step(path, box_with_hole, units=units)
    assert marker in path.read_bytes()
    part = read_cad(path)
    assert part.units == units
    size = part.shape.bounding_box().size
    np.testing.assert_allclose([size.X, size.Y, size.Z], BOX, rtol=1e-9)
    np.testing.assert_allclose(np.ptp(part.mesh.vertices_mm, axis=0), BOX, rtol=1e-9)


def test_explicit_units_override_the_file_with_a_warning(tmp_path: Path, box_with_hole: Any) -> None:
    path = tmp_path / "block_in.step"
    write_step(path, box_with_hole, units="in")
    with pytest.warns(UnitsWarning, match="declares its unit as in"):
        part = read_cad(path, units="mm")  # "the numbers are millimetres, whatever the file says"
    assert part.units == "mm"
    size = part.shape.bounding_box().size
    np.testing.assert_allclose([size.X, size.Y, size.Z], np.array(BOX) / 25.4, rtol=1e-9)
    # agreeing with the file is silent
    assert read_cad(path, units="in").units == "in"


def test_iges_in_inches(tmp_path: Path, box_with_hole: Any) -> None:
    from OCP.IGESControl import IGESControl_Controller, IGESControl_Writer

    IGESControl_Controller.Init_s()
    writer = IGESControl_Writer("IN", 1)  # faces as B-rep
    writer.AddShape(box_with_hole.wrapped)
    writer.ComputeModel()
    path = tmp_path / "block.igs"
    assert writer.Write(str(path))
    part = read_cad(path)
    assert part.units == "in" and part.n_faces == 7
    _, area, _ = _exact_area_volume()
    assert part.mesh.area_mm2() == pytest.approx(area, rel=1e-3)
    assert part.mesh.to_trimesh().is_watertight


def test_part_in_metres_declared_mm_warns(tmp_path: Path) -> None:
    import build123d as bd

    path = tmp_path / "tiny.step"
    write_step(path, bd.Box(0.1, 0.2, 0.3))  # a 0.3 m part modelled with mm numbers
    with pytest.warns(UnitsWarning, match="--units m"):
        read_cad(path)


# -------------------------------------------------------------------------------------------- errors


def test_bad_step_files(tmp_path: Path, step_file: Path, write_bytes: Writer, png_bytes: bytes) -> None:
    good = step_file.read_bytes()
    start = good.index(b"DATA;") + 5
    cases = {
        "empty.step": (b"", "empty"),
        "truncated.step": (good[: len(good) // 2], "truncated"),
        "corrupt.step": (good[:start] + b"\n#1 = GARBAGE(((;\n#2 = ;\n" + good[-40:], "cannot parse"),
        "image.step": (png_bytes, "PNG image"),
        "headeronly.stp": (good[:start] + b"\nENDSEC;\nEND-ISO-10303-21;\n", "no shape"),
        "text.stp": (b"solid x\nendsolid x\n", "not a STEP file"),
    }
    for name, (data, reason) in cases.items():
        with pytest.raises(InputError, match=reason) as info:
            read_cad(write_bytes(name, data))
        assert name in str(info.value)


def test_bad_iges_files(tmp_path: Path, write_bytes: Writer, mesh: Any) -> None:
    import build123d as bd
    from OCP.IGESControl import IGESControl_Controller, IGESControl_Writer

    IGESControl_Controller.Init_s()
    writer = IGESControl_Writer("MM", 1)
    writer.AddShape(bd.Box(1.0, 2.0, 3.0).wrapped)
    writer.ComputeModel()
    good_path = tmp_path / "good.igs"
    writer.Write(str(good_path))
    good = good_path.read_bytes()
    write_mesh(tmp_path / "m.stl", mesh)
    cases = {
        "empty.igs": (b"", "empty"),
        "truncated.igs": (good[: len(good) // 2], "truncated"),
        "mesh.iges": ((tmp_path / "m.stl").read_bytes(), "not an IGES file"),
    }
    for name, (data, reason) in cases.items():
        with pytest.raises(InputError, match=reason) as info:
            read_cad(write_bytes(name, data))
        assert name in str(info.value)


def test_missing_unknown_extension_and_bad_tolerance(tmp_path: Path, write_bytes: Writer, step_file: Path) -> None:
    with pytest.raises(InputError, match="no such file"):
        read_cad(tmp_path / "nothing.step")
    with pytest.raises(InputError, match="not a supported CAD format") as info:
        read_cad(write_bytes("part.sldprt", b"x"))
    assert ".step" in str(info.value) and ".igs" in str(info.value)
    with pytest.raises(InvalidValueError, match="angular_tolerance_deg"):
        read_cad(step_file, angular_tolerance_deg=0.0)


def test_write_step_failures_leave_nothing(tmp_path: Path, box_with_hole: Any) -> None:
    with pytest.raises(InvalidValueError, match="build123d Shape"):
        write_step(tmp_path / "x.step", object())
    with pytest.raises(InputError, match="not a supported STEP format"):
        write_step(tmp_path / "x.stl", box_with_hole)
    with pytest.raises(InputError, match="unknown length unit"):
        write_step(tmp_path / "x.step", box_with_hole, units="parsec")
    assert list(tmp_path.iterdir()) == []


def test_cad_part_validates() -> None:
    import trimesh

    from asbuilt.geometry import Mesh

    box = trimesh.creation.box((1.0, 1.0, 1.0))
    mesh = Mesh(box.vertices, box.faces)
    with pytest.raises(InvalidValueError, match="face_ids"):
        CadPart(None, mesh, np.zeros(3, np.int64), (), 0.01, 5.0)
    with pytest.raises(InvalidValueError, match=r"indices must lie in \[0, 0\]"):
        CadPart(None, mesh, np.full(12, 1), ("face",), 0.01, 5.0)
    with pytest.raises(InvalidValueError, match="chordal_tolerance_mm"):
        CadPart(None, mesh, np.zeros(12, np.int64), ("face",), -1.0, 5.0)


# ------------------------------------------------------------------------------------------ real data


@pytest.mark.data
@pytest.mark.parametrize(
    ("name", "units", "faces"),
    [("nist_ftc_11_asme1_rb.stp", "mm", 6), ("nist_ftc_06_asme1_rd.stp", "in", 144)],
)
def test_nist_step_part(shared_data: Path, name: str, units: str, faces: int) -> None:
    """NIST MBE PMI test parts: the declared unit is reported, every face is tessellated, the mesh
    is watertight and its area is the B-rep's within the chord error."""
    path = shared_data / "cad-nist-pmi-step" / name
    if not path.is_file():
        pytest.skip(f"{path} not found")
    part = read_cad(path, chordal_tolerance_mm=0.02, angular_tolerance_deg=10.0)
    assert part.units == units and part.n_faces == faces
    assert set(np.unique(part.face_ids)) == set(range(part.n_faces))
    tri = part.mesh.to_trimesh()
    assert tri.is_watertight
    assert part.mesh.area_mm2() == pytest.approx(part.shape.area, rel=1e-3)
    assert tri.volume == pytest.approx(part.shape.volume, rel=1e-3)


def test_reading_and_measuring_a_step_part_does_not_load_build123d(step_file: Path) -> None:
    """``import build123d`` costs ~1.5 s; reading, deviations and per-face statistics need OCP only."""
    import subprocess
    import sys

    code = (
        "import sys, numpy as np\n"
        "from asbuilt.io import read_cad\n"
        "from asbuilt.compare import signed_distances, face_statistics, NominalSurface\n"
        f"part = read_cad({str(step_file)!r})\n"
        "surface = NominalSurface(part)\n"
        "result = signed_distances(np.array([[15.0, 0.0, 10.5], [20.5, 0.0, 0.0]]), surface)\n"
        "rows = face_statistics(result, surface)\n"
        "assert abs(result.distance_mm[0] - 0.5) < 1e-9 and abs(result.distance_mm[1] - 0.5) < 1e-9\n"
        "assert len(rows) == part.n_faces\n"
        "print('build123d' in sys.modules)"
    )
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert loaded == "False"
    part = read_cad(step_file)
    assert part.faces[0].wrapped.IsSame(part.brep_faces[0]) and part.shape.volume > 0  # build123d on request


def test_a_tessellation_is_kept_and_used_again(tmp_path: Path, step_file: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """The second read of the same file with the same settings takes the mesh from the cache, bit for bit the
    first one's, without meshing; other tolerances or bytes get their own entry; a corrupt entry is made again."""
    import asbuilt.io.cad as cad

    monkeypatch.setenv("ASBUILT_CACHE_DIR", str(tmp_path / "cache"))
    first = read_cad(step_file)
    (entry,) = (tmp_path / "cache").iterdir()
    meshing = cad._tessellate

    def refuse(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("meshed again")

    monkeypatch.setattr(cad, "_tessellate", refuse)
    again = read_cad(step_file)
    np.testing.assert_array_equal(again.mesh.vertices_mm, first.mesh.vertices_mm)
    np.testing.assert_array_equal(again.mesh.faces, first.mesh.faces)
    np.testing.assert_array_equal(again.face_ids, first.face_ids)
    assert len(again.brep_faces) == len(first.brep_faces)
    monkeypatch.setattr(cad, "_tessellate", meshing)
    read_cad(step_file, chordal_tolerance_mm=0.05)
    assert len(list((tmp_path / "cache").iterdir())) == 2
    entry.write_bytes(b"not a cache file")
    remade = read_cad(step_file)
    np.testing.assert_array_equal(remade.mesh.faces, first.mesh.faces)
    assert entry.stat().st_size > 1000


def test_an_unusable_cache_folder_only_means_no_cache(tmp_path: Path, step_file: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    monkeypatch.setenv("ASBUILT_CACHE_DIR", str(blocker / "cache"))  # below a file: cannot be made
    assert len(read_cad(step_file).mesh.faces) > 0
    monkeypatch.setenv("ASBUILT_CACHE_DIR", "off")
    from asbuilt.io import tessellation_cache_dir

    assert tessellation_cache_dir() is None


def test_the_cache_keeps_the_most_recently_used_entries(tmp_path: Path, step_file: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    import os

    import asbuilt.io.cad as cad

    folder = tmp_path / "cache"
    monkeypatch.setenv("ASBUILT_CACHE_DIR", str(folder))
    monkeypatch.setattr(cad, "CACHE_ENTRIES", 2)
    read_cad(step_file)
    (kept,) = folder.iterdir()
    os.utime(kept, (1.0, 1.0))  # long unused ...
    read_cad(step_file, chordal_tolerance_mm=0.05)
    (dropped,) = set(folder.iterdir()) - {kept}
    os.utime(dropped, (2.0, 2.0))  # used after the first (mtimes set: coarse file clocks cannot tie them)
    read_cad(step_file)  # ... until read again: now the most recently used
    read_cad(step_file, chordal_tolerance_mm=0.07)  # a third entry: the least recently used one goes
    assert len(list(folder.iterdir())) == 2 and kept.exists() and not dropped.exists()
