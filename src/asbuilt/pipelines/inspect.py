"""The inspection job: a scan against its nominal CAD -> aligned, signed deviations, verdict, outputs.

Steps: read (declared units) -> clean-up (which points take part; none is dropped from the output)
-> automatic alignment -> signed deviations on the exact B-rep (STEP/IGES) or the mesh -> coverage
of the CAD -> statistics, tolerance verdict, per-face table -> the run folder (see
:func:`write_inspection`).
"""

from __future__ import annotations

import logging
import math
import os
import time
import warnings as warnings_module
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from asbuilt.errors import AsbuiltWarning, InputError, RegistrationError
from asbuilt.frames import Rigid3
from asbuilt.geometry import Mesh, PointCloud
from asbuilt.geometry._arrays import finite_rows

__all__ = ["CAD_EXACT_FORMATS", "Inspection", "inspect_scan", "write_inspection"]

log = logging.getLogger(__name__)

CAD_EXACT_FORMATS = (".step", ".stp", ".iges", ".igs")
_MESH_ONLY_FORMATS = (".stl", ".obj", ".off", ".3mf", ".glb", ".gltf")
_STEPS = ("reading", "clean-up", "alignment", "deviations", "coverage", "statistics")
#: scan files at least this large (200k points of 3 float32) are read and cleaned up in a second process
#: while this one reads both files, prepares the CAD (STEP/IGES: ~2 s of OCCT work at 100k triangles)
#: and aligns the scan; a smaller clean-up would not outlast the ~0.8 s it takes to start that process
BACKGROUND_CLEANUP_BYTES = 200_000 * 12
#: scans with more finite points than this are aligned on the points a clean-up of a random subset of
#: this many keeps (the alignment itself uses at most 20k); at a million points that clean-up takes
#: ~0.6 s, the full one ~2.3 s. At 100k, the clean-up of scans with 30 % stray points over a large
#: table missed the table (found at 200k)
ALIGNMENT_SUBSET_POINTS = 200_000
#: when more of the subset's kept points than this share are excluded by the full clean-up, the scan is
#: aligned again on the full clean-up's points. A subset's clean-up that missed the support plane kept
#: 80-96 % such points (benchmark scans with 30 % stray points, subsets of 100k); stray points it kept
#: where the full one did not (its voxels are larger) made up at most 5 % (200k), which the robust
#: alignment bears
SUBSET_EXCLUDED_MAX = 0.10


@dataclass(frozen=True, slots=True)
class Inspection:
    """Everything an inspection produced, before it is written.

    Attributes
    ----------
    report : InspectionModel
        The ``inspection.json`` content.
    points_cad_mm : (N, 3) float64
        Every input point, in the input's order, moved into the CAD frame.
    deviation_mm : (N,) float64
        Signed deviation, NaN for excluded points.
    cad_mesh : Mesh
        The nominal surface as triangles (the tessellation for STEP).
    """

    report: Any
    points_cad_mm: np.ndarray
    deviation_mm: np.ndarray
    cad_mesh: Mesh


def _read_scan(path: Path, units: str) -> PointCloud:
    from asbuilt.io import read_mesh, read_point_cloud

    if path.suffix.lower() in _MESH_ONLY_FORMATS:
        mesh = read_mesh(path, units=units)
        return PointCloud(mesh.vertices_mm)
    return read_point_cloud(path, units=units)


def _read_cad(path: Path, units: str | None, chordal_tolerance_mm: float) -> Any:
    """The nominal: a :class:`~asbuilt.cad.CadPart` (STEP/IGES) or a :class:`Mesh`."""
    from asbuilt.io import read_cad, read_mesh

    if path.suffix.lower() in CAD_EXACT_FORMATS:
        return read_cad(path, units=units, chordal_tolerance_mm=chordal_tolerance_mm)
    mesh = read_mesh(path, units=units)
    if len(mesh.faces) == 0:
        raise InputError(f"{path.name}: the CAD mesh has no triangles", hint="give the nominal as STEP or a mesh")
    return mesh


