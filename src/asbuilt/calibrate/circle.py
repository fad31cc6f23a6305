"""A circular sticker of known diameter as the scale reference (the source method, made sub-pixel).

The sticker is found as the most circular coloured blob (or the blob nearest ``color``); its edge is
located to a fraction of a pixel along the normals (:func:`asbuilt.profile.outline.refine_ring`) on
the combination of the linear colour channels along which it is cleanest (the luminance, the channel
of most contrast, or the one blind to the table's colour, where the table's grain vanishes), and an
ellipse is fitted to those edge points.
The ellipse's major axis is the sticker's diameter seen without foreshortening, so a small camera
tilt does not bias the scale (it still changes the scale across the photo: ~0.1 % at 0.5°).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from asbuilt.calibrate.plane import PlaneMapping, Reference
from asbuilt.errors import DetectionError, InputError
from asbuilt.geometry.camera import CameraIntrinsics

__all__ = ["COLOR_HUES_DEG", "CircleReference", "circle_mapping", "detect_circle_reference", "parse_color"]

MAX_COVERED_SHARE = 0.5  # more of the sticker's edge covered than this: no scale is taken from it
_COVER_MIN_CHROMA = 0.03  # smallest chromaticity difference between the table and what covers the sticker
_COVER_SEPARATION = 6.0  # ... and that difference over the spread within the two groups of edge points
_COVER_GROW = 0.03  # share of the contour by which a covered stretch is widened on either side

COLOR_HUES_DEG = {"red": 0.0, "orange": 30.0, "yellow": 60.0, "green": 120.0, "cyan": 180.0, "blue": 240.0,
                  "magenta": 300.0}


@dataclass(frozen=True, slots=True)
class CircleReference:
    """The sticker seen in the photo (distorted pixels).

    ``center_px (2,)``, ``axes_px`` (major, minor) full lengths, ``angle_deg`` of the major axis,
    ``edge_px (N, 2)`` refined edge points, ``residual_px`` RMS distance of the edge to the ellipse,
    ``mask`` (H, W) bool of the blob, ``covered_share`` the share of its edge left out as covered by
    something else than the table (a part beside or over it).
    """

    center_px: np.ndarray
    axes_px: tuple[float, float]
    angle_deg: float
    edge_px: np.ndarray
    residual_px: float
    mask: np.ndarray
    covered_share: float = 0.0


def parse_color(text: str | None) -> float | None:
    """Hue in degrees of a colour name or ``#rrggbb``; None for automatic."""
    if text is None or text == "auto":
        return None
    t = text.strip().lower()
    if t in COLOR_HUES_DEG:
        return COLOR_HUES_DEG[t]
    if t.startswith("#") and len(t) == 7:
        import colorsys

        try:
            r, g, b = (int(t[i:i + 2], 16) / 255.0 for i in (1, 3, 5))
        except ValueError:
            pass
        else:
            return colorsys.rgb_to_hsv(r, g, b)[0] * 360.0
    raise InputError(f"--reference-color {text!r}: expected a colour name ({', '.join(COLOR_HUES_DEG)}), "
                     "#rrggbb or auto")


