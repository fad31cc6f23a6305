"""Point-cloud clean-up before alignment: outliers, the support plane, clutter, a crop box.

The engines are Open3D's (statistical outlier removal, RANSAC plane segmentation) and SciPy's (k-d
trees, connected components of the voxel grid: Open3D's DBSCAN, tried first, took ~3x longer for
the same clusters on million-point scans); this module turns their results into masks over the
*whole* input (NaN rows included) so that results keep the input's order and count (the
``deviations.ply`` contract).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InputError, InvalidValueError
from asbuilt.geometry._arrays import finite_rows, frozen_array, unique_with_inverse

__all__ = [
    "CleanupResult",
    "PlaneFit",
    "StrayTest",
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

log = logging.getLogger(__name__)


def _finite_rows(points_mm: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    points = np.asarray(points_mm, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InvalidValueError(f"points_mm: expected shape (N, 3), got {points.shape}")
    valid = finite_rows(points)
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


#: smallest connected piece of the other points (a share of them) that counts in the support-plane tests
PIECE_SHARE = 0.01


def fit_support_plane(
    points_mm: npt.ArrayLike,
    *,
    threshold_mm: float,
    min_share: float = 0.15,
    rng: np.random.Generator | int | None = None,
    iterations: int = 2000,
    max_ransac_points: int = 50_000,
    max_planes: int = 2,
    links: VoxelGroups | None = None,
) -> PlaneFit | None:
    """Find the plane the part stands on (RANSAC, as in source ``002_*``), or ``None`` if there is none.

    A plane counts as a support plane only when it holds at least ``min_share`` of the points, at
    least 80 % of the other points lie on one side of it, and it is wider than their footprint by
    5 % on both of its axes (a table extends beyond what stands on it). The large flat face of a
    part (a plate's top) fails the last test — the part's other faces reach at least as far as it
    does — and is kept; the next plane is then tried, up to ``max_planes`` planes, so that a small
    or sparsely scanned table under a plate is still found.

    The other points count in these tests only as far as they form connected pieces (linked within
    about 3 ``threshold_mm``, see :func:`main_cluster_mask`) of at least 1 % of them: the part's
    faces and features do, stray points spread over the scanned volume do not, even where the
    plane's points made them look dense. The footprints are nearly full extents (0.5-99.5
    percentiles).

    RANSAC runs on at most ``max_ransac_points`` random points; the tests, the least-squares refit
    and the band use all the points. ``threshold_mm`` should be at least the points' spacing
    (:func:`clean_scan` passes their 8-neighbour distance). ``links``, a :class:`VoxelGroups` of
    (at least) the finite points in voxels of 1.5 ``threshold_mm``, saves grouping them again for
    the piece test (:func:`clean_scan` shares one with :func:`main_cluster_mask`).
    """
    import open3d as o3d

    points, valid = _finite_rows(points_mm)
    _check_links(links, 1.5 * threshold_mm, len(points))
    index = np.flatnonzero(valid)
    if index.size < 100:
        return None
    gen = np.random.default_rng(rng)
    o3d.utility.random.seed(int(gen.integers(0, 2**31 - 1)))
    all_valid = index
    valid_points = points[all_valid]  # gathered once: the tests and refits below read them several times
    if index.size > max_ransac_points:
        index = np.sort(gen.choice(index, max_ransac_points, replace=False))
    pool = np.arange(index.size)  # RANSAC candidates: planes rejected so far are taken out
    for _ in range(max_planes):
        if pool.size < min_share * index.size:
            return None
        model, found = _o3d_cloud(points[index[pool]]).segment_plane(
            distance_threshold=threshold_mm, ransac_n=3, num_iterations=iterations)
        found = pool[np.asarray(found, dtype=np.int64)]
        if found.size < min_share * index.size:
            return None
        normal = np.asarray(model[:3], dtype=np.float64)
        normal, offset = normal / np.linalg.norm(normal), float(model[3] / np.linalg.norm(normal))
        on_plane = np.abs(valid_points @ normal + offset) <= threshold_mm
        rest = np.zeros(len(points), dtype=bool)
        rest[all_valid[~on_plane]] = True
        plane_pts = valid_points[on_plane]
        # stray points can only widen the others' footprint: when the plane passes with them, it passes
        if not rest.any() or _supports(plane_pts, points[rest], normal, offset, threshold_mm, gen):
            break
        groups = VoxelGroups.of(points, rest, 1.5 * threshold_mm) if links is None else links.restrict(points, rest)
        labels = groups.connected_components()
        share = np.bincount(labels, weights=groups.counts) / groups.counts.sum()
        rest = groups.expand(share[labels] >= PIECE_SHARE)
        # no piece among the other points: points sparser than threshold_mm, nothing can be told
        if rest.any() and _supports(plane_pts, points[rest], normal, offset, threshold_mm, gen):
            break
        pool = np.setdiff1d(pool, found, assume_unique=True)
    else:
        return None
    if rest.any() and np.median(points[rest] @ normal + offset) < 0:
        normal, offset = -normal, -offset
    # Refit by least squares on the points within the band and narrow the band to the plane's own noise
    # (4 robust sigmas), three times: the RANSAC radius is a search radius, and the bottom millimetres
    # of the part's walls inside it would lift and tilt the fit. The plane is then moved to its points'
    # median, so that the band is centred on the table even where those walls still lift the mean (on a
    # noiseless table the band is narrower than that lift).
    band = threshold_mm
    for _ in range(3):
        plane_pts = valid_points[np.abs(valid_points @ normal + offset) <= band]
        if len(plane_pts) < 3:
            break
        centroid = plane_pts.mean(axis=0)
        fitted = np.linalg.svd(plane_pts - centroid, full_matrices=False)[2][2]
        normal = fitted if np.dot(fitted, normal) > 0 else -fitted
        residual = (plane_pts - centroid) @ normal
        centre = float(np.median(residual))
        offset = -float(np.dot(normal, centroid)) - centre
        spread = 4.0 * 1.4826 * float(np.median(np.abs(residual - centre)))
        band = float(min(threshold_mm, max(spread, 1e-6)))
    all_heights = np.where(valid, points @ normal + offset, np.nan)
    with np.errstate(invalid="ignore"):
        inlier_mask = valid & (all_heights <= band)  # the band, and what lies below the table
    return PlaneFit(frozen_array(normal, "normal", (3,)), offset, inlier_mask, float(band))


def _supports(plane_pts: np.ndarray, rest_pts: np.ndarray, normal: np.ndarray, offset: float,
              threshold_mm: float, gen: np.random.Generator, sample: int = 100_000) -> bool:
    """Can the plane through ``plane_pts`` carry ``rest_pts`` (all on one side, a wider footprint)?

    Both tests are statistics of the points, measured on at most ``sample`` random ones of each set.
    """
    if len(rest_pts) < 3:
        return True
    if len(plane_pts) > sample:
        plane_pts = plane_pts[gen.choice(len(plane_pts), sample, replace=False)]
    if len(rest_pts) > sample:
        rest_pts = rest_pts[gen.choice(len(rest_pts), sample, replace=False)]
    heights = rest_pts @ normal + offset
    if np.median(heights) < 0:
        heights = -heights
    if np.mean(heights > threshold_mm) < 0.8:
        return False  # the other points are not on one side: a plane through the part, not under it
    basis = np.linalg.svd(np.eye(3) - np.outer(normal, normal))[0][:, :2]
    # nearly full extents: the other faces of a plate reach its top face's edges, and only there
    span_plane = np.subtract(*np.percentile(plane_pts @ basis, [99.5, 0.5], axis=0))
    span_rest = np.subtract(*np.percentile(rest_pts @ basis, [99.5, 0.5], axis=0))
    return bool(np.all(span_plane >= 1.05 * span_rest))


def main_cluster_mask(
    points_mm: npt.ArrayLike,
    *,
    eps_mm: float,
    choose: Literal["largest", "central"] = "largest",
    links: VoxelGroups | None = None,
) -> np.ndarray:
    """(N,) bool: the points of one connected cluster (the most points, or the one nearest the centroid).

    Points are linked through a voxel grid of cell ``eps_mm / 2``: two points in the same or in
    neighbouring cells (26-neighbourhood) are connected, so points closer than ``eps_mm / 2`` always
    are, points farther than ``sqrt(3) eps_mm`` never. This is single-linkage clustering like DBSCAN with
    ``min_points=1``, at the cost of a sort of the points instead of a radius search around each.
    ``links``, a :class:`VoxelGroups` of (at least) the finite points in voxels of ``eps_mm / 2``,
    saves that sort.
    """
    points, valid = _finite_rows(points_mm)
    keep = np.zeros(len(points), dtype=bool)
    if not valid.any():
        return keep
    if not (math.isfinite(eps_mm) and eps_mm > 0.0):
        raise InvalidValueError(f"main_cluster_mask: eps_mm must be a positive number, got {eps_mm}")
    _check_links(links, 0.5 * eps_mm, len(points))
    groups = VoxelGroups.of(points, valid, 0.5 * eps_mm) if links is None else links.restrict(points, valid)
    labels = groups.connected_components()
    sizes = np.bincount(labels, weights=groups.counts)
    if choose == "largest":
        chosen = int(np.argmax(sizes))
    else:
        centre = np.median(points[valid], axis=0)
        weighted = np.column_stack([np.bincount(labels, weights=groups.centroids[:, k] * groups.counts)
                                    for k in range(3)]) / sizes[:, None]
        chosen = int(np.argmin(np.linalg.norm(weighted - centre, axis=1)))
    return groups.expand(labels == chosen)


def crop_box_mask(points_mm: npt.ArrayLike, min_mm: npt.ArrayLike, max_mm: npt.ArrayLike) -> np.ndarray:
    """(N,) bool: points inside the axis-aligned box [min_mm, max_mm] (NaN rows: False)."""
    points, valid = _finite_rows(points_mm)
    low = frozen_array(min_mm, "min_mm", (3,))
    high = frozen_array(max_mm, "max_mm", (3,))
    if np.any(high <= low):
        raise InputError(f"crop box: max {high.tolist()} must exceed min {low.tolist()} on every axis")
    with np.errstate(invalid="ignore"):
        return valid & np.all((points >= low) & (points <= high), axis=1)


def _check_links(links: VoxelGroups | None, voxel_mm: float, count: int) -> None:
    """A shared grouping must be of these points and in voxels of the size the caller links through."""
    if links is not None and (links.group.shape[0] != count or not math.isclose(links.voxel_mm, voxel_mm)):
        raise InvalidValueError(
            f"links: expected a VoxelGroups of {count} points in voxels of {voxel_mm:.6g} mm, got one of "
            f"{links.group.shape[0]} points in voxels of {links.voxel_mm:.6g} mm"
        )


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
    min_neighbours: int = 2,
    rng: np.random.Generator | int | None = None,
) -> CleanupResult:
    """Decide which scan points belong to the part: crop, outliers, support plane, main cluster.

    The support plane goes first (RANSAC on everything). The points left are grouped in voxels as
    large as a point's neighbourhood of ~8 points, and a voxel whose 3x3x3 block of voxels holds at
    most ``min_neighbours`` points is isolated: its points are outliers (a surface, even a defect's,
    is dense; stray points are not). The part is then the
    largest connected cluster (:func:`main_cluster_mask`, linked through voxels of 1.5 scales):
    clutter standing apart from the part (a fixture, another object) is excluded.

    Parameters
    ----------
    points_mm : (N, 3) float64
        The scan; NaN rows are excluded.
    spacing_mm : float, optional
        Neighbourhood scale (mm): the typical distance of a point to its 8th nearest neighbour;
        estimated from the data when omitted. Sets the voxel (1 scale), the plane's RANSAC radius
        (1 scale) and the cluster link (3 scales).
    remove_plane : bool
        Look for and exclude a support plane.
    crop : (min (3,), max (3,)), optional
        Keep only points inside this box.
    min_neighbours : int
        Isolation threshold (points in a voxel's 3x3x3 block, itself included).
    rng : numpy.random.Generator or int or None
        Seeds the plane's RANSAC.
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
    if not keep.any():
        raise InputError("no scan point lies inside the crop box", hint="check --crop (mm, scan frame)")
    scale = float(spacing_mm) if spacing_mm is not None else neighbourhood_scale_mm(points[keep])
    # the plane's piece test and the main cluster link points through the same voxels (1.5 scales): grouped once
    links = VoxelGroups.of(points, keep, 1.5 * scale)
    plane = None
    if remove_plane:
        plane = fit_support_plane(np.where(keep[:, None], points, np.nan), threshold_mm=scale, rng=rng, links=links)
        if plane is not None:
            reasons["support_plane"] = int((keep & plane.inlier_mask).sum())
            keep &= ~plane.inlier_mask
    if not keep.any():
        raise InputError("the scan holds only its support plane", hint="check the file, or pass --keep-plane")
    groups = VoxelGroups.of(points, keep, scale)
    # isolated points: at most ``min_neighbours`` points within about a voxel, where a surface has ~8 or more
    inliers = groups.expand(groups.neighbourhood_counts() > min_neighbours)
    reasons["outlier"] = int((keep & ~inliers).sum())
    keep &= inliers
    if keep.sum() > 10:
        cluster = main_cluster_mask(np.where(keep[:, None], points, np.nan), eps_mm=3.0 * scale, links=links)
        reasons["clutter"] = int((keep & ~cluster).sum())
        keep &= cluster
    if not keep.any():
        raise InputError("clean-up left no points of the part", hint="check --crop, or pass --keep-plane")
    log.debug("clean-up excluded %s", reasons)
    return CleanupResult(keep, reasons, plane)


@dataclass(frozen=True, slots=True)
class VoxelGroups:
    """Points grouped by the cubic voxel they fall in.

    Attributes
    ----------
    centroids : (M, 3) float64
        Mean of the points of each occupied voxel (mm).
    group : (N,) int64
        Voxel of each input point, -1 for points left out.
    keys : (M,) int64
        Sorted linear index of each voxel's cell.
    counts : (M,) int64
        Points in each voxel.
    span : (3,) int64
        Cells along x, y, z (keys are ``(x * span_y + y) * span_z + z``).
    voxel_mm : float
        Edge of the voxels (mm).
    """

    centroids: np.ndarray
    group: np.ndarray
    keys: np.ndarray
    counts: np.ndarray
    span: np.ndarray
    voxel_mm: float

    @classmethod
    def of(cls, points: np.ndarray, include: np.ndarray, voxel_mm: float) -> VoxelGroups:
        """Group the ``include``-d rows of ``points`` (N, 3) into voxels of ``voxel_mm``."""
        index = np.flatnonzero(include)
        # cells start at 1 and the span has a free layer on each side, so that the keys of the
        # 26 neighbours of any cell are distinct and never wrap around (see neighbourhood_counts)
        chosen = points[index]
        # column by column: numpy's axis-0 min/max over (N, 3) rows is ~8x slower (same values)
        lowest = np.array([chosen[:, k].min() for k in range(3)])
        cells = np.floor((chosen - lowest) / voxel_mm).astype(np.int64) + 1
        span = np.array([cells[:, k].max() for k in range(3)]) + 2
        key = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]
        keys, inverse, counts = unique_with_inverse(key)
        sums = np.column_stack([np.bincount(inverse, weights=chosen[:, k], minlength=counts.size)
                                for k in range(3)])
        group = np.full(len(points), -1, dtype=np.int64)
        group[index] = inverse
        return cls(sums / counts[:, None], group, keys, counts, span, float(voxel_mm))

    def restrict(self, points: np.ndarray, include: np.ndarray) -> VoxelGroups:
        """The same voxels for only the ``include``-d rows of ``points`` (N, 3), the points grouped here.

        Rows not grouped here stay out; voxels left empty are dropped. The voxel grid stays this one's
        (:meth:`of` of the subset would put its corner at the subset's lowest point), and no sort is needed:
        ~0.05 s instead of ~0.2 s at a million points.
        """
        member = np.flatnonzero(include & (self.group >= 0))
        voxel = self.group[member]
        counts = np.bincount(voxel, minlength=self.keys.size)
        occupied = counts > 0
        renumber = np.cumsum(occupied) - 1
        inverse = renumber[voxel]
        counts = counts[occupied]
        sums = np.column_stack([np.bincount(inverse, weights=points[member, k], minlength=counts.size)
                                for k in range(3)])
        group = np.full(len(points), -1, dtype=np.int64)
        group[member] = inverse
        return VoxelGroups(sums / counts[:, None], group, self.keys[occupied], counts, self.span, self.voxel_mm)

    def _column(self, dx: int, dy: int) -> tuple[np.ndarray, np.ndarray]:
        """For each voxel, where the column of cells (x+dx, y+dy, z-1..z+1) would start in ``keys``.

        Returns ``(at, wanted)``, both (M,) int64: ``wanted`` is the key of cell (x+dx, y+dy, z-1), ``at``
        its insertion index. The three cells of the column are consecutive keys, so the occupied ones are
        at ``at``, ``at + 1``, ``at + 2`` at most: one search per column instead of one per cell.
        """
        sy, sz = int(self.span[1]), int(self.span[2])
        wanted = self.keys + (dx * sy + dy) * sz - 1
        return np.searchsorted(self.keys, wanted), wanted

    def _matches(self, at: np.ndarray, wanted: np.ndarray, dz: int) -> tuple[np.ndarray, np.ndarray]:
        """(hit (M,) bool, index (M,) int64): is cell ``wanted + 1 + dz`` occupied, and which voxel it is."""
        target = wanted + 1 + dz
        # the cell, if occupied, is at one of the next 3 places from `at` (in order of the column)
        index = np.minimum(at, self.keys.size - 1)
        for step in (1, 2):
            behind = (self.keys[index] < target) & (index < self.keys.size - 1)
            index = np.where(behind, np.minimum(at + step, self.keys.size - 1), index)
        return self.keys[index] == target, index

    def neighbourhood_counts(self) -> np.ndarray:
        """(M,) int64: points in each voxel and its 26 neighbours (a 3-voxel cube around it)."""
        total = np.zeros(self.keys.size, dtype=np.int64)
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                at, wanted = self._column(dx, dy)
                for dz in (-1, 0, 1):
                    hit, index = self._matches(at, wanted, dz)
                    total += np.where(hit, self.counts[index], 0)
        return total

    def connected_components(self) -> np.ndarray:
        """(M,) int64 component label of each voxel, voxels linked to their 26 neighbours."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        rows, cols = [], []
        # 13 of the 26 directions: each neighbouring pair is linked once
        directions = [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)][14:]
        for dx, dy in dict.fromkeys((dx, dy) for dx, dy, _ in directions):
            at, wanted = self._column(dx, dy)
            for dz in [dz for ex, ey, dz in directions if (ex, ey) == (dx, dy)]:
                hit, index = self._matches(at, wanted, dz)
                rows.append(np.flatnonzero(hit))
                cols.append(index[hit])
        row, col = np.concatenate(rows), np.concatenate(cols)
        graph = coo_matrix((np.ones(row.size, np.int8), (row, col)), shape=(self.keys.size,) * 2)
        return connected_components(graph, directed=False)[1].astype(np.int64)

    def expand(self, voxel_mask: np.ndarray) -> np.ndarray:
        """(N,) bool per point from an (M,) bool per voxel (False for points left out)."""
        return np.where(self.group >= 0, voxel_mask[np.maximum(self.group, 0)], False)


#: nearest points looked up beyond a stray candidate's neighbours, to replace flagged ones in later passes
CLUMP_EXTRA = 4
#: neighbours whose nominal surface normal lies within this of a stray candidate's are on its surface (degrees)
SAME_SURFACE_DEG = 30.0


class StrayTest:
    """The scan points prepared for :func:`stray_point_mask` (a KD-tree of the finite rows).

    Building the tree is most of the test's cost (0.2 s at a million points) and needs only the
    points, and SciPy builds it without holding the GIL: a caller can build it in a thread while it
    computes which points to test.

    Parameters
    ----------
    points_mm : (N, 3) float64
        The points (mm); NaN rows are ignored.

    Attributes
    ----------
    points : (N, 3) float64
        The points as given (mm).
    valid : (N,) bool
        Rows with finite coordinates.
    pool : (P,) int64
        Indices of those rows, in order: point ``i`` of the tree is row ``pool[i]``.
    tree : scipy.spatial.cKDTree or None
        KD-tree of ``points[pool]``; None when no row is finite.
    """

    def __init__(self, points_mm: npt.ArrayLike) -> None:
        from scipy.spatial import cKDTree

        self.points, valid = _finite_rows(points_mm)
        self.valid = valid
        self.pool = np.flatnonzero(valid)
        self.tree = cKDTree(self.points[self.pool], balanced_tree=False, compact_nodes=False) \
            if self.pool.size else None

    def mask(self, candidates: npt.ArrayLike, *, neighbours: int = 12, ratio: float = 8.0,
             deviation_mm: npt.ArrayLike | None = None, surface_normal: npt.ArrayLike | None = None,
             passes: int = 4) -> np.ndarray:
        """(N,) bool: the ``candidates`` ((N,) bool) that lie off their neighbours' surface, or (with
        ``deviation_mm`` (N,)) whose deviation stands apart from that of their neighbours (those whose
        nominal surface faces the same way, given ``surface_normal`` (N, 3)); see :func:`stray_point_mask`.

        Strays in a clump hold each other up: the one nearest the surface has the others among its
        neighbours, farther out than itself (benchmark scans with 30 % stray points kept clumps of 3-4
        strays 1-2 mm off a face). So, given the deviations, their test runs in up to ``passes`` passes:
        each tests again, on its nearest neighbours not flagged so far, the candidates a newly flagged
        point was near. The geometric test runs once: run again around the points it had flagged, it
        flagged their neighbours in turn (a noiseless benchmark scan of a slotted bar: 20 -> 32 of its
        30 000 points).
        """
        if passes < 1:
            raise InvalidValueError(f"StrayTest.mask: passes must be at least 1, got {passes}")
        points, pool = self.points, self.pool
        test = np.flatnonzero(np.asarray(candidates, dtype=bool) & self.valid)
        stray = np.zeros(len(points), dtype=bool)
        if test.size == 0 or pool.size <= neighbours + 1 or self.tree is None:
            return stray
        deviation = None if deviation_mm is None else np.asarray(deviation_mm, dtype=np.float64)
        normal = None if surface_normal is None else np.asarray(surface_normal, dtype=np.float64)
        noise = 0.0
        if deviation is not None and np.isfinite(deviation).any():
            noise = 1.4826 * float(np.nanmedian(np.abs(deviation - np.nanmedian(deviation))))
        # a few more than the neighbours, to have as many left once the flagged ones are passed over
        _, index = self.tree.query(points[test], k=min(neighbours + 1 + CLUMP_EXTRA, pool.size))
        own = np.searchsorted(pool, test)  # each candidate's place in the tree
        flagged = np.zeros(pool.size, dtype=bool)
        rows = np.arange(test.size)
        for done in range(passes):
            # the nearest neighbours not flagged (flagged ones only where too few are left), itself last
            passed_over = flagged[index[rows]].astype(np.int8) + 2 * (index[rows] == own[rows, None])
            order = np.argsort(passed_over, axis=1, kind="stable")[:, :neighbours]
            around = pool[np.take_along_axis(index[rows], order, axis=1)]  # (R, neighbours) rows of points
            found = _off_surface(points, test, around, ratio) if done == 0 else np.zeros(rows.size, dtype=bool)
            if deviation is not None:
                found |= _deviation_apart(deviation, test[rows], around, ratio, noise, normal)
            newly = np.zeros(pool.size, dtype=bool)
            newly[own[rows[found]]] = True
            flagged |= newly
            rows = np.flatnonzero(newly[index].any(axis=1) & ~flagged[own])
            if deviation is None or rows.size == 0:
                break
        stray[pool[flagged]] = True
        return stray


def _off_surface(points: np.ndarray, test: np.ndarray, around: np.ndarray, ratio: float) -> np.ndarray:
    """(M,) bool: rows ``test`` (M,) of ``points`` farther from the plane of their neighbours (rows ``around``
    (M, k)) than ``ratio`` times the neighbours' spread about it (see :func:`stray_point_mask`)."""
    near = points[around]  # (M, k, 3)
    weight = np.ones(near.shape[:2])
    for _ in range(2):  # fit, then refit without the neighbours far off the first plane (other strays)
        total = weight.sum(axis=1)
        centre = np.einsum("mk,mki->mi", weight, near) / total[:, None]
        offsets = near - centre[:, None, :]
        cov = np.einsum("mk,mki,mkj->mij", weight, offsets, offsets) / total[:, None, None]
        evals, evecs = np.linalg.eigh(cov)
        normal = evecs[:, :, 0]
        residual = np.abs(np.einsum("mki,mi->mk", offsets, normal))
        weight = (residual <= 3.0 * np.median(residual, axis=1, keepdims=True) + 1e-12).astype(np.float64)
    # the neighbours' spread about the refitted plane: the larger of their RMS (kept ones) and of a
    # robust scale over all of them, so that trimming a curved patch does not shrink it
    rms = np.sqrt(np.maximum(evals[:, 0], 0.0))
    spread = np.maximum(rms, 1.4826 * np.median(residual, axis=1))
    distance = np.abs(np.einsum("mi,mi->m", points[test] - centre, normal))
    return np.asarray(distance > ratio * np.maximum(spread, 1e-9))


