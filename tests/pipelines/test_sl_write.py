"""The run folder's mesh files, written in bulk by ``asbuilt.pipelines.sl``, are the files ``asbuilt.io`` writes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from asbuilt.geometry import Mesh
from asbuilt.io import read_mesh, write_mesh
from asbuilt.pipelines.sl import _write_mesh_ply, _write_mesh_stl


def _mesh(rng: np.random.Generator, colors: bool) -> Mesh:
    vertices = rng.normal(scale=50.0, size=(500, 3)) + [0.0, 0.0, 400.0]
    faces = rng.integers(0, 500, size=(900, 3))
    faces[0] = (3, 3, 4)  # a degenerate triangle: zero normal
    return Mesh(vertices, faces, rng.integers(0, 256, size=(500, 3)).astype(np.uint8) if colors else None)


@pytest.mark.parametrize(("colors", "chunk"), [(True, 1 << 19), (True, 128), (False, 128)])
def test_ply_is_byte_identical_to_io(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, colors: bool,
                                     chunk: int) -> None:
    import asbuilt.pipelines.sl as sl

    mesh = _mesh(np.random.default_rng(1), colors)
    write_mesh(tmp_path / "io.ply", mesh)
    monkeypatch.setattr(sl, "_CHUNK", chunk)
    _write_mesh_ply(tmp_path / "bulk.ply", mesh)
    assert (tmp_path / "bulk.ply").read_bytes() == (tmp_path / "io.ply").read_bytes()
    back = read_mesh(tmp_path / "bulk.ply")
    np.testing.assert_array_equal(back.vertices_mm, mesh.vertices_mm)
    np.testing.assert_array_equal(back.faces, mesh.faces)


def test_stl_is_byte_identical_to_io(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import asbuilt.pipelines.sl as sl

    mesh = _mesh(np.random.default_rng(2), True)
    write_mesh(tmp_path / "io.stl", mesh)
    monkeypatch.setattr(sl, "_CHUNK", 256)  # several chunks, the last one short
    _write_mesh_stl(tmp_path / "bulk.stl", mesh)
    assert (tmp_path / "bulk.stl").read_bytes() == (tmp_path / "io.stl").read_bytes()
    assert len(read_mesh(tmp_path / "bulk.stl").faces) == len(mesh.faces)
