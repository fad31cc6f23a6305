"""Calibration and scale: camera intrinsics, printed references (ArUco mats, circle stickers, boards).

Every reference yields a :class:`PlaneMapping` from image pixels to millimetres in the table (mat)
plane. Importing this package is cheap: OpenCV and matplotlib load inside the functions that use them.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

__all__ = [
    "BoardSpec",
    "CameraCalibration",
    "CircleReference",
    "MatLayout",
    "PlaneMapping",
    "board_mapping",
    "calibrate_camera",
    "circle_mapping",
    "detect_board",
    "detect_circle_reference",
    "detect_mat_markers",
    "marker_mapping",
    "mat_layout",
    "mat_pdf",
    "mat_svg",
]

_WHERE = {
    "BoardSpec": "board", "detect_board": "board", "board_mapping": "board",
    "CameraCalibration": "camera", "calibrate_camera": "camera",
    "CircleReference": "circle", "detect_circle_reference": "circle", "circle_mapping": "circle",
    "MatLayout": "mat", "mat_layout": "mat", "mat_pdf": "mat", "mat_svg": "mat",
    "detect_mat_markers": "markers", "marker_mapping": "markers",
    "PlaneMapping": "plane",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(import_module(f"asbuilt.calibrate.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'asbuilt.calibrate' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
