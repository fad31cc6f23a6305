"""Atomic writes: the target appears complete or not at all; a failure leaves no temporary file."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from asbuilt.errors import InputError
from asbuilt.geometry import PointCloud
from asbuilt.io import atomic_path, atomic_write, atomic_write_bytes, atomic_write_text, write_point_cloud


class BoomError(RuntimeError):
    pass


def test_write_bytes_and_text(tmp_path: Path) -> None:
    atomic_write_bytes(tmp_path / "a.bin", b"\x00\x01")
    atomic_write_text(tmp_path / "a.txt", "line\n")
    assert (tmp_path / "a.bin").read_bytes() == b"\x00\x01"
    assert (tmp_path / "a.txt").read_bytes() == b"line\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bin", "a.txt"]


def test_replaces_existing_file(tmp_path: Path) -> None:
    target = tmp_path / "out.json"
    target.write_text("old")
    with atomic_write(target, "w") as fh:
        fh.write("new")
    assert target.read_text() == "new"
    assert list(tmp_path.iterdir()) == [target]


def test_failure_leaves_no_file_and_no_temp(tmp_path: Path) -> None:
    target = tmp_path / "out.bin"
    with pytest.raises(BoomError), atomic_write(target) as fh:
        fh.write(b"half")
        raise BoomError
    assert list(tmp_path.iterdir()) == []


def test_failure_leaves_existing_target_untouched(tmp_path: Path) -> None:
    target = tmp_path / "out.bin"
    target.write_bytes(b"original")
    with pytest.raises(BoomError), atomic_path(target) as tmp:
        tmp.write_bytes(b"partial")
        raise BoomError
    assert target.read_bytes() == b"original"
    assert list(tmp_path.iterdir()) == [target]


def test_temp_path_is_beside_target_with_its_suffix(tmp_path: Path) -> None:
    target = tmp_path / "scan.pcd"
    with atomic_path(target) as tmp:
        assert tmp.parent == tmp_path
        assert tmp.suffix == ".pcd"
        assert tmp != target
        tmp.write_bytes(b"x")
        assert not target.exists()
    assert target.read_bytes() == b"x"


def test_new_file_gets_ordinary_permissions(tmp_path: Path) -> None:
    atomic_write_bytes(tmp_path / "atomic.bin", b"x")
    (tmp_path / "plain.bin").write_bytes(b"x")
    assert (tmp_path / "atomic.bin").stat().st_mode == (tmp_path / "plain.bin").stat().st_mode


def test_rejects_non_write_modes(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="mode"), atomic_write(tmp_path / "x", "rb"):
        pass


def test_failing_engine_write_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A writer that dies after writing part of the file: no target, no temporary file."""
    import asbuilt.io.pointclouds as pointclouds

    def half_then_fail(path: Path, *args: object, **kwargs: object) -> None:
        Path(path).write_bytes(b"ply\nformat binary_little_endian 1.0\n")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pointclouds, "write_ply", half_then_fail)
    target = tmp_path / "cloud.ply"
    with pytest.raises(InputError, match="No space left"):
        write_point_cloud(target, PointCloud(np.zeros((3, 3))))
    assert list(tmp_path.iterdir()) == []


def test_output_folder_must_exist(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        write_point_cloud(tmp_path / "missing" / "c.ply", PointCloud(np.zeros((3, 3))))
    assert not os.listdir(tmp_path)


def test_a_folder_or_a_missing_folder_as_the_target_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="is a folder"):
        atomic_write_text(tmp_path, "x")
    with pytest.raises(InputError, match="does not exist"):
        atomic_write_text(tmp_path / "missing" / "c.json", "x")
    assert list(tmp_path.iterdir()) == []
