"""Reverse engineering from several photos: top + front (+ side) views of one part -> a solid.

Each view is measured like ``asbuilt measure`` does (reference, segmentation, sub-pixel outline), then
turned into the part's frame: x, y on the table, z up; the top view sees (x, y), the front view
(camera at -y) sees (x, z) and the side view (camera at +x) sees (y, z), as
:func:`asbuilt.synth.fixed_views` places them. A view is straightened by its outline's minimum-area
rectangle (within ±10°), centred on the axes it shares with the others and put on the table
(z from 0).

**Perspective.** A photo's reference (a sticker on a face, a mat) gives the scale of one plane only;
the rest of the silhouette lies nearer or farther from the camera (the top of an upright flange seen
from above reads larger by ``depth / camera distance``). The other views tell how deep the material
is: for each silhouette point, the face nearest the camera at that place is the least far extreme of
the other views' silhouettes along the viewing axis (the visual hull's surface), so the point is
mapped onto that plane instead of the reference's (:meth:`PlaneMapping.to_plane` with its height).
Views and depths are solved alternately a few times (``passes``); the largest correction per view
is reported. The correction needs each camera's distance: from ``--calibration`` (the focal length), or
without it from the focal length, one for every view, at which the corrected views agree best on the sizes
they share (:func:`_camera_distance_from_views`, searched on the outline points without fitting). It also
needs where each camera stands beside its sticker: a sticker's mapping puts it square in front of the
sticker's face. With cameras mounted square to each other (``cameras="rig"``, the source's three cameras on
three axes) a part turned by a degree in the top view is turned so to the front and side cameras too, and
their faces with it: those cameras are placed for the turn (:func:`_placed_camera`).

**The solid.** For a uniform cross-section (the source's case: the front and side silhouettes are
rectangles without holes) the top profile, holes included, is extruded by the thickness the other
views measure (their z extent). Otherwise the silhouettes are extruded along their viewing axes and
intersected (:func:`asbuilt.cad.solid.intersect_silhouettes`), which gives a varying section such as
an L bracket exactly when each feature shows in some view. ``mode`` forces one or the other.
:func:`write_reverse` writes the run folder: ``part.step``, ``part.stl``, ``reverse.json`` (schema
``asbuilt.reverse/1``), ``measurement.json`` (the views' profiles in the part frame, the
``asbuilt.measurement/1`` contract), ``profile_VIEW.svg``, ``overlay_VIEW.png`` and ``report.html``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from asbuilt.errors import InputError, ReconstructionError

__all__ = ["CAMERAS", "MODES", "VIEW_AXES", "ReverseModel", "ReverseResult", "ViewResult", "reverse_views",
           "write_reverse"]

SCHEMA = "asbuilt.reverse/1"
MODES = ("auto", "extrude", "intersect")
CAMERAS = ("rig", "handheld")
# view: (image right, image up, viewing axis, sign of the viewing axis towards the camera)
VIEW_AXES: dict[str, tuple[str, str, str, float]] = {
    "top": ("x", "y", "z", 1.0), "front": ("x", "z", "y", -1.0), "side": ("y", "z", "x", 1.0)}
_MAX_STRAIGHTEN_DEG = 10.0
_RECTANGLE_FILL = 0.985  # area / minimum-area rectangle of a silhouette taken as a rectangle
_CONSISTENT_REL = 0.01
_RECEDING_COS = 0.1  # |cos| between an edge point's normal and its radial direction below which it may recede
# notes of `measure_photo` that do not apply to a view: its height is taken from the other views
_NOT_FOR_VIEWS = ("no --thickness", "the sticker lies on the part")
# ... and the words of its notes on the camera height it assumed (a sticker; a mat or board seen straight)
_ASSUMED_FOV = ("no --calibration: lens distortion is not corrected and the camera height",
                "no --calibration and the view is too straight")
# the camera distance the views agree on is taken when they agree this much better than at the assumed one
_AGREED_SHARE = 0.5


class ReverseModel(BaseModel):
    """``reverse.json`` (schema ``asbuilt.reverse/1``): what each view measured, the method, the solid."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    schema_: Literal["asbuilt.reverse/1"] = Field("asbuilt.reverse/1", alias="schema")
    views: dict[str, dict[str, Any]] = Field(description="per view: file, axes, scale, extents, perspective")
    method: dict[str, Any] = Field(description="mode used (extrude | intersect), why, thickness")
    solid: dict[str, Any] = Field(description="volume, bounding box and size of the solid (part frame, mm)")
    consistency: list[dict[str, Any]] = Field(description="extents of each axis seen by two views")
    warnings: list[str]
    provenance: dict[str, Any]

    def to_json(self) -> str:
        return self.model_dump_json(by_alias=True, indent=2)


@dataclass(frozen=True, slots=True)
class ViewResult:
    """One view: its photo's measurement, the part chosen in it and its profile in the part frame.

    ``measured`` is a :class:`~asbuilt.profile.dimensions.MeasuredObject` in the view's (u, v) part
    axes (see :data:`VIEW_AXES`); ``rotation_deg`` and ``offset_mm`` take the photo's mat frame there:
    ``p_part = R(-rotation_deg) p_mat + offset_mm``.
    """

    name: str
    photo: Any
    index: int
    measured: Any
    rotation_deg: float
    offset_mm: np.ndarray
    max_correction_mm: float
    depth_range_mm: tuple[float, float]
    points_left_out: int = 0


