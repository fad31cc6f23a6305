"""The demo job: render a sample part with ``asbuilt.synth`` and write an HTML page showing it with its truth.

The page shows the photo, the truth drawn over it (the part's outline and holes and the ArUco
corners, projected through the true camera), the true depth and object-id maps, and a check that
OpenCV's ArUco detector finds the markers where the truth says they are.
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from asbuilt import __version__
from asbuilt.frames import Rigid3
from asbuilt.geometry.camera import CameraIntrinsics

__all__ = ["DemoResult", "run_demo"]

_CORNER_NAMES = ("top-left", "top-right", "bottom-right", "bottom-left")


@dataclass(frozen=True, slots=True)
class DemoResult:
    """What the demo wrote: the page, and the truth check's numbers (pixels)."""

    page: Path
    corners_detected: int
    median_corner_error_px: float | None
    max_corner_error_px: float | None
    seconds: float


def _outline_points(primitives: list[dict[str, Any]], *, step_mm: float = 0.5) -> np.ndarray:
    """(N, 2) mm points along a loop of line / arc / circle primitives (as in the truth JSON)."""
    points: list[np.ndarray] = []
    for p in primitives:
        if p["kind"] == "line":
            a, b = np.asarray(p["start_mm"]), np.asarray(p["end_mm"])
            n = max(2, math.ceil(np.linalg.norm(b - a) / step_mm))
            points.append(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))
        else:
            centre, radius = np.asarray(p["center_mm"]), float(p["radius_mm"])
            start = float(p.get("start_angle_rad", 0.0))
            sweep = float(p.get("sweep_rad", 2.0 * math.pi))
            n = max(8, math.ceil(abs(sweep) * radius / step_mm))
            angle = start + np.linspace(0.0, sweep, n)
            points.append(centre + radius * np.column_stack([np.cos(angle), np.sin(angle)]))
    return np.vstack(points)


def _project(camera: CameraIntrinsics, cam_from_world: Rigid3, points_world: np.ndarray) -> np.ndarray:
    return camera.project(cam_from_world.apply(points_world))


def _draw_truth(
    photo: np.ndarray, truth: dict[str, Any], camera: CameraIntrinsics, cam_from_world: Rigid3
) -> np.ndarray:
    """The photo with the true part outline (green), holes (orange) and marker corners (magenta)."""
    import cv2

    canvas = photo.copy()
    shift = 4  # cv2 drawing with 1/16 px precision

    def polyline(px: np.ndarray, colour: tuple[int, int, int], closed: bool = True) -> None:
        px = px[np.isfinite(px).all(axis=1)]
        pts = np.round(px * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(canvas, [pts], closed, colour, 2, cv2.LINE_AA, shift)

    for obj, pose in zip(truth["scene"]["objects"], _object_poses(truth), strict=True):
        dims = obj["dimensions"]
        top = dims.get("top_profile")
        if not top:
            continue
        z_top = float(dims.get("thickness_mm", dims.get("height_mm", 0.0)))
        for loop, colour in [(top["outline"], (60, 200, 60))] + [(h, (0, 140, 255)) for h in top["holes"]]:
            ring = _outline_points(loop)
            world = pose.apply(np.column_stack([ring, np.full(len(ring), z_top)]))
            polyline(_project(camera, cam_from_world, world), colour)
    for marker in truth["scene"]["markers"]:
        if marker["kind"] != "aruco":
            continue
        px = _project(camera, cam_from_world, np.asarray(marker["corners_world_mm"]))
        for x, y in px:
            cv2.circle(canvas, (round(x * 16), round(y * 16)), 5 * 16, (255, 0, 255), 2, cv2.LINE_AA, shift)
    return canvas


def _object_poses(truth: dict[str, Any]) -> list[Rigid3]:
    return [Rigid3.from_matrix(obj["world_from_object"]) for obj in truth["scene"]["objects"]]


def _corner_check(photo: np.ndarray, truth: dict[str, Any], camera: CameraIntrinsics,
                  cam_from_world: Rigid3) -> dict[str, Any]:
    """Detect ArUco markers and compare their corners with the projected true corners (px).

    The photo is linearised first with the renderer's gamma: edges located on gamma-encoded values
    move towards the dark side by ~0.8 blur sigmas (a real camera's response does the same, which is
    why measuring code must linearise too).
    """
    import cv2

    rows: list[dict[str, Any]] = []
    truth_by_dict: dict[str, dict[int, np.ndarray]] = {}
    for marker in truth["scene"]["markers"]:
        if marker["kind"] == "aruco":
            px = _project(camera, cam_from_world, np.asarray(marker["corners_world_mm"]))
            truth_by_dict.setdefault(marker["dictionary"], {})[int(marker["id"])] = px
    gamma = truth.get("render", {}).get("gamma") or 1.0
    linear = (cv2.cvtColor(photo, cv2.COLOR_BGR2GRAY) / 255.0) ** float(gamma)
    gray = np.round(linear * 255.0).astype(np.uint8)
    for name, expected in truth_by_dict.items():
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)), params)
        corners, ids, _ = detector.detectMarkers(gray)
        for quad, marker_id in zip(corners, [] if ids is None else ids.ravel(), strict=False):
            if int(marker_id) not in expected:
                continue
            for k, (found, true) in enumerate(zip(quad.reshape(4, 2), expected[int(marker_id)], strict=True)):
                rows.append({"id": int(marker_id), "corner": _CORNER_NAMES[k], "true": true.tolist(),
                             "detected": found.tolist(), "error_px": float(np.linalg.norm(found - true))})
    errors = np.array([r["error_px"] for r in rows])
    return {
        "rows": sorted(rows, key=lambda r: (r["id"], _CORNER_NAMES.index(r["corner"]))),
        "count": len(rows),
        "markers": len({r["id"] for r in rows}),
        "median_px": float(np.median(errors)) if rows else None,
        "max_px": float(errors.max()) if rows else None,
    }


