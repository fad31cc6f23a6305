"""Segmentation: which points (or pixels) belong to the part.

Clean-up decides which points take part in alignment and comparison; it never removes points from a
result. Every function here returns a boolean mask over the input, in the input's order.
"""

from asbuilt.segment.cloud import (
    CleanupResult,
    PlaneFit,
    VoxelGroups,
    clean_scan,
    crop_box_mask,
    estimate_spacing_mm,
    fit_support_plane,
    main_cluster_mask,
    neighbourhood_scale_mm,
    statistical_outlier_mask,
    stray_point_mask,
)

__all__ = [
    "CleanupResult",
    "PlaneFit",
    "VoxelGroups",
    "clean_scan",
    "crop_box_mask",
    "estimate_spacing_mm",
    "fit_support_plane",
    "main_cluster_mask",
    "neighbourhood_scale_mm",
    "statistical_outlier_mask",
    "stray_point_mask",
]
