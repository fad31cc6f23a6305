"""Scan-vs-CAD inspection against ground truth, beside a baseline written directly on Open3D.

    python -m benchmarks.inspect_bench            # everything; JSON in benchmarks/results/inspect.json
    python -m benchmarks.inspect_bench trials     # only the random-pose trials
    python -m benchmarks.inspect_bench speed      # only the 1M-point speed curve
    python -m benchmarks.inspect_bench bunny      # only the Stanford bunny scans

**Trials.** 50 synthetic scans (:func:`asbuilt.synth.scan.scan_cad`) of seven parts — a box and a
cylinder (symmetric), an L bracket, a plate with holes, a slotted bar (meshes), a block with two
bores built with build123d and the NIST FTC 06 part (STEP, exact B-rep) — each in a random scanner
pose, on a table with a box beside it, with stray points. Seeds 0–2 of each part are noiseless
with a bump; the others add range noise (0.01–0.05 mm), a dent, shrinkage or warp, and 2–30 %
outliers. For each trial: the pose error (largest displacement of a part point between the found
and the true pose; symmetric parts are judged on deviations only), the per-point deviation error
|measured − true| (p99 over the part points kept, the points next to sharp CAD edges left out, see
``asbuilt.synth.scan``), the share of part points kept and of the rest excluded, and the time.
A trial succeeds when its p99 error is within 0.005 mm (noiseless) or 3 noise sigmas (noisy). For
scans with a global defect (warp, shrinkage) the error is judged after removing the deviation field
of the small rigid motion between the design pose and the best fit (see ``_evaluate``); both
numbers are in the results.

The scans of STEP parts are cast on a tessellation much finer than the inspection's (0.0005 mm
chord for the block, 0.002 mm for the NIST part), so the truth is off the exact surface by at most
that much.

**Baseline.** The same scans through the usual Open3D glue code: RANSAC plane removal, statistical
outlier removal, largest DBSCAN cluster, FPFH + RANSAC global registration, point-to-plane ICP
with a Tukey loss against points sampled on the CAD, and ``RaycastingScene.compute_signed_distance``.

**Speed.** ``asbuilt inspect`` end to end (engine imports, reading the PLY and the nominal, every
stage, writing the run folder), in a fresh process each (peak memory), median of three, on scans of
the NIST FTC 06 part of 250k, 500k and 1M points (within 3 %), against its STEP (exact B-rep
distances; 114k triangles at 0.01 mm chord) read afresh (``ASBUILT_CACHE_DIR=off``) and with its
tessellation taken from the cache a first, untimed run filled (``STEP cached``: a station inspecting
parts against one CAD), and against that tessellation written as a binary STL (a 114k-triangle mesh
nominal: no OCCT import, reading or B-rep refinement).

**Bunny.** Each real Stanford range scan registered to ``bun_zipper.ply`` by ``align_scan_to_cad``
(scaled to mm) from its raw frame; the pose error against ``bun.conf``.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import print_table, run_job, write_results

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
NIST_STEP = DATA / "cad-nist-pmi-step" / "nist_ftc_06_asme1_rd.stp"
BUNNY = DATA / "range-stanford-bunny" / "bunny"
PARTS = ["box", "cylinder", "l_bracket", "plate_with_holes", "slotted_bar", "block_step", "nist_ftc_06"]
SYMMETRIC = {"box", "cylinder"}
TRIALS_PER_PART = {"nist_ftc_06": 5}
DEFAULT_TRIALS = 7  # 5 mesh parts x 7 + block 10 + NIST 5 = 50
SPEED_REPEATS = 3


# --------------------------------------------------------------------------- the parts and their scans

def _nominal(name: str, folder: Path) -> tuple[Path, Any]:
    """Write the part's nominal file; return it and the mesh the scans are cast on."""
    from asbuilt import synth
    from asbuilt.io import read_cad, write_mesh, write_step

    if name in ("box", "cylinder", "l_bracket", "plate_with_holes", "slotted_bar"):
        part = {"box": lambda: synth.box(80.0, 50.0, 30.0), "cylinder": lambda: synth.cylinder(40.0, 30.0),
                "l_bracket": synth.l_bracket, "plate_with_holes": synth.plate_with_holes,
                "slotted_bar": synth.slotted_bar}[name]()
        path = folder / f"{name}.stl"
        write_mesh(path, part.mesh)
        return path, part.mesh
    if name == "block_step":
        from build123d import Box, Cylinder, Pos

        solid = Pos(0, 0, 10) * (Box(80, 50, 20) - Pos(20, 0, 0) * Cylinder(8, 20) - Pos(-25, 12, 0) * Cylinder(4, 20))
        path = folder / "block.step"
        write_step(path, solid)
        return path, read_cad(path, chordal_tolerance_mm=0.0005).mesh
    return NIST_STEP, read_cad(NIST_STEP, chordal_tolerance_mm=0.002).mesh


