"""Planar profiles (an outline with holes) and the 2D primitives they are described with, in mm.

Orientation is normalised on construction: the outline runs counter-clockwise, holes clockwise
(shapely's and DXF's convention for a polygon seen from +z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InvalidValueError
from asbuilt.geometry._arrays import frozen_array

__all__ = ["Arc2D", "Circle2D", "Line2D", "Profile2D"]


def _signed_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _ring(value: npt.ArrayLike, field: str, *, ccw: bool) -> np.ndarray:
    ring = np.array(frozen_array(value, field, (None, 2), owner="Profile2D"))
    if ring.shape[0] >= 2 and np.array_equal(ring[0], ring[-1]):
        ring = ring[:-1]  # accept closed rings; store them open
    if ring.shape[0] < 3:
        raise InvalidValueError(f"Profile2D.{field}: a ring needs at least 3 distinct points, got {ring.shape[0]}")
    area = _signed_area(ring)
    if area == 0.0:
        raise InvalidValueError(f"Profile2D.{field}: the ring has zero area (collinear points)")
    if (area > 0) != ccw:
        ring = ring[::-1].copy()
    ring.setflags(write=False)
    return ring


@dataclass(frozen=True, slots=True)
class Profile2D:
    """A planar region: one outer boundary and any number of holes.

    Attributes
    ----------
    outline_mm : (N, 2) float64, N >= 3
        Outer boundary, open ring (first point not repeated), counter-clockwise.
    holes_mm : tuple of (M, 2) float64
        Each hole as an open clockwise ring.
    """

    outline_mm: np.ndarray
    holes_mm: tuple[np.ndarray, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "outline_mm", _ring(self.outline_mm, "outline_mm", ccw=True))
        object.__setattr__(
            self,
            "holes_mm",
            tuple(_ring(h, f"holes_mm[{i}]", ccw=False) for i, h in enumerate(self.holes_mm)),
        )

    @property
    def area_mm2(self) -> float:
        """Area of the outline minus the holes, in mm²."""
        return _signed_area(self.outline_mm) + sum(_signed_area(h) for h in self.holes_mm)

    @property
    def perimeter_mm(self) -> float:
        """Length of the outer boundary in mm (holes not included)."""
        ring = np.vstack([self.outline_mm, self.outline_mm[:1]])
        return float(np.linalg.norm(np.diff(ring, axis=0), axis=1).sum())

    def to_shapely(self) -> Any:
        """A ``shapely.Polygon``."""
        from shapely.geometry import Polygon

        return Polygon(self.outline_mm, [h for h in self.holes_mm])

    @classmethod
    def from_shapely(cls, polygon: Any) -> Profile2D:
        """From a ``shapely.Polygon`` (a ``MultiPolygon`` must be split by the caller)."""
        if polygon.geom_type != "Polygon":
            raise InvalidValueError(
                f"Profile2D.from_shapely: expected a Polygon, got a {polygon.geom_type}; "
                "split multi-part regions into one profile each"
            )
        return cls(np.asarray(polygon.exterior.coords), tuple(np.asarray(r.coords) for r in polygon.interiors))


@dataclass(frozen=True, slots=True)
class Line2D:
    """A straight segment from ``start_mm`` (2,) to ``end_mm`` (2,)."""

    start_mm: np.ndarray
    end_mm: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "start_mm", frozen_array(self.start_mm, "start_mm", (2,), owner="Line2D"))
        object.__setattr__(self, "end_mm", frozen_array(self.end_mm, "end_mm", (2,), owner="Line2D"))

    @property
    def length_mm(self) -> float:
        return float(np.linalg.norm(self.end_mm - self.start_mm))


@dataclass(frozen=True, slots=True)
class Circle2D:
    """A full circle: centre (2,) mm and radius in mm (> 0)."""

    center_mm: np.ndarray
    radius_mm: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_mm", frozen_array(self.center_mm, "center_mm", (2,), owner="Circle2D"))
        if not (math.isfinite(self.radius_mm) and self.radius_mm > 0):
            raise InvalidValueError(f"Circle2D.radius_mm: must be finite and > 0, got {self.radius_mm}")

    @property
    def diameter_mm(self) -> float:
        return 2.0 * float(self.radius_mm)


@dataclass(frozen=True, slots=True)
class Arc2D:
    """A circular arc from ``start_angle_rad`` sweeping ``sweep_rad`` (positive = counter-clockwise)."""

    center_mm: np.ndarray
    radius_mm: float
    start_angle_rad: float
    sweep_rad: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_mm", frozen_array(self.center_mm, "center_mm", (2,), owner="Arc2D"))
        if not (math.isfinite(self.radius_mm) and self.radius_mm > 0):
            raise InvalidValueError(f"Arc2D.radius_mm: must be finite and > 0, got {self.radius_mm}")
        if not (math.isfinite(self.sweep_rad) and 0 < abs(self.sweep_rad) <= 2 * math.pi):
            raise InvalidValueError(f"Arc2D.sweep_rad: must be in (0, 2π] in magnitude, got {self.sweep_rad}")

    def point_at(self, angle_rad: float) -> np.ndarray:
        """(2,) point on the circle at ``angle_rad``."""
        return self.center_mm + self.radius_mm * np.array([math.cos(angle_rad), math.sin(angle_rad)])

    @property
    def start_mm(self) -> np.ndarray:
        return self.point_at(self.start_angle_rad)

    @property
    def end_mm(self) -> np.ndarray:
        return self.point_at(self.start_angle_rad + self.sweep_rad)

    @property
    def length_mm(self) -> float:
        return float(abs(self.sweep_rad) * self.radius_mm)
