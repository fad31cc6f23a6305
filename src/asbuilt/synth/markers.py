"""Reference markers printed on paper: circle stickers, ArUco markers, ChArUco boards, checkerboards.

Every marker is flat: it lies in the plane z = 0 of its own frame (origin at its centre, x along its
width, y towards the top edge of the print, z out of the paper towards the viewer), placed by
``parent_from_marker`` on the table (``parent_id`` 0, the world frame) or on a face of an object.
:func:`table_pose` gives the pose of a marker lying on the table.

Textures are sampled per ray hit at the exact mm position: bitmaps (ArUco bits, board squares) as the
nearest texel, circles analytically, so supersampled edges land exactly where they should. Each
marker records its truth in the world frame: ArUco corners in OpenCV's order (top-left, top-right,
bottom-right, bottom-left of the printed marker), boards with ``world_from_board`` in OpenCV's board
frame (origin at the board's top-left corner, x right, y down the print, z into the paper) and their
corners in OpenCV's order.

The printable mat layout (:func:`aruco_mat_layout`) is the JSON that photo gauging reads::

    {"dictionary": "DICT_4X4_50", "size_mm": [297.0, 210.0],
     "markers": [{"id": 0, "corners_mm": [[x, y], [x, y], [x, y], [x, y]]}, ...]}

in the mat frame: origin at the sheet's bottom-left corner, x along its bottom edge, y up the sheet
(so y points from each marker's bottom edge to its top edge), corners in OpenCV's order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InvalidValueError
from asbuilt.frames import Rigid3
from asbuilt.geometry._arrays import frozen_array

__all__ = [
    "PAPER_SIZES_MM",
    "ArucoMarker",
    "CharucoBoard",
    "Checkerboard",
    "CircleSticker",
    "Marker",
    "PaperSheet",
    "aruco_dictionary",
    "aruco_mat_layout",
    "markers_from_layout",
    "table_pose",
    "world_from_mat_centered",
]

PAPER_SIZES_MM: dict[str, tuple[float, float]] = {
    "A5": (148.0, 210.0), "A4": (210.0, 297.0), "A3": (297.0, 420.0), "letter": (215.9, 279.4),
}
INK_RGB = (0.04, 0.04, 0.04)
PAPER_RGB = (0.88, 0.88, 0.86)


def table_pose(x_mm: float, y_mm: float, angle_rad: float = 0.0) -> Rigid3:
    """``parent_from_marker`` of a marker lying on the table: centre at (x, y, 0), turned by ``angle_rad`` about +z."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return Rigid3(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.array([x_mm, y_mm, 0.0]))


@cache
def _dictionary_bits(name: str) -> tuple[int, int]:
    """(markerSize, number of markers) of a predefined dictionary."""
    d = aruco_dictionary(name)
    return int(d.markerSize), int(d.bytesList.shape[0])


def aruco_dictionary(name: str) -> Any:
    """``cv2.aruco.Dictionary`` for a predefined name such as ``"DICT_4X4_50"``."""
    import cv2

    code = getattr(cv2.aruco, str(name), None)
    if not isinstance(code, int) or not str(name).startswith("DICT_"):
        raise InvalidValueError(f"unknown ArUco dictionary {name!r}", hint="use a cv2.aruco name such as DICT_4X4_50")
    return cv2.aruco.getPredefinedDictionary(code)


@cache
def _marker_bitmap(dictionary: str, marker_id: int, border_bits: int) -> np.ndarray:
    import cv2

    bits, count = _dictionary_bits(dictionary)
    if not 0 <= marker_id < count:
        raise InvalidValueError(f"ArUco id {marker_id} is not in {dictionary} (ids 0..{count - 1})")
    image = cv2.aruco.generateImageMarker(aruco_dictionary(dictionary), int(marker_id), bits + 2 * border_bits,
                                          borderBits=border_bits)
    out = np.asarray(image) > 127
    out.setflags(write=False)
    return out