def _core_free() -> bool:
    """Is a CPU core free for a second process now? (Linux: runnable tasks in /proc/loadavg, this one included.)

    The second process pays only on a free core: with the cores busy (measured with two other busy
    processes on this 2-core machine) its start and its own reading of the scan, ~1 s of CPU at 1M
    points, cost more than it hides (+1.2 s end to end). Elsewhere it is assumed free.
    """
    try:
        running = int(Path("/proc/loadavg").read_text().split()[3].split("/")[0])
    except (OSError, ValueError, IndexError):
        return True
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return running < cores


def _clean_scan_file(path: Path, units: str, **options: Any) -> Any:
    """:func:`asbuilt.segment.clean_scan` of the scan file ``path`` (read as :func:`inspect_scan` reads it)."""
    from asbuilt.segment import clean_scan

    with warnings_module.catch_warnings():
        warnings_module.simplefilter("ignore", AsbuiltWarning)  # the caller reads the file too and reports them
        scan = _read_scan(path, units)
    return clean_scan(scan.points_mm, **options)


@contextmanager
def _cleanup_running(path: Path, units: str, *, background: bool,
                     **options: Any) -> Iterator[Callable[[np.ndarray], Any]]:
    """Start the clean-up of the scan file ``path``; yield a call that returns its result.

    The call takes the (N, 3) points (mm) the caller read from ``path`` and returns
    :func:`asbuilt.segment.clean_scan` of them. With ``background`` the second process
    (:class:`~asbuilt.pipelines._worker.BackgroundCall`) reads the file and cleans it up from the start,
    overlapping what the caller does meanwhile (reading the scan, then the CAD with OCCT, whose calls
    hold the GIL, then aligning); the points given to the call are then not needed. Both give the same
    result for the same ``options`` (the rng included).
    """
    from asbuilt.segment import clean_scan

    if not background:
        yield lambda points_mm: clean_scan(points_mm, **options)
        return
    from asbuilt.pipelines._worker import BackgroundCall

    call = BackgroundCall(_clean_scan_file, path, units, **options)
    try:
        yield lambda points_mm: call.result()
    finally:
        call.close()


def _alignment_subset(points_mm: np.ndarray, gen: np.random.Generator) -> np.ndarray | None:
    """(ALIGNMENT_SUBSET_POINTS,) sorted random rows of the finite points of ``points_mm``, or None when
    there are no more finite points than that (the alignment then uses the full clean-up's)."""
    valid = np.flatnonzero(finite_rows(points_mm))
    if valid.size <= ALIGNMENT_SUBSET_POINTS:
        return None
    return np.sort(gen.choice(valid, ALIGNMENT_SUBSET_POINTS, replace=False))


def _check_relative_size(scan: PointCloud, cad: Mesh, scan_name: str, cad_name: str) -> str | None:
    """Stop when the scan and its CAD differ ~1000x in size (units m vs mm); warn at ~25x (inches).

    A scan may hold more than the part (a table around it) or less (a partial view), so only a
    factor of 100 or more is treated as certain.
    """
    low, high = scan.bounds_mm()
    scan_size = float(np.linalg.norm(high - low))
    if scan_size == 0.0:
        raise InputError(f"{scan_name}: all its finite points lie at one place ({np.round(low, 3).tolist()} mm): "
                         "it holds no surface to inspect", hint="check the scanner export")
    low, high = cad.bounds_mm()
    cad_size = float(np.linalg.norm(high - low))
    ratio = scan_size / max(cad_size, 1e-12)
    sizes = f"{scan_name} spans {scan_size:.4g} mm, {cad_name} {cad_size:.4g} mm"
    if ratio > 100.0 or ratio < 0.01:
        raise InputError(
            f"the scan and the CAD differ {max(ratio, 1 / ratio):.0f}x in size ({sizes}): "
            "they look to be in different units (m and mm?)",
            hint="declare the units of each file: --units for the scan, --cad-units for the CAD",
        )
    if 15.0 < 1.0 / ratio < 40.0:
        return (f"the scan is about {1 / ratio:.0f}x smaller than the CAD ({sizes}); if the scan is in inches, "
                "pass --units in")
    return None


