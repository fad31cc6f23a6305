"""Point-cloud clean-up before alignment: outliers, the support plane, clutter, a crop box.

The engines are Open3D's (statistical outlier removal, RANSAC plane segmentation, DBSCAN); this module
turns their index lists into masks over the *whole* input (NaN rows included) so that results keep
the input's order and count (the ``deviations.ply`` contract).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InputError, InvalidValueError
from asbuilt.geometry._arrays import frozen_array

__all__ = [
    "CleanupResult",
    "PlaneFit",
    "clean_scan",
    "crop_box_mask",
    "estimate_spacing_mm",
    "fit_support_plane",
    "main_cluster_mask",
    "statistical_outlier_mask",
]

log = logging.getLogger(__name__)


def _finite_rows(points_mm: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    points = np.asarray(points_mm, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InvalidValueError(f"points_mm: expected shape (N, 3), got {points.shape}")
    valid = np.asarray(np.isfinite(points).all(axis=1))
    return points, valid


def _o3d_cloud(points: np.ndarray):  # returns an open3d PointCloud; open3d loads lazily
    import open3d as o3d

    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points)))


def statistical_outlier_mask(
    points_mm: npt.ArrayLike, *, neighbors: int = 20, std_ratio: float = 3.0
) -> np.ndarray:
    """(N,) bool, True for points kept by Open3D's statistical outlier removal (NaN rows: False).

    A point is an outlier when its mean distance to its ``neighbors`` nearest points exceeds the
    population mean by ``std_ratio`` standard deviations.
    """
    points, valid = _finite_rows(points_mm)
    keep = np.zeros(len(points), dtype=bool)
    index = np.flatnonzero(valid)
    if index.size <= neighbors:
        keep[index] = True
        return keep
    _, kept = _o3d_cloud(points[index]).remove_statistical_outlier(nb_neighbors=neighbors, std_ratio=std_ratio)
    keep[index[np.asarray(kept, dtype=np.int64)]] = True
    return keep


@dataclass(frozen=True, slots=True)
class PlaneFit:
    """A plane ``normal · x + offset_mm = 0`` and the points within ``threshold_mm`` of it.

    Attributes
    ----------
    normal : (3,) float64
        Unit normal, oriented towards the part (the side holding more of the other points).
    offset_mm : float
    inlier_mask : (N,) bool
        Over the whole input: points within ``threshold_mm`` of the plane or below it.
    threshold_mm : float
        Half-width of the band, from the plane points' own scatter (4 robust sigmas).
    """

    normal: np.ndarray
    offset_mm: float
    inlier_mask: np.ndarray
    threshold_mm: float

    def signed_height_mm(self, points_mm: npt.ArrayLike) -> np.ndarray:
        """(N,) signed distance of points above the plane, in mm (positive on the part's side)."""
        return np.asarray(points_mm, dtype=np.float64) @ self.normal + self.offset_mm


def fit_support_plane(
    points_mm: npt.ArrayLike,
    *,
    threshold_mm: float,
    min_share: float = 0.15,
    rng: np.random.Generator | int | None = None,
    iterations: int = 2000,
) -> PlaneFit | None:
    """Find the plane the part stands on (RANSAC, as in source ``002_*``), or ``None`` if there is none.

    The dominant plane counts as a support plane only when it holds at least ``min_share`` of the
    points, at least 80 % of the other points lie on one side of it, and it is wider than their
    footprint (a table extends beyond what stands on it). The large flat face of a part scanned
    alone fails the last test and is kept.
    """
    import open3d as o3d

    points, valid = _finite_rows(points_mm)
    index = np.flatnonzero(valid)
    if index.size < 100:
        return None
    seed = int(np.random.default_rng(rng).integers(0, 2**31 - 1))
    o3d.utility.random.seed(seed)
    cloud = _o3d_cloud(points[index])
    model, inliers = cloud.segment_plane(distance_threshold=threshold_mm, ransac_n=3, num_iterations=iterations)
    inliers = np.asarray(inliers, dtype=np.int64)
    if inliers.size < min_share * index.size:
        return None
    normal = np.asarray(model[:3], dtype=np.float64)
    scale = np.linalg.norm(normal)
    normal, offset = normal / scale, float(model[3] / scale)
    rest = np.ones(index.size, dtype=bool)
    rest[inliers] = False
    heights = points[index[rest]] @ normal + offset
    if heights.size and np.median(heights) < 0:
        normal, offset, heights = -normal, -offset, -heights
    if heights.size and np.mean(heights > threshold_mm) < 0.8:
        return None  # the other points are not on one side: a plane through the part, not under it
    # a support plane is wider than what stands on it: its extent must exceed the rest's footprint
    plane_pts = points[index[inliers]]
    if heights.size:
        rest_pts = points[index[rest]]
        basis = np.linalg.svd(np.eye(3) - np.outer(normal, normal))[0][:, :2]
        # robust extents, so that a few outliers spread over the table do not widen the footprint
        span_plane = np.subtract(*np.percentile(plane_pts @ basis, [99, 1], axis=0))
        span_rest = np.subtract(*np.percentile(rest_pts @ basis, [90, 10], axis=0))
        if np.any(span_plane < 1.05 * span_rest):
            return None
    # Refit by least squares on the RANSAC inliers and narrow the band to the plane's own noise
    # (4 robust sigmas): the RANSAC radius is a search radius, and using it as the band would take
    # the bottom millimetres of the part along with the table.
    centroid = plane_pts.mean(axis=0)
    fitted = np.linalg.svd(plane_pts - centroid, full_matrices=False)[2][2]
    normal = fitted if np.dot(fitted, normal) > 0 else -fitted
    offset = -float(np.dot(normal, centroid))
    residual = plane_pts @ normal + offset
    band = float(min(threshold_mm, max(4.0 * 1.4826 * float(np.median(np.abs(residual - np.median(residual)))), 1e-6)))
    all_heights = np.where(valid, points @ normal + offset, np.nan)
    with np.errstate(invalid="ignore"):
        inlier_mask = valid & (all_heights <= band)  # the band, and what lies below the table
    return PlaneFit(frozen_array(normal, "normal", (3,)), offset, inlier_mask, float(band))


def main_cluster_mask(
    points_mm: npt.ArrayLike,
    *,
    eps_mm: float,
    min_points: int = 10,
    choose: Literal["largest", "central"] = "largest",
) -> np.ndarray:
    """(N,) bool: the points of one DBSCAN cluster (the largest, or the one nearest the centroid)."""
    points, valid = _finite_rows(points_mm)
    index = np.flatnonzero(valid)
    keep = np.zeros(len(points), dtype=bool)
    if index.size == 0:
        return keep
    labels = np.asarray(_o3d_cloud(points[index]).cluster_dbscan(eps=eps_mm, min_points=min_points))
    if labels.max(initial=-1) < 0:
        keep[index] = True  # no cluster structure: keep everything rather than nothing
        return keep
    ids, counts = np.unique(labels[labels >= 0], return_counts=True)
    if choose == "largest":
        chosen = ids[np.argmax(counts)]
    else:
        centre = np.median(points[index], axis=0)
        distance = [np.linalg.norm(np.median(points[index[labels == i]], axis=0) - centre) for i in ids]
        chosen = ids[int(np.argmin(distance))]
    keep[index[labels == chosen]] = True
    return keep


def crop_box_mask(points_mm: npt.ArrayLike, min_mm: npt.ArrayLike, max_mm: npt.ArrayLike) -> np.ndarray:
    """(N,) bool: points inside the axis-aligned box [min_mm, max_mm] (NaN rows: False)."""
    points, valid = _finite_rows(points_mm)
    low = frozen_array(min_mm, "min_mm", (3,))
    high = frozen_array(max_mm, "max_mm", (3,))
    if np.any(high <= low):
        raise InputError(f"crop box: max {high.tolist()} must exceed min {low.tolist()} on every axis")
    with np.errstate(invalid="ignore"):
        return valid & np.all((points >= low) & (points <= high), axis=1)


@dataclass(frozen=True, slots=True)
class CleanupResult:
    """Which input points take part, and why the others do not.

    Attributes
    ----------
    keep : (N,) bool
        Points that take part in alignment and comparison.
    reasons : dict of str to int
        How many points each step excluded (``nan``, ``crop``, ``outlier``, ``support_plane``, ``clutter``).
    support_plane : PlaneFit or None
    """

    keep: np.ndarray
    reasons: dict[str, int] = field(default_factory=dict)
    support_plane: PlaneFit | None = None


def clean_scan(
    points_mm: npt.ArrayLike,
    *,
    spacing_mm: float | None = None,
    remove_plane: bool = True,
    crop: tuple[npt.ArrayLike, npt.ArrayLike] | None = None,
    rng: np.random.Generator | int | None = None,
) -> CleanupResult:
    """Decide which scan points belong to the part: crop, outliers, support plane, main cluster.

    Parameters
    ----------
    points_mm : (N, 3) float64
        The scan; NaN rows are excluded.
    spacing_mm : float, optional
        Typical distance between neighbouring points; estimated from the data when omitted. Sets the
        plane band (3 spacings) and the cluster radius (4 spacings).
    remove_plane : bool
        Look for and exclude a support plane.
    crop : (min (3,), max (3,)), optional
        Keep only points inside this box.
    """
    points, valid = _finite_rows(points_mm)
    if not valid.any():
        raise InputError("the scan has no valid (finite) points", hint="check the file; NaN rows are not measurements")
    reasons = {"nan": int((~valid).sum())}
    keep = valid.copy()
    if crop is not None:
        inside = crop_box_mask(points, crop[0], crop[1])
        reasons["crop"] = int((keep & ~inside).sum())
        keep &= inside
    if spacing_mm is None:
        spacing_mm = estimate_spacing_mm(points[keep])
    inliers = statistical_outlier_mask(np.where(keep[:, None], points, np.nan))
    reasons["outlier"] = int((keep & ~inliers).sum())
    keep &= inliers
    plane = None
    if remove_plane:
        plane = fit_support_plane(np.where(keep[:, None], points, np.nan), threshold_mm=3.0 * spacing_mm, rng=rng)
        if plane is not None:
            reasons["support_plane"] = int((keep & plane.inlier_mask).sum())
            keep &= ~plane.inlier_mask
    if keep.sum() > 10:
        cluster = main_cluster_mask(np.where(keep[:, None], points, np.nan), eps_mm=4.0 * spacing_mm)
        reasons["clutter"] = int((keep & ~cluster).sum())
        keep &= cluster
    if not keep.any():
        raise InputError("clean-up left no points of the part", hint="check --crop, or pass --keep-plane")
    log.debug("clean-up excluded %s", reasons)
    return CleanupResult(keep, reasons, plane)


def estimate_spacing_mm(points_mm: np.ndarray, *, sample: int = 2000, rng: int = 0) -> float:
    """Median nearest-neighbour distance of (a sample of) the points, in mm."""
    from scipy.spatial import cKDTree

    points = points_mm[np.isfinite(points_mm).all(axis=1)]
    if len(points) < 2:
        raise InputError("need at least two points to estimate the point spacing")
    tree = cKDTree(points)
    gen = np.random.default_rng(rng)
    probe = points[gen.choice(len(points), size=min(sample, len(points)), replace=False)]
    distance, _ = tree.query(probe, k=2)
    return float(np.median(distance[:, 1]))
