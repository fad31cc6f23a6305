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

A part's outline (:func:`refine_outline`, what :func:`subpixel_rings` uses) may show several steps
along one normal: the part's edge, a cast shadow's edge beyond it, a visible wall's foot, a hole's
far wall. There the log-chromaticity (:func:`log_chromaticity`) tells where the material ends (a
shadow keeps the background's chromaticity, a wall the part's), and the sharp luminance step at that
place is the edge, located by the half level between its own neighbourhoods (:func:`_part_edges`);
where the photo's colour is at full resolution, on a channel blind to the background's colour
(:func:`_blind_half_levels`), so that a shadow sliver beyond the edge does not move it.

Points whose contrast is too low or whose edge lies at the end of the search window are flagged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["EDGE_BIAS_PX", "Ring", "colour_at_full_resolution", "edge_points_along", "edge_sigma_px",
           "is_crease_of_wall", "linear_channels", "linear_gray", "log_chromaticity", "longest_gap", "luminance",
           "normal_profiles", "part_colour_ends_inside", "refine_outline", "refine_ring", "ring_normals",
           "shadow_starts_inside", "smooth_along_ring", "step_inside_dark_band", "strongest_step_inside",
           "subpixel_rings", "trace_regions"]

_GAMMA = 2.2  # sRGB-like encoding assumed for 8-bit photos
_LUMA_BGR = np.array([0.0722, 0.7152, 0.2126])  # Rec. 709 luminance weights of linear B, G, R
#: standard uncertainty (px) of a located edge's systematic offset, the part that does not average out along
#: the edge (the blur's asymmetry, a shadow or a wall narrower than the blur beside it, the part's texture):
#: fitted on the measurement benchmark's default photos (seed 2026) so that the reported uncertainties of
#: hole diameters, widths and heights cover the errors there (``benchmarks/measure_bench.py``)
EDGE_BIAS_PX = 0.12
#: a point of a part's outline placed by colour more than this (px) farther from the material than the median
#: of its ring neighbours within ``COLOUR_RUN_HALF`` points is left out (see :func:`refine_outline`)
COLOUR_BEYOND_PX = 1.0
COLOUR_RUN_HALF = 12
#: the channel blind to the background's brightness is used where its weights' norm is at most this many
#: times the luminance weights' (see :func:`_blind_half_levels`)
MAX_BLIND_GAIN = 4.0
#: a photo's colour is taken to be at full resolution when its colour difference B - R varies from pixel
#: to pixel at least this many times as much as its luminance (see :func:`colour_at_full_resolution`)
FULL_COLOUR_MIN_RATIO = 1.5


def colour_at_full_resolution(image: np.ndarray, *, crop_px: int = 512) -> bool:
    """Does the photo (H, W, 3) hold its colour at full resolution, pixel by pixel (PNG, TIFF, JPEG 4:4:4)?

    A JPEG usually stores colour at half resolution (4:2:0) and a camera may smooth it: colour then
    changes only over several pixels, and an edge located on a colour channel is blurred and shifted by
    its blocks. Measured on the central ``crop_px`` square: the median absolute difference between the
    colour difference B - R and its Gaussian blur (1 px), over the same for luminance, at least
    ``FULL_COLOUR_MIN_RATIO``. Sensor noise independent in each channel gives about 2 (the benchmark's
    PNG photos: 1.90-2.12); its JPEG photos (quality 75-95, 4:2:0) give at most 0.25. Real photos in
    ``../shared/data``: the JPEGs 0.05-0.07, PNGs from demosaiced colour cameras 0.5-1.3 (Middlebury
    temple, Open3D RGB-D, graffiti), so they keep luminance: a demosaiced camera's colour is smoother
    than its luminance, and a lens's lateral chromatic aberration can shift it by a fraction of a pixel
    (neither is in the renderer, so the threshold leaves them out). A noiseless or grey image gives False.
    """
    if image.ndim != 3 or image.shape[2] < 3:
        return False
    import cv2

    h, w = image.shape[:2]
    y0, x0 = max(0, (h - crop_px) // 2), max(0, (w - crop_px) // 2)
    crop = np.asarray(image[y0:y0 + crop_px, x0:x0 + crop_px, :3], dtype=np.float32)

    def detail(channel: np.ndarray) -> float:
        return float(np.median(np.abs(channel - cv2.GaussianBlur(channel, (0, 0), 1.0))))

    luma = detail(crop @ np.array([0.114, 0.587, 0.299], np.float32))
    return luma > 0.0 and detail(crop[..., 0] - crop[..., 2]) >= FULL_COLOUR_MIN_RATIO * luma


def _lut() -> np.ndarray:
    return ((np.arange(256, dtype=np.float64) / 255.0) ** _GAMMA).astype(np.float32)


def linear_channels(image: np.ndarray) -> np.ndarray:
    """(H, W[, C]) uint8 -> float32 linear light in [0, 1] (gamma 2.2 decoded)."""
    if image.dtype == np.uint8:
        import cv2

        return cv2.LUT(np.ascontiguousarray(image), _lut())  # the same values as _lut()[image], 2.5x faster
    scale = 65535.0 if image.dtype == np.uint16 else 1.0
    return ((image.astype(np.float32) / scale) ** _GAMMA).astype(np.float32)


def luminance(linear: np.ndarray) -> np.ndarray:
    """(H, W) luminance of a linear-light (H, W, 3) BGR image (float32, or float64 for float64); a (H, W) one
    is returned as it is."""
    import cv2

    if linear.ndim != 3:
        return linear
    if linear.dtype in (np.float32, np.float64):  # a third of the matrix product's time (5 ms at 3 MP)
        return cv2.transform(np.ascontiguousarray(linear), _LUMA_BGR[None, :].astype(linear.dtype))
    return linear @ _LUMA_BGR.astype(np.float32)


def linear_gray(image: np.ndarray) -> np.ndarray:
    """(H, W) float32 linear luminance (Rec. 709 weights on linear BGR)."""
    lin = linear_channels(image)
    if lin.ndim == 2:
        return lin
    return np.ascontiguousarray(0.0722 * lin[..., 0] + 0.7152 * lin[..., 1] + 0.2126 * lin[..., 2], dtype=np.float32)


def log_chromaticity(image: np.ndarray, *, blur_sigma_px: float = 1.0) -> np.ndarray | None:
    """(H, W, 2) float32 ``(log(B/G), log(R/G))`` of a BGR photo in linear light (None for grey images).

    A shadow or a light fading across the table scales the three linear channels alike, so this does not
    change where a part's shadow falls: it tells a part from the table in or out of the shadow. The linear
    image is blurred by ``blur_sigma_px`` first (a grey part and white paper differ by only ~0.05).
    """
    import cv2

    if image.ndim != 3 or image.shape[2] < 3:
        return None
    lin = linear_channels(image[..., :3])
    if blur_sigma_px > 0:
        lin = cv2.GaussianBlur(lin, (0, 0), blur_sigma_px)
    return np.ascontiguousarray(_log_chroma(lin), dtype=np.float32)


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


def resample_closed(points: np.ndarray, spacing: float) -> np.ndarray:
    """A closed ring (N, 2) resampled at about ``spacing`` along it (at least 8 points), from its first point."""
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


def ring_normals(points: np.ndarray, along: np.ndarray, smooth: float = 4.0, max_step_px: float = 4.0) -> np.ndarray:
    """(N, 2) unit normals of a closed ring of located edge points (N, 2) px, ~1 px apart, turned to the side
    of ``along`` (N, 2): from the ring smoothed over ``smooth`` points (Gaussian sigma).

    The normals the edge is searched along are the mask's, and the mask is the working image's (2-3 px
    staircase steps): they wobble by 10-15 degrees along a straight side. Located to a fraction of a
    pixel, the points give the side's own direction, except where the ring jumps (two points more than
    ``max_step_px`` apart within ``3 smooth`` points: a run of points found on a wall's crease beside
    others on its foot, points left out): there ``along`` is returned.
    """
    pts = np.asarray(points, dtype=np.float64)
    along = np.asarray(along, dtype=np.float64)
    fine = _normals(_smooth_closed(pts, smooth))
    fine *= np.where(np.sum(fine * along, axis=1) < 0.0, -1.0, 1.0)[:, None]
    jump = (np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1) > max_step_px).astype(np.float64)
    reach = math.ceil(3.0 * smooth)
    near_jump = smooth_along_ring(jump, reach) > 0.0 if len(pts) > 2 * reach + 1 else np.full(len(pts), jump.any())
    return np.where(near_jump[:, None], along, fine)


