"""A posed pinhole camera (intrinsics + ``cam_from_world``) and exact ray generation from pixels.

The same model serves as a projector (an "inverse camera": a world point lights the projector pixel
it projects to), see :mod:`asbuilt.synth.projector`.

Rays go through the undistorted normalized coordinates of the pixels
(:meth:`CameraIntrinsics.normalize_pixels`, exact to machine precision), so ``project`` of a ray
returns its pixel to ~1e-9 px.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InvalidValueError
from asbuilt.frames import Rigid3
from asbuilt.geometry.camera import CameraIntrinsics

__all__ = ["PinholeCamera", "pixel_grid", "transform_points"]



def pixel_grid(width: int, height: int, rows: slice | None = None) -> np.ndarray:
    """Pixel centres ``(N, 2)`` float64 (x, y) of the image, row by row (x fastest), optionally some rows only."""
    r = range(height)[rows] if rows is not None else range(height)
    ys, xs = np.meshgrid(np.arange(r.start, r.stop, r.step, dtype=np.float64), np.arange(width, dtype=np.float64),
                         indexing="ij")
    return np.column_stack([xs.ravel(), ys.ravel()])


def transform_points(b_from_a: Rigid3, points: np.ndarray) -> np.ndarray:
    """``b_from_a.apply(points)`` for (N, 3) points, written out per column (faster than a (N, 3) @ (3, 3) matmul)."""
    R, t = b_from_a.rotation, b_from_a.translation_mm
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    return np.column_stack([R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0],
                            R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1],
                            R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2]])


@dataclass(frozen=True, slots=True)
class PinholeCamera:
    """A camera (or projector) with intrinsics and a pose.

    Attributes
    ----------
    intrinsics : CameraIntrinsics
        K, Brown–Conrady distortion, image size.
    cam_from_world : Rigid3
        World -> camera frame (OpenCV axes: +z forward, +x right, +y down in the image).
    """

    intrinsics: CameraIntrinsics
    cam_from_world: Rigid3

    def __post_init__(self) -> None:
        if not isinstance(self.intrinsics, CameraIntrinsics) or not isinstance(self.cam_from_world, Rigid3):
            raise InvalidValueError("PinholeCamera: expected CameraIntrinsics and a Rigid3 cam_from_world")

    @classmethod
    def look_at(cls, intrinsics: CameraIntrinsics, eye_mm: npt.ArrayLike, target_mm: npt.ArrayLike,
                up: npt.ArrayLike = (0.0, 0.0, 1.0)) -> PinholeCamera:
        """A camera at ``eye_mm`` looking at ``target_mm`` with world ``up`` upwards in the image."""
        return cls(intrinsics, Rigid3.look_at(eye_mm, target_mm, up))

    @property
    def width(self) -> int:
        return self.intrinsics.width

    @property
    def height(self) -> int:
        return self.intrinsics.height

    @property
    def center_world_mm(self) -> np.ndarray:
        """(3,) position of the optical centre in the world (mm)."""
        return -self.cam_from_world.rotation.T @ self.cam_from_world.translation_mm

    @property
    def world_from_cam(self) -> Rigid3:
        return self.cam_from_world.inverse()

    def project(self, points_world_mm: npt.ArrayLike) -> np.ndarray:
        """World points (N, 3) mm -> pixels (N, 2) (NaN behind the camera)."""
        points = np.asarray(points_world_mm, dtype=np.float64).reshape(-1, 3)
        return self.intrinsics.project(transform_points(self.cam_from_world, points))

    def normalized(self, pixels: npt.ArrayLike) -> np.ndarray:
        """Pixels (N, 2) -> undistorted normalized coordinates (N, 2) ``(x/z, y/z)``, exact."""
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        return self.intrinsics.normalize_pixels(px)

    def rays_cam(self, pixels: npt.ArrayLike) -> np.ndarray:
        """Camera-frame ray directions (N, 3) with z = 1 (so a hit distance along them is the depth)."""
        xy = self.normalized(pixels)
        return np.column_stack([xy, np.ones(len(xy))])

    def rays_world(self, pixels: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """``(origin (3,), directions (N, 3))`` in the world; each direction has camera-frame z = 1.

        The hit distance ``t`` along such a direction is the hit's depth (camera z) in mm.
        """
        xy = self.normalized(pixels)
        R = self.cam_from_world.rotation  # world direction = R^T @ (x, y, 1)
        directions = np.column_stack([R[0, 0] * xy[:, 0] + R[1, 0] * xy[:, 1] + R[2, 0],
                                      R[0, 1] * xy[:, 0] + R[1, 1] * xy[:, 1] + R[2, 1],
                                      R[0, 2] * xy[:, 0] + R[1, 2] * xy[:, 1] + R[2, 2]])
        return self.center_world_mm, directions

    def depth_of(self, points_world_mm: npt.ArrayLike) -> np.ndarray:
        """Depth (camera z, mm) of world points (N, 3) -> (N,)."""
        return transform_points(self.cam_from_world, np.asarray(points_world_mm, dtype=np.float64).reshape(-1, 3))[:, 2]

    def to_dict(self, pose_key: str = "cam_from_world") -> dict[str, Any]:
        """JSON form ``{"K", "dist", "size", "cam_from_world": 4x4 row-major}`` (the pose key can be renamed)."""
        return {**self.intrinsics.to_dict(), pose_key: self.cam_from_world.to_list()}

    @classmethod
    def from_dict(cls, data: dict[str, Any], pose_key: str = "cam_from_world") -> PinholeCamera:
        """Inverse of :meth:`to_dict`."""
        if pose_key not in data:
            raise InvalidValueError(f"camera: missing key {pose_key!r}")
        return cls(CameraIntrinsics.from_dict(data), Rigid3.from_matrix(np.asarray(data[pose_key], dtype=np.float64)))
