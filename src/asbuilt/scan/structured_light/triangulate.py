"""Triangulation: decoded camera -> projector correspondences to 3D points in the camera frame.

With both projector axes decoded the point is the one on the camera pixel's ray closest to the
projector pixel's ray (*ray–ray*): the camera ray goes through an exact pixel centre, the projector
ray carries the decoding noise, so the point stays on its pixel's ray (an organised grid) and the
distance between the rays is a per-point quality. With one axis (column codes) the point is where
the camera ray meets the plane of light of that projector column (*ray–plane*); with projector
distortion a column is not a plane, so the row it falls on is estimated from the point and the
intersection repeated (three passes reach 1e-6 px).

Both are written by hand: ``cv2.triangulatePoints`` is a linear DLT on two full 2D observations,
it has no ray–plane form, no per-point gap, and its homogeneous solution is not the closest point
on the exact camera ray. Points come out in the camera frame (OpenCV axes: +x right, +y down,
+z forward), millimetres, keeping the camera's pixel grid: ``(H, W, 3)`` with NaN where nothing was
triangulated.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from asbuilt.errors import CalibrationError, InputError, InvalidValueError
from asbuilt.frames import Rigid3
from asbuilt.geometry.camera import CameraIntrinsics
from asbuilt.scan.structured_light.decode import Decoded

__all__ = [
    "CALIBRATION_SCHEMA",
    "ProCamCalibration",
    "Triangulation",
    "grid_outlier_mask",
    "incidence_cosines",
    "pixel_rays",
    "triangulate",
    "triangulate_pairs",
]

CALIBRATION_SCHEMA = "asbuilt.sl.calibration/1"


@dataclass(frozen=True, slots=True)
class ProCamCalibration:
    """A calibrated camera–projector pair.

    Attributes
    ----------
    camera, projector : CameraIntrinsics
        The projector's intrinsics describe its pattern image (its "sensor").
    projector_from_camera : Rigid3
        Camera frame -> projector frame (mm).
    rms_px : dict of str to float
        Reprojection RMS of the calibration (``camera``, ``projector``, ``stereo``), px.
    info : dict
        Anything else the calibration recorded (views used, board, corners per view).
    """

    camera: CameraIntrinsics
    projector: CameraIntrinsics
    projector_from_camera: Rigid3
    rms_px: dict[str, float] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def baseline_mm(self) -> float:
        """Distance between the camera's and the projector's optical centres."""
        return float(np.linalg.norm(self.projector_from_camera.inverse().translation_mm))

    def to_dict(self) -> dict[str, Any]:
        """``calib.json``: ``{"schema", "camera": {"K", "dist", "size"}, "projector": {...},
        "projector_from_camera": 4x4, "rms_px": {...}, "baseline_mm", "info"}``."""
        return {"schema": CALIBRATION_SCHEMA, "camera": self.camera.to_dict(), "projector": self.projector.to_dict(),
                "projector_from_camera": self.projector_from_camera.to_list(),
                "rms_px": {k: float(v) for k, v in self.rms_px.items()}, "baseline_mm": self.baseline_mm,
                "info": self.info}

    @classmethod
    def from_dict(cls, data: Any, where: str = "calibration") -> ProCamCalibration:
        """Inverse of :meth:`to_dict` (``schema`` optional, so hand-written files work)."""
        if not isinstance(data, dict):
            raise InputError(f"{where}: expected a JSON object, got {type(data).__name__}")
        try:
            camera = CameraIntrinsics.from_dict(data["camera"])
            projector = CameraIntrinsics.from_dict(data["projector"])
            pose = Rigid3.from_matrix(np.asarray(data["projector_from_camera"], dtype=np.float64))
        except KeyError as exc:
            raise InputError(f"{where}: missing {exc}", hint="expected keys camera, projector, projector_from_camera "
                             "(as written by `asbuilt sl calibrate`)") from None
        except (InvalidValueError, ValueError, TypeError) as exc:
            raise InputError(f"{where}: {exc}") from None
        rms = {str(k): float(v) for k, v in dict(data.get("rms_px", {})).items()}
        return cls(camera, projector, pose, rms, dict(data.get("info", {})))

    def check_sizes(self, camera_size: tuple[int, int], projector_size: tuple[int, int], *, where: str) -> None:
        """:class:`CalibrationError` when the capture's camera or projector size differs from the calibration's."""
        if tuple(camera_size) != self.camera.size:
            raise CalibrationError(
                f"{where}: the frames are {camera_size[0]}x{camera_size[1]} but the camera was calibrated at "
                f"{self.camera.width}x{self.camera.height}",
                hint="capture at the calibrated resolution, or calibrate again at this one")
        if tuple(projector_size) != self.projector.size:
            raise CalibrationError(
                f"{where}: the patterns are {projector_size[0]}x{projector_size[1]} but the projector was calibrated "
                f"at {self.projector.width}x{self.projector.height}",
                hint="generate the patterns for the calibrated projector size, or calibrate again")


@dataclass(frozen=True, slots=True)
class Triangulation:
    """3D points on the camera's pixel grid.

    Attributes
    ----------
    points_mm : (H, W, 3) float64
        Camera frame, NaN where no point.
    valid : (H, W) bool
    ray_gap_mm : (H, W) float64
        Distance between the camera and projector rays (ray–ray), NaN for ray–plane or no point.
    angle_rad : (H, W) float64
        Angle between the camera ray and the projector ray (small angles triangulate poorly).
    method : str
        ``"ray-ray"`` or ``"ray-plane-x"`` / ``"ray-plane-y"``.
    """

    points_mm: np.ndarray
    valid: np.ndarray
    ray_gap_mm: np.ndarray
    angle_rad: np.ndarray
    method: str

    @property
    def depth_mm(self) -> np.ndarray:
        """(H, W) float64 camera-frame z, NaN where no point."""
        return self.points_mm[..., 2]


def pixel_rays(intrinsics: CameraIntrinsics, pixels: np.ndarray) -> np.ndarray:
    """Rays ``(N, 3)`` with z = 1 (undistorted normalized coordinates) through pixels ``(N, 2)``."""
    xy = normalize_fast(intrinsics, pixels)
    return np.column_stack([xy, np.ones(len(xy))])


def normalize_fast(intrinsics: CameraIntrinsics, pixels: np.ndarray) -> np.ndarray:
    """Pixels ``(N, 2)`` -> undistorted normalized coordinates, like :meth:`CameraIntrinsics.normalize_pixels`.

    That method runs OpenCV's iterative ``undistortPoints`` for up to 200 iterations to 1e-14, about
    0.6 us per point (1.4 s per 2 MP frame); stopping at 1e-12 takes a fifth of the time and leaves
    ~1e-12 px, far below any decoding noise.
    """
    import cv2

    px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    if not intrinsics.has_distortion:
        return intrinsics.normalize_pixels(px)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
    out = cv2.undistortPoints(px.reshape(-1, 1, 2), intrinsics.K, intrinsics.dist, None, None, None, criteria)
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def triangulate(decoded: Decoded, calibration: ProCamCalibration, *, min_angle_deg: float = 1.0,
                max_gap_mm: float | None = None) -> Triangulation:
    """Triangulate every valid decoded pixel.

    Parameters
    ----------
    decoded : Decoded
    calibration : ProCamCalibration
        Its camera size must be the capture's (checked).
    min_angle_deg : float
        Points whose rays meet at a smaller angle are dropped (depth is ill-conditioned there).
    max_gap_mm : float, optional
        Ray–ray only: drop points whose rays pass farther apart (default: half a projector pixel's
        footprint at the point's depth; the median gap is ~0.05 px, mixed pixels at edges reach
        several pixels).
    """
    h, w = decoded.shape
    calibration.check_sizes((w, h), decoded.projector_size, where="decoded capture")
    rows, cols = np.nonzero(decoded.valid)
    xp = decoded.projector_x[rows, cols]
    yp = decoded.projector_y[rows, cols]
    has_x, has_y = "x" in decoded.axes, "y" in decoded.axes
    pixels = np.empty((len(rows), 2))
    pixels[:, 0], pixels[:, 1] = cols, rows
    nxy = normalize_fast(calibration.camera, pixels)
    del pixels
    rx, ry = nxy[:, 0], nxy[:, 1]  # camera rays (rx, ry, 1)
    T = calibration.projector_from_camera
    R, t = T.rotation, T.translation_mm
    proj = calibration.projector
    c = -R.T @ t  # projector centre in the camera frame
    gap = np.full(len(rows), np.nan)
    if has_x and has_y:
        method = "ray-ray"
        pq = np.empty((len(xp), 2))
        pq[:, 0], pq[:, 1] = xp, yp
        q = normalize_fast(proj, pq)
        del pq
        # projector ray directions in the camera frame: d = R^T q (component-wise: fewer temporaries)
        dx = R[0, 0] * q[:, 0] + R[1, 0] * q[:, 1] + R[2, 0]
        dy = R[0, 1] * q[:, 0] + R[1, 1] * q[:, 1] + R[2, 1]
        dz = R[0, 2] * q[:, 0] + R[1, 2] * q[:, 1] + R[2, 2]
        del q
        # closest point on the camera ray s * r to the projector ray c + u * d
        a = rx * rx + ry * ry + 1.0
        b = rx * dx + ry * dy + dz
        cc = dx * dx + dy * dy + dz * dz
        rc = rx * c[0] + ry * c[1] + c[2]
        dc = dx * c[0] + dy * c[1] + dz * c[2]
        den = a * cc - b * b
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (rc * cc - b * dc) / den
            u = (b * rc - a * dc) / den
        gap = np.sqrt((s * rx - c[0] - u * dx) ** 2 + (s * ry - c[1] - u * dy) ** 2 + (s - c[2] - u * dz) ** 2)
    else:
        axis = "x" if has_x else "y"
        method = f"ray-plane-{axis}"
        coord = xp if has_x else yp
        centre = proj.K[1, 2] if has_x else proj.K[0, 2]
        other = np.full(len(rows), centre)
        Rr = np.column_stack([R[i, 0] * rx + R[i, 1] * ry + R[i, 2] for i in range(3)])  # R @ (rx, ry, 1)
        s = np.zeros(len(rows))
        for _ in range(3 if proj.has_distortion else 1):
            pix = np.column_stack([coord, other]) if has_x else np.column_stack([other, coord])
            q = pixel_rays(proj, pix)
            # plane through the projector centre holding the rays of this column: n . X_p = 0 with
            # n = (1, 0, -u) for a column (u = its normalized x), (0, 1, -v) for a row
            k = 0 if has_x else 1
            with np.errstate(divide="ignore", invalid="ignore"):
                s = -(t[k] - q[:, k] * t[2]) / (Rr[:, k] - q[:, k] * Rr[:, 2])
            if proj.has_distortion:
                moved = proj.project(Rr * s[:, None] + t)
                other = moved[:, 1] if has_x else moved[:, 0]
                other = np.where(np.isfinite(other), other, centre)
        dx, dy, dz = s * rx - c[0], s * ry - c[1], s - c[2]
    pz = s
    with np.errstate(invalid="ignore", divide="ignore"):
        cosang = (rx * dx + ry * dy + dz) / np.sqrt((rx * rx + ry * ry + 1.0) * (dx * dx + dy * dy + dz * dz))
    angle = np.arccos(np.clip(cosang, -1.0, 1.0))
    ok = np.isfinite(pz) & (pz > 0) & (angle >= np.radians(min_angle_deg))
    if method == "ray-ray":
        limit = (0.5 * pz / proj.K[0, 0]) if max_gap_mm is None else np.full(len(pz), float(max_gap_mm))
        ok &= gap <= np.maximum(limit, 1e-9)
    rr, cc_ = rows[ok], cols[ok]
    points = np.full((h, w, 3), np.nan)
    so = s[ok]
    points[rr, cc_, 0] = so * rx[ok]
    points[rr, cc_, 1] = so * ry[ok]
    points[rr, cc_, 2] = so
    valid = np.zeros((h, w), dtype=bool)
    valid[rr, cc_] = True
    gap_map = np.full((h, w), np.nan)
    gap_map[rr, cc_] = gap[ok]
    angle_map = np.full((h, w), np.nan)
    angle_map[rr, cc_] = angle[ok]
    for a_ in (points, valid, gap_map, angle_map):
        a_.setflags(write=False)
    return Triangulation(points, valid, gap_map, angle_map, method)


def grid_outlier_mask(points_mm: np.ndarray, valid: np.ndarray, *, focal_px: float, max_edge_factor: float = 6.0,
                      min_neighbors: int = 4) -> np.ndarray:
    """(H, W) bool: valid grid points with at least ``min_neighbors`` of their 8 neighbours close by.

    "Close" is within ``max_edge_factor`` pixel footprints (``z / focal_px``) in 3D, the grid mesh's
    edge limit: isolated points and the mixed pixels along depth edges (a blend of the part and the
    background, triangulated between the two) have few close neighbours. Written here because it
    uses the pixel grid, which Open3D's unordered outlier filters do not know.
    """
    P = np.asarray(points_mm, dtype=np.float64)
    ok = np.asarray(valid, dtype=bool) & np.isfinite(P).all(axis=2)
    h, w = ok.shape
    limit = max_edge_factor * np.abs(P[..., 2]) / float(focal_px)
    count = np.zeros((h, w), dtype=np.int16)
    padded = np.full((h + 2, w + 2, 3), np.nan)
    padded[1:-1, 1:-1][ok] = P[ok]
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy == 0 and dx == 0:
                continue
            q = padded[1 + dy:h + 1 + dy, 1 + dx:w + 1 + dx]
            with np.errstate(invalid="ignore"):
                near = np.linalg.norm(q - P, axis=2) <= limit
            count += near
    return ok & (count >= min_neighbors)


def triangulate_pairs(camera_px: np.ndarray, projector_px: np.ndarray,
                      calibration: ProCamCalibration) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray–ray triangulation of matched pixels: ``(points_mm (N, 3) camera frame, gap_mm (N,), angle_rad (N,))``.

    Each point is the one on the camera pixel's ray closest to the projector pixel's ray.
    """
    cam = np.asarray(camera_px, dtype=np.float64).reshape(-1, 2)
    prj = np.asarray(projector_px, dtype=np.float64).reshape(-1, 2)
    r = pixel_rays(calibration.camera, cam)
    T = calibration.projector_from_camera
    d = pixel_rays(calibration.projector, prj) @ T.rotation  # R^T q per row
    c = -T.rotation.T @ T.translation_mm
    a = np.einsum("ij,ij->i", r, r)
    b = np.einsum("ij,ij->i", r, d)
    cc = np.einsum("ij,ij->i", d, d)
    rc, dc = r @ c, d @ c
    den = a * cc - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (rc * cc - b * dc) / den
        u = (b * rc - a * dc) / den
        p = r * s[:, None]
        gap = np.linalg.norm(p - (c[None, :] + d * u[:, None]), axis=1)
        angle = np.arccos(np.clip(b / np.sqrt(a * cc), -1.0, 1.0))
    return p, gap, angle


