"""Structured-light jobs: write patterns, reconstruct a capture folder, calibrate a camera–projector pair.

Reconstruction: read the capture (checked against its manifest) -> decode (masks, unwrapping) ->
triangulate (camera frame) -> outlier filtering (grid neighbours, then Open3D's statistical filter)
-> grid mesh (shortest diagonal, edge limit) and optionally a watertight Poisson mesh -> the run
folder (:func:`write_reconstruction`): ``cloud.ply``, ``mesh.ply``, ``mesh.stl``, ``depth.png``,
``validity.png``, ``reconstruction.json``. A 2 MP capture set takes ~3 s on two idle cores, about
half of it reading the PNG frames and writing the ~380 MB of output files.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
import warnings as warnings_module
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from asbuilt.errors import AsbuiltWarning, InputError, ReconstructionError
from asbuilt.geometry import Mesh, PointCloud
from asbuilt.scan.structured_light.capture import MANIFEST, Capture, load_capture
from asbuilt.scan.structured_light.decode import Decoded, DecodeOptions, decode_capture
from asbuilt.scan.structured_light.mesh import grid_mesh, poisson_mesh
from asbuilt.scan.structured_light.patterns import PatternSequence
from asbuilt.scan.structured_light.triangulate import (
    ProCamCalibration,
    grid_outlier_mask,
    incidence_cosines,
    triangulate,
)

__all__ = [
    "RECONSTRUCTION_SCHEMA",
    "ReconstructionModel",
    "SlReconstruction",
    "calibrate_folders",
    "merge_clouds",
    "read_calibration",
    "reconstruct",
    "reconstruct_folder",
    "write_calibration",
    "write_merged",
    "write_patterns",
    "write_reconstruction",
]

log = logging.getLogger(__name__)

RECONSTRUCTION_SCHEMA = "asbuilt.sl.reconstruction/1"
_STEPS = ("reading", "decoding", "triangulation", "filtering", "meshing")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


class ReconstructionModel(_Strict):
    """``reconstruction.json``: the result of ``asbuilt sl reconstruct``."""

    schema_: Literal["asbuilt.sl.reconstruction/1"] = Field("asbuilt.sl.reconstruction/1", alias="schema")
    frame: str = Field(description="frame of the points: 'camera' (OpenCV axes, mm)")
    counts: dict[str, int] = Field(description="pixels, decoded, triangulated, points (after filtering), removed")
    coverage: float = Field(description="points / camera pixels, 0-1")
    decode: dict[str, Any] = Field(description="mask counts, decoding method per axis, thresholds")
    triangulation: dict[str, Any]
    mesh: dict[str, Any]
    depth_image: dict[str, Any] = Field(description="depth.png: uint16, depth_mm = value * scale_mm, 0 = none")
    calibration: dict[str, Any]
    timings_s: dict[str, float]
    files: list[str]
    warnings: list[str]
    provenance: dict[str, Any]

    def to_json(self) -> str:
        return self.model_dump_json(by_alias=True, indent=2)


@dataclass(frozen=True, slots=True)
class SlReconstruction:
    """Everything a reconstruction produced, before it is written.

    Attributes
    ----------
    report : ReconstructionModel
    cloud : PointCloud
        Kept points (camera frame), row-major pixel order; fields ``pixel_x``, ``pixel_y``,
        ``modulation``, ``ray_gap_mm``; colours from the white frame.
    mesh : Mesh
        Grid mesh over the kept points (vertex i = cloud point i).
    watertight : Mesh or None
        Poisson surface when asked for.
    depth_mm : (H, W) float64
        NaN where no point.
    valid : (H, W) bool
        Pixels with a kept point.
    decoded : Decoded or None
        None for the static-grid method.
    """

    report: ReconstructionModel
    cloud: PointCloud
    mesh: Mesh
    watertight: Mesh | None
    depth_mm: np.ndarray
    valid: np.ndarray
    decoded: Decoded | None


def read_calibration(path: str | Path) -> ProCamCalibration:
    """Read ``calib.json`` (:class:`InputError` naming the file when it is missing or malformed)."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        raise InputError(f"calibration {p} does not exist", hint="run `asbuilt sl calibrate` first") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"calibration {p}: cannot read JSON ({exc})") from None
    return ProCamCalibration.from_dict(data, where=str(p))


