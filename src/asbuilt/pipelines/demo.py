"""The demo job: a STEP part, scanned synthetically with known defects, inspected against its CAD.

``run_demo`` writes a run folder:

- ``index.html``: what the demo did, the known defects against what the inspection measured, the
  pose error against the true pose, and links;
- the inspection's own outputs (``report.html``, ``inspection.json``, ``deviations.ply``, ...), as
  ``asbuilt inspect inputs/scan.ply --cad inputs/part.step --tolerance 0.1`` writes them;
- ``inputs/``: the nominal ``part.step``, the synthetic ``scan.ply`` (with ``label`` and
  ``true_deviation`` per point) and ``truth.json``;
- ``renderer/index.html``: a rendered photo of a plate on an ArUco mat with its truth re-projected,
  and OpenCV's ArUco detector checked against it (the renderers' own check).
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from asbuilt import __version__
from asbuilt.frames import Rigid3
from asbuilt.geometry.camera import CameraIntrinsics

if TYPE_CHECKING:
    from asbuilt.pipelines.inspect import Inspection

__all__ = ["DemoResult", "run_demo"]

_CORNER_NAMES = ("top-left", "top-right", "bottom-right", "bottom-left")


@dataclass(frozen=True, slots=True)
class DemoResult:
    """What the demo wrote and measured.

    Attributes
    ----------
    page : Path
        The landing page (``index.html``).
    verdict : str or None
        The inspection's verdict against the demo's tolerance.
    defects : list of dict
        Per known defect: ``kind``, ``true_mm``, ``measured_mm`` (signed peak deviation near its centre).
    pose_error_mm : float
        Largest displacement of a scan point between the found and the true pose (mm).
    deviation_error_p99_mm : float
        99th percentile of |measured - true| deviation over the part points kept (mm).
    corners_detected : int
        ArUco corners found in the renderer-check photo.
    median_corner_error_px : float or None
    seconds : float
    """

    page: Path
    verdict: str | None
    defects: list[dict[str, Any]]
    pose_error_mm: float
    deviation_error_p99_mm: float
    corners_detected: int
    median_corner_error_px: float | None
    seconds: float


#: the symmetric tolerance the demo inspects against (mm); its defects exceed it on purpose
DEMO_TOLERANCE_MM = 0.1
#: range noise of the demo's synthetic scan (standard deviation along each ray, mm)
DEMO_NOISE_MM = 0.01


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


def _demo_part(folder: Path) -> tuple[Path, list[Any]]:
    """Write the nominal ``part.step``; return its path and the known defects (CAD frame)."""
    from build123d import Box, Cylinder, Pos

    from asbuilt.io import write_step
    from asbuilt.synth.scan import Bump

    solid = Pos(0, 0, 10) * (Box(80, 50, 20) - Pos(20, 0, 0) * Cylinder(8, 20) - Pos(-25, 12, 0) * Cylinder(4, 20))
    step = folder / "part.step"
    write_step(step, solid)
    defects = [Bump((-12.0, -10.0, 20.0), 5.0, 0.25),  # excess material on the top face
               Bump((0.0, -25.0, 9.0), 4.0, -0.2)]  # a dent in the front face
    return step, defects


def _peak_near(points_mm: np.ndarray, values: np.ndarray, centre: Any, radius_mm: float, sign: float) -> float:
    """Signed peak (max for sign > 0, min otherwise) of finite ``values`` within ``radius_mm`` of ``centre``."""
    near = (np.linalg.norm(points_mm - np.asarray(centre), axis=1) <= radius_mm) & np.isfinite(values)
    if not near.any():
        return float("nan")
    return float(values[near].max() if sign > 0 else values[near].min())


def _inputs_named_in(inspection: Inspection, staging: Path, final: Path) -> Inspection:
    """``inspection`` with the input files of its provenance named where they will be once the folder
    ``staging`` they were read from has become ``final`` (a path outside ``staging`` stays as it is)."""
    provenance = dict(inspection.report.provenance)
    inputs = {}
    for role, entry in provenance["inputs"].items():
        path = Path(entry["path"])
        if path.is_relative_to(staging.resolve()):
            path = final / path.relative_to(staging.resolve())
        inputs[role] = {**entry, "path": str(path)}
    provenance["inputs"] = inputs
    return replace(inspection, report=inspection.report.model_copy(update={"provenance": provenance}))


def run_demo(outdir: Path, *, seed: int = 0, progress: Callable[[int, int], None] | None = None,
             final_dir: Path | None = None) -> DemoResult:
    """Run the demo into ``outdir`` (an existing, empty folder; the CLI passes a staging folder).

    Parameters
    ----------
    outdir : Path
    final_dir : Path, optional
        Where ``outdir`` is moved when the demo is done (the CLI's ``--out``): the report names the
        demo's input files there.
    seed : int
        Seed of the scan (scanner pose, noise, outliers) and of the renderer-check scene.
    progress : callable, optional
        ``progress(done, total)`` over the demo's steps.
    """
    import json
    import time

    from asbuilt.compare import Tolerance
    from asbuilt.io import atomic_write_text, read_cad, write_point_cloud
    from asbuilt.pipelines.inspect import inspect_scan, write_inspection
    from asbuilt.report import render_page
    from asbuilt.synth.scan import LABEL_PART, scan_cad

    start = time.perf_counter()
    steps = 4

    def tick(done: int) -> None:
        if progress is not None:
            progress(done, steps)

    inputs = outdir / "inputs"
    inputs.mkdir()
    step, defects = _demo_part(inputs)
    # the scan is cast on a tessellation 20x finer than the inspection's, so that its points lie on
    # the true surface to 0.5 µm and the truth is the designed defects
    fine = read_cad(step, chordal_tolerance_mm=0.0005).mesh
    scan = scan_cad(fine, bumps=defects, noise_mm=DEMO_NOISE_MM, spacing_mm=0.35, views=4, outlier_fraction=0.02,
                    clutter=True, rng=seed)
    write_point_cloud(inputs / "scan.ply", scan.cloud())
    atomic_write_text(inputs / "truth.json", json.dumps(scan.truth(), indent=1) + "\n")
    tick(1)

    inspection = inspect_scan(inputs / "scan.ply", step, tolerance=Tolerance.symmetric(DEMO_TOLERANCE_MM), rng=seed)
    if final_dir is not None:
        inspection = _inputs_named_in(inspection, outdir, final_dir)
    write_inspection(outdir, inspection)
    tick(2)

    report = inspection.report
    found = Rigid3.from_matrix(report.alignment.scan_to_cad)
    pose_error = float(np.linalg.norm(found.apply(scan.points_mm) - scan.cad_from_scan.apply(scan.points_mm),
                                      axis=1).max())
    part = (scan.label == LABEL_PART) & ~scan.near_edge & np.isfinite(inspection.deviation_mm)
    error = np.abs(inspection.deviation_mm[part] - scan.true_deviation_mm[part])
    true_cad = scan.cad_from_scan.apply(scan.points_mm)
    rows = []
    for bump in defects:
        sign = 1.0 if bump.height_mm > 0 else -1.0
        rows.append({
            "kind": "bump" if sign > 0 else "dent", "center_mm": list(bump.center_mm), "radius_mm": bump.radius_mm,
            "true_mm": bump.height_mm,
            "measured_mm": _peak_near(true_cad, inspection.deviation_mm, bump.center_mm, bump.radius_mm / 3.0, sign),
        })
    renderer = _renderer_page(outdir / "renderer", seed=seed)
    tick(3)

    page = render_page(
        "demo.html",
        version=__version__,
        generated=dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        seed=seed, r=report, defects=rows, pose_error_mm=pose_error,
        deviation_error_p99_mm=float(np.percentile(error, 99)), counts=scan.truth()["counts"],
        noise_mm=DEMO_NOISE_MM, tolerance_mm=DEMO_TOLERANCE_MM, renderer=renderer,
    )
    atomic_write_text(outdir / "index.html", page)
    tick(4)
    return DemoResult(outdir / "index.html", report.verdict, rows, pose_error, float(np.percentile(error, 99)),
                      renderer["count"], renderer["median_px"], time.perf_counter() - start)


def _renderer_page(outdir: Path, *, seed: int, size: tuple[int, int] = (1280, 960)) -> dict[str, Any]:
    """Render the ``photo`` dataset into ``outdir/data`` and write ``outdir/index.html``; return the corner check."""
    from asbuilt.io import atomic_write_text, read_image, write_image
    from asbuilt.report import render_page
    from asbuilt.synth import read_truth, write_dataset

    summary = write_dataset("photo", outdir / "data", seed=seed, size=size)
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
        "renderer.html",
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
    return check