def _scenario(name: str, seed: int, mesh: Any) -> dict[str, Any]:
    """The defects and disturbances of one trial (deterministic in ``seed``)."""
    from asbuilt.synth.scan import Bump

    gen = np.random.default_rng([PARTS.index(name), seed])
    v = np.asarray(mesh.vertices_mm)
    low, high = v.min(axis=0), v.max(axis=0)
    extent = high - low
    top = np.array([low[0] + extent[0] * gen.uniform(0.3, 0.7), low[1] + extent[1] * gen.uniform(0.3, 0.7), high[2]])
    size = 0.08 * float(max(extent[:2]))
    bumps = [Bump(tuple(top), size, float(gen.uniform(0.1, 0.4)))]
    noiseless = seed < 3
    options: dict[str, Any] = {"bumps": bumps, "noise_mm": 0.0, "outlier_fraction": 0.02, "clutter": True,
                               "spacing_mm": float(np.linalg.norm(extent)) / 220.0, "views": 4}
    if not noiseless:
        side = np.array([(low[0] + high[0]) / 2.0, low[1], low[2] + 0.5 * extent[2]])
        bumps.append(Bump(tuple(side), 0.6 * size, -float(gen.uniform(0.1, 0.3))))
        options.update(noise_mm=float(gen.choice([0.01, 0.02, 0.05])),
                       outlier_fraction=float(gen.choice([0.02, 0.1, 0.3])))
        if seed % 2:
            options["shrinkage"] = 0.001
        else:
            options["warp_mm"] = 0.1
    return options


def _evaluate(scan: Any, found_cad_from_scan: np.ndarray, deviation: np.ndarray, bound: float,
              global_defect: bool = False) -> dict[str, Any]:
    from asbuilt.synth.scan import LABEL_PART

    part = scan.label == LABEL_PART
    true_pose = scan.cad_from_scan.as_matrix()
    p = np.column_stack([scan.points_mm[part], np.ones(part.sum())])
    pose_error = float(np.linalg.norm((p @ found_cad_from_scan.T - p @ true_pose.T)[:, :3], axis=1).max())
    rel = found_cad_from_scan[:3, :3] @ true_pose[:3, :3].T
    angle = math.degrees(math.acos(float(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0))))
    measured = part & np.isfinite(deviation) & ~scan.near_edge
    difference = deviation[measured] - scan.true_deviation_mm[measured]
    error = np.abs(difference)
    p99 = float(np.percentile(error, 99)) if error.size else float("inf")
    rigid_p99 = p99
    if global_defect and error.size > 6:
        # A best fit absorbs the rigid part of a warp (and shifts a shrunk part that is seen from one
        # side only), so the designed deviations, given in the design pose, differ from any best-fit
        # measurement by the deviation field of a small rigid motion: n . (w x p + t). That field is
        # fitted (least squares, 6 parameters) and removed; what remains is the measurement error.
        p_cad = (np.column_stack([scan.points_mm[measured], np.ones(measured.sum())]) @ true_pose.T)[:, :3]
        n = scan.true_normal[measured]
        J = np.column_stack([np.cross(p_cad - p_cad.mean(axis=0), n), n])
        motion, *_ = np.linalg.lstsq(J, difference, rcond=None)
        rigid_p99 = float(np.percentile(np.abs(difference - J @ motion), 99))
    kept = np.isfinite(deviation)
    # the reported minimum and maximum (and so the verdict) against the part's true ones: a few stray
    # points kept near the surface move them while the p99 above does not see them
    truth = scan.true_deviation_mm[part & np.isfinite(scan.true_deviation_mm)]
    range_error = float(max(abs(deviation[kept].max() - truth.max()), abs(deviation[kept].min() - truth.min()))) \
        if kept.any() and truth.size else float("inf")
    return {"pose_error_mm": pose_error, "rotation_error_deg": angle, "dev_error_p99_mm": p99,
            "dev_error_p99_after_rigid_mm": rigid_p99, "success": bool(rigid_p99 <= bound),
            "range_error_mm": range_error, "part_kept_pct": 100.0 * float(kept[part].mean()),
            "clutter_excluded_pct": 100.0 * float((~kept[~part]).mean())}