def write_calibration(path: str | Path, calibration: ProCamCalibration) -> None:
    """Write ``calib.json`` atomically."""
    from asbuilt.io import atomic_write_text

    atomic_write_text(Path(path), json.dumps(calibration.to_dict(), indent=2, allow_nan=False) + "\n")


def write_patterns(outdir: Path, sequence: PatternSequence) -> list[str]:
    """Write the pattern PNGs and ``patterns.json`` into ``outdir``; returns the file names."""
    from asbuilt.io import atomic_write_text, write_image

    files = []
    for i, entry in enumerate(sequence.entries):
        write_image(outdir / entry.pattern, sequence.image(i))
        files.append(entry.pattern)
    atomic_write_text(outdir / MANIFEST, json.dumps(sequence.to_manifest(), indent=2) + "\n")
    return [*files, MANIFEST]


def _colors(capture: Capture, decoded: Decoded) -> np.ndarray:
    """(H, W, 3) uint8 RGB of the white frame."""
    if capture.color is not None:
        return np.ascontiguousarray(capture.color[..., ::-1])
    grey = np.clip(np.rint(decoded.white * 255.0), 0, 255).astype(np.uint8)
    return np.repeat(grey[..., None], 3, axis=2)


def reconstruct(
    capture: Capture,
    calibration: ProCamCalibration,
    *,
    decode_options: DecodeOptions | None = None,
    filter_outliers: bool = True,
    statistical_filter: bool = False,
    watertight: bool = False,
    poisson_depth: int = 9,
    max_edge_factor: float = 6.0,
    min_incidence_cos: float = 0.3,
    progress: Callable[[int, int], None] | None = None,
    inputs: dict[str, Path] | None = None,
    extra_options: dict[str, Any] | None = None,
    where: str = "capture",
) -> SlReconstruction:
    """Decode, triangulate, filter and mesh one capture.

    Parameters
    ----------
    capture : Capture
    calibration : ProCamCalibration
        Must match the capture's camera and projector sizes.
    decode_options : DecodeOptions, optional
    filter_outliers : bool
        Drop points with fewer than 7 of their 8 grid neighbours close by (isolated points, mixed
        pixels at depth edges, the outermost ring of each region) and, with ``min_incidence_cos``,
        points at grazing incidence: linear in the pixels, ~0.15 s per 2 MP on two cores.
    statistical_filter : bool
        Then also Open3D's statistical outlier removal (20 neighbours, 3 sigma); off by default: it
        costs 2-4 s per 2 MP on two cores and finds little the grid filter left.
    watertight : bool
        Also build a Poisson surface of ``poisson_depth``.
    max_edge_factor : float
        Grid mesh and neighbour filter: longest edge in pixel footprints.
    min_incidence_cos : float
        With filtering, drop points seen or lit at grazing incidence (cosine of the angle between the
        grid normal and the camera or projector ray below this; 0 keeps all).
    inputs : dict, optional
        Files read (role -> path) for the provenance.
    where : str
        Name of the capture in error messages (its folder).
    """
    from asbuilt.report.provenance import provenance
    from asbuilt.segment import statistical_outlier_mask

    start = time.perf_counter()
    timings: dict[str, float] = {}
    t = start

    def step(name: str) -> None:
        nonlocal t
        now = time.perf_counter()
        timings[name] = round(now - t, 4)
        t = now
        if progress is not None:
            progress(_STEPS.index(name) + 1, len(_STEPS))

    calibration.check_sizes(capture.camera_size, capture.sequence.size, where=where)
    if capture.sequence.find("grid"):
        return _reconstruct_grid(capture, calibration, start=start, progress=progress, inputs=inputs,
                                 extra_options=extra_options)
    warnings: list[str] = []
    opt = decode_options or DecodeOptions()
    with warnings_module.catch_warnings(record=True) as caught:
        warnings_module.simplefilter("always", AsbuiltWarning)
        decoded = decode_capture(capture, opt)
    warnings += [str(w.message) for w in caught if issubclass(w.category, AsbuiltWarning)]
    step("decoding")
    tri = triangulate(decoded, calibration)
    step("triangulation")
    focal = float(calibration.camera.K[0, 0])
    keep = tri.valid.copy()
    removed_grid = removed_stat = 0
    if filter_outliers and keep.any():
        # 7 of 8 close neighbours: also drops the outermost ring of each region (mixed pixels at edges)
        grid_keep = grid_outlier_mask(tri.points_mm, keep, focal_px=focal, max_edge_factor=max_edge_factor,
                                      min_neighbors=7)
        if min_incidence_cos > 0:
            cam_cos, prj_cos = incidence_cosines(tri.points_mm, calibration)
            with np.errstate(invalid="ignore"):
                grid_keep &= ~((cam_cos < min_incidence_cos) | (prj_cos < min_incidence_cos))
        removed_grid = int(keep.sum() - grid_keep.sum())
        keep = grid_keep
        rows, cols = np.nonzero(keep)
        if statistical_filter and rows.size > 20:
            stat = statistical_outlier_mask(tri.points_mm[rows, cols], neighbors=20, std_ratio=3.0)
            removed_stat = int((~stat).sum())
            keep[rows[~stat], cols[~stat]] = False
    step("filtering")
    if keep.sum() < 3:
        raise ReconstructionError(
            f"only {int(keep.sum())} points survived triangulation and filtering "
            f"({decoded.counts()['valid']} pixels decoded)",
            hint="check that the calibration belongs to this rig and the part is in the projector's light")
    mesh, _index = grid_mesh(tri.points_mm, keep, focal_px=focal, max_edge_factor=max_edge_factor,
                             colors=_colors(capture, decoded))
    rows, cols = np.nonzero(keep)
    # PointCloud converts the fields to float64 (copies them): no conversion here
    fields = {"pixel_x": cols, "pixel_y": rows, "modulation": decoded.modulation[keep],
              "ray_gap_mm": tri.ray_gap_mm[keep]}
    # the mesh has one vertex per kept pixel in row-major order: the cloud's points
    cloud = PointCloud(mesh.vertices_mm, colors=mesh.vertex_colors, fields=fields)
    water = None
    if watertight:
        water = poisson_mesh(cloud.points_mm, depth=poisson_depth)
    step("meshing")

    counts = decoded.counts()
    n_pixels = counts["pixels"]
    n_points = int(keep.sum())
    if n_points < 0.05 * n_pixels:
        warnings.append(f"only {100 * n_points / n_pixels:.1f} % of the camera pixels gave a point: check the "
                        "exposure, the projector's focus and that the part fills the view")
    if counts["saturated"] > 0.01 * n_pixels:
        warnings.append(f"{100 * counts['saturated'] / n_pixels:.1f} % of the pixels are saturated in the white "
                        "frame and were dropped: lower the exposure")
    for name, rms in calibration.rms_px.items():
        if rms > 1.0:
            warnings.append(f"the calibration's {name} reprojection RMS is {rms:.2f} px (> 1 px): expect "
                            "millimetre-level errors")
    depth = np.where(keep, tri.depth_mm, np.nan)
    max_depth = float(np.nanmax(depth))
    scale = 10.0 ** math.ceil(math.log10(max(max_depth, 1e-9) / 65000.0))
    scale = max(scale, 0.001)
    gaps = tri.ray_gap_mm[keep]
    options = {"decode": opt.to_dict(), "filter_outliers": filter_outliers,
               "statistical_filter": statistical_filter, "watertight": watertight,
               "min_incidence_cos": min_incidence_cos,
               "poisson_depth": poisson_depth, "max_edge_factor": max_edge_factor, **(extra_options or {})}
    report = ReconstructionModel.model_validate(dict(
        frame="camera",
        counts={"pixels": n_pixels, "decoded": counts["valid"], "triangulated": int(tri.valid.sum()),
                "points": n_points, "removed_grid_outliers": removed_grid,
                "removed_statistical_outliers": removed_stat},
        coverage=n_points / n_pixels,
        decode={"masks": counts, "method": decoded.method, "options": opt.to_dict(),
                "projector_size": list(decoded.projector_size), "camera_size": list(capture.camera_size),
                "images": len(capture.images)},
        triangulation={"method": tri.method,
                       "median_ray_gap_mm": float(np.nanmedian(gaps)) if np.isfinite(gaps).any() else None,
                       "depth_range_mm": [float(np.nanmin(depth)), max_depth]},
        mesh={"kind": "grid (shortest diagonal)", "vertices": len(mesh.vertices_mm), "faces": len(mesh.faces),
              "max_edge_factor": max_edge_factor,
              "watertight": None if water is None else {"kind": "poisson", "depth": poisson_depth,
                                                        "vertices": len(water.vertices_mm),
                                                        "faces": len(water.faces)}},
        depth_image={"file": "depth.png", "scale_mm": scale, "invalid_value": 0},
        calibration={"rms_px": dict(calibration.rms_px), "baseline_mm": calibration.baseline_mm,
                     "camera_size": list(calibration.camera.size),
                     "projector_size": list(calibration.projector.size)},
        timings_s=timings,
        files=[],
        warnings=warnings,
        provenance=provenance(inputs=inputs or {}, options=options, seconds=time.perf_counter() - start,
                              timings=timings),
    ))
    return SlReconstruction(report, cloud, mesh, water, depth, keep, decoded)


