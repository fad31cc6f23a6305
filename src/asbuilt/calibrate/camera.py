"""Camera calibration from board views (OpenCV ``calibrateCamera``), with per-view reprojection errors.

The result file (``camera.json``, schema ``asbuilt.camera/1``) holds ``camera`` = ``{"K", "dist",
"size"}`` (what ``--calibration`` reads), ``rms_px``, ``per_view`` errors and the board.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from asbuilt.calibrate.board import BoardSpec, detect_board
from asbuilt.errors import CalibrationError, DetectionError
from asbuilt.geometry.camera import CameraIntrinsics

__all__ = ["CameraCalibration", "calibrate_camera"]


@dataclass(frozen=True, slots=True)
class CameraCalibration:
    """``intrinsics``, ``rms_px`` (all views), ``per_view`` ``[{"image", "points", "rms_px"}]``, ``board``."""

    intrinsics: CameraIntrinsics
    rms_px: float
    per_view: list[dict[str, Any]]
    board: str
    skipped: list[dict[str, str]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"schema": "asbuilt.camera/1", "camera": self.intrinsics.to_dict(), "rms_px": self.rms_px,
                "per_view": self.per_view, "board": self.board, "skipped": self.skipped, "warnings": self.warnings}


#: a calibration fitting its corners worse than this (px RMS) is suspect: blur, a bent board, a wrong spec
SUSPECT_RMS_PX = 1.0
#: two views whose board corners lie within this of each other (px, the largest) are one pose
SAME_VIEW_PX = 0.5


def _distinct_views(img_pts: list[np.ndarray]) -> int:
    """How many of the views (corner arrays (K, 1, 2)) show the board at different places in the image."""
    distinct: list[np.ndarray] = []
    for pts in img_pts:
        if not any(p.shape == pts.shape and float(np.abs(p - pts).max()) <= SAME_VIEW_PX for p in distinct):
            distinct.append(pts)
    return len(distinct)


def _suspect(intr: CameraIntrinsics, rms: float) -> list[str]:
    """Warnings about a calibration that converged but looks wrong."""
    notes = []
    if rms > SUSPECT_RMS_PX:
        notes.append(f"the corners fit with {rms:.2f} px RMS (over {SUSPECT_RMS_PX:g} px): check the board spec, "
                     "its flatness and the photos' focus")
    cx, cy = intr.K[0, 2], intr.K[1, 2]
    if abs(cx - intr.width / 2) > 0.2 * intr.width or abs(cy - intr.height / 2) > 0.2 * intr.height:
        notes.append(f"the principal point ({cx:.0f}, {cy:.0f}) px lies far from the image centre: the views "
                     "may not constrain it; take more views, tilted in different directions, or use --model k1")
    return notes


def calibrate_camera(images: list[np.ndarray], spec: BoardSpec, *, names: list[str] | None = None,
                     model: str = "k1k2p1p2k3") -> CameraCalibration:
    """Calibrate intrinsics and distortion from views of a board.

    Parameters
    ----------
    images : list of (H, W[, 3]) uint8
        All the same size.
    spec : BoardSpec
    names : list of str, optional
        Names reported per view.
    model : {"k1k2p1p2k3", "k1k2p1p2", "k1"}
        Distortion terms estimated (fewer for few views).

    Raises
    ------
    CalibrationError
        Fewer than 3 usable views, images of different sizes, or OpenCV fails.
    """
    import cv2

    names = names or [f"view_{i}" for i in range(len(images))]
    sizes = {(im.shape[1], im.shape[0]) for im in images}
    if len(sizes) != 1:
        raise CalibrationError(f"the calibration photos differ in size ({sorted(sizes)})",
                               hint="use photos from one camera at one resolution")
    (w, h), = sizes
    obj_pts, img_pts, used, skipped = [], [], [], []
    for im, name in zip(images, names, strict=True):
        try:
            px, obj = detect_board(im, spec)
        except DetectionError as exc:
            skipped.append({"image": name, "reason": exc.message})
            continue
        obj_pts.append(obj.astype(np.float32))
        img_pts.append(px.astype(np.float32).reshape(-1, 1, 2))
        used.append(name)
    if len(used) < 3:
        raise CalibrationError(f"only {len(used)} of {len(images)} photos show the board ({spec.to_str()}); at least "
                               "3 views are needed", hint="take 10-20 views of the board at different tilts")
    distinct = _distinct_views(img_pts)
    if distinct < 3:
        raise CalibrationError(f"the {len(used)} photos show the board in only {distinct} different "
                               "place(s) in the image (the same photo given twice?); at least 3 views are needed",
                               hint="take 10-20 views of the board at different tilts")
    flags = {"k1k2p1p2k3": 0, "k1k2p1p2": cv2.CALIB_FIX_K3,
             "k1": cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST}[model]
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    try:
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj_pts, img_pts, (w, h), None, None, flags=flags,
                                                         criteria=criteria)
    except cv2.error as exc:
        raise CalibrationError(f"OpenCV could not calibrate from these views ({exc.err})",
                               hint="use more views with the board tilted in different directions") from None
    per_view = []
    for obj, img, rv, tv, name in zip(obj_pts, img_pts, rvecs, tvecs, used, strict=True):
        proj, _ = cv2.projectPoints(obj, rv, tv, K, dist)
        err = np.linalg.norm(proj.reshape(-1, 2) - img.reshape(-1, 2), axis=1)
        per_view.append({"image": name, "points": len(obj), "rms_px": float(np.sqrt(np.mean(err**2)))})
    K = np.asarray(K, dtype=np.float64)
    K[1, 0] = 0.0
    intr = CameraIntrinsics(K, np.asarray(dist, dtype=np.float64).ravel()[:8], w, h)
    if not math.isfinite(rms):
        raise CalibrationError("the calibration did not converge")
    return CameraCalibration(intr, float(rms), per_view, spec.to_str(), skipped, _suspect(intr, float(rms)))
