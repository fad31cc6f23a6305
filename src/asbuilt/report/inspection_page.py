"""``report.html`` of an inspection: verdict, statistics, an interactive 3D colour map, figures, details.

The page is one self-contained file: three.js (bundled in ``report/assets``, MIT) and the geometry
(base64 typed arrays) are inlined, so it opens from disk, offline, in any current browser.
"""

from __future__ import annotations

import base64
import datetime as dt
from functools import cache
from importlib import resources
from typing import TYPE_CHECKING, Any

import numpy as np

from asbuilt import __version__
from asbuilt.report.figures import ColorScale, colors_for
from asbuilt.report.html import render_page

if TYPE_CHECKING:
    from asbuilt.pipelines.inspect import Inspection

__all__ = ["inspection_page"]

VIEWER_MAX_POINTS = 150_000
VIEWER_MAX_TRIANGLES = 150_000


@cache
def _asset(name: str) -> str:
    return resources.files("asbuilt.report").joinpath("assets", name).read_text(encoding="utf-8")


def _b64(array: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(array).tobytes()).decode("ascii")


def _viewer_data(inspection: Inspection, colors: np.ndarray) -> dict[str, Any]:
    valid = np.isfinite(inspection.deviation_mm)
    index = np.flatnonzero(valid)
    if index.size > VIEWER_MAX_POINTS:
        index = np.sort(np.random.default_rng(0).choice(index, VIEWER_MAX_POINTS, replace=False))
    points = inspection.points_cad_mm[index]
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0)) if len(points) else np.zeros(3)
    data: dict[str, Any] = {
        "points": _b64((points - centre).astype(np.float32)),
        "colors": _b64(colors[index].astype(np.uint8)),
        "deviation": _b64(inspection.deviation_mm[index].astype(np.float32)),
        "count": len(index),
        "mesh": None,
    }
    mesh = inspection.cad_mesh
    if len(mesh.faces) <= VIEWER_MAX_TRIANGLES:
        data["mesh"] = {
            "vertices": _b64((mesh.vertices_mm - centre).astype(np.float32)),
            "faces": _b64(mesh.faces.astype(np.uint32)),
        }
    return data


def _legend(scale: ColorScale) -> dict[str, Any]:
    stops = np.linspace(scale.low_mm, scale.high_mm, 11)
    rgb = colors_for(stops, scale)
    gradient = ", ".join(f"rgb({r},{g},{b}) {100 * i / 10:.0f}%" for i, (r, g, b) in enumerate(rgb))
    return {"gradient": gradient, "low": scale.low_mm, "high": scale.high_mm,
            "ticks": [float(v) for v in np.linspace(scale.low_mm, scale.high_mm, 5)]}


def _worst_faces(faces: list[dict[str, Any]], limit: int = 40) -> list[dict[str, Any]]:
    def badness(face: dict[str, Any]) -> float:
        values = [abs(face.get(k) or 0.0) for k in ("min_mm", "max_mm")]
        return -max(values) if face.get("count") else 1.0

    return sorted(faces, key=badness)[:limit]


def inspection_page(inspection: Inspection, scale: ColorScale, colors: np.ndarray) -> str:
    """The HTML text of ``report.html``."""
    report = inspection.report
    prov = report.provenance
    return render_page(
        "inspection.html",
        version=__version__,
        generated=dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        r=report,
        matrix_text="\n".join(" ".join(f"{v:12.6f}" for v in row) for row in report.alignment.scan_to_cad),
        tolerance_json=None if report.tolerance is None else report.tolerance.model_dump(),
        d=report.deviation,
        a=report.alignment,
        inputs=prov["inputs"],
        timings=prov["timings_s"],
        engines=prov["engines"],
        wall_time_s=prov["wall_time_s"],
        faces=_worst_faces(report.faces),
        n_faces=len(report.faces),
        failed_faces=sum(1 for f in report.faces if f.get("verdict") == "fail"),
        legend=_legend(scale),
        viewer=_viewer_data(inspection, colors),
        three_js=_asset("three.min.js"),
        orbit_js=_asset("OrbitControls.js"),
    )
