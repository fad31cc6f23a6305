"""Photo gauging commands: ``asbuilt measure``, ``asbuilt mat``, ``asbuilt calibrate camera``, ``asbuilt reverse``."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer

from asbuilt.cli import _console
from asbuilt.errors import InputError

calibrate_app = typer.Typer(help="Calibrate cameras.", no_args_is_help=True)


def _check_positive(value: float | None, option: str) -> None:
    """A length option, when given, is a positive finite number of mm."""
    if value is not None and not (math.isfinite(value) and value > 0.0):
        raise InputError(f"{option} {value}: expected a positive length in mm")


def _parse_roi(text: str | None) -> tuple[int, int, int, int] | None:
    if text is None:
        return None
    try:
        x, y, w, h = (round(float(v)) for v in text.split(","))
    except ValueError:
        raise InputError(f"--roi {text!r}: expected x,y,w,h in pixels") from None
    if w <= 0 or h <= 0:
        raise InputError(f"--roi {text!r}: width and height must be positive")
    return x, y, w, h


def measure_command(
    images: Annotated[list[Path], typer.Argument(help="Photos (PNG, JPEG, TIFF...) of parts with the reference.")],
    reference: Annotated[str | None, typer.Option("--reference", help="circle:DIAMETER_MM (a round sticker).")] = None,
    markers: Annotated[
        str | None, typer.Option("--markers", help="ArUco mat layout JSON (asbuilt mat writes one), or A4/A3/letter.")
    ] = None,
    board: Annotated[
        str | None, typer.Option("--board", help="checker:COLSxROWS:SQUARE_MM or charuco:COLSxROWS:SQ:MARKER[:DICT].")
    ] = None,
    reference_color: Annotated[
        str | None, typer.Option("--reference-color", help="Sticker colour: red, green, blue, ..., #rrggbb.")
    ] = None,
    calibration: Annotated[
        Path | None, typer.Option("--calibration", help="camera.json from `asbuilt calibrate camera`.")
    ] = None,
    thickness: Annotated[
        float | None, typer.Option("--thickness", help="Part thickness in mm (solid, heights).")
    ] = None,
    roi: Annotated[str | None, typer.Option("--roi", help="x,y,w,h: look for parts only there (pixels).")] = None,
    tolerance: Annotated[
        float | None, typer.Option("--tolerance", help="Chord tolerance of the fitted primitives, mm.")
    ] = None,
    out: Annotated[Path, typer.Option("--out", help="Run folder (replaced when the run succeeds).")] = Path("measure"),
    json_output: Annotated[bool, typer.Option("--json", help="Print measurement.json on stdout.")] = False,
) -> None:
    """Measure parts in photos: profile, holes, dimensions -> DXF, SVG, STEP, STL, macros, report."""
    from asbuilt.io.rundir import check_output_dir, staged_output_dir
    from asbuilt.pipelines.measure import measure_photos, parse_reference, write_measurement

    _console.set_json_mode(json_output)
    check_output_dir(out, [*images, calibration, markers])
    _check_positive(tolerance, "--tolerance")
    spec = parse_reference(reference, markers, board, color=reference_color)
    with _console.progress("measuring") as progress:
        model, results = measure_photos(list(images), spec, calibration=calibration, thickness_mm=thickness,
                                        roi=_parse_roi(roi), tolerance_mm=tolerance, progress=progress)
    with staged_output_dir(out) as staging:
        write_measurement(staging, model, results)
    for warning in model.warnings:
        _console.warn(warning)
    if json_output:
        _console.out(model.to_json())
        return
    s = model.scale
    _console.info(f"scale: {s['method']}, {s['mm_per_px']:.5f} mm/px")
    for o in model.objects:
        b = o["bbox"]
        holes = ", ".join(f"Ø{h['circle']['diameter_mm']:.3f}" for h in o["holes"] if h["circle"]) or "none round"
        _console.info(f"part {o['id']}: {b['width_mm']:.3f} x {b['height_mm']:.3f} mm, area {o['area_mm2']:.1f} mm², "
                      f"{len(o['holes'])} hole(s): {holes}")
    _console.info(f"report: {Path(out).resolve() / 'report.html'}")


def mat_command(
    out: Annotated[Path, typer.Option("--out", help="PDF to write; the SVG and the layout JSON go beside it.")] = Path(
        "mat.pdf"),
    size: Annotated[str, typer.Option("--size", help="Paper: A5, A4, A3, letter.")] = "A4",
    dictionary: Annotated[str, typer.Option("--dictionary", help="ArUco dictionary.")] = "DICT_4X4_50",
    marker_mm: Annotated[float, typer.Option("--marker-mm", help="Marker side in mm.")] = 30.0,
    per_side: Annotated[int, typer.Option("--per-side", help="Markers along each edge (corners included).")] = 3,
) -> None:
    """Write a printable ArUco mat: PDF + SVG at true size, and its layout JSON for --markers."""
    from asbuilt.calibrate.mat import mat_layout, mat_pdf, mat_svg
    from asbuilt.io import atomic_write_bytes, atomic_write_text

    if out.suffix.lower() != ".pdf":
        raise InputError(f"--out {out}: expected a .pdf file name (the .svg and .json are written beside it)")
    if not (math.isfinite(marker_mm) and marker_mm > 0.0):
        raise InputError(f"--marker-mm {marker_mm}: the marker side must be a positive length in mm")
    layout = mat_layout(size, dictionary=dictionary, marker_mm=marker_mm, per_side=per_side)
    if not out.parent.is_dir():
        raise InputError(f"--out {out}: the folder {out.parent} does not exist")
    for target in (out, out.with_suffix(".svg"), out.with_suffix(".json")):  # all three, or none written
        if target.is_dir():
            raise InputError(f"--out {out}: {target} is a folder", hint="choose another --out")
    atomic_write_bytes(out, mat_pdf(layout))
    atomic_write_text(out.with_suffix(".svg"), mat_svg(layout))
    atomic_write_text(out.with_suffix(".json"), json.dumps(layout.to_dict(), indent=2) + "\n")
    _console.info(f"wrote {out}, {out.with_suffix('.svg').name} and {out.with_suffix('.json').name} "
                  f"({len(layout.ids)} markers); print at 100 % and check the 100 mm bar")


@calibrate_app.command("camera")
def calibrate_camera_command(
    images: Annotated[list[Path], typer.Argument(help="Photos of the board in different poses.")],
    board: Annotated[str, typer.Option("--board", help="checker:COLSxROWS:SQUARE_MM or charuco:...")],
    out: Annotated[Path, typer.Option("--out", help="Calibration JSON to write.")] = Path("camera.json"),
    model: Annotated[str, typer.Option("--model", help="Distortion terms: k1k2p1p2k3, k1k2p1p2, k1.")] = "k1k2p1p2k3",
    json_output: Annotated[bool, typer.Option("--json", help="Print the calibration on stdout.")] = False,
) -> None:
    """Calibrate a camera (K, distortion, RMS and per-view reprojection errors) from board photos."""
    from asbuilt.calibrate.board import BoardSpec
    from asbuilt.calibrate.camera import calibrate_camera
    from asbuilt.io import atomic_write_text, read_image

    _console.set_json_mode(json_output)
    if model not in ("k1k2p1p2k3", "k1k2p1p2", "k1"):
        raise InputError(f"--model {model!r}: use k1k2p1p2k3, k1k2p1p2 or k1")
    spec = BoardSpec.parse(board)
    pictures = [read_image(p) for p in images]
    result = calibrate_camera(pictures, spec, names=[p.name for p in images], model=model)
    text = json.dumps(result.to_dict(), indent=2) + "\n"
    atomic_write_text(out, text)
    for s in result.skipped:
        _console.warn(f"{s['image']}: skipped ({s['reason']})")
    for note in result.warnings:
        _console.warn(note)
    if json_output:
        _console.out(text)
    else:
        K = result.intrinsics.K
        _console.info(f"{len(result.per_view)} views, RMS {result.rms_px:.3f} px, fx {K[0, 0]:.2f} fy {K[1, 1]:.2f} "
                      f"cx {K[0, 2]:.2f} cy {K[1, 2]:.2f}; wrote {out}")


def reverse_command(
    top: Annotated[Path, typer.Option("--top", help="Photo from above (the part's x, y).")],
    front: Annotated[Path | None, typer.Option("--front", help="Photo from the front (x, z).")] = None,
    side: Annotated[Path | None, typer.Option("--side", help="Photo from the side, camera at +x (y, z).")] = None,
    reference: Annotated[
        str | None, typer.Option("--reference", help="circle:DIAMETER_MM: a round sticker seen in every view.")
    ] = None,
    markers: Annotated[str | None, typer.Option("--markers", help="ArUco mat layout JSON seen in every view.")] = None,
    board: Annotated[str | None, typer.Option("--board", help="checker:... or charuco:... seen in every view.")] = None,
    reference_color: Annotated[
        str | None, typer.Option("--reference-color", help="Sticker colour: red, green, blue, ..., #rrggbb.")
    ] = None,
    calibration: Annotated[
        Path | None, typer.Option("--calibration", help="camera.json from `asbuilt calibrate camera` (without it "
                                  "the camera's distance is found from the views' agreement).")
    ] = None,
    mode: Annotated[
        str, typer.Option("--mode", help="auto, extrude (uniform section: top profile x thickness) or intersect "
                                         "(silhouettes).")
    ] = "auto",
    tolerance: Annotated[
        float | None, typer.Option("--tolerance", help="Chord tolerance of the fitted primitives, mm.")
    ] = None,
    cameras: Annotated[
        str, typer.Option("--cameras", help="rig (mounted square to each other: a part turned in the top view is "
                                            "turned to the others) or handheld (the top photo's turn is its own).")
    ] = "rig",
    out: Annotated[Path, typer.Option("--out", help="Run folder (replaced when the run succeeds).")] = Path("reverse"),
    json_output: Annotated[bool, typer.Option("--json", help="Print reverse.json on stdout.")] = False,
) -> None:
    """Rebuild a part from its top and front (+ side) photos: part.step, part.stl, reverse.json, report."""
    from asbuilt.io.rundir import check_output_dir, staged_output_dir
    from asbuilt.pipelines.measure import parse_reference
    from asbuilt.pipelines.reverse import CAMERAS, MODES, reverse_views, write_reverse

    _console.set_json_mode(json_output)
    if mode not in MODES:
        raise InputError(f"--mode {mode!r}: use one of {', '.join(MODES)}")
    if cameras not in CAMERAS:
        raise InputError(f"--cameras {cameras!r}: use one of {', '.join(CAMERAS)}")
    if front is None and side is None:
        raise InputError("reverse needs --front or --side besides --top", hint="give --front (and --side)")
    check_output_dir(out, [top, front, side, calibration, markers])
    _check_positive(tolerance, "--tolerance")
    spec = parse_reference(reference, markers, board, color=reference_color)
    photos = {name: path for name, path in (("top", top), ("front", front), ("side", side)) if path is not None}
    resolved = [path.resolve() for path in photos.values()]
    if len(set(resolved)) < len(resolved):
        raise InputError("two views are the same photo file",
                         hint="give each of --top, --front and --side its own photo")
    with _console.progress("reverse engineering") as progress:
        model, result = reverse_views(photos, spec, calibration=calibration, mode=mode, tolerance_mm=tolerance,
                                      cameras=cameras, progress=progress)
    with staged_output_dir(out) as staging:
        write_reverse(staging, model, result)
    for warning in model.warnings:
        _console.warn(warning)
    if json_output:
        _console.out(model.to_json())
        return
    size = model.solid["size_mm"]
    thickness = model.method["thickness_mm"]
    _console.info(f"solid ({model.method['mode']}{'' if thickness is None else f', thickness {thickness:.3f} mm'}): "
                  f"{size[0]:.3f} x {size[1]:.3f} x {size[2]:.3f} mm, volume {model.solid['volume_mm3']:.0f} mm³")
    _console.info(f"report: {Path(out).resolve() / 'report.html'}")
