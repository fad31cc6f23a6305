"""Structured light: accuracy on rendered scenes against ground truth, calibration, speed against OpenCV.

    python -m benchmarks.sl_bench            # camera 1920x1200, projector 1280x800 (~10 min on 2 cores)
    python -m benchmarks.sl_bench --quick    # camera 960x600, projector 640x400
    python -m benchmarks.sl_bench --grid-only  # only the source's static-grid method
    python -m benchmarks.sl_bench --speed-only # only the timings
    python -m benchmarks.sl_bench --accuracy-only  # calibration and accuracy, no timings

Scenes (asbuilt.synth projector renderer, ~420 mm from the camera, 150 mm baseline, blur 1 px, Poisson +
read noise, camera gamma 2.2, mild lens distortion on both): a dumbbell of two 25.4 mm spheres 100 mm
apart (VDI/VDE 2634-2 style), the plane (the table), a three-step block, a plate with holes (CAD part).
Accuracy uses the rig's true calibration (decoding + triangulation alone) and, for the dumbbell, the
calibration estimated from five rendered board poses (end to end). Distances to the true surface come
from Open3D's ``RaycastingScene.compute_distance`` on the scene's triangles. Speed runs in fresh
processes (peak memory is each job's own), median of 3, at three camera sizes, from reading the PNG
capture folder to writing the run folder (what ``asbuilt sl reconstruct`` does); OpenCV's
``GrayCodePattern.decode`` runs on the same Gray-code frames (it needs two cameras: the capture is
passed twice and its time halved).
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import print_table, run_job, write_results

FULL = {"camera": (1920, 1200), "projector": (1280, 800)}
QUICK = {"camera": (960, 600), "projector": (640, 400)}
SPEED_SIZES = ((640, 400), (1280, 800), (1920, 1200))
SPEED_TITLE = "Speed (median of 3 fresh processes; reading the PNG folder and writing the run folder included)"
PHASE_STEPS = 8
PERIOD_PX = 16.0


def _rig(camera_size: tuple[int, int], projector_size: tuple[int, int]) -> tuple[Any, Any]:
    from asbuilt.geometry import CameraIntrinsics
    from asbuilt.synth import PinholeCamera

    cam_k = CameraIntrinsics.from_fov(*camera_size, hfov_deg=40.0, dist=(-0.05, 0.02, 0.0, 0.0, 0.0))
    prj_k = CameraIntrinsics.from_fov(*projector_size, hfov_deg=38.0, dist=(0.01, 0.0, 0.0, 0.0))
    target = np.array([0.0, 0.0, 15.0])
    camera = PinholeCamera.look_at(cam_k, [-60.0, -250.0, 330.0], target, up=[0.0, 1.0, 0.0])
    projector = PinholeCamera.look_at(prj_k, [90.0, -250.0, 330.0], target, up=[0.0, 1.0, 0.0])
    return camera, projector


def _step_block() -> Any:
    from asbuilt.frames import Rigid3
    from asbuilt.synth.parts import Part, extrude_profile

    profile = [(0, 0), (90, 0), (90, 10), (60, 10), (60, 20), (30, 20), (30, 30), (0, 30)]
    mesh = extrude_profile(np.asarray(profile, float), height_mm=60.0)
    # the profile's y becomes the height: turn +90 deg about x, centre the block
    pose = Rigid3.from_rotvec([np.pi / 2, 0.0, 0.0], [-45.0, 30.0, 0.0])
    return Part("step_block", mesh.transformed(pose), {"step_heights_mm": [10.0, 20.0, 30.0]})


def _scenes() -> dict[str, Any]:
    from asbuilt.frames import Rigid3
    from asbuilt.synth import Material, Scene, SceneObject, Table, plate_with_holes, sphere

    matte = Material(np.array([0.7, 0.7, 0.7]))
    table = Table(Material(np.array([0.55, 0.55, 0.55])))
    ball = sphere(25.4, subdivisions=6)
    return {
        "dumbbell": Scene((SceneObject.from_part(ball, Rigid3(np.eye(3), np.array([-50.0, 0.0, 0.0])), material=matte,
                                                 object_id=1),
                           SceneObject.from_part(ball, Rigid3(np.eye(3), np.array([50.0, 0.0, 0.0])), material=matte,
                                                 object_id=2)), table=table),
        "plane": Scene((), table=table),
        "step_block": Scene((SceneObject.from_part(_step_block(), material=matte),), table=table),
        "plate": Scene((SceneObject.from_part(plate_with_holes(), Rigid3.from_rotvec([0, 0, 0.3]), material=matte),),
                       table=table),
        "grid_sphere": Scene((SceneObject.from_part(sphere(80.0, subdivisions=6), material=matte),), table=table),
    }


def _render(scene: Any, camera: Any, projector: Any, sequence: Any, seed: int) -> tuple[Any, Any]:
    from asbuilt.scan.structured_light import Capture
    from asbuilt.synth import SensorNoise, prepare_capture

    setup = prepare_capture(scene, camera, projector, supersample=2)
    out = setup.capture(sequence.images(), grayscale=True, blur_sigma_px=1.0, noise=SensorNoise(4000.0, 3.0),
                        gamma=2.2, rng=seed)
    return Capture(sequence, out.images), setup


def _surface_distance(scene: Any, points_world: np.ndarray) -> np.ndarray:
    import open3d as o3d

    rc = o3d.t.geometry.RaycastingScene()
    for obj in scene.objects:
        v = obj.world_from_object.apply(obj.mesh.vertices_mm)
        rc.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(obj.mesh.faces.astype(np.uint32)))
    if scene.table is not None:
        s = 2000.0
        quad = np.array([[-s, -s, 0], [s, -s, 0], [s, s, 0], [-s, s, 0]], np.float32)
        rc.add_triangles(o3d.core.Tensor(quad), o3d.core.Tensor(np.array([[0, 1, 2], [0, 2, 3]], np.uint32)))
    # float32 scene: shift points near the origin already (the scene is centred), error ~1e-5 mm at 100 mm
    return rc.compute_distance(o3d.core.Tensor(points_world.astype(np.float32))).numpy().astype(np.float64)


def _sphere_fit(points: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    from scipy.optimize import least_squares

    A = np.column_stack([2 * points, np.ones(len(points))])
    x = np.linalg.lstsq(A, (points**2).sum(1), rcond=None)[0]
    c0 = x[:3]
    r0 = float(np.sqrt(x[3] + c0 @ c0))
    res = least_squares(lambda p: np.linalg.norm(points - p[:3], axis=1) - p[3], np.r_[c0, r0])
    resid = np.linalg.norm(points - res.x[:3], axis=1) - res.x[3]
    return res.x[:3], float(res.x[3]), resid


def _robust_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    c, r, resid = _sphere_fit(points)
    keep = np.abs(resid) < 3.0 * 1.4826 * np.median(np.abs(resid))
    c, r, _ = _sphere_fit(points[keep])
    return c, r


def _plane_height(points: np.ndarray) -> float:
    """Median z of points (they lie on a horizontal face)."""
    return float(np.median(points[:, 2]))


def _accuracy(name: str, scene: Any, result: Any, camera: Any, truth: Any) -> dict[str, Any]:
    cloud = result.cloud
    world = camera.cam_from_world.inverse().apply(cloud.points_mm)
    d = _surface_distance(scene, world)
    row: dict[str, Any] = {
        "scene": name, "points": len(cloud), "coverage": result.report.coverage,
        "rms_mm": float(np.sqrt(np.mean(d**2))), "median_mm": float(np.median(d)),
        "p95_mm": float(np.percentile(d, 95)), "p99_mm": float(np.percentile(d, 99)),
        "share_over_0.5mm": float(np.mean(d > 0.5)),
        "rms_trim1_mm": float(np.sqrt(np.mean(np.sort(d**2)[: int(0.99 * len(d))]))),
    }
    px = cloud.fields["pixel_x"].astype(int)
    py = cloud.fields["pixel_y"].astype(int)
    oid = np.asarray(truth.object_id)[py, px]
    if name == "dumbbell":
        centres, diam = [], []
        for k in (1, 2):
            c, r = _robust_sphere(world[oid == k])
            centres.append(c)
            diam.append(2 * r)
        true_d = 25.4
        spacing = float(np.linalg.norm(centres[0] - centres[1]))
        row.update(sphere_diameter_error_mm=float(max(abs(x - true_d) for x in diam)),
                   spacing_error_mm=abs(spacing - 100.0))
    if name == "step_block":
        normals = np.asarray(truth.normals_world)[py, px]
        up = (oid == 1) & (normals[:, 2] > 0.99)
        heights = []
        for level in (10.0, 20.0, 30.0):
            sel = up & (np.abs(world[:, 2] - level) < 2.0)
            heights.append(_plane_height(world[sel]) if sel.sum() > 50 else float("nan"))
        row["step_height_errors_mm"] = [h - lv for h, lv in zip(heights, (10.0, 20.0, 30.0), strict=True)]
        row["step_relative_error"] = float(np.nanmax([abs(h - lv) / lv for h, lv in
                                                      zip(heights, (10.0, 20.0, 30.0), strict=True)]))
    return row


def _board_calibration(camera: Any, projector: Any, sequence: Any) -> tuple[Any, dict[str, Any]]:
    from asbuilt.calibrate.board import BoardSpec
    from asbuilt.frames import Rigid3
    from asbuilt.scan.structured_light.calibrate import calibrate_procam
    from asbuilt.synth import Checkerboard, Material, Scene, SceneObject, box

    plate = box(220.0, 170.0, 3.0)
    board = Checkerboard((10, 8), 18.0, Rigid3(np.eye(3), np.array([0.0, 0.0, 3.0])), parent_id=1)
    poses = ((0.35, 0.0, 0.1), (-0.3, 0.25, -0.1), (0.1, -0.4, 0.3), (-0.2, -0.2, -0.35), (0.3, 0.35, 0.0))
    captures = []
    for i, rv in enumerate(poses):
        scene = Scene((SceneObject.from_part(plate, Rigid3.from_rotvec(rv, [0.0, 0.0, 5.0]),
                                             material=Material(np.array([0.5, 0.5, 0.5]))),),
                      table=None, markers=(board,))
        cap, _ = _render(scene, camera, projector, sequence, 100 + i)
        captures.append(cap)
    t = time.perf_counter()
    calib = calibrate_procam(captures, BoardSpec.parse("checker:10x8:18"))
    seconds = time.perf_counter() - t
    truth = projector.cam_from_world @ camera.cam_from_world.inverse()
    base = float(np.linalg.norm(truth.inverse().translation_mm))
    row = {"views": len(poses), "camera_rms_px": calib.rms_px["camera"], "projector_rms_px": calib.rms_px["projector"],
           "stereo_rms_px": calib.rms_px["stereo"], "baseline_mm": calib.baseline_mm, "true_baseline_mm": base,
           "baseline_error_pct": 100 * abs(calib.baseline_mm - base) / base,
           "camera_f_error_pct": float(100 * np.max(np.abs(calib.camera.K[[0, 1], [0, 1]] / camera.intrinsics.K[0, 0]
                                                         - 1))),
           "projector_f_error_pct": float(100 * np.max(np.abs(calib.projector.K[[0, 1], [0, 1]]
                                                            / projector.intrinsics.K[0, 0] - 1))),
           "rotation_error_deg": float(np.degrees((calib.projector_from_camera @ truth.inverse()).angle_rad)),
           "seconds": seconds}
    return calib, row


def _grid_method(name: str, scene: Any, camera: Any, projector: Any, calib: Any, sizes: dict[str, Any]
                 ) -> dict[str, Any] | None:
    """The source's static grid on the same scene: relative size errors (step heights, sphere diameter)."""
    from asbuilt.errors import AsbuiltError
    from asbuilt.scan.structured_light import make_patterns
    from asbuilt.scan.structured_light.grid import scan_grid

    if name not in ("step_block", "plate", "grid_sphere"):
        return None
    grid_px = max(8, sizes["projector"][0] // 64)
    seq = make_patterns("grid", *sizes["projector"], grid_px=grid_px)
    cap, setup = _render(scene, camera, projector, seq, 60)
    try:
        g = scan_grid(cap, calib)
    except AsbuiltError as exc:
        return {"method": "static grid", "scene": name, "points": 0, "error": str(exc)}
    world = camera.cam_from_world.inverse().apply(g.points_mm)
    d = _surface_distance(scene, world)
    row: dict[str, Any] = {"method": "static grid", "scene": name, "points": len(world),
                           "corners_found": g.corners_found, "rms_mm": float(np.sqrt(np.mean(d**2))),
                           "median_mm": float(np.median(d)), "p95_mm": float(np.percentile(d, 95)),
                           "p99_mm": float(np.percentile(d, 99))}
    px = np.clip(np.rint(g.camera_px).astype(int), 0, [camera.width - 1, camera.height - 1])
    oid = np.asarray(setup.truth.object_id)[px[:, 1], px[:, 0]]
    if name == "step_block":
        errors = []
        for level in (10.0, 20.0, 30.0):
            sel = (oid == 1) & (np.abs(world[:, 2] - level) < 2.0)
            if sel.sum() >= 3:
                errors.append(abs(_plane_height(world[sel]) - level) / level)
        row["relative_size_error"] = float(max(errors)) if errors else float("nan")
        row["step_levels_measured"] = len(errors)
    elif name == "plate":
        sel = (oid == 1) & (np.abs(world[:, 2] - 6.0) < 2.0)
        if sel.sum() >= 3:
            row["relative_size_error"] = abs(_plane_height(world[sel]) - 6.0) / 6.0
    elif name == "grid_sphere":
        sel = oid == 1
        if sel.sum() >= 10:
            _, r = _robust_sphere(world[sel])
            row["relative_size_error"] = abs(2 * r - 80.0) / 80.0
            row["sphere_diameter_error_mm"] = abs(2 * r - 80.0)
    return row


# ------------------------------------------------------------------------------------------ jobs (child processes)

def _vmhwm_mb() -> float:
    """This process's own peak resident memory (``VmHWM``: reset at exec, unlike ``ru_maxrss``, which
    keeps the forked parent's pages when the parent is large)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return float(line.split()[1]) / 1024.0
    return float("nan")


def _job_reconstruct(folder: str, calib: str) -> None:
    """``asbuilt sl reconstruct`` without the CLI: read, reconstruct and write the run folder."""
    from asbuilt.pipelines.sl import reconstruct_folder, write_reconstruction

    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        result = reconstruct_folder(folder, calib)
        written = time.perf_counter()
        write_reconstruction(Path(out), result)
        end = time.perf_counter()
    timings = {**result.report.timings_s, "writing": end - written}
    print(json.dumps({"seconds": end - start, "timings": timings, "points": len(result.cloud),
                      "peak_mb": _vmhwm_mb()}))


def _gray_only(folder: str) -> Any:
    from dataclasses import replace

    from asbuilt.scan.structured_light import Capture, load_capture

    capture = load_capture(folder)
    keep = [i for i, e in enumerate(capture.sequence.entries) if e.role != "phase"]
    seq = replace(capture.sequence, entries=tuple(capture.sequence.entries[i] for i in keep))
    return Capture(seq, tuple(capture.images[i] for i in keep))


def _job_decode(engine: str, folder: str) -> None:
    import cv2

    from asbuilt.scan.structured_light import DecodeOptions, decode_capture

    cap = _gray_only(folder)
    seq = cap.sequence
    if engine == "asbuilt":
        start = time.perf_counter()
        d = decode_capture(cap, DecodeOptions(min_contrast=10 / 255, min_bit_margin=0.0))
        seconds = time.perf_counter() - start
        print(json.dumps({"seconds": seconds, "valid": int(d.valid.sum())}))
        return
    gray = [cap.images[i] for i in range(len(seq)) if seq.entries[i].role in ("gray", "gray_inverse")]
    white, black = cap.image("white"), cap.image("black")
    pattern = cv2.structured_light.GrayCodePattern.create(seq.width, seq.height)
    pattern.setBlackThreshold(10)
    pattern.setWhiteThreshold(0)
    start = time.perf_counter()
    ok, _ = pattern.decode([gray, gray], blackImages=[black, black], whiteImages=[white, white],
                           flags=cv2.structured_light.DECODE_3D_UNDERWORLD)
    seconds = (time.perf_counter() - start) / 2.0  # two (identical) cameras decoded
    print(json.dumps({"seconds": seconds, "ok": bool(ok)}))


def _agreement(folder: str, samples: int = 20000) -> dict[str, Any]:
    """Our Gray-only decoding against OpenCV's ``getProjPixel`` on random pixels (same thresholds)."""
    import cv2

    from asbuilt.scan.structured_light import DecodeOptions, decode_capture

    cap = _gray_only(folder)
    seq = cap.sequence
    d = decode_capture(cap, DecodeOptions(min_contrast=10 / 255, min_bit_margin=0.0))
    gray = [cap.images[i] for i in range(len(seq)) if seq.entries[i].role in ("gray", "gray_inverse")]
    white, black = cap.image("white").astype(int), cap.image("black").astype(int)
    pattern = cv2.structured_light.GrayCodePattern.create(seq.width, seq.height)
    pattern.setWhiteThreshold(0)
    rng = np.random.default_rng(0)
    h, w = white.shape
    ys, xs = rng.integers(0, h, samples), rng.integers(0, w, samples)
    cv_valid = np.zeros(samples, bool)
    cv_xy = np.zeros((samples, 2))
    for k, (x, y) in enumerate(zip(xs, ys, strict=True)):
        if white[y, x] - black[y, x] <= 10:
            continue
        err, pix = pattern.getProjPixel(gray, int(x), int(y))
        if not err:
            cv_valid[k] = True
            cv_xy[k] = pix
    ours_valid = d.valid[ys, xs]
    both = ours_valid & cv_valid
    same = (d.projector_x[ys, xs][both] == cv_xy[both, 0]) & (d.projector_y[ys, xs][both] == cv_xy[both, 1])
    return {"samples": samples, "opencv_valid": int(cv_valid.sum()), "asbuilt_valid": int(ours_valid.sum()),
            "both_valid": int(both.sum()), "same_projector_pixel": float(same.mean()) if both.any() else None}


# ---------------------------------------------------------------------------------------------------- main

def _speed(sizes: dict[str, Any], seq: Any, quick: bool) -> tuple[list[dict[str, Any]], dict[str, Any] | None]:
    """Reconstruction time at three camera sizes in fresh processes; Gray-code decoding against OpenCV."""
    from asbuilt.pipelines.sl import write_calibration
    from asbuilt.scan.structured_light.triangulate import ProCamCalibration

    speed: list[dict[str, Any]] = []
    agreement = None
    with tempfile.TemporaryDirectory() as tmp:
        scene = _scenes()["dumbbell"]
        for size in SPEED_SIZES if not quick else SPEED_SIZES[:2]:
            cam_s, prj_s = _rig(size, sizes["projector"])
            folder = Path(tmp) / f"cap_{size[0]}"
            # only the folder is kept: the render (~0.5 GB at 2 MP) is freed before the timed jobs
            _write_folder(folder, _render(scene, cam_s, prj_s, seq, 7)[0])
            calib_path = Path(tmp) / f"calib_{size[0]}.json"
            write_calibration(calib_path, ProCamCalibration(cam_s.intrinsics, prj_s.intrinsics,
                                                            prj_s.cam_from_world @ cam_s.cam_from_world.inverse()))
            runs = [run_job("benchmarks.sl_bench", ["--job", "reconstruct", str(folder), str(calib_path)])
                    for _ in range(3)]
            ours = [run_job("benchmarks.sl_bench", ["--job", "decode", "asbuilt", str(folder)]) for _ in range(3)]
            cv = [run_job("benchmarks.sl_bench", ["--job", "decode", "opencv", str(folder)]) for _ in range(3)]
            median = float(np.median([r["seconds"] for r in runs]))
            steps = {k: float(np.median([r["timings"][k] for r in runs])) for k in runs[0]["timings"]}
            ours_s = float(np.median([r["seconds"] for r in ours]))
            cv_s = float(np.median([r["seconds"] for r in cv]))
            speed.append({"camera": f"{size[0]}x{size[1]}", "megapixels": size[0] * size[1] / 1e6,
                          "images": len(seq), "reconstruct_s": median, **{f"{k}_s": v for k, v in steps.items()},
                          "peak_mb": max(r["peak_mb"] for r in runs), "points": runs[0]["points"],
                          "gray_decode_s": ours_s, "opencv_gray_decode_s": cv_s, "opencv_over_asbuilt": cv_s / ours_s})
            if size == SPEED_SIZES[1]:
                agreement = _agreement(str(folder))
    return speed, agreement


def _write_folder(folder: Path, capture: Any) -> None:
    from asbuilt.io import write_image

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "patterns.json").write_text(json.dumps(capture.sequence.to_manifest()))
    for entry, image in zip(capture.sequence.entries, capture.images, strict=True):
        write_image(folder / entry.capture, image)


