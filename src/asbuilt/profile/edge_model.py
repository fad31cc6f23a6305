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
by a grid search and ``e`` refined by a parabola through the residuals, ``sigma`` as the value that
fits the points best. The result is
always the crease, to be mapped at the top face's height.

No library in the stack fits such a layered edge (OpenCV refines corners and threshold crossings), so
it is written here as batched numpy least squares.
"""

from __future__ import annotations

import numpy as np

from asbuilt.profile.outline import normal_profiles

__all__ = ["fit_crease"]

_STEP_PX = 0.25  # sampling step along the normal
_GRID_PX = 0.25  # grid of the edge search
_RIDGE = 1e-4  # relative ridge on the normal equations (a band narrower than the samples is nearly empty)
_SIGMAS = (0.6, 0.75, 0.9, 1.05, 1.25, 1.5, 1.8, 2.2)  # blur trials, px
_START_SIGMA = 3  # the trial the search for the blur starts from (1.05 px)
_SHADOWS = (0.0, 1.0, 2.0, 3.0, 4.0)  # widths (px) of a shadow band beyond the foot tried


def _sse(profiles: np.ndarray, u0: np.ndarray, u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """Residual sum of squares (N,) of the best levels, given the blurred steps (cumulative Gaussians)
    at the crease ``u0`` (S,), the foot ``u1`` (N, S) and the shadow's outer edge ``u2`` (N, S)."""
    basis = np.empty((u1.shape[0], 4, u1.shape[1]))  # (N, 4, S): top face, wall, shadow, table; rows contiguous
    basis[:, 0] = 1.0 - u0
    np.subtract(u0, u1, out=basis[:, 1])
    np.subtract(u1, u2, out=basis[:, 2])
    basis[:, 3] = u2
    gram = basis @ basis.transpose(0, 2, 1) + _RIDGE * u1.shape[1] * np.eye(4)
    rhs = basis @ profiles  # (N, 4, C)
    levels = np.linalg.solve(gram, rhs)
    return np.sum(profiles * profiles, axis=(1, 2)) - np.sum(levels * rhs, axis=(1, 2))


def _search(profiles: np.ndarray, x: np.ndarray, wall: np.ndarray, sigma: float, grid: np.ndarray,
            reach_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best crease per point on ``grid`` (px, relative to the point; no deeper than its wall + ``reach_px``),
    refined by a parabola: ``(e (N,), sse (N,), inside (N,) bool: the minimum is not at the range's end)``.

    The crease grid, the samples and the shadow widths lie on one lattice of ``_STEP_PX``, so every
    blurred step is a slice of one cumulative Gaussian per point, evaluated once on that lattice (the
    search tries ~150 crease and shadow pairs)."""
    from scipy.special import ndtr

    n, size = len(profiles), len(x)
    lag = [round(s / _STEP_PX) for s in _SHADOWS]
    first = float(x[0] - grid[-1]) - max(_SHADOWS)  # the lattice of x - e - shadow, from its lowest value
    lattice = first + _STEP_PX * np.arange(size + len(grid) + max(lag))
    crease_step = ndtr(lattice / sigma)
    foot_step = ndtr((lattice[None, :] - wall[:, None]) / sigma)  # (N, L)
    top = max(lag)
    rows = []
    for j in range(len(grid)):
        at = len(grid) - 1 - j + top  # lattice index of x[0] - grid[j]
        u0, u1 = crease_step[at:at + size], foot_step[:, at:at + size]
        rows.append(np.min([_sse(profiles, u0, u1, foot_step[:, at - k:at - k + size]) for k in lag], axis=0))
    table = np.stack(rows)  # (G, N): the best shadow width for each crease position
    table[grid[:, None] < -(wall[None, :] + reach_px)] = np.inf  # deeper inside than this point's wall
    j = np.argmin(table, axis=0)
    cols = np.arange(n)
    inside = (j > 0) & (j < len(grid) - 1) & np.isfinite(table[np.maximum(j - 1, 0), cols])
    jm, jp = np.clip(j - 1, 0, len(grid) - 1), np.clip(j + 1, 0, len(grid) - 1)
    y0, y1, y2 = table[jm, cols], table[j, cols], table[jp, cols]
    curv = y0 - 2.0 * y1 + y2
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(inside & (curv > 0) & np.isfinite(curv), 0.5 * (y0 - y2) / curv, 0.0)
    return grid[j] + np.clip(frac, -0.5, 0.5) * _GRID_PX, y1, inside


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
        The blur; by default the trial (0.6-2.2 px) with the smallest median residual over ~100 of the points.

    Returns
    -------
    (crease points (N, 2) px, ok (N,) bool: found inside the search range, sigma_px)
    """
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 2)
    wall = np.asarray(wall_px, dtype=np.float64).reshape(-1)
    if len(pts) == 0:
        return pts.copy(), np.zeros(0, bool), float(sigma_px or 1.0)
    w_max = float(wall.max())
    grid = np.arange(-(w_max + reach_px), reach_px + 1e-9, _GRID_PX)
    x = np.arange(grid[0] - margin_px, grid[-1] + w_max + max(_SHADOWS) + margin_px + 1e-9, _STEP_PX)
    profiles = normal_profiles(linear if linear.ndim == 3 else linear[..., None], pts, nrm, x)
    if sigma_px is None:
        sample = np.arange(0, len(pts), max(1, len(pts) // 100))
        known: dict[int, float] = {}

        def cost(k: int) -> float:
            if not 0 <= k < len(_SIGMAS):
                return np.inf
            if k not in known:
                known[k] = float(np.median(_search(profiles[sample], x, wall[sample], _SIGMAS[k], grid, reach_px)[1]))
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
        sigma_px = _SIGMAS[k]
        if 0 < k < len(_SIGMAS) - 1:  # the vertex of the parabola through the three costs around the best
            (x0, x1, x2), (c0, c1, c2) = _SIGMAS[k - 1:k + 2], (cost(k - 1), cost(k), cost(k + 1))
            den = (x0 - x1) * (x0 - x2) * (x1 - x2)
            a = (x2 * (c1 - c0) + x1 * (c0 - c2) + x0 * (c2 - c1)) / den
            b = (x2 * x2 * (c0 - c1) + x1 * x1 * (c2 - c0) + x0 * x0 * (c1 - c2)) / den
            if a > 0:
                sigma_px = float(np.clip(-b / (2.0 * a), x0, x2))
    e, _, inside = _search(profiles, x, wall, float(sigma_px), grid, reach_px)
    ok = inside & np.isfinite(e)
    return pts + np.where(ok, e, 0.0)[:, None] * nrm, ok, float(sigma_px)
