"""Primitive fitting: a measured closed outline split into lines, arcs and circles within a tolerance.

Nothing in OpenCV or shapely segments a noisy closed curve into fitted lines *and* arcs
(``approxPolyDP`` gives polygons only; ``fitEllipse``/``fitLine`` fit one primitive to given points),
so the segmentation is written here:

1. a ring that one circle fits within the tolerance is a circle;
2. otherwise Douglas–Peucker breakpoints (at the tolerance) are candidate junctions, and vertices
   where the outline turns by more than ``corner_deg`` are corners that always split it;
3. between corners, dynamic programming over the breakpoints picks the fewest primitives (line or
   arc, each fitted to its points by total least squares / geometric circle fit) whose 99th-percentile
   residual stays within the tolerance, ties broken by the sum of squared residuals;
4. consecutive primitives meet at the intersection of two lines (sharp corners) or at the mean of
   the junction point's projections onto both (tangent line-arc joins), so loops close exactly.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from asbuilt.errors import InvalidValueError
from asbuilt.geometry.profile import Arc2D, Circle2D, Line2D

__all__ = ["CircleFit", "FittedPrimitive", "fit_circle", "fit_circle_consensus", "fit_circle_trimmed", "fit_line",
           "fit_primitives", "sample_primitives"]

Primitive = Line2D | Arc2D | Circle2D


@dataclass(frozen=True, slots=True)
class CircleFit:
    """Geometric circle fit: ``center_mm (2,)``, ``radius_mm``, residuals (N,) signed radial, ``rms_mm``."""

    center_mm: np.ndarray
    radius_mm: float
    residuals_mm: np.ndarray
    rms_mm: float

    @property
    def roundness_mm(self) -> float:
        """Peak-to-valley radial deviation (the roundness of ISO 12181, least-squares reference)."""
        return float(self.residuals_mm.max() - self.residuals_mm.min()) if self.residuals_mm.size else 0.0

    def goes_round(self, ring: np.ndarray) -> bool:
        """Whether a hole's or an outline's points (N, 2) mm fitted by this circle go round its centre: their
        mean lies within 0.9 radii of it, as for points spread evenly over more than a quarter turn (a
        half circle's lie 0.64 radii off). Two lines back and forth along a sliver fit a circle of hundreds
        of mm within a fraction of the sliver's width, one that lies beside them: no circle of that ring."""
        return float(np.linalg.norm(np.asarray(ring).mean(axis=0) - self.center_mm)) < 0.9 * self.radius_mm


def fit_circle(points: np.ndarray, *, iterations: int = 20) -> CircleFit:
    """Least-squares circle (algebraic start, then Gauss–Newton on the geometric distances).

    Both steps solve their normal equations by hand (2x2 and 3x3, on coordinates centred on the points'
    mean): the primitive fitter calls this hundreds of times per photo on 15-150 points, where
    ``np.linalg.lstsq``'s overhead was most of the cost (it took 2.7x as long; the circles are the same to
    1e-6 relative on the benchmark's photos). Where a step's normal equations are poorly conditioned
    (nearly straight runs) the step is ``lstsq``'s.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    n = len(p)
    if n < 3:
        raise InvalidValueError(f"fit_circle: need at least 3 points, got {n}")
    m = p.mean(axis=0)
    x = p[:, 0] - m[0]
    y = p[:, 1] - m[1]
    z = x * x + y * y
    # algebraic (Kasa) circle x^2 + y^2 = a x + b y + c; with centred x, y its normal equations decouple c
    sxx, sxy, syy = float(x @ x), float(x @ y), float(y @ y)
    det = sxx * syy - sxy * sxy
    if det > 1e-12 * sxx * syy:
        xz, yz = float(x @ z), float(y @ z)
        a, b, c = (syy * xz - sxy * yz) / det, (sxx * yz - sxy * xz) / det, float(z.mean())
    else:  # (nearly) collinear points: the minimum-norm solution
        sol, *_ = np.linalg.lstsq(np.column_stack([x, y, np.ones(n)]), z, rcond=None)
        a, b, c = (float(v) for v in sol)
    cx, cy = 0.5 * a, 0.5 * b
    r = math.sqrt(max(c + cx * cx + cy * cy, 1e-300))
    for _ in range(iterations):
        dx, dy = x - cx, y - cy
        dist = np.hypot(dx, dy)
        dist[dist == 0] = 1e-12
        ux, uy = dx / dist, dy / dist
        res = dist - r
        # Gauss–Newton with the Jacobian J = -[ux uy 1]: (J^T J) step = -J^T res, solved by hand where it
        # is well conditioned; a nearly straight run (a radius of metres) squares J's poor condition, and
        # there the step is J's own least-squares solution
        step = _solve_sym3(float(ux @ ux), float(ux @ uy), float(ux.sum()), float(uy @ uy), float(uy.sum()),
                           float(n), float(ux @ res), float(uy @ res), float(res.sum()))
        if step is None:
            sol, *_ = np.linalg.lstsq(np.column_stack([ux, uy, np.ones(n)]), res, rcond=None)
            step = (float(sol[0]), float(sol[1]), float(sol[2]))
        cx, cy, r = cx + step[0], cy + step[1], r + step[2]
        if max(abs(step[0]), abs(step[1]), abs(step[2])) < 1e-12 * max(1.0, abs(r)):
            break
    res = np.hypot(x - cx, y - cy) - r
    return CircleFit(np.array([cx + m[0], cy + m[1]]), float(abs(r)), res, float(np.sqrt(np.mean(res**2))))


def _solve_sym3(a11: float, a12: float, a13: float, a22: float, a23: float, a33: float,
                b1: float, b2: float, b3: float) -> tuple[float, float, float] | None:
    """Solution of a symmetric positive semi-definite 3x3 system by cofactors; None when it is poorly
    conditioned (its determinant below 1e-6 of its diagonal's product, Hadamard's bound)."""
    c11, c12, c13 = a22 * a33 - a23 * a23, a13 * a23 - a12 * a33, a12 * a23 - a13 * a22
    det = a11 * c11 + a12 * c12 + a13 * c13
    if not math.isfinite(det) or det <= 1e-6 * a11 * a22 * a33:
        return None
    c22, c23, c33 = a11 * a33 - a13 * a13, a12 * a13 - a11 * a23, a11 * a22 - a12 * a12
    return ((c11 * b1 + c12 * b2 + c13 * b3) / det, (c12 * b1 + c22 * b2 + c23 * b3) / det,
            (c13 * b1 + c23 * b2 + c33 * b3) / det)


def fit_circle_trimmed(points: np.ndarray, *, k: float = 3.5, floor_mm: float = 0.005, rounds: int = 3
                       ) -> tuple[CircleFit, np.ndarray]:
    """:func:`fit_circle` refitted on the points within ``k`` robust sigmas (1.4826 MAD of the radial
    residuals, at least ``floor_mm``) of the previous fit: ``(fit on the inliers, inlier mask (N,))``.

    A few edge points taken on the wrong boundary (a shadow's, a wall's foot) would otherwise pull a
    least-squares circle by a fraction of their offset.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    keep = np.ones(len(p), bool)
    fit = fit_circle(p)
    for _ in range(rounds):
        res = np.linalg.norm(p - fit.center_mm, axis=1) - fit.radius_mm
        mad = float(np.median(np.abs(res[keep] - np.median(res[keep]))))
        new = np.abs(res - np.median(res[keep])) <= max(k * 1.4826 * mad, floor_mm)
        if new.sum() < 3 or np.array_equal(new, keep):
            break
        keep = new
        fit = fit_circle(p[keep])
    return fit, keep


def fit_circle_consensus(points: np.ndarray, threshold_mm: float, *, alternatives: np.ndarray | None = None,
                         hypotheses: int = 300, seed: int = 0) -> tuple[CircleFit, np.ndarray, np.ndarray]:
    """The circle that the most points lie within ``threshold_mm`` of (RANSAC over 3-point circles, then
    least squares on its inliers, four times), each point read at whichever of its two readings is nearer;
    the least-squares circle of all points if no sampled circle holds three of them.

    Parameters
    ----------
    points : (N, 2) float64
        Edge points (mm), N >= 3.
    threshold_mm : float
        Largest radial distance of an inlier.
    alternatives : (N, 2) float64, optional
        Each point's other possible reading (a hole's rim seen beside its wall may be its top edge or
        its foot: :func:`asbuilt.profile.rectify.hole_to_mm`); NaN where there is none.
    hypotheses, seed
        Number of random 3-point circles, and the seed that draws them (the result is deterministic). With
        60 % of the points on the circle 100 draws would all miss it with a chance of 3e-11, but where a
        shadow's ring holds nearly as many points, 100 picked the ring for one hole of the benchmark's
        (0.74 mm off) that 300 did not.

    Returns
    -------
    fit : CircleFit
        Least-squares circle of the inliers (residuals over them only).
    inliers : (N,) bool
    chosen : (N, 2) float64
        The reading of each point nearer the circle.

    A trimmed least-squares fit (:func:`fit_circle_trimmed`) starts from all points, and where a
    shadow's or a wall's edge puts a quarter of them 1-3 px off the rim it starts off-centre and keeps
    them; a consensus does not depend on them. Written here: OpenCV has no circle RANSAC, and
    scikit-image's knows nothing of a point's two readings.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    alt = np.full_like(p, np.nan) if alternatives is None else np.asarray(alternatives, dtype=np.float64)
    pool = np.vstack([p, alt[np.isfinite(alt).all(axis=1)]])  # every reading may be drawn
    rng = np.random.default_rng(seed)
    a, b, c = (pool[rng.integers(0, len(pool), hypotheses)] for _ in range(3))
    # circumcentres of the sampled triples (collinear or repeated triples give no circle)
    det = 2.0 * (a[:, 0] * (b[:, 1] - c[:, 1]) + b[:, 0] * (c[:, 1] - a[:, 1]) + c[:, 0] * (a[:, 1] - b[:, 1]))
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    a2, b2, c2 = (a**2).sum(axis=1), (b**2).sum(axis=1), (c**2).sum(axis=1)
    centre = np.column_stack([(a2 * (b[:, 1] - c[:, 1]) + b2 * (c[:, 1] - a[:, 1]) + c2 * (a[:, 1] - b[:, 1])) / det,
                              (a2 * (c[:, 0] - b[:, 0]) + b2 * (a[:, 0] - c[:, 0]) + c2 * (b[:, 0] - a[:, 0])) / det])
    radius = np.linalg.norm(a - centre, axis=1)

    two = np.isfinite(alt).all(axis=1)

    def nearer(cen: np.ndarray, rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distances (H, N) of each point's nearer reading from H circles, and whether it is the other."""
        d_main = np.abs(np.hypot(p[None, :, 0] - cen[:, None, 0], p[None, :, 1] - cen[:, None, 1]) - rad[:, None])
        use_alt = np.zeros(d_main.shape, bool)
        if two.any():
            q = alt[two]
            d_alt = np.abs(np.hypot(q[None, :, 0] - cen[:, None, 0], q[None, :, 1] - cen[:, None, 1]) - rad[:, None])
            use_alt[:, two] = d_alt < d_main[:, two]
            d_main[:, two] = np.minimum(d_main[:, two], d_alt)
        return d_main, use_alt

    dist, _ = nearer(centre, radius)
    best = int(np.argmax(np.where(ok, (dist <= threshold_mm).sum(axis=1), -1)))
    if not ok[best]:
        fit = fit_circle(p)
        return fit, np.ones(len(p), bool), p.copy()
    cen, rad = centre[best], radius[best]
    for _ in range(4):
        dist, use_alt = nearer(cen[None], np.array([rad]))
        inliers = dist[0] <= threshold_mm
        chosen = np.where(use_alt[0][:, None], alt, p)
        if inliers.sum() < 3:
            fit = fit_circle(p)
            return fit, np.ones(len(p), bool), p.copy()
        fit = fit_circle(chosen[inliers])
        cen, rad = fit.center_mm, fit.radius_mm
    return fit, inliers, chosen


def fit_line(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Total-least-squares line: ``(point (2,), unit direction (2,), signed residuals (N,))``.

    The direction is the principal axis of the points' 2x2 covariance, in closed form (an SVD of the
    N x 2 points cost 5x more on the primitive fitter's short runs).
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    m = p.mean(axis=0)
    q = p - m
    x, y = q[:, 0], q[:, 1]
    angle = 0.5 * math.atan2(2.0 * float(x @ y), float(x @ x) - float(y @ y))
    d = np.array([math.cos(angle), math.sin(angle)])
    return m, d, q @ np.array([-d[1], d[0]])


@dataclass(frozen=True, slots=True)
class FittedPrimitive:
    """A primitive with the statistics of its fit: ``rms_mm``, ``max_mm`` (|residual|), ``points``."""

    shape: Primitive
    rms_mm: float
    max_mm: float
    points: int
    first: int
    last: int

    @property
    def kind(self) -> str:
        return {Line2D: "line", Arc2D: "arc", Circle2D: "circle"}[type(self.shape)]


def _douglas_peucker(points: np.ndarray, i: int, j: int, eps: float, out: list[int]) -> None:
    """Indices of DP breakpoints strictly between i and j (open polyline points[i..j])."""
    stack = [(i, j)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        seg = points[a + 1:b]
        d = points[b] - points[a]
        norm = float(np.hypot(*d))
        if norm == 0:
            dist = np.linalg.norm(seg - points[a], axis=1)
        else:
            dist = np.abs(d[0] * (seg[:, 1] - points[a, 1]) - d[1] * (seg[:, 0] - points[a, 0])) / norm
        k = int(np.argmax(dist))
        if dist[k] > eps:
            mid = a + 1 + k
            out.append(mid)
            stack.append((a, mid))
            stack.append((mid, b))


def _p99_abs(residuals: np.ndarray) -> float:
    """``np.quantile(np.abs(residuals), 0.99)`` (linear interpolation), the same number, from a partial sort.

    ``np.quantile``'s overhead (~0.15 ms a call) was a fifth of the primitive fitting, which asks for
    this hundreds of times per photo; the index, the weight and the interpolation are numpy's own.
    """
    values = np.abs(residuals)
    n = values.size
    q = 0.99
    position = (n - 1) * q  # numpy's virtual index for its "linear" method
    if position >= n - 1:  # one value
        return float(values.max())
    low = math.floor(position)
    pair = np.partition(values, [low, low + 1])[[low, low + 1]]
    below, above = float(pair[0]), float(pair[1])
    weight = position - low
    diff = above - below
    return above - diff * (1.0 - weight) if weight >= 0.5 else below + diff * weight


def _fit_span(points: np.ndarray, tol: float) -> tuple[str, float, float] | None:
    """Best primitive for an open run of points: (kind, sse, p99) or None."""
    if len(points) < 3:
        return None
    _, _, res = fit_line(points)
    p99 = _p99_abs(res)
    if p99 <= tol:
        return "line", float(res @ res), p99
    if len(points) < 6:
        return None
    fit = fit_circle(points, iterations=8)
    chord = float(np.linalg.norm(points[-1] - points[0]))
    length = float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
    if fit.radius_mm > 20.0 * max(length, chord, 1e-9):
        return None
    p99 = _p99_abs(fit.residuals_mm)
    if p99 <= tol:
        return "arc", float(fit.residuals_mm @ fit.residuals_mm), p99
    return None


def _corners(points: np.ndarray, idx: list[int], corner_deg: float) -> list[int]:
    """Positions k in ``idx`` of the breakpoints where the polyline through ``points[idx]`` (closed) turns
    by more than ``corner_deg`` (a breakpoint that coincides with a neighbour turns by 0)."""
    v = points[np.asarray(idx)]
    u, w = v - np.roll(v, 1, axis=0), np.roll(v, -1, axis=0) - v
    nu, nw = np.hypot(u[:, 0], u[:, 1]), np.hypot(w[:, 0], w[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        cos = np.clip(np.einsum("ij,ij->i", u, w) / (nu * nw), -1.0, 1.0)
    turn = np.where((nu == 0) | (nw == 0), 0.0, np.degrees(np.arccos(cos)))
    return [int(k) for k in np.flatnonzero(turn > corner_deg)]


def fit_primitives(points_mm: np.ndarray, *, tolerance_mm: float, corner_deg: float = 30.0,
                   max_run_share: float = 0.02, run_tol: float = 4.0) -> list[FittedPrimitive]:
    """Split a closed ring (N, 2) mm (open, in order) into lines, arcs or one circle.

    A short run of stray edge points (a shadow's or a wall's edge taken for the part's over a few
    pixels) would become a primitive of its own standing out of the outline. After a first fit, every
    primitive of at most ``max_run_share`` of the points, between neighbours fitted to as many points
    each (lines) or twice as many (arcs, whose circles are less certain far out), whose points lie, by
    the median, more than ``run_tol`` tolerances outside both neighbours' shapes (extended: lines as
    lines, arcs as their circles), where those neighbours continue each other or turn convexly (at a
    concave turn a fillet lies outside both), is a stray run: its points are dropped and the ring
    fitted again (CCW outer rings only). The indices of the result still refer to ``points_mm``.

    Raises
    ------
    InvalidValueError
        Fewer than 8 points.
    """
    p = np.asarray(points_mm, dtype=np.float64).reshape(-1, 2)
    prims = _fit_ring(p, tolerance_mm=tolerance_mm, corner_deg=corner_deg)
    stray = _stray_runs(p, prims, float(tolerance_mm), max_run_share, run_tol, corner_deg)
    if not stray.any() or (~stray).sum() < 8:
        return prims
    kept = np.flatnonzero(~stray)
    return [FittedPrimitive(fp.shape, fp.rms_mm, fp.max_mm, fp.points, int(kept[fp.first]), int(kept[fp.last]))
            for fp in _fit_ring(p[kept], tolerance_mm=tolerance_mm, corner_deg=corner_deg)]


def _outside(shape: Primitive, q: np.ndarray) -> np.ndarray:
    """Signed distance (M,) mm of points ``q`` (M, 2) outside a CCW outer boundary's primitive (extended)."""
    if isinstance(shape, Line2D):
        d = (shape.end_mm - shape.start_mm) / max(shape.length_mm, 1e-12)
        return np.asarray((q - shape.start_mm) @ np.array([d[1], -d[0]]))
    r = np.linalg.norm(q - shape.center_mm, axis=1) - shape.radius_mm
    return np.asarray(r if not isinstance(shape, Arc2D) or shape.sweep_rad > 0 else -r)


def _direction(shape: Primitive, at_end: bool) -> np.ndarray | None:
    """Unit tangent (2,) of a line or an arc at its start or end (None for a circle)."""
    if isinstance(shape, Line2D):
        return np.asarray((shape.end_mm - shape.start_mm) / max(shape.length_mm, 1e-12))
    if isinstance(shape, Arc2D):
        a = shape.start_angle_rad + (shape.sweep_rad if at_end else 0.0)
        return np.array([-math.sin(a), math.cos(a)]) * math.copysign(1.0, shape.sweep_rad)
    return None


def _stray_runs(p: np.ndarray, prims: list[FittedPrimitive], tol: float, max_share: float, run_tol: float,
                corner_deg: float) -> np.ndarray:
    """Points (N,) bool of the primitives that stand out of a CCW ring as stray runs (:func:`fit_primitives`)."""
    n = len(p)
    stray = np.zeros(n, bool)
    k = len(prims)
    if k < 3 or _signed_area_ring(p) <= 0:
        return stray
    for i, fp in enumerate(prims):
        if fp.points > max_share * n or any(nb.points < (1 if nb.kind == "line" else 2) * fp.points
                                            for nb in (prims[i - 1], prims[(i + 1) % k])):
            continue
        before, after = prims[i - 1].shape, prims[(i + 1) % k].shape
        d0, d1 = _direction(before, True), _direction(after, False)
        if d0 is None or d1 is None:
            continue
        turn = math.degrees(math.atan2(d0[0] * d1[1] - d0[1] * d1[0], float(d0 @ d1)))
        if turn < -corner_deg:
            continue  # a concave turn: a fillet lies outside both neighbours
        idx = np.arange(fp.first, fp.last + (n if fp.last < fp.first else 0) + 1) % n
        out = np.minimum(_outside(before, p[idx]), _outside(after, p[idx]))
        if float(np.median(out)) > run_tol * tol:
            stray[idx] = True
    return stray


def _signed_area_ring(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _fit_ring(p: np.ndarray, *, tolerance_mm: float, corner_deg: float) -> list[FittedPrimitive]:
    """:func:`fit_primitives` without the stray runs' removal."""
    n = len(p)
    if n < 8:
        raise InvalidValueError(f"fit_primitives: a ring needs at least 8 points, got {n}")
    tol = float(tolerance_mm)
    whole = fit_circle(p)
    if whole.goes_round(p) and _p99_abs(whole.residuals_mm) <= tol:
        return [FittedPrimitive(Circle2D(whole.center_mm, whole.radius_mm), whole.rms_mm,
                                float(np.abs(whole.residuals_mm).max()), n, 0, n - 1)]
    # breakpoints on the ring, starting at the point farthest from point 0 and its own farthest
    start = int(np.argmax(np.linalg.norm(p - p[0], axis=1)))
    ring = np.roll(p, -start, axis=0)
    other = int(np.argmax(np.linalg.norm(ring - ring[0], axis=1)))
    closed = np.vstack([ring, ring[:1]])
    idx: list[int] = [0, other]
    _douglas_peucker(closed, 0, other, tol, idx)
    _douglas_peucker(closed, other, n, tol, idx)
    idx = sorted(set(idx))
    corners = _corners(ring, idx, corner_deg)
    if corners:
        shift = idx[corners[0]]
        ring = np.roll(ring, -shift, axis=0)
        start = (start + shift) % n
        idx = sorted({(i - shift) % n for i in idx})
        corners = _corners(ring, idx, corner_deg)
    closed = np.vstack([ring, ring[:1]])
    bounds = [idx[k] for k in corners] if corners else [0]
    bounds = sorted(set(bounds)) + [n]
    spans: list[tuple[int, int, str]] = []
    for a, b in itertools.pairwise(bounds):
        verts = [a] + [i for i in idx if a < i < b] + [b]
        spans += _best_chain(closed, verts, tol, at_corners=bool(corners))
    if not corners and len(spans) > 2:
        # no corner fixed the seam: join the first and last spans when one primitive fits both
        a_last, _, kind_last = spans[-1]
        _, b_first, kind_first = spans[0]
        joined = np.vstack([closed[a_last:n], closed[0:b_first + 1]])
        fit = _fit_span(joined, tol)
        if fit is not None and fit[0] == kind_last == kind_first:
            shift = a_last
            ring = np.roll(ring, -shift, axis=0)
            closed = np.vstack([ring, ring[:1]])
            start = (start + shift) % n
            spans = [(0, b_first + n - shift, kind_first)] + [(a + n - shift, b + n - shift, k)
                                                              for a, b, k in spans[1:-1]]
    # spans of a few points are corners rounded by blur and edge location: dropped, their neighbours meet
    keep = [sp for sp in spans if sp[1] - sp[0] >= _MIN_SPAN_POINTS]
    spans = keep if len(keep) >= 2 else spans
    prims = [_make(closed, a, b, kind) for a, b, kind in spans]
    prims = _join(prims, closed, tolerance_mm)
    # report indices into the caller's order
    return [FittedPrimitive(fp.shape, fp.rms_mm, fp.max_mm, fp.points, (fp.first + start) % n, (fp.last + start) % n)
            for fp in prims]


def _best_chain(closed: np.ndarray, verts: list[int], tol: float, *, at_corners: bool = False
                ) -> list[tuple[int, int, str]]:
    """Fewest primitives over ``closed[verts[0]..verts[-1]]`` (see :func:`fit_primitives`). With
    ``at_corners`` the chain runs between two corners, whose blur and edge location round its end points:
    a span that starts or ends there is judged without its ``_TRIM_POINTS`` end points, as
    :func:`_make` fits it (a 12 mm edge of 37 points between two corners was taken for an arc of 147 mm,
    whose ends followed the rounding)."""
    m = len(verts)
    inf = (math.inf, math.inf)
    best: list[tuple[float, float]] = [inf] * m
    back: list[tuple[int, str]] = [(-1, "")] * m
    best[0] = (0.0, 0.0)
    for j in range(1, m):
        for i in range(j - 1, -1, -1):
            if best[i] == inf:
                continue
            span = closed[verts[i]:verts[j] + 1]
            if at_corners:
                span = _without_ends(span, start=i == 0, end=j == m - 1)
            fit = _fit_span(span, tol)
            if fit is None:
                # a span four times the last segment (and three vertices back) that fits nothing: the longer
                # spans further back hold it, and their 99th-percentile residual is rarely lower, so the
                # search stops (it was quadratic in the vertices; on both benchmark sets one photo changed,
                # by 0.008 %)
                if verts[j] - verts[i] > 4 * max(8, verts[j] - verts[j - 1]) and i < j - 3:
                    break
                continue
            kind, sse, _ = fit
            cand = (best[i][0] + 1.0, best[i][1] + sse)
            if cand < best[j]:
                best[j] = cand
                back[j] = (i, kind)
        if best[j] == inf:  # nothing fits: accept the short segment as a line anyway
            best[j] = (best[j - 1][0] + 1.0, best[j - 1][1])
            back[j] = (j - 1, "line")
    out = []
    j = m - 1
    while j > 0:
        i, kind = back[j]
        out.append((verts[i], verts[j], kind))
        j = i
    return out[::-1]


_MIN_SPAN_POINTS = 8
_TRIM_POINTS = 2


def _without_ends(points: np.ndarray, *, start: bool = True, end: bool = True) -> np.ndarray:
    """A run's points without the ``_TRIM_POINTS`` at its start and/or end, when it holds more than
    ``4 _TRIM_POINTS + 4`` (end points sit on corners rounded by blur and edge location, or on joins)."""
    if len(points) <= 4 * _TRIM_POINTS + 4:
        return points
    return points[(_TRIM_POINTS if start else 0):len(points) - (_TRIM_POINTS if end else 0)]


def _make(closed: np.ndarray, a: int, b: int, kind: str) -> FittedPrimitive:
    pts = _without_ends(closed[a:b + 1])
    if kind == "line":
        m, d, res = fit_line(pts)
        t0, t1 = float((pts[0] - m) @ d), float((pts[-1] - m) @ d)
        shape: Primitive = Line2D(m + t0 * d, m + t1 * d)
    else:
        fit = fit_circle(pts)
        res = fit.residuals_mm
        # the sweep follows the points' own progression around the centre: a nearly straight run (a radius
        # of metres) has all its angles within a fraction of a degree, and a test of which way round a
        # middle point lies flips with its noise (an arc sampled the long way round, a full circle)
        rel = pts - fit.center_mm
        ang = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
        sweep = float(ang[-1] - ang[0])
        shape = Arc2D(fit.center_mm, fit.radius_mm, float(ang[0]), sweep) if sweep != 0.0 else Line2D(pts[0], pts[-1])
    return FittedPrimitive(shape, float(np.sqrt(np.mean(res**2))), float(np.abs(res).max()), len(pts), a, b)


def _sweep(a0: float, a1: float, amid: float) -> float:
    """Signed sweep from a0 to a1 passing through amid."""
    ccw = (a1 - a0) % (2 * math.pi)
    mid_ccw = (amid - a0) % (2 * math.pi)
    if ccw == 0:
        ccw = 2 * math.pi
    return ccw if mid_ccw <= ccw else ccw - 2 * math.pi


def _start(shape: Primitive) -> np.ndarray:
    return shape.start_mm if isinstance(shape, (Line2D, Arc2D)) else shape.center_mm


def _project(shape: Primitive, q: np.ndarray) -> np.ndarray:
    if isinstance(shape, Line2D):
        d = shape.end_mm - shape.start_mm
        d = d / np.linalg.norm(d)
        return shape.start_mm + ((q - shape.start_mm) @ d) * d
    v = q - shape.center_mm
    return shape.center_mm + shape.radius_mm * v / max(np.linalg.norm(v), 1e-12)


def _circumcentre(a: np.ndarray, m: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """Centre of the circle through three points (None when they are nearly collinear)."""
    A = 2.0 * np.array([m - a, b - a])
    if abs(np.linalg.det(A)) < 1e-12 * max(1.0, float(np.abs(A).max()) ** 2):
        return None
    rhs = np.array([m @ m - a @ a, b @ b - a @ a])
    return np.linalg.solve(A, rhs)


def _join(prims: list[FittedPrimitive], closed: np.ndarray, tol: float) -> list[FittedPrimitive]:
    """Make consecutive primitives share their junction point.

    Two lines meet at their intersection (a sharp corner) unless they turn by less than 30 degrees and it
    lies further from the outline's point there than ``4 tol`` (mm) plus a quarter of the shorter line
    (nearly parallel, short, noisy lines would send the corner far out and inflate the outline); then,
    as for every other pair, at the mean of that point's projections.
    """
    k = len(prims)
    if k == 0:
        return prims
    junctions = []
    for i in range(k):
        p, q = prims[i - 1].shape, prims[i].shape
        x = closed[prims[i].first]
        point = None
        if isinstance(p, Line2D) and isinstance(q, Line2D):
            d1 = (p.end_mm - p.start_mm) / p.length_mm
            d2 = (q.end_mm - q.start_mm) / q.length_mm
            A = np.column_stack([d1, -d2])
            if abs(np.linalg.det(A)) > math.sin(math.radians(5.0)):
                s1, _ = np.linalg.solve(A, q.start_mm - p.start_mm)
                point = p.start_mm + s1 * d1
                shallow = abs(float(d1 @ d2)) > math.cos(math.radians(30.0))
                if shallow and np.linalg.norm(point - x) > 4.0 * tol + 0.25 * min(p.length_mm, q.length_mm):
                    point = None
        if point is None:
            point = 0.5 * (_project(p, x) + _project(q, x))
        junctions.append(point)
    out = []
    for i, fp in enumerate(prims):
        a, b = junctions[i], junctions[(i + 1) % k]
        s = fp.shape
        if isinstance(s, Line2D):
            shape: Primitive = Line2D(a, b) if np.linalg.norm(b - a) > 0 else s
        elif isinstance(s, Arc2D):
            # the arc through both junctions and its own mid-point: its ends are the junctions exactly
            amid = s.start_angle_rad + 0.5 * s.sweep_rad
            m = s.center_mm + s.radius_mm * np.array([math.cos(amid), math.sin(amid)])
            centre = _circumcentre(a, m, b)
            if centre is None:
                shape = Line2D(a, b) if np.linalg.norm(b - a) > 0 else s
            else:
                r = float(np.linalg.norm(a - centre))
                a0 = math.atan2(a[1] - centre[1], a[0] - centre[0])
                a1 = math.atan2(b[1] - centre[1], b[0] - centre[0])
                sweep = _sweep(a0, a1, math.atan2(m[1] - centre[1], m[0] - centre[0]))
                if abs(s.sweep_rad) < 0.5 * math.pi and abs(sweep - s.sweep_rad) > 0.5 * abs(s.sweep_rad) + 0.2:
                    # the junctions moved a shallow arc's ends so far that it would turn into another curve
                    # (a near-circle through close ends): the chord between them is the honest remainder
                    shape = Line2D(a, b) if np.linalg.norm(b - a) > 0 else s
                else:
                    shape = Arc2D(centre, r, a0, sweep) if abs(sweep) > 0 else s
        else:
            shape = s
        out.append(FittedPrimitive(shape, fp.rms_mm, fp.max_mm, fp.points, fp.first, fp.last))
    return out


def sample_primitives(prims: list[FittedPrimitive] | list[Primitive], *, max_chord_mm: float = 0.001,
                      max_points: int = 720) -> np.ndarray:
    """The loop the primitives describe as an open ring (M, 2) mm (arcs within ``max_chord_mm`` sagitta)."""
    out = []
    for fp in prims:
        s = fp.shape if isinstance(fp, FittedPrimitive) else fp
        if isinstance(s, Line2D):
            out.append(s.start_mm[None, :])
        elif isinstance(s, Arc2D):
            out.append(_arc_points(s.center_mm, s.radius_mm, s.start_angle_rad, s.sweep_rad, max_chord_mm,
                                   max_points)[:-1])
        else:
            out.append(_arc_points(s.center_mm, s.radius_mm, 0.0, 2 * math.pi, max_chord_mm, max_points)[:-1])
    return np.vstack(out)


def _arc_points(c: np.ndarray, r: float, a0: float, sweep: float, chord: float, max_points: int) -> np.ndarray:
    step = 2.0 * math.acos(max(-1.0, 1.0 - chord / r)) if chord < r else math.pi / 2
    k = int(min(max_points, max(2, math.ceil(abs(sweep) / max(step, 1e-6)))))
    t = a0 + sweep * np.arange(k + 1) / k
    return np.column_stack([c[0] + r * np.cos(t), c[1] + r * np.sin(t)])
