"""``asbuilt calibrate camera``: checkerboard photos made with a known camera give back its K."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from asbuilt.calibrate.board import BoardSpec
from asbuilt.calibrate.camera import calibrate_camera
from asbuilt.cli.app import run
from asbuilt.errors import CalibrationError

K_TRUE = np.array([[1000.0, 0.0, 640.0], [0.0, 1000.0, 480.0], [0.0, 0.0, 1.0]])
SIZE = (1280, 960)
SPEC = "checker:10x7:25"
TEXTURE_PX_PER_MM = 4.0
MARGIN_MM = 25.0


def _board_photo(tilt_x_deg: float, tilt_y_deg: float, shift_mm: tuple[float, float]) -> np.ndarray:
    """A pinhole photo (no distortion) of a 10x7-square, 25 mm checkerboard 600 mm away, tilted and shifted."""
    cols, rows, square = 10, 7, 25.0
    width_mm, height_mm = cols * square + 2 * MARGIN_MM, rows * square + 2 * MARGIN_MM
    texture = np.full((round(height_mm * TEXTURE_PX_PER_MM), round(width_mm * TEXTURE_PX_PER_MM)), 255, np.uint8)
    cell = round(square * TEXTURE_PX_PER_MM)
    margin = round(MARGIN_MM * TEXTURE_PX_PER_MM)
    for r in range(rows):
        for c in range(cols):
            if (r + c) % 2 == 0:
                texture[margin + r * cell:margin + (r + 1) * cell, margin + c * cell:margin + (c + 1) * cell] = 0
    rotation, _ = cv2.Rodrigues(np.radians([tilt_x_deg, tilt_y_deg, 3.0]))
    centre = np.array([width_mm / 2, height_mm / 2, 0.0])
    t = np.array([shift_mm[0], shift_mm[1], 600.0]) - rotation @ centre
    board_mm_from_texture = np.diag([1 / TEXTURE_PX_PER_MM, 1 / TEXTURE_PX_PER_MM, 1.0])
    homography = K_TRUE @ np.column_stack([rotation[:, 0], rotation[:, 1], t]) @ board_mm_from_texture
    return cv2.warpPerspective(texture, homography, SIZE, flags=cv2.INTER_AREA, borderValue=128)


@pytest.fixture(scope="module")
def board_photos() -> list[np.ndarray]:
    poses = [(0, 0, (0, 0)), (25, 0, (-40, 10)), (-25, 5, (40, -10)), (0, 25, (10, 40)), (5, -25, (-10, -40)),
             (18, 18, (30, 30))]
    return [_board_photo(tx, ty, shift) for tx, ty, shift in poses]


def test_the_known_camera_comes_back(board_photos: list[np.ndarray]) -> None:
    result = calibrate_camera(board_photos, BoardSpec.parse(SPEC), model="k1")
    K = result.intrinsics.K
    assert abs(K[0, 0] - 1000.0) < 10.0 and abs(K[1, 1] - 1000.0) < 10.0
    assert abs(K[0, 2] - 640.0) < 10.0 and abs(K[1, 2] - 480.0) < 10.0
    assert result.rms_px < 0.3 and result.warnings == []
    assert len(result.per_view) == len(board_photos)


def test_one_photo_given_three_times_is_no_calibration(board_photos: list[np.ndarray]) -> None:
    with pytest.raises(CalibrationError, match="only 1 different place"):
        calibrate_camera([board_photos[1]] * 3, BoardSpec.parse(SPEC))


def test_the_command_writes_what_measure_reads(board_photos: list[np.ndarray], tmp_path: Path) -> None:
    from asbuilt.pipelines.measure import read_calibration

    paths = []
    for i, photo in enumerate(board_photos):
        paths.append(tmp_path / f"board{i}.png")
        cv2.imwrite(str(paths[-1]), photo)
    out = tmp_path / "camera.json"
    assert run(["-q", "calibrate", "camera", *map(str, paths), "--board", SPEC, "--model", "k1",
                "--out", str(out)]) == 0
    written = json.loads(out.read_text())
    assert written["schema"] == "asbuilt.camera/1" and written["warnings"] == []
    np.testing.assert_allclose(read_calibration(out).K, written["camera"]["K"])