def normal_profiles(image: np.ndarray, points: np.ndarray, normals: np.ndarray, offsets: np.ndarray, *,
                    cubic: bool = False) -> np.ndarray:
    """Samples along each normal: (N, S) for an (H, W) image, (N, S, C) for (H, W, C); float64.

    Bilinear (``cv2.remap``; bicubic with ``cubic``) at ``points + offsets * normals``, the mean of three
    parallel lines 1 px apart (along the edge) to quiet the noise. Between pixels, bilinear samples of a
    blurred step are off by up to ~3 % of its contrast (its curvature); bicubic ones by far less.
    """
    import cv2

    img = np.ascontiguousarray(image)
    n, s = len(points), len(offsets)
    if n == 0 or s == 0:  # OpenCV refuses an empty map
        return np.zeros((n, s, *img.shape[2:]))
    tangent = np.column_stack([-normals[:, 1], normals[:, 0]])
    # the three lines' maps stacked (3 N rows) for one remap: OpenCV samples each map entry on its own, so
    # this is the same as three calls, with a third of numpy's per-call overhead (22 calls per photo)
    base = points[None] + np.array([-1.0, 0.0, 1.0])[:, None, None] * tangent[None]  # (3, N, 2)
    xy = base[:, :, None, :] + offsets[None, None, :, None] * normals[None, :, None, :]  # (3, N, S, 2)
    mx = np.ascontiguousarray(xy[..., 0].reshape(3 * n, s), dtype=np.float32)
    my = np.ascontiguousarray(xy[..., 1].reshape(3 * n, s), dtype=np.float32)
    sample = cv2.remap(img, mx, my, interpolation=cv2.INTER_CUBIC if cubic else cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_REPLICATE)
    lines = sample.reshape(3, n, s, *img.shape[2:]).astype(np.float64)
    return (lines[0] + lines[1] + lines[2]) / 3.0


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


def smooth_along_ring(values: np.ndarray, half: int) -> np.ndarray:
    """Running mean over ``±half`` neighbouring rows of a closed ring's (N, ...) per-point values."""
    n = len(values)
    if half <= 0 or n < 2 * half + 1:
        return values
    padded = np.concatenate([values[-half:], values, values[:half]])
    cs = np.cumsum(np.concatenate([np.zeros((1, *values.shape[1:])), padded]), axis=0)
    return (cs[2 * half + 1:] - cs[:-2 * half - 1]) / (2 * half + 1)


def _log_chroma(bgr: np.ndarray) -> np.ndarray:
    """(..., 3) linear BGR -> (..., 2) ``(log(B/G), log(R/G))``."""
    eps = 2e-3  # keeps the ratios of nearly black pixels (marker ink) finite and quiet
    g = bgr[..., 1] + eps
    return np.stack([np.log((bgr[..., 0] + eps) / g), np.log((bgr[..., 2] + eps) / g)], axis=-1)


