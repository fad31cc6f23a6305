"""The public API of asbuilt.synth is what __all__ says, and importing it loads no heavy engine."""

from __future__ import annotations

import subprocess
import sys

import asbuilt.synth as synth


def test_all_names_exist() -> None:
    for name in synth.__all__:
        assert hasattr(synth, name), name
    assert len(set(synth.__all__)) == len(synth.__all__)


def test_import_is_light() -> None:
    code = ("import sys, asbuilt.synth; print(','.join(m for m in ('open3d', 'trimesh', 'cv2', 'scipy', 'shapely',"
            " 'manifold3d') if m in sys.modules))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert loaded == ""
