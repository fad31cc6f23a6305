"""``asbuilt demo``: the sample job the README's first command runs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from asbuilt.cli import _console


def demo_command(
    out: Annotated[Path, typer.Option("--out", help="Folder for the demo page (replaced on success).")] = Path(
        "asbuilt-demo"
    ),
    seed: Annotated[int, typer.Option("--seed", help="Scene seed.")] = 0,
    json_output: Annotated[bool, typer.Option("--json", help="Print the result as JSON on stdout.")] = False,
) -> None:
    """Render a sample part with its ground truth and write an HTML page about it."""
    from asbuilt.io.rundir import staged_output_dir
    from asbuilt.pipelines.demo import run_demo

    _console.set_json_mode(json_output)
    with _console.progress("rendering the sample scene") as progress, staged_output_dir(out) as staging:
        result = run_demo(staging, seed=seed, progress=progress)
    page = Path(out).resolve() / result.page.name
    if json_output:
        _console.emit_json({
            "page": str(page), "seed": seed, "corners_detected": result.corners_detected,
            "median_corner_error_px": result.median_corner_error_px,
            "max_corner_error_px": result.max_corner_error_px, "seconds": round(result.seconds, 3),
        })
    else:
        _console.info(f"demo page: {page}")
        if result.corners_detected:
            _console.info(
                f"truth check: {result.corners_detected} ArUco corners detected, median "
                f"{result.median_corner_error_px:.3f} px from their true projections"
            )
        else:
            _console.warn("no ArUco corner was detected in the rendered photo")