def _candidates(image: np.ndarray, hue_deg: float | None) -> tuple[np.ndarray, np.ndarray]:
    """(label image, per-label score) of colourful blobs."""
    import cv2

    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV_FULL)
    hue = hsv[..., 0].astype(np.float32) * (360.0 / 256.0)
    sat = hsv[..., 1].astype(np.float32) / 255.0
    val = hsv[..., 2].astype(np.float32) / 255.0
    colourful = (sat > 0.45) & (val > 0.12)
    if hue_deg is not None:
        diff = np.abs((hue - hue_deg + 180.0) % 360.0 - 180.0)
        colourful &= diff < 25.0
    mask = cv2.morphologyEx(colourful.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    scores = np.zeros(count)
    min_area = max(60.0, 1e-5 * image.shape[0] * image.shape[1])
    for k in range(1, count):
        area = stats[k, cv2.CC_STAT_AREA]
        if area < min_area:
            continue
        blob = (labels[stats[k, 1]:stats[k, 1] + stats[k, 3], stats[k, 0]:stats[k, 0] + stats[k, 2]] == k)
        contours, _ = cv2.findContours(blob.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        perimeter = max(cv2.arcLength(c, True) for c in contours)
        circularity = 4.0 * math.pi * area / max(perimeter, 1.0) ** 2
        touches = (stats[k, 0] <= 1 or stats[k, 1] <= 1 or stats[k, 0] + stats[k, 2] >= image.shape[1] - 1
                   or stats[k, 1] + stats[k, 3] >= image.shape[0] - 1)
        if circularity > 0.7 and not touches:
            scores[k] = circularity * math.log(area)
    return labels, scores


def detect_circle_reference(image: np.ndarray, *, color: str | None = None) -> CircleReference:
    """Find the circular sticker in a BGR photo.

    Where a part (or anything but the table) covers a stretch of its edge, that stretch is left out of
    the ellipse (:func:`_covered`) and ``covered_share`` says how much of the circle it was.

    Raises
    ------
    DetectionError
        No round coloured blob is in view, or more than half of its edge is covered.
    """
    import cv2

    from asbuilt.profile.outline import linear_channels

    if image.ndim != 3:
        raise DetectionError("the circle reference needs a colour photo", hint="use a colour image or --markers")
    hue = parse_color(color)
    labels, scores = _candidates(image, hue)
    if scores.size <= 1 or scores.max() <= 0:
        raise DetectionError(
            "no circular reference sticker was found" + (f" of colour {color}" if color else ""),
            hint="make sure the whole sticker is in view and clearly coloured, or name it with --reference-color",
        )
    blob = labels == int(np.argmax(scores))
    contours, _ = cv2.findContours(blob.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
    channels = linear_channels(image)
    ring = cv2.dilate(blob.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool) & ~blob
    inside = channels[blob]
    outside = channels[ring]
    # the edge is located on the linear combination of the colour channels along which it is cleanest
    # (the smallest residual of the ellipse through it): the luminance (JPEG keeps it at full
    # resolution), the channel of most contrast, or the combination blind to the background's colour,
    # in which the table's texture (brighter and darker grain of one colour) vanishes. Any fixed linear
    # combination keeps a blurred step centred.
    c_in, c_out = np.median(inside, axis=0), np.median(outside, axis=0)
    blind = c_in - (c_in @ c_out) / max(float(c_out @ c_out), 1e-12) * c_out
    weights = [np.array([0.0722, 0.7152, 0.2126]), np.eye(3)[int(np.argmax(np.abs(c_in - c_out)))],
               blind / max(float(np.linalg.norm(blind)), 1e-12)]
    hidden = _covered(channels, contour, c_out)
    fits = [f for f in (_edge_ellipse(np.ascontiguousarray(channels @ w.astype(np.float32)), contour, hidden)
                        for w in weights) if f is not None]
    if not fits:
        raise DetectionError("the circular sticker's edge could not be located", hint="is the photo sharp?")
    edge, (cx, cy), major, minor, angle, residual = min(fits, key=lambda f: f[5])
    covered = 0.0
    if hidden.any():  # the share of the circle's circumference not seen along the blob's boundary
        steps = np.linalg.norm(np.roll(contour, -1, axis=0) - contour, axis=1)
        covered = max(0.0, 1.0 - float(steps[~hidden].sum()) / (math.pi * (major + minor) / 2.0))
    if covered > MAX_COVERED_SHARE:
        raise DetectionError(
            f"{100 * covered:.0f} % of the sticker's edge is covered (by the part or another object): too little "
            "of its circle is in view to give the scale",
            hint="place the sticker on the table clear of the part and take the photo again",
        )
    return CircleReference(np.array([cx, cy], dtype=np.float64), (float(major), float(minor)), float(angle % 180.0),
                           edge, residual, blob, covered)


def _covered(channels: np.ndarray, contour: np.ndarray, table: np.ndarray) -> np.ndarray:
    """(N,) bool: the points of the blob's closed ``contour`` (N, 2) px where something else than the table
    lies just outside it (a part resting on or beside the sticker), widened along the contour.

    There the blob's boundary is that object's edge, inside the sticker's circle: an ellipse through it
    came out 2.2 % small on a held-out benchmark photo. The colour 4 px outside each point (linear
    ``channels`` (H, W, 3)) is taken as a chromaticity, which the table's grain (brighter and darker
    patches of one colour) barely changes: where the points' chromaticities fall into two groups
    ``_COVER_SEPARATION`` spreads and ``_COVER_MIN_CHROMA`` apart, the group farther from the table's
    colour (``table`` (3,), the median around the blob) is covered. Each covered stretch is widened by
    ``_COVER_GROW`` of the contour on either side, where the other object's edge meets the sticker's at a
    shallow angle.
    """
    n = len(contour)
    if n < 16:
        return np.zeros(n, bool)
    tangent = np.roll(contour, -3, axis=0) - np.roll(contour, 3, axis=0)
    normal = np.column_stack([tangent[:, 1], -tangent[:, 0]])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
    normal *= np.where(np.sum((contour - contour.mean(axis=0)) * normal, axis=1) < 0, -1.0, 1.0)[:, None]
    h, w = channels.shape[:2]
    probe = np.rint(contour + 4.0 * normal).astype(np.int64)
    colour = channels[np.clip(probe[:, 1], 0, h - 1), np.clip(probe[:, 0], 0, w - 1)].astype(np.float64)
    chroma = colour / np.maximum(colour.sum(axis=1, keepdims=True), 1e-6)
    # the chromaticities along their main axis of variation, split into two groups where the variance
    # between them is largest (Otsu): something else lies outside the sticker where the two groups stand
    # clear of each other (the table's own variation, up to ~0.09 on textured tables, is one spread-out
    # group); the covered group is the one farther from the table's colour
    mean = chroma.mean(axis=0)
    axis = np.linalg.svd(chroma - mean, full_matrices=False)[2][0]
    along = (chroma - mean) @ axis
    order = np.argsort(along)
    ranked = along[order]
    count = np.arange(1, n)
    low_sum, low_sq = np.cumsum(ranked)[:-1], np.cumsum(ranked ** 2)[:-1]
    low_mean, high_mean = low_sum / count, (ranked.sum() - low_sum) / (n - count)
    within = (low_sq - count * low_mean ** 2 + (np.sum(ranked ** 2) - low_sq) - (n - count) * high_mean ** 2) / n
    k = int(np.argmax(count * (n - count) * (high_mean - low_mean) ** 2))
    gap = float(high_mean[k] - low_mean[k])
    if gap < _COVER_MIN_CHROMA or gap < _COVER_SEPARATION * math.sqrt(max(float(within[k]), 1e-18)):
        return np.zeros(n, bool)
    upper = np.zeros(n, bool)
    upper[order[k + 1:]] = True
    table_chroma = table / max(float(table.sum()), 1e-6)
    far = [float(np.linalg.norm(chroma[group].mean(axis=0) - table_chroma)) for group in (~upper, upper)]
    covered = upper if far[1] > far[0] else ~upper
    if not covered.any():
        return covered
    grow = max(3, round(_COVER_GROW * n))
    kernel = np.ones(2 * grow + 1)
    padded = np.concatenate([covered[-grow:], covered, covered[:grow]]).astype(np.float64)
    return np.convolve(padded, kernel, mode="valid") > 0


def _edge_ellipse(channel: np.ndarray, contour: np.ndarray, hidden: np.ndarray
                  ) -> tuple[np.ndarray, tuple[float, float], float, float, float, float] | None:
    """The sticker's edge on one channel and the ellipse through it: ``(edge points (M, 2), centre, major,
    minor, angle_deg, rms residual px)``; None when fewer than 12 edge points are found. Edge points
    nearest to a ``hidden`` (N,) bool point of the blob's ``contour`` (N, 2) are left out."""
    import cv2
    from scipy.spatial import cKDTree

    from asbuilt.profile.outline import refine_ring

    edge, _, ok = refine_ring(channel, contour, outward_is_brighter=None, search_px=4.0)
    if hidden.any():
        ok &= ~hidden[cKDTree(contour).query(edge)[1]]
    edge = edge[ok]
    if len(edge) < 12:
        return None
    (cx, cy), (a, b), angle = cv2.fitEllipse(edge.astype(np.float32))
    major, minor = (a, b) if a >= b else (b, a)
    if a < b:
        angle += 90.0
    off = _ellipse_offsets(edge, np.array([cx, cy]), major, minor, angle)
    return edge, (float(cx), float(cy)), float(major), float(minor), float(angle), float(np.sqrt(np.mean(off ** 2)))


def _ellipse_offsets(points: np.ndarray, center: np.ndarray, major: float, minor: float, angle_deg: float
                     ) -> np.ndarray:
    """Approximate signed distance (N,) px of points outside an ellipse (full axes ``major``, ``minor``)."""
    t = math.radians(angle_deg)
    R = np.array([[math.cos(t), math.sin(t)], [-math.sin(t), math.cos(t)]])
    q = (points - center) @ R.T
    r = np.hypot(q[:, 0] / (major / 2.0), q[:, 1] / (minor / 2.0))
    return np.asarray((r - 1.0) * (major + minor) / 4.0)


def circle_mapping(image: np.ndarray, diameter_mm: float, *, color: str | None = None,
                   intrinsics: CameraIntrinsics | None = None, reference_height_mm: float = 0.0,
                   default_hfov_deg: float = 55.0) -> tuple[Reference, CircleReference, list[str]]:
    """Scale from a circle sticker: a similarity (no rectification) centred on the sticker.

    The mat frame's origin is the sticker's centre, x along the image's columns, y up the image.
    ``reference_height_mm`` is the height of the sticker above the table (the part's thickness when
    the sticker sits on its top face). The camera's centre is put above the principal point at the
    height the scale and the focal length give (estimated from ``default_hfov_deg`` without intrinsics).
    """
    from asbuilt.profile.outline import EDGE_BIAS_PX

    if not (math.isfinite(diameter_mm) and diameter_mm > 0):
        raise InputError(f"--reference circle:{diameter_mm}: the diameter must be a positive number of mm")
    ref = detect_circle_reference(image, color=color)
    h, w = image.shape[:2]
    notes: list[str] = []
    if intrinsics is not None and intrinsics.has_distortion:
        edge = intrinsics.undistort_points(ref.edge_px)
        import cv2

        (cx, cy), (a, b), _ = cv2.fitEllipse(edge.astype(np.float32))
        centre, major = np.array([cx, cy]), max(a, b)
    else:
        centre, major = ref.center_px, ref.axes_px[0]
    s = diameter_mm / major
    H = np.array([[s, 0.0, -s * centre[0]], [0.0, -s, s * centre[1]], [0.0, 0.0, 1.0]])
    if intrinsics is not None:
        f = float(intrinsics.K[0, 0])
        pp = intrinsics.K[:2, 2]
        exact = True
    else:
        f = (w / 2.0) / math.tan(math.radians(default_hfov_deg) / 2.0)
        pp = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
        exact = False
        notes.append("no --calibration: lens distortion is not corrected and the camera height (for the "
                     f"perspective of faces at other heights) assumes a {default_hfov_deg:.0f}° field of view")
    nadir = np.array([s * (pp[0] - centre[0]), -s * (pp[1] - centre[1])])
    camera = np.array([nadir[0], nadir[1], reference_height_mm + f * s])
    n_edge = len(ref.edge_px)
    # the diameter's random part (the ellipse's residuals) and its systematic part: both ends of it carry a
    # located edge's offset (EDGE_BIAS_PX), which the residuals do not show
    rel = math.hypot(2.0 * ref.residual_px / math.sqrt(n_edge / 2.0), 2.0 * EDGE_BIAS_PX) / major
    if ref.covered_share > 0.0:
        notes.append(f"{100 * ref.covered_share:.0f} % of the sticker's edge is covered (by the part or another "
                     "object) and was left out of its circle; keep the sticker clear of the part")
    eccentric = 1.0 - ref.axes_px[1] / ref.axes_px[0]
    if eccentric > 0.02:
        notes.append(f"the sticker looks {100 * eccentric:.1f} % elliptical: the camera is tilted by about "
                     f"{math.degrees(math.acos(1 - eccentric)):.0f}°, which a single sticker cannot correct; use an "
                     "ArUco mat (--markers) for tilted views")
    details = {"center_px": ref.center_px.tolist(), "axes_px": list(ref.axes_px), "angle_deg": ref.angle_deg,
               "edge_points": n_edge, "residual_px": ref.residual_px, "diameter_mm": diameter_mm}
    mapping = PlaneMapping(H, reference_height_mm, camera, exact, intrinsics, "circle", s, s * rel, False, details)
    import cv2

    contours, _ = cv2.findContours(ref.mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    poly = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
    grown = ref.center_px + (poly - ref.center_px) * 1.15 + np.sign(poly - ref.center_px) * 2.0
    return Reference(mapping, (grown,), None), ref, notes
