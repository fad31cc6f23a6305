"""Reverse engineering from views (``asbuilt reverse``) against ground truth, beside the source's flat method.

    python -m benchmarks.reverse_bench            # seeds 0-5; JSON in benchmarks/results/reverse.json
    python -m benchmarks.reverse_bench --seeds 3  # seeds 0-2 (development)

**Views.** ``asbuilt synth views`` (:func:`asbuilt.synth.write_dataset`, 1280 x 960): an L bracket
(80 x 50 x 60 mm, 15 mm thick, 93 750 mm³) of grey metal on a grey table, turned by up to 1.15° and moved
by up to 3 mm at random, photographed as JPEG from the front, top and side by one camera (16° field of
view, 650 mm away, random distortion and principal point), a 10 mm red sticker on the face each camera sees.

**Runs.** Each seed is rebuilt three times: with the camera's intrinsics (``--calibration camera.json``);
without them, as a user with an uncalibrated camera would (the camera's distance from the views' agreement);
and by the flat method of the source (``passes=0``: every silhouette in its sticker's plane, no perspective
correction, calibrated), the peer. Errors are of the solid's bounding box (length, width, height) and
volume against the part's truth; ``hfov_deg`` is the field of view the uncalibrated run found (truth 16°).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import print_table, write_results

TRUE_SIZE_MM = np.array([80.0, 50.0, 60.0])
TRUE_VOLUME_MM3 = 93750.0
TRUE_HFOV_DEG = 16.0
RUNS = ("calibrated", "uncalibrated", "flat (source)")


def _rebuild(folder: Path, run: str) -> dict[str, Any]:
    from asbuilt.errors import AsbuiltError
    from asbuilt.pipelines.measure import parse_reference
    from asbuilt.pipelines.reverse import reverse_views

    photos = {n: folder / f"{n}.jpg" for n in ("top", "front", "side")}
    calibration = None if run == "uncalibrated" else folder / "camera.json"
    start = time.perf_counter()
    try:
        model, _ = reverse_views(photos, parse_reference("circle:10"), calibration=calibration,
                                 passes=0 if run.startswith("flat") else 3)
    except AsbuiltError as exc:
        return {"run": run, "failed": f"{type(exc).__name__}: {exc}"}
    size = np.array(model.solid["size_mm"])
    rel = (size - TRUE_SIZE_MM) / TRUE_SIZE_MM
    distance = model.method["camera_distance"]
    return {"run": run, "seconds": time.perf_counter() - start,
            "length_rel": float(rel[0]), "width_rel": float(rel[1]), "height_rel": float(rel[2]),
            "worst_size_rel": float(np.abs(rel).max()),
            "volume_rel": (model.solid["volume_mm3"] - TRUE_VOLUME_MM3) / TRUE_VOLUME_MM3,
            "views_disagree_rel": max((c["relative"] for c in model.consistency), default=0.0),
            "camera_distance": distance.get("source"), "hfov_deg": distance.get("hfov_deg")}


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for run in RUNS:
        runs = [r for r in rows if r["run"] == run]
        done = [r for r in runs if "failed" not in r]
        out[run] = {"runs": len(runs), "failed": len(runs) - len(done)}
        if done:
            out[run].update(
                median_worst_size_pct=100 * statistics.median(r["worst_size_rel"] for r in done),
                max_worst_size_pct=100 * max(r["worst_size_rel"] for r in done),
                median_abs_volume_pct=100 * statistics.median(abs(r["volume_rel"]) for r in done),
                max_abs_volume_pct=100 * max(abs(r["volume_rel"]) for r in done),
                median_seconds=statistics.median(r["seconds"] for r in done))
            found = [r["hfov_deg"] for r in done if r["hfov_deg"] is not None]
            if found:
                out[run].update(median_hfov_deg=statistics.median(found), hfov_range_deg=[min(found), max(found)])
    flat, corrected = out["flat (source)"], out["calibrated"]
    if "median_worst_size_pct" in flat and "median_worst_size_pct" in corrected:
        out["flat_over_calibrated_size_error"] = flat["median_worst_size_pct"] / corrected["median_worst_size_pct"]
    return out


def main(seeds: int = 6) -> None:
    """Render seeds ``0 .. seeds - 1``, rebuild each three ways, print the table, write the JSON."""
    from asbuilt.synth import write_dataset

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(seeds):
            folder = Path(tmp) / f"views_{seed}"
            write_dataset("views", folder, seed=seed)
            for run in RUNS:
                row = {"seed": seed, **_rebuild(folder, run)}
                rows.append(row)
                print(f"  seed {seed} {run:14s} " + (row.get("failed") or (
                    f"size {100 * row['length_rel']:+.2f} {100 * row['width_rel']:+.2f} "
                    f"{100 * row['height_rel']:+.2f} % "
                    f"volume {100 * row['volume_rel']:+.2f} % views disagree {100 * row['views_disagree_rel']:.2f} % "
                    f"hfov {row['hfov_deg'] or float('nan'):.1f}° {row['seconds']:.1f} s")), flush=True)
    summary = _summary(rows)
    write_results("reverse", rows, summary=summary)
    table = [{"run": run, **{k: v for k, v in summary[run].items() if not isinstance(v, list)}} for run in RUNS]
    print_table("reverse: solid from three views against truth", table,
                ["run", "runs", "failed", "median_worst_size_pct", "max_worst_size_pct", "median_abs_volume_pct",
                 "max_abs_volume_pct", "median_hfov_deg", "median_seconds"])
    if "flat_over_calibrated_size_error" in summary:
        print(f"flat (source) / calibrated, median worst size error: {summary['flat_over_calibrated_size_error']:.1f}x")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m benchmarks.reverse_bench", description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=6, help="render and rebuild seeds 0..N-1")
    main(parser.parse_args().seeds)
