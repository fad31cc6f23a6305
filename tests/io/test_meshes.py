"""Meshes: round trips at the precision each format holds, scenes merged, units, clear errors."""

from __future__ import annotations

import io
import re
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from asbuilt.errors import InputError, InvalidValueError, UnitsWarning
from asbuilt.geometry import Mesh, PointCloud
from asbuilt.io import MESH_READ_FORMATS, read_mesh, write_mesh, write_point_cloud
from asbuilt.testing import assert_points_close

Writer = Callable[[str, bytes], Path]

EXACT_MM = 1e-9
FLOAT32_MM = 1e-5  # the fixture's coordinates lie in [60, 140] mm, where float32 steps are 7.6e-6 mm


@pytest.mark.parametrize(
    ("ext", "binary", "atol_mm"),
    [
        ("obj", True, EXACT_MM),
        ("off", True, EXACT_MM),
        ("ply", True, EXACT_MM),
        ("ply", False, EXACT_MM),
        ("3mf", True, EXACT_MM),
        ("glb", True, FLOAT32_MM),
    ],
)
def test_round_trip_keeps_vertex_order(tmp_path: Path, mesh: Mesh, ext: str, binary: bool, atol_mm: float) -> None:
    path = tmp_path / f"m.{ext}"
    write_mesh(path, mesh, binary=binary)
    back = read_mesh(path)
    assert back.vertices_mm.shape == mesh.vertices_mm.shape
    np.testing.assert_array_equal(back.faces, mesh.faces)
    assert_points_close(back.vertices_mm, mesh.vertices_mm, atol_mm=atol_mm)


@pytest.mark.parametrize(("binary", "atol_mm"), [(True, FLOAT32_MM), (False, EXACT_MM)])
def test_stl_round_trip_by_triangle_corners(tmp_path: Path, mesh: Mesh, binary: bool, atol_mm: float) -> None:
    """STL stores three corners per triangle: compare the corners, not a vertex list."""
    write_mesh(tmp_path / "m.stl", mesh, binary=binary)
    back = read_mesh(tmp_path / "m.stl")
    assert back.faces.shape == mesh.faces.shape
    assert_points_close(back.triangles_mm.reshape(-1, 3), mesh.triangles_mm.reshape(-1, 3), atol_mm=atol_mm)


def test_float32_formats_are_not_exact(tmp_path: Path, mesh: Mesh) -> None:
    """Guards the honesty of the tolerance table: binary STL really is float32."""
    write_mesh(tmp_path / "m.stl", mesh)
    back = read_mesh(tmp_path / "m.stl")
    error = np.abs(back.triangles_mm - mesh.triangles_mm).max()
    assert 1e-9 < error < FLOAT32_MM


def test_binary_stl_is_read_as_trimesh_reads_it(tmp_path: Path, mesh: Mesh) -> None:
    """asbuilt reads binary STL with numpy (trimesh's import is slower than the reading): same mesh."""
    import trimesh

    write_mesh(tmp_path / "m.stl", mesh)
    ours = read_mesh(tmp_path / "m.stl", units="cm")
    theirs = trimesh.load(str(tmp_path / "m.stl"), file_type="stl", force="mesh", process=False)
    np.testing.assert_array_equal(ours.vertices_mm, np.asarray(theirs.vertices, dtype=np.float64) * 10.0)
    np.testing.assert_array_equal(ours.faces, theirs.faces)


def test_binary_stl_with_nan_corners_is_refused(tmp_path: Path, mesh: Mesh, write_bytes: Writer) -> None:
    write_mesh(tmp_path / "m.stl", mesh)
    data = bytearray((tmp_path / "m.stl").read_bytes())
    data[84 + 12:84 + 16] = np.float32(np.nan).tobytes()  # x of the first corner of the first triangle
    with pytest.raises(InputError, match="non-finite") as info:
        read_mesh(write_bytes("nan.stl", bytes(data)))
    assert "nan.stl" in str(info.value)