@dataclass(frozen=True, slots=True)
class ReverseResult:
    """The views and the solid (a build123d shape) with its tessellation (:class:`asbuilt.geometry.Mesh`)."""

    views: dict[str, ViewResult]
    solid: Any
    mesh: Any
    mode: str
    thickness_mm: float | None
    warnings: list[str] = field(default_factory=list)


def _rot(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s], [s, c]])


def _straighten_deg(angle_deg: float) -> float:
    """The rotation (deg) that brings a rectangle at ``angle_deg`` to the nearest axis."""
    return float(angle_deg - 90.0 * round(angle_deg / 90.0))


def _rings_mm(photo: Any, index: int, heights: tuple[np.ndarray, list[np.ndarray]] | None
              ) -> tuple[np.ndarray, list[np.ndarray]]:
    """The part's edge points (mat frame, mm), each on the plane of its height above the reference (0 = none)."""
    outer_px, holes_px = photo.rings_px[index]
    mapping = photo.reference.mapping
    if heights is None:
        return mapping.to_plane(outer_px, 0.0), [mapping.to_plane(h, 0.0) for h in holes_px]

    def on_planes(px: np.ndarray, h: np.ndarray) -> np.ndarray:
        ok = np.isfinite(h)  # NaN: a point whose depth is unknown, left out
        return mapping.to_plane(px[ok], h[ok]) if ok.sum() >= 12 else mapping.to_plane(px, np.nan_to_num(h))

    return on_planes(outer_px, heights[0]), [on_planes(p, d) for p, d in zip(holes_px, heights[1], strict=True)]


def _to_part(points: np.ndarray, rotation_deg: float, offset: np.ndarray) -> np.ndarray:
    return np.asarray(points) @ _rot(-rotation_deg).T + offset


def _fit_view(name: str, photo: Any, index: int, heights: tuple[np.ndarray, list[np.ndarray]] | None,
              tolerance_mm: float | None) -> tuple[Any, float, np.ndarray]:
    """``(MeasuredObject in the part frame, rotation_deg, offset_mm)`` of one view."""
    from asbuilt.profile.dimensions import HoleEdge, measure_profile
    from asbuilt.profile.fit import sample_primitives

    mapping = photo.reference.mapping
    rel = mapping.uncertainty_mm_per_px / mapping.mm_per_px
    outer, holes = _rings_mm(photo, index, heights)
    if heights is not None:
        outer, holes = _untangled(outer), [_untangled(h) for h in holes]
    in_mat = measure_profile(outer, [HoleEdge(h) for h in holes], tolerance_mm=tolerance_mm, scale_rel_uncertainty=rel,
                             pixel_mm=mapping.mm_per_px)
    rotation = _straighten_deg(float(in_mat.bbox["angle_deg"]))
    if abs(rotation) > _MAX_STRAIGHTEN_DEG:
        rotation = 0.0
    ring = _to_part(sample_primitives(in_mat.primitives), rotation, np.zeros(2))
    lo, hi = ring.min(axis=0), ring.max(axis=0)
    offset = -0.5 * (lo + hi)
    if VIEW_AXES[name][1] == "z":  # front and side views stand on the table
        offset[1] = -lo[1]
    part_holes = [HoleEdge(_to_part(h, rotation, offset)) for h in holes]
    part = measure_profile(_to_part(outer, rotation, offset), part_holes, tolerance_mm=tolerance_mm,
                           scale_rel_uncertainty=rel, pixel_mm=mapping.mm_per_px)
    if heights is not None:
        fitted = _polygon_ring(part)
        untangled = _untangled(fitted)
        if untangled is not fitted:
            # the primitives fitted on either side of such a place can cross all the same: fitted again on the
            # outline of the crossed one's largest region (its corners; as dense as the pixels, as the fit expects)
            from asbuilt.profile.outline import resample_closed

            part = measure_profile(resample_closed(untangled, mapping.mm_per_px), part_holes, tolerance_mm=tolerance_mm,
                                   scale_rel_uncertainty=rel, pixel_mm=mapping.mm_per_px)
    return part, rotation, offset


def _untangled(ring: np.ndarray) -> np.ndarray:
    """A closed ring (N, 2) without the loops its own crossings make (the ring itself when it has none), in
    its own direction.

    Where the silhouette passes from an edge on one plane to an edge on another (the foot's side edge, then
    the flange's top edge above it), the two move towards the camera's nadir by different amounts and the
    corrected points can cross over a few tenths of a millimetre: OCCT builds no face on such an outline
    (3 of the 6 `synth views` seeds, uncalibrated, failed so). The largest region of the repaired polygon
    is kept.
    """
    import shapely

    polygon = shapely.Polygon(ring)
    if polygon.is_valid:
        return ring
    parts = [p for p in shapely.get_parts(shapely.make_valid(polygon)) if isinstance(p, shapely.Polygon)]
    if not parts:
        return ring
    out = np.asarray(max(parts, key=lambda p: p.area).exterior.coords)[:-1]
    return out if shapely.LinearRing(out).is_ccw == shapely.LinearRing(ring).is_ccw else out[::-1]


