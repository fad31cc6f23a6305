"""Figures of an inspection: the deviation colour map, its histogram, and colour-map snapshots.

Colours: a diverging map centred on zero, blue for missing material (negative), red for excess
(positive), white-ish near nominal; points beyond the colour range take the end colours, points
with no deviation (excluded) are grey. The figures are drawn with numpy and Pillow (no matplotlib).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
import numpy.typing as npt

from asbuilt.geometry._arrays import finite_rows

__all__ = ["ColorScale", "colors_for", "histogram_png", "snapshots_png"]

_EXCLUDED_RGB = np.array([150, 150, 150], np.uint8)
#: matplotlib's "RdBu_r" (ColorBrewer RdBu reversed): 11 anchors, evenly spaced, interpolated linearly into
#: a 256-entry table as matplotlib's LinearSegmentedColormap does; written out so that no figure needs
#: matplotlib (its import alone is ~0.3 s of every ``asbuilt inspect``)
_RDBU_R_ANCHORS = np.array([
    (5, 48, 97), (33, 102, 172), (67, 147, 195), (146, 197, 222), (209, 229, 240), (247, 247, 247),
    (253, 219, 199), (244, 165, 130), (214, 96, 77), (178, 24, 43), (103, 0, 31),
], np.float64) / 255.0  # fmt: skip
_TABLE_N = 256
_TABLE = (np.column_stack([
    np.interp(np.linspace(0.0, 1.0, _TABLE_N), np.linspace(0.0, 1.0, len(_RDBU_R_ANCHORS)), channel)
    for channel in _RDBU_R_ANCHORS.T
]) * 255.0).round().astype(np.uint8)  # fmt: skip
_INK = (51, 51, 51)
_GREY_INK = (85, 85, 85)


@dataclass(frozen=True, slots=True)
class ColorScale:
    """The deviation range a colour map spans (mm) and the tolerance band drawn on it."""

    low_mm: float
    high_mm: float
    lower_tol_mm: float | None = None
    upper_tol_mm: float | None = None

    @classmethod
    def for_deviations(
        cls, distance_mm: npt.ArrayLike, *, lower_tol_mm: float | None = None, upper_tol_mm: float | None = None
    ) -> ColorScale:
        """Symmetric range: 1.5x the tolerance band when there is one, else the 99th percentile of |d|."""
        d = np.asarray(distance_mm, dtype=np.float64)
        d = d[np.isfinite(d)]
        if lower_tol_mm is not None and upper_tol_mm is not None:
            span = 1.5 * max(abs(lower_tol_mm), abs(upper_tol_mm))
        else:
            span = float(np.percentile(np.abs(d), 99)) if d.size else 1.0
        span = max(span, 1e-6)
        return cls(-span, span, lower_tol_mm, upper_tol_mm)


def colors_for(distance_mm: npt.ArrayLike, scale: ColorScale) -> np.ndarray:
    """(N,) deviations in mm -> (N, 3) uint8 RGB; NaN -> grey.

    The 256-entry table of the colour map is indexed as matplotlib indexes it (``t * N``, clipped): the
    same colours as matplotlib's ``RdBu_r``.
    """
    d = np.asarray(distance_mm, dtype=np.float64)
    t = np.clip((d - scale.low_mm) / (scale.high_mm - scale.low_mm), 0.0, 1.0)
    rgb = _TABLE[np.minimum((np.nan_to_num(t, nan=0.5) * _TABLE_N).astype(np.int64), _TABLE_N - 1)]
    rgb[~np.isfinite(d)] = _EXCLUDED_RGB
    return rgb


@cache
def _font(size_px: int) -> Any:
    """Pillow's bundled scalable font (Aileron) at ``size_px`` pixels."""
    from PIL import ImageFont

    return ImageFont.load_default(size=size_px)


