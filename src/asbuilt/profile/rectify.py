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

from collections.abc import Callable

import numpy as np

from asbuilt.calibrate.plane import PlaneMapping

__all__ = ["hole_to_mm", "outline_to_mm", "parallax_px", "readings_possible", "ring_to_mm"]

THIN_WALL_PX = 1.0  # a wall up to this wide in view is looked past a shadow band (by colour) as a hidden one is
MAX_MERGED_WALL_PX = 4.0  # walls up to this wide merge with the blur into one step: their crease is fitted
SHADOW_REACH_PX = 4.5  # how far inside the step found the part's own edge is looked for, past a shadow band
SHADOW_DARKER = 0.1  # a shadow band is darker than the lit table beyond it by at least this share
SHADOW_START_REACH_PX = 8.0  # how far inside a point placed by colour a shadow's start is looked for
SHADOW_START_DROP = 0.15  # ... a fall of brightness by at least this share of the level inside it
PARTNER_TOL_PX = 1.0  # how far outside the outline a point's partner at the other height may fall (noise)
CREASE_TOL_PX = 1.0  # beside a wall wider than MAX_MERGED_WALL_PX: how near one wall inside a foot its crease lies
CREASE_OVER_OWN = 3.0  # ... a point placed by colour is a foot where the crease's step is this much its own
DEEPER_STEP_SHARE = 0.8  # ... a step found is not a foot where one this share of it lies deeper than the crease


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