def _extreme_at(ring: np.ndarray, along: int, values: np.ndarray, take_max: bool) -> np.ndarray:
    """For a closed ring (N, 2): at each coordinate ``values`` (M,) of axis ``along``, the largest (or smallest)
    coordinate of the other axis where the ring crosses; NaN where it does not.

    Each segment is evaluated at the values it spans only (sorted once): O(N + crossings), where a
    segments-by-values table took 26 ms per call for a 400-point ring and 2047 values.
    """
    a0, b0 = ring[:, along], ring[:, 1 - along]
    a1, b1 = np.roll(a0, -1), np.roll(b0, -1)
    q = np.asarray(values, dtype=np.float64)
    order = np.argsort(q, kind="stable")
    sorted_q = q[order]
    lo, hi = np.minimum(a0, a1), np.maximum(a0, a1)
    first = np.searchsorted(sorted_q, lo, side="left")
    count = np.where(hi > lo, np.searchsorted(sorted_q, hi, side="right") - first, 0)
    segment = np.repeat(np.arange(len(a0)), count)
    # the sorted values' positions each segment spans: first, first + 1, ... (count of them)
    position = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count) + np.repeat(first, count)
    t = (sorted_q[position] - a0[segment]) / (a1[segment] - a0[segment])
    b = b0[segment] + t * (b1[segment] - b0[segment])
    best = np.full(len(q), -np.inf if take_max else np.inf)
    (np.maximum if take_max else np.minimum).at(best, position, b)
    best[~np.isfinite(best)] = np.nan
    out = np.empty_like(best)
    out[order] = best
    return out


def _fill_nan(values: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """NaN entries replaced by the value at the nearest valid position."""
    ok = np.isfinite(values)
    if ok.all() or not ok.any():
        return values
    order = np.argsort(positions[ok])
    known_p, known_v = positions[ok][order], values[ok][order]
    idx = np.clip(np.searchsorted(known_p, positions[~ok]), 1, len(known_p) - 1)
    left = np.abs(positions[~ok] - known_p[idx - 1]) <= np.abs(positions[~ok] - known_p[idx])
    out = values.copy()
    out[~ok] = np.where(left, known_v[idx - 1], known_v[idx])
    return out


def _windowed_extreme(ring: np.ndarray, along: int, query: np.ndarray, take_max: bool) -> np.ndarray:
    """:func:`_extreme_at` made robust near steps and ends: the extreme over a window of ±2 % of the ring's
    extent (at least ±0.5 mm) around each query, read inside the extent (a point just beyond it, from edge
    noise or perspective, takes the value at the end)."""
    from scipy.ndimage import maximum_filter1d, minimum_filter1d

    lo, hi = float(ring[:, along].min()), float(ring[:, along].max())
    span = hi - lo
    if not span > 0:
        return np.full(len(query), np.nan)
    grid = np.linspace(lo, hi, 2049)[1:-1]
    values = _fill_nan(_extreme_at(ring, along, grid, take_max), grid)
    half = max(1, round(max(0.5, 0.02 * span) / (grid[1] - grid[0])))
    filt = maximum_filter1d if take_max else minimum_filter1d
    values = filt(values, size=2 * half + 1, mode="nearest")
    return np.interp(np.clip(query, grid[0], grid[-1]), grid, values)


def _depth_bounds(name: str, points_part: np.ndarray, rings: Mapping[str, np.ndarray]
                  ) -> tuple[np.ndarray, np.ndarray] | None:
    """``(near, far)``: depth towards view ``name``'s camera (mm along its viewing axis, positive towards it)
    of the nearest and the farthest material at each of its part-frame points (N, 2), bounded by the other
    views' silhouettes (their visual hull); None when no other view sees the viewing axis."""
    u, v, axis, sign = VIEW_AXES[name]
    coords = {u: points_part[:, 0], v: points_part[:, 1]}
    near: np.ndarray | None = None
    far: np.ndarray | None = None
    for other, ring in rings.items():
        ou, ov, _, _ = VIEW_AXES[other]
        if other == name or axis not in (ou, ov):
            continue
        shared = ov if ou == axis else ou
        along = (ou, ov).index(shared)
        n = sign * _windowed_extreme(ring, along, coords[shared], take_max=sign > 0)
        f = sign * _windowed_extreme(ring, along, coords[shared], take_max=sign < 0)
        near = n if near is None else np.minimum(near, n)
        far = f if far is None else np.maximum(far, f)
    return None if near is None or far is None else (near, far)


def _outward_normals(ring: np.ndarray, is_hole: bool) -> np.ndarray:
    """Unit normals (N, 2) of a closed ring pointing out of the material (into a hole for a hole's ring)."""
    t = np.roll(ring, -3, axis=0) - np.roll(ring, 3, axis=0)  # over ~6 edge points (~6 px): steady
    right = np.column_stack([t[:, 1], -t[:, 0]])
    x, y = ring[:, 0], ring[:, 1]
    ccw = float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)) > 0
    n = right if ccw != is_hole else -right
    return np.asarray(n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12))


