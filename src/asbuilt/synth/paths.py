"""Camera paths and object motions: fixed orthographic-ish views, an orbit, a turntable, a conveyor pass.

Camera paths return ``cam_from_world`` poses (OpenCV axes); object motions return
``world_from_object`` poses for :meth:`Scene.with_poses`. Angles are given in degrees (``*_deg``).
For "orthographic-ish" views, put the camera far away with a narrow field of view.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InvalidValueError
from asbuilt.frames import Rigid3

__all__ = ["VIEW_NAMES", "conveyor", "fixed_views", "orbit", "turntable"]

VIEW_NAMES = ("front", "back", "top", "side", "left")
_VIEWS = {
    # name: (direction from the target to the camera, world up in the image)
    "front": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "back": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "top": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    "side": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "left": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
}


def fixed_views(target_mm: npt.ArrayLike, distance_mm: float,
                which: Sequence[str] = ("front", "top", "side")) -> dict[str, Rigid3]:
    """``{name: cam_from_world}`` of cameras ``distance_mm`` from ``target_mm`` on the part's axes.

    ``front`` looks along +y (from -y), ``top`` down -z with +y up in the image, ``side`` along -x
    (from +x); ``back`` and ``left`` are the opposite views of front and side. The first-angle
    drawing views of a part whose front faces -y.
    """
    target = np.asarray(target_mm, dtype=np.float64).reshape(3)
    if not distance_mm > 0:
        raise InvalidValueError(f"fixed_views: distance_mm must be > 0, got {distance_mm}")
    out: dict[str, Rigid3] = {}
    for name in which:
        if name not in _VIEWS:
            raise InvalidValueError(f"fixed_views: unknown view {name!r}", hint=f"use {', '.join(VIEW_NAMES)}")
        direction, up = _VIEWS[name]
        out[name] = Rigid3.look_at(target + distance_mm * np.asarray(direction), target, up)
    return out


def orbit(target_mm: npt.ArrayLike, radius_mm: float, elevation_deg: float, n: int, *,
          start_azimuth_deg: float = -90.0, sweep_deg: float = 360.0) -> list[Rigid3]:
    """``n`` cameras on a circle around ``target_mm`` looking at it (``cam_from_world`` each).

    The circle has radius ``radius_mm`` (distance to the target) at ``elevation_deg`` above the
    horizontal; azimuths start at ``start_azimuth_deg`` (measured from +x towards +y; -90 = in front,
    at -y) and advance by ``sweep_deg / n`` counter-clockwise seen from above.
    """
    target = np.asarray(target_mm, dtype=np.float64).reshape(3)
    if n < 1 or not radius_mm > 0:
        raise InvalidValueError(f"orbit: need n >= 1 and radius_mm > 0, got {n}, {radius_mm}")
    if not -90.0 <= elevation_deg <= 90.0:
        raise InvalidValueError(f"orbit: elevation_deg must lie in [-90, 90], got {elevation_deg}")
    e = math.radians(elevation_deg)
    poses = []
    for i in range(n):
        a = math.radians(start_azimuth_deg + sweep_deg * i / n)
        direction = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
        up = (0.0, 0.0, 1.0) if abs(math.cos(e)) > 1e-9 else (-math.cos(a), -math.sin(a), 0.0)
        poses.append(Rigid3.look_at(target + radius_mm * direction, target, up))
    return poses


def _about_z(angle_rad: float, point: np.ndarray) -> Rigid3:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return Rigid3(rotation, point - rotation @ point)


def turntable(n: int, *, base_pose: Rigid3 | None = None, axis_point_mm: npt.ArrayLike = (0.0, 0.0, 0.0),
              start_deg: float = 0.0, sweep_deg: float = 360.0) -> list[Rigid3]:
    """``n`` object poses (``world_from_object``) turning about the vertical axis through ``axis_point_mm``.

    Pose ``i`` is ``base_pose`` turned by ``start_deg + sweep_deg * i / n`` about +z; the camera stays put.
    """
    if n < 1:
        raise InvalidValueError(f"turntable: n must be >= 1, got {n}")
    base = base_pose or Rigid3.identity()
    point = np.asarray(axis_point_mm, dtype=np.float64).reshape(3)
    return [_about_z(math.radians(start_deg + sweep_deg * i / n), point) @ base for i in range(n)]


def conveyor(n: int, *, base_pose: Rigid3 | None = None, start_mm: float = -100.0, step_mm: float = 25.0,
             direction: npt.ArrayLike = (1.0, 0.0, 0.0)) -> list[Rigid3]:
    """``n`` object poses (``world_from_object``) of a part carried along ``direction`` under a fixed camera.

    Pose ``i`` is ``base_pose`` translated by ``(start_mm + i * step_mm) * direction`` (unit direction).
    """
    if n < 1:
        raise InvalidValueError(f"conveyor: n must be >= 1, got {n}")
    d = np.asarray(direction, dtype=np.float64).reshape(3)
    if np.linalg.norm(d) == 0:
        raise InvalidValueError("conveyor: direction must not be zero")
    d = d / np.linalg.norm(d)
    base = base_pose or Rigid3.identity()
    return [Rigid3(np.eye(3), (start_mm + i * step_mm) * d) @ base for i in range(n)]
