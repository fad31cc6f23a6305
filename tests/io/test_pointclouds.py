"""Point clouds: exact round trips, extra PLY fields kept, declared units, and clear errors for bad files."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from asbuilt.errors import AsbuiltWarning, InputError, InvalidValueError, UnitsWarning
from asbuilt.geometry import Mesh, PointCloud
from asbuilt.io import POINT_CLOUD_READ_FORMATS, read_point_cloud, write_mesh, write_point_cloud
from asbuilt.testing import assert_points_close

Writer = Callable[[str, bytes], Path]

EXACT_MM = 1e-9  # float64 formats
FLOAT32_MM = 1e-5  # float32 formats (E57 through pye57), coordinates below 100 mm


def _assert_same(back: PointCloud, cloud: PointCloud, *, atol_mm: float, fields: tuple[str, ...]) -> None:
    assert_points_close(back.points_mm, cloud.points_mm, atol_mm=atol_mm)
    for name in fields:
        np.testing.assert_allclose(
            back.fields[name], cloud.fields[name], rtol=0, atol=1e-9 if atol_mm == EXACT_MM else 1e-6, equal_nan=True
        )


# ------------------------------------------------------------------------------------------ round trips


@pytest.mark.parametrize(
    ("ext", "binary"),
    [("ply", True), ("ply", False), ("pcd", True), ("pcd", False), ("xyz", True), ("csv", True), ("txt", True)],
)
def test_round_trip_is_exact(tmp_path: Path, cloud: PointCloud, ext: str, binary: bool) -> None:
    path = tmp_path / f"cloud.{ext}"
    write_point_cloud(path, cloud, binary=binary)
    back = read_point_cloud(path)
    assert len(back) == len(cloud)
    assert np.isnan(back.points_mm[7]).all()
    _assert_same(back, cloud, atol_mm=EXACT_MM, fields=("deviation", "intensity"))
    assert back.normals is not None and cloud.normals is not None
    np.testing.assert_allclose(back.normals, cloud.normals, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(back.colors, cloud.colors)
    assert set(back.fields) == {"deviation", "intensity"}


def test_e57_round_trip_float32(tmp_path: Path, cloud: PointCloud) -> None:
    path = tmp_path / "cloud.e57"
    with pytest.warns(AsbuiltWarning, match="not written: normals, deviation"):
        write_point_cloud(path, cloud)
    back = read_point_cloud(path)
    assert len(back) == len(cloud) and np.isnan(back.points_mm[7]).all()
    _assert_same(back, cloud, atol_mm=FLOAT32_MM, fields=("intensity",))
    np.testing.assert_array_equal(back.colors, cloud.colors)
    assert back.normals is None and set(back.fields) == {"intensity"}


def test_e57_scans_merged_with_their_poses(tmp_path: Path, rng: np.random.Generator) -> None:
    import pye57
    from scipy.spatial.transform import Rotation

    a = rng.uniform(-50.0, 50.0, (40, 3))
    b = rng.uniform(-50.0, 50.0, (25, 3))
    rotation = Rotation.from_rotvec([0.1, -0.4, 0.7])
    translation = np.array([12.5, -3.0, 40.0])
    quat_xyzw = rotation.as_quat()
    path = tmp_path / "two.e57"
    e57 = pye57.E57(str(path), mode="w")
    e57.write_scan_raw({f"cartesian{c}": a[:, i].copy() for i, c in enumerate("XYZ")})
    e57.write_scan_raw(
        {f"cartesian{c}": b[:, i].copy() for i, c in enumerate("XYZ")},
        rotation=np.r_[quat_xyzw[3], quat_xyzw[:3]],  # E57 stores w, x, y, z
        translation=translation,
    )
    e57.close()
    back = read_point_cloud(path)
    expected = np.vstack([a, rotation.apply(b) + translation])
    assert_points_close(back.points_mm, expected, atol_mm=FLOAT32_MM)
    assert back.colors is None and "intensity" not in back.fields


@pytest.mark.parametrize("binary", [True, False])
def test_foreign_ply_keeps_every_scalar_property(tmp_path: Path, rng: np.random.Generator, binary: bool) -> None:
    """A PLY as scanners write it: float32 coordinates, uchar colours, float and int extras, a list."""
    from plyfile import PlyData, PlyElement

    n = 50
    vertex = np.zeros(
        n,
        dtype=[
            ("x", "f4"),
            ("y", "f4"),
            ("z", "f4"),
            ("red", "u1"),
            ("green", "u1"),
            ("blue", "u1"),
            ("scalar_Intensity", "f4"),
            ("deviation", "f8"),
            ("label", "i4"),
        ],
    )
    xyz = rng.uniform(-100, 100, (n, 3)).astype(np.float32)
    for i, c in enumerate("xyz"):
        vertex[c] = xyz[:, i]
    vertex["red"], vertex["green"], vertex["blue"] = 10, 200, 255
    vertex["scalar_Intensity"] = rng.uniform(0, 1, n)
    vertex["deviation"] = rng.normal(0, 0.1, n)
    vertex["label"] = rng.integers(-5, 5, n)
    face = np.empty(1, dtype=[("vertex_indices", "i4", (3,))])
    face["vertex_indices"] = [[0, 1, 2]]
    path = tmp_path / f"scan_{binary}.ply"
    PlyData([PlyElement.describe(vertex, "vertex"), PlyElement.describe(face, "face")], text=not binary).write(path)

    back = read_point_cloud(path)
    assert_points_close(back.points_mm, xyz.astype(np.float64), atol_mm=0.0)  # float32 read exactly
    assert set(back.fields) == {"scalar_Intensity", "deviation", "label"}
    np.testing.assert_array_equal(back.fields["scalar_Intensity"], vertex["scalar_Intensity"].astype(np.float64))
    np.testing.assert_array_equal(back.fields["deviation"], vertex["deviation"])
    np.testing.assert_array_equal(back.fields["label"], vertex["label"].astype(np.float64))
    np.testing.assert_array_equal(back.colors, np.tile([10, 200, 255], (n, 1)))


def test_written_ply_is_float64_with_named_fields(tmp_path: Path, cloud: PointCloud) -> None:
    from plyfile import PlyData

    write_point_cloud(tmp_path / "c.ply", cloud)
    vertex = PlyData.read(tmp_path / "c.ply")["vertex"]
    types = {p.name: p.val_dtype for p in vertex.properties}
    assert types["x"].endswith("f8") and types["deviation"].endswith("f8")
    assert types["red"] == "u1"


def test_text_tables_with_headers(write_bytes: Writer) -> None:
    csv = write_bytes("named.csv", b"X,Y,Z,Intensity,R,G,B\n1.5,2,3,0.25,255,0,10\n-1,-2,-3.25,0.5,0,128,20\n")
    back = read_point_cloud(csv)
    np.testing.assert_array_equal(back.points_mm, [[1.5, 2, 3], [-1, -2, -3.25]])
    np.testing.assert_array_equal(back.fields["Intensity"], [0.25, 0.5])
    np.testing.assert_array_equal(back.colors, [[255, 0, 10], [0, 128, 20]])

    cloudcompare = write_bytes("cc.txt", b"//X Y Z Nx Ny Nz\n0 0 1 0 0 1\n1 0 1 0 1 0\n")
    back = read_point_cloud(cloudcompare)
    np.testing.assert_array_equal(back.normals, [[0, 0, 1], [0, 1, 0]])

    european = write_bytes("semi.csv", b"# exported\nx;y;z\n1,5;2,25;3\n4;5;6,125\n")
    np.testing.assert_array_equal(read_point_cloud(european).points_mm, [[1.5, 2.25, 3], [4, 5, 6.125]])

    plain = write_bytes("plain.xyz", b"# comment\n1 2 3 7\n4 5 6 8\n\n")
    back = read_point_cloud(plain)
    np.testing.assert_array_equal(back.points_mm, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(back.fields["column_4"], [7, 8])  # kept, meaning not guessed


def test_format_argument_overrides_extension(tmp_path: Path, cloud: PointCloud) -> None:
    write_point_cloud(tmp_path / "c.xyz", cloud)
    (tmp_path / "c.xyz").rename(tmp_path / "c.dat")
    back = read_point_cloud(tmp_path / "c.dat", format="xyz")
    assert_points_close(back.points_mm, cloud.points_mm, atol_mm=EXACT_MM)


def test_non_finite_rows_become_nan_rows(write_bytes: Writer) -> None:
    path = write_bytes("holes.xyz", b"1 2 3\nnan nan nan\n4 inf 6\n7 8 9\n")
    back = read_point_cloud(path)
    assert len(back) == 4
    np.testing.assert_array_equal(back.valid_mask, [True, False, False, True])
    assert np.isnan(back.points_mm[2]).all()


# --------------------------------------------------------------------------------------------- units


@pytest.mark.parametrize(("units", "scale"), [("mm", 1.0), ("m", 1000.0), ("in", 25.4), ("cm", 10.0)])
def test_declared_units_scale_exactly(tmp_path: Path, rng: np.random.Generator, units: str, scale: float) -> None:
    points = rng.uniform(0.1, 0.3, (20, 3)) if units == "m" else rng.uniform(1.0, 10.0, (20, 3))
    write_point_cloud(tmp_path / "c.ply", PointCloud(points))
    back = read_point_cloud(tmp_path / "c.ply", units=units)
    np.testing.assert_allclose(back.points_mm, points * scale, rtol=1e-15, atol=0)


def test_write_in_declared_units(tmp_path: Path, cloud: PointCloud) -> None:
    write_point_cloud(tmp_path / "c.csv", cloud, units="in")
    assert_points_close(read_point_cloud(tmp_path / "c.csv", units="in").points_mm, cloud.points_mm, atol_mm=EXACT_MM)
    raw = np.genfromtxt(tmp_path / "c.csv", delimiter=",", names=True)
    np.testing.assert_allclose(raw["x"], cloud.points_mm[:, 0] / 25.4, rtol=1e-15)


def test_metres_read_as_mm_warns_naming_units(tmp_path: Path, rng: np.random.Generator) -> None:
    part_in_metres = rng.uniform(0.0, 0.2, (100, 3))  # a 0.2 m part
    write_point_cloud(tmp_path / "m.ply", PointCloud(part_in_metres))
    with pytest.warns(UnitsWarning, match=r"--units m\b") as record:
        back = read_point_cloud(tmp_path / "m.ply", units="mm")
    assert "m.ply" in str(record[0].message)
    np.testing.assert_array_equal(back.points_mm, part_in_metres)  # warned, not changed


def test_unknown_units(tmp_path: Path, cloud: PointCloud) -> None:
    write_point_cloud(tmp_path / "c.ply", cloud)
    with pytest.raises(InputError, match="unknown length unit"):
        read_point_cloud(tmp_path / "c.ply", units="furlong")


# -------------------------------------------------------------------------------------------- errors


def _variants(ext: str, good: bytes, rng: np.random.Generator) -> dict[str, bytes]:
    """Corrupt, truncated and empty versions of a good file of format ``ext``."""
    if ext in ("xyz", "csv", "txt"):
        lines = good.decode().splitlines(keepends=True)
        middle = len(lines) // 2
        cut = lines[middle].index("," if ext == "csv" else " ") + 1  # inside a row: its columns are short
        truncated = "".join(lines[:middle]) + lines[middle][:cut]
        sep = "," if ext == "csv" else " "
        garbled = sep.join(["abc" if i == 1 else t for i, t in enumerate(lines[middle].split(sep))])
        corrupt = "".join(lines[:middle]) + garbled + "".join(lines[middle + 1 :])  # a word among numbers
        return {"corrupt": corrupt.encode(), "truncated": truncated.encode(), "empty": b""}
    if ext == "ply":
        corrupt = good.replace(b"element vertex 300", b"element vertex many", 1)
    elif ext == "pcd":
        corrupt = good.replace(b"\nPOINTS 300", b"\nPOINTS many", 1)
    else:  # e57: any changed byte breaks a page checksum
        position = len(good) // 3
        corrupt = good[:position] + bytes(rng.integers(0, 256, 64).astype(np.uint8)) + good[position + 64 :]
    assert corrupt != good
    return {"corrupt": corrupt, "truncated": good[: len(good) * 2 // 3], "empty": b""}


@pytest.mark.parametrize(
    ("ext", "binary"),
    [
        ("ply", True),
        ("ply", False),
        ("pcd", True),
        ("pcd", False),
        ("xyz", True),
        ("csv", True),
        ("txt", True),
        ("e57", True),
    ],
)
def test_bad_files_give_input_error_naming_the_file(
    tmp_path: Path,
    cloud: PointCloud,
    rng: np.random.Generator,
    write_bytes: Writer,
    png_bytes: bytes,
    ext: str,
    binary: bool,
) -> None:
    plain = PointCloud(cloud.points_mm, colors=cloud.colors, fields={"intensity": cloud.fields["intensity"]})
    write_point_cloud(tmp_path / f"good.{ext}", plain, binary=binary)
    good = (tmp_path / f"good.{ext}").read_bytes()
    cases = _variants(ext, good, rng)
    cases["wrong_format"] = png_bytes
    for kind, data in cases.items():
        path = write_bytes(f"{kind}_{binary}.{ext}", data)
        with pytest.raises(InputError) as info:
            read_point_cloud(path)
        assert path.name in str(info.value), (kind, str(info.value))


def test_messages_say_what_is_wrong(tmp_path: Path, cloud: PointCloud, write_bytes: Writer, png_bytes: bytes) -> None:
    write_point_cloud(tmp_path / "good.ply", cloud)
    good = (tmp_path / "good.ply").read_bytes()
    with pytest.raises(InputError, match="empty"):
        read_point_cloud(write_bytes("e.ply", b""))
    with pytest.raises(InputError, match="early end-of-file"):
        read_point_cloud(write_bytes("t.ply", good[:-40]))
    with pytest.raises(InputError, match="PNG image, not the PLY file"):
        read_point_cloud(write_bytes("img.ply", png_bytes))
    mesh_ply = (tmp_path / "good.ply").read_bytes()
    write_point_cloud(tmp_path / "good.pcd", cloud)
    with pytest.raises(InputError, match="PLY file, not the PCD file"):
        read_point_cloud(write_bytes("ply.pcd", mesh_ply))
    pcd = (tmp_path / "good.pcd").read_bytes()
    with pytest.raises(InputError, match="truncated"):
        read_point_cloud(write_bytes("t.pcd", pcd[: len(pcd) // 2]))
    e57_path = tmp_path / "good.e57"
    write_point_cloud(e57_path, PointCloud(cloud.points_mm))
    with pytest.raises(InputError, match="truncated"):
        read_point_cloud(write_bytes("t.e57", e57_path.read_bytes()[:5000]))
    with pytest.raises(InputError, match="not a text file"):
        read_point_cloud(write_bytes("bin.xyz", bytes(range(128, 256)) * 4))


def test_a_binary_ply_with_more_rows_than_its_header_declares_is_refused(write_bytes: Writer) -> None:
    header = (b"ply\nformat binary_little_endian 1.0\nelement vertex %d\nproperty float x\nproperty float y\n"
              b"property float z\nend_header\n")
    rows = np.arange(300, dtype="<f4").tobytes()  # 100 points
    assert len(read_point_cloud(write_bytes("ok.ply", header % 100 + rows))) == 100
    with pytest.raises(InputError, match="1080 bytes follow the 10 vertex rows"):
        read_point_cloud(write_bytes("short.ply", header % 10 + rows))
    # a newline after the data loses nothing; a comment naming end_header is no end of the header
    assert len(read_point_cloud(write_bytes("newline.ply", header % 100 + rows + b"\n"))) == 100
    commented = header.replace(b"element vertex", b"comment not the end_header yet\nelement vertex")
    assert len(read_point_cloud(write_bytes("comment.ply", commented % 100 + rows))) == 100


def test_header_only_and_vertexless_ply(write_bytes: Writer) -> None:
    header_only = (
        b"ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty double x\nproperty double y\n"
        b"property double z\nend_header\n"
    )
    with pytest.raises(InputError, match="0 vertices") as info:
        read_point_cloud(write_bytes("hdr.ply", header_only))
    assert "hdr.ply" in str(info.value)
    no_vertex = b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n3 0 1 2\n"
    with pytest.raises(InputError, match="no 'vertex' element"):
        read_point_cloud(write_bytes("faces.ply", no_vertex))
    with pytest.raises(InputError, match="0 points"):
        read_point_cloud(
            write_bytes(
                "zero.pcd",
                b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 8 8 8\nTYPE F F F\n"
                b"COUNT 1 1 1\nWIDTH 0\nHEIGHT 1\nPOINTS 0\nDATA ascii\n",
            )
        )
    with pytest.raises(InputError, match="no rows of numbers"):
        read_point_cloud(write_bytes("hdr.csv", b"x,y,z\n"))


def test_all_nan_cloud_is_no_valid_points(write_bytes: Writer) -> None:
    with pytest.raises(InputError, match="no valid points") as info:
        read_point_cloud(write_bytes("nan.xyz", b"nan nan nan\nnan nan nan\n"))
    assert "nan.xyz" in str(info.value)


def test_missing_file_and_unknown_extension(tmp_path: Path, write_bytes: Writer) -> None:
    with pytest.raises(InputError, match="no such file"):
        read_point_cloud(tmp_path / "absent.ply")
    with pytest.raises(InputError, match="not a supported point cloud format") as info:
        read_point_cloud(write_bytes("scan.las", b"LASF"))
    for ext in POINT_CLOUD_READ_FORMATS:
        assert f".{ext}" in str(info.value)
    with pytest.raises(InputError, match="is a folder"):
        read_point_cloud(tmp_path)


def test_write_rejects_unusable_clouds(tmp_path: Path, cloud: PointCloud) -> None:
    with pytest.raises(InvalidValueError, match="no finite points"):
        write_point_cloud(tmp_path / "c.ply", PointCloud(np.full((3, 3), np.nan)))
    with pytest.raises(InvalidValueError, match="PointCloud"):
        write_point_cloud(tmp_path / "c.ply", cloud.points_mm)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="not a supported"):
        write_point_cloud(tmp_path / "c.las", cloud)
    assert list(tmp_path.iterdir()) == []


def test_mesh_ply_reads_as_its_vertices(tmp_path: Path, mesh: Mesh) -> None:
    write_mesh(tmp_path / "m.ply", mesh)
    back = read_point_cloud(tmp_path / "m.ply")
    assert_points_close(back.points_mm, mesh.vertices_mm, atol_mm=0.0)
    assert back.fields == {}


def test_lone_reserved_name_becomes_a_field(write_bytes: Writer) -> None:
    """A 'red' property without green and blue is data, not a colour: kept as field 'red_2'."""
    ply = (
        b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
        b"property float red\nend_header\n0 0 0 0.5\n1 2 3 0.25\n"
    )
    back = read_point_cloud(write_bytes("red.ply", ply))
    assert back.colors is None
    np.testing.assert_array_equal(back.fields["red_2"], [0.5, 0.25])


@pytest.mark.parametrize("with_colors", [True, False])
def test_glb_points_read_back_by_trimesh(tmp_path: Path, with_colors: bool) -> None:
    import trimesh

    rng = np.random.default_rng(4)
    points = rng.uniform(-50.0, 50.0, (1001, 3))
    points[7] = np.nan  # NaN rows are not written
    colors = rng.integers(0, 256, (1001, 3)).astype(np.uint8) if with_colors else None
    path = tmp_path / "cloud.glb"
    write_point_cloud(path, PointCloud(points, colors=colors))
    assert path.stat().st_size % 4 == 0
    scene = trimesh.load(path)
    (geometry,) = scene.geometry.values()
    assert isinstance(geometry, trimesh.PointCloud)
    keep = np.isfinite(points).all(axis=1)
    np.testing.assert_allclose(geometry.vertices, points[keep].astype(np.float32), rtol=0, atol=0)
    if colors is not None:
        np.testing.assert_array_equal(geometry.colors[:, :3], colors[keep])
        assert (geometry.colors[:, 3] == 255).all()