def _reconstruct_grid(capture: Capture, calibration: ProCamCalibration, *, start: float,
                      progress: Callable[[int, int], None] | None, inputs: dict[str, Path] | None,
                      extra_options: dict[str, Any] | None) -> SlReconstruction:
    """The source's static-grid method (:mod:`asbuilt.scan.structured_light.grid`): corners, not pixels."""
    from asbuilt.report.provenance import provenance
    from asbuilt.scan.structured_light.grid import scan_grid

    t = time.perf_counter()
    grid = scan_grid(capture, calibration)
    timings = {"decoding": round(time.perf_counter() - t, 4)}
    if progress is not None:
        progress(len(_STEPS), len(_STEPS))
    w, h = capture.camera_size
    px = np.clip(np.rint(grid.camera_px).astype(np.int64), 0, [w - 1, h - 1])
    valid = np.zeros((h, w), dtype=bool)
    valid[px[:, 1], px[:, 0]] = True
    depth = np.full((h, w), np.nan)
    depth[px[:, 1], px[:, 0]] = grid.points_mm[:, 2]
    white = capture.image("white")
    grey = np.clip(white[px[:, 1], px[:, 0]].astype(np.float64) / capture.full_scale * 255.0, 0, 255).astype(np.uint8)
    colors = np.repeat(grey[:, None], 3, axis=1) if capture.color is None else \
        capture.color[px[:, 1], px[:, 0], ::-1]
    fields = {"pixel_x": grid.camera_px[:, 0], "pixel_y": grid.camera_px[:, 1],
              "lattice_i": grid.lattice[:, 0].astype(np.float64), "lattice_j": grid.lattice[:, 1].astype(np.float64),
              "ray_gap_mm": grid.gap_mm}
    cloud = PointCloud(grid.points_mm, colors=colors, fields=fields)
    mesh = Mesh(grid.mesh.vertices_mm, grid.mesh.faces, np.ascontiguousarray(colors))
    warnings = []
    if len(grid.points_mm) < 0.5 * grid.corners_found:
        warnings.append(f"only {len(grid.points_mm)} of {grid.corners_found} grid corners could be numbered from the "
                        "anchor: the walk stops at depth edges (a single grid cannot tell which line is which "
                        "across them); use Gray code for such parts")
    max_depth = float(np.nanmax(depth))
    scale = max(10.0 ** math.ceil(math.log10(max(max_depth, 1e-9) / 65000.0)), 0.001)
    options = {"method": "static grid", **(extra_options or {})}
    entry = capture.sequence.entries[capture.sequence.find("grid")[0]]
    report = ReconstructionModel.model_validate(dict(
        frame="camera",
        counts={"pixels": w * h, "decoded": grid.corners_found, "triangulated": len(grid.points_mm),
                "points": len(grid.points_mm), "removed_grid_outliers": 0, "removed_statistical_outliers": 0},
        coverage=len(grid.points_mm) / (w * h),
        decode={"method": {"decoding": "static grid", "grid_px": entry.grid_px,
                           "grid_origin": list(entry.grid_origin)},
                "corners_found": grid.corners_found, "corners_indexed": len(grid.points_mm),
                "projector_size": list(capture.sequence.size), "camera_size": [w, h],
                "images": len(capture.images)},
        triangulation={"method": "ray-ray (grid corners)", "median_ray_gap_mm": float(np.median(grid.gap_mm)),
                       "depth_range_mm": [float(np.nanmin(depth)), max_depth]},
        mesh={"kind": "lattice grid (shortest diagonal)", "vertices": len(mesh.vertices_mm),
              "faces": len(mesh.faces), "watertight": None},
        depth_image={"file": "depth.png", "scale_mm": scale, "invalid_value": 0},
        calibration={"rms_px": dict(calibration.rms_px), "baseline_mm": calibration.baseline_mm,
                     "camera_size": list(calibration.camera.size),
                     "projector_size": list(calibration.projector.size)},
        timings_s=timings, files=[], warnings=warnings,
        provenance=provenance(inputs=inputs or {}, options=options, seconds=time.perf_counter() - start,
                              timings=timings),
    ))
    return SlReconstruction(report, cloud, mesh, None, depth, valid, None)


