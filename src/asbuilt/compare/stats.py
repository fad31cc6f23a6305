"""Deviation statistics: the ``deviation`` block of ``inspection.json`` and the per-face table.

Definitions (all over the measured points, NaN = excluded):

- ``mean_mm``, ``std_mm`` (population, ``ddof=0``), ``rms_mm = sqrt(mean(d²))``;
- ``hausdorff_mm = max |d|`` (scan -> CAD); ``hausdorff_symmetric_mm = max(hausdorff_mm, CAD -> scan)``
  where CAD -> scan is measured over the covered CAD area (:mod:`asbuilt.compare.coverage`), and is
  None when coverage was not computed;
- percentiles of the signed deviation by numpy's default ``linear`` method (type 7 of Hyndman &
  Fan): ``p05_mm``, ``p50_mm``, ``p95_mm``, ``p99_mm``;
- ``within_tolerance_pct``: percentage (0-100) within the band, None without a tolerance.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Final, Literal

import numpy as np
import numpy.typing as npt

from asbuilt.compare.tolerance import Tolerance, face_verdicts
from asbuilt.errors import InputError, InvalidValueError

if TYPE_CHECKING:
    from asbuilt.cad.part import CadPart
    from asbuilt.compare.coverage import CoverageResult
    from asbuilt.compare.deviation import DeviationResult, NominalSurface

__all__ = ["PERCENTILE_METHOD", "STATISTICS_KEYS", "deviation_statistics", "face_statistics"]

PERCENTILE_METHOD: Final[Literal["linear"]] = "linear"
"""``numpy.percentile`` method used for every percentile (numpy's default)."""

STATISTICS_KEYS = (
    "count", "excluded", "min_mm", "max_mm", "mean_mm", "std_mm", "rms_mm", "hausdorff_mm",
    "hausdorff_symmetric_mm", "p05_mm", "p50_mm", "p95_mm", "p99_mm", "within_tolerance_pct",
)  # fmt: skip
"""The keys of :func:`deviation_statistics`, in the order of the output contract."""


def deviation_statistics(
    distance_mm: npt.ArrayLike,
    *,
    tolerance: Tolerance | None = None,
    cad_to_scan_mm: float | None = None,
) -> dict[str, Any]:
    """Summary statistics of signed deviations (the ``deviation`` block of ``inspection.json``).

    Parameters
    ----------
    distance_mm : (N,) float64 array_like
        Signed deviations (mm), NaN for excluded points.
    tolerance : Tolerance, optional
        Band for ``within_tolerance_pct`` (None gives None).
    cad_to_scan_mm : float, optional
        Hausdorff distance CAD -> scan over the covered CAD
        (:attr:`CoverageResult.cad_to_scan_hausdorff_mm`); None gives ``hausdorff_symmetric_mm`` None.

    Returns
    -------
    dict
        Exactly the keys :data:`STATISTICS_KEYS`; ``count`` and ``excluded`` are int, the rest float
        (or None as stated above).

    Raises
    ------
    InputError
        No deviations, or all NaN.
    InvalidValueError
        Infinite deviations, or a non-1D input.
    """
    d = np.asarray(distance_mm, dtype=np.float64)
    if d.ndim != 1:
        raise InvalidValueError(f"deviation_statistics: expected shape (N,), got {tuple(d.shape)}")
    if np.isinf(d).any():
        raise InvalidValueError(f"deviation_statistics: {int(np.isinf(d).sum())} infinite deviation(s)")
    kept = d[np.isfinite(d)]
    if kept.size == 0:
        raise InputError(
            "deviation_statistics: no measured deviation" + (f" (all {d.size} NaN)" if d.size else ""),
            hint="nothing of the scan was kept; check the clean-up settings and the alignment",
        )
    hausdorff = float(np.max(np.abs(kept)))
    p05, p50, p95, p99 = np.percentile(kept, [5.0, 50.0, 95.0, 99.0], method=PERCENTILE_METHOD)
    symmetric = None if cad_to_scan_mm is None else max(hausdorff, float(cad_to_scan_mm))
    within = None
    if tolerance is not None:
        within = float(100.0 * np.count_nonzero(tolerance.contains(kept)) / kept.size)
    return {
        "count": int(kept.size),
        "excluded": int(d.size - kept.size),
        "min_mm": float(kept.min()),
        "max_mm": float(kept.max()),
        "mean_mm": float(kept.mean()),
        "std_mm": float(kept.std()),
        "rms_mm": float(np.sqrt(np.mean(kept * kept))),
        "hausdorff_mm": hausdorff,
        "hausdorff_symmetric_mm": symmetric,
        "p05_mm": float(p05),
        "p50_mm": float(p50),
        "p95_mm": float(p95),
        "p99_mm": float(p99),
        "within_tolerance_pct": within,
    }


def face_statistics(
    result: DeviationResult,
    surface: CadPart | NominalSurface,
    *,
    tolerance: Tolerance | None = None,
    coverage: CoverageResult | None = None,
) -> list[dict[str, Any]]:
    """Statistics per B-rep face (the ``faces`` list of ``inspection.json``, and ``faces.csv``).

    Parameters
    ----------
    result : DeviationResult
        From :func:`~asbuilt.compare.signed_distances` against a CAD part (``face_id`` set).
    surface : CadPart or NominalSurface
        The same CAD part (for the faces' surface kinds and exact areas).
    tolerance : Tolerance, optional
        For ``within_tolerance_pct`` and ``verdict`` (None without).
    coverage : CoverageResult, optional
        For ``coverage_pct`` (None without).

    Returns
    -------
    list of dict
        One per face, in face order: ``face_id``, ``surface_type``, ``area_mm2`` (exact B-rep area),
        ``count``, ``mean_mm``, ``rms_mm``, ``min_mm``, ``max_mm``, ``p95_mm``,
        ``within_tolerance_pct``, ``verdict`` (``"pass"``/``"fail"``; None when the face has no
        point or there is no tolerance), ``coverage_pct``. Statistics of a face without points are None.

    Raises
    ------
    InvalidValueError
        ``surface`` is not a CAD part, or ``result`` was not measured against one.
    """
    from asbuilt.compare._exact import describe_faces
    from asbuilt.compare.deviation import NominalSurface

    cad = surface.surface if isinstance(surface, NominalSurface) else surface
    faces = getattr(cad, "brep_faces", None)
    if faces is None:
        raise InvalidValueError("face_statistics: the nominal is a mesh; per-face statistics need a CAD part (STEP)")
    n_faces = len(faces)
    exact = surface.exact_faces if isinstance(surface, NominalSurface) else None
    kinds, areas = (exact.kinds, exact.area_mm2) if exact is not None else describe_faces(faces)
    face = np.asarray(result.face_id, dtype=np.int64)
    d = np.asarray(result.distance_mm, dtype=np.float64)
    if face.size and face.max() >= n_faces:
        raise InvalidValueError(f"face_statistics: face ids up to {face.max()} but the part has {n_faces} faces")
    if np.isfinite(d).any() and (face[np.isfinite(d)] < 0).all():
        raise InvalidValueError("face_statistics: the deviations were measured against a mesh (face_id = -1)")
    kept = np.isfinite(d) & (face >= 0)
    order = np.argsort(face[kept], kind="stable")
    values = d[kept][order]
    bounds = np.searchsorted(face[kept][order], np.arange(n_faces + 1))
    verdicts = face_verdicts(d, face, tolerance, n_faces) if tolerance is not None else [None] * n_faces
    covered = coverage.face_covered_pct if coverage is not None else None
    rows: list[dict[str, Any]] = []
    for index in range(n_faces):
        v = values[bounds[index]:bounds[index + 1]]
        row: dict[str, Any] = {
            "face_id": index,
            "surface_type": kinds[index],
            "area_mm2": float(areas[index]),
            "count": int(v.size),
            "mean_mm": None, "rms_mm": None, "min_mm": None, "max_mm": None, "p95_mm": None,
            "within_tolerance_pct": None,
            "verdict": verdicts[index],
            "coverage_pct": None if covered is None else float(covered[index]),
        }  # fmt: skip
        if v.size:
            row.update(
                mean_mm=float(v.mean()),
                rms_mm=float(np.sqrt(np.mean(v * v))),
                min_mm=float(v.min()),
                max_mm=float(v.max()),
                p95_mm=float(np.percentile(v, 95.0, method=PERCENTILE_METHOD)),
            )
            if tolerance is not None:
                row["within_tolerance_pct"] = float(100.0 * np.count_nonzero(tolerance.contains(v)) / v.size)
        rows.append(row)
    return rows
