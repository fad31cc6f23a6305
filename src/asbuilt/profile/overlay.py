"""The overlay image: the photo with the measured outline, holes, fitted primitives and dimension labels."""

from __future__ import annotations

from typing import Any

import numpy as np

from asbuilt.geometry.profile import Circle2D
from asbuilt.profile.fit import sample_primitives

__all__ = ["draw_overlay"]


def _to_image(mapping: Any, points_mm: np.ndarray, height_mm: float) -> np.ndarray:
    """Mat points on ``z = height_mm`` -> distorted pixels of the photo (for drawing)."""
    ideal = mapping.px_from_plane(points_mm, height_mm)
    intr = mapping.intrinsics
    if intr is None or not intr.has_distortion:
        return ideal
    K = intr.K
    y = (ideal[:, 1] - K[1, 2]) / K[1, 1]
    x = (ideal[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return intr.project(np.column_stack([x, y, np.ones(len(x))]))


def draw_overlay(result: Any) -> np.ndarray:
    """(H, W, 3) uint8 BGR: the photo of a :class:`~asbuilt.pipelines.measure.PhotoMeasurement` annotated."""
    import cv2

    img = result.image.copy() if result.image.ndim == 3 else cv2.cvtColor(result.image, cv2.COLOR_GRAY2BGR)
    h, w = img.shape[:2]
    lw = max(1, round(max(h, w) / 900))
    font = 0.4 * max(1.0, max(h, w) / 1000)
    shift = 4
    mult = 1 << shift
    for poly in result.reference.exclude_px:
        cv2.polylines(img, [np.rint(poly * mult).astype(np.int32)], True, (255, 140, 0), lw, cv2.LINE_AA, shift)
    mapping = result.reference.mapping
    thickness = float(result.reference.mapping.reference_height_mm)
    for (outer_px, holes_px), obj in zip(result.rings_px, result.objects, strict=True):
        cv2.polylines(img, [np.rint(outer_px * mult).astype(np.int32)], True, (60, 200, 60), lw, cv2.LINE_AA, shift)
        for hp in holes_px:
            cv2.polylines(img, [np.rint(hp * mult).astype(np.int32)], True, (40, 40, 230), lw, cv2.LINE_AA, shift)
        for prim in obj.primitives:
            ring = sample_primitives([prim], max_chord_mm=0.05)
            px = _to_image(mapping, ring, thickness)
            color = (255, 0, 255) if prim.kind != "line" else (0, 200, 255)
            cv2.polylines(img, [np.rint(px * mult).astype(np.int32)], prim.kind == "circle", color, lw, cv2.LINE_AA,
                          shift)
        corners = _to_image(mapping, np.asarray(obj.bbox["corners_mm"]), thickness)
        cv2.polylines(img, [np.rint(corners * mult).astype(np.int32)], True, (200, 200, 0), lw, cv2.LINE_AA, shift)
        centre = corners.mean(axis=0)
        label = f"{obj.bbox['width_mm']:.3f} x {obj.bbox['height_mm']:.3f} mm"
        cv2.putText(img, label, (int(centre[0]) - 60, int(centre[1])), cv2.FONT_HERSHEY_SIMPLEX, font, (0, 0, 0),
                    lw + 2, cv2.LINE_AA)
        cv2.putText(img, label, (int(centre[0]) - 60, int(centre[1])), cv2.FONT_HERSHEY_SIMPLEX, font,
                    (255, 255, 255), lw, cv2.LINE_AA)
        for hole in obj.holes:
            if hole.circle is None:
                continue
            c = _to_image(mapping, hole.circle.center_mm[None, :], thickness)[0]
            text = f"D{2 * hole.circle.radius_mm:.3f}"
            shape = hole.primitives[0].shape
            if isinstance(shape, Circle2D):
                cv2.drawMarker(img, (int(c[0]), int(c[1])), (40, 40, 230), cv2.MARKER_CROSS, 8 * lw, lw)
            cv2.putText(img, text, (int(c[0]) + 4 * lw, int(c[1]) - 4 * lw), cv2.FONT_HERSHEY_SIMPLEX, font * 0.8,
                        (40, 40, 230), lw, cv2.LINE_AA)
    return img
