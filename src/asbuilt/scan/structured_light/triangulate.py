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

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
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
_POINTS_PER_THREAD = 100_000  # below this a thread of its own for undistortion does not pay
_CHUNK = 1 << 15  # pixels triangulated at a time: ~20 float64 temporaries of 256 kB stay in the L2 cache
_BAND_ROWS = 32  # camera rows filtered at a time
_MIN_BASELINE_MM = 1e-3  # a calibration whose projector lies closer to the camera's centre has no baseline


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
        if not float(np.linalg.norm(pose.translation_mm)) > _MIN_BASELINE_MM:
            raise CalibrationError(f"{where}: the projector's centre is the camera's (a baseline of "
                                   f"{np.linalg.norm(pose.translation_mm):.3g} mm): no depth can be triangulated",
                                   hint="calibrate the projector and camera again (`asbuilt sl calibrate`)")
        rms, info = data.get("rms_px", {}), data.get("info", {})
        if not isinstance(rms, dict) or not isinstance(info, dict):
            raise InputError(f"{where}: 'rms_px' and 'info' must be JSON objects", hint="as written by "
                             "`asbuilt sl calibrate`")
        try:
            rms = {str(k): float(v) for k, v in rms.items()}
        except (TypeError, ValueError):
            raise InputError(f"{where}: 'rms_px' holds a value that is not a number") from None
        return cls(camera, projector, pose, rms, dict(info))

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