def reconstruct_folder(
    capture_dir: str | Path,
    calibration_path: str | Path,
    *,
    patterns: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
    **options: Any,
) -> SlReconstruction:
    """:func:`reconstruct` of a capture folder with a ``calib.json`` (see :func:`load_capture`)."""
    from asbuilt.scan.structured_light.capture import read_manifest

    t = time.perf_counter()
    calibration = read_calibration(calibration_path)
    sequence = read_manifest(patterns) if patterns is not None else None
    capture = load_capture(capture_dir, sequence)
    if progress is not None:
        progress(1, len(_STEPS))
    inputs: dict[str, Path] = {"calibration": Path(calibration_path)}
    manifest = Path(patterns) if patterns is not None else Path(capture_dir) / MANIFEST
    if manifest.is_dir():
        manifest = manifest / MANIFEST
    inputs["patterns"] = manifest
    for entry in capture.sequence.entries:
        inputs[f"capture/{entry.capture}"] = Path(capture_dir) / entry.capture
    result = reconstruct(capture, calibration, progress=progress, inputs=inputs, where=str(capture_dir), **options)
    timings = {"reading": round(time.perf_counter() - t - sum(result.report.timings_s.values()), 4),
               **result.report.timings_s}
    report = result.report.model_copy(update={"timings_s": timings})
    return SlReconstruction(report, result.cloud, result.mesh, result.watertight, result.depth_mm, result.valid,
                            result.decoded)


