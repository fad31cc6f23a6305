"""Dimensions of a measured profile, each with a standard uncertainty.

The minimum-area rectangle, area and perimeter are taken on the *fitted* profile (primitives
sampled finely), not on the raw edge points, whose noise would inflate the perimeter and push the
rectangle outwards. The rectangle is turned onto the direction of the longest straight edge near one
of its sides (fitted to that edge's own points), and each of its sides that runs along a straight
edge is placed on the median of that edge's points (within 6 px of it), so that a run of stray edge
points (a narrow shadow's edge taken for the part's over a few millimetres) neither tilts nor widens
it. Uncertainties combine the fit (RMS residual over the square root of the number of points that
determine the value) and the scale (``uncertainty_mm_per_px / mm_per_px`` times the value), in
quadrature; they are standard (k = 1) uncertainties.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from asbuilt.errors import InvalidValueError
from asbuilt.geometry.profile import Arc2D, Circle2D, Line2D
from asbuilt.profile.fit import (
    CircleFit,
    FittedPrimitive,
    fit_circle,
    fit_circle_consensus,
    fit_circle_trimmed,
    fit_line,
    fit_primitives,
    sample_primitives,
)
from asbuilt.profile.outline import EDGE_BIAS_PX

__all__ = ["HoleEdge", "MeasuredHole", "MeasuredObject", "measure_profile", "noise_mm"]

# a hole is round when a circle holds at least half its edge points (a slot's end holds under half; 0.6 left
# a hole seen at 22 degrees under a camera light, half its edge on its wall's and shadow's boundaries,
# without a diameter and matched to no hole: benchmark photo 5050/7) ...
ROUND_MIN_SHARE = 0.5
ROUND_THRESHOLD_PX = 0.4  # ... within this distance (image pixels; the located edge's noise is ~0.1 px) ...
ROUND_MAX_WANDER_PX = 0.6  # ... and its edge, stray points included, lies this close to one circle (RMS, px)


def noise_mm(points: np.ndarray, window: int = 9) -> float:
    """Robust edge noise: median absolute deviation of points from lines fitted over short windows."""
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    if n < window + 2:
        return 0.0
    half = window // 2
    idx = (np.arange(n)[:, None] + np.arange(-half, half + 1)[None, :]) % n
    w = p[idx]
    m = w.mean(axis=1, keepdims=True)
    q = w - m
    cov = np.einsum("nki,nkj->nij", q, q)
    _, vecs = np.linalg.eigh(cov)
    normal = vecs[:, :, 0]
    res = np.einsum("nki,ni->nk", q, normal)[:, half]
    return float(1.4826 * np.median(np.abs(res)) * math.sqrt(window / (window - 2.0)))


@dataclass(frozen=True, slots=True)
class HoleEdge:
    """A hole's located edge: ``points_mm (M, 2)``; ``on_top (M,) bool`` (seen directly against the
    background, the top rim: :func:`asbuilt.profile.rectify.ring_to_mm`) or None; ``other_mm (M, 2)``:
    each point's other possible reading (NaN where none), or None; ``trusted (M,) bool``: the points a
    round hole is fitted on (:func:`asbuilt.profile.rectify.hole_to_mm`), or None for all."""

    points_mm: np.ndarray
    on_top: np.ndarray | None = None
    other_mm: np.ndarray | None = None
    trusted: np.ndarray | None = None


@dataclass(frozen=True, slots=True)
class MeasuredHole:
    """A hole: its ring (mm), a circle fit (None when it is not round) and its primitives."""

    outline_mm: np.ndarray
    circle: CircleFit | None
    circle_sigma_mm: tuple[float, float]
    primitives: list[FittedPrimitive]


@dataclass(frozen=True, slots=True)
class MeasuredObject:
    """One part's profile and dimensions (mat frame, mm)."""

    outline_mm: np.ndarray
    primitives: list[FittedPrimitive]
    holes: list[MeasuredHole]
    area_mm2: float
    perimeter_mm: float
    bbox: dict[str, Any]
    edges: list[dict[str, Any]]
    hole_distances: list[dict[str, Any]]
    uncertainty: dict[str, Any]
    noise_mm: float
    tolerance_mm: float

    def loops(self) -> tuple[list[Line2D | Arc2D | Circle2D], list[list[Line2D | Arc2D | Circle2D]]]:
        return [p.shape for p in self.primitives], [[p.shape for p in h.primitives] for h in self.holes]