def inspect_scan(
    scan_path: str | Path,
    cad_path: str | Path,
    *,
    tolerance: Any = None,
    units: str = "mm",
    cad_units: str | None = None,
    initial: Rigid3 | None = None,
    no_align: bool = False,
    remove_plane: bool = True,
    crop: tuple[Any, Any] | None = None,
    chordal_tolerance_mm: float = 0.01,
    exact: bool = True,
    rng: np.random.Generator | int | None = 0,
    progress: Callable[[int, int], None] | None = None,
) -> Inspection:
    """Inspect a scan against its nominal CAD.

    Parameters
    ----------
    scan_path : path
        Point cloud (PLY, PCD, XYZ/CSV, E57) or mesh (STL, OBJ, ...; its vertices are the points).
    cad_path : path
        STEP/IGES (exact B-rep distances) or a mesh (STL, OBJ, PLY, ...).
    tolerance : asbuilt.compare.Tolerance, optional
        Band for the verdict; no verdict without it.
    units, cad_units : str
        Units of the scan and of the CAD (``cad_units=None``: the file's own for STEP/IGES/3MF, else mm).
    initial : Rigid3, optional
        Approximate ``cad_from_scan`` to start the alignment from.
    no_align : bool
        The scan is already in the CAD frame.
    remove_plane : bool
        Look for and exclude the support plane the part stands on.
    crop : (min (3,), max (3,)), optional
        Crop box in the scan's frame (mm).
    chordal_tolerance_mm : float
        Tessellation tolerance for STEP/IGES (the exact B-rep corrects distances anyway).
    exact : bool
        Refine distances on the exact B-rep (STEP/IGES).
    rng : Generator, int or None
        Randomness of the alignment and sampling (default seeded: the same inputs give the same result).
    progress : callable(done, total), optional

    Notes
    -----
    ``provenance.timings_s`` holds the wall time of each step in turn. A scan of more than
    ``ALIGNMENT_SUBSET_POINTS`` finite points is aligned on the points that the clean-up of a random
    subset of that many keeps; the deviations are of the points the clean-up of the whole scan keeps.
    A scan file of at least ``BACKGROUND_CLEANUP_BYTES`` is, when a CPU core is free, read and cleaned
    up in a second process while this one reads both files, prepares the CAD for distances (both in
    ``reading``), cleans up the subset (``clean-up``) and aligns (``alignment``); ``clean-up`` then
    includes the wait for the second process after the alignment. The results are the same either way.
    """
    from asbuilt.compare import (
        NominalSurface,
        deviation_statistics,
        face_statistics,
        scan_coverage,
        signed_distances,
    )
    from asbuilt.register import align_scan_to_cad
    from asbuilt.report.models import InspectionModel
    from asbuilt.report.provenance import provenance
    from asbuilt.segment import clean_scan
    from asbuilt.segment.cloud import StrayTest

    start = time.perf_counter()
    timings: dict[str, float] = {}
    gen = np.random.default_rng(rng)
    scan_path, cad_path = Path(scan_path), Path(cad_path)

    reported = 0  # steps reported to ``progress`` so far

    def step(name: str, t0: float) -> float:
        """Add the time since ``t0`` to step ``name`` (a step may run in parts) and report progress."""
        nonlocal reported
        now = time.perf_counter()
        timings[name] = timings.get(name, 0.0) + now - t0
        if progress is not None and _STEPS.index(name) + 1 > reported:
            reported = _STEPS.index(name) + 1
            progress(reported, len(_STEPS))
        return now

    t = time.perf_counter()
    background = scan_path.is_file() and scan_path.stat().st_size >= BACKGROUND_CLEANUP_BYTES and _core_free()
    cleanup_gen, subset_gen = gen.spawn(2)
    with _cleanup_running(scan_path, units, background=background, remove_plane=remove_plane, crop=crop,
                          rng=cleanup_gen) as cleaned:
        with warnings_module.catch_warnings(record=True) as caught:
            warnings_module.simplefilter("always", AsbuiltWarning)
            scan = _read_scan(scan_path, units)
        if not scan.valid_mask.any():
            raise InputError(f"{scan_path.name}: the scan has no valid point (all NaN)",
                             hint="check the scanner export")
        with warnings_module.catch_warnings(record=True) as caught_cad:
            warnings_module.simplefilter("always", AsbuiltWarning)
            surface = NominalSurface(_read_cad(cad_path, cad_units, chordal_tolerance_mm), exact=exact)
        cad_mesh = surface.mesh  # the tessellation of a STEP; a mesh nominal, turned around if it was inside out
        warnings = [str(w.message) for w in [*caught, *caught_cad] if issubclass(w.category, AsbuiltWarning)]
        size_warning = _check_relative_size(scan, cad_mesh, scan_path.name, cad_path.name)
        if size_warning:
            warnings.append(size_warning)
        t = step("reading", t)
        # A large scan is aligned on what the clean-up of a random subset keeps (the alignment uses 20k
        # points at most) while the full clean-up, which decides the points the deviations cover, runs in
        # the second process (or here, first). When the subset's clean-up kept points the full one
        # excludes (sparse subsets hide a support plane among many stray points), or that alignment
        # failed, the scan is aligned again on the full clean-up's points; so the result does not depend
        # on where the full clean-up ran.
        subset = _alignment_subset(scan.points_mm, subset_gen)
        if subset is None or not background:
            cleanup = cleaned(scan.points_mm)
        alignment = None
        if subset is not None:
            try:
                subset = subset[clean_scan(scan.points_mm[subset], remove_plane=remove_plane, crop=crop,
                                           rng=subset_gen).keep]
                t = step("clean-up", t)
                alignment = align_scan_to_cad(scan.points_mm[subset], cad_mesh, initial=initial,
                                              no_align=no_align, rng=gen)
            except (InputError, RegistrationError) as exc:  # the full clean-up's points decide below
                log.info("the alignment on the clean-up of a subset failed (%s); aligning on the full "
                         "clean-up's points", exc)
            t = step("alignment", t)
            if background:
                cleanup = cleaned(scan.points_mm)  # the wait for the second process
            if alignment is not None and float(np.mean(~cleanup.keep[subset])) > SUBSET_EXCLUDED_MAX:
                log.info("the full clean-up excludes more than %.0f %% of the points the subset's kept; aligning "
                         "on the full clean-up's points", 100.0 * SUBSET_EXCLUDED_MAX)
                alignment = None
        t = step("clean-up", t)
        if alignment is None:
            alignment = align_scan_to_cad(scan.points_mm[cleanup.keep], cad_mesh, initial=initial,
                                          no_align=no_align, rng=gen)
            t = step("alignment", t)
    keep = cleanup.keep
    warnings += list(alignment.warnings)
    cad_from_scan = alignment.cad_from_scan
    points_cad = cad_from_scan.apply(scan.points_mm)

    query = np.where(keep[:, None], points_cad, np.nan)
    with ThreadPoolExecutor(max_workers=1) as pool:
        # the stray test's KD-tree needs only the points: SciPy builds it without the GIL, in a
        # second thread beside the distances (0.2 s at 1M points)
        preparing = pool.submit(StrayTest, query)
        deviation = signed_distances(query, surface)
        stray_test = preparing.result()
    # stray points near the surface pass the density test of the clean-up; among the points with
    # unusual deviations (beyond 4 robust sigmas), those that lie off their neighbours' surface or whose
    # deviation stands apart from their neighbours' go
    distance = np.asarray(deviation.distance_mm)
    centre = float(np.nanmedian(distance))
    spread = 1.4826 * float(np.nanmedian(np.abs(distance - centre)))
    with np.errstate(invalid="ignore"):
        unusual = np.abs(distance - centre) > 4.0 * spread
    normal = np.full((len(distance), 3), np.nan)
    measured = deviation.triangle_id >= 0
    normal[measured] = surface.query.face_normals[deviation.triangle_id[measured]]
    strays = stray_test.mask(unusual, deviation_mm=distance, surface_normal=normal)
    if strays.any():
        keep = keep & ~strays
        deviation = deviation.excluding(strays)
        distance = np.asarray(deviation.distance_mm)
    reasons = {**cleanup.reasons, "stray": int(strays.sum())}
    t = step("deviations", t)

    coverage = scan_coverage(query, surface, deviation, rng=gen, points_tree=stray_test.tree)
    if coverage.covered_pct < 50.0:
        warnings.append(
            f"the scan covers only {coverage.covered_pct:.1f} % of the CAD surface: statistics describe the "
            "covered part only"
        )
    t = step("coverage", t)

    stats = deviation_statistics(distance, tolerance=tolerance, cad_to_scan_mm=coverage.cad_to_scan_hausdorff_mm)
    verdict = None
    if tolerance is not None:
        verdict = "pass" if bool(np.all(tolerance.contains(distance[np.isfinite(distance)]))) else "fail"
    faces = face_statistics(deviation, surface, tolerance=tolerance, coverage=coverage) if surface.is_cad else []
    step("statistics", t)

    options = {
        "units": units, "cad_units": cad_units, "no_align": no_align, "remove_plane": remove_plane,
        "crop": None if crop is None else [np.asarray(c, dtype=float).tolist() for c in crop],
        "initial": None if initial is None else initial.to_list(), "exact": exact,
        "chordal_tolerance_mm": chordal_tolerance_mm,
        "tolerance": None if tolerance is None else {"upper_mm": tolerance.upper_mm, "lower_mm": tolerance.lower_mm},
    }
    report = InspectionModel.model_validate(dict(
        alignment=alignment.to_dict(),
        deviation=stats,
        tolerance=options["tolerance"],
        verdict=verdict,
        faces=[_finite(f) for f in faces],
        coverage={"covered_pct": coverage.covered_pct, "radius_mm": coverage.radius_mm,
                  "cad_to_scan_hausdorff_mm": coverage.cad_to_scan_hausdorff_mm},
        cleanup={"kept": int(keep.sum()), "input_points": len(scan), "excluded_by": reasons,
                 "support_plane": None if cleanup.support_plane is None else {
                     "normal": cleanup.support_plane.normal.tolist(), "offset_mm": cleanup.support_plane.offset_mm}},
        method={"distance": surface.method, "nominal": "exact B-rep" if surface.is_cad else "mesh",
                "cad_triangles": len(cad_mesh.faces)},
        warnings=warnings,
        provenance=provenance(inputs={"scan": scan_path, "cad": cad_path}, options=options,
                              seconds=time.perf_counter() - start, timings=timings),
    ))
    return Inspection(report, points_cad, distance, cad_mesh)