def _depth_figure(depth_mm: np.ndarray) -> np.ndarray:
    import cv2

    valid = np.isfinite(depth_mm)
    out = np.zeros((*depth_mm.shape, 3), np.uint8)
    if valid.any():
        low, high = np.percentile(depth_mm[valid], [1, 99])
        scaled = np.clip((depth_mm - low) / max(high - low, 1e-9), 0, 1)
        out = cv2.applyColorMap(np.round(np.nan_to_num(scaled) * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)
        out[~valid] = 0
    return out


def _label_figure(object_id: np.ndarray) -> np.ndarray:
    palette = np.array([[40, 40, 40], [200, 200, 200], [60, 180, 60], [0, 140, 255], [255, 80, 80]], np.uint8)
    return palette[np.clip(object_id + 1, 0, len(palette) - 1)]


def _part_summary(truth: dict[str, Any]) -> dict[str, Any]:
    obj = truth["scene"]["objects"][0]
    dims = obj["dimensions"]
    cards = [(label, f"{dims[key]:.2f} mm") for key, label in
             [("length_mm", "length"), ("width_mm", "width"), ("thickness_mm", "thickness")] if key in dims]
    if "area_mm2" in dims:
        cards.append(("top area", f"{dims['area_mm2']:.1f} mm²"))
    cards.append(("holes", str(len(dims.get("holes", [])))))
    return {"name": obj["name"], "cards": cards, "holes": dims.get("holes", [])}


def run_demo(outdir: Path, *, seed: int = 0, size: tuple[int, int] = (1280, 960),
             progress: Callable[[int, int], None] | None = None) -> DemoResult:
    """Render the sample scene into ``outdir/data`` and write ``outdir/index.html``.

    Parameters
    ----------
    outdir : Path
        An existing, empty folder (the CLI passes a staging folder).
    seed : int
        Scene seed.
    size : (width, height)
        Photo size in pixels.
    """
    import time

    from asbuilt.io import atomic_write_text, read_image, write_image
    from asbuilt.report import render_page
    from asbuilt.synth import read_truth, write_dataset

    start = time.perf_counter()
    summary = write_dataset("photo", outdir / "data", seed=seed, size=size, progress=progress)
    truth, arrays = read_truth(outdir / "data")
    frame = truth["frames"][0]
    camera = CameraIntrinsics.from_dict(frame["camera"])
    cam_from_world = Rigid3.from_matrix(frame["camera"]["cam_from_world"])
    photo = read_image(outdir / "data" / frame["image"])
    prefix = frame["arrays_prefix"]

    figures = []
    for name, image, caption in [
        ("photo.png", photo, "The rendered photo (shading, shadows, blur, sensor noise, anti-aliased edges)."),
        ("truth_overlay.png", _draw_truth(photo, truth, camera, cam_from_world),
         "Truth projected through the true camera: part outline (green), holes (orange), ArUco corners (magenta)."),
        ("depth.png", _depth_figure(arrays[f"{prefix}depth_mm"]), "True depth (z in the camera frame), 1–99 % range."),
        ("objects.png", _label_figure(arrays[f"{prefix}object_id"]),
         "True object ids: background, table and mat, the part."),
    ]:
        write_image(outdir / name, image)
        figures.append({"file": name, "caption": caption})

    check = _corner_check(photo, truth, camera, cam_from_world)
    eye = cam_from_world.inverse().translation_mm
    optical_axis = cam_from_world.rotation[2]
    page = render_page(
        "demo.html",
        version=__version__,
        generated=dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        seed=seed,
        part=_part_summary(truth),
        figures=figures,
        check=check,
        photo=frame["image"],
        camera={**frame["camera"], "height_mm": float(eye[2]),
                "tilt_deg": math.degrees(math.acos(min(1.0, abs(float(optical_axis[2])))))},
        summary=summary,
    )
    atomic_write_text(outdir / "index.html", page)
    return DemoResult(outdir / "index.html", check["count"], check["median_px"], check["max_px"],
                      time.perf_counter() - start)