MIN_SIDE_POINTS = 3  # a rectangle's side reaches no farther out than its this-many-th outermost edge point
SURE_MIN = 30  # ... counted over the points not flagged unsure when there are at least this many (see _min_rect)
SNAP_DEG = 1.0  # the rectangle turns onto a long straight edge this close to one of its sides ...
SNAP_SHARE = 0.3  # ... at least this share of the side long


#: growth of a side's systematic offset with the outline's departure from its primitives (per px of
#: departure, squared): a shadow band or a wall read at the wrong height along part of a side shows as
#: departure where it starts and ends, and offsets the whole stretch; fitted with ``EDGE_BIAS_PX``
DEPARTURE_GAIN = 0.2


def _departure_mm(outline: np.ndarray, fitted_ring: np.ndarray) -> float:
    """RMS distance (mm) of the outline points (N, 2) from the ring of their fitted primitives (M, 2)."""
    import shapely

    ring = shapely.LinearRing(fitted_ring)
    return float(np.sqrt(np.mean(shapely.distance(ring, shapely.points(outline)) ** 2)))


def _side_offset_mm(pixel_mm: float, departure_mm: float) -> float:
    """Standard uncertainty (mm) of a whole side's systematic offset: a located edge's own
    (:data:`~asbuilt.profile.outline.EDGE_BIAS_PX`) growing with the outline's departure from its
    primitives (:data:`DEPARTURE_GAIN`); 0 when the pixel size is unknown (``pixel_mm`` 0)."""
    if pixel_mm <= 0.0:
        return 0.0
    return pixel_mm * (EDGE_BIAS_PX + DEPARTURE_GAIN * (departure_mm / pixel_mm) ** 2)


def _signed_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _ccw(ring: np.ndarray, ccw: bool) -> np.ndarray:
    return ring if (_signed_area(ring) > 0) == ccw else ring[::-1].copy()


def _min_rect(points: np.ndarray, edge_points: np.ndarray | None = None, band_mm: float = 0.0,
              min_support: float = 0.2, edges: list[tuple[np.ndarray, float]] | None = None,
              unsure: np.ndarray | None = None) -> dict[str, Any]:
    """The minimum-area rectangle of ``points`` (N, 2) mm, each side moved onto the straight edge along it.

    The rectangle of the fitted profile is set by its outermost points, and a run of stray edge points
    (a shadow's or a wall's edge taken for the part's over a few millimetres, up to ~4 px out) moves a
    side by that much. Where the ``edge_points`` (the located outline, (M, 2) mm) within ``band_mm`` of
    a side run along at least ``min_support`` of it, that side is a straight edge, and it is placed at
    their median distance (taken again over the points within a third of the band of it); elsewhere (an
    arc's apex, a corner, a feature standing out by more than the band) the outermost point sets it. No
    side lies more than ``band_mm / 12`` (half a pixel at the band of 6 px that is used) beyond the
    ``MIN_SIDE_POINTS``-th outermost edge point: one or two points located alone a few pixels out are
    strays, and a corner, a tab or an apex holds more (a single point 4 px out set a side of benchmark
    seed 7070's photo 5, width +1.03 %, when its edge points placed by colour were located otherwise;
    photo 4 came out +0.235 %, +0.077 % now). A fifth of the side is enough: the end of an L bracket's
    arm spans a fifth to a third of the rectangle's side, and left to its outermost point it was set by
    one located a pixel out (+0.38 % on a benchmark photo). Where the outermost points are strays spread
    up to three bands out over a straight edge that holds 40 % of the side's points, the side starts from
    that edge (:func:`_edge_under_strays`).

    ``unsure`` (M,) bool flags the edge points located by colour alone in a photo whose colour is at half
    resolution (a JPEG's 4:2:0): their place is only as good as its 16 px colour blocks, and a run of them
    can follow the mask out into a shadow as dark as the part. The outermost-point limit above is then
    taken over the other points, so such a run sets no side (held-out photo 6464/11: 40 points 20 px out in
    the shadow set the width, +1.89 %; -0.12 % now; 5050/27: height +1.02 -> +0.03 %). With fewer than
    ``SURE_MIN`` other points, all count.

    ``edges`` are the straight edges' own directions and lengths (:func:`_edge_directions`): the
    rectangle turns onto the longest of them within ``SNAP_DEG`` of one of its sides and at least
    ``SNAP_SHARE`` of it long. The minimum-area rectangle's angle follows the outermost points and
    wanders by tenths of a degree (0.25° tilts a 120 mm side by 0.5 mm); a long edge's direction fitted
    to its hundreds of points is known to hundredths.
    """
    from shapely import MultiPoint

    rect = np.asarray(MultiPoint(points).minimum_rotated_rectangle.exterior.coords)[:4]
    if edges:
        rect = _snapped(rect, np.asarray(points, dtype=np.float64), edges)
    if edge_points is not None and band_mm > 0.0:
        rect = _sides_on_edges(rect, np.asarray(edge_points, dtype=np.float64), band_mm, min_support, unsure)
    e1, e2 = rect[1] - rect[0], rect[2] - rect[1]
    l1, l2 = float(np.linalg.norm(e1)), float(np.linalg.norm(e2))
    width_vec = e1 if l1 >= l2 else e2
    angle = math.degrees(math.atan2(width_vec[1], width_vec[0]))
    if angle <= -90.0:
        angle += 180.0
    elif angle > 90.0:
        angle -= 180.0
    return {"width_mm": max(l1, l2), "height_mm": min(l1, l2), "center_mm": rect.mean(axis=0).tolist(),
            "angle_deg": angle, "corners_mm": rect.tolist()}