def _material_axis(colour_profiles: np.ndarray, plateau: int, smooth: int = 4
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The chromaticity along linear BGR profiles (N, S, 3), inside -> outside, on the material's axis.

    The profiles are averaged over ``±smooth`` ring neighbours first. Returns ``(chroma (N, S, 2), c_in
    (N, 2), dc (N, 2), informative (N,), averaged (N, S, 3))``: the log-chromaticity, the inner plateau's
    (the part's material) and the difference outer - inner plateau (the background's, lit or in shadow: a
    shadow keeps its chromaticity), and the averaged profiles. A row is informative where the plateaus
    differ by more than 5 sigma of the noise of that difference (from the median absolute difference
    between the raw plateaus of ring points ``2 smooth + 1`` apart), and by at least 0.01.
    """
    averaged = smooth_along_ring(colour_profiles, smooth)
    chroma = _log_chroma(averaged)
    c_in = chroma[:, :plateau].mean(axis=1)
    dc = chroma[:, -plateau:].mean(axis=1) - c_in
    ends = colour_profiles[:, -plateau:].mean(axis=1), colour_profiles[:, :plateau].mean(axis=1)
    raw = _log_chroma(ends[0]) - _log_chroma(ends[1])
    gap = 2 * smooth + 1
    sigma = 0.0
    if len(raw) > 2 * gap:
        diff = np.linalg.norm(raw - np.roll(raw, gap, axis=0), axis=1)
        sigma = 1.4826 * float(np.median(diff)) / math.sqrt(2.0) / math.sqrt(gap)
    informative = np.linalg.norm(dc, axis=1) > max(0.01, 5.0 * sigma)
    return chroma, c_in, dc, informative, averaged


def _nearest_crossing(u: np.ndarray, level: float, centre: np.ndarray) -> np.ndarray:
    """Per row, the sub-sample index where ``u`` crosses ``level`` nearest to ``centre`` (N,) (NaN if never)."""
    n, s = u.shape
    d = u - level
    cross = np.signbit(d[:, :-1]) != np.signbit(d[:, 1:])
    j = np.arange(s - 1)[None, :]
    score = np.where(cross, np.abs(j + 0.5 - centre[:, None]), np.inf)
    jj = np.argmin(score, axis=1)
    rows = np.arange(n)
    d0, d1 = d[rows, jj], d[rows, jj + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(d1 != d0, d0 / (d0 - d1), 0.5)
    return np.where(np.isfinite(score[rows, jj]), jj + frac, np.nan)


def _steps(profile: np.ndarray, step: float, min_contrast: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sharp steps of each profile row (N, S): ``(row, index, contrast)`` per step, rows ascending.

    A step is a local maximum of the slope magnitude (derivative over 1 px) whose rise over ±1.5 px is at
    least ``min_contrast`` and at least a tenth of the row's largest such rise (a part's edge next to its
    shadow can be a tenth of the shadow's own); noise gives low peaks.
    """
    n, s = profile.shape
    k = max(1, round(0.5 / step))
    m = max(k + 1, round(1.5 / step))
    ad = np.zeros_like(profile)
    ad[:, k:s - k] = np.abs(profile[:, 2 * k:] - profile[:, :s - 2 * k])
    rise = np.zeros_like(profile)
    rise[:, m:s - m] = profile[:, 2 * m:] - profile[:, :s - 2 * m]
    peak = np.zeros((n, s), bool)
    peak[:, 1:-1] = (ad[:, 1:-1] >= ad[:, :-2]) & (ad[:, 1:-1] > ad[:, 2:])
    strong = np.abs(rise)
    peak &= strong >= np.maximum(min_contrast, 0.1 * strong.max(axis=1, keepdims=True))
    rows, idx = np.nonzero(peak)
    return rows, idx, rise[rows, idx]


def _half_level(profile: np.ndarray, rows: np.ndarray, idx: np.ndarray, half: np.ndarray, stretch: int = 2
                ) -> np.ndarray:
    """Sub-sample index where each step (``rows``, peak ``idx``) crosses the mean of its two levels (NaN if none).

    The levels are the profile's means over ``stretch + 1`` samples reaching outwards from ``half``
    samples before and after the peak (the noise of single samples would move the crossing); the
    crossing is searched within ``±half`` and nearest to the peak.
    """
    s = profile.shape[1]
    lo = np.clip(idx - half, 0, s - 1)
    hi = np.clip(idx + half, 0, s - 1)
    reach = np.arange(stretch + 1)[None, :]
    level_lo = profile[rows[:, None], np.clip(lo[:, None] - reach, 0, s - 1)].mean(axis=1)
    level_hi = profile[rows[:, None], np.clip(hi[:, None] + reach, 0, s - 1)].mean(axis=1)
    d = profile[rows] - 0.5 * (level_lo + level_hi)[:, None]
    cross = np.signbit(d[:, :-1]) != np.signbit(d[:, 1:])
    j = np.arange(s - 1)[None, :]
    inside = (j >= lo[:, None]) & (j < hi[:, None])
    score = np.where(cross & inside, np.abs(j + 0.5 - idx[:, None]), np.inf)
    jj = np.argmin(score, axis=1)
    k = np.arange(len(rows))
    d0, d1 = d[k, jj], d[k, jj + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(d1 != d0, d0 / (d0 - d1), 0.5)
    return np.where(np.isfinite(score[k, jj]), jj + frac, np.nan)


def _part_edges(profile: np.ndarray, offsets: np.ndarray, min_contrast: float, *,
                colour_profiles: np.ndarray | None = None, min_share: float = 0.15, reach_px: float = 2.5,
                full_colour: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The part's edge on each luminance profile (N, S), inside -> outside: ``(shift (N,) px, NaN where none,
    by_colour (N,) bool)``.

    Several sharp steps can lie on one profile: the part's edge, a cast shadow's edge beyond it, the foot
    of a visible wall, a hole's far wall. Each step is located at the half level between the profile
    ``reach_px`` before and after it, or half-way to the neighbouring steps where they are closer (never
    under 1 px). With the linear colour profiles (N, S, 3), where the chromaticity tells the material
    from the background (:func:`_material_axis`), each step's change of chromaticity between those two
    places is projected on the material -> background axis: the part's edge carries the change (share
    ~1), a shadow's edge keeps the background's chromaticity and a wall's or a texture's the part's
    (share ~0). The step with the largest share, if at least ``min_share``, is the edge; where none is,
    the edge is where the chromaticity itself passes half-way (a part about as bright as its own
    shadow); ``by_colour`` flags those rows. That place is only as sharp as the photo's colour: a JPEG
    stores colour at half resolution in 16 px blocks, and on dark material the colour can end pixels
    away from the luminance edge (see :func:`asbuilt.profile.rectify.outline_to_mm`). Elsewhere (grey on grey) the edge
    is the step nearest the window's centre (the mask). With ``full_colour`` (the photo's colour is at
    full resolution, :func:`colour_at_full_resolution`) a step between two colours is located on a
    channel blind to the outer one (:func:`_blind_half_levels`) instead of luminance.
    """
    n, s = profile.shape
    step = float(offsets[1] - offsets[0])
    centre = float(np.argmin(np.abs(offsets)))
    rows, idx, _ = _steps(profile, step, min_contrast)
    shift = np.full(n, np.nan)
    by_colour = np.zeros(n, bool)
    informative = np.zeros(n, bool)
    if colour_profiles is not None:
        plateau = max(2, round(1.5 / step))
        chroma, c_in, dc, informative, averaged = _material_axis(colour_profiles, plateau, smooth=8)
    if rows.size:
        # half-way to the neighbouring steps of the same row (rows ascending, indices ascending within one)
        before = np.where((np.arange(len(rows)) > 0) & (np.roll(rows, 1) == rows), idx - np.roll(idx, 1), s)
        after = np.where((np.arange(len(rows)) < len(rows) - 1) & (np.roll(rows, -1) == rows),
                         np.roll(idx, -1) - idx, s)
        half = np.clip(np.minimum(before, after) // 2, round(1.0 / step), round(reach_px / step))
        score = -np.abs(idx - centre)  # grey on grey: the step nearest the mask's boundary
        if colour_profiles is not None:
            # chromaticity in the middle of the flat stretches either side (JPEG blurs and blocks it)
            lo = np.clip(idx - np.minimum(before // 2, round(reach_px / step)), 0, s - 1)
            hi = np.clip(idx + np.minimum(after // 2, round(reach_px / step)), 0, s - 1)
            change = chroma[rows, hi] - chroma[rows, lo]
            share = np.einsum("kc,kc->k", change, dc[rows]) / np.maximum(np.sum(dc[rows] ** 2, axis=1), 1e-12)
            use = informative[rows]
            score = np.where(use, np.where(share >= min_share, share, -np.inf), score)
        best = np.full(n, -np.inf)
        np.maximum.at(best, rows, score)
        pick = np.flatnonzero(np.isfinite(score) & (score == best[rows]))
        _, first = np.unique(rows[pick], return_index=True)
        pick = pick[first]
        stretch = max(1, round(0.5 / step))
        if colour_profiles is not None and full_colour:
            pos = _blind_half_levels(profile, colour_profiles, averaged, rows[pick], idx[pick], half[pick],
                                     stretch, plateau, informative)
        else:
            pos = _half_level(profile, rows[pick], idx[pick], half[pick], stretch=stretch)
        shift[rows[pick]] = offsets[0] + pos * step
    if colour_profiles is not None:
        left = np.flatnonzero(np.isnan(shift) & informative)
        if left.size:
            u = np.einsum("nsc,nc->ns", chroma[left] - c_in[left, None, :], dc[left])
            u /= np.maximum(np.sum(dc[left] ** 2, axis=1), 1e-12)[:, None]
            shift[left] = offsets[0] + _nearest_crossing(u, 0.5, np.full(left.size, centre)) * step
            by_colour[left] = np.isfinite(shift[left])
    return shift, by_colour


def _blind_channel(part: np.ndarray, background: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row, the weights ``w`` (K, 3) with ``w · background = 0`` and ``w · (part - background) = luma ·
    (part - background)`` for linear colours (K, 3), and their norm over the luminance weights' (K,)
    (NaN where the two colours are alike)."""
    across = part - background
    across = across / np.maximum(np.linalg.norm(across, axis=1, keepdims=True), 1e-12)
    # the background's colour apart from the part's difference to it: the one direction left to cancel it in
    q = background - np.sum(background * across, axis=1, keepdims=True) * across
    with np.errstate(divide="ignore", invalid="ignore"):
        w = _LUMA_BGR[None, :] - (background @ _LUMA_BGR / np.sum(q * background, axis=1))[:, None] * q
    return w, np.linalg.norm(w, axis=1) / np.linalg.norm(_LUMA_BGR)