def main(quick: bool = False, grid_only: bool = False, speed_only: bool = False, accuracy_only: bool = False) -> None:
    from asbuilt.pipelines.sl import reconstruct
    from asbuilt.scan.structured_light import make_patterns
    from asbuilt.scan.structured_light.triangulate import ProCamCalibration

    sizes = QUICK if quick else FULL
    camera, projector = _rig(sizes["camera"], sizes["projector"])
    seq = make_patterns("graycode+phase", *sizes["projector"], phase_steps=PHASE_STEPS, phase_periods_px=(PERIOD_PX,))
    seq_gray = make_patterns("graycode", *sizes["projector"])
    truth_calib = ProCamCalibration(camera.intrinsics, projector.intrinsics,
                                    projector.cam_from_world @ camera.cam_from_world.inverse())
    if speed_only:
        speed, agreement = _speed(sizes, seq, quick)
        path = write_results("sl_speed" + ("_quick" if quick else ""), speed, summary={"phase_steps": PHASE_STEPS})
        print_table(SPEED_TITLE, speed,
                    ["camera", "images", "reconstruct_s", "reading_s", "decoding_s", "triangulation_s",
                     "filtering_s", "meshing_s", "writing_s", "peak_mb", "gray_decode_s",
                     "opencv_gray_decode_s", "opencv_over_asbuilt"])
        print(f"\nOpenCV agreement: {agreement}\nwrote {path}")
        return
    if grid_only:
        estimated, calib_row = truth_calib, {}
    else:
        print("calibrating from rendered board views ...", flush=True)
        estimated, calib_row = _board_calibration(camera, projector, seq)
    accuracy = []
    for i, (name, scene) in enumerate(_scenes().items()):
        print(f"rendering {name} ...", flush=True)
        if name == "grid_sphere" or grid_only:
            row = _grid_method(name, scene, camera, projector, truth_calib, sizes)
            if row is not None:
                accuracy.append(row)
            continue
        cap, setup = _render(scene, camera, projector, seq, i)
        for method, calib in (("graycode+phase", truth_calib), ("graycode+phase, estimated calibration", estimated)):
            if method.endswith("estimated calibration") and name != "dumbbell":
                continue
            result = reconstruct(cap, calib)
            accuracy.append({"method": method, **_accuracy(name, scene, result, camera, setup.truth)})
        if name == "dumbbell":
            gcap, gsetup = _render(scene, camera, projector, seq_gray, 50)
            result = reconstruct(gcap, truth_calib)
            accuracy.append({"method": "graycode (integer)", **_accuracy(name, scene, result, camera, gsetup.truth)})
        row = _grid_method(name, scene, camera, projector, truth_calib, sizes)
        if row is not None:
            accuracy.append(row)
    speed, agreement = ([], None) if grid_only or accuracy_only else _speed(sizes, seq, quick)
    summary = {"camera": list(sizes["camera"]), "projector": list(sizes["projector"]), "phase_steps": PHASE_STEPS,
               "period_px": PERIOD_PX, "calibration": calib_row, "opencv_agreement": agreement,
               "targets": {"rms_mm": 0.05, "sphere_diameter_mm": 0.05, "spacing_mm": 0.1, "grid_relative": 0.01,
                           "calibration_rms_px": 0.1, "baseline_pct": 0.1, "reconstruct_2mp_s": 5.0}}
    name = ("sl_quick" if quick else "sl") + ("_grid" if grid_only else "_accuracy" if accuracy_only else "")
    path = write_results(name, accuracy + speed, summary=summary)
    print_table("Calibration from 5 rendered board views", [calib_row],
                ["views", "camera_rms_px", "projector_rms_px", "stereo_rms_px", "baseline_error_pct",
                 "camera_f_error_pct", "projector_f_error_pct", "rotation_error_deg"])
    print_table("Accuracy against the true surface (mm)", accuracy,
                ["method", "scene", "points", "rms_mm", "rms_trim1_mm", "median_mm", "p95_mm", "p99_mm",
                 "sphere_diameter_error_mm", "spacing_error_mm", "step_relative_error", "relative_size_error"])
    if speed:
        print_table(SPEED_TITLE, speed,
                    ["camera", "images", "reconstruct_s", "reading_s", "decoding_s", "triangulation_s", "filtering_s",
                     "meshing_s", "writing_s", "peak_mb", "gray_decode_s", "opencv_gray_decode_s",
                     "opencv_over_asbuilt"])
    if agreement:
        print(f"\nGray-code decoding vs OpenCV getProjPixel on {agreement['samples']} random pixels: "
              f"valid {agreement['asbuilt_valid']} (asbuilt) / {agreement['opencv_valid']} (OpenCV), "
              f"same projector pixel on {100 * (agreement['same_projector_pixel'] or 0):.2f} % of the common ones")
    print(f"\nwrote {path}")


if __name__ == "__main__":
    if len(sys.argv) >= 2 and sys.argv[1] == "--job":
        if sys.argv[2] == "reconstruct":
            _job_reconstruct(sys.argv[3], sys.argv[4])
        else:
            _job_decode(sys.argv[3], sys.argv[4])
    else:
        main(quick="--quick" in sys.argv, grid_only="--grid-only" in sys.argv, speed_only="--speed-only" in sys.argv,
             accuracy_only="--accuracy-only" in sys.argv)