def write_reconstruction(outdir: Path, result: SlReconstruction, *, stl: bool = True) -> list[str]:
    """Write the run folder; returns the file names written (also listed in ``reconstruction.json``).

    The files are written by a thread pool (numpy, OpenCV's PNG encoder and file writes release the
    GIL); ``reconstruction.json`` comes last, once the others are complete.
    """
    from asbuilt.io import atomic_write_text, write_image, write_mesh, write_point_cloud

    scale = float(result.report.depth_image["scale_mm"])

    def depth_png(path: Path) -> None:
        depth = np.where(result.valid, np.rint(np.nan_to_num(result.depth_mm) / scale), 0)
        write_image(path, np.clip(depth, 0, 65535).astype(np.uint16))

    writers: dict[str, Callable[[Path], None]] = {}
    if stl and len(result.mesh.faces):
        writers["mesh.stl"] = lambda path: write_mesh(path, result.mesh)  # the largest first
    writers["cloud.ply"] = lambda path: write_point_cloud(path, result.cloud)
    writers["mesh.ply"] = lambda path: write_mesh(path, result.mesh)
    if result.watertight is not None:
        watertight = result.watertight
        writers["watertight.ply"] = lambda path: write_mesh(path, watertight)
    writers["depth.png"] = depth_png
    writers["validity.png"] = lambda path: write_image(path, result.valid)
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        for future in [pool.submit(write, outdir / name) for name, write in writers.items()]:
            future.result()
    order = ("cloud.ply", "mesh.ply", "mesh.stl", "watertight.ply", "depth.png", "validity.png")
    files = [name for name in order if name in writers] + ["reconstruction.json"]
    report = result.report.model_copy(update={"files": files})
    atomic_write_text(outdir / "reconstruction.json", report.to_json() + "\n")
    return files


def load_captures(folders: Sequence[str | Path], patterns: str | Path | None = None) -> list[Capture]:
    """Read several capture folders (calibration views)."""
    from asbuilt.scan.structured_light.capture import read_manifest

    sequence = read_manifest(patterns) if patterns is not None else None
    return [load_capture(f, sequence) for f in folders]


