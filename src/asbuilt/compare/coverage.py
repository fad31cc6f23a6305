"""The reverse direction: which areas of the CAD the scan covers, and the CAD -> scan distance there.

The CAD surface is sampled area-uniformly (seeded). A sample is *covered* when the nearest scan
point's foot on the CAD (``DeviationResult.closest_mm``) lies within ``radius_mm`` of it: measuring
on the feet rather than on the raw points keeps a large deviation (a dent, a bump) from reading as
"not scanned". The CAD -> scan Hausdorff distance is the largest distance from a covered sample to
the nearest (kept) raw scan point, so it holds the deviation plus the scan's point spacing.

The radius, when not given, is ``3 x`` the median nearest-neighbour spacing of the feet. Why 3: for
a scan whose points are a Poisson sample of density ``ρ`` (the worst common case; grids do better),
the median spacing is ``s = sqrt(ln 2 / (π ρ))`` and a surface point has no scan point within
``r`` with probability ``exp(-π ρ r²) = 2^-(r/s)²``: with ``r = 3 s`` a fully scanned area reads
99.8 % covered, while a hole in the scan wider than ``6 s`` reads uncovered.

For a :class:`~asbuilt.cad.CadPart` every face gets at least ``min_per_face`` samples, so that small
faces get a coverage figure too; the overall share is area-weighted.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InputError, InvalidValueError
from asbuilt.geometry._arrays import finite_rows
from asbuilt.geometry.mesh import Mesh
from asbuilt.geometry.pointcloud import PointCloud

if TYPE_CHECKING:
    from asbuilt.cad.part import CadPart
    from asbuilt.compare.deviation import DeviationResult, NominalSurface

__all__ = ["COVERAGE_RADIUS_FACTOR", "CoverageResult", "scan_coverage"]

COVERAGE_RADIUS_FACTOR = 3.0
"""Default coverage radius in multiples of the scan's median point spacing (see the module notes)."""

_SPACING_SAMPLE = 20_000


@dataclass(frozen=True, slots=True)
class CoverageResult:
    """Coverage of the CAD surface by a scan.

    Attributes
    ----------
    sample_points_mm : (S, 3) float64
        Samples on the CAD surface (mm).
    sample_face_id : (S,) int64
        B-rep face of each sample (-1 for a mesh nominal).
    sample_weight_mm2 : (S,) float64
        Area each sample stands for (mm²); they sum to the CAD's (mesh) area.
    distance_mm : (S,) float64
        Distance from each covered sample to the nearest kept scan point (mm, unsigned); inf where not covered.
    covered : (S,) bool
        Sample covered (see the module notes).
    radius_mm : float
        Coverage radius used (mm).
    spacing_mm : float
        Median nearest-neighbour spacing of the scan's feet on the CAD (mm).
    covered_pct : float
        Area share of the CAD covered (0-100).
    cad_to_scan_hausdorff_mm : float or None
        Largest ``distance_mm`` over covered samples; None when nothing is covered.
    face_covered_pct : (n_faces,) float64 or None
        Covered area share per B-rep face (0-100); None for a mesh nominal.
    """

    sample_points_mm: np.ndarray
    sample_face_id: np.ndarray
    sample_weight_mm2: np.ndarray
    distance_mm: np.ndarray
    covered: np.ndarray
    radius_mm: float
    spacing_mm: float
    covered_pct: float
    cad_to_scan_hausdorff_mm: float | None
    face_covered_pct: np.ndarray | None


def _generator(rng: np.random.Generator | int | None) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def _sample_triangles(
    tri: np.ndarray, area: np.ndarray, count: int, gen: np.random.Generator
) -> np.ndarray:
    """``count`` area-uniform points on the triangles (``tri`` (T, 3, 3), ``area`` (T,))."""
    cdf = np.cumsum(area)
    pick = np.minimum(np.searchsorted(cdf, gen.uniform(0.0, cdf[-1], count), side="right"), len(cdf) - 1)
    u, v = gen.uniform(size=(2, count))
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    t = tri[pick]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])


