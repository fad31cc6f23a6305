"""From image pixels to millimetres on the table: a plane homography plus the camera's centre.

A reference (ArUco mat, circle sticker, board) gives ``ref_from_px``: the homography from
*undistorted* pixels to the plane ``z = reference_height_mm`` of the mat frame (x, y on the table,
z up towards the camera). Points on another plane parallel to the table, ``z = h`` (the top face of
a part of known thickness), follow exactly from the camera's centre ``C = (Nx, Ny, Hc)``: the ray
through a pixel meets the plane ``z = h`` at ``N + (X_ref - N) (Hc - h) / (Hc - h_ref)``, where
``X_ref`` is where it meets the reference plane. :meth:`PlaneMapping.to_plane` does this.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InvalidValueError
from asbuilt.geometry.camera import CameraIntrinsics

__all__ = ["PlaneMapping", "Reference", "apply_homography", "camera_center_from_homography", "estimate_focal_px"]


def apply_homography(H: np.ndarray, points: npt.ArrayLike) -> np.ndarray:
    """Points (N, 2) through the 3x3 homography ``H`` -> (N, 2)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    q = p @ H[:, :2].T + H[:, 2]
    return q[:, :2] / q[:, 2:3]


def estimate_focal_px(img_from_plane: np.ndarray, width: int, height: int) -> float | None:
    """Focal length (px) from one plane homography, principal point at the image centre, square pixels.

    Zhang's two constraints on ``K^-1 H`` (orthogonal columns of equal length) solved for ``1/f^2``
    in the least-squares sense. None when the view is too close to fronto-parallel for the
    constraints to determine ``f`` (tilt below a few degrees) or the result is implausible.
    """
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    T = np.array([[1.0, 0.0, -cx], [0.0, 1.0, -cy], [0.0, 0.0, 1.0]])
    G = T @ img_from_plane
    g1, g2 = G[:, 0], G[:, 1]
    # (g1x g2x + g1y g2y) w + g1z g2z = 0 ; (g1x^2 + g1y^2 - g2x^2 - g2y^2) w + g1z^2 - g2z^2 = 0, w = 1/f^2
    a = np.array([g1[0] * g2[0] + g1[1] * g2[1], g1[0] ** 2 + g1[1] ** 2 - g2[0] ** 2 - g2[1] ** 2])
    b = -np.array([g1[2] * g2[2], g1[2] ** 2 - g2[2] ** 2])
    norm = float(a @ a)
    if norm == 0.0:
        return None
    w = float(a @ b) / norm
    if not w > 0:
        return None
    f = 1.0 / math.sqrt(w)
    # the constraints vanish for a fronto-parallel view: demand that they carry signal
    signal = math.sqrt(float(b @ b)) / (math.sqrt(norm) * w)
    if not (0.2 * width < f < 10.0 * width) or signal < 1e-3:
        return None
    return f


