"""Edge points from pixels to the table (mat) plane, each on the face it belongs to.

A prism of thickness ``t`` lying on the table is seen (central projection) as the union of its top
face (``z = t``) and its bottom face (``z = 0``) swept between them. At a silhouette point whose
outward normal (away from the material) points away from the camera's nadir ``N`` the edge seen
is the top face's; where it points towards ``N`` the bottom face's edge is seen (the near wall
hides the top edge, or, inside a hole, the far wall's foot is what bounds the opening). Where the
normal is perpendicular to the direction from ``N`` both give the same boundary to first order.
Each point is therefore intersected with the plane ``z = t`` or ``z = 0`` accordingly; for
``t = 0`` (a flat part, or thickness unknown) every point lies on the table. Where the wall in view is
narrow enough to merge with the blur, :func:`outline_to_mm` fits its crease instead
(:mod:`asbuilt.profile.edge_model`).
"""

from __future__ import annotations

import numpy as np

from asbuilt.calibrate.plane import PlaneMapping

__all__ = ["outline_to_mm", "parallax_px", "ring_to_mm"]

MAX_MERGED_WALL_PX = 4.0  # walls up to this wide merge with the blur into one step: their crease is fitted
MAX_SLIDE_PX = 6.0  # parallax along the edge (px) up to which a merged wall's crease is read on the top face
SHADOW_REACH_PX = 4.5  # how far inside the step found the part's own edge is looked for, past a shadow band
SHADOW_DARKER = 0.1  # a shadow band is darker than the lit table beyond it by at least this share


def ring_to_mm(points_px: np.ndarray, normals: np.ndarray, mapping: PlaneMapping, thickness_mm: float = 0.0
               ) -> tuple[np.ndarray, np.ndarray]:
    """Edge points (N, 2) px with outward normals -> ``(points (N, 2) mm, on_top (N,) bool)``."""
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    if len(pts) == 0:
        return np.zeros((0, 2)), np.zeros(0, bool)
    if thickness_mm <= 0.0:
        return mapping.to_plane(pts, 0.0), np.zeros(len(pts), bool)
    top = mapping.to_plane(pts, thickness_mm)
    ahead = mapping.to_plane(pts + 0.5 * np.asarray(normals, dtype=np.float64), thickness_mm)
    n_mm = ahead - top
    radial = top - mapping.camera_center_mm[:2]
    on_top = np.sum(n_mm * radial, axis=1) >= 0.0
    bottom = mapping.to_plane(pts, 0.0)
    return np.where(on_top[:, None], top, bottom), on_top


def parallax_px(points_px: np.ndarray, mapping: PlaneMapping, thickness_mm: float) -> np.ndarray:
    """(N, 2) image offset (px) from each top-edge point to its wall's foot, the same table point at ``z = 0``.

    Its component along a point's outward normal is the width of the wall in view there (negative: the
    wall is hidden); the rest runs along the edge. Offsets are in ideal (undistorted) pixels, which differ
    from the photo's by the lens's local scale (under 1 % over a few pixels).
    """
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    if thickness_mm <= 0.0 or len(pts) == 0:
        return np.zeros((len(pts), 2))
    return mapping.px_from_plane(mapping.to_plane(pts, thickness_mm), 0.0) - mapping.undistort(pts)