def calibrate_folders(
    folders: Sequence[str | Path],
    board: str,
    *,
    patterns: str | Path | None = None,
    decode_options: DecodeOptions | None = None,
    window_px: float | None = None,
    fix_k3: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> ProCamCalibration:
    """Calibrate from capture folders of a board (one per pose); see :func:`calibrate_procam`.

    The result's ``info`` records the inputs (with SHA-256 of each manifest) and the wall time.
    """
    from asbuilt.calibrate.board import BoardSpec
    from asbuilt.report.provenance import provenance
    from asbuilt.scan.structured_light.calibrate import calibrate_procam

    start = time.perf_counter()
    spec = BoardSpec.parse(board)
    captures = load_captures(folders, patterns)
    result = calibrate_procam(captures, spec, decode_options=decode_options, window_px=window_px, fix_k3=fix_k3,
                              names=[str(f) for f in folders], progress=progress)
    manifests = {f"patterns/{i}": (Path(patterns) if patterns is not None else Path(f) / MANIFEST)
                 for i, f in enumerate(folders)}
    info = dict(result.info)
    info["provenance"] = provenance(inputs=manifests, options={"board": spec.to_str(), "window_px": window_px,
                                                               "fix_k3": fix_k3},
                                    seconds=time.perf_counter() - start)
    return ProCamCalibration(result.camera, result.projector, result.projector_from_camera, result.rms_px, info)


def merge_clouds(
    scans: Sequence[str | Path],
    *,
    angles_deg: Sequence[float] | None = None,
    axis_point_mm: Sequence[float] | None = None,
    axis_direction: Sequence[float] | None = None,
    poisson_depth: int = 9,
    rng: np.random.Generator | int | None = 0,
) -> dict[str, Any]:
    """Read clouds (``cloud.ply`` or run folders holding one), merge them (:func:`merge_scans`), mesh them.

    Returns ``{"cloud": PointCloud (field ``scan``), "mesh": Mesh, "report": dict}``.
    """
    from asbuilt.io import read_point_cloud
    from asbuilt.report.provenance import provenance
    from asbuilt.scan.structured_light.merge import merge_scans

    start = time.perf_counter()
    paths = [Path(s) / "cloud.ply" if Path(s).is_dir() else Path(s) for s in scans]
    clouds = [read_point_cloud(p) for p in paths]
    merged = merge_scans([c.points_mm for c in clouds], angles_deg=angles_deg, axis_point_mm=axis_point_mm,
                         axis_direction=axis_direction, rng=rng)
    mesh = poisson_mesh(merged.points_mm, depth=poisson_depth, viewpoint_mm=np.zeros(3))
    cloud = PointCloud(merged.points_mm, fields={"scan": merged.source.astype(np.float64)})
    options = {"angles_deg": None if angles_deg is None else list(angles_deg),
               "axis_point_mm": None if axis_point_mm is None else list(axis_point_mm),
               "axis_direction": None if axis_direction is None else list(axis_direction),
               "poisson_depth": poisson_depth}
    report = {"schema": "asbuilt.sl.merge/1", "frame": "camera frame of the first scan",
              "first_from_scan": [p.to_list() for p in merged.first_from_scan],
              "fitness": list(merged.fitness), "rmse_mm": list(merged.rmse_mm), "points": len(cloud),
              "mesh": {"kind": "poisson", "vertices": len(mesh.vertices_mm), "faces": len(mesh.faces)},
              "warnings": [], "provenance": provenance(inputs={f"scan/{i}": p for i, p in enumerate(paths)},
                                                       options=options, seconds=time.perf_counter() - start)}
    return {"cloud": cloud, "mesh": mesh, "report": report}


def write_merged(outdir: Path, result: dict[str, Any]) -> list[str]:
    """Write ``cloud.ply``, ``mesh.ply`` and ``merge.json``."""
    from asbuilt.io import atomic_write_text, write_mesh, write_point_cloud

    write_point_cloud(outdir / "cloud.ply", result["cloud"])
    write_mesh(outdir / "mesh.ply", result["mesh"])
    files = ["cloud.ply", "mesh.ply", "merge.json"]
    atomic_write_text(outdir / "merge.json", json.dumps({**result["report"], "files": files}, indent=2) + "\n")
    return files