def test_ply_keeps_vertex_colours(tmp_path: Path, mesh: Mesh, rng: np.random.Generator) -> None:
    colors = rng.integers(0, 256, mesh.vertices_mm.shape).astype(np.uint8)
    write_mesh(tmp_path / "c.ply", Mesh(mesh.vertices_mm, mesh.faces, colors))
    np.testing.assert_array_equal(read_mesh(tmp_path / "c.ply").vertex_colors, colors)


def test_scene_is_merged_into_one_mesh(tmp_path: Path) -> None:
    import trimesh

    a = trimesh.creation.box((10.0, 10.0, 10.0))
    b = trimesh.creation.box((5.0, 5.0, 5.0))
    scene = trimesh.Scene()
    scene.add_geometry(a, node_name="a")
    scene.add_geometry(b, node_name="b", transform=trimesh.transformations.translation_matrix([100.0, 0.0, 0.0]))
    (tmp_path / "s.glb").write_bytes(scene.export(file_type="glb"))
    back = read_mesh(tmp_path / "s.glb")
    assert back.faces.shape[0] == 24
    low, high = back.bounds_mm()
    np.testing.assert_allclose(low, [-5.0, -5.0, -5.0], atol=1e-5)
    np.testing.assert_allclose(high, [102.5, 5.0, 5.0], atol=1e-5)


def test_gltf_with_separate_buffer(tmp_path: Path, mesh: Mesh) -> None:
    files = mesh.to_trimesh().export(file_type="gltf")
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    back = read_mesh(tmp_path / "model.gltf")
    assert_points_close(back.vertices_mm, mesh.vertices_mm, atol_mm=FLOAT32_MM)


# --------------------------------------------------------------------------------------------- units


@pytest.mark.parametrize(("units", "scale"), [("m", 1000.0), ("in", 25.4)])
def test_declared_units(tmp_path: Path, units: str, scale: float) -> None:
    import trimesh

    small = trimesh.creation.box((0.1, 0.2, 0.3))
    mesh = Mesh(small.vertices, small.faces)
    write_mesh(tmp_path / "b.obj", mesh)
    back = read_mesh(tmp_path / "b.obj", units=units)
    np.testing.assert_allclose(back.vertices_mm, mesh.vertices_mm * scale, rtol=1e-15, atol=0)
    write_mesh(tmp_path / "b2.obj", back, units=units)
    assert_points_close(read_mesh(tmp_path / "b2.obj", units=units).vertices_mm, back.vertices_mm, atol_mm=EXACT_MM)


def test_metres_read_as_mm_warns(tmp_path: Path) -> None:
    import trimesh

    box_m = trimesh.creation.box((0.1, 0.05, 0.02))
    write_mesh(tmp_path / "box.stl", Mesh(box_m.vertices, box_m.faces), binary=False)
    with pytest.warns(UnitsWarning, match="--units m"):
        read_mesh(tmp_path / "box.stl")


