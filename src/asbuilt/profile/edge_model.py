"""A part's top edge where its wall is in view, fitted as the blurred top face | wall | shadow | table profile.

A prism of thickness ``t`` on the table, seen from above, shows its wall beside the top edge wherever the
wall faces the camera: along the outward normal (inside -> outside) the top face up to the top edge
(the crease) at ``e``, the wall as a band of image width ``w``, then the table from the wall's foot at
``e + w``, where a light casts one, the part's shadow on the table as a band of unknown width ``s``
beyond the foot. The crease and the foot are the same table point seen at heights ``t`` and 0, so ``w``
follows from the camera centre and the thickness (:func:`asbuilt.profile.rectify.parallax_px`). With
walls of 1-3 px beside a ~1 px blur, the profile shows one smeared step or two, and the step chosen by
:func:`asbuilt.profile.outline.refine_outline` may be the crease (a wall about as dark as a shadowed
table hides its foot in luminance) or the foot; either read with the other's height puts the side off
by ``w``. Here each profile is fitted, per linear colour channel, by

    I(x) = A (1 - F(x - e)) + W (F(x - e) - F(x - e - w)) + S (F(x - e - w) - F(x - e - w - s))
           + B F(x - e - w - s)

with ``F`` the cumulative Gaussian of the photo's blur ``sigma``: the levels ``A, W, S, B`` by linear
least squares (three channels at once, so a foot that differs only in colour counts), ``e`` and ``s``
by a grid search (``s`` every pixel up to 8 px: a light low beside the part casts wider shadows than the
wall, and a shadow's outer edge left out of the model pulls the crease towards it) and ``e`` refined by
a parabola through the residuals, ``sigma`` as the value that fits the points best. Where the best
crease lies at the end of its range or the best shadow is the widest tried, the point is fitted again
with shadows up to 16 px (every half pixel beyond 8) over a longer profile, with its own blur: a side light at
35-55 degrees casts a shadow 10-60 px wide beside a 3-7 mm part, and a dark wall 1-1.5 px wide beside it
is then read at the foot, 1-1.7 px inside the crease (benchmark photos 5050/11 and 8080/11: heights
-0.50 % and -0.16 %; -0.005 % and +0.036 % now). The result is always the crease, to be mapped at the
top face's height.

Where the wall is hidden, a light beside the camera can cast a shadow band 1-4 px wide beyond the top
edge; where it is darker than the part, the step found may be its outer edge, and
:func:`edge_inside_dark_band` fits the part's edge inside it as one blurred step from the part's level
to the band's, on the profile clear of the outer step.

A band narrower than the blur shows no level of its own: blurred, it only dips the profile (or, beside a
bright table, shifts its one step outwards), and the depth of the dip trades against its width. The
half level of the part's step then lies up to a pixel inside the part's edge (benchmark photo 3030/16:
a 1.1 px shadow at 37 % of the table's light, the side read 0.9 px inside). One light's shadow keeps the
same share of the table's light everywhere (the ambient's), and where a band is wide (2 px and twice the
blur) that share can be read; :func:`edge_beside_shadow_band` reads it there and fits every profile with
the band's level that share of its table's, which leaves the edge and the band's width to fit. Photos
without a wide, deep band of one depth (shadows of two lights lit by each other, a light whose shadows
are faint) are left as they are.

No library in the stack fits such a layered edge (OpenCV refines corners and threshold crossings), so
it is written here as batched numpy least squares.
"""

from __future__ import annotations

import functools
import math
import warnings
from typing import Any

import numpy as np

from asbuilt.profile.outline import edge_sigma_px, luminance, normal_profiles, smooth_along_ring

__all__ = ["edge_beside_shadow_band", "edge_inside_dark_band", "fit_crease"]

_STEP_PX = 0.25  # sampling step along the normal
_GRID_PX = 0.25  # grid of the edge search
_RIDGE = 1e-4  # relative ridge on the normal equations (a band narrower than the samples is nearly empty)
_SIGMAS = (0.6, 0.75, 0.9, 1.05, 1.25, 1.5, 1.8, 2.2)  # blur trials, px
_START_SIGMA = 3  # the trial the search for the blur starts from (1.05 px)
_SHADOWS = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0)  # widths (px) of a shadow band beyond the foot tried
# tried again where the first search failed or chose the widest: those, then every half pixel up to 16 px (on a
# 1 px grid there, a shadow whose outer edge lay between two widths moved the crease 0.6 px to meet it)
_WIDE_SHADOWS = (*_SHADOWS, *(8.0 + 0.5 * k for k in range(1, 17)))


