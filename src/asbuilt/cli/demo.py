"""``asbuilt demo``: the sample job the README's first command runs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from asbuilt.cli import _console


def demo_command(
    out: Annotated[Path, typer.Option("--out", help="Folder for the demo (replaced on success).")] = Path(
        "asbuilt-demo"
    ),
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the scan and the rendered scene.")] = 0,
    json_output: Annotated[bool, typer.Option("--json", help="Print the result as JSON on stdout.")] = False,
) -> None:
    """Make a STEP part, scan it synthetically with known defects, inspect it against its CAD, write the report."""
    from asbuilt.io.rundir import staged_output_dir
    from asbuilt.pipelines.demo import run_demo

    _console.set_json_mode(json_output)
    with _console.progress("scanning and inspecting the demo part") as progress, staged_output_dir(out) as staging:
        result = run_demo(staging, seed=seed, progress=progress, final_dir=Path(out).expanduser().resolve())
    folder = Path(out).resolve()
    if json_output:
        _console.emit_json({
            "page": str(folder / result.page.name), "report": str(folder / "report.html"), "seed": seed,
            "verdict": result.verdict, "defects": result.defects, "pose_error_mm": result.pose_error_mm,
            "deviation_error_p99_mm": result.deviation_error_p99_mm,
            "corners_detected": result.corners_detected, "median_corner_error_px": result.median_corner_error_px,
            "seconds": round(result.seconds, 3),
        })
        return
    for defect in result.defects:
        _console.info(f"{defect['kind']}: true {defect['true_mm']:+.3f} mm, measured {defect['measured_mm']:+.3f} mm")
    _console.info(f"pose error {result.pose_error_mm:.4f} mm; deviation error p99 "
                  f"{result.deviation_error_p99_mm:.4f} mm; verdict {result.verdict} "
                  "(the defects exceed the demo's tolerance on purpose)")
    _console.info(f"demo page: {folder / result.page.name}")
    _console.info(f"inspection report: {folder / 'report.html'}")