def hole_to_mm(points_px: np.ndarray, normals: np.ndarray, mapping: PlaneMapping, thickness_mm: float,
               by_colour: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A hole's refined ring (N, 2) px with normals into the hole -> ``(points (N, 2) mm, on_top (N,) bool,
    other (N, 2) mm, trusted (N,) bool)``, each read at its face's height (:func:`ring_to_mm`); ``other``
    is the point read on the top face where the wall is in view (NaN where it is hidden).

    Where the wall is in view, the step found is its foot unless the wall merges with the blur or is
    about as dark as the hole's floor, when it is the top edge (the crease): read at the foot's height,
    such points lay 1-3 px outside the rim over half of a hole (benchmark photo 2026/8). The circle fit
    (:func:`~asbuilt.profile.fit.fit_circle_consensus`) takes whichever reading fits.

    On the near side of a hole (as seen from the camera; its wall hidden, the top edge bounds the opening)
    the points that :func:`~asbuilt.profile.outline.refine_outline` placed by the chromaticity alone
    (``by_colour (N,) bool``) lay 1-9 px inside the opening on the benchmark's photos (median +1-5 px per
    hole, the other points within 0.1 px), and gave hole diameters up to 1.1 mm off. They are not
    ``trusted`` there while at least half of the ring, and 12 points, remain; on the far side (the wall in
    view, its foot bounds the opening) they lay within 0.2-0.7 px and are. A round hole is fitted on the
    trusted points alone; a hole that is not round keeps them all (:func:`~asbuilt.profile.dimensions.
    measure_profile`), since a slot without its near side is a different shape.
    """
    mm, on_top = ring_to_mm(points_px, normals, mapping, thickness_mm)
    other = np.full_like(mm, np.nan)
    if thickness_mm > 0.0 and len(mm):
        seen = ~on_top
        other[seen] = mapping.to_plane(np.asarray(points_px, dtype=np.float64).reshape(-1, 2)[seen], thickness_mm)
    trusted = ~(np.asarray(by_colour, bool) & on_top)
    if trusted.sum() < max(12, 0.5 * len(trusted)):
        trusted[:] = True
    return mm, on_top, other, trusted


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


def _near_or_inside(ring: np.ndarray, tol_px: float) -> Callable[[np.ndarray], np.ndarray]:
    """A test ``q (K, 2) px -> (K,) bool``: inside the closed ``ring`` (M, 2) px or within ``tol_px`` (>= 0.75) of it.

    Inside is read off the ring filled on the pixel grid (``cv2.fillPoly``, 1/16 px vertices); a point
    whose pixel centre is on the other side of the ring is within 0.71 px of it, so the distance to the
    ring (a KD-tree of its edges sampled every 0.25 px) settles it. Exact for ``tol_px >= 0.75``, and
    linear in the ring's and the queries' sizes, where a polygon test per point is quadratic.
    """
    import cv2
    from scipy.spatial import cKDTree

    lo = np.floor(ring.min(axis=0)) - 2.0
    size = np.ceil(ring.max(axis=0) - lo).astype(int) + 3
    filled = np.zeros((size[1], size[0]), np.uint8)
    cv2.fillPoly(filled, [np.rint((ring - lo) * 16.0).astype(np.int32).reshape(-1, 1, 2)], 1, cv2.LINE_8, 4)
    edge = np.vstack([ring[1:], ring[:1]]) - ring
    steps = np.maximum(1, np.ceil(np.linalg.norm(edge, axis=1) / 0.25)).astype(int)
    start = np.repeat(np.arange(len(ring)), steps)
    frac = (np.arange(steps.sum()) - np.repeat(np.cumsum(steps) - steps, steps)) / np.repeat(steps, steps)
    tree = cKDTree(ring[start] + frac[:, None] * edge[start])

    def test(q: np.ndarray) -> np.ndarray:
        cell = np.rint(q - lo).astype(int)
        on_grid = (cell[:, 0] >= 0) & (cell[:, 1] >= 0) & (cell[:, 0] < size[0]) & (cell[:, 1] < size[1])
        hit = np.zeros(len(q), bool)
        hit[on_grid] = filled[cell[on_grid, 1], cell[on_grid, 0]] > 0
        near = tree.query(q, distance_upper_bound=tol_px)[0] <= tol_px
        return hit | near

    return test


def readings_possible(outline_px: np.ndarray, points_px: np.ndarray, parallax: np.ndarray, *,
                      foot_px: np.ndarray | None = None, tol_px: float = PARTNER_TOL_PX
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Which heights the points ``points_px`` (N, 2) px of a part's outline in view (a closed ring,
    ``outline_px`` (M, 2) px) can be read at: ``(top (N,) bool, foot (N,) bool)``; ``foot_px`` (N, 2),
    where the point read at the foot is another (a crease fitted inside it), defaults to ``points_px``.

    All of the part lies inside its outline in view. A point on the top edge has its foot, the same
    table point at ``z = 0``, at ``x + p`` (``p`` (N, 2): :func:`parallax_px`), and a point on the foot
    has its top edge at ``x - p``; a reading is possible only where that partner lies inside the outline
    or at most ``tol_px`` outside it. Where the wall turns from hidden to in view, the outline runs along
    the image of the part's vertical corner edge, a segment ``|p|`` long whose points pass neither test:
    read at either height they land outside the part by up to ``|p|``.
    """
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    foot = pts if foot_px is None else np.asarray(foot_px, dtype=np.float64).reshape(-1, 2)
    off = np.asarray(parallax, dtype=np.float64).reshape(-1, 2)
    inside = _near_or_inside(np.asarray(outline_px, dtype=np.float64).reshape(-1, 2), tol_px)
    return inside(pts + off), inside(foot - off)