# --------------------------------------------------------------------------- the Open3D baseline

def _open3d_baseline(points: np.ndarray, mesh: Any, rng: int) -> tuple[np.ndarray, np.ndarray]:
    """The usual Open3D glue code; returns (cad_from_scan 4x4, signed deviation per input point, NaN if dropped)."""
    import open3d as o3d

    o3d.utility.random.seed(rng)
    reg = o3d.pipelines.registration
    diagonal = float(np.linalg.norm(np.ptp(mesh.vertices_mm, axis=0)))
    voxel = diagonal / 40.0
    index = np.arange(len(points))
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(points)))
    spacing = float(np.median(np.asarray(pcd.compute_nearest_neighbor_distance())))
    _, plane = pcd.segment_plane(distance_threshold=3.0 * spacing, ransac_n=3, num_iterations=1000)
    rest = np.setdiff1d(np.arange(len(points)), np.asarray(plane))
    pcd, index = pcd.select_by_index(rest), index[rest]
    pcd, kept = pcd.remove_statistical_outlier(nb_neighbors=20, std_ratio=3.0)
    index = index[np.asarray(kept)]
    labels = np.asarray(pcd.cluster_dbscan(eps=5.0 * spacing, min_points=10))
    if labels.max(initial=-1) >= 0:
        largest = np.argmax(np.bincount(labels[labels >= 0]))
        pcd, index = pcd.select_by_index(np.flatnonzero(labels == largest)), index[labels == largest]

    legacy = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.array(mesh.vertices_mm)),
                                       o3d.utility.Vector3iVector(np.array(mesh.faces, dtype=np.int32)))
    legacy.compute_triangle_normals()
    target = legacy.sample_points_uniformly(50_000, use_triangle_normal=True)

    def features(cloud: Any) -> tuple[Any, Any]:
        down = cloud.voxel_down_sample(voxel)
        down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
        return down, reg.compute_fpfh_feature(down, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel,
                                                                                         max_nn=100))

    src, src_f = features(pcd)
    dst, dst_f = features(target)
    coarse = reg.registration_ransac_based_on_feature_matching(
        src, dst, src_f, dst_f, False, 1.5 * voxel, reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(1.5 * voxel)],
        reg.RANSACConvergenceCriteria(1_000_000, 0.999))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * spacing, max_nn=30))
    fine = reg.registration_icp(
        pcd, target, 2.0 * voxel, coarse.transformation,
        reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=0.5 * voxel)),
        reg.ICPConvergenceCriteria(max_iteration=100, relative_fitness=1e-9, relative_rmse=1e-9))
    fine = reg.registration_icp(
        pcd, target, 0.2 * voxel, fine.transformation,
        reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=0.05 * voxel)),
        reg.ICPConvergenceCriteria(max_iteration=100, relative_fitness=1e-9, relative_rmse=1e-9))
    pose = np.asarray(fine.transformation)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(legacy))
    moved = (np.column_stack([points[index], np.ones(len(index))]) @ pose.T)[:, :3]
    deviation = np.full(len(points), np.nan)
    deviation[index] = scene.compute_signed_distance(o3d.core.Tensor(moved.astype(np.float32))).numpy()
    return pose, deviation


# --------------------------------------------------------------------------- trials

