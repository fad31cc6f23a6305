"""Calibration boards (checkerboard, ChArUco): spec strings, detection, and the board as a plane reference.

Spec strings (``--board``): ``checker:COLSxROWS:SQUARE_MM`` (squares, not inner corners; e.g.
``checker:10x7:25``) and ``charuco:COLSxROWS:SQUARE_MM:MARKER_MM[:DICT]`` (e.g.
``charuco:5x7:40:20:DICT_6X6_250``). Detection is OpenCV's: ``findChessboardCornersSB`` (sub-pixel
by design; ``findChessboardCorners`` + ``cornerSubPix`` as the fallback) and ``CharucoDetector``.
As a reference, the board frame is turned into the mat convention: x along the board's first row,
y up the print (OpenCV's board y points down the print), z towards the camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from asbuilt.calibrate.plane import Reference
from asbuilt.errors import DetectionError, InputError
from asbuilt.geometry.camera import CameraIntrinsics

__all__ = ["BoardSpec", "board_mapping", "detect_board"]


@dataclass(frozen=True, slots=True)
class BoardSpec:
    """A printed calibration board (camera calibration, plane reference, projector-camera calibration).

    Attributes
    ----------
    kind : {"checker", "charuco"}
    squares : (int, int)
        Squares along the board's columns and rows (a 10 x 7 checkerboard has 9 x 6 inner corners).
    square_mm : float
    marker_mm : float or None
        ChArUco marker side.
    dictionary : str
        ChArUco ``cv2.aruco`` dictionary name.
    """

    kind: str
    squares: tuple[int, int]
    square_mm: float
    marker_mm: float | None = None
    dictionary: str = "DICT_4X4_50"

    @classmethod
    def parse(cls, text: str) -> BoardSpec:
        """``checker:10x7:25`` or ``charuco:5x7:40:20[:DICT_6X6_250]``: COLSxROWS counts squares for both."""
        parts = str(text).strip().split(":")
        try:
            kind = parts[0].lower()
            cols, rows = (int(v) for v in parts[1].lower().split("x"))
            square = float(parts[2])
            if kind == "checker" and len(parts) == 3:
                spec = cls("checker", (cols, rows), square)
            elif kind == "charuco" and len(parts) in (4, 5):
                spec = cls("charuco", (cols, rows), square, float(parts[3]),
                           parts[4] if len(parts) == 5 else "DICT_4X4_50")
            else:
                raise ValueError(text)
        except (ValueError, IndexError):
            raise InputError(f"--board {text!r}: expected checker:COLSxROWS:SQUARE_MM or "
                             "charuco:COLSxROWS:SQUARE_MM:MARKER_MM[:DICT]",
                             hint="COLSxROWS counts squares, e.g. checker:10x7:25") from None
        if cols < 3 or rows < 3 or not (math.isfinite(square) and square > 0):
            raise InputError(f"--board {text!r}: need at least 3x3 squares of a positive size")
        if spec.marker_mm is not None and not 0 < spec.marker_mm < square:
            raise InputError(f"--board {text!r}: the marker must be smaller than the square")
        if spec.kind == "charuco":
            from asbuilt.errors import InvalidValueError
            from asbuilt.synth.markers import aruco_dictionary

            try:
                aruco_dictionary(spec.dictionary)
            except InvalidValueError as exc:
                raise InputError(f"--board {text!r}: {exc.message}") from None
        return spec

    def to_str(self) -> str:
        """The spec string, as :meth:`parse` reads it."""
        base = f"{self.kind}:{self.squares[0]}x{self.squares[1]}:{self.square_mm:g}"
        return base + (f":{self.marker_mm:g}:{self.dictionary}" if self.kind == "charuco" else "")

    @property
    def inner_corners(self) -> tuple[int, int]:
        """OpenCV's chessboard pattern size: inner corners (columns, rows)."""
        return self.squares[0] - 1, self.squares[1] - 1

    def opencv_board(self) -> Any:
        """The ``cv2.aruco.CharucoBoard`` (ChArUco boards)."""
        import cv2

        from asbuilt.synth.markers import aruco_dictionary

        return cv2.aruco.CharucoBoard(self.squares, self.square_mm, float(self.marker_mm or 0.0),
                                      aruco_dictionary(self.dictionary))

    def object_points(self) -> np.ndarray:
        """(N, 3) float64 board-frame corners (mm) in OpenCV's order (checker: row by row, x fastest; ChArUco:
        by corner id)."""
        if self.kind == "checker":
            cols, rows = self.inner_corners
            jj, ii = np.mgrid[0:rows, 0:cols]
            return np.column_stack([ii.ravel(), jj.ravel(), np.zeros(ii.size)]) * np.array(
                [self.square_mm, self.square_mm, 1.0])
        return np.asarray(self.opencv_board().getChessboardCorners(), dtype=np.float64).reshape(-1, 3)

    @property
    def height_mm(self) -> float:
        """The board's printed height (mm)."""
        return self.squares[1] * self.square_mm


