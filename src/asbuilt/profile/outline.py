"""Sub-pixel outlines: a pixel mask's boundary moved onto the image's true edge along its normals.

OpenCV gives the mask's boundary on the pixel grid (``findContours``: a staircase of boundary pixel
centres, half a pixel inside the region) and ``cornerSubPix`` refines corners only, not edges; no
engine in our stack locates a whole curved edge to a fraction of a pixel, so it is done here:

1. the pixel contour is smoothed and resampled at ~1 px spacing; the outward normal is taken from
   the smoothed tangent;
2. the image (linear light, so that an anti-aliased or blurred step is symmetric) is sampled along
   each normal on three parallel lines (bilinear ``cv2.remap``) over ``±search_px``;
3. the edge is where the profile crosses half-way between the two plateaus (the mean level inside
   and outside), interpolated linearly; with a symmetric blur this is the step's true position and,
   unlike the gradient maximum, it uses every sample of the profile;
4. step 2–3 run twice, the second time centred on the first estimate.

A part's outline (``multi_step``, what :func:`subpixel_rings` uses) may show several steps along one
normal: the part's edge, a cast shadow's edge beyond it, a visible wall's foot. There the profile
reaches twice as far inwards, every significant step is located by the half-level between its own ends,
and the chromaticity chooses: a shadow keeps the background's chromaticity, a wall the part's
(:func:`_choose_steps`). Shadows narrower than ~3 px next to a part of similar brightness are not yet
told apart reliably.

Points whose contrast is too low or whose edge lies at the end of the search window are flagged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Ring", "chromaticity", "edge_points_along", "edge_sigma_px", "linear_channels", "linear_gray",
           "refine_ring", "subpixel_rings", "trace_regions"]

_GAMMA = 2.2  # sRGB-like encoding assumed for 8-bit photos


def _lut() -> np.ndarray:
    return ((np.arange(256, dtype=np.float64) / 255.0) ** _GAMMA).astype(np.float32)


def linear_channels(image: np.ndarray) -> np.ndarray:
    """(H, W[, C]) uint8 -> float32 linear light in [0, 1] (gamma 2.2 decoded)."""
    if image.dtype == np.uint8:
        return _lut()[image]
    scale = 65535.0 if image.dtype == np.uint16 else 1.0
    return ((image.astype(np.float32) / scale) ** _GAMMA).astype(np.float32)


def linear_gray(image: np.ndarray) -> np.ndarray:
    """(H, W) float32 linear luminance (Rec. 709 weights on linear BGR)."""
    lin = linear_channels(image)
    if lin.ndim == 2:
        return lin
    return np.ascontiguousarray(0.0722 * lin[..., 0] + 0.7152 * lin[..., 1] + 0.2126 * lin[..., 2], dtype=np.float32)


def chromaticity(image: np.ndarray) -> np.ndarray | None:
    """(H, W, 2) float32 linear chromaticity ``(b, r) / (b + g + r)`` of a BGR photo (None for grey images),
    lightly blurred (3 x 3): it does not change when a surface is darkened by a shadow."""
    import cv2

    if image.ndim != 3 or image.shape[2] < 3:
        return None
    lin = cv2.GaussianBlur(linear_channels(image[..., :3]), (3, 3), 0)
    total = np.maximum(lin.sum(axis=2), 1e-4)
    return np.ascontiguousarray(np.stack([lin[..., 0] / total, lin[..., 2] / total], axis=2), dtype=np.float32)


def _smooth_closed(points: np.ndarray, sigma: float) -> np.ndarray:
    n = len(points)
    if sigma <= 0 or n < 5:
        return points.copy()
    half = int(min(n // 2 - 1, math.ceil(3 * sigma)))
    if half < 1:
        return points.copy()
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    k /= k.sum()
    padded = np.concatenate([points[-half:], points, points[:half]])
    return np.column_stack([np.convolve(padded[:, i], k, mode="valid") for i in range(2)])


def _resample_closed(points: np.ndarray, spacing: float) -> np.ndarray:
    ring = np.vstack([points, points[:1]])
    seg = np.linalg.norm(np.diff(ring, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1]
    if total <= 0:
        return points.copy()
    n = max(8, round(total / spacing))
    t = np.arange(n) * (total / n)
    return np.column_stack([np.interp(t, s, ring[:, 0]), np.interp(t, s, ring[:, 1])])


def _normals(points: np.ndarray) -> np.ndarray:
    tangent = np.roll(points, -1, axis=0) - np.roll(points, 1, axis=0)
    norm = np.linalg.norm(tangent, axis=1, keepdims=True)
    norm[norm == 0] = 1.0
    tangent /= norm
    return np.column_stack([tangent[:, 1], -tangent[:, 0]])


def _profiles(channel: np.ndarray, points: np.ndarray, normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(N, S) mean of three parallel bilinear profiles along the normals."""
    import cv2

    tangent = np.column_stack([-normals[:, 1], normals[:, 0]])
    acc = np.zeros((len(points), len(offsets)), dtype=np.float64)
    for t in (-1.0, 0.0, 1.0):
        base = points + t * tangent
        xy = base[:, None, :] + offsets[None, :, None] * normals[:, None, :]
        mx = np.ascontiguousarray(xy[..., 0], dtype=np.float32)
        my = np.ascontiguousarray(xy[..., 1], dtype=np.float32)
        acc += cv2.remap(channel, mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return acc / 3.0


def _crossings(profile: np.ndarray, offsets: np.ndarray, plateau: int, min_contrast: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-sample mid-level crossing nearest the centre: (shift, contrast, sigma_px) per row; NaN shift if none."""
    inside = profile[:, :plateau].mean(axis=1)
    outside = profile[:, -plateau:].mean(axis=1)
    contrast = outside - inside
    mid = 0.5 * (inside + outside)
    d = profile - mid[:, None]
    sign_change = np.signbit(d[:, :-1]) != np.signbit(d[:, 1:])
    centre = len(offsets) // 2
    dist = np.abs(np.arange(len(offsets) - 1) + 0.5 - centre).astype(np.float64)
    score = np.where(sign_change, dist, np.inf)
    j = np.argmin(score, axis=1)
    rows = np.arange(len(profile))
    found = np.isfinite(score[rows, j]) & (np.abs(contrast) >= min_contrast)
    d0, d1 = d[rows, j], d[rows, j + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(d1 != d0, d0 / (d0 - d1), 0.5)
    step = offsets[1] - offsets[0]
    shift = np.where(found, offsets[j] + frac * step, np.nan)
    slope = np.abs(np.diff(profile, axis=1)).max(axis=1) / step
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = np.abs(contrast) / (slope * math.sqrt(2.0 * math.pi))
    return shift, contrast, sigma


def _step_runs(profile: np.ndarray, step: float, min_contrast: float, rel: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Significant monotone steps of each profile row: ``(row, lo, hi, contrast)`` per step, in row order.

    The derivative is taken over 1 px (``±k`` samples); a step is a run of samples where it keeps one sign
    and exceeds 15 % of the row's steepest slope; it spans the samples ``lo .. hi`` (the run widened by
    ``k``). Steps whose rise is below ``min_contrast`` or below ``rel`` times the row's largest rise drop out.
    """
    n, s = profile.shape
    k = max(1, round(0.5 / step))
    d = np.zeros_like(profile)
    d[:, k:s - k] = (profile[:, 2 * k:] - profile[:, :s - 2 * k]) / (2 * k * step)
    ad = np.abs(d)
    amax = ad.max(axis=1, keepdims=True)
    act = ad >= np.maximum(0.15 * amax, min_contrast / 3.0)
    # two steps of one sign close together (a wall's foot, then a shadow's edge) share a run: split it where
    # the slope dips below half of the steeper slopes on both sides within 1.5 px
    from scipy.ndimage import maximum_filter1d

    reach = max(2, round(1.5 / step))
    left = maximum_filter1d(ad, reach, axis=1, origin=(reach - 1) // 2 if reach % 2 else reach // 2 - 1)
    right = maximum_filter1d(ad, reach, axis=1, origin=-(reach // 2))
    inner_min = np.zeros_like(act)
    inner_min[:, 1:-1] = (ad[:, 1:-1] <= ad[:, :-2]) & (ad[:, 1:-1] <= ad[:, 2:])
    act &= ~(inner_min & (ad < 0.5 * np.minimum(left, right)))
    sgn = np.sign(d)
    joined = np.zeros_like(act)
    joined[:, 1:] = act[:, :-1] & act[:, 1:] & (sgn[:, 1:] == sgn[:, :-1])
    start = act & ~joined
    end = np.zeros_like(act)
    end[:, :-1] = act[:, :-1] & ~joined[:, 1:]
    end[:, -1] = act[:, -1]
    rows, c0 = np.nonzero(start)
    _, c1 = np.nonzero(end)  # runs never cross rows: both lists are in the same (row-major) order
    lo = np.clip(c0 - k, 0, s - 1)
    hi = np.clip(c1 + k, 0, s - 1)
    contrast = profile[rows, hi] - profile[rows, lo]
    rowmax = np.zeros(n)
    np.maximum.at(rowmax, rows, np.abs(contrast))
    keep = np.abs(contrast) >= np.maximum(min_contrast, rel * rowmax[rows])
    return rows[keep], lo[keep], hi[keep], contrast[keep]


def _chroma_score(chroma_profiles: list[np.ndarray], plateau: int, smooth: int = 3
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``(u (N, S), informative (N,))``: the chromaticity along each profile projected from the inner plateau's
    (0) to the outer plateau's (1), averaged over ``±smooth`` neighbouring points of the ring; rows whose two
    plateaus differ in chromaticity by less than ~4 sigma of the noise are not informative."""
    raw_in = np.stack([c[:, :plateau].mean(axis=1) for c in chroma_profiles], axis=1)
    sm = []
    for c in chroma_profiles:
        if smooth > 0 and len(c) > 2 * smooth + 1:
            padded = np.concatenate([c[-smooth:], c, c[:smooth]])
            cs = np.cumsum(np.vstack([np.zeros((1, c.shape[1])), padded]), axis=0)
            c = (cs[2 * smooth + 1:] - cs[:-2 * smooth - 1]) / (2 * smooth + 1)
        sm.append(c)
    c_in = np.stack([c[:, :plateau].mean(axis=1) for c in sm], axis=1)
    c_out = np.stack([c[:, -plateau:].mean(axis=1) for c in sm], axis=1)
    dc = c_out - c_in
    denom = np.maximum(np.sum(dc * dc, axis=1), 1e-12)
    u = sum((sm[i] - c_in[:, i:i + 1]) * dc[:, i:i + 1] for i in range(len(sm))) / denom[:, None]
    # noise of one point's inner chromaticity from points 2 * smooth + 1 apart (independent samples)
    gap = 2 * smooth + 1
    if len(raw_in) > 2 * gap:
        diff = np.linalg.norm(raw_in - np.roll(raw_in, gap, axis=0), axis=1)
        sigma = 1.4826 * float(np.median(diff)) / math.sqrt(2.0)
    else:
        sigma = 0.0
    tau = max(0.004, 4.0 * math.sqrt(2.0) * sigma / math.sqrt(gap))
    return u, np.sqrt(denom) > tau


def _first_crossing(u: np.ndarray, level: float, start: int) -> np.ndarray:
    """Per row, the sub-sample index where ``u`` first rises through ``level`` at or after ``start`` (NaN if never)."""
    n, s = u.shape
    above = u >= level
    rise = ~above[:, :-1] & above[:, 1:]
    rise[:, :start] = False
    j = np.argmax(rise, axis=1)
    found = rise[np.arange(n), j]
    u0, u1 = u[np.arange(n), j], u[np.arange(n), np.minimum(j + 1, s - 1)]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(u1 != u0, (level - u0) / (u1 - u0), 0.5)
    return np.where(found, j + frac, np.nan)


def _locate_single(profile: np.ndarray, offsets: np.ndarray, r: np.ndarray, lo: np.ndarray, hi: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Half-level crossing of the steps ``rows r, samples lo..hi``: ``(shift px or NaN, contrast)``."""
    s = profile.shape[1]
    step = float(offsets[1] - offsets[0])
    i0 = np.clip(np.stack([lo - 1, lo, lo + 1]), 0, s - 1)
    i1 = np.clip(np.stack([hi - 1, hi, hi + 1]), 0, s - 1)
    level_in = profile[r[None, :], i0].mean(axis=0)
    level_out = profile[r[None, :], i1].mean(axis=0)
    d = profile[r] - (0.5 * (level_in + level_out))[:, None]
    cross = np.signbit(d[:, :-1]) != np.signbit(d[:, 1:])
    j = np.arange(s - 1)[None, :]
    sc = np.where(cross & (j >= lo[:, None]) & (j < hi[:, None]), np.abs(j + 0.5 - 0.5 * (lo + hi)[:, None]), np.inf)
    jj = np.argmin(sc, axis=1)
    k = np.arange(len(r))
    found = np.isfinite(sc[k, jj])
    d0, d1 = d[k, jj], d[k, jj + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(d1 != d0, d0 / (d0 - d1), 0.5)
    return np.where(found, offsets[0] + (jj + frac) * step, np.nan), level_out - level_in


def _choose_steps(profile: np.ndarray, offsets: np.ndarray, centre: int, min_contrast: float, *,
                  u: np.ndarray | None = None, informative: np.ndarray | None = None, rel: float = 0.08,
                  agree_px: float = 1.0, chroma_sigma_px: float = 0.9) -> tuple[np.ndarray, np.ndarray]:
    """The part's edge on each profile (inside -> outside): ``(shift (N,) px or NaN, contrast (N,))``.

    Several steps can lie on one profile: the part's edge, a cast shadow's edge beyond it, the foot of a
    visible wall, texture. Each step is located at the crossing of the half-level between its own two ends
    (a neighbouring step does not pull it). Where the chromaticity tells material from background (``u``:
    0 = the inner plateau's, 1 = the outer plateau's; a cast shadow keeps the background's chromaticity, a
    wall the part's), the edge is where ``u`` first passes 0.5: the luminance step nearest to it when one
    lies within ``agree_px`` (it is located more precisely), else that chromaticity crossing itself (an
    edge whose luminance barely changes, e.g. a grey part against its own shadow). Elsewhere the edge is
    the step nearest to ``centre`` (the mask's boundary).
    """
    n, s = profile.shape
    step = float(offsets[1] - offsets[0])
    rows, lo, hi, _ = _step_runs(profile, step, min_contrast, rel)
    shift = np.full(n, np.nan)
    out_contrast = np.zeros(n)
    chroma_edge = None
    if u is not None and informative is not None:
        plateau = max(2, round(1.0 / step))
        chroma_edge = np.where(informative, _first_crossing(u, 0.5, plateau), np.nan)
        # the chromaticity of a blurred edge mixes the two sides' light: u = 0.5 where the part's share of
        # the area is I_out / (I_in + I_out) (the darker side's share is larger); move the crossing to where
        # the shares are equal, for a Gaussian blur of ``chroma_sigma_px``
        from scipy.special import ndtri

        ok_c = np.isfinite(chroma_edge)
        jc = np.where(ok_c, chroma_edge, 0.0)
        reach = round(1.0 / step)
        rr = np.arange(n)
        i_in = profile[rr, np.clip(np.floor(jc).astype(int) - reach, 0, s - 1)]
        i_out = profile[rr, np.clip(np.ceil(jc).astype(int) + reach, 0, s - 1)]
        share = np.clip(i_out / np.maximum(i_in + i_out, 1e-6), 0.05, 0.95)
        chroma_edge = chroma_edge + chroma_sigma_px * ndtri(share) / step
    if rows.size:
        r = rows
        i0 = np.clip(np.stack([lo - 1, lo, lo + 1]), 0, s - 1)
        i1 = np.clip(np.stack([hi - 1, hi, hi + 1]), 0, s - 1)
        level_in = profile[r[None, :], i0].mean(axis=0)
        level_out = profile[r[None, :], i1].mean(axis=0)
        mid = 0.5 * (level_in + level_out)
        # the half-level crossing inside each step's span, nearest the span's middle (one row per step)
        d = profile[r] - mid[:, None]
        cross = np.signbit(d[:, :-1]) != np.signbit(d[:, 1:])
        j = np.arange(s - 1)[None, :]
        centre_run = 0.5 * (lo + hi)[:, None]
        sc = np.where(cross & (j >= lo[:, None]) & (j < hi[:, None]), np.abs(j + 0.5 - centre_run), np.inf)
        jj = np.argmin(sc, axis=1)
        k = np.arange(len(r))
        found = np.isfinite(sc[k, jj])
        d0, d1 = d[k, jj], d[k, jj + 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(d1 != d0, d0 / (d0 - d1), 0.5)
        pos = np.where(found, jj + frac, np.nan)  # sample index of each step's edge
        dist = np.abs(pos - centre)
        if chroma_edge is not None:
            ce = chroma_edge[r]
            dc = np.abs(pos - ce) * step
            use_c = np.isfinite(ce)
            score = np.where(use_c, np.where(dc <= agree_px, dc, np.inf), dist)
        else:
            score = dist
        score = np.where(np.isfinite(pos), score, np.inf)
        best = np.full(n, np.inf)
        np.minimum.at(best, r, score)
        pick = np.flatnonzero(np.isfinite(score) & (score == best[r]))
        _, first = np.unique(r[pick], return_index=True)
        pick = pick[first]
        shift[r[pick]] = offsets[0] + pos[pick] * step
        out_contrast[r[pick]] = (level_out - level_in)[pick]
    if chroma_edge is not None:
        # no luminance step agrees with the chromaticity: keep the chromaticity's edge only where it lies
        # well inside the one step seen (a part barely darker or lighter than its own shadow) or where
        # several steps compete; a single step 1 px from a noisy chromaticity crossing is the edge
        steps_in_row = np.bincount(rows, minlength=n) if rows.size else np.zeros(n, int)
        if rows.size:
            only = np.flatnonzero(np.isnan(shift) & (steps_in_row == 1))
            k1 = np.searchsorted(rows, only)
            inner_gap = (lo[k1] - chroma_edge[only]) * step
            lone = only[~(inner_gap >= 1.0)]
            if lone.size:
                kk = np.searchsorted(rows, lone)
                shift[lone], out_contrast[lone] = _locate_single(profile, offsets, rows[kk], lo[kk], hi[kk])
        left = np.isnan(shift) & np.isfinite(chroma_edge)
        shift[left] = offsets[0] + chroma_edge[left] * step
        out_contrast[left] = (profile[left, -1] - profile[left, 0])
    return shift, out_contrast


def _consistent(shift: np.ndarray, ok: np.ndarray, half: int = 4, tol_px: float = 0.6) -> np.ndarray:
    """Points whose shift agrees with the running median of ``±half`` ring neighbours (a step chosen
    differently from its neighbours', e.g. a shadow's edge among the part's, is an outlier)."""
    n = len(shift)
    if n < 2 * half + 1:
        return ok.copy()
    idx = (np.arange(n)[:, None] + np.arange(-half, half + 1)[None, :]) % n
    window = np.where(ok[idx], shift[idx], np.nan)
    enough = np.isfinite(window).sum(axis=1) > half
    med = np.full(n, np.nan)
    if enough.any():
        med[enough] = np.nanmedian(window[enough], axis=1)
    return ok & enough & (np.abs(shift - np.nan_to_num(med)) <= tol_px)


def refine_ring(channel: np.ndarray, contour_px: np.ndarray, *, outward_is_brighter: bool | None = None,
                search_px: float = 4.0, min_contrast: float = 0.01, spacing_px: float = 1.0,
                inside_mask: np.ndarray | None = None, multi_step: bool = False,
                chroma: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move a closed pixel contour onto the image edge.

    Parameters
    ----------
    channel : (H, W) float32
        Linear intensity.
    contour_px : (N, 2) float64
        Boundary pixel centres of the region, in order (``cv2.findContours`` output), any orientation.
    outward_is_brighter : bool, optional
        Unused constraint kept for callers that know the polarity; None accepts either.
    search_px : float
        Half-length of the profile along each normal.
    min_contrast : float
        Smallest linear step between the plateaus that counts as an edge.
    inside_mask : (H, W) bool, optional
        The region: used to orient the normals outwards (else the centroid rule for convex rings).
    multi_step : bool
        A part's outline: the profile may hold several steps (a cast shadow beyond the edge, a visible wall,
        texture). The search reaches twice as far inwards and the edge is chosen among the steps by
        :func:`_choose_steps` (with ``chroma``) instead of the half-level between the window's two ends.
    chroma : (H, W, C) float32, optional
        Chromaticity channels (e.g. linear ``b / sum`` and ``r / sum``) used by ``multi_step``.

    Returns
    -------
    points : (M, 2) float64
        Edge points (px), resampled at ~``spacing_px``.
    normals : (M, 2) float64
        Outward unit normals (pointing away from the region).
    ok : (M,) bool
        The edge was found with enough contrast inside the window.
    """
    c = np.asarray(contour_px, dtype=np.float64).reshape(-1, 2)
    sm = _smooth_closed(c, 1.5)
    pts = _resample_closed(sm, spacing_px)
    pts = _smooth_closed(pts, 1.0)
    nrm = _normals(pts)
    # orient outwards
    if inside_mask is not None:
        h, w = inside_mask.shape
        probe = np.rint(pts + 1.5 * nrm).astype(np.int64)
        probe[:, 0] = np.clip(probe[:, 0], 0, w - 1)
        probe[:, 1] = np.clip(probe[:, 1], 0, h - 1)
        if inside_mask[probe[:, 1], probe[:, 0]].mean() > 0.5:
            nrm = -nrm
    else:
        if np.mean(np.sum((pts - pts.mean(axis=0)) * nrm, axis=1)) < 0:
            nrm = -nrm
    pts = pts + 0.5 * nrm  # boundary pixel centres lie half a pixel inside the region's edge
    step = 0.25
    plateau = max(2, round(1.0 / step))
    if multi_step:
        offsets = np.arange(-2.0 * search_px, search_px + step / 2, step)
        centre = int(np.argmin(np.abs(offsets)))
        u = informative = None
        if chroma is not None:
            u, informative = _chroma_score([_profiles(np.ascontiguousarray(chroma[..., i]), pts, nrm, offsets)
                                            for i in range(chroma.shape[2])], plateau)
        shift, _ = _choose_steps(_profiles(channel, pts, nrm, offsets), offsets, centre, min_contrast, u=u,
                                 informative=informative)
        ok = np.isfinite(shift) & (shift > offsets[0] + 1.0) & (shift < offsets[-1] - 1.0)
        ok &= _consistent(shift, ok)
    else:
        offsets = np.arange(-search_px, search_px + step / 2, step)
        shift, _contrast, _ = _crossings(_profiles(channel, pts, nrm, offsets), offsets, plateau, min_contrast)
        ok = np.isfinite(shift) & (np.abs(np.nan_to_num(shift)) < search_px - 1.0)
    pts = pts + np.where(ok, shift, 0.0)[:, None] * nrm
    if multi_step:  # one pass: a second one without the chromaticity could move to another step
        return pts, nrm, ok
    # second pass, centred on the first estimate, shorter window
    fine = min(search_px, 3.0)
    offsets2 = np.arange(-fine, fine + step / 2, step)
    shift2, contrast2, _ = _crossings(_profiles(channel, pts, nrm, offsets2), offsets2, plateau, min_contrast)
    ok2 = ok & np.isfinite(shift2) & (np.abs(np.nan_to_num(shift2)) < 1.0)
    pts = pts + np.where(ok2, shift2, 0.0)[:, None] * nrm
    if outward_is_brighter is not None:
        ok2 &= (contrast2 > 0) == outward_is_brighter
    return pts, nrm, ok2


def edge_points_along(channel: np.ndarray, points: np.ndarray, normals: np.ndarray, *, search_px: float = 3.0,
                      min_contrast: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Move points onto the edge along given unit normals (two passes as :func:`refine_ring`); (points, ok)."""
    step = 0.25
    plateau = max(2, round(1.0 / step))
    offsets = np.arange(-search_px, search_px + step / 2, step)
    shift, _, _ = _crossings(_profiles(channel, points, normals, offsets), offsets, plateau, min_contrast)
    ok = np.isfinite(shift) & (np.abs(np.nan_to_num(shift)) < search_px - 0.75)
    pts = points + np.where(ok, shift, 0.0)[:, None] * normals
    fine = min(search_px, 2.5)
    offsets2 = np.arange(-fine, fine + step / 2, step)
    shift2, _, _ = _crossings(_profiles(channel, pts, normals, offsets2), offsets2, plateau, min_contrast)
    ok &= np.isfinite(shift2) & (np.abs(np.nan_to_num(shift2)) < 1.0)
    return pts + np.where(ok, shift2, 0.0)[:, None] * normals, ok


def edge_sigma_px(channel: np.ndarray, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Blur of the edge at each point: the Gaussian sigma (px) whose step has the observed steepest slope."""
    step = 0.25
    offsets = np.arange(-4.0, 4.0 + step / 2, step)
    _, _, sigma = _crossings(_profiles(channel, points, normals, offsets), offsets, 4, 0.0)
    return sigma


@dataclass(frozen=True, slots=True)
class Ring:
    """One refined boundary: ``points_px (M, 2)``, outward ``normals (M, 2)``, ``is_hole``."""

    points_px: np.ndarray
    normals: np.ndarray
    is_hole: bool


def trace_regions(mask: np.ndarray, *, min_hole_px: int = 30) -> list[tuple[np.ndarray, list[np.ndarray]]]:
    """Connected regions of a mask as ``[(outer contour (N, 2), [hole contours])]`` (pixel centres)."""
    import cv2

    contours, hierarchy = cv2.findContours(mask.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    out: list[tuple[np.ndarray, list[np.ndarray]]] = []
    if hierarchy is None:
        return out
    hier = hierarchy[0]
    for i, c in enumerate(contours):
        if hier[i][3] != -1:
            continue
        holes = []
        child = hier[i][2]
        while child != -1:
            if cv2.contourArea(contours[child]) >= min_hole_px:
                holes.append(contours[child].reshape(-1, 2).astype(np.float64))
            child = hier[child][0]
        out.append((c.reshape(-1, 2).astype(np.float64), holes))
    return out


def subpixel_rings(channel: np.ndarray, region_mask: np.ndarray, outer: np.ndarray, holes: list[np.ndarray], *,
                   search_px: float = 4.0, min_contrast: float = 0.01, chroma: np.ndarray | None = None,
                   multi_step: bool = True) -> tuple[Ring, list[Ring]]:
    """Refine one region's outer contour and its holes (outward = away from the material).

    ``multi_step`` (default) chooses the part's own edge among several steps on a profile (see
    :func:`refine_ring`); ``chroma`` (:func:`chromaticity`) lets it tell a cast shadow from the part.
    """

    def one(contour: np.ndarray, is_hole: bool) -> Ring:
        pts, nrm, ok = refine_ring(channel, contour, search_px=search_px, min_contrast=min_contrast,
                                   inside_mask=region_mask, multi_step=multi_step, chroma=chroma)
        return Ring(pts[ok], nrm[ok], is_hole)

    return one(outer, False), [one(h, True) for h in holes]