def _edge_directions(outline: np.ndarray, prims: list[FittedPrimitive]) -> list[tuple[np.ndarray, float]]:
    """``(unit direction (2,), length mm)`` of each fitted line, the direction fitted to the line's own points
    (its middle 90 %): the lines' ends are moved onto their neighbours' junctions, which turns a long
    line by whatever error its short neighbours have."""
    n = len(outline)
    out = []
    for fp in prims:
        if not isinstance(fp.shape, Line2D):
            continue
        idx = np.arange(fp.first, fp.last + 1) if fp.last >= fp.first else \
            np.concatenate([np.arange(fp.first, n), np.arange(0, fp.last + 1)])
        trim = len(idx) // 20
        pts = outline[idx[trim:len(idx) - trim]]
        if len(pts) < 8:
            continue
        _, d, _ = fit_line(pts)
        out.append((d, fp.shape.length_mm))
    return out


def _snapped(rect: np.ndarray, points: np.ndarray, edges: list[tuple[np.ndarray, float]]) -> np.ndarray:
    """``rect`` (4, 2) turned onto the longest edge direction near one of its sides (see :func:`_min_rect`)."""
    sides = [rect[1] - rect[0], rect[2] - rect[1]]
    best: tuple[np.ndarray, float] | None = None
    for d, length in edges:
        for side in sides:
            cos = abs(float(d @ side)) / max(float(np.linalg.norm(side)), 1e-12)
            if (cos >= math.cos(math.radians(SNAP_DEG)) and length >= SNAP_SHARE * float(np.linalg.norm(side))
                    and (best is None or length > best[1])):
                best = (d, length)
    if best is None:
        return rect
    u = best[0] / float(np.linalg.norm(best[0]))
    v = np.array([-u[1], u[0]])
    q = points @ np.column_stack([u, v])
    lo, hi = q.min(axis=0), q.max(axis=0)
    corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    return np.asarray(corners @ np.vstack([u, v]))


