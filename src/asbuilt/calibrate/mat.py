"""Printable ArUco mats: the layout (JSON), and the sheet as SVG and PDF at true size.

The layout format (read by ``asbuilt measure --markers``)::

    {"dictionary": "DICT_4X4_50", "size_mm": [297.0, 210.0],
     "markers": [{"id": 0, "corners_mm": [[x, y], [x, y], [x, y], [x, y]]}, ...]}

in the mat frame (origin at the sheet's bottom-left corner, x along its bottom edge, y up the
sheet), corners in OpenCV's detector order: top-left, top-right, bottom-right, bottom-left of the
printed marker. The default layouts come from :func:`asbuilt.synth.aruco_mat_layout` (the renderer
prints exactly what the user prints). ``size_mm`` is optional in files users write themselves.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from asbuilt.errors import InputError

__all__ = ["MatLayout", "mat_layout", "mat_pdf", "mat_svg"]


@dataclass(frozen=True, slots=True)
class MatLayout:
    """A marker layout: ``ids (M,)`` int64, ``corners_mm (M, 4, 2)`` float64 in the mat frame."""

    dictionary: str
    ids: np.ndarray
    corners_mm: np.ndarray
    size_mm: tuple[float, float] | None = None

    @classmethod
    def from_dict(cls, data: Any, *, source: str = "layout") -> MatLayout:
        """Validate a layout JSON object; errors name the field."""
        if not isinstance(data, dict):
            raise InputError(f"{source}: expected a JSON object with 'dictionary' and 'markers'")
        from asbuilt.errors import InvalidValueError
        from asbuilt.synth.markers import aruco_dictionary

        name = data.get("dictionary")
        if not isinstance(name, str):
            raise InputError(f"{source}: 'dictionary' must be a cv2.aruco name such as DICT_4X4_50")
        try:
            count = int(aruco_dictionary(name).bytesList.shape[0])  # the dictionary's markers: ids 0..count-1
        except InvalidValueError as exc:
            raise InputError(f"{source}: {exc.message}", hint=exc.hint) from None
        markers = data.get("markers")
        if not isinstance(markers, list) or not markers:
            raise InputError(f"{source}: 'markers' must be a non-empty list")
        ids, corners = [], []
        for i, m in enumerate(markers):
            if not isinstance(m, dict) or "id" not in m or "corners_mm" not in m:
                raise InputError(f"{source}: markers[{i}] needs 'id' and 'corners_mm'")
            marker_id = m["id"]
            if isinstance(marker_id, float) and marker_id.is_integer():  # another tool's JSON may write 3.0
                marker_id = int(marker_id)
            if isinstance(marker_id, bool) or not isinstance(marker_id, int) or not 0 <= marker_id < count:
                raise InputError(f"{source}: markers[{i}].id: expected an integer 0..{count - 1} of {name}, got "
                                 f"{marker_id!r}")
            try:
                c = np.asarray(m["corners_mm"], dtype=np.float64)
            except (TypeError, ValueError):
                raise InputError(f"{source}: markers[{i}].corners_mm: expected 4 [x, y] pairs of numbers") from None
            if c.shape != (4, 2) or not np.isfinite(c).all():
                raise InputError(f"{source}: markers[{i}].corners_mm: expected 4 finite [x, y] pairs, got {c.shape}")
            ids.append(marker_id)
            corners.append(c)
        if len(set(ids)) != len(ids):
            raise InputError(f"{source}: marker ids must be distinct, got {ids}")
        size = data.get("size_mm")
        size_t = None
        if size is not None:
            try:
                size_t = (float(size[0]), float(size[1]))
            except (TypeError, ValueError, IndexError):
                raise InputError(f"{source}: 'size_mm' must be [width, height]") from None
        ids_a = np.asarray(ids, dtype=np.int64)
        corners_a = np.stack(corners)
        ids_a.setflags(write=False)
        corners_a.setflags(write=False)
        return cls(name, ids_a, corners_a, size_t)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"dictionary": self.dictionary}
        if self.size_mm is not None:
            out["size_mm"] = list(self.size_mm)
        out["markers"] = [{"id": int(i), "corners_mm": c.tolist()} for i, c in zip(self.ids, self.corners_mm,
                                                                                    strict=True)]
        return out

    def sheet_size_mm(self) -> tuple[float, float]:
        """``size_mm``, or the markers' extent plus a 10 mm margin."""
        if self.size_mm is not None:
            return self.size_mm
        hi = self.corners_mm.reshape(-1, 2).max(axis=0)
        return (float(hi[0]) + 10.0, float(hi[1]) + 10.0)