def _trials() -> list[dict[str, Any]]:
    from asbuilt.compare import Tolerance
    from asbuilt.io import write_point_cloud
    from asbuilt.pipelines.inspect import inspect_scan
    from asbuilt.synth.scan import scan_cad

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for name in PARTS:
            nominal, mesh = _nominal(name, folder)
            for seed in range(TRIALS_PER_PART.get(name, DEFAULT_TRIALS if name != "block_step" else 10)):
                options = _scenario(name, seed, mesh)
                scan = scan_cad(mesh, rng=seed, **options)
                bound = 0.005 if options["noise_mm"] == 0 else 3.0 * options["noise_mm"]
                global_defect = bool(options.get("shrinkage") or options.get("warp_mm"))
                scan_path = folder / "scan.ply"
                write_point_cloud(scan_path, scan.cloud())
                start = time.perf_counter()
                try:
                    result = inspect_scan(scan_path, nominal, tolerance=Tolerance.symmetric(0.1), rng=seed)
                    ours = _evaluate(scan, np.asarray(result.report.alignment.scan_to_cad), result.deviation_mm, bound,
                                     global_defect)
                    ours["ambiguous"] = result.report.alignment.ambiguous
                except Exception as exc:  # a failed trial is a result, not a crash of the benchmark
                    ours = {"success": False, "error": f"{type(exc).__name__}: {exc}"}
                ours["seconds"] = time.perf_counter() - start
                start = time.perf_counter()
                try:
                    pose, deviation = _open3d_baseline(scan.points_mm, mesh, seed)
                    base = _evaluate(scan, pose, deviation, bound, global_defect)
                except Exception as exc:
                    base = {"success": False, "error": f"{type(exc).__name__}: {exc}"}
                base["seconds"] = time.perf_counter() - start
                row = {"part": name, "seed": seed, "points": len(scan.points_mm), "noise_mm": options["noise_mm"],
                       "outliers": options["outlier_fraction"], "bound_mm": bound, "global_defect": global_defect,
                       **{f"asbuilt_{k}": v for k, v in ours.items()}, **{f"open3d_{k}": v for k, v in base.items()}}
                rows.append(row)
                p99_ours = ours.get("dev_error_p99_after_rigid_mm", float("nan"))
                print(f"  {name} seed {seed}: asbuilt p99 {p99_ours:.4f} mm, min/max off by "
                      f"{ours.get('range_error_mm', float('nan')):.3f} mm "
                      f"({'ok' if ours['success'] else 'FAIL'}, bound {bound:.3f}), open3d p99 "
                      f"{base.get('dev_error_p99_after_rigid_mm', float('nan')):.4f} mm, {ours['seconds']:.1f} s vs "
                      f"{base['seconds']:.1f} s", flush=True)
    return rows


def _trial_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    def med(key: str, subset: list[dict[str, Any]]) -> float | None:
        values = [r[key] for r in subset if key in r and math.isfinite(r[key])]
        return statistics.median(values) if values else None

    out: dict[str, Any] = {"trials": len(rows)}
    for who in ("asbuilt", "open3d"):
        noiseless = [r for r in rows if r["noise_mm"] == 0]
        noisy = [r for r in rows if r["noise_mm"] > 0]
        asym = [r for r in noiseless if r["part"] not in SYMMETRIC]
        out[who] = {
            "success_pct": 100.0 * sum(r[f"{who}_success"] for r in rows) / len(rows),
            "noiseless_dev_error_p99_median_mm": med(f"{who}_dev_error_p99_mm", noiseless),
            "noiseless_dev_error_p99_worst_mm": max((r.get(f"{who}_dev_error_p99_mm", math.inf) for r in noiseless),
                                                    default=None),
            "noiseless_pose_error_median_mm": med(f"{who}_pose_error_mm", asym),
            "noiseless_rotation_error_median_deg": med(f"{who}_rotation_error_deg", asym),
            "noisy_error_over_sigma_median": statistics.median(
                [r[f"{who}_dev_error_p99_after_rigid_mm"] / r["noise_mm"] for r in noisy
                 if f"{who}_dev_error_p99_after_rigid_mm" in r]
            ) if noisy else None,
            "range_error_median_mm": med(f"{who}_range_error_mm", rows),
            "range_error_worst_mm": max((r.get(f"{who}_range_error_mm", math.inf) for r in rows), default=None),
            "part_kept_pct_min": min((r.get(f"{who}_part_kept_pct", 0.0) for r in rows), default=None),
            "clutter_excluded_pct_min": min((r.get(f"{who}_clutter_excluded_pct", 0.0) for r in rows), default=None),
            "seconds_median": med(f"{who}_seconds", rows),
        }
    out["time_ratio_asbuilt_to_open3d"] = out["asbuilt"]["seconds_median"] / out["open3d"]["seconds_median"]
    return out


# --------------------------------------------------------------------------- speed