def incidence_cosines(points_mm: np.ndarray, calibration: ProCamCalibration) -> tuple[np.ndarray, np.ndarray]:
    """Cosines of the angles between the surface normal and the camera / projector rays, (H, W) each.

    Normals come from the pixel grid (cross product of central differences), NaN where a neighbour is
    missing. At grazing incidence the projected pattern is smeared across the surface and the phase is
    biased (~0.1 mm at cos < 0.3 on the benchmark rig), so such points can be dropped.
    """
    P = np.asarray(points_mm, dtype=np.float64)
    du = np.full_like(P, np.nan)
    dv = np.full_like(P, np.nan)
    du[:, 1:-1] = P[:, 2:] - P[:, :-2]
    dv[1:-1] = P[2:] - P[:-2]
    n = np.cross(du, dv)
    with np.errstate(invalid="ignore", divide="ignore"):
        n /= np.linalg.norm(n, axis=2, keepdims=True)
        view = -P / np.linalg.norm(P, axis=2, keepdims=True)
        c = -calibration.projector_from_camera.rotation.T @ calibration.projector_from_camera.translation_mm
        to_projector = c - P
        to_projector /= np.linalg.norm(to_projector, axis=2, keepdims=True)
    return np.abs(np.einsum("ijk,ijk->ij", n, view)), np.abs(np.einsum("ijk,ijk->ij", n, to_projector))
