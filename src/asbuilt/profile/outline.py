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

Points whose contrast is too low or whose edge lies at the end of the search window are flagged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Ring", "edge_points_along", "edge_sigma_px", "linear_channels", "linear_gray", "refine_ring",
           "subpixel_rings", "trace_regions"]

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


def refine_ring(channel: np.ndarray, contour_px: np.ndarray, *, outward_is_brighter: bool | None = None,
                search_px: float = 4.0, min_contrast: float = 0.01, spacing_px: float = 1.0,
                inside_mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
    offsets = np.arange(-search_px, search_px + step / 2, step)
    plateau = max(2, round(1.0 / step))
    shift, _contrast, _ = _crossings(_profiles(channel, pts, nrm, offsets), offsets, plateau, min_contrast)
    ok = np.isfinite(shift) & (np.abs(np.nan_to_num(shift)) < search_px - 1.0)
    pts = pts + np.where(ok, shift, 0.0)[:, None] * nrm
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
                   search_px: float = 4.0, min_contrast: float = 0.01) -> tuple[Ring, list[Ring]]:
    """Refine one region's outer contour and its holes (outward = away from the material)."""

    def one(contour: np.ndarray, is_hole: bool) -> Ring:
        pts, nrm, ok = refine_ring(channel, contour, search_px=search_px, min_contrast=min_contrast,
                                   inside_mask=region_mask)
        return Ring(pts[ok], nrm[ok], is_hole)

    return one(outer, False), [one(h, True) for h in holes]