def _window_sums(values: np.ndarray, size: int) -> np.ndarray:
    """Sums of ``size`` consecutive samples along the last axis of ``values`` (..., L), for every start:
    (..., L - size + 1)."""
    pre = np.concatenate([np.zeros((*values.shape[:-1], 1)), np.cumsum(values, axis=-1)], axis=-1)
    return pre[..., size:] - pre[..., :-size]


def _inverse_quadratic(gram: dict[tuple[int, int], Any], rhs: list[Any], ridge: float) -> np.ndarray:
    """``r' G^-1 r`` summed over the right-hand sides, for many symmetric positive definite 4 x 4 systems.

    ``gram[i, j]`` (j <= i) and ``rhs[i]`` (..., C) are arrays broadcasting to one batch shape; returns
    that shape. ``ridge`` is the smallest term added to G's diagonal: no pivot of the factorisation can be
    below it, so rounding never lets one approach zero and the quadratic blow up. The Cholesky
    factorisation is written out elementwise: with ~100k small systems per photo, ``np.linalg.solve``'s
    cost per matrix was most of the crease search.
    """
    low: dict[tuple[int, int], Any] = {}
    solved: list[Any] = []
    quad: Any = 0.0
    for i in range(4):
        for j in range(i + 1):
            rest = gram[i, j] - sum((low[i, m] * low[j, m] for m in range(j)), 0.0)
            low[i, j] = np.sqrt(np.maximum(rest, ridge)) if i == j else rest / low[j, j]
        solved.append((rhs[i] - sum((low[i, m][..., None] * solved[m] for m in range(i)), 0.0)) / low[i, i][..., None])
        quad = quad + np.sum(solved[i] ** 2, axis=-1)
    return np.asarray(quad)


