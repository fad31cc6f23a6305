"""Fine registration engines on the same scans: asbuilt's exact-triangle IRLS, Open3D ICP, small_gicp.

    python -m benchmarks.register_bench      # JSON in benchmarks/results/register.json

Each case is a synthetic scan (:func:`asbuilt.synth.scan.scan_cad`, part points only) of a CAD part
with a bump, range noise 0 or 0.02 mm, started 1° and 1 mm away from the true pose. All three
engines run :func:`asbuilt.register.icp.refine` with the Tukey kernel; Open3D and small_gicp align
to 200k area-uniform CAD samples (their targets are point clouds), asbuilt to the triangles.
Reported: the pose error (largest displacement of a scan point, mm) and the median time over
3 runs; the issue asks to keep the faster engine at equal accuracy.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from benchmarks.common import print_table, write_results

ENGINES = ("exact", "open3d", "small_gicp")


def _cases() -> list[tuple[str, Any, float]]:
    from asbuilt import synth

    return [(name, part.mesh, noise) for name, part in
            (("l_bracket", synth.l_bracket()), ("plate_with_holes", synth.plate_with_holes()),
             ("cylinder", synth.cylinder(40.0, 30.0)))
            for noise in (0.0, 0.02)]


def main() -> None:
    from asbuilt import Rigid3
    from asbuilt.register import MeshSurface
    from asbuilt.register.icp import refine
    from asbuilt.synth.scan import LABEL_PART, Bump, scan_cad

    rows = []
    for name, mesh, noise in _cases():
        top = np.asarray(mesh.vertices_mm).max(axis=0)
        scan = scan_cad(mesh, bumps=[Bump((0.0, 0.0, float(top[2])), 5.0, 0.3)], noise_mm=noise, table=False,
                        rng=1)
        points = scan.points_mm[scan.label == LABEL_PART]
        nudge = Rigid3.from_rotvec(np.radians([1.0, -0.5, 0.7]) / np.sqrt(1.74), [0.6, -0.5, 0.6])
        start = nudge @ scan.cad_from_scan
        surface = MeshSurface(mesh)
        for engine in ENGINES:
            times, result = [], None
            for _ in range(3):
                t0 = time.perf_counter()
                result = refine(points, surface, start, engine=engine, rng=0)  # type: ignore[arg-type]
                times.append(time.perf_counter() - t0)
            assert result is not None
            error = np.linalg.norm(result.cad_from_scan.apply(points) - scan.cad_from_scan.apply(points), axis=1).max()
            rows.append({"part": name, "noise_mm": noise, "points": len(points), "engine": engine,
                         "pose_error_mm": float(error), "median_s": statistics.median(times),
                         "iterations": result.iterations})
    for row in rows:
        exact = next(r for r in rows if r["part"] == row["part"] and r["noise_mm"] == row["noise_mm"]
                     and r["engine"] == "exact")
        row["time_ratio_to_exact"] = row["median_s"] / exact["median_s"]
    summary = {engine: {"pose_error_median_mm": statistics.median(r["pose_error_mm"] for r in rows
                                                                  if r["engine"] == engine),
                        "median_s": statistics.median(r["median_s"] for r in rows if r["engine"] == engine)}
               for engine in ENGINES}
    path = write_results("register", rows, summary=summary)
    print_table("fine registration from 1 deg / 1 mm off (median of 3 runs)", rows,
                ["part", "noise_mm", "points", "engine", "pose_error_mm", "median_s", "time_ratio_to_exact",
                 "iterations"])
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
