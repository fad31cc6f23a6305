"""Compare a scan with its nominal CAD: signed deviations, coverage, statistics, tolerance verdicts.

Deviation sign: **positive = the scan point lies outside the nominal material** (excess), negative =
inside (missing material). Importing this package is cheap: Open3D and OCP load on first use.

Typical use::

    from asbuilt.compare import NominalSurface, Tolerance, signed_distances, deviation_statistics

    nominal = NominalSurface(cad_part)            # a Mesh or a CadPart (exact B-rep refinement)
    result = signed_distances(points_mm, nominal)
    cover = scan_coverage(points_mm, nominal, result, rng=0)
    stats = deviation_statistics(result.distance_mm, tolerance=Tolerance.symmetric(0.1),
                                 cad_to_scan_mm=cover.cad_to_scan_hausdorff_mm)
"""

from asbuilt.compare.coverage import COVERAGE_RADIUS_FACTOR, CoverageResult, scan_coverage
from asbuilt.compare.deviation import DeviationResult, NominalSurface, signed_distances
from asbuilt.compare.stats import STATISTICS_KEYS, deviation_statistics, face_statistics
from asbuilt.compare.tolerance import Tolerance, Verdict, face_verdicts, share_within_pct, verdict

__all__ = [
    "COVERAGE_RADIUS_FACTOR",
    "STATISTICS_KEYS",
    "CoverageResult",
    "DeviationResult",
    "NominalSurface",
    "Tolerance",
    "Verdict",
    "deviation_statistics",
    "face_statistics",
    "face_verdicts",
    "scan_coverage",
    "share_within_pct",
    "signed_distances",
    "verdict",
]
