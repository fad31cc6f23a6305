"""Alignment of a scan to its nominal CAD: coarse hypotheses, robust fine ICP, verification.

``align_scan_to_cad`` is the stage's entry point; ``refine`` is the fine registration alone; the
coarse generators live in :mod:`asbuilt.register.coarse`. Importing this package does not import
Open3D (it loads when a function needs it).
"""

from asbuilt.register.align import AlignmentResult, Candidate, align_scan_to_cad
from asbuilt.register.coarse import bbox_centroid_candidates, fpfh_ransac_candidates, principal_axes_candidates
from asbuilt.register.icp import IcpResult, MeshSurface, SampledSurface, refine, refine_batch

__all__ = [
    "AlignmentResult",
    "Candidate",
    "IcpResult",
    "MeshSurface",
    "SampledSurface",
    "align_scan_to_cad",
    "bbox_centroid_candidates",
    "fpfh_ransac_candidates",
    "principal_axes_candidates",
    "refine",
    "refine_batch",
]
