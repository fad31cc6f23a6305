"""Figures of an inspection: the deviation colour map, its histogram, and colour-map snapshots.

Colours: a diverging map centred on zero, blue for missing material (negative), red for excess
(positive), white-ish near nominal; points beyond the colour range take the end colours, points
with no deviation (excluded) are grey.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["ColorScale", "colors_for", "histogram_png", "snapshots_png"]

_EXCLUDED_RGB = np.array([150, 150, 150], np.uint8)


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


def _cmap():  # returns a matplotlib Colormap; matplotlib loads lazily
    import matplotlib

    return matplotlib.colormaps["RdBu_r"]


def colors_for(distance_mm: npt.ArrayLike, scale: ColorScale) -> np.ndarray:
    """(N,) deviations in mm -> (N, 3) uint8 RGB; NaN -> grey.

    The colour map's table is turned into bytes once and indexed as matplotlib indexes it (``t * N``,
    clipped): the same colours as calling the map on every value, ~10x faster on a million points.
    """
    d = np.asarray(distance_mm, dtype=np.float64)
    t = np.clip((d - scale.low_mm) / (scale.high_mm - scale.low_mm), 0.0, 1.0)
    cmap = _cmap()
    table = (cmap(np.arange(cmap.N))[:, :3] * 255.0).round().astype(np.uint8)  # integers index the table
    rgb = table[np.minimum((np.nan_to_num(t, nan=0.5) * cmap.N).astype(np.int64), cmap.N - 1)]
    rgb[~np.isfinite(d)] = _EXCLUDED_RGB
    return rgb


def histogram_png(distance_mm: npt.ArrayLike, scale: ColorScale, *, width_px: int = 900) -> bytes:
    """PNG bytes of the deviation histogram, bars coloured like the map, tolerance limits drawn."""
    import io

    from matplotlib.figure import Figure  # not pyplot: no global figure state, ~0.2 s less to import

    d = np.asarray(distance_mm, dtype=np.float64)
    d = d[np.isfinite(d)]
    fig = Figure(figsize=(width_px / 100, 3.6), dpi=100)
    ax = fig.subplots()
    # the range covers the colour scale and 99.8 % of the points; the rest is counted in the title
    tails = np.percentile(d, [0.1, 99.9]) if d.size else np.array([scale.low_mm, scale.high_mm])
    low, high = min(scale.low_mm, float(tails[0])), max(scale.high_mm, float(tails[1]))
    counts, edges = np.histogram(d, bins=80, range=(low, high))
    beyond = int(d.size - counts.sum())
    if beyond:
        ax.set_title(f"{beyond} point(s) beyond the plotted range ({d.min():+.3f} … {d.max():+.3f} mm)",
                     fontsize=9, color="#555")
    centres = 0.5 * (edges[:-1] + edges[1:])
    colors = colors_for(centres, scale) / 255.0
    ax.bar(centres, counts, width=np.diff(edges), color=colors, edgecolor="none")
    for tol, label in ((scale.lower_tol_mm, "lower"), (scale.upper_tol_mm, "upper")):
        if tol is not None:
            ax.axvline(tol, color="#333", linestyle="--", linewidth=1)
            ax.annotate(f"{label} {tol:+.3g} mm", (tol, ax.get_ylim()[1]), xytext=(3, -12),
                        textcoords="offset points", fontsize=8, color="#333")
    ax.set_xlabel("signed deviation (mm): negative = missing material, positive = excess")
    ax.set_ylabel("points")
    ax.spines[["top", "right"]].set_visible(False)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    return buffer.getvalue()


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


def snapshots_png(points_mm: npt.ArrayLike, distance_mm: npt.ArrayLike, scale: ColorScale, *,
                  views: tuple[str, ...] = ("top", "front", "side", "iso"), size_px: int = 520,
                  max_points: int = 300_000, rng: int = 0) -> bytes:
    """PNG bytes: the colour-mapped measured points seen from several directions, with a colour bar in mm."""
    import io

    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    points = np.asarray(points_mm, dtype=np.float64)
    d = np.asarray(distance_mm, dtype=np.float64)
    finite = np.isfinite(points).all(axis=1) & np.isfinite(d)  # excluded points (table, clutter) not drawn
    points, d = points[finite], d[finite]
    if len(points) > max_points:
        pick = np.random.default_rng(rng).choice(len(points), max_points, replace=False)
        points, d = points[pick], d[pick]
    rgb = colors_for(d, scale)
    fig = Figure(figsize=(3.2 * len(views) + 1.0, 3.6), dpi=120)
    axes = fig.subplots(1, len(views))
    for ax, view in zip(np.atleast_1d(axes), views, strict=True):
        ax.imshow(_splat(points, rgb, view, size_px))
        ax.set_title(view, fontsize=10)
        ax.axis("off")
    mappable = ScalarMappable(norm=Normalize(scale.low_mm, scale.high_mm), cmap=_cmap())
    bar = fig.colorbar(mappable, ax=list(np.atleast_1d(axes)), fraction=0.025, pad=0.02)
    bar.set_label("deviation (mm)")
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", bbox_inches="tight")
    return buffer.getvalue()