def _speed_scan(points: int, path: Path, stl_path: Path) -> int:
    """Write a scan of the NIST part with ``points`` points (within 3 %) to ``path`` and the part's
    tessellation (the inspection's, 0.01 mm chord) to ``stl_path``; return the scan's size."""
    from asbuilt.io import read_cad, write_mesh, write_point_cloud
    from asbuilt.synth.scan import Bump, scan_cad

    mesh = read_cad(NIST_STEP, chordal_tolerance_mm=0.01).mesh
    write_mesh(stl_path, mesh)

    def scan(spacing: float) -> Any:
        return scan_cad(mesh, bumps=[Bump((0.0, 0.0, 0.0), 10.0, 0.2)], noise_mm=0.01, spacing_mm=spacing,
                        outlier_fraction=0.02, table=False, rng=1)

    # the share of the part's area the random scanner sees is not known in advance: a pilot at a tenth
    # of the density measures the points per mm² of spacing, then the real scan
    pilot_spacing = math.sqrt(10.0) * math.sqrt(mesh.area_mm2() / points)
    pilot = len(scan(pilot_spacing).points_mm)
    result = scan(pilot_spacing * math.sqrt(pilot / points))
    write_point_cloud(path, result.cloud())
    return len(result.points_mm)


def _speed_job(scan_path: str, cad_path: str) -> dict[str, Any]:
    """One speed job (in its own process): ``asbuilt inspect`` of the scan against the nominal ``cad_path``,
    timed from the command's start.

    The command runs in this process (``asbuilt.cli.app.run``), so the time includes importing the engines
    (Open3D, SciPy, Pillow; OCP for STEP), reading both files, every stage and writing the run folder, as a
    user's run does; only the interpreter's own start (~0.05 s) is outside.
    """
    start = time.perf_counter()
    from asbuilt.cli.app import run

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        code = run(["-q", "inspect", scan_path, "--cad", cad_path, "--tolerance", "0.1", "--out", str(out)])
        total = time.perf_counter() - start
        report = json.loads((out / "inspection.json").read_text())
    return {"exit_code": code, "total_s": total, "inspect_s": report["provenance"]["wall_time_s"],
            "timings_s": report["provenance"]["timings_s"], "kept": report["deviation"]["count"],
            "excluded": report["deviation"]["excluded"]}


def _speed() -> list[dict[str, Any]]:
    before = os.environ.get("ASBUILT_CACHE_DIR")
    os.environ["ASBUILT_CACHE_DIR"] = "off"  # the jobs' own setting below; never the user's cache
    try:
        return _speed_rows()
    finally:
        if before is None:
            os.environ.pop("ASBUILT_CACHE_DIR", None)
        else:
            os.environ["ASBUILT_CACHE_DIR"] = before