def _nice_ticks(low: float, high: float, count: int = 6) -> np.ndarray:
    """(K,) round tick values (1, 2 or 5 times a power of ten apart) inside [low, high], about ``count``."""
    span = max(high - low, 1e-12)
    raw = span / max(count - 1, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    step = power * min((m for m in (1.0, 2.0, 5.0, 10.0) if m * power >= raw), default=10.0)
    first = math.ceil(low / step - 1e-9) * step
    ticks = np.arange(first, high + 1e-9 * step, step)
    return np.where(np.abs(ticks) < 1e-9 * step, 0.0, ticks)


def _tick_label(value: float, step: float) -> str:
    """A tick value with as many decimals as the tick spacing ``step`` needs."""
    decimals = max(0, -math.floor(math.log10(step) + 1e-9)) if step > 0 else 0
    return f"{value:.{decimals}f}"


def _vertical_text(text: str, size_px: int, fill: tuple[int, int, int]) -> Any:
    """A Pillow RGBA image of ``text`` turned 90 degrees anticlockwise (reads bottom to top)."""
    from PIL import Image, ImageDraw

    font = _font(size_px)
    left, top, right, bottom = font.getbbox(text)
    image = Image.new("RGBA", (right - left + 2, bottom - top + 2), (255, 255, 255, 0))
    ImageDraw.Draw(image).text((1 - left, 1 - top), text, font=font, fill=fill)
    return image.rotate(90, expand=True)


def _png(image: Any) -> bytes:
    """PNG bytes of a Pillow image (zlib level 3: a third of the default's time, files ~10 % larger)."""
    import io

    buffer = io.BytesIO()
    image.save(buffer, format="PNG", compress_level=3)
    return buffer.getvalue()


def histogram_png(distance_mm: npt.ArrayLike, scale: ColorScale, *, width_px: int = 900,
                  height_px: int = 360) -> bytes:
    """PNG bytes (``width_px`` x ``height_px``) of the deviation histogram: 80 bars coloured like the map,
    axes in mm and points, the tolerance limits dashed. Drawn with Pillow."""
    from PIL import Image, ImageDraw

    d = np.asarray(distance_mm, dtype=np.float64)
    d = d[np.isfinite(d)]
    # the range covers the colour scale and 99.8 % of the points; the rest is counted in the title
    tails = np.percentile(d, [0.1, 99.9]) if d.size else np.array([scale.low_mm, scale.high_mm])
    low, high = min(scale.low_mm, float(tails[0])), max(scale.high_mm, float(tails[1]))
    counts, edges = np.histogram(d, bins=80, range=(low, high))
    beyond = int(d.size - counts.sum())
    image = Image.new("RGB", (width_px, height_px), "white")
    draw = ImageDraw.Draw(image)
    small, normal = _font(12), _font(14)
    left, right, top, bottom = 78, width_px - 20, 34, height_px - 58  # plot box (px)
    top_count = max(float(counts.max(initial=0)) * 1.05, 1.0)

    def x_px(value: np.ndarray | float) -> np.ndarray:
        return left + (np.asarray(value) - low) / (high - low) * (right - left)

    def y_px(count: np.ndarray | float) -> np.ndarray:
        return bottom - np.asarray(count) / top_count * (bottom - top)

    colors = colors_for(0.5 * (edges[:-1] + edges[1:]), scale)
    x0, x1, y0 = x_px(edges[:-1]), x_px(edges[1:]), y_px(counts)
    for a, b, c, rgb in zip(x0, x1, y0, colors, strict=True):
        if c < bottom:
            draw.rectangle((round(a), round(c), max(round(a), round(b) - 1), bottom), fill=tuple(int(v) for v in rgb))
    draw.line((left, top, left, bottom), fill=_INK)  # axes: left and bottom only
    draw.line((left, bottom, right, bottom), fill=_INK)
    ticks = _nice_ticks(low, high, 8)
    step = float(ticks[1] - ticks[0]) if ticks.size > 1 else 1.0
    for value in ticks:
        x = round(float(x_px(value)))
        draw.line((x, bottom, x, bottom + 5), fill=_INK)
        draw.text((x, bottom + 8), _tick_label(value, step), font=small, fill=_INK, anchor="mt")
    counts_ticks = _nice_ticks(0.0, top_count, 5)
    count_step = float(counts_ticks[1] - counts_ticks[0]) if counts_ticks.size > 1 else 1.0
    for value in counts_ticks:
        y = round(float(y_px(value)))
        draw.line((left - 5, y, left, y), fill=_INK)
        draw.text((left - 8, y), _tick_label(value, count_step), font=small, fill=_INK, anchor="rm")
    for tol, label in ((scale.lower_tol_mm, "lower"), (scale.upper_tol_mm, "upper")):
        if tol is not None and low <= tol <= high:
            x = round(float(x_px(tol)))
            for y in range(top, bottom, 8):  # dashed: 5 px on, 3 px off
                draw.line((x, y, x, min(y + 4, bottom)), fill=_INK)
            draw.text((x + 4, top + 2), f"{label} {tol:+.3g} mm", font=small, fill=_INK)
    draw.text(((left + right) / 2, height_px - 8),
              "signed deviation (mm): negative = missing material, positive = excess",
              font=normal, fill=_INK, anchor="md")
    label = _vertical_text("points", 14, _INK)
    image.paste(label, (6, round((top + bottom - label.height) / 2)), label)
    if beyond:
        draw.text(((left + right) / 2, 8), f"{beyond} point(s) beyond the plotted range "
                  f"({d.min():+.3f} … {d.max():+.3f} mm)", font=small, fill=_GREY_INK, anchor="mt")
    return _png(image)


_VIEWS = {
    # name: (viewing direction the camera looks along, image-up direction), CAD frame
    "top": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),
    "front": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "side": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "iso": ((-1.0, 1.0, -1.0), (0.0, 0.0, 1.0)),
}