def _edge_under_strays(depth: np.ndarray, outer: float, band_mm: float, side_points: float) -> float | None:
    """The depth (mm) of a straight edge lying under stray points, or None.

    ``depth`` (M,) are the edge points' distances outwards along a side's normal, ``outer`` the side's
    place (at the outermost point), ``side_points`` the side's length in edge-point spacings. A straight
    edge is the level within ``3 band_mm`` of ``outer`` holding the most points within ``band_mm / 12``
    (half a pixel), at least 40 % of the side's points. It lies under strays when it is at least
    ``band_mm / 3`` inside ``outer`` and the points beyond it (by more than ``band_mm / 6``) are fewer
    than a quarter of its own and hold no straight run: no level of ``band_mm / 24`` (a quarter pixel)
    either side holds 15 points. A shadow as dark as a grey part beside it (a side light) leaves runs of
    edge points 1-12 px out into the shadow, spread in depth (benchmark photo 8080/1: height +2.1 %,
    its side placed 5.6 px out); a tab standing out with a straight end of 15 px or more, an arm's
    end or an arc's apex is no such stray and keeps the side.
    """
    ordered = np.sort(depth[depth >= outer - 3.0 * band_mm])
    if ordered.size < 15:
        return None

    def counts(half: float, values: np.ndarray) -> np.ndarray:
        return np.searchsorted(values, values + half, side="right") - np.searchsorted(values, values - half)

    held = counts(band_mm / 12.0, ordered)
    best = int(np.argmax(held))
    level = float(ordered[best])
    if held[best] < 0.4 * side_points or level > outer - band_mm / 3.0:
        return None
    beyond = ordered[ordered > level + band_mm / 6.0]
    if beyond.size >= 0.25 * held[best] or (beyond.size and counts(band_mm / 24.0, beyond).max() >= 15):
        return None
    return level


def _sides_on_edges(rect: np.ndarray, edge_points: np.ndarray, band_mm: float, min_support: float,
                    unsure: np.ndarray | None = None) -> np.ndarray:
    """Corners (4, 2) of ``rect`` after moving each side along its outward normal (see :func:`_min_rect`)."""
    centre = rect.mean(axis=0)
    u = (rect[1] - rect[0]) / max(float(np.linalg.norm(rect[1] - rect[0])), 1e-12)
    v = np.array([-u[1], u[0]])
    q = (edge_points - centre) @ np.column_stack([u, v])  # (M, 2) in the rectangle's axes
    r = (rect - centre) @ np.column_stack([u, v])
    bounds = [float(r[:, 0].min()), float(r[:, 0].max()), float(r[:, 1].min()), float(r[:, 1].max())]
    spacing = max(float(np.median(np.linalg.norm(np.diff(edge_points, axis=0), axis=1))), 1e-12)
    counted = None if unsure is None or int((~unsure).sum()) < SURE_MIN else ~unsure
    for k, (axis, sign) in enumerate(((0, -1.0), (0, 1.0), (1, -1.0), (1, 1.0))):
        depth = sign * q[:, axis]  # distance outwards along this side's normal
        along = q[:, 1 - axis]
        # the fitted profile's junctions may reach beyond every located edge point (short noisy lines
        # meeting far out); the part does not: no side lies beyond them by more than half a pixel, and
        # one or two points standing out alone are strays, not the part's edge; nor are points placed by
        # colour alone in a half-resolution colour photo (``unsure``), however many
        sure = depth if counted is None else depth[counted]
        third = float(np.partition(sure, -MIN_SIDE_POINTS)[-MIN_SIDE_POINTS]) if len(sure) >= MIN_SIDE_POINTS \
            else float(sure.max())
        outer = min(sign * bounds[k], third + band_mm / 12.0)
        side_len = bounds[3 - 2 * axis] - bounds[2 - 2 * axis]
        edge_level = _edge_under_strays(depth, outer, band_mm, side_len / spacing)
        if edge_level is not None:
            outer = edge_level + band_mm / 12.0
        bounds[k] = sign * outer
        near = depth >= outer - band_mm
        if near.sum() < 10:
            continue
        level = float(np.median(depth[near]))
        tight = near & (np.abs(depth - level) <= band_mm / 3.0)
        if tight.sum() < 10 or np.ptp(along[tight]) < min_support * side_len:
            continue
        bounds[k] = sign * min(outer, float(np.median(depth[tight])))  # only ever inwards: onto the edge
    x0, x1, y0, y1 = bounds
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    return centre + corners @ np.vstack([u, v])