def mat_layout(size: str = "A4", **options: Any) -> MatLayout:
    """The default mat for a paper size (``"A5"``, ``"A4"``, ``"A3"``, ``"letter"``), landscape."""
    from asbuilt.errors import InvalidValueError
    from asbuilt.synth.markers import aruco_mat_layout

    try:
        return MatLayout.from_dict(aruco_mat_layout(size, **options))
    except InvalidValueError as exc:
        raise InputError(exc.message, hint=exc.hint) from None


def _marker_cells(layout: MatLayout, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Black cells of marker ``k``: (x0, y0 of the top-left corner, cell size, bitmap rows top-down)."""
    import cv2

    from asbuilt.synth.markers import aruco_dictionary

    d = aruco_dictionary(layout.dictionary)
    bits = int(d.markerSize) + 2
    bitmap = np.asarray(cv2.aruco.generateImageMarker(d, int(layout.ids[k]), bits, borderBits=1)) > 127
    c = layout.corners_mm[k]
    return c[0], (c[1] - c[0]) / bits, (c[3] - c[0]) / bits, bitmap


def mat_svg(layout: MatLayout) -> str:
    """The mat as SVG text at true size (mm); each black cell a polygon, ids printed small beside."""
    w, h = layout.sheet_size_mm()
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w:.3f}mm" height="{h:.3f}mm" '
             f'viewBox="0 0 {w:.4f} {h:.4f}">',
             f'<rect x="0" y="0" width="{w:.4f}" height="{h:.4f}" fill="white"/>']
    for k in range(len(layout.ids)):
        origin, du, dv, bitmap = _marker_cells(layout, k)
        cells = []
        for r, c in zip(*np.nonzero(~bitmap), strict=True):
            p = [origin + du * c + dv * r, origin + du * (c + 1) + dv * r, origin + du * (c + 1) + dv * (r + 1),
                 origin + du * c + dv * (r + 1)]
            cells.append("M" + " L".join(f"{x:.4f},{h - y:.4f}" for x, y in p) + " Z")
        parts.append(f'<path d="{" ".join(cells)}" fill="black" shape-rendering="crispEdges"/>')
        low = layout.corners_mm[k].min(axis=0)
        parts.append(f'<text x="{low[0]:.2f}" y="{h - low[1] + 3.5:.2f}" font-size="2.5" '
                     f'font-family="sans-serif" fill="#888">id {int(layout.ids[k])}</text>')
    parts.append(f'<text x="{w / 2:.2f}" y="{h - 3:.2f}" font-size="3" text-anchor="middle" font-family="sans-serif" '
                 f'fill="#888">asbuilt mat {layout.dictionary} — print at 100 % (no scaling); check the 100 mm bar'
                 '</text>')
    parts.append(f'<path d="M{w / 2 - 50:.3f},{h - 7:.3f} h100" stroke="black" stroke-width="0.3"/>')
    parts.append("</svg>")
    return "\n".join(parts) + "\n"


def mat_pdf(layout: MatLayout) -> bytes:
    """The mat as a one-page PDF at true size (matplotlib's PDF backend; page = sheet)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon

    w, h = layout.sheet_size_mm()
    fig = Figure(figsize=(w / 25.4, h / 25.4))
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_xlim(0.0, w)
    ax.set_ylim(0.0, h)
    ax.set_axis_off()
    for k in range(len(layout.ids)):
        origin, du, dv, bitmap = _marker_cells(layout, k)
        for r, c in zip(*np.nonzero(~bitmap), strict=True):
            p = [origin + du * c + dv * r, origin + du * (c + 1) + dv * r, origin + du * (c + 1) + dv * (r + 1),
                 origin + du * c + dv * (r + 1)]
            ax.add_patch(Polygon(np.asarray(p), closed=True, facecolor="black", edgecolor="none", antialiased=False))
        low = layout.corners_mm[k].min(axis=0)
        ax.text(low[0], low[1] - 3.5, f"id {int(layout.ids[k])}", fontsize=6, color="#888888")
    ax.plot([w / 2 - 50, w / 2 + 50], [7.0, 7.0], color="black", linewidth=0.8)
    ax.text(w / 2, 3.0, f"asbuilt mat {layout.dictionary} - print at 100 % (no scaling); the bar is 100 mm",
            fontsize=7, ha="center", color="#888888")
    buffer = io.BytesIO()
    fig.savefig(buffer, format="pdf", metadata={"Creator": "asbuilt", "CreationDate": None})
    return buffer.getvalue()


def marker_size_mm(layout: MatLayout) -> float:
    """Median marker side (mm)."""
    sides = np.linalg.norm(np.diff(np.concatenate([layout.corners_mm, layout.corners_mm[:, :1]], axis=1), axis=2),
                           axis=2)
    return float(np.median(sides)) if sides.size else math.nan
