"""Coarse registration: pose hypotheses (``cad_from_scan``) for the fine stage to refine and verify.

No single global method is trusted (DESIGN §11): each generator below proposes poses and
:func:`asbuilt.register.align_scan_to_cad` refines every one and keeps the best by a robust score.

- :func:`bbox_centroid_candidates` — the ``002_*`` source method: the scan is assumed to be roughly in
  the CAD's orientation already; bounding-box centres or centroids are brought together.
- :func:`principal_axes_candidates` — principal axes of scan and CAD matched under all 24 proper
  sign/axis permutations (PCA alone cannot tell an axis from its opposite or order near-equal axes).
- :func:`fpfh_ransac_candidates` — FPFH features + RANSAC (Open3D), several runs with different seeds.

All points in mm.
"""

from __future__ import annotations

import itertools
import logging
from typing import Any

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InputError
from asbuilt.frames import Rigid3
from asbuilt.register._surface import voxel_subsample

__all__ = [
    "bbox_centroid_candidates",
    "fpfh_ransac_candidates",
    "principal_axes_candidates",
    "proper_axis_permutations",
]

log = logging.getLogger(__name__)


def _finite(points_mm: npt.ArrayLike, name: str, minimum: int = 3) -> np.ndarray:
    p = np.asarray(points_mm, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"{name}: expected shape (N, 3), got {p.shape}")
    p = p[np.isfinite(p).all(axis=1)]
    if p.shape[0] < minimum:
        raise InputError(f"{name}: {p.shape[0]} finite point(s), at least {minimum} needed")
    return p


def proper_axis_permutations() -> np.ndarray:
    """The 24 signed permutation matrices with determinant +1 (the rotation group of a cube).

    Returns
    -------
    (24, 3, 3) float64
    """
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[np.arange(3), perm] = signs
            if np.linalg.det(m) > 0:
                out.append(m)
    return np.array(out)


def bbox_centroid_candidates(scan_points_mm: npt.ArrayLike, cad_points_mm: npt.ArrayLike) -> list[Rigid3]:
    """Translations that bring the scan onto the CAD without rotating it (the ``002_*`` method).

    Parameters
    ----------
    scan_points_mm : (N, 3) float64
        Scan points in the scan frame (mm); NaN rows ignored.
    cad_points_mm : (M, 3) float64
        Area-uniform samples of the CAD surface (or its vertices), CAD frame (mm).

    Returns
    -------
    list of Rigid3
        Two ``cad_from_scan`` poses with identity rotation: bounding-box centres aligned, centroids
        aligned.
    """
    scan = _finite(scan_points_mm, "scan_points_mm", 1)
    cad = _finite(cad_points_mm, "cad_points_mm", 1)
    box_scan = (scan.min(axis=0) + scan.max(axis=0)) / 2.0
    box_cad = (cad.min(axis=0) + cad.max(axis=0)) / 2.0
    return [
        Rigid3(np.eye(3), box_cad - box_scan),
        Rigid3(np.eye(3), cad.mean(axis=0) - scan.mean(axis=0)),
    ]


def _principal_frame(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    centroid = points.mean(axis=0)
    cov = np.cov((points - centroid).T)
    _, vectors = np.linalg.eigh(cov)
    return centroid, vectors[:, ::-1]  # columns: major, middle, minor axis


def principal_axes_candidates(scan_points_mm: npt.ArrayLike, cad_points_mm: npt.ArrayLike) -> list[Rigid3]:
    """24 poses mapping the scan's principal axes onto the CAD's, one per proper sign/axis permutation.

    Parameters
    ----------
    scan_points_mm : (N, 3) float64
        Scan points (mm); best spread evenly over the visible surface (e.g. one point per voxel), since
        the axes are those of the points' covariance. NaN rows ignored.
    cad_points_mm : (M, 3) float64
        Area-uniform samples of the CAD surface (mm).

    Returns
    -------
    list of Rigid3
        24 ``cad_from_scan`` poses ``R = V_cad S V_scanᵀ`` for every signed permutation ``S`` with
        ``det R = +1``, each translated so that the scan's centroid lands on the CAD's. For a partial
        scan the centroids differ by up to the hidden part's offset; the fine stage removes that.
    """
    scan = _finite(scan_points_mm, "scan_points_mm")
    cad = _finite(cad_points_mm, "cad_points_mm")
    c_scan, v_scan = _principal_frame(scan)
    c_cad, v_cad = _principal_frame(cad)
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            s = np.zeros((3, 3))
            s[np.arange(3), perm] = signs
            rotation = v_cad @ s @ v_scan.T
            if np.linalg.det(rotation) > 0:  # v_scan, v_cad may be mirrored: keep the proper half
                out.append(Rigid3(rotation, c_cad - rotation @ c_scan))
    return out


def _fpfh(points: np.ndarray, voxel_mm: float) -> tuple[Any, Any]:
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.0 * voxel_mm, max_nn=30))
    # the same orientation rule on both sides (away from the centroid), so that their sign errors
    # in concave regions correlate instead of making the features disagree
    normals = np.asarray(pcd.normals)
    away = np.einsum("ni,ni->n", normals, points - points.mean(axis=0)) < 0
    normals[away] *= -1.0
    pcd.normals = o3d.utility.Vector3dVector(normals)
    compute: Any = o3d.pipelines.registration.compute_fpfh_feature  # its stubs ask for an index argument
    feature = compute(
        pcd, o3d.geometry.KDTreeSearchParamHybrid(radius=5.0 * voxel_mm, max_nn=100)
    )
    return pcd, feature