def _heights(view: str, photo: Any, index: int, rotation: float, offset: np.ndarray,
             rings: Mapping[str, np.ndarray]) -> tuple[tuple[np.ndarray, list[np.ndarray]] | None, tuple[float, float]]:
    """Each edge point's height above the view's reference plane (None when the other views do not tell).

    A silhouette point whose outward normal points away from the camera's nadir is the edge of the
    material nearest the camera, one whose normal points towards it (the top of a face seen from above
    eye level, a wall seen at a grazing angle) the edge of the farthest: each goes on that depth. An edge
    running along the viewing axis images onto a line through the nadir, so its points lie anywhere
    between the two: where that makes more than a pixel of difference they are left out (NaN), and the
    fitted primitives on either side meet where the edge is.
    """
    outer, holes = _rings_mm(photo, index, None)
    sticker = _to_part(np.zeros((1, 2)), rotation, offset)
    reference = _depth_bounds(view, sticker, rings)
    if reference is None:
        return None, (0.0, 0.0)
    mapping = photo.reference.mapping
    nadir = _to_part(mapping.camera_center_mm[None, :2], rotation, offset)[0]
    above = float(mapping.camera_center_mm[2] - mapping.reference_height_mm)
    out = []
    for k, ring in enumerate([outer, *holes]):
        p = _to_part(ring, rotation, offset)
        bounds = _depth_bounds(view, p, rings)
        if bounds is None:  # pragma: no cover - the same views answered for the sticker
            return None, (0.0, 0.0)
        radial = p - nadir
        distance = np.linalg.norm(radial, axis=1)
        cosine = np.sum(_outward_normals(p, k > 0) * radial, axis=1) / np.maximum(distance, 1e-9)
        h = np.where(cosine >= 0.0, bounds[0], bounds[1]) - reference[0][0]
        ambiguous = (np.abs(cosine) < _RECEDING_COS) & (distance * (bounds[0] - bounds[1]) / above > mapping.mm_per_px)
        out.append(np.where(ambiguous, np.nan, h))
    allh = np.concatenate(out)
    allh = allh[np.isfinite(allh)]
    return (out[0], out[1:]), (float(allh.min()), float(allh.max())) if allh.size else (0.0, 0.0)


def _polygon_ring(measured: Any) -> np.ndarray:
    from asbuilt.profile.fit import sample_primitives

    return sample_primitives(measured.primitives, max_chord_mm=0.01)


def _is_rectangle(measured: Any) -> bool:
    b = measured.bbox
    return not measured.holes and measured.area_mm2 >= _RECTANGLE_FILL * b["width_mm"] * b["height_mm"]


def _ring_extents(ring: np.ndarray, name: str) -> dict[str, tuple[float, float]]:
    u, v, _, _ = VIEW_AXES[name]
    lo, hi = ring.min(axis=0), ring.max(axis=0)
    return {u: (float(lo[0]), float(hi[0])), v: (float(lo[1]), float(hi[1]))}


def _extents(measured: Any, name: str) -> dict[str, tuple[float, float]]:
    return _ring_extents(_polygon_ring(measured), name)


def _disagreement(state: Mapping[str, tuple[Any, float, np.ndarray]], names: list[str]) -> float:
    """Largest relative difference between two views' sizes of the part along a shared axis."""
    return _rings_disagreement({n: _polygon_ring(state[n][0]) for n in names})


def _rings_disagreement(rings: Mapping[str, np.ndarray]) -> float:
    """:func:`_disagreement` of the views' part-frame rings (N, 2)."""
    extents = {n: _ring_extents(ring, n) for n, ring in rings.items()}
    worst = 0.0
    for axis in ("x", "y", "z"):
        seen = [e[axis][1] - e[axis][0] for e in extents.values() if axis in e]
        if len(seen) >= 2:
            worst = max(worst, (max(seen) - min(seen)) / max(seen))
    return worst


def _placed_camera(photo: Any, name: str, factor: float, yaw_deg: float, rotation_deg: float) -> Any:
    """``photo`` (a :class:`PhotoMeasurement`) with its camera ``factor`` times as high above its reference plane
    (the camera of a focal length ``factor`` times the one its mapping assumed) and, for a front or side view of
    a part turned by ``yaw_deg`` on the table (to the cameras), moved along its face to where it stands.

    A sticker's mapping puts the camera square in front of the sticker's face, above the principal point: a
    face turned by a degree looks no different. Its camera then stands ``height x sin(yaw)`` aside, along the
    face (11 mm at 650 mm and 1°), and the perspective correction would move every silhouette point on
    another depth than its reference's sideways by ``depth / height`` of that. A mat's or board's mapping
    (rectified) sees its plane turned and places its camera itself: it is not moved. ``rotation_deg`` is the
    view's straightening (its mat frame to part axes, :class:`ViewResult`).
    """
    mapping = photo.reference.mapping
    centre = np.array(mapping.camera_center_mm, dtype=np.float64)
    above = factor * (centre[2] - mapping.reference_height_mm)
    centre[2] = mapping.reference_height_mm + above
    if name != "top" and yaw_deg and not mapping.rectified:
        # the camera of either view is at -height x sin(yaw) along the view's first (image-right) part axis
        centre[:2] += _rot(rotation_deg) @ np.array([-above * math.sin(math.radians(yaw_deg)), 0.0])
    return replace(photo, reference=replace(photo.reference, mapping=replace(mapping, camera_center_mm=centre)))