@dataclass(frozen=True, slots=True)
class PlaneMapping:
    """Pixels -> mat-frame millimetres.

    Attributes
    ----------
    ref_from_px : (3, 3) float64
        Homography from undistorted pixels to the reference plane (mm).
    reference_height_mm : float
        Height of the reference plane above the table (0 for a mat or a board on the table; the part's
        thickness for a sticker on the part's top face).
    camera_center_mm : (3,) float64
        Optical centre in the mat frame (``z`` = height above the table).
    camera_center_exact : bool
        True when it comes from calibrated intrinsics and a full pose; False when it is an estimate.
    intrinsics : CameraIntrinsics or None
        Lens model used to undistort pixels first (None = pixels taken as they are).
    method : str
        ``"aruco"``, ``"circle"`` or ``"board"``.
    mm_per_px : float
        Scale at the reference plane near the reference.
    uncertainty_mm_per_px : float
        Standard uncertainty of ``mm_per_px``.
    rectified : bool
        True when the homography removes perspective (marker/board), False for a similarity (sticker).
    details : dict
        JSON-ready facts about the reference (ids found, reprojection error, ellipse...).
    """

    ref_from_px: np.ndarray
    reference_height_mm: float
    camera_center_mm: np.ndarray
    camera_center_exact: bool
    intrinsics: CameraIntrinsics | None
    method: str
    mm_per_px: float
    uncertainty_mm_per_px: float
    rectified: bool
    details: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        H = np.array(self.ref_from_px, dtype=np.float64)
        C = np.array(self.camera_center_mm, dtype=np.float64).reshape(-1)
        if H.shape != (3, 3) or not np.isfinite(H).all():
            raise InvalidValueError(f"PlaneMapping.ref_from_px: expected a finite (3, 3) homography, got {H.shape}")
        if C.shape != (3,) or not np.isfinite(C).all():
            raise InvalidValueError(f"PlaneMapping.camera_center_mm: expected finite shape (3,), got {C.shape}")
        if not C[2] > self.reference_height_mm:
            raise InvalidValueError("PlaneMapping: the camera must lie above the reference plane")
        H.setflags(write=False)
        C.setflags(write=False)
        object.__setattr__(self, "ref_from_px", H)
        object.__setattr__(self, "camera_center_mm", C)

    def undistort(self, pixels: npt.ArrayLike) -> np.ndarray:
        """Pixels (N, 2) -> the pixels of an ideal lens (identity without intrinsics)."""
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        if self.intrinsics is None or not self.intrinsics.has_distortion or len(px) == 0:
            return px
        return self.intrinsics.undistort_points(px)

    def to_plane(self, pixels: npt.ArrayLike, height_mm: float | npt.ArrayLike = 0.0) -> np.ndarray:
        """Pixels (N, 2) -> mat-frame (N, 2) mm on the plane ``z = height_mm`` (scalar or (N,))."""
        ref = apply_homography(self.ref_from_px, self.undistort(pixels))
        C = self.camera_center_mm
        h = np.asarray(height_mm, dtype=np.float64)
        factor = (C[2] - h) / (C[2] - self.reference_height_mm)
        return C[:2] + (ref - C[:2]) * np.reshape(factor, (-1, 1)) if h.ndim else C[:2] + (ref - C[:2]) * factor

    def px_from_plane(self, points_mm: npt.ArrayLike, height_mm: float = 0.0) -> np.ndarray:
        """Inverse of :meth:`to_plane` for display: mat points (N, 2) on ``z = height_mm`` -> undistorted pixels."""
        p = np.asarray(points_mm, dtype=np.float64).reshape(-1, 2)
        C = self.camera_center_mm
        ref = C[:2] + (p - C[:2]) * (C[2] - self.reference_height_mm) / (C[2] - height_mm)
        return apply_homography(np.linalg.inv(self.ref_from_px), ref)

    def to_dict(self) -> dict[str, Any]:
        """The ``scale`` object of ``measurement.json`` (plus the mapping itself)."""
        return {"method": self.method, "mm_per_px": float(self.mm_per_px), "rectified": bool(self.rectified),
                "uncertainty_mm_per_px": float(self.uncertainty_mm_per_px),
                "reference_height_mm": float(self.reference_height_mm),
                "camera_center_mm": self.camera_center_mm.tolist(), "camera_center_exact": self.camera_center_exact,
                "ref_from_px": self.ref_from_px.tolist(), "undistorted": self.intrinsics is not None,
                "details": self.details}


def camera_center_from_homography(ref_from_px: np.ndarray, intrinsics: CameraIntrinsics | None, width: int,
                                  height: int, *, default_hfov_deg: float = 55.0
                                  ) -> tuple[np.ndarray, bool, str | None]:
    """Camera centre in the reference-plane frame from the plane homography.

    With intrinsics the pose is exact (``K^-1 H`` = ``[r1 r2 t]`` up to scale). Without, the focal
    length is estimated from the homography (:func:`estimate_focal_px`) or, when the view is too
    straight for that, taken from ``default_hfov_deg``; a message says so.
    Returns ``(centre (3,), exact, message)``.
    """
    img_from_ref = np.linalg.inv(ref_from_px)
    message = None
    if intrinsics is not None:
        K = intrinsics.K
        exact = True
    else:
        f = estimate_focal_px(img_from_ref, width, height)
        exact = False
        if f is None:
            f = (width / 2.0) / math.tan(math.radians(default_hfov_deg) / 2.0)
            message = (f"no --calibration and the view is too straight to estimate the focal length: assumed a "
                       f"{default_hfov_deg:.0f}° horizontal field of view for the perspective correction of "
                       "heights above the reference plane")
        K = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
    M = np.linalg.inv(K) @ img_from_ref
    scale = 2.0 / (np.linalg.norm(M[:, 0]) + np.linalg.norm(M[:, 1]))
    M = M * scale
    if M[2, 2] < 0:  # the plane's origin must lie in front of the camera
        M = -M
    r1, r2, t = M[:, 0], M[:, 1], M[:, 2]
    r3 = np.cross(r1, r2)
    R = np.column_stack([r1, r2, r3])
    u, _, vt = np.linalg.svd(R)
    R = u @ vt
    center = -R.T @ t
    if center[2] < 0:  # z of the mat frame points up, towards the camera
        center = center * np.array([1.0, 1.0, -1.0])
    return center, exact, message


@dataclass(frozen=True, slots=True)
class Reference:
    """A reference found in a photo.

    Attributes
    ----------
    mapping : PlaneMapping
    exclude_px : tuple of (K, 2) float64
        Image polygons (distorted pixels) covering the reference (markers, sticker, board): never parts.
    region_px : (K, 2) float64 or None
        Image polygon the parts are looked for in (the mat inside its markers), None for the whole image.
    """

    mapping: PlaneMapping
    exclude_px: tuple[np.ndarray, ...] = ()
    region_px: np.ndarray | None = None