def _finite(row: dict[str, Any]) -> dict[str, Any]:
    """JSON has no NaN: NaN statistics of empty faces become null."""
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}


def write_inspection(outdir: Path, inspection: Inspection) -> list[str]:
    """Write the run folder: inspection.json, deviations.ply, colormap.glb, histogram.png, snapshots.png,
    faces.csv (STEP only) and report.html. Returns the file names written."""
    import csv
    import io as _io

    from asbuilt.io import atomic_write_bytes, atomic_write_text, write_point_cloud
    from asbuilt.report.figures import ColorScale, colors_for, histogram_png, snapshots_png
    from asbuilt.report.inspection_page import inspection_page

    report = inspection.report
    tol = report.tolerance
    scale = ColorScale.for_deviations(
        inspection.deviation_mm, lower_tol_mm=None if tol is None else tol.lower_mm,
        upper_tol_mm=None if tol is None else tol.upper_mm,
    )
    with ThreadPoolExecutor(max_workers=1) as pool:
        # the snapshots (0.4 s at 1M points, mostly NumPy) are drawn in a second thread beside the rest
        snapshots = pool.submit(snapshots_png, inspection.points_cad_mm, inspection.deviation_mm, scale)
        colors = colors_for(inspection.deviation_mm, scale)
        cloud = PointCloud(inspection.points_cad_mm, colors=colors, fields={"deviation": inspection.deviation_mm})
        atomic_write_text(outdir / "inspection.json", report.to_json())
        write_point_cloud(outdir / "deviations.ply", cloud)
        write_point_cloud(outdir / "colormap.glb", cloud)  # the GLB writer leaves the NaN rows out itself
        atomic_write_bytes(outdir / "histogram.png", histogram_png(inspection.deviation_mm, scale))
        atomic_write_bytes(outdir / "snapshots.png", snapshots.result())
    files = ["inspection.json", "deviations.ply", "colormap.glb", "histogram.png", "snapshots.png"]
    if report.faces:
        buffer = _io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=list(report.faces[0].keys()))
        writer.writeheader()
        writer.writerows(report.faces)
        atomic_write_text(outdir / "faces.csv", buffer.getvalue())
        files.append("faces.csv")
    atomic_write_text(outdir / "report.html", inspection_page(inspection, scale, colors))
    files.append("report.html")
    return files