def _nearest_kept(tree: Any, skip: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """(Q,) distance of each query to the nearest point of ``tree`` whose ``skip`` ((n,) bool) is False.

    The nearest points first; for the few queries whose nearest ones are all skipped (points excluded
    after the tree was built, e.g. strays), more neighbours. The distances are those a tree over only
    the points not skipped gives (same pairs, same arithmetic); inf if every point is skipped.
    """
    distance = np.full(queries.shape[0], np.inf)
    todo = np.arange(queries.shape[0])
    k = 1
    while todo.size:
        k = min(k, tree.n)
        d, index = tree.query(queries[todo], k=k, workers=-1)
        d, index = d.reshape(todo.size, k), index.reshape(todo.size, k)
        usable = ~skip[np.minimum(index, tree.n - 1)] & (index < tree.n)
        found = usable.any(axis=1)
        distance[todo[found]] = d[found, usable[found].argmax(axis=1)]
        if k == tree.n:
            break
        todo, k = todo[~found], 4 * k
    return distance


def scan_coverage(
    points_mm: npt.ArrayLike | PointCloud,
    surface: Mesh | CadPart | NominalSurface,
    deviation: DeviationResult | None = None,
    *,
    radius_mm: float | None = None,
    samples: int = 200_000,
    min_per_face: int = 64,
    rng: np.random.Generator | int | None = None,
    points_tree: Any = None,
) -> CoverageResult:
    """Which CAD areas the scan covers, and the CAD -> scan Hausdorff distance over them.

    Parameters
    ----------
    points_mm : (N, 3) float64 array_like or PointCloud
        Scan points in the CAD frame (mm); NaN rows are ignored.
    surface : Mesh, CadPart or NominalSurface
        The nominal.
    deviation : DeviationResult, optional
        ``signed_distances(points_mm, surface)`` if already computed (its ``closest_mm`` are the
        feet); computed on the mesh otherwise.
    radius_mm : float, optional
        Coverage radius (mm, > 0); default ``COVERAGE_RADIUS_FACTOR`` x the feet's median spacing.
    samples : int
        Number of CAD samples (about; per-face minimums may add some), > 0.
    min_per_face : int
        Least number of samples on each B-rep face (CadPart only), >= 1.
    rng : numpy.random.Generator or int or None
        Randomness of the sampling (seed it for reproducible results).
    points_tree : scipy.spatial.cKDTree, optional
        A KD-tree of the finite rows of ``points_mm``, in their order (e.g.
        :attr:`asbuilt.segment.cloud.StrayTest.tree`), used for the CAD -> scan distances instead of
        building one (0.2 s at 1M points); rows without a kept deviation are skipped in its answers.

    Returns
    -------
    CoverageResult

    Raises
    ------
    InputError
        No finite scan point, or the nominal has no area.
    InvalidValueError
        Bad ``radius_mm``, ``samples`` or ``min_per_face``; a ``deviation`` of another length.
    """
    from scipy.spatial import cKDTree

    from asbuilt.compare.deviation import NominalSurface, signed_distances

    if not isinstance(samples, int | np.integer) or samples <= 0:
        raise InvalidValueError(f"scan_coverage: samples must be a positive integer, got {samples!r}")
    if not isinstance(min_per_face, int | np.integer) or min_per_face < 1:
        raise InvalidValueError(f"scan_coverage: min_per_face must be an integer >= 1, got {min_per_face!r}")
    if radius_mm is not None and not (np.isfinite(radius_mm) and radius_mm > 0.0):
        raise InvalidValueError(f"scan_coverage: radius_mm must be a positive number, got {radius_mm}")
    points = np.asarray(points_mm.points_mm if isinstance(points_mm, PointCloud) else points_mm, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InvalidValueError(f"scan_coverage: points_mm: expected shape (N, 3), got {tuple(points.shape)}")
    if deviation is None:
        deviation = signed_distances(points, surface, exact=False)
    elif len(deviation) != points.shape[0]:
        raise InvalidValueError(
            f"scan_coverage: deviation has {len(deviation)} rows but there are {points.shape[0]} points"
        )
    finite = finite_rows(points)
    kept = finite & deviation.valid_mask
    if points_tree is not None and points_tree.n != int(finite.sum()):
        raise InvalidValueError(
            f"scan_coverage: points_tree holds {points_tree.n} points but points_mm has {int(finite.sum())} finite rows"
        )
    if not kept.any():
        raise InputError("scan_coverage: no finite scan point", hint="the scan is empty after clean-up")
    feet = np.asarray(deviation.closest_mm)[kept]

    nominal = surface.surface if isinstance(surface, NominalSurface) else surface
    mesh = nominal if isinstance(nominal, Mesh) else nominal.mesh
    tri = mesh.triangles_mm
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = float(area.sum())
    if not total > 0.0:
        raise InputError("scan_coverage: the nominal surface has no area")
    gen = _generator(rng)
    if isinstance(nominal, Mesh):
        sample_points = _sample_triangles(tri, area, int(samples), gen)
        sample_face = np.full(sample_points.shape[0], -1, dtype=np.int64)
        weight = np.full(sample_points.shape[0], total / sample_points.shape[0])
        n_faces = 0
    else:
        face_ids = np.asarray(nominal.face_ids, dtype=np.int64)
        n_faces = nominal.n_faces
        face_area = np.bincount(face_ids, weights=area, minlength=n_faces)
        chunks, faces_of, weights = [], [], []
        for index in range(n_faces):
            if face_area[index] <= 0.0:
                continue
            mine = np.flatnonzero(face_ids == index)
            count = max(int(min_per_face), round(samples * face_area[index] / total))
            chunks.append(_sample_triangles(tri[mine], area[mine], count, gen))
            faces_of.append(np.full(count, index, dtype=np.int64))
            weights.append(np.full(count, face_area[index] / count))
        sample_points = np.vstack(chunks)
        sample_face = np.concatenate(faces_of)
        weight = np.concatenate(weights)

    # sliding-midpoint trees (no median split, no node shrinking) build ~2x faster on a million points.
    # SciPy builds a tree without the GIL: the raw points' tree, when not given, is built in a second
    # thread meanwhile (0.2 s each at 1M points; it is needed unless no sample is covered, which is rare).
    with ThreadPoolExecutor(max_workers=1) as pool:
        raw_tree_job = None if points_tree is not None else \
            pool.submit(cKDTree, points[kept], balanced_tree=False, compact_nodes=False)
        feet_tree = cKDTree(feet, balanced_tree=False, compact_nodes=False)
        raw_tree = None if raw_tree_job is None else raw_tree_job.result()
    if feet.shape[0] >= 2:
        probe = feet if feet.shape[0] <= _SPACING_SAMPLE else feet[gen.choice(feet.shape[0], _SPACING_SAMPLE,
                                                                              replace=False)]
        nn, _ = feet_tree.query(probe, k=2, workers=-1)
        spacing = float(np.median(nn[:, 1]))
    else:
        spacing = 0.0
    radius = float(radius_mm) if radius_mm is not None else COVERAGE_RADIUS_FACTOR * spacing
    if radius <= 0.0:
        # one point, or all feet on one spot: only that spot is covered; use the mesh's resolution
        radius = 1e-6 * float(np.linalg.norm(np.ptp(mesh.vertices_mm, axis=0)))
    # Bounded queries: an unbounded nearest-neighbour search from a sample far from the scan (an
    # unscanned face) visits every tree cell within that distance, which made this step ~10x slower.
    foot_distance, _ = feet_tree.query(sample_points, distance_upper_bound=radius * (1.0 + 1e-12), workers=-1)
    covered = foot_distance <= radius
    distance = np.full(sample_points.shape[0], np.inf)
    if covered.any():
        if raw_tree is not None:
            distance[covered], _ = raw_tree.query(sample_points[covered], workers=-1)
        else:
            distance[covered] = _nearest_kept(points_tree, ~kept[finite], sample_points[covered])
    covered_pct = float(100.0 * weight[covered].sum() / weight.sum())
    hausdorff = float(distance[covered].max()) if covered.any() else None
    face_pct = None
    if not isinstance(nominal, Mesh):
        w_all = np.bincount(sample_face, weights=weight, minlength=n_faces)
        w_cov = np.bincount(sample_face[covered], weights=weight[covered], minlength=n_faces)
        face_pct = np.divide(100.0 * w_cov, w_all, out=np.zeros(n_faces), where=w_all > 0)
    return CoverageResult(
        sample_points_mm=sample_points,
        sample_face_id=sample_face,
        sample_weight_mm2=weight,
        distance_mm=distance,
        covered=covered,
        radius_mm=radius,
        spacing_mm=spacing,
        covered_pct=covered_pct,
        cad_to_scan_hausdorff_mm=hausdorff,
        face_covered_pct=face_pct,
    )