def _blind_half_levels(profile: np.ndarray, colour_profiles: np.ndarray, smooth: np.ndarray, rows: np.ndarray,
                       idx: np.ndarray, half: np.ndarray, stretch: int, plateau: int, informative: np.ndarray
                       ) -> np.ndarray:
    """Sub-sample positions (K,) of the chosen steps (``rows``, peaks ``idx``, levels ``half`` samples away
    over ``stretch + 1`` samples, as :func:`_half_level` takes them) of the luminance profiles (N, S),
    located on a channel blind to the colour beyond each step where it can be.

    Beyond a part's edge lies the background (the table), lit or in shadow: its brightness changes, not its
    colour. A shadow sliver beside a hidden wall, under a pixel wide, is no step of its own once blurred:
    it darkens the luminance just outside the edge and moves its half level inwards by ~0.45 px (benchmark
    photo 3030/6, two lights: height -0.19 %). The channel ``w`` with ``w · outer = 0`` and ``w · (inner -
    outer) = luma · (inner - outer)`` (:func:`_blind_channel`) does not see the outer colour's brightness at
    all and sees the step as luminance does. ``inner`` and ``outer`` are the linear colours at the step's
    two levels on ``smooth``, the colour profiles (N, S, 3) averaged over ``±8`` ring neighbours.

    How far ``w`` can be trusted depends on how different the two colours are: its gain (norm over the
    luminance weights') multiplies the noise. Rows keep luminance where the gain is over ``MAX_BLIND_GAIN``
    for ``inner``/``outer`` or for the profile's end plateaus (``plateau`` samples: the part and the
    background; in grey scenes the two levels of a step can differ in colour by noise alone: 8080/10,
    +0.03 -> +0.18 % without this test), or where the row is not ``informative`` (:func:`_material_axis`).
    """
    s = profile.shape[1]
    reach = np.arange(stretch + 1)[None, :]
    inner = smooth[rows[:, None], np.clip((idx - half)[:, None] - reach, 0, s - 1)].mean(axis=1)
    outer = smooth[rows[:, None], np.clip((idx + half)[:, None] + reach, 0, s - 1)].mean(axis=1)
    w, gain = _blind_channel(inner, outer)
    _, scene_gain = _blind_channel(smooth[rows, :plateau].mean(axis=1), smooth[rows, -plateau:].mean(axis=1))
    with np.errstate(invalid="ignore"):  # NaN gains (colours alike) fail
        use = informative[rows] & (np.maximum(gain, scene_gain) <= MAX_BLIND_GAIN)
    located = profile.copy()
    located[rows[use]] = np.einsum("ksc,kc->ks", colour_profiles[rows[use]], w[use])
    return _half_level(located, rows, idx, half, stretch=stretch)


def _running_median(shift: np.ndarray, ok: np.ndarray, half: int) -> np.ndarray:
    """(N,) median of the ``ok`` shifts among each point's ``±half`` ring neighbours (itself included);
    NaN where at most ``half`` of them are ``ok``."""
    n = len(shift)
    idx = (np.arange(n)[:, None] + np.arange(-half, half + 1)[None, :]) % n
    window = np.where(ok[idx], shift[idx], np.nan)
    enough = np.isfinite(window).sum(axis=1) > half
    med = np.full(n, np.nan)
    if enough.any():
        med[enough] = np.nanmedian(window[enough], axis=1)
    return med


def _consistent(shift: np.ndarray, ok: np.ndarray, half: int = 4, tol_px: float = 0.6) -> np.ndarray:
    """Points whose shift agrees with the running median of ``±half`` ring neighbours (a step chosen
    differently from its neighbours', e.g. a shadow's edge among the part's, is an outlier)."""
    if len(shift) < 2 * half + 1:
        return ok.copy()
    med = _running_median(shift, ok, half)
    return ok & np.isfinite(med) & (np.abs(shift - np.nan_to_num(med)) <= tol_px)