def _splat(points: np.ndarray, rgb: np.ndarray, view: str, size_px: int) -> np.ndarray:
    """Orthographic point splatting with a z-buffer: (H, W, 3) uint8 image, white background.

    Each point is first drawn into its own pixel (the nearest point per pixel wins: a running minimum of
    the depth per pixel, ~10x faster than sorting the points), then every pixel is grown into a square
    of ``2 radius + 1`` pixels on the image itself, again nearest first: a few passes over the image,
    not a pass over the points per offset.
    """
    forward, up = (np.asarray(v, dtype=np.float64) for v in _VIEWS[view])
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    u, v, depth = points @ right, points @ up, points @ forward
    span = max(np.ptp(u), np.ptp(v), 1e-9)
    scale = 0.92 * (size_px - 1) / span
    cx, cy = 0.5 * (u.max() + u.min()), 0.5 * (v.max() + v.min())
    col = np.clip(np.round((u - cx) * scale + size_px / 2), 0, size_px - 1).astype(np.int64)
    row = np.clip(np.round(-(v - cy) * scale + size_px / 2), 0, size_px - 1).astype(np.int64)
    pixel = row * size_px + col
    flat_z = np.full(size_px * size_px, np.inf)
    np.minimum.at(flat_z, pixel, depth)
    nearest = np.flatnonzero(depth == flat_z[pixel])  # the nearest point(s) of each pixel
    flat_rgb = np.full((size_px * size_px, 3), 255, np.uint8)
    flat_rgb[pixel[nearest]] = rgb[nearest]
    zbuf, colour = flat_z.reshape(size_px, size_px), flat_rgb.reshape(size_px, size_px, 3)
    radius = max(1, round(1.2 * size_px / np.sqrt(max(len(points), 1)) / 2))
    grown_z, image = zbuf.copy(), colour.copy()
    for dr in range(-radius, radius + 1):
        for dc in range(-radius, radius + 1):
            if dr == 0 and dc == 0:
                continue
            # target pixels [r0:r1, c0:c1] receive the source pixels shifted by (dr, dc)
            r0, r1, c0, c1 = max(dr, 0), size_px + min(dr, 0), max(dc, 0), size_px + min(dc, 0)
            source_z = zbuf[r0 - dr:r1 - dr, c0 - dc:c1 - dc]
            target_z = grown_z[r0:r1, c0:c1]
            nearer = source_z < target_z
            target_z[nearer] = source_z[nearer]
            image[r0:r1, c0:c1][nearer] = colour[r0 - dr:r1 - dr, c0 - dc:c1 - dc][nearer]
    return image