def _outline_disagreement(photos: Mapping[str, Any], index: Mapping[str, int], rotations: Mapping[str, float],
                          passes: int) -> float:
    """:func:`_disagreement` after ``passes`` rounds of the perspective correction done on the views' outline
    points themselves (no primitives fitted: 0.1 s where the fitted rounds take ~1 s), for the search of the
    camera's distance."""
    def place(name: str, heights: tuple[np.ndarray, list[np.ndarray]] | None) -> tuple[np.ndarray, np.ndarray]:
        outer, _ = _rings_mm(photos[name], index[name], heights)
        ring = _to_part(outer, rotations[name], np.zeros(2))
        lo, hi = ring.min(axis=0), ring.max(axis=0)
        offset = -0.5 * (lo + hi)
        if VIEW_AXES[name][1] == "z":
            offset[1] = -lo[1]
        return ring + offset, offset

    state = {n: place(n, None) for n in photos}
    for _ in range(passes):
        # every 4th edge point (4 px apart) bounds the depths as well: each bound is the extreme over a window
        # of ±2 % of the ring's extent
        rings = {n: ring[::4] for n, (ring, _) in state.items()}
        state = {n: place(n, _heights(n, photos[n], index[n], rotations[n], state[n][1], rings)[0]) for n in photos}
    return _rings_disagreement({n: ring for n, (ring, _) in state.items()})


#: without --calibration the camera's height above each view's reference is searched over these multiples of
#: the one a 55° field of view gives (fields of view from about 90° down to 7°) ...
_DISTANCE_FACTORS = (0.5, 8.0)
#: ... on this many geometrically spaced factors, then refined to this relative step
_DISTANCE_GRID, _DISTANCE_STEP = 9, 0.003


def _camera_distance_from_views(photos: Mapping[str, Any], index: Mapping[str, int],
                                rotations: Mapping[str, float], passes: int, yaw_deg: float = 0.0
                                ) -> tuple[float, float, float]:
    """``(factor, disagreement at it, disagreement at factor 1)``: the multiple of the assumed camera heights
    (one focal length for every view, the same camera) at which the perspective-corrected views agree best.

    The views fix it: the top of a flange 45 mm above the top view's sticker reads ``45 / height`` too large,
    and the front view, which sees that length in its own sticker's plane, says by how much. Where no view
    sees a depth that matters (a flat plate, every edge in its reference's plane), any factor agrees alike
    and the caller keeps 1. The front and side cameras are placed for a part turned by ``yaw_deg``
    (:func:`_placed_camera`) at every factor.
    """
    from scipy.optimize import minimize_scalar

    def score(log_factor: float) -> float:
        factor = math.exp(log_factor)
        placed = {n: _placed_camera(p, n, factor, yaw_deg, rotations[n]) for n, p in photos.items()}
        return _outline_disagreement(placed, index, rotations, passes)

    grid = np.linspace(math.log(_DISTANCE_FACTORS[0]), math.log(_DISTANCE_FACTORS[1]), _DISTANCE_GRID)
    scores = [score(g) for g in grid]
    best = int(np.argmin(scores))
    lo, hi = grid[max(best - 1, 0)], grid[min(best + 1, len(grid) - 1)]
    refined = minimize_scalar(score, bounds=(lo, hi), method="bounded", options={"xatol": _DISTANCE_STEP})
    log_factor, value = (float(refined.x), float(refined.fun)) if refined.fun < scores[best] else \
        (float(grid[best]), float(scores[best]))
    return math.exp(log_factor), value, score(0.0)


def _hfov_deg(mapping: Any, width_px: int) -> float:
    """Horizontal field of view (deg) of a ``width_px`` wide photo whose camera is where ``mapping`` puts it."""
    above = float(mapping.camera_center_mm[2] - mapping.reference_height_mm)
    focal_px = above / float(mapping.mm_per_px)
    return math.degrees(2.0 * math.atan(0.5 * width_px / focal_px))


