"""``asbuilt inspect SCAN --cad CAD``: align a scan to its CAD, signed deviations, verdict, report."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from asbuilt.cli import _console
from asbuilt.errors import EXIT_VERDICT_FAIL, InputError

if TYPE_CHECKING:
    from asbuilt.frames import Rigid3


def _parse_box(text: str | None) -> tuple[list[float], list[float]] | None:
    if text is None:
        return None
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 6:
        raise InputError(f"--crop {text!r}: expected six numbers xmin,ymin,zmin,xmax,ymax,zmax (mm)")
    return values[:3], values[3:]


def _read_initial(path: Path | None) -> Rigid3 | None:
    from asbuilt.frames import Rigid3

    if path is None:
        return None
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"--initial {path}: cannot read a JSON 4x4 matrix ({exc})") from None
    matrix = data.get("cad_from_scan", data.get("scan_to_cad", data)) if isinstance(data, dict) else data
    if matrix is None:
        raise InputError(f"--initial {path}: expected a 4x4 matrix or {{\"cad_from_scan\": 4x4}}")
    try:
        return Rigid3.from_matrix(matrix)
    except (InputError, TypeError, ValueError) as exc:
        message = exc.message if isinstance(exc, InputError) else str(exc)
        raise InputError(f"--initial {path}: not a rigid 4x4 cad_from_scan matrix ({message})",
                         hint="give a rotation (orthonormal to 1e-6: write it with all its digits) and a "
                              "translation in mm, as inspection.json's alignment.scan_to_cad") from None


def inspect_command(
    scan: Annotated[Path, typer.Argument(help="Scan: PLY, PCD, XYZ/CSV, E57 point cloud, or a mesh (STL, OBJ...).")],
    cad: Annotated[Path, typer.Option("--cad", help="Nominal CAD: STEP/IGES (exact) or a mesh (STL, OBJ, PLY).")],
    tolerance: Annotated[float | None, typer.Option("--tolerance", help="Symmetric tolerance ±MM.")] = None,
    upper: Annotated[float | None, typer.Option("--upper", help="Upper limit MM (excess material).")] = None,
    lower: Annotated[float | None, typer.Option("--lower", help="Lower limit MM (missing material, negative).")] = None,
    units: Annotated[str, typer.Option("--units", help="Units of the scan: mm, m, in.")] = "mm",
    cad_units: Annotated[
        str | None, typer.Option("--cad-units", help="Units of the CAD (default: the file's own, else mm).")
    ] = None,
    initial: Annotated[
        Path | None, typer.Option("--initial", help="JSON 4x4 cad_from_scan matrix to start the alignment from.")
    ] = None,
    no_align: Annotated[bool, typer.Option("--no-align", help="The scan is already in the CAD frame.")] = False,
    keep_plane: Annotated[bool, typer.Option("--keep-plane", help="Do not look for a support plane.")] = False,
    crop: Annotated[
        str | None, typer.Option("--crop", help="xmin,ymin,zmin,xmax,ymax,zmax in mm (scan frame).")
    ] = None,
    out: Annotated[Path, typer.Option("--out", help="Run folder (replaced when the run succeeds).")] = Path(
        "inspection"
    ),
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the randomised steps.")] = 0,
    json_output: Annotated[bool, typer.Option("--json", help="Print inspection.json on stdout.")] = False,
) -> None:
    """Align a scan to its nominal CAD and report signed deviations; exit 10 when the verdict is fail."""
    from threadpoolctl import threadpool_limits

    from asbuilt.compare import Tolerance
    from asbuilt.io.rundir import check_output_dir, staged_output_dir
    from asbuilt.pipelines.inspect import inspect_scan, write_inspection

    check_output_dir(out, [scan, cad, initial])  # refused before the work, not after it

    _console.set_json_mode(json_output)
    band = Tolerance.from_options(tolerance, upper_mm=upper, lower_mm=lower)
    # numpy's BLAS on one thread: the inspection's products are thin ((N, 3) x (3, 3) at most 6 wide), as
    # fast on one thread, and a two-thread OpenBLAS waits for its descheduled thread in every call whenever
    # another process keeps a core busy (the clean-up's, or anyone's): 0.036 vs 0.67 s for one such
    # product at 1M points on this 2-core machine under load
    with threadpool_limits(limits=1, user_api="blas"):
        with _console.progress("inspecting") as progress:
            result = inspect_scan(
                scan, cad, tolerance=band, units=units, cad_units=cad_units, initial=_read_initial(initial),
                no_align=no_align, remove_plane=not keep_plane, crop=_parse_box(crop), rng=seed, progress=progress,
            )
        with staged_output_dir(out) as staging:
            write_inspection(staging, result)
    report = result.report
    for warning in report.warnings:
        _console.warn(warning)
    if json_output:
        _console.out(report.to_json())
    else:
        d = report.deviation
        verdict = {"pass": "[green]PASS[/green]", "fail": "[red]FAIL[/red]"}.get(report.verdict or "", "no verdict")
        _console.info(
            f"{verdict}  mean {d.mean_mm:+.4f} mm, RMS {d.rms_mm:.4f} mm, p99 {d.p99_mm:+.4f} mm, "
            f"max |d| {d.hausdorff_mm:.4f} mm over {d.count} points"
            + (f", {d.within_tolerance_pct:.2f} % within tolerance" if d.within_tolerance_pct is not None else ""),
            markup=True,
        )
        _console.info(f"report: {Path(out).resolve() / 'report.html'}")
    if report.verdict == "fail":
        raise typer.Exit(EXIT_VERDICT_FAIL)
