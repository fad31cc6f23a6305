"""Projector–camera calibration from Gray-code captures of a board (Moreno & Taubin, 3DIMPVT 2012).

For each board pose the user captures the usual pattern sequence while a printed board is in view.

1. **Camera corners**: the white frame is a photo of the board: ``cv2.findChessboardCorners`` +
   ``cornerSubPix`` (or ChArUco detection), one set of board corners per view.
2. **Projector corners** (hand-written: OpenCV has no projector-side step): the capture is decoded to
   a camera -> projector map; around each camera corner the decoded pixels inside a window (the
   paper squares; black ink gives too little contrast and is masked) are fitted by a *local
   homography* camera -> projector (``cv2.findHomography``, RANSAC), which maps the corner's sub-pixel
   position to the projector. The board is planar, so the local map is a homography up to lens
   distortion, which is smooth across a window.
3. ``cv2.calibrateCamera`` for the camera and, with the projector corners, for the projector (an
   inverse camera), then ``cv2.stereoCalibrate`` with both intrinsics fixed for ``projector_from_camera``.

The board spec is a string, as for ``asbuilt calibrate camera``: ``checker:COLSxROWS:SQUARE_MM`` and
``charuco:COLSxROWS:SQUARE_MM:MARKER_MM[:DICT]`` both count *squares* (a 10 x 7 checkerboard has
OpenCV's 9 x 6 inner-corner pattern size): one :class:`asbuilt.calibrate.board.BoardSpec` for both.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from asbuilt.calibrate.board import BoardSpec
from asbuilt.errors import CalibrationError, DetectionError, InputError
from asbuilt.frames import Rigid3
from asbuilt.geometry.camera import CameraIntrinsics
from asbuilt.scan.structured_light.capture import Capture
from asbuilt.scan.structured_light.decode import Decoded, DecodeOptions, decode_capture
from asbuilt.scan.structured_light.triangulate import ProCamCalibration

__all__ = ["ViewCorners", "calibrate_procam", "detect_board", "projector_corners"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class ViewCorners:
    """The board corners found in one view.

    Attributes
    ----------
    object_mm : (N, 3) float64
        Board-frame corners.
    camera_px : (N, 2) float64
        Their camera pixels.
    projector_px : (N, 2) float64
        Their projector pixels (from local homographies).
    name : str
    """

    object_mm: np.ndarray
    camera_px: np.ndarray
    projector_px: np.ndarray
    name: str


def detect_board(image: np.ndarray, board: BoardSpec) -> tuple[np.ndarray, np.ndarray] | None:
    """``(camera_px (N, 2), object_mm (N, 3))`` of the board in a grey uint8 image, or None when not found."""
    import cv2

    gray = np.ascontiguousarray(image if image.dtype == np.uint8 else (image // 257).astype(np.uint8))
    if board.kind == "checker":
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        found, corners = cv2.findChessboardCorners(gray, board.inner_corners, flags=flags)
        if not found:
            return None
        spacing = np.median(np.linalg.norm(np.diff(corners.reshape(-1, 2), axis=0), axis=1))
        win = int(np.clip(spacing / 4.0, 2, 11))
        criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
        corners = cv2.cornerSubPix(gray, corners, (win, win), (-1, -1), criteria)
        return np.asarray(corners, dtype=np.float64).reshape(-1, 2), board.object_points()
    detector = cv2.aruco.CharucoDetector(board.opencv_board())
    corners, ids, _, _ = detector.detectBoard(gray)
    if ids is None or len(ids) < 6:
        return None
    obj = board.object_points()[np.asarray(ids, dtype=np.int64).ravel()]
    return np.asarray(corners, dtype=np.float64).reshape(-1, 2), obj


def projector_corners(decoded: Decoded, camera_px: np.ndarray, *, window_px: float,
                      min_points: int = 20, ransac_px: float = 1.5) -> tuple[np.ndarray, np.ndarray]:
    """Projector pixels of camera corners by local homographies: ``(projector_px (N, 2), ok (N,) bool)``.

    Every decoded pixel within ``window_px`` (half-width of a square window) of a corner takes part;
    a corner with fewer than ``min_points`` decoded pixels, or whose fit fails, is not ok.
    """
    import cv2

    if not ("x" in decoded.axes and "y" in decoded.axes):
        raise InputError("projector calibration needs both projector axes decoded",
                         hint="capture the board with `asbuilt sl patterns --axes xy`")
    h, w = decoded.shape
    out = np.full((len(camera_px), 2), np.nan)
    ok = np.zeros(len(camera_px), dtype=bool)
    r = int(np.ceil(window_px))
    for k, (cx, cy) in enumerate(camera_px):
        x0, x1 = max(0, int(cx) - r), min(w, int(cx) + r + 2)
        y0, y1 = max(0, int(cy) - r), min(h, int(cy) + r + 2)
        valid = decoded.valid[y0:y1, x0:x1]
        if valid.sum() < min_points:
            continue
        yy, xx = np.nonzero(valid)
        src = np.column_stack([xx + x0, yy + y0]).astype(np.float64)
        near = np.max(np.abs(src - (cx, cy)), axis=1) <= window_px
        src = src[near]
        if len(src) < min_points:
            continue
        dst = np.column_stack([decoded.projector_x[y0:y1, x0:x1][valid][near],
                               decoded.projector_y[y0:y1, x0:x1][valid][near]])
        # centre the camera coordinates on the corner: better conditioned, and the corner maps to H[:, 2]
        H, inliers = cv2.findHomography(src - (cx, cy), dst, cv2.RANSAC, ransac_px)
        if H is None or inliers is None or int(inliers.sum()) < min_points:
            continue
        p = H[:, 2]
        if abs(p[2]) < 1e-12:
            continue
        out[k] = p[:2] / p[2]
        ok[k] = True
    return out, ok


def _flags(fix_k3: bool, zero_tangent: bool) -> int:
    import cv2

    flags = 0
    if fix_k3:
        flags |= cv2.CALIB_FIX_K3
    if zero_tangent:
        flags |= cv2.CALIB_ZERO_TANGENT_DIST
    return flags


def calibrate_procam(
    captures: Sequence[Capture],
    board: BoardSpec,
    *,
    decode_options: DecodeOptions | None = None,
    window_px: float | None = None,
    fix_k3: bool = True,
    zero_tangent: bool = False,
    joint: bool = True,
    names: Sequence[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ProCamCalibration:
    """Calibrate a camera–projector pair from board captures (one capture folder per board pose).

    Parameters
    ----------
    captures : sequence of Capture
        At least two board poses (more, and more tilted, give better intrinsics), all with the same
        camera and projector sizes and both projector axes.
    board : BoardSpec
    window_px : float, optional
        Half-width of the local homography window (default: half the median corner spacing).
    fix_k3, zero_tangent : bool
        Distortion model (with few views keep it small).
    joint : bool
        Refine both intrinsics and the extrinsics together in ``stereoCalibrate`` (the board poses
        are shared, which pins down the projector far better than its own planar calibration).
    names : sequence of str, optional
        View names for messages (default ``view 0``, ``view 1``, ...).

    Raises
    ------
    DetectionError
        The board was found in fewer than two views (names the views without it).
    CalibrationError
        OpenCV could not calibrate (degenerate views).
    """
    import cv2

    if len(captures) < 2:
        raise InputError(f"calibration needs at least two board poses, got {len(captures)}",
                         hint="capture the board in several poses, each in its own folder")
    view_names = list(names) if names is not None else [f"view {i}" for i in range(len(captures))]
    sizes = {c.camera_size for c in captures}
    psizes = {c.sequence.size for c in captures}
    if len(sizes) != 1 or len(psizes) != 1:
        raise InputError(f"the captures differ in camera {sorted(sizes)} or projector {sorted(psizes)} size",
                         hint="calibrate captures of one rig at one resolution")
    camera_size, projector_size = sizes.pop(), psizes.pop()
    views: list[ViewCorners] = []
    missing: list[str] = []
    per_view: list[dict[str, Any]] = []
    for i, (capture, name) in enumerate(zip(captures, view_names, strict=True)):
        found = detect_board(capture.image("white"), board)
        if found is None:
            missing.append(name)
            continue
        cam_px, obj = found
        decoded = decode_capture(capture, decode_options)
        spacing = float(np.median(np.linalg.norm(np.diff(cam_px, axis=0), axis=1)))
        window = float(window_px) if window_px is not None else max(4.0, 0.5 * spacing)
        proj_px, ok = projector_corners(decoded, cam_px, window_px=window)
        per_view.append({"name": name, "corners": len(cam_px), "projector_corners": int(ok.sum()),
                         "window_px": window})
        if ok.sum() < 6:
            missing.append(f"{name} (projector corners {int(ok.sum())})")
            continue
        views.append(ViewCorners(obj[ok], cam_px[ok], proj_px[ok], name))
        if progress is not None:
            progress(i + 1, len(captures))
    if len(views) < 2:
        raise DetectionError(f"the board {board.to_str()} was usable in {len(views)} view(s); not in: "
                             f"{', '.join(missing)}",
                             hint="check the board spec (COLSxROWS counts squares), that the whole board is in "
                                  "view and lit by the projector")
    obj_pts = [v.object_mm.astype(np.float32) for v in views]
    cam_pts = [v.camera_px.astype(np.float32).reshape(-1, 1, 2) for v in views]
    prj_pts = [v.projector_px.astype(np.float32).reshape(-1, 1, 2) for v in views]
    flags = _flags(fix_k3, zero_tangent)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    try:
        rms_c, Kc, dc, _, _ = cv2.calibrateCamera(obj_pts, cam_pts, camera_size, None, None, flags=flags,
                                                  criteria=criteria)
        rms_p, Kp, dp, _, _ = cv2.calibrateCamera(obj_pts, prj_pts, projector_size, None, None, flags=flags,
                                                  criteria=criteria)
        stereo_flags = cv2.CALIB_FIX_INTRINSIC if not joint else (cv2.CALIB_USE_INTRINSIC_GUESS | flags)
        rms_s, Kc, dc, Kp, dp, R, T, _, _ = cv2.stereoCalibrate(
            obj_pts, cam_pts, prj_pts, Kc, dc, Kp, dp, camera_size, flags=stereo_flags, criteria=criteria)
    except cv2.error as exc:
        raise CalibrationError(f"OpenCV could not calibrate from {len(views)} views: {str(exc).strip()[:200]}",
                               hint="use more board poses, tilted in different directions") from None
    camera = CameraIntrinsics(np.asarray(Kc), np.asarray(dc).ravel()[:8], *camera_size)
    projector = CameraIntrinsics(np.asarray(Kp), np.asarray(dp).ravel()[:8], *projector_size)
    pose = Rigid3(np.asarray(R, dtype=np.float64), np.asarray(T, dtype=np.float64).ravel())
    info = {"board": board.to_str(), "views": per_view, "views_used": [v.name for v in views],
            "views_without_board": missing, "flags": {"fix_k3": fix_k3, "zero_tangent": zero_tangent, "joint": joint},
            "separate_rms_px": {"camera": float(rms_c), "projector": float(rms_p)}}
    return ProCamCalibration(camera, projector, pose,
                             {"camera": float(rms_c), "projector": float(rms_p), "stereo": float(rms_s)}, info)
