"""Binary PLY and STL are written by numpy in bulk: byte for byte the files plyfile and trimesh write."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from asbuilt.geometry import Mesh, PointCloud
from asbuilt.io import read_mesh, read_point_cloud, write_mesh, write_point_cloud


def _mesh(rng: np.random.Generator, colors: bool) -> Mesh:
    vertices = rng.normal(scale=50.0, size=(500, 3)) + [0.0, 0.0, 400.0]
    faces = rng.integers(0, 500, size=(900, 3))
    faces[0] = (3, 3, 4)  # a degenerate triangle: zero normal
    return Mesh(vertices, faces, rng.integers(0, 256, size=(500, 3)).astype(np.uint8) if colors else None)


def _plyfile_bytes(path: Path, mesh: Mesh) -> bytes:
    """The same mesh written by plyfile itself (the reference)."""
    from plyfile import PlyData, PlyElement

    columns = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if mesh.vertex_colors is not None:
        columns += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vertex = np.empty(len(mesh.vertices_mm), dtype=columns)
    for i, name in enumerate("xyz"):
        vertex[name] = mesh.vertices_mm[:, i]
    if mesh.vertex_colors is not None:
        for i, name in enumerate(("red", "green", "blue")):
            vertex[name] = mesh.vertex_colors[:, i]
    face = np.empty(len(mesh.faces), dtype=[("vertex_indices", "i4", (3,))])
    face["vertex_indices"] = mesh.faces
    elements = [PlyElement.describe(vertex, "vertex"),
                PlyElement.describe(face, "face", len_types={"vertex_indices": "u1"})]
    PlyData(elements, text=False, byte_order="<", comments=["asbuilt: coordinates in mm"]).write(str(path))
    return path.read_bytes()


@pytest.mark.parametrize(("colors", "chunk"), [(True, 1 << 19), (True, 128), (False, 128)])
def test_ply_mesh_is_byte_identical_to_plyfile(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, colors: bool,
                                               chunk: int) -> None:
    import asbuilt.io._ply as ply

    mesh = _mesh(np.random.default_rng(1), colors)
    monkeypatch.setattr(ply, "CHUNK_ROWS", chunk)
    write_mesh(tmp_path / "bulk.ply", mesh)
    assert (tmp_path / "bulk.ply").read_bytes() == _plyfile_bytes(tmp_path / "ref.ply", mesh)
    back = read_mesh(tmp_path / "bulk.ply")
    np.testing.assert_array_equal(back.vertices_mm, mesh.vertices_mm)
    np.testing.assert_array_equal(back.faces, mesh.faces)


def test_ply_cloud_with_fields_round_trips_in_chunks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import asbuilt.io._ply as ply

    rng = np.random.default_rng(3)
    points = rng.normal(size=(1000, 3))
    points[5] = np.nan
    cloud = PointCloud(points, normals=rng.normal(size=(1000, 3)),
                       colors=rng.integers(0, 256, (1000, 3)).astype(np.uint8),
                       fields={"deviation": rng.normal(size=1000)})
    monkeypatch.setattr(ply, "CHUNK_ROWS", 300)
    write_point_cloud(tmp_path / "c.ply", cloud)
    back = read_point_cloud(tmp_path / "c.ply")
    np.testing.assert_array_equal(back.points_mm, cloud.points_mm)
    np.testing.assert_array_equal(back.colors, cloud.colors)
    np.testing.assert_array_equal(back.fields["deviation"], cloud.fields["deviation"])


def test_stl_is_byte_identical_to_trimesh(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import asbuilt.io.meshes as meshes

    mesh = _mesh(np.random.default_rng(2), True)
    monkeypatch.setattr(meshes, "CHUNK_ROWS", 256)  # several chunks, the last one short
    write_mesh(tmp_path / "bulk.stl", mesh)
    reference = mesh.to_trimesh().export(file_type="stl")
    assert (tmp_path / "bulk.stl").read_bytes() == reference
    assert len(read_mesh(tmp_path / "bulk.stl").faces) == len(mesh.faces)


def test_mesh_without_faces_is_written_to_ply_only(tmp_path: Path) -> None:
    from asbuilt.errors import InvalidValueError

    mesh = Mesh(np.random.default_rng(4).normal(size=(10, 3)), np.zeros((0, 3), np.int64))
    write_mesh(tmp_path / "v.ply", mesh)
    assert len(read_point_cloud(tmp_path / "v.ply")) == 10
    with pytest.raises(InvalidValueError, match="no triangles"):
        write_mesh(tmp_path / "v.stl", mesh)
