"""How long ``import asbuilt`` takes in a fresh interpreter, against the heavy engines it must not load.

    python -m benchmarks.import_bench
"""

from __future__ import annotations

import statistics
import subprocess
import sys

from benchmarks.common import print_table, write_results

MODULES = ["asbuilt", "asbuilt.io", "asbuilt.synth", "asbuilt.cli.app", "open3d", "build123d"]


def _import_seconds(module: str) -> float:
    code = f"import time; t = time.perf_counter(); import {module}; print(time.perf_counter() - t)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return float(out.strip().splitlines()[-1])


def main() -> None:
    rows = []
    for module in MODULES:
        times = [_import_seconds(module) for _ in range(5)]
        rows.append({"module": module, "median_s": statistics.median(times), "min_s": min(times)})
    base = rows[0]["median_s"]
    for row in rows:
        row["ratio_to_asbuilt"] = row["median_s"] / base
    path = write_results("import", rows)
    columns = ["module", "median_s", "min_s", "ratio_to_asbuilt"]
    print_table("import time (median of 5 fresh interpreters)", rows, columns)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