def _vertex_offset(y0: np.ndarray, y1: np.ndarray, y2: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """(N,) offset, in grid steps within ±0.5, of the vertex of the parabola through residuals ``y0, y1, y2``
    (N,) one step before, at and after each best grid point; 0 where not ``ok`` or the three are not convex
    (or not finite)."""
    curv = y0 - 2.0 * y1 + y2
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(ok & (curv > 0) & np.isfinite(curv), np.clip(0.5 * (y0 - y2) / curv, -0.5, 0.5), 0.0)


def _search(profiles: np.ndarray, x: np.ndarray, wall: np.ndarray, sigma: float, grid: np.ndarray,
            reach_px: float, shadows: tuple[float, ...] = _SHADOWS
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Best crease per point on ``grid`` (px, relative to the point; no deeper than its wall + ``reach_px``),
    refined by a parabola: ``(e (N,), sse (N,), inside (N,) bool: the minimum is not at the range's end,
    widest (N,) bool: the best shadow there is the widest of ``shadows``)``.

    The crease grid, the samples and the shadow widths lie on one lattice of ``_STEP_PX``, so every
    blurred step is a slice of one cumulative Gaussian per point, evaluated once on that lattice. The
    least squares of the levels for a crease and shadow pair need only sums over the profile's window of
    the steps, of their products and of the steps times the profile: each is a difference of two running
    sums along the lattice (or, for the profile, one correlation), so a pair costs a 4 x 4 system per
    point instead of passes over the samples.
    """
    from scipy.special import ndtr

    n, size = len(profiles), len(x)
    lags = [round(s / _STEP_PX) for s in shadows]
    top = max(lags)
    first = float(x[0] - grid[-1]) - top * _STEP_PX  # the lattice of x - e - shadow, from its lowest value
    lattice = first + _STEP_PX * np.arange(size + len(grid) + top)
    crease = ndtr(lattice / sigma)  # (L,)
    foot = ndtr((lattice[None, :] - wall[:, None]) / sigma)  # (N, L)
    at = len(grid) - 1 - np.arange(len(grid)) + top  # lattice index of x[0] - grid[j]: where u0 and u1 start
    # window sums, indexed by the window's start on the lattice
    sum_c, sum_cc = _window_sums(crease, size), _window_sums(crease * crease, size)
    sum_f, sum_ff = _window_sums(foot, size), _window_sums(foot * foot, size)
    starts = np.lib.stride_tricks.sliding_window_view
    prof_c = np.matmul(starts(crease, size), profiles)  # (N, A, C): profile . u0 for each start
    prof_f = np.matmul(starts(foot, size, axis=1), profiles)  # (N, A, C): profile . u1 (or u2)
    # u0 . u2 and u1 . u2 for a shadow ``lag`` steps wide: products of the steps ``lag`` samples apart,
    # summed from u2's start; (N, G, K)
    u2_at = at[None, :, None] - np.array(lags)[None, None, :]  # where u2 starts
    rows = np.arange(n)[:, None, None]
    cross_c = np.stack([_window_sums(crease[None, lag:] * foot[:, :foot.shape[1] - lag], size)[:, at - lag]
                        for lag in lags], axis=2)
    cross_f = np.stack([_window_sums(foot[:, lag:] * foot[:, :foot.shape[1] - lag], size)[:, at - lag]
                        for lag in lags], axis=2)
    # Gram matrix and right-hand sides on the steps (1, u0, u1, u2), each broadcasting to (N, G, K)
    g = {(0, 0): np.full((1, 1, 1), float(size)), (0, 1): sum_c[at][None, :, None], (0, 2): sum_f[:, at][:, :, None],
         (0, 3): sum_f[rows, u2_at], (1, 1): sum_cc[at][None, :, None],
         (1, 2): _window_sums(crease[None, :] * foot, size)[:, at][:, :, None], (1, 3): cross_c,
         (2, 2): sum_ff[:, at][:, :, None], (2, 3): cross_f, (3, 3): sum_ff[rows, u2_at]}
    r = [profiles.sum(axis=1)[:, None, None, :], prof_c[:, at][:, :, None, :], prof_f[:, at][:, :, None, :],
         prof_f[rows, u2_at]]

    # the same on the levels' basis (top face 1 - u0, wall u0 - u1, shadow u1 - u2, table u2), where the
    # ridge of the normal equations is set (a band narrower than the samples is nearly empty)
    def level(i: int) -> list[tuple[float, int]]:
        return [(1.0, i)] + ([(-1.0, i + 1)] if i < 3 else [])

    gram = {(i, j): sum(si * sj * g[min(a, b), max(a, b)] for si, a in level(i) for sj, b in level(j))
            + (_RIDGE * size if i == j else 0.0) for i in range(4) for j in range(i + 1)}
    rhs = [sum(si * r[a] for si, a in level(i)) for i in range(4)]
    sse = np.sum(profiles * profiles, axis=(1, 2))[:, None, None] - _inverse_quadratic(gram, rhs, _RIDGE * size)
    table = np.min(sse, axis=2).T  # (G, N): the best shadow width for each crease position
    table[grid[:, None] < -(wall[None, :] + reach_px)] = np.inf  # deeper inside than this point's wall
    j = np.argmin(table, axis=0)
    cols = np.arange(n)
    inside = (j > 0) & (j < len(grid) - 1) & np.isfinite(table[np.maximum(j - 1, 0), cols])
    jm, jp = np.clip(j - 1, 0, len(grid) - 1), np.clip(j + 1, 0, len(grid) - 1)
    y1 = table[j, cols]
    frac = _vertex_offset(table[jm, cols], y1, table[jp, cols], inside)
    widest = np.argmin(sse[cols, j], axis=1) == len(shadows) - 1
    return grid[j] + frac * _GRID_PX, y1, inside, widest


def _blur_px(profiles: np.ndarray, x: np.ndarray, wall: np.ndarray, grid: np.ndarray, reach_px: float,
             shadows: tuple[float, ...], sample_size: int = 100) -> float:
    """The blur (px) whose crease search (:func:`_search`) fits ``sample_size`` of the ``profiles`` (spread
    evenly) best: the smallest median residual."""
    sample = np.arange(0, len(profiles), max(1, len(profiles) // sample_size))
    known: dict[int, float] = {}

    def cost(k: int) -> float:
        if not 0 <= k < len(_SIGMAS):
            return np.inf
        if k not in known:
            known[k] = float(np.median(_search(profiles[sample], x, wall[sample], _SIGMAS[k], grid, reach_px,
                                               shadows)[1]))
        return known[k]

    # downhill from the middle trial to the one cheaper than both neighbours: the residual falls and then
    # rises with the trial blur, so this is the cheapest of all (4-5 searches instead of 8; every one of the 88
    # benchmark photos measures the same as with all 8 searched)
    k = _START_SIGMA
    while True:
        if cost(k - 1) < cost(k) and cost(k - 1) <= cost(k + 1):
            k -= 1
        elif cost(k + 1) < cost(k):
            k += 1
        else:
            break
    sigma = _SIGMAS[k]
    if 0 < k < len(_SIGMAS) - 1:  # the vertex of the parabola through the three costs around the best
        (x0, x1, x2), (c0, c1, c2) = _SIGMAS[k - 1:k + 2], (cost(k - 1), cost(k), cost(k + 1))
        den = (x0 - x1) * (x0 - x2) * (x1 - x2)
        a = (x2 * (c1 - c0) + x1 * (c0 - c2) + x0 * (c2 - c1)) / den
        b = (x2 * x2 * (c0 - c1) + x1 * x1 * (c2 - c0) + x0 * x0 * (c1 - c2)) / den
        if a > 0:
            sigma = float(np.clip(-b / (2.0 * a), x0, x2))
    return sigma


def fit_crease(linear: np.ndarray, points_px: np.ndarray, normals: np.ndarray, wall_px: np.ndarray, *,
               reach_px: float = 1.5, margin_px: float = 3.0, sigma_px: float | None = None
               ) -> tuple[np.ndarray, np.ndarray, float]:
    """Top-edge (crease) points of edge points seen beside a wall (see the module notes).

    Parameters
    ----------
    linear : (H, W, 3) or (H, W) float32
        Linear-light image (:func:`asbuilt.profile.outline.linear_channels`).
    points_px : (N, 2) float64
        Edge points found so far: the crease or the foot, image pixels.
    normals : (N, 2) float64
        Outward unit normals (away from the material).
    wall_px : (N,) float64
        Image width (> 0) of the wall beyond the crease along the normal.
    reach_px : float
        The crease is searched from ``wall + reach_px`` inside the point to ``reach_px`` outside it.
    margin_px : float
        Profile beyond the search range on either side, for the levels.
    sigma_px : float, optional
        The blur; by default the trial (0.6-2.2 px) with the smallest median residual over ~100 of the points
        (and over ~40 of the points fitted again with wider shadows, for those). A given blur is used for all.

    Returns
    -------
    (crease points (N, 2) px, ok (N,) bool: found inside the search range, sigma_px: the first search's blur)
    """
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 2)
    wall = np.asarray(wall_px, dtype=np.float64).reshape(-1)
    if len(pts) == 0:
        return pts.copy(), np.zeros(0, bool), float(sigma_px or 1.0)
    blur_given = sigma_px is not None
    w_max = float(wall.max())
    grid = np.arange(-(w_max + reach_px), reach_px + 1e-9, _GRID_PX)
    x = np.arange(grid[0] - margin_px, grid[-1] + w_max + max(_SHADOWS) + margin_px + 1e-9, _STEP_PX)
    channels = linear if linear.ndim == 3 else linear[..., None]
    profiles = normal_profiles(channels, pts, nrm, x)
    if sigma_px is None:
        sigma_px = _blur_px(profiles, x, wall, grid, reach_px, _SHADOWS)
    e, _, inside, widest = _search(profiles, x, wall, float(sigma_px), grid, reach_px)
    ok = inside & np.isfinite(e)
    again = np.flatnonzero(~ok | widest)
    if again.size:
        x = np.arange(x[0], grid[-1] + w_max + max(_WIDE_SHADOWS) + margin_px + 1e-9, _STEP_PX)
        wide = normal_profiles(channels, pts[again], nrm[again], x)
        sigma_wide = float(sigma_px) if blur_given else \
            _blur_px(wide, x, wall[again], grid, reach_px, _WIDE_SHADOWS, sample_size=40)
        e_wide, _, inside_wide, _ = _search(wide, x, wall[again], sigma_wide, grid, reach_px, _WIDE_SHADOWS)
        e[again], ok[again] = e_wide, inside_wide & np.isfinite(e_wide)
    return pts + np.where(ok, e, 0.0)[:, None] * nrm, ok, float(sigma_px)


#: the part's edge inside a shadow band (:func:`edge_inside_dark_band`) is fitted on the profile up to this far
#: inside the step found (px): that step's contrast is ten times the band's, and its shape is only near a
#: blurred step's (at 1.5 px, photos 2026/0, 8080/16, 4242/0 and 5050/17 kept errors of 0.18-0.44 %)
BAND_CLEAR_PX = 1.0
#: ... and searched up to this far inside it (px): fresh benchmark photo 7777/1 (side light, JPEG) had a 5.0-5.2 px
#: band 20 % darker than the part, just beyond a reach of 5 px (height +1.49 %; +0.07 % now). From 5.5 px on,
#: the longer profile took photo 4242/0's band, as dark as the part, for the part at a corner that the shorter
#: one had moved in (width -0.04 % -> +0.34 %)
BAND_REACH_PX = 5.25
BAND_OUTER_PX = 0.5  # ... the step found lies within this much of the point
BAND_DARKER = 0.10  # ... a band is darker than the part by at least this share of the part's level
BAND_RUN = 10  # ... a point moves where most of its ±BAND_RUN ring neighbours move by about as much
BAND_AGREE_PX = 0.75  # ... within this much of their median
BAND_TURN_DEG = 35.0  # ... and along a straight stretch: its neighbours' normals turn less than this


def edge_inside_dark_band(linear: np.ndarray, points_px: np.ndarray, normals: np.ndarray, *,
                          reach_px: float = BAND_REACH_PX) -> tuple[np.ndarray, np.ndarray]:
    """Edge points (N, 2) beside a hidden wall moved in onto the part's edge, where the step found is the outer
    edge of a shadow band darker than the part (see the module notes).

    Each luminance profile (averaged over ±4 ring neighbours, as the points are given) is fitted, from 3 px
    beyond ``reach_px`` to ``BAND_CLEAR_PX`` inside the point, as one blurred step from the part's level to the
    band's, with the step found (within ``BAND_OUTER_PX`` of the point) and the table's level beyond it as
    known: the edge every 0.25 px from ``reach_px`` to ``BAND_CLEAR_PX + 0.5`` inside, refined by a parabola
    through the residuals, the step found's place every 0.25 px, the levels by least squares, the blur that
    of the steps found (the median of :func:`~asbuilt.profile.outline.edge_sigma_px`). The profiles are
    sampled bicubically: bilinear samples near the step found are off by about a quarter of a faint band's
    contrast, and put a synthetic band's edge 0.5 px in. A point moves onto the edge where the band is darker
    than the part by more than ``BAND_DARKER`` of its level, the edge is not at an end of its range, and most
    of the ``±BAND_RUN`` ring neighbours, along a straight stretch, move within ``BAND_AGREE_PX`` of as much: a
    shadow band lies along a side, while a lone fit is noise or the part's own texture, and near a corner the
    profiles cross the other side. A band narrower than about 2 px is not seen reliably.

    Found on benchmark photo 3030/10 (JPEG, light beside the camera): one side's step found was the outer edge
    of a 3.4 px band 13 % darker than the part, height +1.67 %. With bands down to 7 % darker, two side-lit
    JPEG photos of a fresh seed (5050/17, 5050/27) moved runs of points 2.6-3 px in: their parts' own shading.

    Returns
    -------
    (points (N, 2) px, moved (N,) bool)
    """
    from scipy.special import ndtr

    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 2)
    out, moved = pts.copy(), np.zeros(len(pts), bool)
    if len(pts) < 2 * BAND_RUN + 1:
        return out, moved
    lum = luminance(linear)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # no step found anywhere: NaN
        sigma = float(np.nanmedian(edge_sigma_px(lum, pts[::4], nrm[::4])))  # the blur of the steps found
    if not (math.isfinite(sigma) and sigma > 0.0):
        return out, moved
    x = np.arange(-(reach_px + 3.0), 4.0 + 1e-9, _STEP_PX)
    prof = smooth_along_ring(normal_profiles(lum, pts, nrm, x, cubic=True), 4)
    # the table's level beyond the step found, and that step's blurred tail inside it taken out, for the step
    # anywhere within BAND_OUTER_PX of the point
    table = prof[:, x >= 2.5].mean(axis=1)
    fitted = x <= -BAND_CLEAR_PX
    raw, x = prof[:, fitted], x[fitted]
    edges = np.arange(-reach_px, -(BAND_CLEAR_PX + 0.5) + 1e-9, _GRID_PX)
    step = ndtr((x[None, :] - edges[:, None]) / sigma)  # (G, S)
    outers = ndtr((x[None, :] - np.arange(-BAND_OUTER_PX, BAND_OUTER_PX + 1e-9, _GRID_PX)[:, None]) / sigma)  # (O, S)
    targets = raw[:, None, :] - table[:, None, None] * outers[None]  # (N, O, S)
    bases = np.stack([np.broadcast_to(1.0 - step, (len(outers), *step.shape)),
                      step[None] - outers[:, None, :]], axis=3)  # (O, G, S, 2): the part's level, the band's
    q = np.linalg.qr(bases)[0]  # the residual of a least-squares fit is the energy outside span(q)
    along = np.stack([(targets[:, j] @ q[j].transpose(1, 0, 2).reshape(len(x), -1)).reshape(len(raw), len(edges), 2)
                      for j in range(len(outers))], axis=1)  # (N, O, G, 2)
    sse_all = np.sum(targets * targets, axis=2)[:, :, None] - np.sum(along * along, axis=3)  # (N, O, G)
    rows = np.arange(len(raw))
    o = np.argmin(sse_all.min(axis=2), axis=1)  # the outer step's place, then the edge's for it
    sse = sse_all[rows, o]  # (N, G)
    k = np.argmin(sse, axis=1)
    chosen, target = bases[o, k], targets[rows, o]
    part, band = np.linalg.solve(np.einsum("nsi,nsj->nij", chosen, chosen),
                                 np.einsum("nsi,ns->ni", chosen, target)[..., None])[..., 0].T
    inside = (k > 0) & (k < len(edges) - 1)
    frac = _vertex_offset(sse[rows, np.maximum(k - 1, 0)], sse[rows, k], sse[rows, np.minimum(k + 1, len(edges) - 1)],
                          inside)
    shift = np.where(inside & (band < (1.0 - BAND_DARKER) * part), edges[k] + frac * _GRID_PX, np.nan)
    return _move_along_runs(pts, nrm, shift)


def _move_along_runs(pts: np.ndarray, nrm: np.ndarray, shift: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(points (N, 2) moved by shift (N,) px along their normals, moved (N,) bool)``, only where the shift is
    finite, more than 60 % of the ``±BAND_RUN`` ring neighbours shift within ``BAND_AGREE_PX`` of their median
    and the point too, and the neighbours' normals turn less than ``BAND_TURN_DEG``: a shadow band lies along
    a side, while a lone fit is noise or the part's own texture, and near a corner the profiles cross the
    other side."""
    out, moved = pts.copy(), np.zeros(len(pts), bool)
    go = np.flatnonzero(np.isfinite(shift))
    window = (go[:, None] + np.arange(-BAND_RUN, BAND_RUN + 1)[None, :]) % len(pts)
    around = shift[window]
    typical = np.nanmedian(around, axis=1)  # each window holds its own point's shift
    agree = np.sum(np.abs(around - typical[:, None]) <= BAND_AGREE_PX, axis=1) > 0.6 * window.shape[1]
    straight = np.min(np.einsum("nwi,ni->nw", nrm[window], nrm[go]), axis=1) >= math.cos(math.radians(BAND_TURN_DEG))
    go = go[agree & straight & (np.abs(shift[go] - typical) <= BAND_AGREE_PX)]
    out[go] += shift[go, None] * nrm[go]
    moved[go] = True
    return out, moved


SHADOW_WIDE_PX = 2.0  # a band at least this wide (and twice the blur) shows its own level: the shadow's depth
SHADOW_DEEP = 0.55  # ... a shadow band (one light's) is at most this share of the table's level beyond it
SHADOW_APART = 0.10  # ... and differs from the part by at least this share of the table's level
SHADOW_SPREAD = 0.05  # ... one shadow's bands agree on the share within this (and its interquartile range)
SHADOW_MIN_POINTS = BAND_RUN + 1  # ... seen on at least this many of every third point of the outline
_SHADOW_WIDTHS = np.arange(0.0, 5.0 + 1e-9, _GRID_PX)  # band widths tried (px)
_SHADOW_EDGES = np.arange(-2.5, 2.5 + 1e-9, _GRID_PX)  # the part's edge tried, about the point (px)
_SHADOW_X = np.arange(-5.0, 8.0 + 1e-9, _STEP_PX)  # the profile's samples about the point (px)


@functools.lru_cache(maxsize=8)
def _band_model(sigma: float, free: bool, ratio: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The part | band | table profile on ``_SHADOW_X`` for every edge of ``_SHADOW_EDGES`` and band width:
    ``(basis (E, W, S, k), q (S, E W k))``, ``q`` an orthonormal basis of each (E, W)'s span side by side.

    ``free``: the part's, the band's and the table's levels (k = 3), for widths from one grid step (a band
    of no width has no level of its own); else the band's level ``ratio`` of the table's, the part's and the
    table's levels (k = 2), for widths from 0. Cached: the same blur's model serves every photo.
    """
    from scipy.special import ndtr

    x, edges = _SHADOW_X, _SHADOW_EDGES
    widths = _SHADOW_WIDTHS[1:] if free else _SHADOW_WIDTHS
    f1 = ndtr((x[None, None, :] - edges[:, None, None] - widths[None, :, None]) / sigma)  # (E, W, S)
    f0 = np.broadcast_to(ndtr((x[None, None, :] - edges[:, None, None]) / sigma), f1.shape)
    levels = [1.0 - f0, f0 - f1, f1] if free else [1.0 - f0, ratio * (f0 - f1) + f1]
    basis = np.stack(levels, axis=3)
    e, w, s, k = basis.shape
    q = np.ascontiguousarray(np.linalg.qr(basis.reshape(e * w, s, k))[0].transpose(1, 0, 2).reshape(s, e * w * k))
    basis.setflags(write=False)
    q.setflags(write=False)
    return basis, q


def _sse(prof: np.ndarray, model: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(N, E, W) residual sum of squares of each profile (N, S) fitted by least squares on each basis of
    ``model`` (:func:`_band_model`)."""
    basis, q = model
    e, w, _, k = basis.shape
    along = prof @ q  # (N, E W k): one matrix product
    along *= along
    energy = along[:, 0::k] + along[:, 1::k] if k == 2 else along[:, 0::k] + along[:, 1::k] + along[:, 2::k]
    return (np.sum(prof * prof, axis=1)[:, None] - energy).reshape(len(prof), e, w)


def _wide_shadows(prof: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Which ring-ordered profiles (N, S) show a wide, deep shadow band beyond the part, and its level's share
    of the table's: ``(wide (N,) bool, share (N,))``, from the best free fit of each."""
    widths = _SHADOW_WIDTHS[1:]
    model = _band_model(sigma, True)
    basis = model[0]
    sse = _sse(prof, model)
    ke, kw = np.unravel_index(np.argmin(sse.reshape(len(prof), -1), axis=1), sse.shape[1:])
    chosen = basis[ke, kw]  # (N, S, 3)
    across = chosen.transpose(0, 2, 1)
    part, band, table = np.linalg.solve(across @ chosen + 1e-9 * np.eye(3), across @ prof[..., None])[..., 0].T
    # wide enough to show its level, its table's level in the profile, the edge inside the range tried
    wide = ((widths[kw] >= max(SHADOW_WIDE_PX, 2.0 * sigma)) & (widths[kw] <= _SHADOW_X[-1] - 3.0 * sigma - 1.0)
            & (ke > 0) & (ke < len(_SHADOW_EDGES) - 1) & (table > 0) & (band < SHADOW_DEEP * table)
            & (np.abs(band - part) >= SHADOW_APART * table))
    share = np.where(wide, band / np.where(table > 0, table, 1.0), np.nan)
    # a shadow lies along a side: a wide band counts where most of its ring neighbours are as wide and as deep
    near = (np.arange(len(prof))[:, None] + np.arange(-3, 4)[None, :]) % len(prof)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # no wide band around: NaN
        local = np.nanmedian(share[near], axis=1)
    wide &= np.sum(np.abs(share[near] - local[:, None]) <= SHADOW_SPREAD, axis=1) >= 5
    return wide, share


def edge_beside_shadow_band(linear: np.ndarray, points_px: np.ndarray, normals: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray]:
    """Edge points (N, 2) beside a hidden wall moved onto the part's edge where a shadow band lies beyond it,
    the band's depth read where the photo shows it wide (see the module notes).

    Each luminance profile (bicubic, averaged over ±4 ring neighbours) is fitted as part | band | table,
    blurred: first with the band's level free, on every third point, to find the bands wide enough to show
    their level (``SHADOW_WIDE_PX`` and twice the blur, ``SHADOW_DEEP`` of the table's level or darker, apart
    from the part's, along runs of the ring); the blur is the trial that fits those best. Where at least
    ``SHADOW_MIN_POINTS`` such bands agree on the share of the table's light the shadow keeps (interquartile
    range within ``SHADOW_SPREAD``; a single light's shadow), every profile is fitted again with the band's
    level that share of its table's: the part's edge and the band's width every 0.25 px (edge refined by a
    parabola), the part's and the table's levels by least squares. A point moves to that edge where a band
    at least 0.5 px wide was fitted, the edge is not at an end of its range, and most of its ring neighbours,
    along a straight stretch, move by about as much (as in :func:`edge_inside_dark_band`).

    Returns
    -------
    (points (N, 2) px, moved (N,) bool)
    """
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 2)
    out, moved = pts.copy(), np.zeros(len(pts), bool)
    if len(pts) < 3 * SHADOW_MIN_POINTS:
        return out, moved
    prof = smooth_along_ring(normal_profiles(luminance(linear), pts, nrm, _SHADOW_X, cubic=True), 4)
    every_third = prof[::3]
    # most photos show no wide, deep band at a first blur: they stop here
    wide, share = _wide_shadows(every_third, _SIGMAS[_START_SIGMA])
    if wide.sum() < SHADOW_MIN_POINTS:
        return out, moved
    # the blur that fits those bands best, and the bands at that blur
    candidates = every_third[wide]
    misfit = [np.sum(_sse(candidates, _band_model(s, True)).reshape(len(candidates), -1).min(axis=1))
              for s in _SIGMAS[:6]]
    sigma = _SIGMAS[int(np.argmin(misfit))]
    if sigma != _SIGMAS[_START_SIGMA]:
        wide, share = _wide_shadows(every_third, sigma)
        if wide.sum() < SHADOW_MIN_POINTS:
            return out, moved
    q1, ratio, q3 = np.percentile(share[wide], [25, 50, 75])
    if q3 - q1 > SHADOW_SPREAD:
        return out, moved
    sse = _sse(prof, _band_model(sigma, False, float(ratio)))
    rows = np.arange(len(pts))
    kw = np.argmin(sse.min(axis=1), axis=1)
    col = sse[rows, :, kw]  # (N, E): the best width's residuals along the edges tried
    ke = np.argmin(col, axis=1)
    last = len(_SHADOW_EDGES) - 1
    inside = (ke > 0) & (ke < last) & (_SHADOW_WIDTHS[kw] >= 0.5) & (kw < len(_SHADOW_WIDTHS) - 1)
    frac = _vertex_offset(col[rows, np.maximum(ke - 1, 0)], col[rows, ke], col[rows, np.minimum(ke + 1, last)], inside)
    shift = np.where(inside, _SHADOW_EDGES[ke] + frac * _GRID_PX, np.nan)
    return _move_along_runs(pts, nrm, shift)