def outline_to_mm(linear: np.ndarray, points_px: np.ndarray, normals: np.ndarray, mapping: PlaneMapping,
                  thickness_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """A part's refined outline (N, 2) px with outward normals -> ``(points (N, 2) mm, on_top (N,) bool)``.

    :func:`ring_to_mm` reads each step found as the top edge where the wall is hidden and as the wall's
    foot where it is in view. A wall narrower than ``MAX_MERGED_WALL_PX`` merges with the blur into one
    step that may be the crease (a wall about as dark as a shadowed table hides its foot) or the foot;
    there the crease is fitted (:func:`~asbuilt.profile.edge_model.fit_crease`) and read on the top
    face's plane, if the crease fitted is the step found or lies one wall's width inside it. The same
    pixel read at the other height also moves along the edge, by the rest of the parallax; near a corner
    that would carry it past the corner, so points whose parallax along the edge exceeds
    ``MAX_SLIDE_PX`` keep the foot reading. Where the wall is hidden, a step found on a shadow's outer
    edge is moved in onto the part's (:func:`_inside_shadow`).
    """
    from asbuilt.profile.edge_model import fit_crease

    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 2)
    mm, on_top = ring_to_mm(pts, nrm, mapping, thickness_mm)
    offset = parallax_px(pts, mapping, thickness_mm)
    wall = np.sum(offset * nrm, axis=1)
    slide = np.abs(offset[:, 0] * nrm[:, 1] - offset[:, 1] * nrm[:, 0])
    fit = np.flatnonzero((wall > 0.25) & (wall <= MAX_MERGED_WALL_PX) & (slide <= MAX_SLIDE_PX))
    if fit.size:
        crease, ok, _ = fit_crease(linear, pts[fit], nrm[fit], wall[fit])
        e = np.sum((crease - pts[fit]) * nrm[fit], axis=1)
        agree = ok & (np.minimum(np.abs(e), np.abs(e + wall[fit])) <= 1.0)
        mm[fit[agree]] = mapping.to_plane(crease[agree], thickness_mm)
        on_top[fit[agree]] = True
    hidden = np.flatnonzero(wall <= 0.25)
    if hidden.size:
        mm[hidden] = mapping.to_plane(_inside_shadow(linear, pts[hidden], nrm[hidden]), thickness_mm)
    return mm, on_top


def _inside_shadow(linear: np.ndarray, points_px: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Edge points (N, 2) px where the wall is hidden, moved onto the part's edge past a shadow band.

    Where the wall is hidden the silhouette is the top edge itself and everything beyond it is table,
    lit or in the part's shadow; nothing of the part lies outside. So when the step found has another
    sharp step up to ``SHADOW_REACH_PX`` inside it, and the band between them is darker than the table
    beyond by more than ``SHADOW_DARKER`` (a shadow, which light beside the camera or a low side light
    casts 1-4 px wide), the inner step is the part's edge: it is located at the half level between its
    own neighbourhoods. A part about as dark as its shadow shows no inner step and keeps its point.
    """
    from asbuilt.profile.outline import _half_level, _profiles, _steps

    step = 0.25
    offsets = np.arange(-SHADOW_REACH_PX, 2.5 + 1e-9, step)
    lum = linear @ np.array([0.0722, 0.7152, 0.2126], dtype=np.float32) if linear.ndim == 3 else linear
    prof = _profiles(np.ascontiguousarray(lum, dtype=np.float32), points_px, normals, offsets)
    rows, idx, rise = _steps(prof, step, 0.01)
    out = np.array(points_px, dtype=np.float64)
    if rows.size == 0:
        return out
    centre = int(np.argmin(np.abs(offsets)))
    strongest = np.zeros(len(out))
    np.maximum.at(strongest, rows, np.abs(rise))
    cand = (np.abs(rise) >= 0.2 * strongest[rows]) & (idx < centre - round(0.75 / step))
    rows, idx = rows[cand], idx[cand]
    if rows.size == 0:
        return out
    first = np.concatenate([[True], rows[1:] != rows[:-1]])  # the innermost of each row (indices ascend)
    rows, idx = rows[first], idx[first]
    # the band from 0.75 px past the inner step to 0.5 px before the step found, against the table beyond 1.5 px
    csum = np.concatenate([np.zeros((len(out), 1)), np.cumsum(prof, axis=1)], axis=1)
    lo = np.minimum(idx + round(0.75 / step), centre - round(0.5 / step))
    hi = centre - round(0.5 / step) + 1
    band = (csum[rows, hi] - csum[rows, lo]) / (hi - lo)
    table = prof[rows, centre + round(1.5 / step):].mean(axis=1)
    pos = _half_level(prof, rows, idx, np.full(len(rows), round(1.0 / step)), stretch=round(0.5 / step))
    move = (band < (1.0 - SHADOW_DARKER) * table) & np.isfinite(pos)
    out[rows[move]] += (offsets[0] + pos[move] * step)[:, None] * np.asarray(normals, dtype=np.float64)[rows[move]]
    return out
