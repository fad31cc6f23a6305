"""Point-cloud I/O: asbuilt's PLY reader/writer against Open3D's on the same files, at three sizes.

    python -m benchmarks.io_bench

Each measurement runs in a fresh process, so its peak memory is its own. asbuilt keeps float64 and
every scalar property; Open3D's legacy reader keeps x/y/z (as float64), normals and colours only.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import print_table, run_job, write_results

SIZES = (100_000, 300_000, 1_000_000)


def _make(path: Path, n: int) -> None:
    from asbuilt import PointCloud
    from asbuilt.io import write_point_cloud

    rng = np.random.default_rng(n)
    cloud = PointCloud(rng.uniform(-100, 100, (n, 3)), fields={"intensity": rng.random(n), "deviation": rng.random(n)})
    write_point_cloud(path, cloud)


def _job(engine: str, op: str, path: str) -> None:
    """Runs in a child process: time one read (or write) and print a JSON line."""
    if engine == "asbuilt":
        from asbuilt.io import read_point_cloud, write_point_cloud

        cloud = read_point_cloud(path)
        start = time.perf_counter()
        if op == "read":
            cloud = read_point_cloud(path)
        else:
            write_point_cloud(path + ".out.ply", cloud)
        seconds = time.perf_counter() - start
        count = len(cloud)
    else:
        import open3d as o3d

        pcd = o3d.io.read_point_cloud(path)
        start = time.perf_counter()
        if op == "read":
            pcd = o3d.io.read_point_cloud(path)
        else:
            o3d.io.write_point_cloud(path + ".out.ply", pcd)
        seconds = time.perf_counter() - start
        count = len(pcd.points)
    print(json.dumps({"seconds": seconds, "count": count}))


def main() -> None:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in SIZES:
            path = Path(tmp) / f"cloud_{n}.ply"
            _make(path, n)
            for op in ("read", "write"):
                result = {}
                for engine in ("asbuilt", "open3d"):
                    runs = [run_job("benchmarks.io_bench", ["--job", engine, op, str(path)]) for _ in range(3)]
                    result[engine] = {
                        "median_s": float(np.median([r["seconds"] for r in runs])),
                        "peak_rss_mb": max(r["peak_rss_mb"] for r in runs),
                    }
                rows.append({
                    "points": n, "op": op,
                    "asbuilt_s": result["asbuilt"]["median_s"], "open3d_s": result["open3d"]["median_s"],
                    "ratio": result["asbuilt"]["median_s"] / result["open3d"]["median_s"],
                    "asbuilt_peak_mb": result["asbuilt"]["peak_rss_mb"],
                    "open3d_peak_mb": result["open3d"]["peak_rss_mb"],
                    "asbuilt_us_per_point": 1e6 * result["asbuilt"]["median_s"] / n,
                })
    path = write_results("io", rows, summary={"note": "PLY binary, x/y/z float64 + 2 float64 fields; median of 3"})
    print_table("PLY point-cloud I/O: asbuilt (plyfile, all fields) vs Open3D (x/y/z only)", rows,
                ["points", "op", "asbuilt_s", "open3d_s", "ratio", "asbuilt_peak_mb", "open3d_peak_mb",
                 "asbuilt_us_per_point"])
    print(f"\nwrote {path}")


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--job":
        _job(sys.argv[2], sys.argv[3], sys.argv[4])
    else:
        main()
