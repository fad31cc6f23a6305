"""Pinhole camera intrinsics with Brown–Conrady distortion (OpenCV's model and pixel convention).

Pixels are (x, y) = (column, row) with the origin at the centre of the top-left pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InvalidValueError
from asbuilt.geometry._arrays import frozen_array

__all__ = ["CameraIntrinsics"]

# Newton inversion of the distortion (see CameraIntrinsics.normalize_pixels)
_NEWTON_STEP = 1e-7
_NEWTON_TOL = 1e-15
_NEWTON_ITERATIONS = 30
_NEWTON_CHUNK = 32768

_DIST_LENGTHS = (0, 4, 5, 8)


@dataclass(frozen=True, slots=True)
class CameraIntrinsics:
    """Intrinsics of a pinhole camera.

    Attributes
    ----------
    K : (3, 3) float64
        Camera matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` in pixels.
    dist : (D,) float64
        OpenCV distortion coefficients ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``, D in {0, 4, 5, 8};
        stored padded to 8 (zeros change nothing).
    width, height : int
        Image size in pixels.
    """

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        K = frozen_array(self.K, "K", (3, 3), owner="CameraIntrinsics")
        dist = np.asarray(self.dist, dtype=np.float64).ravel()
        if dist.size not in _DIST_LENGTHS:
            raise InvalidValueError(
                f"CameraIntrinsics.dist: expected 0, 4, 5 or 8 coefficients, got {dist.size}"
            )
        dist = frozen_array(np.pad(dist, (0, 8 - dist.size)), "dist", (8,), owner="CameraIntrinsics")
        if K[0, 0] <= 0 or K[1, 1] <= 0 or np.abs(K[2] - (0.0, 0.0, 1.0)).max() > 0 or K[1, 0] != 0:
            raise InvalidValueError(
                "CameraIntrinsics.K: expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, "
                f"got {K.tolist()}"
            )
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise InvalidValueError(
                f"CameraIntrinsics: image size must be positive, got {self.width}x{self.height}"
            )
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    @classmethod
    def from_fov(cls, width: int, height: int, *, hfov_deg: float, dist: npt.ArrayLike = ()) -> CameraIntrinsics:
        """Square pixels, principal point at the image centre, horizontal field of view ``hfov_deg``."""
        fx = (width / 2.0) / np.tan(np.radians(hfov_deg) / 2.0)
        K = np.array([[fx, 0.0, (width - 1) / 2.0], [0.0, fx, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
        return cls(K, np.asarray(dist, dtype=np.float64), width, height)

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels, the order OpenCV uses."""
        return (self.width, self.height)

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist != 0.0))

    def distort_normalized(self, xy: npt.ArrayLike) -> np.ndarray:
        """Apply the distortion to normalized image coordinates ``(N, 2)`` (``x/z, y/z``) -> ``(N, 2)``.

        The closed form of OpenCV's rational model (``cv2.projectPoints`` computes the same).
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        k1, k2, p1, p2, k3, k4, k5, k6 = self.dist
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.column_stack([xd, yd])

    def project(self, points_cam_mm: npt.ArrayLike) -> np.ndarray:
        """Project points in the camera frame ``(N, 3)`` mm to pixels ``(N, 2)``.

        Points at or behind the camera (z <= 0) project to NaN.
        """
        p = np.asarray(points_cam_mm, dtype=np.float64).reshape(-1, 3)
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = p[:, :2] / p[:, 2:3]
        xy[p[:, 2] <= 0.0] = np.nan
        d = self.distort_normalized(xy) if self.has_distortion else xy
        K = self.K
        u = K[0, 0] * d[:, 0] + K[0, 1] * d[:, 1] + K[0, 2]
        v = K[1, 1] * d[:, 1] + K[1, 2]
        return np.column_stack([u, v])

    def normalize_pixels(self, pixels: npt.ArrayLike) -> np.ndarray:
        """Pixels ``(N, 2)`` -> undistorted normalized coordinates ``(N, 2)`` (``x/z, y/z``).

        The distortion is inverted by a vectorised Newton solver in float64 to machine precision
        (~10x faster than OpenCV's iterative ``undistortPoints`` run to 1e-14, which is the fallback
        where Newton does not converge, e.g. far outside the image). ``project`` of the result returns
        the input pixels to ~1e-9 px.
        """
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        K = self.K
        y = (px[:, 1] - K[1, 2]) / K[1, 1]
        x = (px[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        target = np.column_stack([x, y])
        if not self.has_distortion:
            return target
        out = np.empty_like(target)
        failed: list[np.ndarray] = []
        for start in range(0, len(target), _NEWTON_CHUNK):
            solved, ok = self._newton_undistort(target[start:start + _NEWTON_CHUNK])
            out[start:start + _NEWTON_CHUNK] = solved
            if not ok.all():
                failed.append(start + np.flatnonzero(~ok))
        if failed:
            import cv2

            rest = np.concatenate(failed)
            criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
            fallback = cv2.undistortPoints(px[rest].reshape(-1, 1, 2), self.K, self.dist, None, None, None, criteria)
            out[rest] = np.asarray(fallback, dtype=np.float64).reshape(-1, 2)
        return out

    def _newton_undistort(self, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Solve ``distort_normalized(x) = target`` for ``(M, 2)`` targets; returns ``(x, converged)``.

        Written by hand because OpenCV only offers a fixed-point iteration, which converges slowly (and
        not at all for strong distortion) at the 1e-15 precision the renderers need.
        """
        x = target.copy()
        h = _NEWTON_STEP
        tol = _NEWTON_TOL * (1.0 + np.abs(target).max(axis=1))
        dx_h, dy_h = np.array([h, 0.0]), np.array([0.0, h])
        converged = np.zeros(len(x), dtype=bool)
        for _ in range(_NEWTON_ITERATIONS):
            f = self.distort_normalized(x) - target
            converged = np.abs(f).max(axis=1) <= tol
            if converged.all():
                break
            fx = (self.distort_normalized(x + dx_h) - target - f) / h
            fy = (self.distort_normalized(x + dy_h) - target - f) / h
            det = fx[:, 0] * fy[:, 1] - fy[:, 0] * fx[:, 1]
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                step = np.column_stack([(fy[:, 1] * f[:, 0] - fy[:, 0] * f[:, 1]) / det,
                                        (fx[:, 0] * f[:, 1] - fx[:, 1] * f[:, 0]) / det])
            step[converged | ~np.isfinite(step).all(axis=1)] = 0.0
            x -= step
        f = self.distort_normalized(x) - target
        return x, np.abs(f).max(axis=1) <= 1e-13 * (1.0 + np.abs(target).max(axis=1))

    def undistort_points(self, pixels: npt.ArrayLike) -> np.ndarray:
        """Distorted pixels ``(N, 2)`` -> the pixels an ideal (distortion-free) camera with the same K sees."""
        xy = self.normalize_pixels(pixels)
        K = self.K
        return np.column_stack([K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2], K[1, 1] * xy[:, 1] + K[1, 2]])

    def unproject(self, pixels: npt.ArrayLike, depth_mm: npt.ArrayLike | None = None) -> np.ndarray:
        """Pixels ``(N, 2)`` -> camera-frame rays or points ``(N, 3)``.

        Without ``depth_mm``: unit-length viewing directions. With ``depth_mm`` ``(N,)``: the points at
        that depth (z, not range) along each ray, in mm.
        """
        xy = self.normalize_pixels(pixels)
        rays = np.column_stack([xy, np.ones(len(xy))])
        if depth_mm is None:
            return rays / np.linalg.norm(rays, axis=1, keepdims=True)
        depth = np.asarray(depth_mm, dtype=np.float64).reshape(-1)
        if depth.shape[0] != rays.shape[0]:
            raise InvalidValueError(
                f"CameraIntrinsics.unproject: depth_mm has {depth.shape[0]} values for {rays.shape[0]} pixels"
            )
        return rays * depth[:, None]

    def scaled(self, factor: float) -> CameraIntrinsics:
        """The same camera at ``factor`` times the resolution (pixel-centre convention kept)."""
        K = self.K.copy()
        K[0, 0] *= factor
        K[0, 1] *= factor
        K[1, 1] *= factor
        K[0, 2] = (K[0, 2] + 0.5) * factor - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * factor - 0.5
        return CameraIntrinsics(K, self.dist, round(self.width * factor), round(self.height * factor))

    def to_dict(self) -> dict[str, object]:
        """JSON form: ``{"K": 3x3, "dist": [8], "size": [width, height]}``."""
        return {"K": self.K.tolist(), "dist": self.dist.tolist(), "size": [self.width, self.height]}

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> CameraIntrinsics:
        """Inverse of :meth:`to_dict`."""
        try:
            size = data["size"]
            if not isinstance(size, (list, tuple)) or len(size) != 2:
                raise ValueError(f"size must be [width, height], got {size!r}")
            return cls(np.asarray(data["K"]), np.asarray(data.get("dist", ())), int(size[0]), int(size[1]))
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidValueError(
                f"camera intrinsics: expected keys K, dist, size=[width, height] ({exc})"
            ) from None