def measure_profile(outline_mm: np.ndarray, holes: list[HoleEdge], *,
                    tolerance_mm: float | None = None, scale_rel_uncertainty: float = 0.0,
                    pixel_mm: float = 0.0, unsure: np.ndarray | None = None) -> MeasuredObject:
    """Fit primitives and compute the dimensions of one part.

    Parameters
    ----------
    outline_mm : (N, 2) float64
        Outer edge points in order.
    holes : list of HoleEdge
        Each hole's edge points. A hole is round when one circle fits it within the tolerance, or when a
        consensus of its points (:func:`~asbuilt.profile.fit.fit_circle_consensus`, within
        ``ROUND_THRESHOLD_PX``, each point at whichever of its readings fits) holds ``ROUND_MIN_SHARE``
        of them and its edge wanders from one circle by at most ``ROUND_MAX_WANDER_PX`` RMS. Beyond that
        the consensus may hold a shadow's ring 1-3 px inside the rim (4 of 9 such holes on the
        benchmark's photos were 0.17-0.51 mm off), and a flat (a D-shaped hole) is that far off the
        circle unless it is only a few pixels deep. A shadow's or
        a wall's edge taken for the rim over a quarter of it leaves a least-squares circle off by tenths
        of a millimetre; the consensus ignores it. The diameter is the consensus circle's, fitted to
        its top-rim points alone (``on_top``) when they cover at least 120°: the bottom rim is seen
        beside the hole's wall, a dark band about as narrow as the blur that moves its edge ~0.25 px
        into the hole.
    tolerance_mm : float, optional
        Chord tolerance of the primitives; default ``max(0.05 mm, 6 x edge noise, pixel_mm / 2)``.
    scale_rel_uncertainty : float
        Relative standard uncertainty of the scale.
    pixel_mm : float
        Size (mm) of one image pixel at the outline (0: unknown). The edge noise is measured over a few
        points, but the located edge also wanders slowly, by up to ~0.3 px over tens of pixels (the part's
        texture, a shadow narrower than the blur beside the edge); a chord tolerance under half a pixel
        would read that wander as shape and split a straight edge into short lines and shallow arcs.
    unsure : (N,) bool, optional
        Outline points located by colour alone in a photo whose colour is at half resolution: they set no
        side of the rectangle by themselves (see :func:`_min_rect`).

    Raises
    ------
    InvalidValueError
        The primitives fitted enclose nothing (two lines along a sliver a few tolerances wide), or ``unsure``
        does not hold one flag per outline point.
    """
    given = np.asarray(outline_mm, dtype=np.float64)
    outline = _ccw(given, True)
    if unsure is not None:
        unsure = np.asarray(unsure, dtype=bool).reshape(-1)
        if len(unsure) != len(given):
            raise InvalidValueError(f"measure_profile: unsure has {len(unsure)} flags for {len(given)} outline points")
        if outline is not given:  # _ccw returns the ring itself unless it reversed it
            unsure = unsure[::-1]
    sigma = noise_mm(outline)
    floor = max(0.05, 0.5 * float(pixel_mm))
    tol = float(tolerance_mm) if tolerance_mm is not None else max(floor, 6.0 * sigma)
    prims = fit_primitives(outline, tolerance_mm=tol)
    fitted_ring = sample_primitives(prims)
    if len(fitted_ring) < 3:  # two lines back and forth: a sliver (a speck, a shadow's strip), not a part
        raise InvalidValueError(
            f"the outline ({len(outline)} points, {np.ptp(outline[:, 0]):.3g} x {np.ptp(outline[:, 1]):.3g} mm) "
            f"fits {len(prims)} primitives that enclose nothing")
    rel = float(scale_rel_uncertainty)
    edge_bias = EDGE_BIAS_PX * float(pixel_mm)
    measured_holes: list[MeasuredHole] = []
    hole_rings = []
    for edge in holes:
        every = np.asarray(edge.points_mm, dtype=np.float64)
        trusted = np.ones(len(every), bool) if edge.trusted is None else np.asarray(edge.trusted, dtype=bool)
        pts = every[trusted]
        flip = _signed_area(pts) > 0  # a hole's ring runs clockwise
        order = slice(None, None, -1 if flip else 1)
        ring = pts[order].copy()
        preferred = None if edge.on_top is None else np.asarray(edge.on_top, dtype=bool)[trusted][order]
        other = None if edge.other_mm is None else np.asarray(edge.other_mm, dtype=np.float64)[trusted][order]
        hole_noise = noise_mm(ring)
        hole_tol = tolerance_mm if tolerance_mm is not None else max(0.05, 6.0 * hole_noise)
        try:
            hprims = fit_primitives(ring, tolerance_mm=hole_tol)
        except Exception:
            continue
        circle = None
        csig = (math.nan, math.nan)
        single = len(hprims) == 1 and isinstance(hprims[0].shape, Circle2D)
        consensus = None
        if len(ring) >= 12:
            # without a pixel size, the consensus threshold is half the chord tolerance
            pixel = float(pixel_mm) if pixel_mm > 0.0 else hole_tol / (2.0 * ROUND_THRESHOLD_PX)
            threshold = ROUND_THRESHOLD_PX * pixel
            consensus = fit_circle_consensus(ring, threshold, alternatives=other)
            if not single:
                # a round hole whose edge has stray points (taken on a shadow's or a wall's boundary)
                trial, inl = fit_circle_trimmed(ring)
                if trial.goes_round(ring) and ((inl.mean() >= 0.8 and trial.rms_mm <= hole_tol / 3.0) or (
                        trial.rms_mm <= ROUND_MAX_WANDER_PX * pixel and consensus[1].mean() >= ROUND_MIN_SHARE)):
                    single = True
                    hprims = [FittedPrimitive(Circle2D(trial.center_mm, trial.radius_mm), trial.rms_mm,
                                              float(np.abs(trial.residuals_mm).max()), len(ring), 0, len(ring) - 1)]
        if single:
            if consensus is None:
                use = ring
                circle, _ = fit_circle_trimmed(use)
            else:
                # the consensus's points, or of them the top rim's alone where it spans 120 degrees
                circle, held, chosen = consensus
                use = chosen[held]
                if preferred is not None and (preferred & held).sum() >= 12:
                    top = chosen[preferred & held]
                    if _angular_cover(np.arctan2(*(top - circle.center_mm).T[::-1])) >= math.radians(120.0):
                        use = top
                        circle = fit_circle(use)
            # the roundness (ISO 12181, least-squares reference) of the rim points the circle was fitted to: the
            # rest of the ring is a wall's or a shadow's edge beside the rim (over the whole ring, the perfect
            # 8 mm holes of `asbuilt synth photo --seed 3` read 0.43-0.84 mm out of round)
            own = np.linalg.norm(use - circle.center_mm, axis=1) - circle.radius_mm
            circle = CircleFit(circle.center_mm, circle.radius_mm, own, float(np.sqrt(np.mean(own**2))))
            scatter = fit_circle(ring).rms_mm  # the whole ring's, for the uncertainty
            n = len(use)
            d = 2.0 * circle.radius_mm
            # the centre: the fit's random part (an edge offset common to the whole rim does not move it);
            # the diameter: that, both ends' edge offset and the scale
            csig = (scatter * math.sqrt(2.0 / n),
                    math.hypot(2.0 * scatter * math.sqrt(2.0 / n), 2.0 * edge_bias, d * rel))
            hprims = [FittedPrimitive(Circle2D(circle.center_mm, circle.radius_mm), hprims[0].rms_mm,
                                      hprims[0].max_mm, hprims[0].points, hprims[0].first, hprims[0].last)]
        elif not trusted.all():
            # not round: the points left out of a circle fit are part of its shape (a slot's near side)
            ring = every[::-1].copy() if _signed_area(every) > 0 else every
            try:
                hprims = fit_primitives(ring, tolerance_mm=hole_tol)
            except Exception:
                continue
        hole_ring = sample_primitives(hprims)
        if len(hole_ring) < 3:  # two lines back and forth along a sliver of table seen through: no hole to describe
            continue
        measured_holes.append(MeasuredHole(ring, circle, csig, hprims))
        hole_rings.append(hole_ring)
    from shapely import Polygon

    poly = Polygon(fitted_ring, hole_rings)
    if not poly.is_valid:
        poly = poly.buffer(0)
    area = float(poly.area)
    perimeter = float(sum(_length(p.shape) for p in prims))
    bbox = _min_rect(fitted_ring, outline, band_mm=6.0 * float(pixel_mm), edges=_edge_directions(outline, prims),
                     unsure=unsure)
    n_edge = max(1, len(outline) // 4)
    sig_edge = sigma / math.sqrt(n_edge)
    departure = _departure_mm(outline, fitted_ring)
    # standard uncertainty of a whole side's position: its points' noise averaged, and its systematic offset
    side = math.hypot(sig_edge, _side_offset_mm(float(pixel_mm), departure))
    bbox["width_sigma_mm"] = math.hypot(math.sqrt(2.0) * side, bbox["width_mm"] * rel)
    bbox["height_sigma_mm"] = math.hypot(math.sqrt(2.0) * side, bbox["height_mm"] * rel)
    edges = []
    lines = [(k, p) for k, p in enumerate(prims) if isinstance(p.shape, Line2D)]
    for k, p in lines:
        line = p.shape
        assert isinstance(line, Line2D)
        nxt = prims[(k + 1) % len(prims)].shape
        entry: dict[str, Any] = {"index": k, "length_mm": line.length_mm,
                                 "length_sigma_mm": math.hypot(p.rms_mm * math.sqrt(2.0 / max(p.points, 1)),
                                                               math.sqrt(2.0) * side, line.length_mm * rel),
                                 "direction_deg": math.degrees(math.atan2(*(line.end_mm - line.start_mm)[::-1]))}
        if isinstance(nxt, Line2D):
            d1 = (line.end_mm - line.start_mm) / max(line.length_mm, 1e-12)
            d2 = (nxt.end_mm - nxt.start_mm) / max(nxt.length_mm, 1e-12)
            turn = math.atan2(d1[0] * d2[1] - d1[1] * d2[0], float(d1 @ d2))
            entry["angle_to_next_deg"] = 180.0 - math.degrees(turn)  # interior angle (CCW outline)
        edges.append(entry)
    centres = [(i, h.circle.center_mm) for i, h in enumerate(measured_holes) if h.circle is not None]
    distances = []
    for a in range(len(centres)):
        for b in range(a + 1, len(centres)):
            (i, ca), (j, cb) = centres[a], centres[b]
            dist = float(np.linalg.norm(cb - ca))
            sa, sb = measured_holes[i].circle_sigma_mm[0], measured_holes[j].circle_sigma_mm[0]
            distances.append({"holes": [i, j], "distance_mm": dist,
                              "sigma_mm": math.hypot(math.hypot(sa, sb), dist * rel)})
    uncertainty = {"k": 1, "edge_noise_mm": sigma, "side_position_mm": side, "outline_departure_mm": departure,
                   "scale_relative": rel,
                   "width_mm": bbox["width_sigma_mm"], "height_mm": bbox["height_sigma_mm"],
                   "area_mm2": math.hypot(perimeter * side, 2.0 * area * rel),
                   "perimeter_mm": math.hypot(sig_edge * math.sqrt(len(prims)), 2.0 * math.pi * side, perimeter * rel)}
    return MeasuredObject(outline, prims, measured_holes, area, perimeter, bbox, edges, distances, uncertainty,
                          sigma, tol)


def _angular_cover(angles: np.ndarray) -> float:
    """Angle spanned by a set of directions (2 pi minus the largest gap)."""
    a = np.sort(np.mod(angles, 2 * math.pi))
    if len(a) < 2:
        return 0.0
    gaps = np.diff(np.concatenate([a, a[:1] + 2 * math.pi]))
    return float(2 * math.pi - gaps.max())


def _length(s: Line2D | Arc2D | Circle2D) -> float:
    if isinstance(s, Circle2D):
        return 2.0 * math.pi * float(s.radius_mm)
    return s.length_mm


def primitive_json(p: FittedPrimitive) -> dict[str, Any]:
    """The ``primitives`` entries of ``measurement.json``."""
    s = p.shape
    base: dict[str, Any] = {"type": p.kind, "rms_mm": p.rms_mm, "max_mm": p.max_mm, "points": p.points}
    if isinstance(s, Line2D):
        base |= {"start_mm": s.start_mm.tolist(), "end_mm": s.end_mm.tolist(), "length_mm": s.length_mm}
    elif isinstance(s, Arc2D):
        base |= {"center_mm": s.center_mm.tolist(), "radius_mm": float(s.radius_mm),
                 "start_angle_deg": math.degrees(s.start_angle_rad), "sweep_deg": math.degrees(s.sweep_rad),
                 "start_mm": s.start_mm.tolist(), "end_mm": s.end_mm.tolist()}
    else:
        base |= {"center_mm": s.center_mm.tolist(), "radius_mm": float(s.radius_mm),
                 "diameter_mm": 2.0 * float(s.radius_mm)}
    return base