def reverse_views(photos: Mapping[str, str | Path], spec: Any, *, calibration: str | Path | None = None,
                  mode: str = "auto", tolerance_mm: float | None = None, passes: int = 3,
                  roi: tuple[int, int, int, int] | None = None, cameras: str = "rig",
                  progress: Callable[[int, int], None] | None = None) -> tuple[ReverseModel, ReverseResult]:
    """Measure the views of one part and build its solid (see the module notes).

    Parameters
    ----------
    photos : mapping of view name (``top``, ``front``, ``side``) to a photo
        ``top`` and at least one of ``front`` and ``side``.
    spec : ReferenceSpec
        The reference seen in every view (:func:`asbuilt.pipelines.measure.parse_reference`).
    mode : ``auto`` | ``extrude`` | ``intersect``
    passes : int
        Rounds of the perspective correction (0 = every silhouette in its reference's plane).
    cameras : ``rig`` | ``handheld``
        ``rig``: the cameras stand square to each other (three cameras on three axes, as in the source), so a
        part turned in the top view is turned by as much to the front and side cameras, which are placed for
        it (:func:`_placed_camera`). ``handheld``: the top view's turn is its camera's own.

    Raises
    ------
    InputError
        Unknown or missing views, an unknown mode; unreadable photos (from reading them).
    ReconstructionError
        The views do not combine into a solid.
    """
    from asbuilt.pipelines.measure import measure_photo, read_calibration

    unknown = sorted(set(photos) - set(VIEW_AXES))
    if unknown:
        raise InputError(f"unknown view(s) {', '.join(unknown)}", hint="name the photos top, front and side")
    if "top" not in photos or not ({"front", "side"} & set(photos)):
        raise InputError("reverse needs a top view and a front or side view (given: "
                         f"{', '.join(sorted(photos)) or 'none'})", hint="give --top and --front (and --side)")
    if mode not in MODES:
        raise InputError(f"--mode {mode!r}: use one of {', '.join(MODES)}")
    if passes < 0:
        raise InputError(f"passes must be >= 0, got {passes}")
    if cameras not in CAMERAS:
        raise InputError(f"--cameras {cameras!r}: use one of {', '.join(CAMERAS)}")
    start = time.perf_counter()
    intrinsics = read_calibration(calibration)
    names = [n for n in VIEW_AXES if n in photos]
    measured_photos: dict[str, Any] = {}
    warnings: list[str] = []
    for i, name in enumerate(names):
        pm = measure_photo(photos[name], spec, intrinsics=intrinsics, roi=roi, tolerance_mm=tolerance_mm)
        measured_photos[name] = pm
        warnings += [f"{name} view: {w}" for w in pm.warnings if not w.startswith(_NOT_FOR_VIEWS)]
        if len(pm.objects) > 1:
            warnings.append(f"{name} view: {len(pm.objects) - 1} other region(s) beside the part were ignored")
        if progress is not None:
            progress(i + 1, len(names) + 1)
    index = {n: int(np.argmax([o.area_mm2 for o in measured_photos[n].objects])) for n in names}
    state: dict[str, tuple[Any, float, np.ndarray]] = {
        n: _fit_view(n, measured_photos[n], index[n], None, tolerance_mm) for n in names}
    camera_distance: dict[str, Any] = {"source": "calibration" if intrinsics is not None else "assumed"}
    rotations = {n: state[n][1] for n in names}
    # cameras mounted square to each other (the source's rig): the top view's turn is the part's on the table, and
    # the front and side cameras see it turned by as much; a hand-held top camera's turn is its own
    yaw = rotations["top"] if cameras == "rig" and passes else 0.0
    if intrinsics is not None and yaw:
        measured_photos = {n: _placed_camera(p, n, 1.0, yaw, rotations[n]) for n, p in measured_photos.items()}
    if intrinsics is None and passes:
        # each view's mapping put its camera at the height a 55° field of view gives: search the one the views
        # agree on (the flat fit above maps every point onto its reference's plane and does not depend on it)
        factor, agreed, assumed = _camera_distance_from_views(measured_photos, index, rotations, passes, yaw)
        flat_outlines = _outline_disagreement(measured_photos, index, rotations, 0)
        camera_distance.update(factor=factor, disagreement=agreed, disagreement_assumed=assumed,
                               disagreement_flat=flat_outlines)
        if agreed < _AGREED_SHARE * min(assumed, flat_outlines):
            measured_photos = {n: _placed_camera(p, n, factor, yaw, rotations[n]) for n, p in measured_photos.items()}
            camera_distance["source"] = "views"
            top = measured_photos["top"]
            hfov = _hfov_deg(top.reference.mapping, int(top.image.shape[1]))
            camera_distance["hfov_deg"] = hfov
            warnings = [w for w in warnings if not any(a in w for a in _ASSUMED_FOV)]
            warnings.append(f"no --calibration: the camera's distance was taken from the views' agreement (as a "
                            f"{hfov:.1f}° field of view, {factor:.2f} times as far as first assumed); lens "
                            "distortion is not corrected")
        else:
            yaw = 0.0  # the cameras stay where the assumed field of view puts them
    part_turn = {"cameras": cameras, "top_view_deg": rotations["top"], "yaw_deg": yaw}
    depth_range = {n: (0.0, 0.0) for n in names}
    heights: dict[str, Any] = {n: None for n in names}
    flat = state
    for _ in range(passes):
        rings = {n: _polygon_ring(state[n][0]) for n in names}
        new = {}
        for n in names:
            _, rotation, offset = state[n]
            heights[n], depth_range[n] = _heights(n, measured_photos[n], index[n], rotation, offset, rings)
            new[n] = _fit_view(n, measured_photos[n], index[n], heights[n], tolerance_mm)
        state = new
    if passes and _disagreement(state, names) > max(_disagreement(flat, names), _CONSISTENT_REL):
        # the correction drove the views apart: the camera model behind it is wrong (without --calibration a
        # 55° field of view is assumed; a telephoto lens sees far less perspective)
        warnings.append("the perspective correction made the views disagree more than without it ("
                        f"{100 * _disagreement(state, names):.1f} % against {100 * _disagreement(flat, names):.1f} %"
                        "): it was not applied; give --calibration (the camera's intrinsics) to correct it")
        state = flat
        heights = {n: None for n in names}
        depth_range = {n: (0.0, 0.0) for n in names}
        yaw = part_turn["yaw_deg"] = 0.0  # where the cameras stand matters to the correction only
    views: dict[str, ViewResult] = {}
    for n in names:
        obj, rotation, offset = state[n]
        correction, dropped = 0.0, 0
        if heights[n] is not None:
            outer_px = measured_photos[n].rings_px[index[n]][0]
            h = heights[n][0]
            ok = np.isfinite(h)
            mapping = measured_photos[n].reference.mapping
            moved = mapping.to_plane(outer_px[ok], h[ok]) - mapping.to_plane(outer_px[ok], 0.0)
            correction, dropped = float(np.max(np.linalg.norm(moved, axis=1), initial=0.0)), int((~ok).sum())
        views[n] = ViewResult(n, measured_photos[n], index[n], obj, rotation, offset, correction, depth_range[n],
                              dropped)
        if abs(rotation) > 1.0 and n == "top" and yaw:
            warnings.append(f"the part is turned by {rotation:.1f}° to the cameras (seen in the top view): the front "
                            "and side cameras were placed for it, but their silhouettes of a turned part are a little "
                            "wider: align the part with the cameras (or pass --cameras handheld if the top photo "
                            "was turned, not the part)")
        elif abs(rotation) > 1.0:
            warnings.append(f"{n} view: the part is turned by {rotation:.1f}° in the photo; it was straightened, "
                            "but the other views see it turned: align the part with the cameras")
    extents = {n: _extents(views[n].measured, n) for n in names}
    consistency = []
    for axis in ("x", "y", "z"):
        seen = {n: extents[n][axis][1] - extents[n][axis][0] for n in names if axis in extents[n]}
        if len(seen) < 2:
            continue
        lengths = list(seen.values())
        diff = max(lengths) - min(lengths)
        rel = diff / max(lengths)
        consistency.append({"axis": axis, "length_mm": seen, "difference_mm": diff, "relative": rel})
        if rel > _CONSISTENT_REL:
            warnings.append(f"the views disagree on the part's {axis} size by {100 * rel:.1f} % ("
                            + ", ".join(f"{k} {v:.2f} mm" for k, v in seen.items())
                            + "): check that they show the same part, square to the cameras")
    side_views = [n for n in names if n != "top"]
    uniform = all(_is_rectangle(views[n].measured) for n in side_views)
    thickness = float(np.mean([extents[n]["z"][1] - extents[n]["z"][0] for n in side_views]))
    if mode == "auto":
        used = "extrude" if uniform else "intersect"
        reason = ("the front/side silhouettes are rectangles without holes: a uniform cross-section" if uniform else
                  "a front/side silhouette is not a plain rectangle: a varying cross-section")
    else:
        used, reason = mode, "requested with --mode"
    solid = _build_solid(views, used, thickness, extents)
    from asbuilt.cad.solid import solid_to_mesh

    mesh = solid_to_mesh(solid)
    if progress is not None:
        progress(len(names) + 1, len(names) + 1)
    result = ReverseResult(views, solid, mesh, used, thickness if used == "extrude" else None, warnings)
    model = _model(result, photos, spec, calibration, mode, reason, extents, consistency, tolerance_mm, passes,
                   {"camera_distance": camera_distance, "part_turn": part_turn}, time.perf_counter() - start)
    return model, result