def _rgb(value: npt.ArrayLike, name: str, owner: str) -> np.ndarray:
    rgb = frozen_array(value, name, (3,), owner=owner)
    if rgb.min() < 0 or rgb.max() > 1:
        raise InvalidValueError(f"{owner}.{name}: albedo must lie in [0, 1], got {rgb.tolist()}")
    return rgb


def _world(world_from_parent: Rigid3, parent_from_marker: Rigid3, local_xy: npt.ArrayLike) -> list[list[float]]:
    xy = np.asarray(local_xy, dtype=np.float64).reshape(-1, 2)
    local = np.column_stack([xy, np.zeros(len(xy))])
    return (world_from_parent @ parent_from_marker).apply(local).tolist()


def _colors(white: np.ndarray, ink: np.ndarray, paper: np.ndarray) -> np.ndarray:
    return np.where(white[:, None], paper[None, :], ink[None, :])


@dataclass(frozen=True, slots=True)
class CircleSticker:
    """A round sticker (the red reference circle of photo gauging) of ``diameter_mm``."""

    diameter_mm: float
    parent_from_marker: Rigid3 = field(default_factory=Rigid3.identity)
    rgb: np.ndarray = field(default_factory=lambda: np.array([0.75, 0.05, 0.04]))
    parent_id: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.diameter_mm) and self.diameter_mm > 0):
            raise InvalidValueError(f"CircleSticker.diameter_mm: must be > 0, got {self.diameter_mm}")
        object.__setattr__(self, "rgb", _rgb(self.rgb, "rgb", "CircleSticker"))

    @property
    def half_extent_mm(self) -> tuple[float, float]:
        r = self.diameter_mm / 2.0
        return (r, r)

    def sample(self, local_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(inside (N,) bool, rgb (N, 3))`` at local points (N, 2) mm."""
        r = self.diameter_mm / 2.0
        inside = local_xy[:, 0] ** 2 + local_xy[:, 1] ** 2 < r * r
        return inside, np.broadcast_to(self.rgb, (len(local_xy), 3))

    def truth(self, world_from_parent: Rigid3) -> dict[str, Any]:
        pose = world_from_parent @ self.parent_from_marker
        return {"kind": "circle_sticker", "parent_id": self.parent_id, "diameter_mm": self.diameter_mm,
                "center_world_mm": pose.translation_mm.tolist(), "normal_world": pose.rotation[:, 2].tolist(),
                "rgb": self.rgb.tolist()}


@dataclass(frozen=True, slots=True)
class PaperSheet:
    """A plain sheet of ``size_mm`` = (width, height) (the mat's paper)."""

    size_mm: tuple[float, float]
    parent_from_marker: Rigid3 = field(default_factory=Rigid3.identity)
    rgb: np.ndarray = field(default_factory=lambda: np.array(PAPER_RGB))
    parent_id: int = 0

    def __post_init__(self) -> None:
        w, h = (float(v) for v in self.size_mm)
        if not (w > 0 and h > 0):
            raise InvalidValueError(f"PaperSheet.size_mm: must be > 0, got {self.size_mm}")
        object.__setattr__(self, "size_mm", (w, h))
        object.__setattr__(self, "rgb", _rgb(self.rgb, "rgb", "PaperSheet"))

    @property
    def half_extent_mm(self) -> tuple[float, float]:
        return (self.size_mm[0] / 2.0, self.size_mm[1] / 2.0)

    def sample(self, local_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        hx, hy = self.half_extent_mm
        inside = (np.abs(local_xy[:, 0]) < hx) & (np.abs(local_xy[:, 1]) < hy)
        return inside, np.broadcast_to(self.rgb, (len(local_xy), 3))

    def truth(self, world_from_parent: Rigid3) -> dict[str, Any]:
        hx, hy = self.half_extent_mm
        return {"kind": "sheet", "parent_id": self.parent_id, "size_mm": list(self.size_mm),
                "corners_world_mm": _world(world_from_parent, self.parent_from_marker,
                                           [[-hx, hy], [hx, hy], [hx, -hy], [-hx, -hy]])}


@dataclass(frozen=True, slots=True)
class ArucoMarker:
    """One printed ArUco marker.

    Attributes
    ----------
    marker_id : int
    size_mm : float
        Side of the marker including its black border (the distance between its corners).
    parent_from_marker : Rigid3
        Pose of the marker's centre (see the module notes).
    dictionary : str
        A ``cv2.aruco`` predefined dictionary name.
    border_bits : int
        Width of the black border in bits (OpenCV's default is 1).
    quiet_zone_bits : int
        White paper printed around the marker, in bits (0 when it lies on a white sheet).
    """

    marker_id: int
    size_mm: float
    parent_from_marker: Rigid3 = field(default_factory=Rigid3.identity)
    dictionary: str = "DICT_4X4_50"
    border_bits: int = 1
    quiet_zone_bits: int = 1
    ink_rgb: np.ndarray = field(default_factory=lambda: np.array(INK_RGB))
    paper_rgb: np.ndarray = field(default_factory=lambda: np.array(PAPER_RGB))
    parent_id: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.size_mm) and self.size_mm > 0):
            raise InvalidValueError(f"ArucoMarker.size_mm: must be > 0, got {self.size_mm}")
        if self.border_bits < 1 or self.quiet_zone_bits < 0:
            raise InvalidValueError("ArucoMarker: border_bits must be >= 1 and quiet_zone_bits >= 0")
        _marker_bitmap(self.dictionary, int(self.marker_id), int(self.border_bits))  # validates id and dictionary
        object.__setattr__(self, "ink_rgb", _rgb(self.ink_rgb, "ink_rgb", "ArucoMarker"))
        object.__setattr__(self, "paper_rgb", _rgb(self.paper_rgb, "paper_rgb", "ArucoMarker"))

    @property
    def bits_across(self) -> int:
        """Bits across the marker, border included."""
        return _dictionary_bits(self.dictionary)[0] + 2 * self.border_bits

    @property
    def half_extent_mm(self) -> tuple[float, float]:
        h = self.size_mm / 2.0 * (self.bits_across + 2 * self.quiet_zone_bits) / self.bits_across
        return (h, h)

    def sample(self, local_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self.bits_across
        bit_mm = self.size_mm / n
        half = self.size_mm / 2.0
        col = np.floor((local_xy[:, 0] + half) / bit_mm).astype(np.int64)
        row = np.floor((half - local_xy[:, 1]) / bit_mm).astype(np.int64)
        q = self.quiet_zone_bits
        inside = (col >= -q) & (col < n + q) & (row >= -q) & (row < n + q)
        in_marker = (col >= 0) & (col < n) & (row >= 0) & (row < n)
        white = np.ones(len(local_xy), dtype=bool)
        bitmap = _marker_bitmap(self.dictionary, int(self.marker_id), int(self.border_bits))
        white[in_marker] = bitmap[row[in_marker], col[in_marker]]
        return inside, _colors(white, self.ink_rgb, self.paper_rgb)

    def corners_local_mm(self) -> np.ndarray:
        """(4, 2) corners in the marker frame: top-left, top-right, bottom-right, bottom-left."""
        h = self.size_mm / 2.0
        return np.array([[-h, h], [h, h], [h, -h], [-h, -h]])

    def truth(self, world_from_parent: Rigid3) -> dict[str, Any]:
        return {"kind": "aruco", "parent_id": self.parent_id, "id": int(self.marker_id),
                "dictionary": self.dictionary, "size_mm": self.size_mm, "border_bits": self.border_bits,
                "corners_world_mm": _world(world_from_parent, self.parent_from_marker, self.corners_local_mm())}


def _local_from_board(width: float, height: float) -> Rigid3:
    """OpenCV board frame (origin top-left, y down the print, z into the paper) -> marker frame."""
    return Rigid3(np.diag([1.0, -1.0, -1.0]), np.array([-width / 2.0, height / 2.0, 0.0]))


@dataclass(frozen=True, slots=True)
class Checkerboard:
    """A black-and-white checkerboard of ``squares`` = (columns, rows) squares, the top-left one black.

    ``quiet_zone_mm`` of white paper surround the squares.
    """

    squares: tuple[int, int]
    square_mm: float
    parent_from_marker: Rigid3 = field(default_factory=Rigid3.identity)
    quiet_zone_mm: float = 10.0
    ink_rgb: np.ndarray = field(default_factory=lambda: np.array(INK_RGB))
    paper_rgb: np.ndarray = field(default_factory=lambda: np.array(PAPER_RGB))
    parent_id: int = 0

    def __post_init__(self) -> None:
        cols, rows = (int(v) for v in self.squares)
        if cols < 2 or rows < 2 or not (math.isfinite(self.square_mm) and self.square_mm > 0):
            raise InvalidValueError(f"Checkerboard: need >= 2 x 2 squares of size > 0, got {self.squares}, "
                                    f"{self.square_mm} mm")
        object.__setattr__(self, "squares", (cols, rows))
        object.__setattr__(self, "ink_rgb", _rgb(self.ink_rgb, "ink_rgb", "Checkerboard"))
        object.__setattr__(self, "paper_rgb", _rgb(self.paper_rgb, "paper_rgb", "Checkerboard"))

    @property
    def board_size_mm(self) -> tuple[float, float]:
        return (self.squares[0] * self.square_mm, self.squares[1] * self.square_mm)

    @property
    def half_extent_mm(self) -> tuple[float, float]:
        w, h = self.board_size_mm
        return (w / 2.0 + self.quiet_zone_mm, h / 2.0 + self.quiet_zone_mm)

    def _board_xy(self, local_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w, h = self.board_size_mm
        return local_xy[:, 0] + w / 2.0, h / 2.0 - local_xy[:, 1]

    def sample(self, local_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        hx, hy = self.half_extent_mm
        inside = (np.abs(local_xy[:, 0]) < hx) & (np.abs(local_xy[:, 1]) < hy)
        X, Y = self._board_xy(local_xy)
        i = np.floor(X / self.square_mm).astype(np.int64)
        j = np.floor(Y / self.square_mm).astype(np.int64)
        on_board = (i >= 0) & (i < self.squares[0]) & (j >= 0) & (j < self.squares[1])
        white = ~on_board | ((i + j) % 2 == 1)
        return inside, _colors(white, self.ink_rgb, self.paper_rgb)

    def world_from_board(self, world_from_parent: Rigid3) -> Rigid3:
        """Pose of OpenCV's board frame (origin at the top-left corner of the squares)."""
        return world_from_parent @ self.parent_from_marker @ _local_from_board(*self.board_size_mm)

    def inner_corners_board_mm(self) -> np.ndarray:
        """((cols-1)*(rows-1), 3) inner corners in the board frame, row by row (x fastest)."""
        cols, rows = self.squares
        jj, ii = np.mgrid[1:rows, 1:cols]
        return np.column_stack([ii.ravel() * self.square_mm, jj.ravel() * self.square_mm, np.zeros(ii.size)])

    def truth(self, world_from_parent: Rigid3) -> dict[str, Any]:
        pose = self.world_from_board(world_from_parent)
        return {"kind": "checkerboard", "parent_id": self.parent_id, "squares": list(self.squares),
                "square_mm": self.square_mm, "world_from_board": pose.to_list(),
                "inner_corners_world_mm": pose.apply(self.inner_corners_board_mm()).tolist()}


@cache
def _charuco_layout(squares: tuple[int, int], square_mm: float, marker_mm: float, dictionary: str,
                    first_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(marker ids (M,), marker top-left corners (M, 2) board mm, square -> marker index grid, chess corners)."""
    import cv2

    ids = np.arange(first_id, first_id + (squares[0] * squares[1]) // 2, dtype=np.int32)
    board = cv2.aruco.CharucoBoard(squares, square_mm, marker_mm, aruco_dictionary(dictionary), ids)
    obj = np.asarray(board.getObjPoints(), dtype=np.float64)  # (M, 4, 3)
    board_ids = np.asarray(board.getIds()).ravel()
    top_left = obj[:, 0, :2]
    grid = np.full((squares[1], squares[0]), -1, dtype=np.int64)
    cells = np.floor(top_left / square_mm + 1e-9).astype(np.int64)
    grid[cells[:, 1], cells[:, 0]] = np.arange(len(board_ids))
    chess = np.asarray(board.getChessboardCorners(), dtype=np.float64)
    for a in (board_ids, top_left, grid, chess):
        a.setflags(write=False)
    return board_ids, top_left, grid, chess


@dataclass(frozen=True, slots=True)
class CharucoBoard:
    """A ChArUco board as ``cv2.aruco.CharucoBoard(squares, square_mm, marker_mm, dictionary)`` prints it.

    Markers fill the white squares (ids from ``first_id`` in OpenCV's order), the other squares are
    black; ``quiet_zone_mm`` of white paper surround the board.
    """

    squares: tuple[int, int]
    square_mm: float
    marker_mm: float
    parent_from_marker: Rigid3 = field(default_factory=Rigid3.identity)
    dictionary: str = "DICT_4X4_50"
    first_id: int = 0
    quiet_zone_mm: float = 10.0
    ink_rgb: np.ndarray = field(default_factory=lambda: np.array(INK_RGB))
    paper_rgb: np.ndarray = field(default_factory=lambda: np.array(PAPER_RGB))
    parent_id: int = 0

    def __post_init__(self) -> None:
        cols, rows = (int(v) for v in self.squares)
        if cols < 2 or rows < 2 or not (0 < self.marker_mm < self.square_mm):
            raise InvalidValueError(f"CharucoBoard: need >= 2 x 2 squares and 0 < marker_mm < square_mm, got "
                                    f"{self.squares}, {self.square_mm}, {self.marker_mm}")
        object.__setattr__(self, "squares", (cols, rows))
        object.__setattr__(self, "ink_rgb", _rgb(self.ink_rgb, "ink_rgb", "CharucoBoard"))
        object.__setattr__(self, "paper_rgb", _rgb(self.paper_rgb, "paper_rgb", "CharucoBoard"))
        _, count = _dictionary_bits(self.dictionary)
        if self.first_id + (cols * rows) // 2 > count:
            raise InvalidValueError(f"CharucoBoard: {self.dictionary} has too few markers for {cols} x {rows} squares")

    def _layout(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return _charuco_layout(self.squares, float(self.square_mm), float(self.marker_mm), self.dictionary,
                               int(self.first_id))

    def opencv_board(self) -> Any:
        """The matching ``cv2.aruco.CharucoBoard`` (units: mm)."""
        import cv2

        ids = np.asarray(self._layout()[0], dtype=np.int32)
        return cv2.aruco.CharucoBoard(self.squares, self.square_mm, self.marker_mm,
                                      aruco_dictionary(self.dictionary), ids)

    @property
    def board_size_mm(self) -> tuple[float, float]:
        return (self.squares[0] * self.square_mm, self.squares[1] * self.square_mm)

    @property
    def half_extent_mm(self) -> tuple[float, float]:
        w, h = self.board_size_mm
        return (w / 2.0 + self.quiet_zone_mm, h / 2.0 + self.quiet_zone_mm)

    def sample(self, local_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        hx, hy = self.half_extent_mm
        inside = (np.abs(local_xy[:, 0]) < hx) & (np.abs(local_xy[:, 1]) < hy)
        w, h = self.board_size_mm
        X, Y = local_xy[:, 0] + w / 2.0, h / 2.0 - local_xy[:, 1]
        i = np.floor(X / self.square_mm).astype(np.int64)
        j = np.floor(Y / self.square_mm).astype(np.int64)
        on_board = (i >= 0) & (i < self.squares[0]) & (j >= 0) & (j < self.squares[1])
        ids, top_left, grid, _ = self._layout()
        marker = np.full(len(local_xy), -1, dtype=np.int64)
        marker[on_board] = grid[j[on_board], i[on_board]]
        white = ~on_board | (marker >= 0)
        bits = _dictionary_bits(self.dictionary)[0] + 2
        for m in np.unique(marker[marker >= 0]):
            sel = np.flatnonzero(marker == m)
            u = np.floor((X[sel] - top_left[m, 0]) / self.marker_mm * bits).astype(np.int64)
            v = np.floor((Y[sel] - top_left[m, 1]) / self.marker_mm * bits).astype(np.int64)
            in_marker = (u >= 0) & (u < bits) & (v >= 0) & (v < bits)
            bitmap = _marker_bitmap(self.dictionary, int(ids[m]), 1)
            white[sel[in_marker]] = bitmap[v[in_marker], u[in_marker]]
        return inside, _colors(white, self.ink_rgb, self.paper_rgb)

    def world_from_board(self, world_from_parent: Rigid3) -> Rigid3:
        """Pose of OpenCV's board frame (origin at the board's top-left corner, y down the print)."""
        return world_from_parent @ self.parent_from_marker @ _local_from_board(*self.board_size_mm)

    def truth(self, world_from_parent: Rigid3) -> dict[str, Any]:
        pose = self.world_from_board(world_from_parent)
        ids, top_left, _, chess = self._layout()
        m = self.marker_mm
        markers = []
        for k, marker_id in enumerate(ids):
            x0, y0 = top_left[k]
            corners = np.array([[x0, y0, 0.0], [x0 + m, y0, 0.0], [x0 + m, y0 + m, 0.0], [x0, y0 + m, 0.0]])
            markers.append({"id": int(marker_id), "corners_world_mm": pose.apply(corners).tolist()})
        return {"kind": "charuco", "parent_id": self.parent_id, "squares": list(self.squares),
                "square_mm": self.square_mm, "marker_mm": self.marker_mm, "dictionary": self.dictionary,
                "world_from_board": pose.to_list(), "chessboard_corners_world_mm": pose.apply(chess).tolist(),
                "markers": markers}


Marker = CircleSticker | PaperSheet | ArucoMarker | Checkerboard | CharucoBoard


# ----------------------------------------------------------------------------------------------
# mats


def aruco_mat_layout(size: str | tuple[float, float] = "A4", *, landscape: bool = True,
                     dictionary: str = "DICT_4X4_50", marker_mm: float = 30.0, margin_mm: float = 10.0,
                     per_side: int = 3, first_id: int = 0) -> dict[str, Any]:
    """Layout of a printable mat: ArUco markers along the border of a sheet, the centre left free.

    Parameters
    ----------
    size : str or (width_mm, height_mm)
        ``"A5"``, ``"A4"``, ``"A3"``, ``"letter"`` or a sheet size in mm.
    landscape : bool
        Turn a named paper size so that its long side runs along x.
    marker_mm : float
        Side of each marker (black border included).
    margin_mm : float
        Distance from the sheet's edge to the markers.
    per_side : int
        Markers along each edge, corners included (>= 2): ``4 * (per_side - 1)`` markers in all,
        numbered counter-clockwise from the bottom-left corner.

    Returns
    -------
    dict
        ``{"dictionary", "size_mm": [w, h], "markers": [{"id", "corners_mm": 4 x [x, y]}]}`` in the mat
        frame (origin at the sheet's bottom-left corner, y up the sheet), corners in OpenCV's order.
    """
    if isinstance(size, str):
        if size not in PAPER_SIZES_MM:
            raise InvalidValueError(f"aruco_mat_layout: unknown paper size {size!r}",
                                    hint=f"use one of {', '.join(PAPER_SIZES_MM)} or (width_mm, height_mm)")
        w, h = PAPER_SIZES_MM[size]
        if landscape:
            w, h = max(w, h), min(w, h)
    else:
        w, h = (float(v) for v in size)
    if per_side < 2:
        raise InvalidValueError(f"aruco_mat_layout: per_side must be >= 2, got {per_side}")
    x_lo, x_hi = margin_mm + marker_mm / 2.0, w - margin_mm - marker_mm / 2.0
    y_lo, y_hi = margin_mm + marker_mm / 2.0, h - margin_mm - marker_mm / 2.0
    if x_hi - x_lo < marker_mm * (per_side - 1) * 1.2 or y_hi - y_lo < marker_mm * (per_side - 1) * 1.2:
        raise InvalidValueError(f"aruco_mat_layout: {per_side} markers of {marker_mm} mm per side do not fit on "
                                f"a {w} x {h} mm sheet", hint="use fewer or smaller markers")
    _, count = _dictionary_bits(dictionary)
    n = 4 * (per_side - 1)
    if first_id + n > count:
        raise InvalidValueError(f"aruco_mat_layout: {dictionary} has {count} markers, {first_id + n} needed")
    t = np.linspace(0.0, 1.0, per_side)
    centres = [(x_lo + (x_hi - x_lo) * s, y_lo) for s in t[:-1]]
    centres += [(x_hi, y_lo + (y_hi - y_lo) * s) for s in t[:-1]]
    centres += [(x_hi - (x_hi - x_lo) * s, y_hi) for s in t[:-1]]
    centres += [(x_lo, y_hi - (y_hi - y_lo) * s) for s in t[:-1]]
    half = marker_mm / 2.0
    markers = []
    for k, (cx, cy) in enumerate(centres):
        corners = [[cx - half, cy + half], [cx + half, cy + half], [cx + half, cy - half], [cx - half, cy - half]]
        markers.append({"id": first_id + k, "corners_mm": [[float(a), float(b)] for a, b in corners]})
    return {"dictionary": dictionary, "size_mm": [float(w), float(h)], "markers": markers}


def world_from_mat_centered(layout: dict[str, Any], x_mm: float = 0.0, y_mm: float = 0.0,
                            angle_rad: float = 0.0) -> Rigid3:
    """``world_from_mat`` that puts the sheet's centre at (x, y) on the table, turned by ``angle_rad``."""
    w, h = layout.get("size_mm", (0.0, 0.0))
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return Rigid3(rotation, np.array([x_mm, y_mm, 0.0]) - rotation @ np.array([w / 2.0, h / 2.0, 0.0]))


def markers_from_layout(layout: dict[str, Any], world_from_mat: Rigid3 | None = None, *, sheet: bool = True,
                        border_bits: int = 1) -> tuple[Marker, ...]:
    """The markers (and the paper sheet under them) of a mat layout lying on the table.

    Parameters
    ----------
    layout : dict
        As returned by :func:`aruco_mat_layout` (``size_mm`` is needed only for the sheet).
    world_from_mat : Rigid3, optional
        Pose of the mat frame on the table: a rotation about +z and a translation in x, y.
    sheet : bool
        Add the white sheet under the markers (then the markers get no quiet zone of their own).
    """
    pose = world_from_mat or Rigid3.identity()
    if abs(pose.rotation[2, 2] - 1.0) > 1e-9 or abs(pose.translation_mm[2]) > 1e-9:
        raise InvalidValueError("markers_from_layout: world_from_mat must keep the mat on the table "
                                "(a rotation about +z and no z translation)")
    try:
        dictionary = str(layout["dictionary"])
        entries = [(int(m["id"]), np.asarray(m["corners_mm"], dtype=np.float64)) for m in layout["markers"]]
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidValueError(f"mat layout: expected dictionary and markers with id and corners_mm ({exc})") from None
    out: list[Marker] = []
    if sheet:
        if "size_mm" not in layout:
            raise InvalidValueError("mat layout: size_mm is needed to draw the sheet", hint="pass sheet=False")
        w, h = (float(v) for v in layout["size_mm"])
        out.append(PaperSheet((w, h), pose @ table_pose(w / 2.0, h / 2.0)))
    for marker_id, corners in entries:
        if corners.shape != (4, 2):
            raise InvalidValueError(f"mat layout: marker {marker_id} needs 4 corners [x, y], got {corners.shape}")
        centre = corners.mean(axis=0)
        edge = corners[1] - corners[0]
        size = float(np.linalg.norm(edge))
        angle = math.atan2(edge[1], edge[0])
        out.append(ArucoMarker(marker_id, size, pose @ table_pose(centre[0], centre[1], angle), dictionary,
                               border_bits=border_bits, quiet_zone_bits=0 if sheet else 1))
    return tuple(out)