def _deviation_apart(deviation_mm: np.ndarray, test: np.ndarray, around: np.ndarray, ratio: float,
                     floor_mm: float, surface_normal: np.ndarray | None = None, company: int = 2) -> np.ndarray:
    """(M,) bool: rows ``test`` (M,) whose deviation lies beyond all but ``company`` of their neighbours'
    (rows ``around`` (M, k)) by more than ``ratio`` times the neighbours' robust spread (1.4826 MAD), or
    ``floor_mm`` where that is larger (the scan's: 12 neighbours' spread can come out at a third of the
    noise by chance, and a noise point 4 sigmas out would go).

    A stray point beside a sharp edge has neighbours on two faces, whose plane fits none of them, so the
    geometric test cannot flag it; but the deviation is continuous across an edge, and the neighbours'
    agree where the stray's does not (the demo part: stray points 0.2-0.64 mm off the rims of its top face
    and bores set the minimum and failed two faces without a defect). Beyond all but two neighbours, so
    that three strays side by side (seen 0.5 mm over a face in a benchmark scan with 30 % stray points)
    do not hold each other up, while a point at the border of a sharp step of deviation (a face offset
    as a whole) has more neighbours of its own side and stays. A smooth defect's extreme lies beyond its
    neighbours only by its curvature over their distance, which their own spread exceeds.

    The deviation steps where two faces meet if one is shrunk or shifted apart from the other, and
    the points of a sparsely seen side face beside a dense top face have few neighbours on their own
    face (benchmark plate with shrinkage: side points at -0.12 mm among top points at 0 went as
    strays). Given ``surface_normal`` (N, 3), the unit normals of the nominal where the deviations were
    measured, a candidate with ``company + 3`` neighbours on its own surface (normals within
    ``SAME_SURFACE_DEG``) is judged against those alone, and one with fewer is kept where two of them
    agree with it (within ``ratio`` times ``floor_mm``). One agreeing is not enough: two strays side
    by side would keep each other (a benchmark plate: two strays 1.3 mm off set its maximum); so an
    edge point of a face seen 50x more sparsely than its neighbour, with no two of its own near, still
    goes (2 % of such a face in a test, 4 % without the normals).
    """
    own = deviation_mm[test]
    near = deviation_mm[around]
    result = _beyond_company(own, near, ratio, floor_mm, company)
    if surface_normal is None:
        return result
    facing = np.einsum("mki,mi->mk", surface_normal[around], surface_normal[test])
    with np.errstate(invalid="ignore"):  # NaN normals (no deviation) face nowhere
        own_surface = np.where(facing >= math.cos(math.radians(SAME_SURFACE_DEG)), near, np.nan)
        agreeing = (np.abs(own_surface - own[:, None]) <= ratio * max(floor_mm, 1e-6)).sum(axis=1)
    enough = np.isfinite(own_surface).sum(axis=1) >= company + 3
    result[enough] = _beyond_company(own[enough], own_surface[enough], ratio, floor_mm, company)
    result[~enough & (agreeing >= 2)] = False
    return result


