"""Run every benchmark (``make bench``): each prints its table and writes ``benchmarks/results/NAME.json``.

    python -m benchmarks.run [NAME ...]      # e.g. python -m benchmarks.run io render
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
import time
from pathlib import Path


def available() -> list[str]:
    """Names of the benchmark modules (``benchmarks/NAME_bench.py``)."""
    here = Path(__file__).resolve().parent
    return sorted(m.name.removesuffix("_bench") for m in pkgutil.iter_modules([str(here)]) if m.name.endswith("_bench"))


def main(names: list[str]) -> int:
    chosen = names or available()
    unknown = sorted(set(chosen) - set(available()))
    if unknown:
        print(f"unknown benchmark(s): {', '.join(unknown)}; available: {', '.join(available())}", file=sys.stderr)
        return 2
    for name in chosen:
        start = time.perf_counter()
        print(f"\n=== {name} ===", flush=True)
        importlib.import_module(f"benchmarks.{name}_bench").main()
        print(f"({name}: {time.perf_counter() - start:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
