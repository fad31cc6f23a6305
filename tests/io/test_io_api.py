"""The public I/O API: what ``__all__`` says, and importing it loads no engine."""

from __future__ import annotations

import subprocess
import sys

import asbuilt.io


def test_all_names_exist() -> None:
    for name in asbuilt.io.__all__:
        assert hasattr(asbuilt.io, name), name
    for name in (
        "read_image",
        "write_image",
        "read_point_cloud",
        "write_point_cloud",
        "read_mesh",
        "write_mesh",
        "read_cad",
        "write_step",
        "tessellate",
        "atomic_write",
    ):
        assert name in asbuilt.io.__all__


def test_import_loads_no_engine() -> None:
    engines = ("open3d", "OCP", "build123d", "trimesh", "cv2", "PIL", "pye57", "plyfile", "scipy.spatial")
    code = f"import sys, asbuilt.io, asbuilt.cad;print(','.join(m for m in {engines!r} if m in sys.modules))"
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert loaded == ""
