"""Image masks: parts separated from a (textured) background by GrabCut seeded from the image itself.

No rectangle is drawn by hand. The seed is built from what is known to be background: a band along
the image border (parts must not touch it), the reference (markers, sticker, board) and, on a mat,
everything outside the markers. Everything works on the log-chromaticity (``log(B/G)``, ``log(R/G)``
in linear light), which a cast shadow or an uneven light leaves unchanged: the part's own shadow is
table, not part. The chromaticities of the background region give a robust model (k-means centres);
pixels far from every centre are "probably part", the rest "probably background", and ``cv2.grabCut``
refines that labelling with its colour models and graph cut on the chromaticity. GrabCut runs on a
reduced copy (about 0.5 MP), and only on the box around the probably-part pixels (plus a margin), for
speed — its background model is then the part's own surroundings rather than the whole table, which
also keeps shadowed paper seen through a hole from looking like part: the outline is located afterwards
to a fraction of a pixel at full resolution (:mod:`asbuilt.profile.outline`), so the mask only has to be
right to a few pixels. A hole whose opening is a few pixels of the reduced copy is looked for again at a
finer resolution around them (:func:`_open_small_seen_through`).

Photo quality is checked first (:func:`check_image_quality`): focus from the width of the strongest
edges, exposure from the share of clipped and of dark pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from asbuilt.errors import ImageQualityError, SegmentationError

__all__ = ["ImageQuality", "PartMask", "check_image_quality", "segment_parts"]


@dataclass(frozen=True, slots=True)
class ImageQuality:
    """``edge_sigma_px``: blur of the sharpest edges; ``clipped_pct``/``dark_pct`` of the pixels."""

    edge_sigma_px: float
    clipped_pct: float
    dark_pct: float

    def to_dict(self) -> dict[str, float]:
        return {"edge_sigma_px": self.edge_sigma_px, "clipped_pct": self.clipped_pct, "dark_pct": self.dark_pct}


def check_image_quality(image: np.ndarray, *, max_edge_sigma_px: float = 3.0, max_clipped_pct: float = 25.0,
                        max_dark_pct: float = 60.0, region: np.ndarray | None = None) -> ImageQuality:
    """Measure focus and exposure; raise :class:`ImageQualityError` when the photo cannot be measured.

    Focus: at the 0.3 % strongest gradients, the local contrast (max - min over 25 x 25 px) divided by
    the gradient gives the Gaussian blur sigma of a step edge, ``C / (g sqrt(2 pi))``; the median over
    those pixels is the photo's edge blur. A sharp photo reads ~1 px.
    """
    import cv2

    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    if gray.dtype != np.uint8:
        gray = cv2.convertScaleAbs(gray, alpha=255.0 / max(1.0, float(gray.max())))
    sel = np.ones(gray.shape, bool) if region is None else region
    brightest = cv2.max(cv2.max(image[..., 0], image[..., 1]), image[..., 2]) \
        if image.ndim == 3 and image.shape[-1] == 3 else image.reshape(*gray.shape, -1).max(axis=-1)
    clipped = float(100.0 * np.mean((brightest >= 254)[sel]))
    dark = float(100.0 * np.mean(gray[sel] <= 8))
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
    g = cv2.magnitude(gx, gy)
    kernel = np.ones((25, 25), np.uint8)
    contrast = cv2.subtract(cv2.dilate(gray, kernel), cv2.erode(gray, kernel))  # on uint8: exact, 5x faster
    strong = g >= _upper_quantile(g, 0.997)
    strong &= (contrast > 20) & sel
    if strong.sum() < 20:
        sigma = math.inf
    else:
        sigma = float(np.median(contrast[strong] / (g[strong] * math.sqrt(2.0 * math.pi))))
    quality = ImageQuality(sigma, clipped, dark)
    if clipped > max_clipped_pct:
        raise ImageQualityError(f"the photo is overexposed: {clipped:.0f} % of the pixels are clipped at white",
                                hint="lower the exposure or avoid direct glare")
    if dark > max_dark_pct:
        raise ImageQualityError(f"the photo is underexposed: {dark:.0f} % of the pixels are black",
                                hint="add light or raise the exposure")
    if not sigma <= max_edge_sigma_px:
        shown = "no sharp edge at all" if not math.isfinite(sigma) else f"edges blurred over ~{sigma:.1f} px (sigma)"
        raise ImageQualityError(f"the photo is out of focus or shaken: {shown}",
                                hint="focus on the part, hold the camera still (or use a tripod) and retake")
    return quality


def _upper_quantile(values: np.ndarray, q: float) -> float:
    """``np.quantile(values, q)`` (linear interpolation) for q near 1, without partitioning every value.

    The two order statistics it interpolates lie among the values above a bound taken from a strided
    sample, so only those (a few per cent) are partitioned; the result is the same number. Falls back to
    ``np.quantile`` when the bound is not low enough.
    """
    flat = values.reshape(-1)
    n = flat.size
    position = q * (n - 1)
    low = math.floor(position)
    sample = flat[:: max(1, n // 20_000)]
    bound = float(np.quantile(sample, max(0.0, 1.0 - 5.0 * (1.0 - q)))) if sample.size else -math.inf
    above = flat[flat >= bound]
    below = n - above.size
    if below > low or above.size < 2 or low + 1 >= n:
        return float(np.quantile(flat, q))
    rank = low - below
    pair = np.partition(above, [rank, rank + 1])[[rank, rank + 1]].astype(np.float64)
    return float(pair[0] + (position - low) * (pair[1] - pair[0]))


@dataclass(frozen=True, slots=True)
class PartMask:
    """One part in the photo: ``mask (H, W) bool`` (holes open), ``bbox_px (x, y, w, h)``, ``area_px``."""

    mask: np.ndarray
    bbox_px: tuple[int, int, int, int]
    area_px: int


def _polygon_mask(shape: tuple[int, int], polygons: tuple[np.ndarray, ...] | list[np.ndarray], scale: float
                  ) -> np.ndarray:
    import cv2

    out = np.zeros(shape, np.uint8)
    for poly in polygons:
        cv2.fillPoly(out, [np.rint(np.asarray(poly) * scale).astype(np.int32)], 1)
    return out.astype(bool)


def _seed(shape: tuple[int, int], full: tuple[int, int], exclude_px: tuple[np.ndarray, ...] | list[np.ndarray],
          region_px: np.ndarray | None, roi: tuple[int, int, int, int] | None
          ) -> tuple[np.ndarray, np.ndarray, int]:
    """``(sure_bg (h, w) bool, excluded (h, w) bool, band px)`` on the reduced image of ``shape`` (h, w)."""
    import cv2

    sh, sw = shape
    h, w = full
    sx, sy = sw / w, sh / h
    s = 0.5 * (sx + sy)
    band = max(2, int(0.01 * max(sh, sw)))
    sure_bg = np.zeros((sh, sw), bool)
    sure_bg[:band] = sure_bg[-band:] = True
    sure_bg[:, :band] = sure_bg[:, -band:] = True
    excluded = _polygon_mask((sh, sw), list(exclude_px), s)
    sure_bg |= excluded
    if region_px is not None:
        inside = _polygon_mask((sh, sw), [region_px], s)
        inside = cv2.erode(inside.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        sure_bg |= ~inside
    if roi is not None:
        x, y, rw, rh = roi
        if rw <= 0 or rh <= 0 or x >= w or y >= h or x + rw <= 0 or y + rh <= 0:
            from asbuilt.errors import InputError

            raise InputError(f"--roi {x},{y},{rw},{rh} lies outside the {w} x {h} photo")
        keep = np.zeros((sh, sw), bool)
        keep[max(0, int(y * sy)):math.ceil((y + rh) * sy), max(0, int(x * sx)):math.ceil((x + rw) * sx)] = True
        sure_bg |= ~keep
    return sure_bg, excluded, band


def _background_chroma(chroma: np.ndarray, ring: np.ndarray, band: int, rng: int, *, min_share: float = 0.1
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Background colours from the pixels ``ring`` (h, w) bool: ``(centres (K, C), spread (K,))``.

    k-means (up to 6 centres) on the log-chromaticity (h, w, 2) (or another colour image (h, w, C));
    clusters holding under ``min_share`` of the samples are dropped (a part reaching into the border
    band) unless they run along two sides of the image's border ``band`` px wide (a table's far edge).
    ``spread`` is each cluster's robust radius (median distance x 1.4826 x 1.18: the sigma of a 2-D
    Gaussian), at least 0.004 (quantisation).
    """
    import cv2

    sh, sw = ring.shape
    ys, xs = np.nonzero(ring)
    if len(ys) > 20000:
        pick = np.random.default_rng(rng).choice(len(ys), 20000, replace=False)
        ys, xs = ys[pick], xs[pick]
    samples = np.ascontiguousarray(chroma[ys, xs], dtype=np.float32)
    k = int(min(6, max(1, len(samples) // 50)))
    cv2.setRNGSeed(int(rng))
    _, labels_k, centres = cv2.kmeans(samples, k, None, (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 20, 1e-4),
                                      2, cv2.KMEANS_PP_CENTERS)
    labels_k = labels_k.ravel()
    share = np.bincount(labels_k, minlength=k) / len(samples)
    sides = np.stack([ys < band, ys >= sh - band, xs < band, xs >= sw - band])
    on_sides = np.array([[(sides[j] & (labels_k == c)).sum() >= max(5, 0.02 * sides[j].sum())
                          for j in range(4)] for c in range(k)]).sum(axis=1)
    keep = (share >= min_share) | ((on_sides >= 2) & (band > 0))
    if not keep.any():
        keep[:] = True
    spread = np.array([1.4826 * 1.18 * float(np.median(np.linalg.norm(samples[labels_k == c] - centres[c], axis=1)))
                       if np.any(labels_k == c) else 0.0 for c in range(k)])
    return centres[keep].astype(np.float64), np.maximum(spread[keep], 0.004)


def segment_parts(image: np.ndarray, *, exclude_px: tuple[np.ndarray, ...] | list[np.ndarray] = (),
                  region_px: np.ndarray | None = None, roi: tuple[int, int, int, int] | None = None,
                  keep_inside: tuple[np.ndarray, ...] | list[np.ndarray] = (), min_area_frac: float = 2e-4,
                  work_pixels: int = 500_000, iterations: int = 4, crop_margin: float = 0.05,
                  rng: int = 0) -> list[PartMask]:
    """Masks of the parts in a BGR photo, largest first.

    The segmentation works on the shadow-invariant log-chromaticity
    (:func:`asbuilt.profile.outline.log_chromaticity`, blurred 1.5 px on the reduced image):
    a cast shadow or a light fading across the table keeps the background's chromaticity, so it stays
    background. Pixels whose chromaticity lies far (> 6 spreads, at least 0.025) from every background
    colour are "probably part"; GrabCut refines the labelling on an image of the chromaticity (its colour
    models and graph cut).

    Parameters
    ----------
    image : (H, W, 3) uint8
    exclude_px : polygons (K, 2) px
        Never part (markers, the reference sticker): background seed.
    region_px : (K, 2) px, optional
        Parts lie inside this polygon (the mat inside its markers); outside is background.
    roi : (x, y, w, h), optional
        The user's region of interest; outside is background.
    keep_inside : polygons (K, 2) px
        Areas that belong to a part when they lie inside one (a sticker on the part's face): filled.
    min_area_frac : float
        Smaller blobs (share of the image) are noise.
    work_pixels : int
        GrabCut works on a copy of about this many pixels.
    iterations : int
        GrabCut iterations.
    crop_margin : float
        GrabCut works on the bounding box of the probably-part pixels (those in areas at least 3 px thick,
        see :func:`_grabcut_box`) grown by this share of the reduced image's longer side (its background
        colour model is then the part's surroundings).
    rng : int
        Seed of OpenCV's k-means and GrabCut initialisation (deterministic results).

    Raises
    ------
    SegmentationError
        Nothing separates from the background, or a part touches the image border.
    """
    import cv2

    h, w = image.shape[:2]
    scale = min(1.0, math.sqrt(work_pixels / float(h * w)))
    small = cv2.resize(image, (max(8, round(w * scale)), max(8, round(h * scale))), interpolation=cv2.INTER_AREA) \
        if scale < 1.0 else image.copy()
    sh, sw = small.shape[:2]
    s = 0.5 * (sw / w + sh / h)
    sure_bg, excluded, band = _seed((sh, sw), (h, w), exclude_px, region_px, roi)
    candidates = ~sure_bg
    if candidates.sum() < 16:
        raise SegmentationError("no image area is left to look for a part in", hint="check --roi and the reference")
    from asbuilt.profile.outline import log_chromaticity

    chroma = log_chromaticity(small, blur_sigma_px=1.5) if small.ndim == 3 else None
    if chroma is None:
        raise SegmentationError("the part segmentation needs a colour photo", hint="use a colour image")
    # background model: the background region next to the candidate area (the mat's paper, the table)
    ring = cv2.dilate(candidates.astype(np.uint8), np.ones((31, 31), np.uint8)).astype(bool) & sure_bg & ~excluded
    if ring.sum() < 50:
        ring = sure_bg & ~excluded
    centres, spread = _background_chroma(chroma, ring, band, rng)
    # the paper around the markers (their quiet zone, reaching into the region) is background too
    markers = [p for p in exclude_px if not any(p is q for q in keep_inside)]
    if markers:
        marked = _polygon_mask((sh, sw), markers, s)
        margin = cv2.dilate(marked.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool) & ~marked
        if margin.sum() >= 50:
            more, more_spread = _background_chroma(chroma, margin, 0, rng, min_share=0.2)
            centres, spread = np.vstack([centres, more]), np.concatenate([spread, more_spread])
    dist, dist_abs = _nearest(chroma, centres, spread)
    probable_fg = candidates & (dist > 6.0) & (dist_abs > 0.025)
    lab_fg = _lab_candidates(small, candidates, ring, band, rng)
    # a part of the background's own chromaticity (grey on white): only colour and brightness tell it apart
    by_colour = bool(probable_fg.sum() >= 0.25 * (probable_fg | lab_fg).sum())
    if not by_colour:
        probable_fg = lab_fg
    if probable_fg.sum() < max(16, min_area_frac * sh * sw):
        raise SegmentationError("no part stands out from the background",
                                hint="use a plain background that contrasts with the part, or give --roi x,y,w,h")
    gc = np.full((sh, sw), cv2.GC_PR_BGD, np.uint8)
    gc[probable_fg] = cv2.GC_PR_FGD
    core = cv2.erode(probable_fg.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    gc[core] = cv2.GC_FGD
    gc[sure_bg] = cv2.GC_BGD
    # GrabCut only around the probable part: beyond the margin it could only label specks, which are dropped
    y0, y1, x0, x1 = _grabcut_box(probable_fg, max(band + 2, round(crop_margin * max(sh, sw))))
    box = (slice(y0, y1), slice(x0, x1))
    gc_image = _grabcut_image(chroma[box], excluded[box], np.median(chroma[ring], axis=0)) if by_colour \
        else np.ascontiguousarray(small[box])
    gc_crop = np.ascontiguousarray(gc[box])
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.setRNGSeed(int(rng))
    cv2.grabCut(gc_image, gc_crop, None, bgd, fgd, iterations, cv2.GC_INIT_WITH_MASK)  # type: ignore[call-overload]
    fg = np.zeros((sh, sw), np.uint8)
    fg[y0:y1, x0:x1] = (gc_crop == cv2.GC_FGD) | (gc_crop == cv2.GC_PR_FGD)
    if by_colour:
        # what GrabCut smoothed over but has the background's chromaticity is the table seen through a hole
        # (lit or in the hole's shadow): open it again
        fg[_seen_through(fg, chroma, dist, dist_abs, centres, _brightness(small))] = 0
    fg = cv2.morphologyEx(fg, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    fg = cv2.morphologyEx(fg, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    full = cv2.resize(fg.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR) >= 0.5 if scale < 1.0 \
        else fg.astype(bool)
    min_hole_px = max(30, int(4e-5 * h * w))
    rescued = None
    if by_colour and scale < 1.0:
        full, rescued = _open_small_seen_through(image, full, fg, dist, dist_abs, centres, spread, scale, min_hole_px)
    if keep_inside:
        full |= _filled_inside(full, keep_inside)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(full.astype(np.uint8), connectivity=8)
    min_area = max(64, int(min_area_frac * h * w))
    excl_full = _polygon_mask((h, w), list(exclude_px), 1.0)
    parts = []
    for lab_id in range(1, count):
        area = int(stats[lab_id, cv2.CC_STAT_AREA])
        if area < min_area:
            continue
        m = labels == lab_id
        if excl_full.any() and (m & excl_full).sum() > 0.5 * area:
            continue  # the reference itself
        x, y, bw, bh = (int(v) for v in stats[lab_id, :4])
        edge = math.ceil((band + 1) / s) + 1
        if x <= edge or y <= edge or x + bw >= w - edge or y + bh >= h - edge:
            raise SegmentationError(
                f"a part touches the image border (at x={x}..{x + bw}, y={y}..{y + bh}): it may be cut off",
                hint="move the camera back or the part towards the centre so that it is wholly in view",
            )
        parts.append(PartMask(_fill_small_holes(m, min_hole_px, (x, y, bw, bh), keep=rescued), (x, y, bw, bh), area))
    if not parts:
        raise SegmentationError("nothing could be separated from the background as a part",
                                hint="use a background that contrasts with the part, or give --roi x,y,w,h")
    parts.sort(key=lambda p: -p.area_px)
    return parts


#: a pixel inside a part's outline whose chromaticity is at least this many times closer to a background
#: colour than to the part's is the table seen through a hole
SEEN_THROUGH_RATIO = 0.25
#: ... and a region of such pixels is the table only when its mean chromaticity lies this many of the part's
#: own median deviations from the part's median colour
PART_SCATTERS = 10.0
#: ... or, from this many of them, when its mean brightness also lies this many of the part's median
#: deviations of brightness from the part's median
PART_SCATTERS_LIT, PART_BRIGHTNESS_SCATTERS = 4.0, 4.0


def _brightness(image: np.ndarray) -> np.ndarray:
    """(H, W) float32: the mean of a BGR image's channels (a grey image as it is)."""
    return image.astype(np.float32).mean(axis=2) if image.ndim == 3 else image.astype(np.float32)


def _seen_through(fg: np.ndarray, chroma: np.ndarray, dist: np.ndarray, dist_abs: np.ndarray,
                  centres: np.ndarray, brightness: np.ndarray) -> np.ndarray:
    """(H, W) bool: the pixels of GrabCut's part mask ``fg`` (H, W) uint8 that are the table seen through a hole.

    Those within 3 spreads of a background colour (``dist`` (H, W), :func:`_nearest` of ``centres`` (K, 2)),
    and, at least 2 px inside the part's outer outline, those ``SEEN_THROUGH_RATIO`` times closer
    (``dist_abs``, log-chromaticity units) to a background colour than to the part's own (the median
    ``chroma`` (H, W, 2) of its pixels over 6 spreads off the background). The second test finds the table
    in a hole's shadow: a dark pixel's log-chromaticity moves several of the lit table's spreads off it (the
    offset that keeps near-black ratios finite weighs more), though nowhere near the part's; GrabCut,
    smoothing over a small hole, had left 3 of 4 holes shut on a held-out photo lit from the side. Opened
    (3 x 3) so that single noisy pixels do not count, and kept by regions that stand apart from the part in
    colour or in ``brightness`` (H, W) (:func:`_apart_from_part`).
    """
    import cv2

    table_like = dist < 3.0
    sure_part = np.flatnonzero(fg.astype(bool) & (dist > 6.0))
    if sure_part.size >= 16:
        # the part's colour from a sample of its pixels (every 16th of them gives the same median to ~1e-3)
        part_colour = np.median(chroma.reshape(-1, chroma.shape[-1])[sure_part[::16]], axis=0)
        outer, _ = cv2.findContours(fg.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        filled = np.zeros(fg.shape, np.uint8)
        cv2.drawContours(filled, outer, -1, 1, thickness=cv2.FILLED)
        interior = cv2.erode(filled, np.ones((5, 5), np.uint8)).astype(bool)
        # d_part <= dist_abs + (the part's distance to the farthest background colour), so the test can only
        # pass below a third of that distance: the part's distance to the pixel is computed there only
        farthest = float(np.linalg.norm(np.asarray(centres) - part_colour, axis=1).max())
        rows = np.flatnonzero(interior & ~table_like & (dist_abs < farthest / 3.0))
        d_part = np.linalg.norm(chroma.reshape(-1, chroma.shape[-1])[rows] - part_colour, axis=1)
        hit = rows[(d_part > 0.05) & (dist_abs.reshape(-1)[rows] < SEEN_THROUGH_RATIO * d_part)]
        table_like.reshape(-1)[hit] = True
    opened = cv2.morphologyEx(table_like.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    return _apart_from_part(opened & fg.astype(np.uint8), fg, chroma, brightness)


def _apart_from_part(regions: np.ndarray, fg: np.ndarray, chroma: np.ndarray, brightness: np.ndarray
                     ) -> np.ndarray:
    """(H, W) bool: the connected regions of ``regions`` (H, W) uint8 that reach the background around the part
    ``fg`` (H, W) (a shadow GrabCut took in at the outline: the outline is located afterwards), and those
    inside it whose mean chromaticity (``chroma`` (H, W, 2)) stands apart from the part's own by
    ``PART_SCATTERS`` times the part's median deviation from its median, or by ``PART_SCATTERS_LIT`` times
    with a mean ``brightness`` (H, W) ``PART_BRIGHTNESS_SCATTERS`` of the part's deviations off its median
    (both taken on the part's pixels 2 px inside its outline).

    Grey metal on a grey table, photographed as JPEG (``asbuilt synth views``): the part's face scatters
    (texture, noise, JPEG's coarse chroma) towards the table's colour, its pixels passed the tests of
    :func:`_seen_through` in specks, and 27 false 1-6 mm holes opened in 12 views of six seeds. Those specks'
    means lie 2.3-9.4 deviations from the part's colour and are as bright as the face around them; the
    table seen through the holes of the benchmark photos (``benchmarks/measure_bench.py``) lies 12 or more
    off in colour, and white paper seen through a grey plate's holes (``tests/segment/test_image.py``'s photo,
    whole-image GrabCut) 4.6-5.1 in colour and 12-15 in brightness.
    A 27 px speck of the seed-0 side view that is darker or brighter than the face (2.0 off in colour, 7.1
    in brightness) stays.
    """
    import cv2

    count, labels = cv2.connectedComponents(regions, connectivity=8)
    inside = np.flatnonzero(cv2.erode(fg.astype(np.uint8), np.ones((5, 5), np.uint8)))
    if count <= 1 or inside.size < 16:
        return regions.astype(bool)
    pixels = np.flatnonzero(labels)
    ids = labels.reshape(-1)[pixels]
    n = np.maximum(np.bincount(ids, minlength=count), 1).astype(np.float64)
    off = []  # each region's mean off the part's median, in the part's median deviations: colour, brightness
    for values in (chroma.reshape(-1, chroma.shape[-1]), brightness.reshape(-1, 1)):
        sample = values[inside[::4]]
        median = np.median(sample, axis=0)
        scatter = float(np.median(np.linalg.norm(sample - median, axis=1)))
        means = np.column_stack([np.bincount(ids, weights=values[pixels, k], minlength=count)
                                 for k in range(values.shape[1])]) / n[:, None]
        off.append(np.linalg.norm(means - median, axis=1) / max(scatter, 1e-6))
    apart = (off[0] >= PART_SCATTERS) | ((off[0] >= PART_SCATTERS_LIT) & (off[1] >= PART_BRIGHTNESS_SCATTERS))
    free = np.pad(fg == 0, 1, constant_values=True).astype(np.uint8)
    _, around = cv2.connectedComponents(free, connectivity=4)
    outside = cv2.dilate((around == around[0, 0])[1:-1, 1:-1].astype(np.uint8), np.ones((3, 3), np.uint8))
    apart[np.unique(labels[outside.astype(bool)])] = True
    apart[0] = False
    return np.asarray(apart[labels])


#: the table seen through a hole too small for the working image is looked for again in the photo itself, in
#: at most this many windows around the part's pixels whose colour is not surely the part's
RESCUE_MAX_WINDOWS = 40
#: ... and a region found there is opened from this share of the smallest hole's area up
RESCUE_MIN_SHARE = 0.5


def _open_small_seen_through(image: np.ndarray, full: np.ndarray, fg: np.ndarray, dist: np.ndarray,
                             dist_abs: np.ndarray, centres: np.ndarray, spread: np.ndarray, scale: float,
                             min_hole_px: int) -> tuple[np.ndarray, np.ndarray]:
    """``(full (H, W) bool with the holes opened that the working image was too coarse for, opened (H, W)
    bool: those pixels)``; the working image is ``fg`` (h, w) and ``dist`` (h, w) at ``scale``, ``dist_abs``
    the absolute distances of :func:`_nearest`.

    A hole seen at a tilt shows the table through a lens-shaped opening, and in a side light that is in the
    hole's shadow; at the working image's ~0.5 MP, blurred, a 25 x 40 px lens (a 4 mm hole at 0.1 mm/px,
    fresh benchmark photo 8080/20) is a few pixels whose colour is half the part's, and the hole is filled
    as a speck. Around each group of the part's working pixels whose chromaticity is not surely the part's
    (within 6 spreads of a background colour, or half as far from one as the part's pixels are) and at
    least 3 px inside its outline (at most ``RESCUE_MAX_WINDOWS`` groups, the largest), the photo itself is
    looked at again with the same test (:func:`_seen_through`). A region found there that is at least
    ``RESCUE_MIN_SHARE`` of ``min_hole_px``, does not reach the part's outline and at least doubles a hole
    already there (so that holes the working image found keep their masks) is opened. Benchmark photo
    9090/5 (a 4.2 mm hole in a 7.9 mm plate seen at 16 degrees: a lens 8 px wide, 199 px of the opening's
    1263) was missed at 1.5 times the working resolution (9 px found) and at full resolution with the
    whole ``min_hole_px`` (108 of 159 px found).
    """
    import cv2

    from asbuilt.profile.outline import log_chromaticity

    free = np.pad(fg == 0, 1, constant_values=True).astype(np.uint8)
    _, labels = cv2.connectedComponents(free, connectivity=4)
    exterior = (labels == labels[0, 0])[1:-1, 1:-1]
    interior = (fg == 0) & ~exterior
    near_outline = cv2.dilate(exterior.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    body = fg.astype(bool) & ~near_outline
    none = np.zeros(full.shape, bool)
    if not body.any():
        return full, none
    # not surely the part's colour: within 6 spreads of a background colour, or half as far from one as
    # the part's pixels are (a background without texture has tiny spreads)
    suspect = body & ((dist <= 6.0) | (dist_abs <= 0.5 * float(np.median(dist_abs[body]))))
    if not suspect.any():
        return full, none
    count, _, stats, _ = cv2.connectedComponentsWithStats(
        cv2.dilate((suspect | interior).astype(np.uint8), np.ones((3, 3), np.uint8)), connectivity=8)
    groups = sorted(range(1, count), key=lambda k: -int(stats[k, cv2.CC_STAT_AREA]))[:RESCUE_MAX_WINDOWS]
    h, w = full.shape
    out, opened_all = full, none
    for k in groups:
        gx, gy, gw, gh = (int(v) for v in stats[k, :4])
        # the window in full-resolution pixels, with a margin of 4 working pixels of the part around it
        x0, y0 = max(0, int((gx - 4) / scale)), max(0, int((gy - 4) / scale))
        x1, y1 = min(w, int((gx + gw + 4) / scale) + 1), min(h, int((gy + gh + 4) / scale) + 1)
        size = (x1 - x0, y1 - y0)
        chroma = log_chromaticity(image[y0:y1, x0:x1], blur_sigma_px=1.0)
        if chroma is None:  # a grey photo: never here, the caller's test needed colour
            break
        wdist, wdist_abs = _nearest(chroma, centres, spread)
        part = full[y0:y1, x0:x1].astype(np.uint8)
        outside = cv2.resize(exterior[max(0, gy - 4):gy + gh + 4, max(0, gx - 4):gx + gw + 4].astype(np.uint8),
                             size, interpolation=cv2.INTER_NEAREST).astype(bool)
        holes = (part == 0) & ~outside
        seen = _seen_through(part, chroma, wdist, wdist_abs, centres, _brightness(image[y0:y1, x0:x1])) & (part == 1)
        n, found, found_stats, _ = cv2.connectedComponentsWithStats((seen | holes).astype(np.uint8), connectivity=8)
        reach = cv2.dilate(outside.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
        touching = np.bincount(found.ravel(), weights=reach.ravel(), minlength=n)
        existing = np.bincount(found.ravel(), weights=holes.ravel(), minlength=n)
        area = found_stats[:, cv2.CC_STAT_AREA].astype(np.float64)
        new = [j for j in range(1, n) if touching[j] == 0 and area[j] >= RESCUE_MIN_SHARE * min_hole_px
               and existing[j] < 0.5 * area[j]]
        if new:
            opened = np.isin(found, new)
            if out is full:
                out, opened_all = full.copy(), none.copy()
            out[y0:y1, x0:x1] &= ~opened
            opened_all[y0:y1, x0:x1] |= opened
    return out, opened_all


def _grabcut_box(probable_fg: np.ndarray, margin: int) -> tuple[int, int, int, int]:
    """``(y0, y1, x0, x1)``: the box around the probable part's pixels, grown by ``margin`` px.

    What is under 3 px thick is left out of the box (unless nothing else is there): rims 1-2 px wide
    along the markers' polygons (the printed border beyond the rounded polygon) are "probably part" too
    and would spread the box over the whole mat; GrabCut's time grows with the box (1.04 -> 0.38 s on a
    2 MP benchmark photo with eight markers).
    """
    import cv2

    body = cv2.morphologyEx(probable_fg.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)
    ys, xs = np.nonzero(body if body.any() else probable_fg)
    h, w = probable_fg.shape
    return (max(0, int(ys.min()) - margin), min(h, int(ys.max()) + margin + 1),
            max(0, int(xs.min()) - margin), min(w, int(xs.max()) + margin + 1))


def _nearest(image: np.ndarray, centres: np.ndarray, spread: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distances of each pixel of ``image`` (h, w, C) to the nearest of ``centres`` (K, C):
    ``(in units of each centre's spread (K,), absolute)``, both (h, w) float32, one centre at a time."""
    channels = [np.ascontiguousarray(image[..., j], dtype=np.float32) for j in range(image.shape[-1])]
    scaled = np.full(image.shape[:2], np.inf, np.float32)
    absolute = np.full(image.shape[:2], np.inf, np.float32)
    d2, diff = np.empty_like(scaled), np.empty_like(scaled)
    for c, sp in zip(np.asarray(centres, np.float32), np.asarray(spread, np.float32), strict=True):
        d2.fill(0.0)
        for channel, value in zip(channels, c, strict=True):
            np.subtract(channel, value, out=diff)
            np.multiply(diff, diff, out=diff)
            d2 += diff
        np.minimum(absolute, d2, out=absolute)
        d2 *= np.float32(1.0) / (sp * sp)
        np.minimum(scaled, d2, out=scaled)
    return np.sqrt(scaled, out=scaled), np.sqrt(absolute, out=absolute)


def _lab_candidates(small: np.ndarray, candidates: np.ndarray, ring: np.ndarray, band: int, rng: int
                    ) -> np.ndarray:
    """Probably part (h, w) bool by colour *and* brightness: pixels further from every background centre
    in Lab (:func:`_background_chroma` on the Lab image) than 1.5 x the 99th percentile of the background
    pixels' own distances (at least 12). Shadows count as part here: used where chromaticity cannot tell."""
    import cv2

    lab = cv2.cvtColor(cv2.GaussianBlur(small, (3, 3), 0), cv2.COLOR_BGR2Lab).astype(np.float32)
    centres, _ = _background_chroma(lab, ring, band, rng)
    _, dist = _nearest(lab, centres, np.ones(len(centres)))
    threshold = max(12.0, float(np.quantile(dist[ring], 0.99)) * 1.5)
    return candidates & (dist > threshold)


_CHROMA_UNITS = 300.0  # GrabCut image levels per unit of log-chromaticity (background noise ~2 levels)


def _grabcut_image(chroma: np.ndarray, excluded: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """(h, w, 3) uint8 for ``cv2.grabCut``: the log-chromaticity (h, w, 2) scaled about the background's
    median ``ref`` (2,) in the first two channels, the third constant (no luminance at all: GrabCut's
    colour models are tight enough that a shadow's few levels of luminance would make it foreground); the
    excluded areas (h, w) bool (markers) painted with the median so that their ink does not enter the
    colour models. Made for GrabCut's box only."""
    out = np.full((*chroma.shape[:2], 3), 128.0, np.float32)
    out[..., :2] += (chroma - ref) * _CHROMA_UNITS
    out[excluded] = 128.0
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _filled_inside(mask: np.ndarray, polygons: tuple[np.ndarray, ...] | list[np.ndarray]) -> np.ndarray:
    """The polygons' areas that are surrounded by the mask (a sticker on the part)."""
    import cv2

    out = np.zeros_like(mask)
    for polygon in polygons:
        poly = _polygon_mask(mask.shape, [polygon], 1.0)
        grown = cv2.dilate(poly.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
        ring = grown & ~poly
        if not (ring.sum() and mask[ring].mean() > 0.6):
            continue
        # a sticker near the part's edge: GrabCut may also drop the thin strip between it and the edge
        k = max(3, round(0.25 * math.sqrt(poly.sum() / math.pi)))
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1))
        closed = cv2.morphologyEx((mask | grown).astype(np.uint8), cv2.MORPH_CLOSE, disc).astype(bool)
        near = cv2.dilate(grown.astype(np.uint8), disc, iterations=2).astype(bool)
        out |= grown | (closed & near)
    return out


def _fill_small_holes(mask: np.ndarray, min_hole_px: int, bbox_px: tuple[int, int, int, int],
                      keep: np.ndarray | None = None) -> np.ndarray:
    """``mask`` (one part, inside ``bbox_px`` = x, y, w, h) with its holes under ``min_hole_px`` pixels filled,
    but for those holding a pixel of ``keep`` (H, W) bool (the table seen through them, found in the photo).

    The holes are looked for in the part's box with a background border of 1 px around it: the
    background outside the part is then the one region touching the border, as in the whole photo.
    """
    import cv2

    x, y, bw, bh = bbox_px
    inv = np.pad(~mask[y:y + bh, x:x + bw], 1, constant_values=True).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(inv, connectivity=4)
    out = mask.copy()
    box = out[y:y + bh, x:x + bw]
    h, w = inv.shape
    for k in range(1, count):
        kx, ky, kw, kh, area = stats[k]
        touches = kx == 0 or ky == 0 or kx + kw == w or ky + kh == h
        if not touches and area < min_hole_px:
            region = labels[1:-1, 1:-1] == k
            if keep is None or not keep[y:y + bh, x:x + bw][region].any():
                box[region] = True
    return out
