"""Segmentation: which points (or pixels) belong to the part.

Clean-up decides which points take part in alignment and comparison; it never removes points from a
result. Every function here returns a boolean mask over the input, in the input's order.

Point clouds (:mod:`asbuilt.segment.cloud`): support plane, isolated points, main cluster, crop box,
stray points. Photos (:mod:`asbuilt.segment.image`): focus and exposure checks, GrabCut part masks;
these load lazily, on first use, so that importing this package loads no OpenCV.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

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
    "ImageQuality",
    "PartMask",
    "PlaneFit",
    "VoxelGroups",
    "check_image_quality",
    "clean_scan",
    "crop_box_mask",
    "estimate_spacing_mm",
    "fit_support_plane",
    "main_cluster_mask",
    "neighbourhood_scale_mm",
    "segment_parts",
    "statistical_outlier_mask",
    "stray_point_mask",
]

_LAZY = {"ImageQuality": "image", "PartMask": "image", "check_image_quality": "image", "segment_parts": "image"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(import_module(f"asbuilt.segment.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'asbuilt.segment' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