def _speed_rows() -> list[dict[str, Any]]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        stl_path = Path(tmp) / "nist_ftc_06.stl"
        for target in (250_000, 500_000, 1_000_000):
            scan_path = Path(tmp) / f"scan_{target}.ply"
            points = run_job("benchmarks.inspect_bench", ["scan", str(target), str(scan_path), str(stl_path)])["points"]
            cache = Path(tmp) / "tessellations"
            for nominal, cad_path, cache_dir in (("STEP", NIST_STEP, "off"), ("STEP cached", NIST_STEP, str(cache)),
                                                 ("STL", stl_path, "off")):
                os.environ["ASBUILT_CACHE_DIR"] = cache_dir
                if cache_dir != "off" and not cache.exists():  # a first run fills the cache; it is not timed
                    run_job("benchmarks.inspect_bench", ["job", str(scan_path), str(cad_path)])
                runs = [run_job("benchmarks.inspect_bench", ["job", str(scan_path), str(cad_path)])
                        for _ in range(SPEED_REPEATS)]
                result = sorted(runs, key=lambda r: r["total_s"])[len(runs) // 2]  # the median run
                result.update(nominal=nominal, points=points, total_s_runs=[r["total_s"] for r in runs],
                              s_per_mpt=result["total_s"] / (points / 1e6))
                rows.append(result)
                stages = ", ".join(f"{k} {v:.2f}" for k, v in result["timings_s"].items())
                print(f"  {points} points, {nominal}: end to end {result['total_s']:.2f} s (median of "
                      f"{SPEED_REPEATS}; stages: {stages}), peak {result['peak_rss_mb']:.0f} MB", flush=True)
    return rows


# --------------------------------------------------------------------------- bunny

def _bunny() -> list[dict[str, Any]]:
    from scipy.spatial.transform import Rotation

    from asbuilt.io import read_mesh, read_point_cloud
    from asbuilt.register import align_scan_to_cad

    reference = read_mesh(BUNNY / "reconstruction" / "bun_zipper.ply", units="m")
    rows = []
    for line in (BUNNY / "data" / "bun.conf").read_text().splitlines():
        parts = line.split()
        if not parts or parts[0] != "bmesh":
            continue
        name = parts[1]
        t = np.array(parts[2:5], dtype=float) * 1000.0
        rotation = Rotation.from_quat(np.array(parts[5:9], dtype=float)).as_matrix()
        scan = read_point_cloud(BUNNY / "data" / name, units="m")
        truth = np.eye(4)
        truth[:3, :3], truth[:3, 3] = rotation.T, t  # aligned = R^T p + t (bun.conf, see the data README)
        start = time.perf_counter()
        result = align_scan_to_cad(scan.points_mm, reference, rng=0)
        seconds = time.perf_counter() - start
        found = result.cad_from_scan.as_matrix()
        p = np.column_stack([scan.points_mm, np.ones(len(scan))])
        error = np.linalg.norm((p @ found.T - p @ truth.T)[:, :3], axis=1)
        rel = found[:3, :3] @ truth[:3, :3].T
        rows.append({"scan": name, "points": len(scan), "pose_error_median_mm": float(np.median(error)),
                     "pose_error_max_mm": float(error.max()),
                     "rotation_error_deg": math.degrees(math.acos(float(np.clip((np.trace(rel) - 1) / 2, -1, 1)))),
                     "rmse_mm": result.rmse_mm, "fitness": result.fitness, "seconds": seconds})
        print(f"  {name}: pose error median {rows[-1]['pose_error_median_mm']:.3f} mm, "
              f"max {rows[-1]['pose_error_max_mm']:.3f} mm, {seconds:.1f} s", flush=True)
    return rows


def main(parts: list[str] | None = None) -> None:
    chosen = parts or ["trials", "speed", "bunny"]
    results: dict[str, Any] = {}
    summary: dict[str, Any] = {}
    if "trials" in chosen:
        print("random-pose trials (asbuilt vs the Open3D baseline)", flush=True)
        results["trials"] = _trials()
        summary["trials"] = _trial_summary(results["trials"])
        columns = ["part", "seed", "noise_mm", "outliers", "global_defect", "asbuilt_dev_error_p99_mm",
                   "asbuilt_dev_error_p99_after_rigid_mm", "asbuilt_pose_error_mm",
                   "asbuilt_range_error_mm", "asbuilt_success", "asbuilt_seconds", "open3d_dev_error_p99_mm",
                   "open3d_range_error_mm", "open3d_success", "open3d_seconds"]
        print_table("trials", results["trials"], columns)
        print(json.dumps(summary["trials"], indent=1))
    if "speed" in chosen:
        print("speed: NIST FTC 06 (STEP, STEP with a cached tessellation, 114k-triangle STL), asbuilt inspect end to "
              "end, fresh process per run",
              flush=True)
        results["speed"] = _speed()
        print_table("speed", results["speed"], ["nominal", "points", "kept", "inspect_s", "total_s", "s_per_mpt",
                                                "peak_rss_mb"])
    if "bunny" in chosen and BUNNY.exists():
        print("Stanford bunny: each range scan registered to bun_zipper.ply", flush=True)
        results["bunny"] = _bunny()
        print_table("bunny", results["bunny"], ["scan", "points", "pose_error_median_mm", "pose_error_max_mm",
                                                "rotation_error_deg", "rmse_mm", "seconds"])
    rows = [{"section": k, **row} for k, v in results.items() for row in v]
    path = write_results("inspect" if len(chosen) == 3 else "inspect_" + "_".join(chosen), rows, summary=summary)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "job":
        print(json.dumps(_speed_job(sys.argv[2], sys.argv[3])))
    elif len(sys.argv) > 1 and sys.argv[1] == "scan":
        print(json.dumps({"points": _speed_scan(int(sys.argv[2]), Path(sys.argv[3]), Path(sys.argv[4]))}))
    else:
        main(sys.argv[1:])