def _build_solid(views: Mapping[str, ViewResult], mode: str, thickness: float,
                 extents: Mapping[str, Mapping[str, tuple[float, float]]]) -> Any:
    from asbuilt.cad.solid import extrude_loops, intersect_silhouettes

    if mode == "extrude":
        outline, holes = views["top"].measured.loops()
        return extrude_loops(outline, holes, thickness_mm=thickness)
    size = max(hi - lo for e in extents.values() for lo, hi in e.values())
    items = []
    for name, view in views.items():
        outline, holes = view.measured.loops()
        items.append((outline, holes, name))
    try:
        solid = intersect_silhouettes(items, depth_mm=4.0 * size + 10.0)
    except ReconstructionError:
        raise
    except Exception as exc:  # OCCT's booleans raise their own types
        raise ReconstructionError(f"the silhouettes could not be intersected ({exc})",
                                  hint="check that every view shows the whole part") from None
    # the part stands on the table: each front/side silhouette touches z = 0, but where a foot reads a few
    # hundredths of a millimetre out of level it does so at one end only, which the other views may cut away
    from build123d import Pos

    return Pos(0.0, 0.0, -float(solid.bounding_box(optimal=True).min.Z)) * solid


def _model(result: ReverseResult, photos: Mapping[str, str | Path], spec: Any, calibration: Any, mode: str,
           reason: str, extents: Mapping[str, Any], consistency: list[dict[str, Any]], tolerance_mm: float | None,
           passes: int, cameras: dict[str, Any], seconds: float) -> ReverseModel:
    from asbuilt.report.provenance import provenance

    views_json: dict[str, Any] = {}
    for k, (n, v) in enumerate(result.views.items()):
        u_axis, v_axis, depth_axis, _ = VIEW_AXES[n]
        views_json[n] = {
            "file": Path(photos[n]).name, "axes": [u_axis, v_axis], "viewing_axis": depth_axis,
            "size": [int(v.photo.image.shape[1]), int(v.photo.image.shape[0])], "quality": v.photo.quality,
            "scale": v.photo.reference.mapping.to_dict(), "object": k,
            "other_regions": len(v.photo.objects) - 1, "rotation_deg": v.rotation_deg,
            "offset_mm": v.offset_mm.tolist(),
            "extent_mm": {a: list(r) for a, r in extents[n].items()},
            "width_mm": v.measured.bbox["width_mm"], "height_mm": v.measured.bbox["height_mm"],
            "area_mm2": v.measured.area_mm2, "holes": len(v.measured.holes),
            "perspective": {"passes": passes, "depth_range_mm": list(v.depth_range_mm),
                            "max_correction_mm": v.max_correction_mm,
                            "edge_points_left_out": v.points_left_out}}
    mesh = result.mesh
    lo, hi = mesh.vertices_mm.min(axis=0), mesh.vertices_mm.max(axis=0)
    solid = {"volume_mm3": float(result.solid.volume), "bbox_min_mm": lo.tolist(), "bbox_max_mm": hi.tolist(),
             "size_mm": (hi - lo).tolist(), "triangles": len(mesh.faces), "frame": "part: x, y on the table, z up"}
    method = {"mode": result.mode, "requested": mode, "reason": reason, "thickness_mm": result.thickness_mm,
              "thickness_from": [n for n in result.views if n != "top"] if result.mode == "extrude" else None,
              "perspective_passes": passes, **cameras}
    options = {"reference": spec.kind, "reference_source": spec.source, "mode": mode, "tolerance_mm": tolerance_mm,
               "calibration": None if calibration is None else str(calibration), "passes": passes}
    inputs: dict[str, str | Path] = {f"image_{n}": Path(p) for n, p in photos.items()}
    if calibration is not None:
        inputs["calibration"] = Path(calibration)
    return ReverseModel.model_validate(dict(
        views=views_json, method=method, solid=solid, consistency=consistency,
        warnings=list(dict.fromkeys(result.warnings)),
        provenance=provenance(inputs=inputs, options=options, seconds=seconds)))


