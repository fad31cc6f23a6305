"""Fine registration: robust point-to-plane ICP of a scan against its CAD surface.

The default engine (``"exact"``) is an iteratively re-weighted Gauss-Newton on exact point-to-triangle
closest points (Open3D ``RaycastingScene``): each iteration finds, for every scan point, the closest
point on the CAD triangles, weights the point by a robust kernel (Tukey biweight by default) whose
scale comes from the residuals' median absolute value, and solves the linearised point-to-plane
problem for a small rotation and translation. Because the target is the triangles themselves (not
samples of them) it converges to the exact pose on noiseless data (~1e-9 mm), which point-to-sample
ICP cannot do on curved faces and near edges.

``engine="open3d"`` (legacy point-to-plane ICP with a Tukey loss) and ``engine="small_gicp"``
(point-to-plane with a shrinking correspondence radius as trimming) run against area-uniform samples
of the CAD instead; they are kept for comparison (``benchmarks/register_bench.py``).

The same core runs a batch of starting poses at once (:func:`refine_batch`), which is how the
alignment refines all its coarse candidates in one pass.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InputError
from asbuilt.frames import Rigid3
from asbuilt.geometry.mesh import Mesh
from asbuilt.register._surface import MeshSurface, SampledSurface, Surface

__all__ = ["IcpResult", "MeshSurface", "SampledSurface", "refine", "refine_batch"]

log = logging.getLogger(__name__)

Kernel = Literal["tukey", "huber", "none"]
Engine = Literal["exact", "open3d", "small_gicp"]

#: Tukey biweight and Huber constants for 95 % efficiency under Gaussian noise (in units of sigma).
TUKEY_C = 4.685
HUBER_K = 1.345
#: sigma = SCALE_FACTOR * quantile(|r|, SCALE_QUANTILE) for Gaussian residuals centred on zero. The
#: lower quartile rather than the median: the scale stays that of the part's own points while up to 75 %
#: of the points are stray (dense outlier clouds next to a part), where the median would follow them.
SCALE_QUANTILE = 0.25
#: iterations also end when a step moves the scan by less than this share of the residuals' scale
STEP_PER_SIGMA = 1e-3
#: ... or when it changes the fitted residuals (RMS over the weights) by less than this share of the fit's
#: standard error, sigma / sqrt(sum of weights): along a direction the data hardly constrain (a
#: tessellated cylinder's spin) the noise moves the pose by ~0.02 mm per iteration and the step rule never
#: ends it, while the residuals change by 0.5-0.9 standard errors
CHANGE_PER_STANDARD_ERROR = 1.0
SCALE_FACTOR = 1.0 / 0.31864  # the half-normal's lower quartile is 0.31864 sigma
#: inliers are the points within INLIER_SIGMAS robust sigmas (and within max_correspondence_mm).
INLIER_SIGMAS = 3.0
#: factor per iteration of the graduated kernel scale
ANNEAL = 0.5
#: default starting scale of the graduated kernel, relative to the CAD's half-diagonal
START_SIGMA_REL = 0.01


@dataclass(frozen=True, slots=True)
class IcpResult:
    """Result of a fine registration.

    Attributes
    ----------
    cad_from_scan : Rigid3
        Refined pose: ``cad_from_scan.apply(scan_points_mm)`` lies on the CAD.
    rmse_mm : float
        RMS of the point-to-surface distances of the inliers (mm).
    fitness : float
        Share of the (finite) scan points that are inliers, in [0, 1].
    iterations : int
        Iterations run.
    converged : bool
        True when the last update moved the scan by less than ``tolerance_mm``.
    sigma_mm : float
        Robust scale of the residuals at the final pose, ``quantile(|d|, 0.25) / 0.31864`` (mm), floored at
        ``min_sigma_mm``.
    inlier_mm : float
        Distance below which a point counted as an inlier (mm).
    residuals_mm : (N,) float64
        Signed point-to-plane residual of every input point at the final pose, + outside the material
        (mm); NaN for input rows that were NaN.
    distances_mm : (N,) float64
        Unsigned distance of every input point to the CAD surface at the final pose (mm); NaN as above.
    inliers : (N,) bool
        Points within ``inlier_mm``.
    engine : str
        Which engine produced the pose.
    """

    cad_from_scan: Rigid3
    rmse_mm: float
    fitness: float
    iterations: int
    converged: bool
    sigma_mm: float
    inlier_mm: float
    residuals_mm: np.ndarray
    distances_mm: np.ndarray
    inliers: np.ndarray
    engine: str


def _as_surface(target: Mesh | Surface | tuple[npt.ArrayLike, npt.ArrayLike]) -> Surface:
    if isinstance(target, Mesh):
        return MeshSurface(target)
    if isinstance(target, tuple):
        return SampledSurface(*target)
    return target


def _scan_array(scan_points_mm: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    points = np.asarray(scan_points_mm, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"scan_points_mm: expected shape (N, 3), got {points.shape}")
    valid = np.isfinite(points).all(axis=1)
    if int(valid.sum()) < 6:
        raise InputError(
            f"scan_points_mm: {int(valid.sum())} finite point(s); at least 6 are needed to fix a pose",
            hint="check the scan file and the clean-up settings",
        )
    return points, np.asarray(valid, dtype=bool)


def _weights(distance: np.ndarray, sigma: np.ndarray, kernel: Kernel, trim_fraction: float | None) -> np.ndarray:
    """(K, n) robust weights of (K, n) unsigned distances with per-row scales (K,)."""
    s = sigma[:, None]
    if kernel == "tukey":
        u = distance / (TUKEY_C * s)
        w = np.where(u < 1.0, (1.0 - u * u) ** 2, 0.0)
    elif kernel == "huber":
        k = HUBER_K * s
        w = np.where(distance <= k, 1.0, k / np.maximum(distance, 1e-300))
    else:
        w = np.ones_like(distance)
    if trim_fraction:
        keep = max(1, round(distance.shape[1] * (1.0 - trim_fraction)))
        cut = np.partition(distance, keep - 1, axis=1)[:, keep - 1]
        w = np.where(distance <= cut[:, None], w, 0.0)
    return w


def _rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """(K, 3) rotation vectors -> (K, 3, 3) matrices (Rodrigues, exact for any angle)."""
    theta = np.linalg.norm(rotvec, axis=1)
    small = theta < 1e-12
    axis = np.divide(rotvec, theta[:, None], out=np.zeros_like(rotvec), where=~small[:, None])
    kx, ky, kz = axis.T
    zero = np.zeros_like(kx)
    K = np.stack([zero, -kz, ky, kz, zero, -kx, -ky, kx, zero], axis=1).reshape(-1, 3, 3)
    s, c = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    R = np.eye(3) + s * K + (1.0 - c) * (K @ K)
    # first order for tiny angles (the axis is undefined there)
    rx, ry, rz = rotvec.T
    tiny = np.eye(3) + np.stack([zero, -rz, ry, rz, zero, -rx, -ry, rx, zero], axis=1).reshape(-1, 3, 3)
    R[small] = tiny[small]
    return R


@dataclass(frozen=True, slots=True)
class _Batch:
    rotations: np.ndarray  # (K, 3, 3) cad_from_scan rotations
    translations: np.ndarray  # (K, 3) cad_from_scan translations, original CAD frame (mm)
    iterations: np.ndarray  # (K,) int
    converged: np.ndarray  # (K,) bool
    plane_mm: np.ndarray  # (K, n) signed residuals at the final poses
    distance_mm: np.ndarray  # (K, n) distances at the final poses
    sigma_mm: np.ndarray  # (K,)


def _irls(
    points: np.ndarray,
    surface: Surface,
    rotations: np.ndarray,
    translations: np.ndarray,
    *,
    max_correspondence_mm: float,
    kernel: Kernel,
    trim_fraction: float | None,
    max_iterations: int,
    tolerance_mm: float,
    min_sigma_mm: float,
    start_sigma_mm: float = 0.0,
    exact_distances: bool = True,
) -> _Batch:
    """Robust point-to-plane Gauss-Newton for K starting poses at once; points (n, 3) finite."""
    origin = surface.origin_mm
    # Scan points relative to their centroid, CAD in its centred frame: q = R p~ + b, b = R m + t - o.
    mean = points.mean(axis=0)
    p = points - mean
    R = np.array(rotations, dtype=np.float64)
    b = np.einsum("kij,j->ki", R, mean) + np.asarray(translations, dtype=np.float64) - origin
    K, n = R.shape[0], p.shape[0]
    # rotation unknowns are scaled by a length so that all six unknowns are in mm
    length = max(surface.radius_mm, 1e-9)
    iterations = np.zeros(K, dtype=np.int64)
    converged = np.zeros(K, dtype=bool)
    plane = np.empty((K, n))
    distance = np.empty((K, n))
    sigma = np.empty(K)
    noise = np.empty(K)  # the residuals' robust scale, not floored at min_sigma_mm

    def evaluate(active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = np.matmul(p[None], R[active].transpose(0, 2, 1)) + b[active][:, None, :]
        found = surface.closest_centered(q.reshape(-1, 3), exact=exact_distances)
        k = int(active.sum())
        plane[active] = found.plane_mm.reshape(k, n)
        distance[active] = found.distance_mm.reshape(k, n)
        noise[active] = SCALE_FACTOR * np.quantile(distance[active], SCALE_QUANTILE, axis=1)
        sigma[active] = np.maximum(noise[active], min_sigma_mm)
        return q, found.normals.reshape(k, n, 3)

    active = np.ones(K, dtype=bool)
    for _ in range(max_iterations):
        if not active.any():
            break
        idx = np.flatnonzero(active)
        q, normals = evaluate(active)
        d, r = distance[idx], plane[idx]
        # graduated scale: the kernel's scale starts at start_sigma_mm and halves every iteration until
        # the residuals' own scale takes over. Without it the median collapses onto the largest face
        # when that face alone fits (a plate slid in its own plane) and Tukey then ignores the sides.
        annealed = start_sigma_mm * ANNEAL ** iterations[idx].astype(np.float64)
        w = _weights(d, np.maximum(sigma[idx], annealed), kernel, trim_fraction)
        w[d > max_correspondence_mm] = 0.0
        J = np.concatenate([np.cross(q, normals) / length, normals], axis=2)  # (k, n, 6)
        Jw = (J * w[:, :, None]).transpose(0, 2, 1)  # (k, 6, n)
        H = Jw @ J
        g = (Jw @ r[:, :, None])[:, :, 0]
        # eigen-solve: directions the data do not constrain (a plane's in-plane shift, a cylinder's
        # spin) get no update instead of a wild one
        evals, evecs = np.linalg.eigh(H)
        floor = 1e-10 * np.maximum(evals[:, -1:], 1e-300)
        inv = np.where(evals > floor, 1.0 / np.where(evals > floor, evals, 1.0), 0.0)
        delta = -np.einsum("kij,kj->ki", evecs, inv * np.einsum("kji,kj->ki", evecs, g))
        omega, shift = delta[:, :3] / length, delta[:, 3:]
        dR = _rotvec_to_matrix(omega)
        R[idx] = dR @ R[idx]
        b[idx] = np.einsum("kij,kj->ki", dR, b[idx]) + shift
        iterations[idx] += 1
        step = np.linalg.norm(shift, axis=1) + length * np.linalg.norm(omega, axis=1)
        # on noisy data re-weighting keeps nudging the pose: steps below a thousandth of the noise lie far
        # inside the pose's own uncertainty (~sigma / sqrt(n)) and end the iterations too
        # the step's change of the weighted point-to-plane residuals (RMS, mm) in the linearised model; on
        # noiseless data the unfloored scale is ~0, so only the step rule ends the iterations there
        weight = w.sum(axis=1)
        change = np.sqrt(np.maximum(np.einsum("ki,kij,kj->k", delta, H, delta), 0.0) / np.maximum(weight, 1e-300))
        settled = (step < np.maximum(tolerance_mm, STEP_PER_SIGMA * sigma[idx])) \
            | (change < CHANGE_PER_STANDARD_ERROR * noise[idx] / np.sqrt(np.maximum(weight, 1.0)))
        done = settled & (annealed <= sigma[idx])
        converged[idx[done]] = True
        active[idx[done]] = False
    evaluate(np.ones(K, dtype=bool))
    translations_out = b + origin - np.einsum("kij,j->ki", R, mean)
    return _Batch(R, translations_out, iterations, converged, plane.copy(), distance.copy(), sigma.copy())


def _result(
    batch_index: int,
    batch: _Batch,
    points: np.ndarray,
    valid: np.ndarray,
    *,
    max_correspondence_mm: float,
    inlier_mm: float | None,
    engine: str,
) -> IcpResult:
    pose = _proper(batch.rotations[batch_index], batch.translations[batch_index])
    d = batch.distance_mm[batch_index]
    sigma = float(batch.sigma_mm[batch_index])
    cut = inlier_mm if inlier_mm is not None else min(max_correspondence_mm, INLIER_SIGMAS * sigma)
    inl = d <= cut
    n_all = points.shape[0]
    residuals = np.full(n_all, np.nan)
    distances = np.full(n_all, np.nan)
    inliers = np.zeros(n_all, dtype=bool)
    residuals[valid] = batch.plane_mm[batch_index]
    distances[valid] = d
    inliers[valid] = inl
    for array in (residuals, distances, inliers):
        array.setflags(write=False)
    rmse = float(np.sqrt(np.mean(d[inl] ** 2))) if inl.any() else float("nan")
    return IcpResult(
        cad_from_scan=pose,
        rmse_mm=rmse,
        fitness=float(inl.mean()),
        iterations=int(batch.iterations[batch_index]),
        converged=bool(batch.converged[batch_index]),
        sigma_mm=sigma,
        inlier_mm=float(cut),
        residuals_mm=residuals,
        distances_mm=distances,
        inliers=inliers,
        engine=engine,
    )


def _proper(rotation: np.ndarray, translation: np.ndarray) -> Rigid3:
    """Re-orthonormalise (SVD) a rotation that accumulated rounding, then build the Rigid3."""
    u, _, vt = np.linalg.svd(rotation)
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    return Rigid3(r, translation)


def refine_batch(
    scan_points_mm: npt.ArrayLike,
    target: Mesh | Surface | tuple[npt.ArrayLike, npt.ArrayLike],
    initials: list[Rigid3],
    *,
    max_correspondence_mm: float | None = None,
    kernel: Kernel = "tukey",
    trim_fraction: float | None = None,
    max_iterations: int = 50,
    tolerance_mm: float = 1e-6,
    min_sigma_mm: float = 1e-3,
    start_sigma_mm: float | None = None,
    inlier_mm: float | None = None,
    exact_distances: bool = True,
) -> list[IcpResult]:
    """Refine several starting poses of one scan at once (exact engine); see :func:`refine`.

    The closest-point queries of all poses go to Open3D in one call per iteration, which is several
    times faster than refining the poses one by one. ``exact_distances=False`` skips the float64
    re-solve of queries whose closest point is on an edge (see :meth:`MeshSurface.closest_centered`):
    faster, for screening hypotheses.

    Returns
    -------
    list of IcpResult
        One per initial pose, in the same order.
    """
    points, valid = _scan_array(scan_points_mm)
    surface = _as_surface(target)
    if not initials:
        return []
    corr = float("inf") if max_correspondence_mm is None else float(max_correspondence_mm)
    batch = _irls(
        points[valid],
        surface,
        np.stack([pose.rotation for pose in initials]),
        np.stack([pose.translation_mm for pose in initials]),
        max_correspondence_mm=corr,
        kernel=kernel,
        trim_fraction=trim_fraction,
        max_iterations=max_iterations,
        tolerance_mm=tolerance_mm,
        min_sigma_mm=min_sigma_mm,
        start_sigma_mm=START_SIGMA_REL * surface.radius_mm if start_sigma_mm is None else float(start_sigma_mm),
        exact_distances=exact_distances,
    )
    return [
        _result(i, batch, points, valid, max_correspondence_mm=corr, inlier_mm=inlier_mm, engine="exact")
        for i in range(len(initials))
    ]


def refine(
    scan_points_mm: npt.ArrayLike,
    target: Mesh | Surface | tuple[npt.ArrayLike, npt.ArrayLike],
    initial: Rigid3 | None = None,
    *,
    max_correspondence_mm: float | None = None,
    kernel: Kernel = "tukey",
    trim_fraction: float | None = None,
    max_iterations: int = 50,
    tolerance_mm: float = 1e-6,
    min_sigma_mm: float = 1e-3,
    start_sigma_mm: float | None = None,
    inlier_mm: float | None = None,
    engine: Engine = "exact",
    target_samples: int = 200_000,
    rng: np.random.Generator | int | None = None,
) -> IcpResult:
    """Robust point-to-plane ICP of a scan against the CAD surface.

    Parameters
    ----------
    scan_points_mm : (N, 3) float64
        Scan points in the scan frame (mm). NaN rows are ignored (and get NaN residuals).
    target : Mesh or MeshSurface or SampledSurface or (points (M, 3), normals (M, 3))
        The CAD surface: a mesh (exact closest points on its triangles), a prepared
        :class:`MeshSurface` (reuse it across calls), or sampled points with outward normals.
    initial : Rigid3, optional
        Starting ``cad_from_scan``; identity when omitted.
    max_correspondence_mm : float, optional
        Points farther than this from the CAD never take part (mm). Default: no hard limit, the robust
        kernel alone decides.
    kernel : {"tukey", "huber", "none"}
        Robust weight on each point's distance, with scale ``sigma = quantile(|d|, 0.25) / 0.31864`` re-estimated
        every iteration (floored at ``min_sigma_mm``): Tukey's biweight (``c = 4.685 sigma``, points
        beyond get weight 0: defects and clutter do not pull), Huber (``k = 1.345 sigma``), or none.
    trim_fraction : float, optional
        Also drop this share of the points with the largest distances each iteration (e.g. ``0.1``).
    max_iterations : int
        Iteration limit.
    tolerance_mm : float
        Stop when an update moves the scan by less than this (translation plus rotation times the CAD's
        half-diagonal), mm, or by less than ``STEP_PER_SIGMA`` times the residuals' robust scale, or when
        it changes the residuals by less than ``CHANGE_PER_STANDARD_ERROR`` standard errors of the fit. The
        default converges to well below a micrometre on noiseless data.
    min_sigma_mm : float
        Floor of the robust scale (mm): a scanner resolution below which residuals are not told apart.
    start_sigma_mm : float, optional
        Graduated scale (exact engine): the kernel's scale starts here and halves each iteration until
        the residuals' own robust scale is larger, so that a face that happens to fit on its own (a plate
        slid in its plane) cannot capture the fit. Default 1 % of the CAD's half-diagonal; 0 turns it off.
        Convergence is declared only once the graduation has ended.
    inlier_mm : float, optional
        Distance that defines inliers for ``fitness`` and ``rmse_mm`` (mm); default
        ``min(max_correspondence_mm, 3 sigma)``.
    engine : {"exact", "open3d", "small_gicp"}
        ``"exact"``: our IRLS on exact point-to-triangle closest points (needs a mesh target).
        ``"open3d"``: Open3D legacy point-to-plane ICP with a Tukey loss against CAD samples.
        ``"small_gicp"``: small_gicp point-to-plane against CAD samples, trimmed by a correspondence
        radius that follows the robust scale. The last two are for comparison.
    target_samples : int
        Number of CAD samples when an engine needs samples and ``target`` is a mesh.
    rng : numpy.random.Generator or int or None
        Randomness of the CAD sampling (sample-based engines only).

    Returns
    -------
    IcpResult

    Raises
    ------
    InputError
        Fewer than 6 finite scan points, wrong shapes, or an empty CAD.
    """
    start = Rigid3.identity() if initial is None else initial
    common = {
        "max_correspondence_mm": max_correspondence_mm,
        "kernel": kernel,
        "trim_fraction": trim_fraction,
        "max_iterations": max_iterations,
        "tolerance_mm": tolerance_mm,
        "min_sigma_mm": min_sigma_mm,
        "inlier_mm": inlier_mm,
        "start_sigma_mm": start_sigma_mm,
    }
    if engine == "exact":
        return refine_batch(scan_points_mm, target, [start], **common)[0]  # type: ignore[arg-type]
    if engine not in ("open3d", "small_gicp"):
        raise InputError(f"refine: unknown engine {engine!r}; use 'exact', 'open3d' or 'small_gicp'")
    points, valid = _scan_array(scan_points_mm)
    surface = _as_surface(target)
    if isinstance(surface, MeshSurface):
        sampled = SampledSurface(*surface.sample(target_samples, rng))
    elif isinstance(surface, SampledSurface):
        sampled = surface
    else:
        raise InputError("refine: the open3d and small_gicp engines need a Mesh or sampled target")
    corr = float("inf") if max_correspondence_mm is None else float(max_correspondence_mm)
    runner = _engine_open3d if engine == "open3d" else _engine_small_gicp
    pose, iterations, converged = runner(
        points[valid], sampled, start, corr=corr, kernel=kernel, max_iterations=max_iterations,
        tolerance_mm=tolerance_mm, min_sigma_mm=min_sigma_mm,
    )
    # report residuals against the sampled target the engine saw (zero iterations of our IRLS)
    batch = _irls(
        points[valid], sampled, pose.rotation[None], pose.translation_mm[None],
        max_correspondence_mm=corr, kernel=kernel, trim_fraction=trim_fraction, max_iterations=0,
        tolerance_mm=tolerance_mm, min_sigma_mm=min_sigma_mm,
    )
    batch = _Batch(
        batch.rotations, batch.translations, np.array([iterations]), np.array([converged]),
        batch.plane_mm, batch.distance_mm, batch.sigma_mm,
    )
    return _result(0, batch, points, valid, max_correspondence_mm=corr, inlier_mm=inlier_mm, engine=engine)


def _robust_sigma(points: np.ndarray, sampled: SampledSurface, pose: Rigid3, min_sigma_mm: float) -> float:
    found = sampled.closest_centered(pose.apply(points) - sampled.origin_mm)
    return max(SCALE_FACTOR * float(np.quantile(found.distance_mm, SCALE_QUANTILE)), min_sigma_mm)


_ENGINE_ROUNDS = 4  # scale re-estimations between engine calls (the engines keep their kernel fixed)


def _engine_open3d(
    points: np.ndarray, sampled: SampledSurface, start: Rigid3, *, corr: float, kernel: Kernel,
    max_iterations: int, tolerance_mm: float, min_sigma_mm: float,
) -> tuple[Rigid3, int, bool]:
    import open3d as o3d

    reg = o3d.pipelines.registration
    origin = sampled.origin_mm
    # both clouds relative to the CAD centre, as for the exact engine
    shift = Rigid3(np.eye(3), -origin)
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sampled.points_c))
    target.normals = o3d.utility.Vector3dVector(sampled.normals)
    pose_c = shift @ start
    total, converged = 0, False
    per_round = max(1, max_iterations // _ENGINE_ROUNDS)
    for _ in range(_ENGINE_ROUNDS):
        sigma = _robust_sigma(points, sampled, shift.inverse() @ pose_c, min_sigma_mm)
        loss: Any
        if kernel == "tukey":
            loss = reg.TukeyLoss(k=TUKEY_C * sigma)
        elif kernel == "huber":
            loss = reg.HuberLoss(k=HUBER_K * sigma)
        else:
            loss = reg.L2Loss()
        radius = min(corr, 10.0 * TUKEY_C * sigma)
        result = reg.registration_icp(
            source, target, radius, pose_c.as_matrix(),
            reg.TransformationEstimationPointToPlane(loss),
            reg.ICPConvergenceCriteria(relative_fitness=1e-12, relative_rmse=1e-12, max_iteration=per_round),
        )
        previous = pose_c
        pose_c = _proper(np.asarray(result.transformation)[:3, :3], np.asarray(result.transformation)[:3, 3])
        total += per_round
        move = np.abs((previous.inverse() @ pose_c).apply(points) - points).max()
        if move < tolerance_mm:
            converged = True
            break
    return shift.inverse() @ pose_c, total, converged


def _engine_small_gicp(
    points: np.ndarray, sampled: SampledSurface, start: Rigid3, *, corr: float, kernel: Kernel,
    max_iterations: int, tolerance_mm: float, min_sigma_mm: float,
) -> tuple[Rigid3, int, bool]:
    import small_gicp

    origin = sampled.origin_mm
    shift = Rigid3(np.eye(3), -origin)
    target = small_gicp.PointCloud(sampled.points_c)
    tree = small_gicp.KdTree(target)
    # small_gicp estimates the target normals itself (its PointCloud takes no normals from Python)
    small_gicp.estimate_normals(target, tree, num_neighbors=20)
    source = small_gicp.PointCloud(points)
    pose_c = shift @ start
    total, converged = 0, False
    per_round = max(1, max_iterations // _ENGINE_ROUNDS)
    radius_scale = TUKEY_C if kernel != "none" else 10.0 * TUKEY_C
    for _ in range(_ENGINE_ROUNDS):
        sigma = _robust_sigma(points, sampled, shift.inverse() @ pose_c, min_sigma_mm)
        # no robust kernel in small_gicp's Python API: trim by a radius tied to the robust scale.
        # Its default convergence thresholds (0.1 deg, 1e-3) are far too loose for micrometres.
        result = small_gicp.align(
            target, source, tree, init_T_target_source=pose_c.as_matrix(), registration_type="PLANE_ICP",
            max_correspondence_distance=min(corr, radius_scale * sigma), num_threads=2,
            max_iterations=per_round, rotation_epsilon=1e-10, translation_epsilon=1e-9,
        )
        previous = pose_c
        T = np.asarray(result.T_target_source)
        pose_c = _proper(T[:3, :3], T[:3, 3])
        total += int(result.iterations)
        move = np.abs((previous.inverse() @ pose_c).apply(points) - points).max()
        if move < tolerance_mm:
            converged = True
            break
    return shift.inverse() @ pose_c, total, converged