def _beyond_company(own: np.ndarray, near: np.ndarray, ratio: float, floor_mm: float, company: int) -> np.ndarray:
    """(M,) bool: ``own`` (M,) beyond all but ``company`` of the finite ``near`` (M, k) by more than ``ratio``
    times their robust spread or ``floor_mm`` (False for rows with fewer than ``company + 3`` of them)."""
    count = np.isfinite(near).sum(axis=1)
    result = np.zeros(len(own), dtype=bool)
    rows = np.flatnonzero(np.isfinite(own) & (count >= company + 3))
    if rows.size == 0:
        return result
    own, near, count = own[rows], near[rows], count[rows]
    level = np.nanmedian(near, axis=1)
    scale = np.maximum(1.4826 * np.nanmedian(np.abs(near - level[:, None]), axis=1), floor_mm)
    ordered = np.sort(near, axis=1)  # NaN sort last
    low = ordered[:, company]
    high = ordered[np.arange(rows.size), count - 1 - company]
    result[rows] = np.maximum(own - high, low - own) > ratio * np.maximum(scale, 1e-6)
    return result


def stray_point_mask(
    points_mm: npt.ArrayLike, candidates: npt.ArrayLike, *, neighbours: int = 12, ratio: float = 8.0,
    deviation_mm: npt.ArrayLike | None = None, surface_normal: npt.ArrayLike | None = None,
) -> np.ndarray:
    """(N,) bool: the ``candidates`` that lie off the surface their neighbours form (stray points).

    For each candidate, a plane is fitted to its ``neighbours`` nearest other points (NaN rows are
    ignored) and refitted without those more than 3 median residuals off it (so that two strays side
    by side do not hold each other up); the candidate is stray when its distance to that plane
    exceeds ``ratio`` times the neighbours' spread about it. Points on a smooth surface (a defect's too) lie on their
    neighbours' plane to within that spread; points floating near a surface do not. Where the
    neighbourhood is not flat (an edge, a corner) the spread is large and nothing is flagged there;
    given the points' signed deviations ``deviation_mm`` (N,), a candidate whose deviation lies beyond
    all but two of those neighbours' by more than ``ratio`` times their robust spread is stray too
    (:func:`_deviation_apart`): that test sees the strays beside edges.

    Written by hand: the engines' outlier filters (statistical, radius) test density only, and a stray
    point close to a dense surface has a dense neighbourhood. :class:`StrayTest` prepares the points
    once (to build the KD-tree in a thread meanwhile, or to test several candidate sets).

    Parameters
    ----------
    points_mm : (N, 3) float64
    candidates : (N,) bool
        Points to test (e.g. those with unusually large deviations); the others are never flagged.
    deviation_mm : (N,) float64, optional
        Signed deviations of the points (mm; NaN where none).
    surface_normal : (N, 3) float64, optional
        Unit normal of the nominal surface where each deviation was measured (NaN where none): the
        deviations are compared among neighbours on the same surface only.
    """
    points, valid = _finite_rows(points_mm)
    if not (np.asarray(candidates, dtype=bool) & valid).any():
        return np.zeros(len(points), dtype=bool)  # no tree needed
    return StrayTest(points).mask(candidates, neighbours=neighbours, ratio=ratio, deviation_mm=deviation_mm,
                                  surface_normal=surface_normal)


def neighbourhood_scale_mm(points_mm: np.ndarray, *, neighbour: int = 8, sample: int = 2000, rng: int = 0) -> float:
    """Median distance (mm) of a sample of the points to their ``neighbour``-th nearest neighbour.

    Unlike the nearest-neighbour spacing it does not shrink where several overlapping views put
    points close together, so it suits voxel and cluster sizes.
    """
    from scipy.spatial import cKDTree

    points = points_mm[finite_rows(points_mm)]
    if len(points) <= neighbour:
        raise InputError(f"need more than {neighbour} points to estimate the point spacing, got {len(points)}")
    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)
    gen = np.random.default_rng(rng)
    probe = points[gen.choice(len(points), size=min(sample, len(points)), replace=False)]
    distance, _ = tree.query(probe, k=neighbour + 1)
    return float(np.median(distance[:, neighbour]))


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