def write_reverse(outdir: Path, model: ReverseModel, result: ReverseResult) -> list[str]:
    """Write part.step, part.stl, reverse.json, measurement.json, profile_VIEW.svg, overlay_VIEW.png, report.html."""
    from asbuilt.cad.sketch import svg_text
    from asbuilt.io import atomic_write_text, write_image, write_mesh, write_step
    from asbuilt.pipelines.measure import MeasurementModel, _object_json
    from asbuilt.profile.overlay import draw_overlay

    write_step(outdir / "part.step", result.solid)
    write_mesh(outdir / "part.stl", result.mesh)
    atomic_write_text(outdir / "reverse.json", model.to_json())
    files = ["part.step", "part.stl", "reverse.json", "measurement.json"]
    objects, images = [], []
    for k, (n, v) in enumerate(result.views.items()):
        entry = _object_json(k, v.measured, model.views[n]["file"])
        entry["view"] = n
        entry["axes"] = model.views[n]["axes"]
        objects.append(entry)
        images.append({"file": model.views[n]["file"], "size": model.views[n]["size"],
                       "quality": model.views[n]["quality"], "scale": model.views[n]["scale"], "objects": 1})
    top = model.views["top"]["scale"]
    scale = {"method": top["method"], "mm_per_px": top["mm_per_px"], "rectified": top["rectified"],
             "uncertainty_mm_per_px": top["uncertainty_mm_per_px"], "reference": model.provenance["options"].get(
                 "reference_source"), "undistorted": top["undistorted"], "frame": "part (see reverse.json)"}
    measurement = MeasurementModel.model_validate(dict(
        scale=scale, objects=objects, images=images, thickness_mm=result.thickness_mm, warnings=model.warnings,
        provenance=model.provenance))
    atomic_write_text(outdir / "measurement.json", measurement.to_json())
    pictures = []
    for n, v in result.views.items():
        atomic_write_text(outdir / f"profile_{n}.svg", svg_text([v.measured.loops()]))
        write_image(outdir / f"overlay_{n}.png", draw_overlay(v.photo))
        pictures.append((n, f"profile_{n}.svg", f"overlay_{n}.png"))
        files += [f"profile_{n}.svg", f"overlay_{n}.png"]
    atomic_write_text(outdir / "report.html", _report_page(model, pictures, files))
    files.append("report.html")
    return files


def _report_page(model: ReverseModel, pictures: list[tuple[str, str, str]], files: list[str]) -> str:
    import datetime

    from asbuilt import __version__
    from asbuilt.report.html import render_page

    return render_page("reverse.html", m=model.model_dump(by_alias=True), pictures=pictures, files=files,
                       version=__version__, generated=datetime.datetime.now().isoformat(timespec="seconds"))