def detect_board(image: np.ndarray, spec: BoardSpec) -> tuple[np.ndarray, np.ndarray]:
    """``(image points (N, 2) px, board points (N, 3) mm in OpenCV's board frame)``.

    Raises
    ------
    DetectionError
        The board is not in view (or too few ChArUco corners).
    """
    import cv2

    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    if spec.kind == "checker":
        pattern = (spec.squares[0] - 1, spec.squares[1] - 1)
        ok, corners = cv2.findChessboardCornersSB(gray, pattern, flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
        if not ok:
            ok, corners = cv2.findChessboardCorners(gray, pattern)
            if ok:
                corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1),
                                           (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3))
        if not ok:
            raise DetectionError(f"no {pattern[0]} x {pattern[1]}-corner checkerboard was found in the photo",
                                 hint="check --board (it counts squares) and that the whole board is in view")
        jj, ii = np.mgrid[0:pattern[1], 0:pattern[0]]
        obj = np.column_stack([(ii.ravel() + 1) * spec.square_mm, (jj.ravel() + 1) * spec.square_mm,
                               np.zeros(ii.size)])
        return np.asarray(corners, dtype=np.float64).reshape(-1, 2), obj
    board = spec.opencv_board()
    detector = cv2.aruco.CharucoDetector(board)
    ch_corners, ch_ids, _, _ = detector.detectBoard(gray)
    if ch_ids is None or len(ch_ids) < 6:
        raise DetectionError(f"no ChArUco board ({spec.to_str()}) was found in the photo (need >= 6 corners)",
                             hint="check --board (squares, sizes, dictionary) and that the board is in view")
    obj = np.asarray(board.getChessboardCorners(), dtype=np.float64)[np.asarray(ch_ids, dtype=np.int64).ravel()]
    return np.asarray(ch_corners, dtype=np.float64).reshape(-1, 2), obj


def board_mapping(image: np.ndarray, spec: BoardSpec, *, intrinsics: CameraIntrinsics | None = None
                  ) -> tuple[Reference, list[str]]:
    """The board lying on the table as the plane reference (mat frame: y up the print)."""
    import cv2

    from asbuilt.calibrate.markers import homography_mapping

    px, obj = detect_board(image, spec)
    mat = np.column_stack([obj[:, 0], spec.height_mm - obj[:, 1]])
    h, w = image.shape[:2]
    mapping, notes = homography_mapping(px, mat, image_size=(w, h), intrinsics=intrinsics, method="board",
                                        details={"board": spec.to_str(), "corners_found": len(px)},
                                        centre_px=np.array([(w - 1) / 2.0, (h - 1) / 2.0]))
    hull = cv2.convexHull(px.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    centre = hull.mean(axis=0)
    grown = centre + (hull - centre) * 1.08 + np.sign(hull - centre) * spec.square_mm / mapping.mm_per_px
    return Reference(mapping, (grown,), None), notes


def square_sizes_mm(reference: Reference, image: np.ndarray, spec: BoardSpec) -> np.ndarray:
    """The board's squares measured back through the mapping (mm): a check of scale on real photos."""
    px, obj = detect_board(image, spec)
    mm = reference.mapping.to_plane(px, 0.0)
    cols = spec.squares[0] - 1 if spec.kind == "checker" else None
    out = []
    key = {(round(o[0] / spec.square_mm), round(o[1] / spec.square_mm)): k for k, o in enumerate(obj)}
    for (i, j), k in key.items():
        if (i + 1, j) in key:
            out.append(np.linalg.norm(mm[key[(i + 1, j)]] - mm[k]))
        if (i, j + 1) in key:
            out.append(np.linalg.norm(mm[key[(i, j + 1)]] - mm[k]))
    del cols
    return np.asarray(out)
