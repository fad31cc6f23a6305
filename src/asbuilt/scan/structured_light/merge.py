"""Several scans of one part (turntable angles, or poses unknown) merged into one cloud in the first scan's frame.

Each scan is a point cloud in its camera frame. Scan ``k`` is brought into scan 0's frame by
``first_from_scan[k]``, found by ``asbuilt.register``'s robust point-to-plane ICP against the points
merged so far, started from

* the **turntable** pose when angles are given: the part turned by ``angle_k`` about the table's axis,
  so the scan is turned back by ``-angle_k`` about that axis (``axis_point_mm``, ``axis_direction``
  in the camera frame: the turntable's centre and its upward normal), or
* **global registration** otherwise: FPFH + RANSAC hypotheses (several seeds), each refined by ICP, the
  one with the best inlier share kept.

The support plane (the turntable's top) does not turn with the part: remove it first
(``exclude_plane``, RANSAC from :mod:`asbuilt.segment`), or it would pull the part back.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InputError, RegistrationError
from asbuilt.frames import Rigid3

__all__ = ["MergedScans", "merge_scans", "turntable_pose"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class MergedScans:
    """Scans in one frame.

    Attributes
    ----------
    points_mm : (N, 3) float64
        All kept points in scan 0's frame.
    source : (N,) int64
        Index of the scan each point came from.
    first_from_scan : tuple of Rigid3
        Pose of each scan in scan 0's frame (the first is the identity).
    fitness, rmse_mm : tuple of float
        ICP inlier share and RMS of each registration (1.0 and 0.0 for scan 0).
    """

    points_mm: np.ndarray
    source: np.ndarray
    first_from_scan: tuple[Rigid3, ...]
    fitness: tuple[float, ...]
    rmse_mm: tuple[float, ...]


def turntable_pose(angle_deg: float, axis_point_mm: npt.ArrayLike, axis_direction: npt.ArrayLike) -> Rigid3:
    """``first_from_scan`` for a part turned by ``angle_deg`` about the axis (camera frame): turn back by -angle."""
    d = np.asarray(axis_direction, dtype=np.float64).reshape(3)
    d = d / np.linalg.norm(d)
    p = np.asarray(axis_point_mm, dtype=np.float64).reshape(3)
    rot = Rigid3.from_rotvec(-np.radians(angle_deg) * d)
    return Rigid3(rot.rotation, p - rot.rotation @ p)


def _normals(points: np.ndarray, viewpoint: np.ndarray, radius_mm: float) -> np.ndarray:
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius_mm, max_nn=30))
    pcd.orient_normals_towards_camera_location(viewpoint)
    return np.asarray(pcd.normals, dtype=np.float64)


def _thin(points: np.ndarray, voxel_mm: float) -> np.ndarray:
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    return np.asarray(pcd.voxel_down_sample(voxel_mm).points, dtype=np.float64)


def merge_scans(
    scans: Sequence[npt.ArrayLike],
    *,
    angles_deg: Sequence[float] | None = None,
    axis_point_mm: npt.ArrayLike | None = None,
    axis_direction: npt.ArrayLike | None = None,
    exclude_plane: bool = True,
    voxel_mm: float | None = None,
    rng: np.random.Generator | int | None = 0,
) -> MergedScans:
    """Register scans (each (N_k, 3) mm, camera frame; NaN rows ignored) into scan 0's frame.

    Parameters
    ----------
    scans : sequence of (N_k, 3) arrays
    angles_deg : sequence of float, optional
        Turntable angle of each scan (the first is the reference); needs ``axis_point_mm`` and
        ``axis_direction`` (camera frame).
    exclude_plane : bool
        Remove each scan's support plane before registering and merging.
    voxel_mm : float, optional
        Registration sampling (default: 1/100 of the first scan's extent without its plane, the central
        98 % of its points).
    rng : Generator, int or None
        Randomness of plane fitting and global registration.
    """
    from asbuilt.register import fpfh_ransac_candidates, refine
    from asbuilt.segment import fit_support_plane

    gen = np.random.default_rng(rng)
    clouds = []
    for k, s in enumerate(scans):
        p = np.asarray(s, dtype=np.float64).reshape(-1, 3)
        p = p[np.isfinite(p).all(axis=1)]
        if len(p) < 50:
            raise InputError(f"scan {k} has {len(p)} points; merging needs at least 50 per scan")
        clouds.append(p)
    if len(clouds) < 2:
        raise InputError("merging needs at least two scans")
    if angles_deg is not None:
        if len(angles_deg) != len(clouds):
            raise InputError(f"{len(angles_deg)} turntable angles for {len(clouds)} scans")
        if axis_point_mm is None or axis_direction is None:
            raise InputError("turntable angles need the axis (axis_point_mm, axis_direction in the camera frame)",
                             hint="or merge without angles (global registration)")
    if exclude_plane:
        spacing = float(np.median(np.linalg.norm(np.diff(clouds[0][:2000], axis=0), axis=1)))
        kept = []
        for k, p in enumerate(clouds):
            plane = fit_support_plane(p, threshold_mm=max(3.0 * spacing, 0.2), rng=gen)
            part = p if plane is None else p[~plane.inlier_mask]
            if len(part) < 50:
                raise RegistrationError(f"scan {k}: nothing is left once its support plane is removed")
            kept.append(part)
        clouds = kept
    # the extent of the central 98 % of the points: a few strays the support plane's threshold missed (the
    # table's far edge) spanned 3x the part in a 320 x 240 scan, and the registration on 3x coarser voxels
    # missed by up to 17° in 5 of 20 seeds
    extent = float(np.linalg.norm(np.diff(np.percentile(clouds[0], [1.0, 99.0], axis=0), axis=0)))
    voxel = float(voxel_mm) if voxel_mm is not None else max(extent / 100.0, 1e-3)
    merged = _thin(clouds[0], voxel)
    poses = [Rigid3.identity()]
    fitness, rmse = [1.0], [0.0]
    for k in range(1, len(clouds)):
        target_normals = _normals(merged, np.zeros(3), 3.0 * voxel)
        target = (merged, target_normals)
        moving = _thin(clouds[k], voxel)
        if angles_deg is not None:
            assert axis_point_mm is not None and axis_direction is not None
            starts = [turntable_pose(float(angles_deg[k]) - float(angles_deg[0]), axis_point_mm, axis_direction)]
        else:
            starts = fpfh_ransac_candidates(moving, merged, voxel_mm=2.0 * voxel, n_runs=3, rng=gen)
        best = None
        for start in starts:
            # inliers within one voxel for every candidate: the default, 3 robust sigmas of its own residuals,
            # counts more of a worse fit's points and can prefer it
            result = refine(moving, target, start, max_correspondence_mm=3.0 * voxel, min_sigma_mm=voxel / 50.0,
                            start_sigma_mm=0.0, inlier_mm=voxel)
            if best is None or result.fitness > best.fitness:
                best = result
        if best is None or best.fitness < 0.3:
            raise RegistrationError(f"scan {k} could not be registered to the scans before it "
                                    f"(best inlier share {0.0 if best is None else best.fitness:.2f})",
                                    hint="give the turntable angles and axis, or scan with more overlap")
        poses.append(best.cad_from_scan)
        fitness.append(float(best.fitness))
        rmse.append(float(best.rmse_mm))
        merged = _thin(np.vstack([merged, best.cad_from_scan.apply(clouds[k])]), voxel)
    points = np.vstack([pose.apply(c) for pose, c in zip(poses, clouds, strict=True)])
    source = np.concatenate([np.full(len(c), k, dtype=np.int64) for k, c in enumerate(clouds)])
    return MergedScans(points, source, tuple(poses), tuple(fitness), tuple(rmse))