def _colour_bar(scale: ColorScale, height_px: int) -> np.ndarray:
    """(height_px, 28, 3) uint8 vertical colour bar, the high end at the top."""
    values = np.linspace(scale.high_mm, scale.low_mm, height_px)
    return np.repeat(colors_for(values, scale)[:, None, :], 28, axis=1)


def snapshots_png(points_mm: npt.ArrayLike, distance_mm: npt.ArrayLike, scale: ColorScale, *,
                  views: tuple[str, ...] = ("top", "front", "side", "iso"), size_px: int = 520,
                  max_points: int = 300_000, rng: int = 0) -> bytes:
    """PNG bytes: the colour-mapped measured points seen from several directions, with a colour bar in mm.

    One ``size_px`` square per view, side by side under its name, then the colour bar (ticks in mm, the
    tolerance limits marked); drawn into a numpy image and saved with Pillow. (N, 3) points and (N,)
    deviations in mm; points with NaN are not drawn, at most ``max_points`` (a random subset) are.
    """
    from PIL import Image, ImageDraw

    points = np.asarray(points_mm, dtype=np.float64)
    d = np.asarray(distance_mm, dtype=np.float64)
    finite = finite_rows(points) & np.isfinite(d)  # excluded points (table, clutter) not drawn
    points, d = points[finite], d[finite]
    if len(points) > max_points:
        pick = np.random.default_rng(rng).choice(len(points), max_points, replace=False)
        points, d = points[pick], d[pick]
    rgb = colors_for(d, scale)
    gap, title_px, bar_left = 12, 30, len(views) * (size_px + 12) + 16
    canvas = np.full((title_px + size_px + 10, bar_left + 150, 3), 255, np.uint8)
    for i, view in enumerate(views):
        x = i * (size_px + gap) + gap // 2
        canvas[title_px:title_px + size_px, x:x + size_px] = (
            _splat(points, rgb, view, size_px) if len(points) else 255
        )
    bar_top, bar_height = title_px + size_px // 10, size_px * 8 // 10
    canvas[bar_top:bar_top + bar_height, bar_left:bar_left + 28] = _colour_bar(scale, bar_height)
    image = Image.fromarray(canvas)
    draw = ImageDraw.Draw(image)
    for i, view in enumerate(views):
        draw.text((i * (size_px + gap) + gap // 2 + size_px / 2, title_px / 2), view, font=_font(18), fill=_INK,
                  anchor="mm")
    draw.rectangle((bar_left - 1, bar_top - 1, bar_left + 28, bar_top + bar_height), outline=_INK)

    def y_of(value: float) -> int:
        return round(bar_top + (scale.high_mm - value) / (scale.high_mm - scale.low_mm) * (bar_height - 1))

    ticks = _nice_ticks(scale.low_mm, scale.high_mm, 7)
    step = float(ticks[1] - ticks[0]) if ticks.size > 1 else 1.0
    for value in ticks:
        y = y_of(float(value))
        draw.line((bar_left + 28, y, bar_left + 33, y), fill=_INK)
        draw.text((bar_left + 37, y), _tick_label(float(value), step), font=_font(15), fill=_INK, anchor="lm")
    for tol in (scale.lower_tol_mm, scale.upper_tol_mm):
        if tol is not None and scale.low_mm <= tol <= scale.high_mm:
            y = y_of(tol)
            draw.line((bar_left, y, bar_left + 27, y), fill=_INK, width=2)
    label = _vertical_text("deviation (mm)", 16, _INK)
    image.paste(label, (bar_left + 100, round(bar_top + (bar_height - label.height) / 2)), label)
    return _png(image)
