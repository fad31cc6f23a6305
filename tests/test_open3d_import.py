"""asbuilt._open3d_import: Open3D imported without its plotly viewer, which still works when used."""

from __future__ import annotations

import subprocess
import sys

SCRIPT = """
import sys
from asbuilt import _open3d_import
_open3d_import.install()
import numpy as np
import open3d as o3d
print("dash" in sys.modules or "plotly" in sys.modules)
cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.random.default_rng(0).random((10, 3))))
figure = o3d.visualization.get_plotly_fig([cloud])
print(type(figure).__name__, sys.modules["open3d.visualization.draw_plotly"].go.__name__)
"""


def test_open3d_imports_without_plotly_and_its_viewer_still_draws() -> None:
    result = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, check=True)
    assert result.stdout.split() == ["False", "Figure", "plotly.graph_objects"]