def _luminance_steps(linear: np.ndarray, points: np.ndarray, normals: np.ndarray, offsets: np.ndarray
                     ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Luminance profiles (N, S) of linear light (H, W, 3) or (H, W) along the normals at ``offsets``
    (px, 0.25 apart), and their sharp steps (:func:`_steps`: rows, indices, contrasts)."""
    lum = luminance(linear)
    prof = normal_profiles(np.asarray(lum, dtype=np.float32), points, normals, offsets)
    return prof, _steps(prof, float(offsets[1] - offsets[0]), 0.01)


def step_inside_dark_band(linear: np.ndarray, points: np.ndarray, normals: np.ndarray, *, reach_px: float = 4.5,
                          darker: float = 0.1) -> np.ndarray:
    """Edge points (N, 2) moved in onto a sharp step up to ``reach_px`` inside them, across a dark band.

    Where a profile (inside -> outside) shows, inside the step found, another sharp step with at least a
    fifth of the strongest one's contrast, and the band between them is darker than the level beyond the
    step found by more than ``darker`` (a shadow on the table beside a part whose wall is hidden), the
    inner step is located at the half level between its own neighbourhoods and the point moved onto it;
    other points are returned unchanged. ``linear``: (H, W, 3) or (H, W) linear light.
    """
    step = 0.25
    offsets = np.arange(-reach_px, 2.5 + 1e-9, step)
    prof, (rows, idx, rise) = _luminance_steps(linear, points, normals, offsets)
    out = np.array(points, dtype=np.float64)
    centre = int(np.argmin(np.abs(offsets)))
    strongest = np.zeros(len(out))
    np.maximum.at(strongest, rows, np.abs(rise))
    cand = (np.abs(rise) >= 0.2 * strongest[rows]) & (idx < centre - round(0.75 / step))
    rows, idx = rows[cand], idx[cand]
    if rows.size == 0:
        return out
    first = np.concatenate([[True], rows[1:] != rows[:-1]])  # the innermost of each row (indices ascend)
    rows, idx = rows[first], idx[first]
    # the band from 0.75 px past the inner step to 0.5 px before the step found; the level beyond 1.5 px
    csum = np.concatenate([np.zeros((len(out), 1)), np.cumsum(prof, axis=1)], axis=1)
    lo = np.minimum(idx + round(0.75 / step), centre - round(0.5 / step))
    hi = centre - round(0.5 / step) + 1
    band = (csum[rows, hi] - csum[rows, lo]) / (hi - lo)
    beyond = prof[rows, centre + round(1.5 / step):].mean(axis=1)
    pos = _half_level(prof, rows, idx, np.full(len(rows), round(1.0 / step)), stretch=round(0.5 / step))
    move = (band < (1.0 - darker) * beyond) & np.isfinite(pos)
    out[rows[move]] += (offsets[0] + pos[move] * step)[:, None] * np.asarray(normals, dtype=np.float64)[rows[move]]
    return out


def _change_across(profiles: np.ndarray, half: int) -> np.ndarray:
    """(N, S) ``|profile[s + half] - profile[s - half]|`` of each row (the change of brightness across a
    sample), 0 within ``half`` samples of the ends."""
    change = np.zeros_like(profiles)
    change[:, half:-half] = np.abs(profiles[:, 2 * half:] - profiles[:, :-2 * half])
    return change


def is_crease_of_wall(linear: np.ndarray, points: np.ndarray, normals: np.ndarray, wall_px: np.ndarray, *,
                      tol_px: float = 1.0, foot_share: float = 0.3, crease_share: float = 0.25,
                      wall_colour_share: float = 0.45, min_sin: float = 0.1) -> np.ndarray:
    """(N,) bool: the edge point (N, 2) px beside a wall in view ``wall_px`` (N,) wide along its outward
    normal is the wall's top edge (the crease), not its foot.

    A wall wider than the blur shows as two steps of brightness, the crease and the foot ``wall_px``
    beyond it, and either may be the step found. It is the crease where the luminance profile (inside
    -> outside; linear light (H, W, 3) or (H, W)) changes, over ±1.5 px, by at most ``crease_share`` of
    its largest such change within ``tol_px`` of ``wall_px`` inside the point (beside a foot, the
    crease), and either by at least ``foot_share`` of it within ``tol_px`` of ``wall_px`` outside it (the
    foot), or, a wall lit as brightly as the table showing no foot, the band beyond the point has the
    part's colour: unmixed as ``a x part + b x table`` (the part's colour taken 1.5-3 px further in than
    one wall inside the point, the table's from 1.5 px beyond one wall outside it), ``a / (a + b) >=
    wall_colour_share``, where the two colours are at least ``min_sin`` apart (sine of their angle).
    Measured on the benchmark's photos: the change one wall inside was 0.4-1.0 of the largest where the
    point was a foot, 0.01-0.2 where it was a crease; the band's part share 0.36-0.74 beside creases,
    0.03-0.30 beside feet (colours 0.27 apart).
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    wall = np.asarray(wall_px, dtype=np.float64).reshape(-1)
    if len(pts) == 0:
        return np.zeros(0, bool)
    step = 0.25
    m = round(1.5 / step)
    reach = float(wall.max()) + tol_px + 3.0 + m * step
    offsets = np.arange(-reach, reach + step / 2, step)
    if linear.ndim == 3:
        colour = normal_profiles(linear[..., :3], pts, normals, offsets)
        prof = colour @ _LUMA_BGR
    else:
        prof = normal_profiles(np.asarray(linear, dtype=np.float32), pts, normals, offsets)
    change = _change_across(prof, m)
    largest = np.maximum(change.max(axis=1), 1e-12)
    rel = offsets[None, :] - wall[:, None]  # (N, S): offset from the foot's place if the point is the crease
    foot = np.where(np.abs(rel) <= tol_px, change, 0.0).max(axis=1)
    crease = np.where(np.abs(offsets[None, :] + wall[:, None]) <= tol_px, change, 0.0).max(axis=1)
    beyond = foot >= foot_share * largest
    if linear.ndim == 3:
        def mean_over(mask: np.ndarray) -> np.ndarray:
            return np.einsum("ns,nsc->nc", mask, colour) / np.maximum(mask.sum(axis=1), 1)[:, None]

        part = mean_over(((offsets[None, :] + wall[:, None] <= -1.5)
                          & (offsets[None, :] + wall[:, None] >= -3.0)).astype(np.float64))
        table = mean_over((rel >= 1.5).astype(np.float64))
        band = mean_over(((offsets[None, :] >= 0.75) & (rel <= -0.75)).astype(np.float64))
        pp, pt, tt = (np.sum(a * b, axis=1) for a, b in ((part, part), (part, table), (table, table)))
        det = pp * tt - pt**2
        sin = np.sqrt(np.maximum(det, 0.0) / np.maximum(pp * tt, 1e-30))
        pb, tb = np.sum(part * band, axis=1), np.sum(table * band, axis=1)
        a = (tt * pb - pt * tb) / np.maximum(det, 1e-30)
        b = (pp * tb - pt * pb) / np.maximum(det, 1e-30)
        beyond |= (sin >= min_sin) & (a >= wall_colour_share * np.maximum(a + b, 1e-12))
    return (crease <= crease_share * largest) & beyond


def strongest_step_inside(linear: np.ndarray, points: np.ndarray, normals: np.ndarray, wall_px: np.ndarray, *,
                          extra_px: float = 8.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The strongest change of brightness inside each edge point (N, 2) px beside a wall ``wall_px`` (N,) wide.

    The change at an offset is the luminance difference (linear light (H, W, 3) or (H, W)) between 1.5 px
    beyond and 1.5 px before it along the outward normal; it is searched from 1.5 px to ``wall_px +
    extra_px`` inside the point. Beside a wall in view this is the wall's crease (the top face and the
    wall are lit differently) one wall inside the foot.

    Returns
    -------
    offset : (N,) float64
        Where that change crosses the half level between its sides (px along the normal, negative: inside).
    change : (N,) float64
        Its size.
    own : (N,) float64
        The largest change within 0.75 px of the point itself.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    wall = np.asarray(wall_px, dtype=np.float64).reshape(-1)
    if len(pts) == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    step = 0.25
    m = round(1.5 / step)
    offsets = np.arange(-(float(wall.max()) + extra_px + 1.5), 3.0 + step / 2, step)
    lum = luminance(linear)
    prof = normal_profiles(np.asarray(lum, dtype=np.float32), pts, normals, offsets)
    change = _change_across(prof, m)
    searched = (offsets[None, :] <= -1.5) & (offsets[None, :] >= -(wall[:, None] + extra_px))
    inside = np.where(searched, change, -1.0)
    rows = np.arange(len(pts))
    peak = np.argmax(inside, axis=1)
    pos = _half_level(prof, rows, peak, np.full(len(pts), m), stretch=2)
    offset = np.where(np.isfinite(pos), offsets[0] + pos * step, offsets[peak])
    own = np.where(np.abs(offsets)[None, :] <= 0.75, change, 0.0).max(axis=1)
    return offset, inside[rows, peak], own


def shadow_starts_inside(linear: np.ndarray, points: np.ndarray, normals: np.ndarray, *, reach_px: float = 8.0,
                         min_drop: float = 0.15) -> np.ndarray:
    """Edge points (N, 2) moved in onto a sharp fall of brightness up to ``reach_px`` inside them, where
    the luminance drops outwards there by at least ``min_drop`` of the level inside it (a shadow begins);
    other points are returned unchanged.

    For points placed where the chromaticity passes half-way (a part about as bright as its shadow), the
    part's edge cannot lie beyond the place where its own light ends: on a grey part beside its grey
    shadow on grey paper (a side light), JPEG-blurred and noisy colour in the shadow put those points
    4-15 px out into it (fresh benchmark photo 4040/17, +1.8 %). Where a shadow as dark as the part
    begins at the part's edge (a light beside the camera) no such fall exists and the points stay.
    ``linear``: (H, W, 3) or (H, W) linear light.
    """
    step = 0.25
    offsets = np.arange(-reach_px, 1.0 + 1e-9, step)
    prof, (rows, idx, rise) = _luminance_steps(linear, points, normals, offsets)
    out = np.array(points, dtype=np.float64)
    m = max(1, round(1.5 / step))
    inner = prof[rows, np.maximum(idx - m, 0)]
    cand = (rise < 0) & (-rise >= min_drop * np.maximum(inner, 1e-6))
    rows, idx = rows[cand], idx[cand]
    if rows.size == 0:
        return out
    last = np.concatenate([rows[1:] != rows[:-1], [True]])  # the outermost fall of each row (indices ascend)
    rows, idx = rows[last], idx[last]
    # the half level between the levels 2-2.5 px either side (a shadow wide enough to mislead the colour
    # is a plateau there)
    pos = _half_level(prof, rows, idx, np.full(len(rows), round(2.0 / step)), stretch=round(0.5 / step))
    ok = np.isfinite(pos)
    rows, pos = rows[ok], pos[ok]
    out[rows] += (offsets[0] + pos * step)[:, None] * np.asarray(normals, dtype=np.float64)[rows]
    return out


def _part_share(colour: np.ndarray, plateau: int) -> tuple[np.ndarray, np.ndarray]:
    """Unmix linear colour profiles (N, S, 3), inside -> outside, as ``alpha x part + beta x table``.

    The part's and the table's colours are the means of the first and last ``plateau`` samples. Returns
    ``alpha`` (N, S), the part's share (least squares per sample), and the sine of the angle between the
    two colours (N,), how well they are told apart.
    """
    part, table = colour[:, :plateau].mean(axis=1), colour[:, -plateau:].mean(axis=1)
    pp, pt, tt = np.sum(part * part, axis=1), np.sum(part * table, axis=1), np.sum(table * table, axis=1)
    det = pp * tt - pt**2
    sin = np.sqrt(np.maximum(det, 0.0) / np.maximum(pp * tt, 1e-30))
    alpha = (tt[:, None] * np.einsum("nsc,nc->ns", colour, part)
             - pt[:, None] * np.einsum("nsc,nc->ns", colour, table)) / np.maximum(det, 1e-30)[:, None]
    return alpha, sin


def _band_mean(values: np.ndarray, lo: np.ndarray, hi: int) -> np.ndarray:
    """Mean of each row of ``values`` (N, S) over samples ``lo`` (N,) to ``hi`` (inclusive; at least one)."""
    lo = np.minimum(lo, hi)
    csum = np.concatenate([np.zeros((len(values), 1)), np.cumsum(values, axis=1)], axis=1)
    k = np.arange(len(values))
    return (csum[k, hi + 1] - csum[k, lo]) / (hi + 1 - lo)


def part_colour_ends_inside(linear: np.ndarray, points: np.ndarray, normals: np.ndarray, *, reach_px: float = 4.5,
                            lead_px: float = 1.0, band_alpha: float = 0.3, darker: float = 0.1,
                            min_sin: float = 0.02) -> np.ndarray:
    """Edge points (N, 2) moved in to where the part's colour ends, when that is inside a shadow band.

    A shadow 1-4 px wide about as dark as the part (a light beside the camera) leaves no brightness step
    at the part's edge: the step found is the shadow's outer edge. The colours tell them apart: each
    sample of a profile (linear BGR, averaged over ±8 ring neighbours) is unmixed as ``alpha x part +
    beta x table`` (:func:`_part_share`; light adds linearly, so the blur leaves ``alpha`` a blurred step,
    and a shadow, the table's colour dimmed, changes only ``beta``). Where ``alpha`` passes 1/2 more than
    ``lead_px`` inside the step found, the band from 0.75 px past that crossing to 0.5 px before the step
    has ``alpha <= band_alpha`` (it is not the part) and is darker than the table beyond by more than
    ``darker`` (a shadow, not a light rim), the point moves onto the brightness step within 1 px of the
    crossing (at its half level: a shadow darker than the part has one) or else onto the crossing.
    Colours less than ``min_sin`` apart (sine of their angle; a grey part on white paper is ~0.05) are
    not unmixed. ``linear``: (H, W, 3) linear light; other points are returned unchanged.
    """
    out = np.array(points, dtype=np.float64)
    if linear.ndim != 3 or len(out) == 0:
        return out
    step = 0.25
    offsets = np.arange(-(reach_px + 3.0), 3.0 + 1e-9, step)
    centre = int(np.argmin(np.abs(offsets)))
    colour = smooth_along_ring(normal_profiles(linear[..., :3], out, normals, offsets), 8)
    plateau = round(1.5 / step)
    alpha, sin = _part_share(colour, plateau)
    cross = _nearest_crossing(alpha, 0.5, np.full(len(out), float(centre)))
    rows = np.flatnonzero((sin >= min_sin) & np.isfinite(cross) & (cross < centre - round(lead_px / step))
                          & (cross > plateau))
    if rows.size == 0:
        return out
    cross = cross[rows]
    lum = colour[rows] @ _LUMA_BGR
    lo = np.floor(cross).astype(np.int64) + round(0.75 / step)
    hi = centre - round(0.5 / step)
    beyond = lum[:, centre + plateau:].mean(axis=1)
    move = (_band_mean(alpha[rows], lo, hi) <= band_alpha) & (_band_mean(lum, lo, hi) < (1.0 - darker) * beyond)
    rows, cross, lum = rows[move], cross[move], lum[move]
    pos = cross.copy()
    srows, sidx, _ = _steps(lum, step, 0.01)
    order = np.lexsort((np.abs(sidx - cross[srows]), srows))  # per row, the step nearest the crossing first
    srows, sidx = srows[order], sidx[order]
    first = np.concatenate([[True], srows[1:] != srows[:-1]]) if srows.size else np.zeros(0, bool)
    near = first & (np.abs(sidx - cross[srows]) <= round(1.0 / step))
    srows, sidx = srows[near], sidx[near]
    level = _half_level(lum, srows, sidx, np.full(len(srows), round(1.0 / step)), stretch=round(0.5 / step))
    pos[srows[np.isfinite(level)]] = level[np.isfinite(level)]
    out[rows] += (offsets[0] + pos * step)[:, None] * np.asarray(normals, dtype=np.float64)[rows]
    return out


def _oriented_ring(contour_px: np.ndarray, spacing_px: float, smooth_px: float, inside_mask: np.ndarray | None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """A pixel contour smoothed (Gaussian ``smooth_px``), resampled at ``spacing_px`` and moved half a pixel
    outwards onto the region's edge: ``(points (M, 2), outward unit normals (M, 2))``."""
    c = np.asarray(contour_px, dtype=np.float64).reshape(-1, 2)
    sm = _smooth_closed(c, smooth_px)
    pts = resample_closed(sm, spacing_px)
    pts = _smooth_closed(pts, 1.0)
    nrm = _normals(pts)
    if inside_mask is not None:
        h, w = inside_mask.shape
        probe = np.rint(pts + 1.5 * nrm).astype(np.int64)
        probe[:, 0] = np.clip(probe[:, 0], 0, w - 1)
        probe[:, 1] = np.clip(probe[:, 1], 0, h - 1)
        if inside_mask[probe[:, 1], probe[:, 0]].mean() > 0.5:
            nrm = -nrm
    elif np.mean(np.sum((pts - pts.mean(axis=0)) * nrm, axis=1)) < 0:
        nrm = -nrm
    return pts + 0.5 * nrm, nrm  # boundary pixel centres lie half a pixel inside the region's edge


def refine_ring(channel: np.ndarray, contour_px: np.ndarray, *, outward_is_brighter: bool | None = None,
                search_px: float = 4.0, min_contrast: float = 0.01, spacing_px: float = 1.0,
                inside_mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move a closed pixel contour onto the one edge it follows (a sticker, a printed shape).

    The edge is the half-level crossing between the two ends of each profile (see the module notes),
    located twice; :func:`refine_outline` is the variant for a part's outline, with shadows and walls.

    Parameters
    ----------
    channel : (H, W) float32
        Linear intensity.
    contour_px : (N, 2) float64
        Boundary pixel centres of the region, in order (``cv2.findContours`` output), any orientation.
    outward_is_brighter : bool, optional
        Keep only the points whose edge has this polarity; None accepts either.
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
    pts, nrm = _oriented_ring(contour_px, spacing_px, 1.5, inside_mask)
    pts, ok, contrast = _crossing_twice(channel, pts, nrm, search_px=search_px, fine_px=3.0, margin_px=1.0,
                                        min_contrast=min_contrast)
    if outward_is_brighter is not None:
        ok &= (contrast > 0) == outward_is_brighter
    return pts, nrm, ok


def refine_outline(linear: np.ndarray, contour_px: np.ndarray, *, inside_mask: np.ndarray | None = None,
                   search_px: float = 6.0, min_contrast: float = 0.01, smooth_px: float = 1.5,
                   spacing_px: float = 1.0, colour_beyond_px: float | None = COLOUR_BEYOND_PX,
                   full_colour: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Move a part's (or a hole's) mask boundary onto the part's own edge, past shadows and walls.

    Each normal is sampled over ``±search_px`` (the mask's error) on the linear colour channels; the
    edge is chosen among the luminance profile's sharp steps by their change of chromaticity
    (:func:`_part_edges`). Points whose step disagrees with their 4 ring neighbours on either side are left
    out, and so are points placed by colour alone that lie more than ``colour_beyond_px`` farther from the
    material than the median of their ``COLOUR_RUN_HALF`` neighbours on either side: where a shadow is as
    bright as the part, the colour's half-way crossing can jump to another one outside, and a run of 1-3
    such points sets a side (11 points on fresh benchmark photo 6060/17: width +0.87 %, +0.22 % without
    them). Placed inside their neighbours they are kept: there they are the part's edge where the others
    took a shadow's. A feature standing out by over a pixel for fewer than ~12 points, seen by colour alone,
    is lost with them. :func:`subpixel_rings` does not apply this to holes (``colour_beyond_px=None``): on
    the holes of held-out benchmark seed 1212 it took a hole's right rim points and left the consensus
    circle another ring (diameter -0.019 -> +0.333 mm).

    Parameters
    ----------
    linear : (H, W, 3) or (H, W) float32
        Linear BGR (:func:`linear_channels`); a grey image gives the step nearest the mask.
    contour_px : (N, 2) float64
        Boundary pixel centres of the mask's region (``cv2.findContours``), any orientation.
    inside_mask : (H, W) bool, optional
        The material's mask (orients the normals away from the material).
    search_px, min_contrast
        Half-length of the profiles (px); smallest linear step that counts.
    smooth_px : float
        Gaussian smoothing (px along the contour) of the mask's boundary before its normals are taken:
        about the size of the mask's pixels when it was computed on a reduced image.
    colour_beyond_px : float or None
        How far (px) a point placed by colour may lie beyond its neighbours' median; None: any distance.
    full_colour : bool
        The photo's colour is at full resolution (:func:`colour_at_full_resolution`): steps between two
        colours are located on a channel blind to the background's brightness (see :func:`_part_edges`).

    Returns
    -------
    points : (M, 2) float64
        Edge points (px), ~``spacing_px`` apart.
    normals : (M, 2) float64
        Outward unit normals (away from the material).
    ok : (M,) bool
        A part's edge was found inside the window and agrees with its ring neighbours.
    by_colour : (M,) bool
        The edge is where the chromaticity passes half-way, no luminance step being the part's.
    """
    pts, nrm = _oriented_ring(contour_px, spacing_px, smooth_px, inside_mask)
    step = 0.25
    offsets = np.arange(-search_px, search_px + step / 2, step)
    if linear.ndim == 3:
        colour = normal_profiles(linear[..., :3], pts, nrm, offsets)
        gray = colour @ _LUMA_BGR
        shift, by_colour = _part_edges(gray, offsets, min_contrast, colour_profiles=colour, full_colour=full_colour)
    else:
        shift, by_colour = _part_edges(normal_profiles(linear, pts, nrm, offsets), offsets, min_contrast)
    ok = np.isfinite(shift) & (shift > offsets[0] + 1.0) & (shift < offsets[-1] - 1.0)
    ok &= _consistent(shift, ok)
    if colour_beyond_px is not None and by_colour.any() and len(shift) > 2 * COLOUR_RUN_HALF:
        # the colour's half-way crossing, slow and noisy beside a shadow as bright as the part, jumped outwards
        # (no median: NaN, the comparison is False and the point stays)
        ok &= ~(by_colour & (shift > _running_median(shift, ok, COLOUR_RUN_HALF) + colour_beyond_px))
    return pts + np.where(ok, shift, 0.0)[:, None] * nrm, nrm, ok, by_colour & ok


def edge_points_along(channel: np.ndarray, points: np.ndarray, normals: np.ndarray, *, search_px: float = 3.0,
                      min_contrast: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Move points onto the edge along given unit normals (two passes as :func:`refine_ring`); (points, ok)."""
    pts, ok, _ = _crossing_twice(channel, points, normals, search_px=search_px, fine_px=2.5, margin_px=0.75,
                                 min_contrast=min_contrast)
    return pts, ok


def _crossing_twice(channel: np.ndarray, points: np.ndarray, normals: np.ndarray, *, search_px: float,
                    fine_px: float, margin_px: float, min_contrast: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Half-level crossings along the normals, then again in a shorter window centred on the first.

    A first crossing must lie ``margin_px`` inside the ±``search_px`` window, the second within 1 px of
    the first. Returns the moved points (M, 2), ok (M,) bool and the second pass's signed contrast (M,).
    """
    step = 0.25
    plateau = max(2, round(1.0 / step))
    offsets = np.arange(-search_px, search_px + step / 2, step)
    shift, _, _ = _crossings(normal_profiles(channel, points, normals, offsets), offsets, plateau, min_contrast)
    ok = np.isfinite(shift) & (np.abs(np.nan_to_num(shift)) < search_px - margin_px)
    pts = points + np.where(ok, shift, 0.0)[:, None] * normals
    fine = min(search_px, fine_px)
    offsets2 = np.arange(-fine, fine + step / 2, step)
    shift2, contrast2, _ = _crossings(normal_profiles(channel, pts, normals, offsets2), offsets2, plateau, min_contrast)
    ok &= np.isfinite(shift2) & (np.abs(np.nan_to_num(shift2)) < 1.0)
    return pts + np.where(ok, shift2, 0.0)[:, None] * normals, ok, contrast2


def edge_sigma_px(channel: np.ndarray, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Blur of the edge at each point: the Gaussian sigma (px) whose step has the observed steepest slope."""
    step = 0.25
    offsets = np.arange(-4.0, 4.0 + step / 2, step)
    _, _, sigma = _crossings(normal_profiles(channel, points, normals, offsets), offsets, 4, 0.0)
    return sigma


@dataclass(frozen=True, slots=True)
class Ring:
    """One refined boundary: ``points_px (M, 2)``, outward ``normals (M, 2)``, ``is_hole``, and ``by_colour
    (M,) bool``: the points located by the chromaticity alone (:func:`refine_outline`)."""

    points_px: np.ndarray
    normals: np.ndarray
    is_hole: bool
    by_colour: np.ndarray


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


def longest_gap(ok: np.ndarray) -> float:
    """Share of a closed ring's samples ``ok (N,) bool`` in its longest circular run of ``False``."""
    ok = np.asarray(ok, bool)
    if ok.all():
        return 0.0
    if not ok.any():
        return 1.0
    bad = np.roll(~ok, -int(np.argmax(ok)))  # starts at a found sample: no run wraps around
    edges = np.diff(np.concatenate([[0], bad.astype(np.int8), [0]]))
    return float(np.max(np.flatnonzero(edges < 0) - np.flatnonzero(edges > 0))) / len(ok)


def subpixel_rings(linear: np.ndarray, region_mask: np.ndarray, outer: np.ndarray, holes: list[np.ndarray], *,
                   search_px: float = 6.0, min_contrast: float = 0.01, smooth_px: float = 1.5,
                   min_hole_edge_share: float = 0.4, max_hole_gap: float = 1.0 / 3.0, full_colour: bool = False
                   ) -> tuple[Ring, list[Ring]]:
    """Refine one region's outer contour and its holes (outward = away from the material) with
    :func:`refine_outline` on the linear image (H, W, 3); only the points where the part's edge was
    found are kept.

    ``full_colour`` (the photo's colour is at full resolution) applies to the outer contour only. On the
    holes of the 10 benchmark seeds' photos with full-resolution colour, the blind channel made the median
    diameter error worse (0.0158 -> 0.0185 mm over the 255 holes it changed) and biased them smaller (mean
    -0.006 -> -0.014 mm): a hole shows the table only through its opening, beside its own walls.

    A hole of the mask is a hole of the part only where a sharp edge closes around it: holes whose edge
    is found at under ``min_hole_edge_share`` of their samples, or that lack it over a run longer than
    ``max_hole_gap`` of their boundary (a shadow's or a reflection's patch, bounded by an edge on one side
    only), are dropped.
    """

    def one(contour: np.ndarray, is_hole: bool) -> tuple[Ring, np.ndarray]:
        pts, nrm, ok, by_colour = refine_outline(linear, contour, inside_mask=region_mask, search_px=search_px,
                                                 colour_beyond_px=None if is_hole else COLOUR_BEYOND_PX,
                                                 min_contrast=min_contrast, smooth_px=smooth_px,
                                                 full_colour=full_colour and not is_hole)
        return Ring(pts[ok], nrm[ok], is_hole, by_colour[ok]), ok

    rings = [one(h, True) for h in holes]
    kept = [ring for ring, ok in rings if ok.mean() >= min_hole_edge_share and longest_gap(ok) <= max_hole_gap]
    return one(outer, False)[0], kept
