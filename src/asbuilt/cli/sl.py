"""``asbuilt sl ...``: structured-light scanning with a camera and a projector.

    asbuilt sl patterns --projector 1280x800 --kind graycode+phase --out patterns/
    asbuilt sl capture --camera 0 --patterns patterns/ --out capture/
    asbuilt sl calibrate board_view_1/ board_view_2/ ... --board checker:10x7:25 --out calib.json
    asbuilt sl reconstruct capture/ --calibration calib.json --out scan/
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from asbuilt.cli import _console
from asbuilt.errors import InputError

sl_app = typer.Typer(name="sl", help="Structured-light scanning: patterns, capture, calibration, reconstruction.",
                     no_args_is_help=True, add_completion=False)


#: Poisson octree depths beyond this need more memory than a workstation has (each level: 8x the cells)
MAX_POISSON_DEPTH = 12
#: the largest projector side accepted (pixels): an 8K projector is 7680 wide
MAX_PROJECTOR_PX = 16384


def _parse_size(text: str, option: str) -> tuple[int, int]:
    parts = text.lower().replace(" ", "").split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise InputError(f"{option} {text!r}: expected WIDTHxHEIGHT, e.g. 1280x800") from None
    if w < 8 or h < 8:
        raise InputError(f"{option} {text!r}: at least 8x8 pixels")
    if max(w, h) > MAX_PROJECTOR_PX:
        raise InputError(f"{option} {text!r}: at most {MAX_PROJECTOR_PX} pixels a side",
                         hint="give the projector's own resolution, e.g. 1920x1080")
    return w, h


@sl_app.command("patterns")
def patterns_command(
    projector: Annotated[str, typer.Option("--projector", help="Projector resolution WIDTHxHEIGHT.")],
    kind: Annotated[str, typer.Option("--kind", help="graycode, graycode+phase or grid.")] = "graycode+phase",
    axes: Annotated[str, typer.Option("--axes", help="xy (calibration, ray-ray), x (columns) or y.")] = "xy",
    steps: Annotated[int, typer.Option("--steps", help="Phase shifts per sinusoid.")] = 8,
    period: Annotated[list[float] | None, typer.Option("--period", help="Sinusoid period in projector px "
                                                        "(repeat for several).")] = None,
    grid: Annotated[int | None, typer.Option("--grid", help="Grid square size in projector px.")] = None,
    out: Annotated[Path, typer.Option("--out", help="Folder for the PNGs and patterns.json.")] = Path("patterns"),
) -> None:
    """Write full-screen pattern images and their manifest (patterns.json)."""
    from asbuilt.io.rundir import check_output_dir, staged_output_dir
    from asbuilt.pipelines.sl import write_patterns
    from asbuilt.scan.structured_light.patterns import make_patterns

    check_output_dir(out)  # refused before the work, not after it

    w, h = _parse_size(projector, "--projector")
    seq = make_patterns(kind, w, h, axes=axes, phase_steps=steps, phase_periods_px=tuple(period or (16.0,)),
                        grid_px=grid)
    with staged_output_dir(out) as staging:
        files = write_patterns(staging, seq)
    _console.info(f"{len(files) - 1} {kind} patterns for a {w}x{h} projector in {Path(out).resolve()}")


@sl_app.command("reconstruct")
def reconstruct_command(
    capture: Annotated[Path, typer.Argument(help="Capture folder (images named as its patterns.json says).")],
    calibration: Annotated[Path, typer.Option("--calibration", help="calib.json from `asbuilt sl calibrate`.")],
    out: Annotated[Path, typer.Option("--out", help="Run folder (replaced when the run succeeds).")] = Path("scan"),
    patterns: Annotated[Path | None, typer.Option("--patterns", help="patterns.json, when the capture folder "
                                                   "has none.")] = None,
    watertight: Annotated[bool, typer.Option("--watertight", help="Also a watertight Poisson mesh.")] = False,
    poisson_depth: Annotated[int, typer.Option("--poisson-depth", min=1, max=MAX_POISSON_DEPTH,
                                               help="Octree depth of Poisson.")] = 9,
    no_filter: Annotated[bool, typer.Option("--no-filter", help="Keep outliers.")] = False,
    statistical: Annotated[bool, typer.Option("--statistical-filter", help="Also Open3D's statistical outlier "
                                               "removal (slower).")] = False,
    min_contrast: Annotated[float, typer.Option("--min-contrast", help="white - black below this fraction of "
                                                 "full scale is shadow.")] = 0.04,
    min_modulation: Annotated[float, typer.Option("--min-modulation", help="Smallest relative phase "
                                                   "modulation.")] = 0.25,
    json_output: Annotated[bool, typer.Option("--json", help="Print reconstruction.json on stdout.")] = False,
) -> None:
    """Decode a capture, triangulate, filter and mesh it: cloud.ply, mesh.ply/.stl, depth.png, reconstruction.json."""
    from asbuilt.io.rundir import check_output_dir, staged_output_dir
    from asbuilt.pipelines.sl import reconstruct_folder, write_reconstruction
    from asbuilt.scan.structured_light.decode import DecodeOptions

    check_output_dir(out, [capture, calibration, patterns])  # refused before the work, not after it

    _console.set_json_mode(json_output)
    options = DecodeOptions(min_contrast=min_contrast, min_modulation=min_modulation)
    with _console.progress("reconstructing") as progress:
        result = reconstruct_folder(capture, calibration, patterns=patterns, decode_options=options,
                                    filter_outliers=not no_filter, statistical_filter=statistical,
                                    watertight=watertight,
                                    poisson_depth=poisson_depth, progress=progress)
    with staged_output_dir(out) as staging:
        write_reconstruction(staging, result)
    report = result.report
    for warning in report.warnings:
        _console.warn(warning)
    if json_output:
        _console.out((Path(out) / "reconstruction.json").read_text())
    else:
        c = report.counts
        _console.info(f"{c['points']} points ({100 * report.coverage:.1f} % of the pixels), "
                      f"{report.mesh['faces']} triangles, {report.triangulation['method']}; "
                      f"{sum(report.timings_s.values()):.2f} s")
        _console.info(f"output: {Path(out).resolve()}")


@sl_app.command("calibrate")
def calibrate_command(
    captures: Annotated[list[Path], typer.Argument(help="Capture folders of the board, one per pose (>= 2).")],
    board: Annotated[str, typer.Option("--board", help="checker:COLSxROWS:SQUARE_MM or "
                                       "charuco:COLSxROWS:SQUARE_MM:MARKER_MM[:DICT]; COLSxROWS counts squares.")],
    out: Annotated[Path, typer.Option("--out", help="calib.json to write.")] = Path("calib.json"),
    patterns: Annotated[Path | None, typer.Option("--patterns", help="patterns.json, when the folders have "
                                                   "none.")] = None,
    window: Annotated[float | None, typer.Option("--window", help="Half-width of the local homography window "
                                                  "in camera px (default: half a square).")] = None,
    min_contrast: Annotated[float, typer.Option("--min-contrast", help="white - black below this fraction of "
                                                 "full scale is shadow.")] = 0.04,
    json_output: Annotated[bool, typer.Option("--json", help="Print calib.json on stdout.")] = False,
) -> None:
    """Calibrate camera and projector from board captures (Moreno-Taubin local homographies): calib.json."""
    import json

    from asbuilt.pipelines.sl import calibrate_folders, write_calibration
    from asbuilt.scan.structured_light.decode import DecodeOptions

    _console.set_json_mode(json_output)
    with _console.progress("calibrating") as progress:
        result = calibrate_folders(captures, board, patterns=patterns, window_px=window,
                                   decode_options=DecodeOptions(min_contrast=min_contrast), progress=progress)
    if Path(out).is_dir():
        raise InputError(f"--out {out} is a folder", hint="give a file name such as calib.json")
    write_calibration(out, result)
    for rms_name, rms in result.rms_px.items():
        if rms > 1.0:
            _console.warn(f"{rms_name} reprojection RMS {rms:.2f} px is high: check the board spec and focus")
    if json_output:
        _console.out(json.dumps(result.to_dict(), indent=2))
    else:
        r = result.rms_px
        views = len(result.info["views_used"])
        _console.info(f"RMS camera {r['camera']:.3f} px, projector {r['projector']:.3f} px, "
                      f"stereo {r['stereo']:.3f} px; baseline {result.baseline_mm:.2f} mm; {views} views -> {out}")


@sl_app.command("capture")
def capture_command(
    camera: Annotated[str, typer.Option("--camera", help="Camera index (0, 1, ...) or stream URL.")],
    patterns: Annotated[Path, typer.Option("--patterns", help="Folder from `asbuilt sl patterns`.")],
    out: Annotated[Path, typer.Option("--out", help="Capture folder (replaced when the capture succeeds).")] = Path(
        "capture"),
    screen: Annotated[str, typer.Option("--screen", help="Top-left corner X,Y of the projector's screen on the "
                                        "desktop, e.g. 1920,0.")] = "0,0",
    settle: Annotated[float, typer.Option("--settle", help="Seconds to wait after showing each pattern.")] = 0.25,
    exposure: Annotated[float | None, typer.Option("--exposure", help="Manual exposure (driver units).")] = None,
) -> None:
    """Show each pattern full screen on the projector and grab one camera frame per pattern."""
    import json

    from asbuilt.io import atomic_write_text, read_image, write_image
    from asbuilt.io.rundir import check_output_dir, staged_output_dir
    from asbuilt.scan.structured_light.capture import (
        MANIFEST,
        OpenCVCamera,
        OpenCVWindowDisplay,
        capture_files,
        read_manifest,
        run_capture,
    )

    check_output_dir(out, [patterns])  # refused before the capture, not after it

    seq = read_manifest(patterns)
    try:
        x, y = (int(v) for v in screen.split(","))
    except ValueError:
        raise InputError(f"--screen {screen!r}: expected X,Y") from None
    images = [read_image(Path(patterns) / e.pattern, mode="gray") for e in seq.entries]
    source: int | str = int(camera) if camera.isdigit() else camera
    cam = OpenCVCamera(source, exposure=exposure)
    display = OpenCVWindowDisplay((x, y))
    try:
        with _console.progress("capturing") as progress:
            result = run_capture(cam, display, seq, patterns=images, settle_s=settle, progress=progress)
    finally:
        display.close()
        cam.close()
    with staged_output_dir(out) as staging:
        for name, image in capture_files(result).items():
            write_image(staging / name, image)
        atomic_write_text(staging / MANIFEST, json.dumps(seq.to_manifest(), indent=2) + "\n")
    if not cam.exposure_locked:
        _console.warn("the camera did not accept an exposure lock: keep the room's light constant")
    _console.info(f"{len(result.images)} frames -> {Path(out).resolve()}")


@sl_app.command("merge")
def merge_command(
    scans: Annotated[list[Path], typer.Argument(help="Clouds (cloud.ply of `sl reconstruct`, or their folders), "
                                                "the first is the reference.")],
    out: Annotated[Path, typer.Option("--out", help="Run folder.")] = Path("merged"),
    angles: Annotated[str | None, typer.Option("--angles", help="Turntable angles in degrees, e.g. 0,45,90.")] = None,
    axis_point: Annotated[str | None, typer.Option("--axis-point", help="Turntable centre X,Y,Z (camera frame, "
                                                   "mm).")] = None,
    axis_dir: Annotated[str | None, typer.Option("--axis-dir", help="Turntable axis direction X,Y,Z (camera "
                                                 "frame).")] = None,
    poisson_depth: Annotated[int, typer.Option("--poisson-depth", min=1, max=MAX_POISSON_DEPTH,
                                               help="Octree depth of the merged mesh.")] = 9,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of plane fitting and global registration.")] = 0,
) -> None:
    """Merge scans of several part poses into one cloud (and a Poisson mesh) in the first scan's frame."""
    from asbuilt.io.rundir import check_output_dir, staged_output_dir
    from asbuilt.pipelines.sl import merge_clouds, write_merged

    check_output_dir(out, scans)  # refused before the work, not after it

    def floats(text: str | None, option: str, n: int | None) -> list[float] | None:
        if text is None:
            return None
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            values = []
        if not values or (n is not None and len(values) != n):
            raise InputError(f"{option} {text!r}: expected {n or 'comma-separated'} numbers")
        return values

    result = merge_clouds(scans, angles_deg=floats(angles, "--angles", len(scans)),
                          axis_point_mm=floats(axis_point, "--axis-point", 3),
                          axis_direction=floats(axis_dir, "--axis-dir", 3), poisson_depth=poisson_depth, rng=seed)
    with staged_output_dir(out) as staging:
        write_merged(staging, result)
    _console.info(f"{len(result['cloud'])} points from {len(scans)} scans, fitness "
                  f"{', '.join(f'{f:.2f}' for f in result['report']['fitness'])} -> {Path(out).resolve()}")
