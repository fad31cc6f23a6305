"""Scan-to-CAD alignment: many coarse hypotheses, each refined and verified, the best refined to µm.

Strategy (DESIGN §11: single-hypothesis global registration is the peers' weak point):

1. Subsample the scan to one point per voxel (``voxel_mm``, auto from the CAD's area), capped at
   ``candidate_points``.
2. Hypotheses: bounding box + centroid (2), principal axes under all 24 proper sign/axis permutations,
   and ``n_ransac`` FPFH + RANSAC runs (:mod:`asbuilt.register.coarse`).
3. Refine all of them at once on the subsample with robust (Tukey) point-to-plane ICP on the exact
   CAD triangles (:func:`asbuilt.register.icp.refine_batch`): a few screening iterations for all
   on ``SCREEN_POINTS`` of the subsample, then the best ``KEEP_AFTER_SCREEN`` distinct ones on all
   of it: ``PRUNE_ITERATIONS`` iterations, after which the poses that merged into a better one or
   score more than ``PRUNE_MARGIN`` worse than the best are dropped, and the rest to convergence.
   The screening and the pruning iterations fit to ``SCREEN_CAD_SAMPLES`` CAD samples with their
   normals (point-to-plane on the nearest sample, a KD-tree query) instead of the triangles: they only
   rank and cull the hypotheses, and the exact closest-point query costs the most for far-off poses.
4. Score each refined pose (lower is better)::

       score = mean_i min(d_i² / τ², 1)  +  W_COVERAGE · (1 − coverage)

   The first term is a truncated quadratic (MSAC) of the scan-to-CAD distances ``d_i``: points
   farther than the inlier distance ``τ`` (clutter, outliers, defects) cost a constant 1 whatever the
   pose, so they cannot favour a wrong one. ``coverage`` is the share of area-uniform CAD samples
   with a scan point within two scan spacings. ``τ = clip(3 σ, 1e-4 D, 1e-2 D)`` with ``σ`` the
   smallest robust residual scale among the candidates and ``D`` the CAD's bounding-box diagonal.
5. Group refined poses that place the scan within ``voxel_mm / 4`` (RMS) of each other. Groups whose
   score is within a paired-difference margin of the best (3 standard errors of the per-point score
   differences, plus 1e-3) tie with it: the part looks symmetric from the scan (``ambiguous``). All
   tied poses are refined at full resolution (up to ``max_points``) to µm convergence, re-scored there
   (more points, more power), and the lowest-deviation one is kept; ``ambiguous`` stays True only if
   they still tie.
6. ``confidence = fitness · (1 − exp(−gap / margin))`` with ``gap`` the score gap to the best distinct
   pose (1 · fitness when every hypothesis converged to the same pose).

A best pose with fewer than ``min_fitness`` of the scan points within ``τ`` of the CAD raises
:class:`~asbuilt.errors.RegistrationError`: the scan does not overlap its CAD.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InputError, RegistrationError
from asbuilt.frames import Rigid3
from asbuilt.geometry._arrays import finite_rows
from asbuilt.geometry.mesh import Mesh
from asbuilt.geometry.pointcloud import PointCloud
from asbuilt.register._surface import MeshSurface, SampledSurface
from asbuilt.register.coarse import bbox_centroid_candidates, fpfh_ransac_candidates, principal_axes_candidates
from asbuilt.register.icp import INLIER_SIGMAS, IcpResult, Kernel, refine_batch

__all__ = ["AlignmentResult", "Candidate", "align_scan_to_cad"]

log = logging.getLogger(__name__)

#: weight of the uncovered CAD share in the score
W_COVERAGE = 0.5
#: inlier distance bounds relative to the CAD's bounding-box diagonal
TAU_FLOOR_REL = 1e-4
TAU_CEILING_REL = 1e-2
#: smallest score difference ever taken as real (a tenth of a percent of the points)
MARGIN_FLOOR = 1e-3
#: standard errors of the paired score difference inside which two poses tie
MARGIN_SE = 3.0
#: voxels per CAD area when voxel_mm is automatic: voxel = sqrt(area / AUTO_VOXELS)
AUTO_VOXELS = 3000
#: CAD samples used for the coverage term and the principal axes
CAD_SAMPLES = 4000
#: random subset for generating hypotheses, and the neighbour-count share below which a point is sparse
DENSE_POINTS = 20_000
SPARSE_SHARE = 0.2
#: screening iterations given to every hypothesis, and how many distinct ones survive the screening
SCREEN_ITERATIONS = 8
#: of the ``candidate_points``, how many the screening uses (it only ranks the ~30 hypotheses)
SCREEN_POINTS = 500
KEEP_AFTER_SCREEN = 8
#: CAD samples (with their normals) the screening and pruning iterations fit to, point-to-plane on the nearest
#: sample (4 per automatic voxel, as for the features): they only rank and cull the hypotheses, and a KD-tree
#: query for a far-off pose costs a fraction of an exact closest-point query on the triangles
SCREEN_CAD_SAMPLES = 4 * AUTO_VOXELS
#: iterations of the screened poses on the whole subsample before the hopeless and merged ones are dropped,
#: and the score gap to the best beyond which a pose is hopeless (scores span 0-1.5; a tie is ~0.01-0.05)
PRUNE_ITERATIONS = 5
PRUNE_MARGIN = 0.4
#: most tied poses refined at full resolution
MAX_TIED = 4
#: points of the intermediate refinement (to convergence) before the full-resolution pass
MID_POINTS = 20_000


class Candidate(NamedTuple):
    """One refined hypothesis: its score (lower is better) and pose."""

    score: float
    cad_from_scan: Rigid3


@dataclass(frozen=True, slots=True)
class AlignmentResult:
    """The pose of a scan in its CAD's frame, and how far to trust it.

    Attributes
    ----------
    cad_from_scan : Rigid3
        ``cad_from_scan.apply(scan_points_mm)`` puts the scan on the CAD (mm).
    rmse_mm : float
        RMS distance of the inlier scan points to the CAD surface (mm).
    fitness : float
        Share of the finite scan points within ``inlier_mm`` of the CAD surface, in [0, 1].
    iterations : int
        ICP iterations spent on the kept pose (candidate stage plus full resolution).
    confidence : float
        In [0, 1]: fitness times how clearly the kept pose beats the best distinct alternative.
    ambiguous : bool
        True when distinct poses fit the scan equally well (a symmetric part, or a scan that shows
        too little to tell); the lowest-deviation one is kept.
    method : str
        What ran, e.g. ``"bbox+centroid, pca x24, fpfh/ransac x3 -> Tukey point-to-plane ICP ..."``.
    candidates : tuple of Candidate
        Every hypothesis tried, as ``(score, cad_from_scan)`` after the screening iterations, best
        first (for the report; the kept pose went on to further refinement).
    candidate_sources : tuple of str
        Which generator proposed each candidate (same order).
    warnings : tuple of str
        Things a user should look at (low fitness, ambiguity, no convergence).
    inlier_mm : float
        The inlier distance ``τ`` used for fitness and RMS (mm).
    sigma_mm : float
        Robust scale of the final residuals, ``1.4826 · median d`` (mm).
    score : float
        Score of the kept pose at full resolution.
    """

    cad_from_scan: Rigid3
    rmse_mm: float
    fitness: float
    iterations: int
    confidence: float
    ambiguous: bool
    method: str
    candidates: tuple[Candidate, ...]
    candidate_sources: tuple[str, ...]
    warnings: tuple[str, ...]
    inlier_mm: float
    sigma_mm: float
    score: float

    def to_dict(self) -> dict[str, Any]:
        """The ``alignment`` object of ``inspection.json`` (plus the extra fields of this result).

        ``scan_to_cad`` is the 4x4 row-major matrix of ``cad_from_scan`` (the contract's name).
        """
        return {
            "scan_to_cad": self.cad_from_scan.to_list(),
            "rmse_mm": self.rmse_mm,
            "fitness": self.fitness,
            "ambiguous": self.ambiguous,
            "method": self.method,
            "confidence": self.confidence,
            "iterations": self.iterations,
            "inlier_mm": self.inlier_mm,
            "sigma_mm": self.sigma_mm,
            "candidates_tried": len(self.candidates),
            "warnings": list(self.warnings),
        }


@dataclass(frozen=True, slots=True)
class _Scored:
    score: np.ndarray  # (K,)
    per_point: np.ndarray  # (K, n) truncated quadratic terms
    per_sample: np.ndarray  # (K, m) 1 where a CAD sample is covered


def _score(
    results: list[IcpResult], points: np.ndarray, cad_samples: np.ndarray, tau: float, cover_mm: float
) -> _Scored:
    from scipy.spatial import cKDTree

    d = np.stack([r.distances_mm for r in results])
    per_point = np.minimum((d / tau) ** 2, 1.0)
    covered = np.empty((len(results), cad_samples.shape[0]))
    for k, r in enumerate(results):
        tree = cKDTree(r.cad_from_scan.apply(points))
        # one thread: at 4000 samples starting a second costs more than it saves (0.8-2.4 vs 2.7-4 ms)
        dist, _ = tree.query(cad_samples, distance_upper_bound=cover_mm)
        covered[k] = np.isfinite(dist)
    score = per_point.mean(axis=1) + W_COVERAGE * (1.0 - covered.mean(axis=1))
    return _Scored(score, per_point, covered)


def _margin(scored: _Scored, a: int, b: int) -> float:
    """Paired-difference tie margin between candidates a and b."""
    dp = scored.per_point[a] - scored.per_point[b]
    dc = scored.per_sample[a] - scored.per_sample[b]
    se2 = dp.var() / dp.size + W_COVERAGE**2 * dc.var() / dc.size
    return MARGIN_SE * math.sqrt(se2) + MARGIN_FLOOR


def _displacement(a: Rigid3, b: Rigid3, points: np.ndarray) -> float:
    """RMS distance between the scan placed by pose a and by pose b (mm)."""
    return float(np.sqrt(np.mean(np.sum((a.apply(points) - b.apply(points)) ** 2, axis=1))))


def _tau(results: list[IcpResult], diagonal_mm: float) -> float:
    sigma = min(r.sigma_mm for r in results)
    return float(np.clip(INLIER_SIGMAS * sigma, TAU_FLOOR_REL * diagonal_mm, TAU_CEILING_REL * diagonal_mm))


def _scan_points(scan: PointCloud | npt.ArrayLike) -> np.ndarray:
    points = scan.points_mm if isinstance(scan, PointCloud) else np.asarray(scan, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"scan: expected (N, 3) points, got shape {points.shape}")
    finite = points[finite_rows(points)]
    if finite.shape[0] < 6:
        raise InputError(
            f"scan: {finite.shape[0]} finite point(s); at least 6 are needed to align it",
            hint="the scan is empty or all NaN; check the file and the clean-up settings",
        )
    return finite


def _no_overlap(
    fitness: float, tau: float, tried: int, scan: np.ndarray, surface: MeshSurface, *, no_align: bool = False
) -> RegistrationError:
    scan_size = float(np.linalg.norm(scan.max(axis=0) - scan.min(axis=0)))
    ratio = scan_size / (2.0 * surface.radius_mm)
    hint = (
        "check that the scan and the CAD show the same part, remove the support plane and clutter, "
        "or give an initial pose (--initial)"
    )
    if no_align:
        hint = "with no_align the scan must already be in the CAD frame: drop --no-align to align it automatically"
    for factor, units in ((1000.0, "m vs mm"), (25.4, "in vs mm")):
        for r, which in ((factor, "larger"), (1.0 / factor, "smaller")):
            if abs(math.log(ratio / r)) < math.log(2.0):
                hint = f"the scan is ~{factor:g}x {which} than the CAD: check the units (--units, {units})"
    return RegistrationError(
        f"the scan does not overlap its CAD: at best {100 * fitness:.1f} % of the scan points lie within "
        f"{tau:.3g} mm of the CAD surface after trying {tried} pose(s)",
        hint=hint,
    )


def align_scan_to_cad(
    scan: PointCloud | npt.ArrayLike,
    cad: Mesh,
    *,
    initial: Rigid3 | None = None,
    no_align: bool = False,
    rng: np.random.Generator | int | None = None,
    voxel_mm: float | None = None,
    n_ransac: int = 3,
    candidate_points: int = 2000,
    max_points: int = 20_000,
    min_fitness: float = 0.25,
    kernel: Kernel = "tukey",
    convergence_mm: float | None = None,
) -> AlignmentResult:
    """Find ``cad_from_scan`` automatically (or check a given pose) and say how far to trust it.

    Parameters
    ----------
    scan : PointCloud or (N, 3) float64
        The scan (mm), ideally cleaned of the support plane and clutter; what remains (outliers,
        defects, partial coverage) is tolerated. NaN rows are ignored.
    cad : Mesh
        The nominal CAD (mm), outward normals.
    initial : Rigid3, optional
        A known approximate ``cad_from_scan``: skip the global search and refine from it.
    no_align : bool
        The scan is already in the CAD frame: keep the identity and only report the fit.
    rng : numpy.random.Generator or int or None
        Randomness (subsampling, CAD samples, RANSAC seeds).
    voxel_mm : float, optional
        Scale of the coarse stage (mm): subsampling voxel, FPFH radii. Default
        ``sqrt(CAD area / 3000)`` (~2.3 mm for an 80x50x30 mm box).
    n_ransac : int
        FPFH + RANSAC runs (one hypothesis each); 0 skips them.
    candidate_points : int
        Scan points used to refine and score the hypotheses.
    max_points : int
        Cap on the scan points of the final refinement (a random subset when the scan is larger). At
        20k points the pose's noise is already far below the scan's (its error falls as 1/sqrt(points));
        50k, the cap until 2026-12, gave the same benchmark results in 0.4 s more at a million points.
    min_fitness : float
        Below this share of scan points on the CAD surface the alignment is a failure.
    kernel : {"tukey", "huber", "none"}
        Robust kernel of the ICP (see :func:`asbuilt.register.icp.refine`).
    convergence_mm : float, optional
        Convergence threshold of the final refinement: stop when an update moves the scan by less than
        this (mm) or than ``icp.STEP_PER_SIGMA`` of the noise; default ``1e-8 ×`` the CAD's diagonal. Not an
        inspection tolerance.

    Returns
    -------
    AlignmentResult

    Raises
    ------
    InputError
        Fewer than 6 finite scan points, or an empty CAD.
    RegistrationError
        The scan does not overlap the CAD at any pose tried (or at the given/identity pose).
    """
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    points = _scan_points(scan)
    surface = MeshSurface(cad)
    diagonal = 2.0 * surface.radius_mm
    voxel = float(voxel_mm) if voxel_mm is not None else math.sqrt(surface.area_mm2 / AUTO_VOXELS)
    if not voxel > 0:
        raise InputError(f"voxel_mm must be > 0, got {voxel_mm}")
    final_tol = convergence_mm if convergence_mm is not None else 1e-8 * diagonal
    full = points if points.shape[0] <= max_points else points[gen.choice(points.shape[0], max_points, replace=False)]
    cad_samples, _ = surface.sample(CAD_SAMPLES, gen)
    dense = _dense_points(points, voxel, gen)
    sub = dense
    if dense.shape[0] > candidate_points:
        sub = dense[gen.choice(dense.shape[0], candidate_points, replace=False)]
    cover_mm = 2.0 * _spacing(sub)

    if no_align:
        final = refine_batch(full, surface, [Rigid3.identity()], max_iterations=0, kernel=kernel)[0]
        tau = _tau([final], diagonal)
        final = _with_inlier(final, tau)
        if final.fitness < min_fitness:
            raise _no_overlap(final.fitness, tau, 1, points, surface, no_align=True)
        scored = _score([final], full, cad_samples, tau, cover_mm)
        return _finish(final, Rigid3.identity(), [], [], False, float("inf"), 1.0, "none (no_align: identity)",
                       float(scored.score[0]), 0, tau)

    if initial is not None:
        starts, sources = [initial], ["initial"]
        method_in = "initial pose"
    else:
        starts = bbox_centroid_candidates(sub, cad_samples) + principal_axes_candidates(sub, cad_samples)
        sources = ["bbox+centroid"] * 2 + ["pca"] * 24
        ransac: list[Rigid3] = []
        if n_ransac > 0:
            ransac = fpfh_ransac_candidates(dense, _cad_samples_dense(surface, voxel, gen), voxel_mm=voxel,
                                            n_runs=n_ransac, rng=gen)
        starts += ransac
        sources += ["fpfh/ransac"] * len(ransac)
        method_in = f"bbox+centroid, pca x24, fpfh/ransac x{len(ransac)}"
    all_sources = list(sources)

    # screening: a few iterations for every hypothesis, then the best distinct ones run to convergence
    screen_sub = sub
    if sub.shape[0] > SCREEN_POINTS:
        screen_sub = sub[gen.choice(sub.shape[0], SCREEN_POINTS, replace=False)]
    screen_surface = SampledSurface(*surface.sample(SCREEN_CAD_SAMPLES, gen), workers=1)
    screen = refine_batch(screen_sub, screen_surface, starts, max_iterations=SCREEN_ITERATIONS,
                          tolerance_mm=1e-5 * diagonal, kernel=kernel, start_sigma_mm=voxel, exact_distances=False)
    screen_scored = _score(screen, screen_sub, cad_samples, _tau(screen, diagonal), 2.0 * _spacing(screen_sub))
    screen_order = np.argsort(screen_scored.score, kind="stable")
    kept = _distinct(screen, screen_order, sub, voxel)[:KEEP_AFTER_SCREEN]
    # a few iterations for all the screened poses, then only the ones still distinct and in the running
    # go on to convergence (far-off poses cost the most per closest-point query and never win)
    early = refine_batch(sub, screen_surface, [screen[k].cad_from_scan for k in kept],
                         max_iterations=PRUNE_ITERATIONS,
                         tolerance_mm=1e-5 * diagonal, kernel=kernel,
                         start_sigma_mm=voxel * 0.5**SCREEN_ITERATIONS, exact_distances=False)
    early_score = _score(early, sub, cad_samples, _tau(early, diagonal), cover_mm).score
    early_order = np.argsort(early_score, kind="stable")
    going = [j for j in _distinct(early, early_order, sub, voxel)
             if early_score[j] - early_score[early_order[0]] <= PRUNE_MARGIN]
    coarse = refine_batch(sub, surface, [early[j].cad_from_scan for j in going],
                          max_iterations=30 - PRUNE_ITERATIONS, tolerance_mm=1e-5 * diagonal, kernel=kernel,
                          start_sigma_mm=voxel * 0.5 ** (SCREEN_ITERATIONS + PRUNE_ITERATIONS),
                          exact_distances=False)
    kept = [kept[j] for j in going]
    early_iterations = [early[j].iterations for j in going]
    sources = [sources[k] for k in kept]
    tau = _tau(coarse, diagonal)
    scored = _score(coarse, sub, cad_samples, tau, cover_mm)
    order = np.argsort(scored.score, kind="stable")
    best = int(order[0])
    coarse_fitness = max(float(np.mean(r.distances_mm[np.isfinite(r.distances_mm)] <= tau)) for r in coarse)
    if coarse_fitness < 0.5 * min_fitness:  # hopeless: no need to refine at full resolution
        raise _no_overlap(coarse_fitness, tau, len(starts), points, surface)

    # group the refined poses; a group is represented by its best-scoring member
    reps = _distinct(coarse, order, sub, voxel)
    tied = [best] + [j for j in reps[1:] if scored.score[j] - scored.score[best] < _margin(scored, best, j)]
    tied = tied[:MAX_TIED]
    second = reps[1] if len(reps) > 1 else None
    gap_coarse = float("inf") if second is None else float(scored.score[second] - scored.score[best])
    margin_coarse = 1.0 if second is None else _margin(scored, best, second)

    # converge on a subset first: the full-resolution pass then needs only a few iterations (on the same
    # points when max_points <= MID_POINTS, the default: it polishes what the subset's stopping rule left)
    mid = full if full.shape[0] <= MID_POINTS else full[gen.choice(full.shape[0], MID_POINTS, replace=False)]
    mids = refine_batch(mid, surface, [coarse[k].cad_from_scan for k in tied], max_iterations=50,
                        tolerance_mm=final_tol, kernel=kernel, start_sigma_mm=tau)
    # only the poses still tied after converging on the subset go on to the full resolution
    tau_mid = _tau(mids, diagonal)
    scored_mid = _score([_with_inlier(m, tau_mid) for m in mids], mid, cad_samples, tau_mid, cover_mm)
    best_mid = int(np.argmin(scored_mid.score))
    still = [best_mid] + [j for j in range(len(mids)) if j != best_mid
                          and scored_mid.score[j] - scored_mid.score[best_mid] < _margin(scored_mid, best_mid, j)]
    tied, mids = [tied[j] for j in still], [mids[j] for j in still]
    finals = refine_batch(
        full,
        surface,
        [m.cad_from_scan for m in mids],
        max_iterations=50,
        tolerance_mm=final_tol,
        kernel=kernel,
        start_sigma_mm=max(m.sigma_mm for m in mids),
    )
    tau_full = _tau(finals, diagonal)
    finals = [_with_inlier(r, tau_full) for r in finals]
    scored_full = _score(finals, full, cad_samples, tau_full, cover_mm)
    pick = int(np.argmin(scored_full.score))
    final = finals[pick]
    if final.fitness < min_fitness:
        raise _no_overlap(final.fitness, tau_full, len(starts), points, surface)

    still_tied = [
        j for j in range(len(finals))
        if j != pick
        and _displacement(finals[j].cad_from_scan, final.cad_from_scan, sub) > voxel / 4.0
        and scored_full.score[j] - scored_full.score[pick] < _margin(scored_full, pick, j)
    ]
    ambiguous = bool(still_tied)
    if ambiguous:
        gap, margin = 0.0, 1.0
    elif len(tied) > 1:  # the full resolution told the tied poses apart
        others = [j for j in range(len(finals)) if j != pick]
        j = min(others, key=lambda i: scored_full.score[i])
        gap, margin = float(scored_full.score[j] - scored_full.score[pick]), _margin(scored_full, pick, j)
    else:
        gap, margin = gap_coarse, margin_coarse
    winner = tied[pick]
    method = (
        f"{method_in} -> {kernel.capitalize()} point-to-plane ICP on the CAD triangles "
        f"(best start: {sources[winner]})"
    )
    candidates = [Candidate(float(screen_scored.score[k]), screen[k].cad_from_scan) for k in screen_order]
    return _finish(
        final, final.cad_from_scan, candidates, [all_sources[k] for k in screen_order], ambiguous, gap, margin,
        method, float(scored_full.score[pick]),
        screen[kept[winner]].iterations + early_iterations[winner] + coarse[winner].iterations
        + mids[pick].iterations + final.iterations,
        tau_full,
        n_tied=len(still_tied) + 1,
    )


def _cad_samples_dense(surface: MeshSurface, voxel_mm: float, gen: np.random.Generator) -> np.ndarray:
    """CAD samples dense enough (about 4 per voxel face) for one-per-voxel subsampling."""
    count = int(min(max(4.0 * surface.area_mm2 / voxel_mm**2, 2000), 50_000))
    return surface.sample(count, gen)[0]


def _distinct(results: list[IcpResult], order: np.ndarray, points: np.ndarray, voxel_mm: float) -> list[int]:
    """Indices (in ``order``) of results whose poses place ``points`` more than voxel/4 (RMS) apart."""
    reps: list[int] = []
    for k in order:
        pose = results[k].cad_from_scan
        if all(_displacement(pose, results[j].cad_from_scan, points) > voxel_mm / 4.0 for j in reps):
            reps.append(int(k))
    return reps


def _dense_points(points: np.ndarray, voxel_mm: float, gen: np.random.Generator) -> np.ndarray:
    """A random subset (<= DENSE_POINTS) without the sparse outliers, for generating hypotheses.

    A point is dropped when fewer than ``SPARSE_SHARE`` of the median count of neighbours lie within
    one voxel of it: points on the scanned surface are dense, stray points in the volume are not.
    Only the hypotheses use this; the fine fit and the scores see all points (the robust kernel and
    the truncated score handle what is left).
    """
    from scipy.spatial import cKDTree

    subset = points
    if points.shape[0] > DENSE_POINTS:
        subset = points[gen.choice(points.shape[0], DENSE_POINTS, replace=False)]
    counts = cKDTree(subset).query_ball_point(subset, voxel_mm, return_length=True, workers=-1)
    keep = counts >= SPARSE_SHARE * np.median(counts)
    return subset[keep] if keep.sum() >= 6 else subset


def _spacing(points: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(points).query(points, k=2)
    return float(np.median(dist[:, 1]))


def _with_inlier(result: IcpResult, tau: float) -> IcpResult:
    """The same fit with fitness and RMS recomputed for the inlier distance tau."""
    valid = np.isfinite(result.distances_mm)
    d = result.distances_mm[valid]
    inl = d <= tau
    inliers = np.zeros_like(result.inliers)
    inliers[valid] = inl
    inliers.setflags(write=False)
    return IcpResult(
        cad_from_scan=result.cad_from_scan,
        rmse_mm=float(np.sqrt(np.mean(d[inl] ** 2))) if inl.any() else float("nan"),
        fitness=float(inl.mean()),
        iterations=result.iterations,
        converged=result.converged,
        sigma_mm=result.sigma_mm,
        inlier_mm=tau,
        residuals_mm=result.residuals_mm,
        distances_mm=result.distances_mm,
        inliers=inliers,
        engine=result.engine,
    )


def _finish(
    final: IcpResult,
    pose: Rigid3,
    candidates: list[Candidate],
    sources: list[str],
    ambiguous: bool,
    gap: float,
    margin: float,
    method: str,
    score: float,
    iterations: int,
    tau: float,
    *,
    n_tied: int = 1,
) -> AlignmentResult:
    warnings: list[str] = []
    if final.fitness < 0.8:
        warnings.append(
            f"only {100 * final.fitness:.1f} % of the scan points lie within {tau:.3g} mm of the CAD: "
            "clutter, a support plane or large defects remain; check the clean-up"
        )
    if ambiguous:
        warnings.append(
            f"the alignment is ambiguous: {n_tied} distinct poses refined at full resolution fit the scan "
            "equally well (a symmetric part, or too little of it scanned); the one with the lowest deviation "
            "was kept"
        )
    if final.iterations > 0 and not final.converged:
        warnings.append("the fine registration did not converge within its iteration limit")
    confidence = final.fitness * (1.0 - math.exp(-gap / margin)) if math.isfinite(gap) else final.fitness
    for text in warnings:
        log.info("%s", text)
    return AlignmentResult(
        cad_from_scan=pose,
        rmse_mm=final.rmse_mm,
        fitness=final.fitness,
        iterations=int(iterations),
        confidence=float(np.clip(confidence, 0.0, 1.0)),
        ambiguous=ambiguous,
        method=method,
        candidates=tuple(candidates),
        candidate_sources=tuple(sources),
        warnings=tuple(warnings),
        inlier_mm=tau,
        sigma_mm=final.sigma_mm,
        score=score,
    )