def normalize_fast(intrinsics: CameraIntrinsics, pixels: np.ndarray, *, workers: int | None = None) -> np.ndarray:
    """Pixels ``(N, 2)`` -> undistorted normalized coordinates ``(N, 2)`` float64, like
    :meth:`CameraIntrinsics.normalize_pixels`.

    That method runs OpenCV's iterative ``undistortPoints`` for up to 200 iterations to 1e-14, about
    0.6 us per point (1.4 s per 2 MP frame); stopping at 1e-12 takes a fifth of the time and leaves
    ~1e-12 px, far below any decoding noise. Large inputs are split over ``workers`` threads
    (default: one per CPU; OpenCV releases the GIL).
    """
    import cv2

    px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    if not intrinsics.has_distortion:
        return intrinsics.normalize_pixels(px)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)

    def undistort(part: np.ndarray) -> np.ndarray:
        out = cv2.undistortPoints(part.reshape(-1, 1, 2), intrinsics.K, intrinsics.dist, None, None, None, criteria)
        return np.asarray(out, dtype=np.float64).reshape(-1, 2)

    n = max(1, min(workers or os.cpu_count() or 1, len(px) // _POINTS_PER_THREAD))
    if n == 1:
        return undistort(px)
    with ThreadPoolExecutor(max_workers=n) as pool:
        return np.concatenate(list(pool.map(undistort, np.array_split(px, n))))


def triangulate(decoded: Decoded, calibration: ProCamCalibration, *, min_angle_deg: float = 1.0,
                max_gap_mm: float | None = None, workers: int | None = None) -> Triangulation:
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
    workers : int, optional
        Threads (default: one per CPU). The pixels are solved in chunks whose temporaries fit in
        the CPU cache (on one thread ~40 % less CPU time than whole-image arrays, in a fresh process
        at 2 MP); OpenCV's undistortion, two thirds of the time, and numpy release the GIL.
    """
    h, w = decoded.shape
    calibration.check_sizes((w, h), decoded.projector_size, where="decoded capture")
    pixel = np.flatnonzero(decoded.valid)  # row-major flat pixel indices
    has_x, has_y = "x" in decoded.axes, "y" in decoded.axes
    method = "ray-ray" if has_x and has_y else f"ray-plane-{'x' if has_x else 'y'}"
    valid = np.zeros((h, w), dtype=bool)
    points = np.full((h, w, 3), np.nan)
    gap_map = np.full((h, w), np.nan)
    angle_map = np.full((h, w), np.nan)

    def solve(start: int) -> None:
        """Triangulate pixels ``start`` to ``start + _CHUNK`` into the (disjoint) pixels of the maps."""
        index = pixel[start:start + _CHUNK]
        rows, cols = np.divmod(index, w)
        xyz, gap, angle, ok = _triangulate_chunk(
            np.column_stack([cols, rows]).astype(np.float64), decoded.projector_x.ravel()[index],
            decoded.projector_y.ravel()[index], calibration, method=method, min_angle_deg=min_angle_deg,
            max_gap_mm=max_gap_mm)
        index = index[ok]
        valid.ravel()[index] = True
        points.reshape(-1, 3)[index] = xyz[ok]
        gap_map.ravel()[index] = gap[ok]
        angle_map.ravel()[index] = angle[ok]

    with ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        list(pool.map(solve, range(0, len(pixel), _CHUNK)))
    for a_ in (points, valid, gap_map, angle_map):
        a_.setflags(write=False)
    return Triangulation(points, valid, gap_map, angle_map, method)


def _triangulate_chunk(pixels: np.ndarray, xp: np.ndarray, yp: np.ndarray, calibration: ProCamCalibration, *,
                       method: str, min_angle_deg: float, max_gap_mm: float | None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Triangulate n camera pixels ``(n, 2)`` with their projector coordinates ``xp``, ``yp`` ``(n,)``
    (NaN for an axis not decoded): ``(points_mm (n, 3), gap_mm (n,), angle_rad (n,), ok (n,) bool)``."""
    # camera rays (rx, ry, 1), contiguous (n,) float64 each
    rx, ry = np.ascontiguousarray(normalize_fast(calibration.camera, pixels, workers=1).T)
    T = calibration.projector_from_camera
    R, t = T.rotation, T.translation_mm
    proj = calibration.projector
    c = -R.T @ t  # projector centre in the camera frame
    gap = np.full(len(rx), np.nan)
    a = rx * rx + ry * ry + 1.0  # |r|^2
    if method == "ray-ray":
        qx, qy = np.ascontiguousarray(normalize_fast(proj, np.column_stack([xp, yp]), workers=1).T)
        # projector ray directions in the camera frame: d = R^T q (component-wise: fewer temporaries)
        dx = R[0, 0] * qx + R[1, 0] * qy + R[2, 0]
        dy = R[0, 1] * qx + R[1, 1] * qy + R[2, 1]
        dz = R[0, 2] * qx + R[1, 2] * qy + R[2, 2]
        # closest point on the camera ray s * r to the projector ray c + u * d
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
        has_x = method == "ray-plane-x"
        coord = xp if has_x else yp
        centre = proj.K[1, 2] if has_x else proj.K[0, 2]
        other = np.full(len(rx), centre)
        Rr = np.column_stack([R[i, 0] * rx + R[i, 1] * ry + R[i, 2] for i in range(3)])  # R @ (rx, ry, 1)
        s = np.zeros(len(rx))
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
        # the projector ray, from its centre to the point
        dx, dy, dz = s * rx - c[0], s * ry - c[1], s - c[2]
        b = rx * dx + ry * dy + dz
        cc = dx * dx + dy * dy + dz * dz
    with np.errstate(invalid="ignore", divide="ignore"):
        angle = np.arccos(np.clip(b / np.sqrt(a * cc), -1.0, 1.0))
    ok = np.isfinite(s) & (s > 0) & (angle >= np.radians(min_angle_deg))
    if method == "ray-ray":
        limit = (0.5 * s / proj.K[0, 0]) if max_gap_mm is None else np.full(len(s), float(max_gap_mm))
        ok &= gap <= np.maximum(limit, 1e-9)
    return np.column_stack([s * rx, s * ry, s]), gap, angle, ok


def grid_outlier_mask(points_mm: np.ndarray, valid: np.ndarray, *, focal_px: float, max_edge_factor: float = 6.0,
                      min_neighbors: int = 4, workers: int | None = None) -> np.ndarray:
    """(H, W) bool: valid grid points with at least ``min_neighbors`` of their 8 neighbours close by.

    "Close" is within ``max_edge_factor`` pixel footprints (``z / focal_px``, ``z`` the point's own
    depth) in 3D, the grid mesh's edge limit: isolated points and the mixed pixels along depth edges (a
    blend of the part and the background, triangulated between the two) have few close neighbours.
    Written here because it uses the pixel grid, which Open3D's unordered outlier filters do not know.

    Parameters
    ----------
    points_mm : (H, W, 3) float64
        Camera frame, NaN where no point.
    valid : (H, W) bool
    focal_px : float
        Camera focal length, px.
    workers : int, optional
        Threads filtering bands of rows (default: one per CPU).
    """
    P = np.asarray(points_mm, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    limit_factor = max_edge_factor / float(focal_px)
    keep = np.empty(valid.shape, dtype=bool)

    def band(top: int, bottom: int, lo: int, hi: int) -> None:
        ok = valid[lo:hi] & np.isfinite(P[lo:hi]).all(axis=2)
        count = _close_neighbours(P[lo:hi], ok, limit_factor)
        keep[top:bottom] = (ok & (count >= min_neighbors))[top - lo:bottom - lo]

    _map_bands(valid.shape[0], band, workers)
    return keep


def _close_neighbours(P: np.ndarray, ok: np.ndarray, limit_factor: float) -> np.ndarray:
    """(h, w) int8: neighbours of each point ``P`` (h, w, 3) mm closer than ``limit_factor`` times its depth."""
    h, w = ok.shape
    # contiguous coordinate planes, NaN where no point (a NaN distance is never close)
    planes = [np.where(ok, P[..., k], np.nan) for k in range(3)]
    limit_sq = np.square(limit_factor * planes[2])
    count = np.zeros((h, w), dtype=np.int8)
    # each neighbour pair once: right, down, down-right, down-left; the distance counts for both ends
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = (slice(0, h - dy), slice(max(0, -dx), w - max(0, dx)))
        b = (slice(dy, h), slice(max(0, dx), w + min(0, dx)))
        d_sq = np.zeros(count[a].shape)
        for plane in planes:
            d = plane[a] - plane[b]
            d *= d
            d_sq += d
        count[a] += d_sq <= limit_sq[a]
        count[b] += d_sq <= limit_sq[b]
    return count


def _map_bands(h: int, fn: Callable[[int, int, int, int], None], workers: int | None) -> None:
    """Call ``fn(top, bottom, lo, hi)`` on a thread pool for bands ``top:bottom`` of ``_BAND_ROWS`` of ``h``
    rows, ``lo:hi`` being the band with one more row on each side where the image has one."""
    def call(top: int) -> None:
        bottom = min(top + _BAND_ROWS, h)
        fn(top, bottom, max(top - 1, 0), min(bottom + 1, h))

    # small bands: temporaries stay in the CPU cache and below numpy's 4 MB huge-page threshold
    with ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        list(pool.map(call, range(0, h, _BAND_ROWS)))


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


def incidence_cosines(points_mm: np.ndarray, calibration: ProCamCalibration, *,
                      workers: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Cosines of the angles between the surface normal and the camera / projector rays, (H, W) float32 each.

    Normals come from the pixel grid (cross product of central differences), NaN where a neighbour is
    missing and on the image border. At grazing incidence the projected pattern is smeared across the
    surface and the phase is biased (~0.1 mm at cos < 0.3 on the benchmark rig), so such points can be
    dropped. The differences are taken in float64 and rounded to float32 (1e-7 relative: plenty for
    a threshold, half the memory traffic). Bands of rows are computed by ``workers`` threads
    (default: one per CPU).

    Parameters
    ----------
    points_mm : (H, W, 3) float64
        Camera frame, NaN where no point.
    """
    P = np.asarray(points_mm, dtype=np.float64)
    centre = -calibration.projector_from_camera.rotation.T @ calibration.projector_from_camera.translation_mm
    to_camera = np.empty(P.shape[:2], np.float32)
    to_projector = np.empty(P.shape[:2], np.float32)

    def band(top: int, bottom: int, lo: int, hi: int) -> None:
        rows = slice(top - lo, bottom - lo)
        cam, prj = _band_cosines(P[lo:hi], centre)
        to_camera[top:bottom], to_projector[top:bottom] = cam[rows], prj[rows]

    _map_bands(P.shape[0], band, workers)
    return to_camera, to_projector


def _band_cosines(P: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`incidence_cosines` of the points ``P`` (h, w, 3) mm, NaN on their border; ``centre`` (3,) mm is
    the projector's."""
    h, w = P.shape[:2]
    inner = (slice(1, -1), slice(1, -1))

    def diff(a: np.ndarray | float, b: np.ndarray) -> np.ndarray:
        """a - b in float32, computed in float64."""
        return np.subtract(a, b, out=np.empty(b.shape, np.float32), casting="same_kind")

    planes = [P[..., k] for k in range(3)]
    # central differences along the row (u) and the column (v), and the normal u x v, interior pixels only
    ux, uy, uz = (diff(c[1:-1, 2:], c[1:-1, :-2]) for c in planes)
    vx, vy, vz = (diff(c[2:, 1:-1], c[:-2, 1:-1]) for c in planes)
    normal = (uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx)
    n_len = np.sqrt(normal[0] ** 2 + normal[1] ** 2 + normal[2] ** 2)
    cosines = []
    # rays from the point to the camera centre (the origin) and to the projector centre
    for origin in (np.zeros(3), centre):
        ray = [diff(float(o), c[inner]) for o, c in zip(origin, planes, strict=True)]
        dot = normal[0] * ray[0] + normal[1] * ray[1] + normal[2] * ray[2]
        ray_len = np.sqrt(ray[0] ** 2 + ray[1] ** 2 + ray[2] ** 2)
        out = np.full((h, w), np.nan, np.float32)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[inner] = np.abs(dot) / (n_len * ray_len)
        cosines.append(out)
    return cosines[0], cosines[1]