def _feature_matches(scan_feature: Any, cad_feature: Any) -> np.ndarray:
    """(k, 2) int32 (scan, CAD) index pairs of nearest FPFH features, Open3D's mutual-filter rule.

    As in ``registration_ransac_based_on_feature_matching(mutual_filter=True)``: the mutual nearest
    neighbours when they are at least a tenth of the scan points, else every scan point's nearest CAD
    feature.
    """
    from scipy.spatial import cKDTree

    fs = np.asarray(scan_feature.data, dtype=np.float64).T
    fc = np.asarray(cad_feature.data, dtype=np.float64).T
    _, scan_to_cad = cKDTree(fc).query(fs)
    _, cad_to_scan = cKDTree(fs).query(fc)
    rows = np.arange(fs.shape[0])
    mutual = cad_to_scan[scan_to_cad] == rows
    if mutual.sum() >= 0.1 * fs.shape[0]:
        rows = rows[mutual]
    return np.column_stack([rows, scan_to_cad[rows]]).astype(np.int32)


def fpfh_ransac_candidates(
    scan_points_mm: npt.ArrayLike,
    cad_points_mm: npt.ArrayLike,
    *,
    voxel_mm: float,
    n_runs: int = 3,
    rng: np.random.Generator | int | None = None,
    max_iterations: int = 20_000,
    max_points: int = 2500,
) -> list[Rigid3]:
    """Global registration by FPFH features + RANSAC (Open3D), several runs with different seeds.

    Parameters
    ----------
    scan_points_mm : (N, 3) float64
        Scan points (mm); NaN rows ignored. Subsampled to one point per voxel inside.
    cad_points_mm : (M, 3) float64
        Samples of the CAD surface (mm), denser than ``voxel_mm``.
    voxel_mm : float
        Feature scale (mm): normals from a 2-voxel radius, FPFH from a 5-voxel radius, RANSAC inlier
        distance 1.5 voxels.
    n_runs : int
        Independent RANSAC runs; each gives one candidate.
    rng : numpy.random.Generator or int or None
        Seeds of the runs and of the subsampling. Open3D's RANSAC draws from its own global generator,
        which is re-seeded from ``rng`` before each run; it is multi-threaded, so runs are repeatable
        only up to thread scheduling.
    max_iterations : int
        RANSAC iterations per run.
    max_points : int
        Cap on the points per side fed to the features.

    Returns
    -------
    list of Rigid3
        Up to ``n_runs`` ``cad_from_scan`` poses (runs that find no consensus are left out).
    """
    import open3d as o3d

    if not voxel_mm > 0:
        raise InputError(f"fpfh_ransac_candidates: voxel_mm must be > 0, got {voxel_mm}")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    scan = _finite(scan_points_mm, "scan_points_mm", 10)
    cad = _finite(cad_points_mm, "cad_points_mm", 10)
    scan = scan[voxel_subsample(scan, voxel_mm, max_points=max_points, rng=gen)]
    cad = cad[voxel_subsample(cad, voxel_mm, max_points=max_points, rng=gen)]
    if scan.shape[0] < 10 or cad.shape[0] < 10:
        return []
    scan_pcd, scan_feature = _fpfh(scan, voxel_mm)
    cad_pcd, cad_feature = _fpfh(cad, voxel_mm)
    # the feature matches are the same for every run: found once here (what Open3D's
    # registration_ransac_based_on_feature_matching redoes on each call, ~0.07 s of its ~0.18 s per run)
    correspondences = o3d.utility.Vector2iVector(_feature_matches(scan_feature, cad_feature))
    reg = o3d.pipelines.registration
    distance = 1.5 * voxel_mm
    out = []
    for _ in range(n_runs):
        o3d.utility.random.seed(int(gen.integers(0, 2**31 - 1)))
        result = reg.registration_ransac_based_on_correspondence(
            scan_pcd, cad_pcd, correspondences, distance,
            reg.TransformationEstimationPointToPoint(False), 3,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(distance)],
            reg.RANSACConvergenceCriteria(max_iterations, 0.999),
        )
        if result.fitness <= 0.0:
            continue
        m = np.asarray(result.transformation)
        u, _, vt = np.linalg.svd(m[:3, :3])
        rotation = u @ vt
        if np.linalg.det(rotation) < 0:
            continue
        out.append(Rigid3(rotation, m[:3, 3]))
    log.debug("fpfh/ransac: %d of %d runs gave a pose", len(out), n_runs)
    return out