def outline_to_mm(linear: np.ndarray, points_px: np.ndarray, normals: np.ndarray, mapping: PlaneMapping,
                  thickness_mm: float, by_colour: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A part's refined outline (N, 2) px with outward normals -> ``(points (M, 2) mm, on_top (M,) bool,
    kept (N,) bool)``: the points read, each at its face's height, and which of the N they are.

    :func:`ring_to_mm` reads each step found as the top edge where the wall is hidden and as the wall's
    foot where it is in view. A wall narrower than ``MAX_MERGED_WALL_PX`` merges with the blur into one
    step that may be the crease (a wall about as dark as a shadowed table hides its foot) or the foot;
    there the crease is fitted (:func:`~asbuilt.profile.edge_model.fit_crease`) and read on the top
    face's plane, if the crease fitted is the step found or lies one wall's width inside it. A wider
    wall shows its crease and its foot as two steps, and either may be the one found: where it is the
    crease (:func:`~asbuilt.profile.outline.is_crease_of_wall`, and so are most of its 8 ring neighbours)
    it is read on the top face (held-out photos 6060/6, a 4.6 px wall, and 6060/19, a 4.2 px wall lit
    like the table: height -1.55 % and -1.09 % read at the foot; -0.01 % and -0.005 % now). Where it is
    the foot, the crease is the strongest step of brightness inside the point
    (:func:`~asbuilt.profile.outline.strongest_step_inside`), within ``CREASE_TOL_PX`` of one wall inside.
    A dark wall beside a shadow as dark (a light beside the camera) shows its foot only in colour: a point
    placed there by colour, with no step of its own and the crease's step one wall inside, is read on the
    crease; a point found by luminance with a step at least ``DEEPER_STEP_SHARE`` of its own more than one
    wall inside is the shadow's outer edge, and is left out (benchmark seed 6060, photo 29: a 5.4 px wall
    beside a 5 px shadow: its side was read from the few points on the shadow's edge, height +1.14 %;
    +0.002 % now). The wall's
    width is the parallax across the side's own direction (:func:`~asbuilt.profile.outline.ring_normals`):
    across the mask's normals, the parallax along the side made a 1.5 px wall 0.4-3.3 px wide, and the
    crease fitted to a wall of the wrong width was read up to a wall's width inside (points whose
    parallax along the side exceeded 6 px were therefore read at the foot; without that limit and with the
    side's direction, 56 instead of 64 of the 512 widths and heights of 8 benchmark seeds are off by more
    than 0.1 %). Where the wall is hidden, a step found on the outer edge of the part's shadow (a band 1-4 px wide
    cast by a light beside the camera or a low side light) is moved in onto the part's
    (:func:`~asbuilt.profile.outline.step_inside_dark_band`), and where that band is about as dark as the part, onto
    the place where the part's colour ends (:func:`~asbuilt.profile.outline.part_colour_ends_inside`). Where neither
    moves a point, a band darker than the part whose inner edge is no sharp step (wide and faint) is fitted
    (:func:`~asbuilt.profile.edge_model.edge_inside_dark_band`; benchmark photo 3030/10, a 3.4 px band 13 % darker
    than the part beside a JPEG's half-resolution colour: height +1.67 %; +0.005 % now). Where the band is
    narrower than the blur it only dips the profile, and the step's half level lies up to a pixel inside the
    part's edge; with the shadow's depth read where a band is wide, every hidden point is fitted again
    (:func:`~asbuilt.profile.edge_model.edge_beside_shadow_band`; benchmark photo 3030/16, a 1.1 px band beside a
    3.5 px one: width -0.22 %; -0.04 % now). A point placed by colour
    alone there is moved in onto a sharp fall of brightness inside it
    (:func:`~asbuilt.profile.outline.shadow_starts_inside`): the part's edge is not beyond the place where its own
    light ends. A wall up to ``THIN_WALL_PX`` in view may have such a band beyond it too; where the part's colour
    ends more than a pixel inside the step found, that is its foot, and no crease is fitted (benchmark photo
    4242/20: a 0.5 px wall beside a 5 px band, read one wall inside the band's outer edge, width +0.75 %; -0.06 %
    now).

    The reading heights of :func:`ring_to_mm` come from the outline's normals, which wobble by 10-20
    degrees along a side (they are the mask's); where the parallax is 20-30 px that flips the sign on walls
    up to ~8 px wide, and the outline passes along the image of each vertical corner edge, whose points lie
    at neither height.
    So each reading is checked against the outline itself (:func:`readings_possible`): a point whose
    partner at the other height falls outside the outline is read at the other height if that one is
    possible, and left out if neither is.

    ``by_colour`` (N,) flags the points that :func:`~asbuilt.profile.outline.refine_outline` placed where
    the chromaticity passes half-way, no luminance step being the part's. That is the edge of a part
    about as dark as its shadow, which lies beyond a hidden wall (a light beside the camera). Where the
    wall is in view such points are left out (but for the feet read on their crease, above): there the
    silhouette is the wall's foot, and on a dark wall a
    JPEG's colour (half resolution, 16 px blocks, faint colour rounded to grey) can end 2-4 px before the
    luminance step that is the foot (measured on a JPEG photo with a 21 px wall: the same scene without
    JPEG has no such points).
    """
    from asbuilt.profile.edge_model import edge_beside_shadow_band, edge_inside_dark_band, fit_crease
    from asbuilt.profile.outline import (
        is_crease_of_wall,
        luminance,
        part_colour_ends_inside,
        ring_normals,
        shadow_starts_inside,
        step_inside_dark_band,
        strongest_step_inside,
    )

    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 2)
    mm, on_top = ring_to_mm(pts, nrm, mapping, thickness_mm)
    offset = parallax_px(pts, mapping, thickness_mm)
    # the wall's width from the side's own direction: the parallax, mostly along the side, leaks into the
    # wobbling mask normals (a 1.5 px wall came out 0.4-3.3 px along one side of fresh photo 8080/19)
    wall = np.sum(offset * ring_normals(pts, nrm), axis=1)
    fit = np.flatnonzero((wall > 0.25) & (wall <= MAX_MERGED_WALL_PX))
    # a wall up to THIN_WALL_PX in view beyond which lies a shadow band as dark as the part: the step found
    # is the band's outer edge, and a crease fitted there is read one wall inside it; where the part's colour
    # ends more than a pixel inside the step, that is the wall's foot (read on the table)
    thin = fit[wall[fit] <= THIN_WALL_PX]
    thin_foot = pts[thin]
    if thin.size:
        thin_foot = part_colour_ends_inside(linear, pts[thin], nrm[thin], reach_px=SHADOW_REACH_PX,
                                            darker=SHADOW_DARKER)
        banded = np.sum((thin_foot - pts[thin]) * nrm[thin], axis=1) < -1.0
        thin, thin_foot = thin[banded], thin_foot[banded]
        mm[thin] = mapping.to_plane(thin_foot, 0.0)
        fit = np.setdiff1d(fit, thin)
    if fit.size:
        crease, ok, _ = fit_crease(linear, pts[fit], nrm[fit], wall[fit])
        e = np.sum((crease - pts[fit]) * nrm[fit], axis=1)
        agree = ok & (np.minimum(np.abs(e), np.abs(e + wall[fit])) <= 1.0)
        mm[fit[agree]] = mapping.to_plane(crease[agree], thickness_mm)
        on_top[fit[agree]] = True
    # a wall wider than the blur: the step found is its foot or, one wall's width inside it, its crease;
    # a crease is taken where most of the 9 points around it are creases too (a lone one is a corner's)
    resolved = np.flatnonzero(wall > MAX_MERGED_WALL_PX)
    crest = foot_by_colour = beyond_foot = resolved[:0]
    creases = pts[:0]
    if resolved.size:
        flagged = np.zeros(len(pts), bool)
        flagged[resolved] = is_crease_of_wall(linear, pts[resolved], nrm[resolved], wall[resolved])
        window = (np.arange(len(pts))[:, None] + np.arange(-4, 5)[None, :]) % len(pts)
        crest = np.flatnonzero(flagged & (flagged[window].mean(axis=1) >= 0.5))
        mm[crest] = mapping.to_plane(pts[crest], thickness_mm)
        on_top[crest] = True
        # the strongest step inside: the crease one wall inside a foot (the wall and the top face are lit
        # differently); a point placed by colour with no step of its own there is a dark wall's foot beside an
        # equally dark shadow, read on the crease; a step found with a strong one deeper is a shadow's edge
        step_at, change, own = strongest_step_inside(linear, pts[resolved], nrm[resolved], wall[resolved])
        placed = np.zeros(len(resolved), bool) if by_colour is None else np.asarray(by_colour, bool)[resolved]
        one_wall = np.abs(step_at + wall[resolved]) <= CREASE_TOL_PX
        footed = placed & one_wall & (change >= CREASE_OVER_OWN * own)
        foot_by_colour = resolved[footed]
        creases = pts[foot_by_colour] + step_at[footed, None] * nrm[foot_by_colour]
        mm[foot_by_colour] = mapping.to_plane(creases, thickness_mm)
        on_top[foot_by_colour] = True
        beyond_foot = resolved[~placed & ~flagged[resolved] & (step_at < -(wall[resolved] + CREASE_TOL_PX))
                               & (change >= DEEPER_STEP_SHARE * own)]
    # where the wall is hidden the silhouette is the top edge and all beyond it is table, lit or in the
    # part's shadow: a step found on the shadow's outer edge moves in onto the part's
    hidden = np.flatnonzero(wall <= 0.25)
    if hidden.size:
        lum = luminance(linear)  # once for the four luminance tests below (the colour test takes the channels)
        inside = step_inside_dark_band(lum, pts[hidden], nrm[hidden], reach_px=SHADOW_REACH_PX,
                                       darker=SHADOW_DARKER)
        inside = part_colour_ends_inside(linear, inside, nrm[hidden], reach_px=SHADOW_REACH_PX,
                                         darker=SHADOW_DARKER)
        # neither: a band darker than the part without a sharp step at its inner edge (wide and faint)
        unmoved = np.flatnonzero(np.sum((inside - pts[hidden]) * nrm[hidden], axis=1) > -0.25)
        inside[unmoved] = edge_inside_dark_band(lum, inside[unmoved], nrm[hidden][unmoved])[0]
        # a band narrower than the blur only dips the profile: fitted with the shadow's depth where it is wide
        inside = edge_beside_shadow_band(lum, inside, nrm[hidden])[0]
        if by_colour is not None:  # placed by colour: not beyond the place where the part's own light ends
            placed = np.flatnonzero(np.asarray(by_colour, bool)[hidden])
            if placed.size:
                inside[placed] = shadow_starts_inside(lum, inside[placed], nrm[hidden][placed],
                                                      reach_px=SHADOW_START_REACH_PX, min_drop=SHADOW_START_DROP)
        mm[hidden] = mapping.to_plane(inside, thickness_mm)
    if thickness_mm <= 0.0:
        return mm, on_top, np.ones(len(pts), bool)
    # the point read at the top and the outline in view, in the image: both moved past a shadow; a
    # crease fitted, and the foot beyond it
    seen, outline = pts.copy(), pts.copy()
    read_top = on_top.copy()
    if hidden.size:
        seen[hidden] = outline[hidden] = inside
        read_top[hidden] = True
    if fit.size:
        seen[fit[agree]] = crease[agree]
        outline[fit[agree]] = crease[agree] + wall[fit[agree], None] * nrm[fit[agree]]
    outline[crest] = pts[crest] + wall[crest, None] * nrm[crest]
    outline[thin] = thin_foot
    seen[thin] = thin_foot - wall[thin, None] * nrm[thin]
    seen[foot_by_colour] = creases
    outline[foot_by_colour] = creases + wall[foot_by_colour, None] * nrm[foot_by_colour]
    top_ok, foot_ok = readings_possible(outline, seen, offset, foot_px=outline)
    to_top = np.flatnonzero(~read_top & top_ok & ~foot_ok)
    to_foot = np.flatnonzero(read_top & foot_ok & ~top_ok)
    mm[to_top] = mapping.to_plane(seen[to_top], thickness_mm)
    mm[to_foot] = mapping.to_plane(outline[to_foot], 0.0)
    read_top[to_top], read_top[to_foot] = True, False
    kept = top_ok | foot_ok
    if by_colour is not None:
        dropped = np.asarray(by_colour, bool) & (wall > 0.25)
        dropped[foot_by_colour] = False
        kept &= ~dropped
    kept[beyond_foot] = False
    return mm[kept], read_top[kept], kept
