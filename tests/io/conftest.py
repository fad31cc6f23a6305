"""Inputs for the I/O tests, all made on the fly: a cloud and a mesh with known values, bad files."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from asbuilt.geometry import Mesh, PointCloud


@pytest.fixture
def cloud(rng: np.random.Generator) -> PointCloud:
    """300 points in a 200 mm cube (|coordinate| < 100 mm, so float32 steps are < 7.7e-6 mm), with
    normals, colours, two fields and one NaN row (index 7)."""
    n = 300
    points = rng.uniform(-100.0, 100.0, (n, 3))
    points[7] = np.nan
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    colors = rng.integers(0, 256, (n, 3)).astype(np.uint8)
    fields = {"deviation": rng.normal(0.0, 0.05, n), "intensity": rng.uniform(0.0, 1.0, n)}
    return PointCloud(points, normals, colors, fields)


@pytest.fixture
def mesh() -> Mesh:
    """An icosphere of radius 40 mm centred at (100, 100, 100) mm: coordinates in [60, 140] mm, where
    float32 steps are 7.6e-6 mm, below the 1e-5 mm tolerance of float32 formats."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=2, radius=40.0)
    return Mesh(np.asarray(sphere.vertices) + 100.0, np.asarray(sphere.faces))


@pytest.fixture
def png_bytes() -> bytes:
    """A small real PNG image, for 'wrong format' files."""
    import cv2

    ok, data = cv2.imencode(".png", np.full((8, 8, 3), 127, np.uint8))
    assert ok
    return data.tobytes()


@pytest.fixture
def write_bytes(tmp_path: Path) -> Callable[[str, bytes], Path]:
    """Write ``data`` to ``tmp_path / name`` and return the path."""

    def _write(name: str, data: bytes) -> Path:
        path = tmp_path / name
        path.write_bytes(data)
        return path

    return _write