def _with_3mf_unit(path: Path, unit: str) -> None:
    """Rewrite a 3MF file so its model declares ``unit``."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(buffer, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            if name.endswith(".model"):
                data = re.sub(rb'unit="\w+"', f'unit="{unit}"'.encode(), data, count=1)
            dst.writestr(name, data)
    path.write_bytes(buffer.getvalue())


def test_3mf_declared_unit_is_honoured(tmp_path: Path, mesh: Mesh) -> None:
    path = tmp_path / "inch.3mf"
    write_mesh(path, mesh)
    _with_3mf_unit(path, "inch")
    back = read_mesh(path)
    np.testing.assert_allclose(back.vertices_mm, mesh.vertices_mm * 25.4, rtol=1e-15)
    with pytest.warns(UnitsWarning, match="declares its unit as in"):
        raw = read_mesh(path, units="mm")
    assert_points_close(raw.vertices_mm, mesh.vertices_mm, atol_mm=EXACT_MM)
    with pytest.raises(InvalidValueError, match="millimetres"):
        write_mesh(tmp_path / "m.3mf", mesh, units="m")


# -------------------------------------------------------------------------------------------- errors


def _bad_variants(ext: str, good: bytes) -> dict[str, bytes]:
    """Corrupt and truncated versions of a good ``ext`` file (empty is added by the caller)."""
    half = good[: len(good) // 2]
    if ext == "obj":
        corrupt = good.replace(b"\nv ", b"\nv abc ", 3)
        half = good[: good.index(b"\nf ") // 2]  # OBJ has no counts: a cut in the vertex list is detectable
    elif ext == "off":
        corrupt = good.replace(b"\n1", b"\nx", 3)
    elif ext == "ply":
        corrupt = good.replace(b"element face", b"element fa ce", 1)
    elif ext == "stl":
        corrupt = good[:80] + (10**6).to_bytes(4, "little") + good[84:]  # a triangle count the data does not have
    elif ext == "3mf":
        buffer = io.BytesIO()
        with zipfile.ZipFile(io.BytesIO(good)) as src, zipfile.ZipFile(buffer, "w") as dst:
            for name in src.namelist():
                data = src.read(name)
                dst.writestr(name, data[: len(data) // 2] if name.endswith(".model") else data)
        corrupt = buffer.getvalue()  # a valid archive holding broken XML
    else:  # glb: the JSON chunk overwritten
        corrupt = good[:20] + b"x" * 40 + good[60:]
    return {"corrupt": corrupt, "truncated": half, "empty": b""}


@pytest.mark.parametrize("ext", ["stl", "obj", "ply", "off", "3mf", "glb"])
def test_bad_files_give_input_error_naming_the_file(
    tmp_path: Path, mesh: Mesh, write_bytes: Writer, png_bytes: bytes, ext: str
) -> None:
    write_mesh(tmp_path / f"good.{ext}", mesh)
    cases = _bad_variants(ext, (tmp_path / f"good.{ext}").read_bytes())
    cases["wrong_format"] = png_bytes
    for kind, data in cases.items():
        path = write_bytes(f"{kind}.{ext}", data)
        with pytest.raises(InputError) as info:
            read_mesh(path)
        assert path.name in str(info.value), (kind, str(info.value))


def test_ascii_stl_truncated(tmp_path: Path, mesh: Mesh, write_bytes: Writer) -> None:
    write_mesh(tmp_path / "a.stl", mesh, binary=False)
    good = (tmp_path / "a.stl").read_bytes()
    with pytest.raises(InputError, match="truncated"):
        read_mesh(write_bytes("cut.stl", good[: len(good) // 2]))


def test_ply_named_stl_and_point_cloud_files(tmp_path: Path, mesh: Mesh, write_bytes: Writer) -> None:
    write_mesh(tmp_path / "m.ply", mesh)
    with pytest.raises(InputError, match="PLY file, not the STL file"):
        read_mesh(write_bytes("m.stl", (tmp_path / "m.ply").read_bytes()))
    write_point_cloud(tmp_path / "scan.ply", PointCloud(mesh.vertices_mm))
    with pytest.raises(InputError, match="point cloud, not a mesh") as info:
        read_mesh(tmp_path / "scan.ply")
    assert "read_point_cloud" in str(info.value)
    with pytest.raises(InputError, match="point cloud, not a mesh"):
        read_mesh(write_bytes("pts.obj", b"v 1 2 3\nv 4 5 6\nv 7 8 10\n"))


def test_missing_and_unknown_extension(tmp_path: Path, write_bytes: Writer) -> None:
    with pytest.raises(InputError, match="no such file"):
        read_mesh(tmp_path / "none.stl")
    with pytest.raises(InputError, match="not a supported mesh format") as info:
        read_mesh(write_bytes("m.dae", b"<COLLADA/>"))
    for ext in MESH_READ_FORMATS:
        assert f".{ext}" in str(info.value)


def test_write_rejects_unusable_meshes(tmp_path: Path, mesh: Mesh) -> None:
    with pytest.raises(InvalidValueError, match="no triangles"):
        write_mesh(tmp_path / "e.stl", Mesh(np.zeros((3, 3)), np.zeros((0, 3), np.int64)))
    with pytest.raises(InputError, match="not a supported mesh format"):
        write_mesh(tmp_path / "m.gltf", mesh)
    assert list(tmp_path.iterdir()) == []
