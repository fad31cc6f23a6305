"""ArUco mats: detect the markers of a layout and rectify the photo onto the mat plane exactly.

OpenCV's ``ArucoDetector`` finds the markers (corner refinement: sub-pixel); every detected corner
of every marker that belongs to the layout enters one homography (RANSAC against a misread corner,
then least squares on the inliers), so the bird's-eye view is exact for any camera tilt once the
lens distortion is removed (``--calibration``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from asbuilt.calibrate.mat import MatLayout
from asbuilt.calibrate.plane import PlaneMapping, Reference, apply_homography, camera_center_from_homography
from asbuilt.errors import DetectionError
from asbuilt.geometry.camera import CameraIntrinsics

__all__ = ["detect_mat_markers", "homography_mapping", "marker_mapping", "marker_patch", "refine_marker_corners"]


def _gray(image: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image


def detect_mat_markers(image: np.ndarray, dictionary: str) -> dict[int, np.ndarray]:
    """``{id: (4, 2) corners px}`` of the ArUco markers of ``dictionary`` in a BGR or grey image."""
    import cv2

    from asbuilt.synth.markers import aruco_dictionary

    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 5
    params.cornerRefinementMaxIterations = 50
    params.cornerRefinementMinAccuracy = 0.01
    detector = cv2.aruco.ArucoDetector(aruco_dictionary(dictionary), params)
    corners, ids, _ = detector.detectMarkers(_gray(image))
    if ids is None:
        return {}
    return {int(i): np.asarray(c, dtype=np.float64).reshape(4, 2) for i, c in zip(ids.ravel(), corners, strict=True)}


def refine_marker_corners(channel: np.ndarray, corners_px: np.ndarray, intrinsics: CameraIntrinsics | None = None,
                          *, origin_px: tuple[int, int] = (0, 0)) -> np.ndarray | None:
    """Corners of one marker from its four outer edges, located to a fraction of a pixel.

    OpenCV's corner refinements (sub-pixel, contour, AprilTag) leave a bias of ~0.5 px towards the
    marker's centre on anti-aliased prints (measured on rendered truth); a straight edge, sampled
    along its whole length, is located far better than its end point. Each side between 15 % and
    85 % of its length is refined along its normal (:func:`asbuilt.profile.outline.refine_ring`
    profiles), undistorted when ``intrinsics`` are given, fitted with a total-least-squares line, and
    adjacent lines are intersected. Returns (4, 2) corners in *undistorted* pixels (distorted as
    taken without intrinsics), or None when an edge cannot be located.

    ``channel`` may be a patch of the photo's linear luminance whose top-left pixel is ``origin_px``
    (x, y) in the photo (:func:`marker_patch`); corners in and out are in the photo's pixels.
    """
    from asbuilt.profile.fit import fit_line
    from asbuilt.profile.outline import edge_points_along

    origin = np.asarray(origin_px, dtype=np.float64)
    c = np.asarray(corners_px, dtype=np.float64).reshape(4, 2) - origin
    side = float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))
    if side < 12.0:
        return None
    centre = c.mean(axis=0)
    # the four sides' points in one pass (the located points and their undistortion do not depend on
    # which others are located with them, so one call each serves the four sides)
    n_pts = max(6, int(side * 0.7))
    t = np.linspace(0.15, 0.85, n_pts)
    points, normals = [], []
    for k in range(4):
        a, b = c[k], c[(k + 1) % 4]
        pts = a + t[:, None] * (b - a)
        e = (b - a) / np.linalg.norm(b - a)
        normal = np.array([e[1], -e[0]])
        if np.dot(pts.mean(axis=0) - centre, normal) < 0:
            normal = -normal
        points.append(pts)
        normals.append(np.broadcast_to(normal, pts.shape))
    search = float(min(4.0, max(2.0, side / 16.0)))
    refined, ok = edge_points_along(channel, np.vstack(points), np.vstack(normals), search_px=search)
    which = np.repeat(np.arange(4), n_pts)[ok]
    refined = refined[ok] + origin
    if np.bincount(which, minlength=4).min() < 4:
        return None
    if intrinsics is not None and intrinsics.has_distortion:
        refined = intrinsics.undistort_points(refined)
    lines = []
    for k in range(4):
        m, d, _ = fit_line(refined[which == k])
        lines.append((m, d))
    out = np.empty((4, 2))
    for k in range(4):
        (p1, d1), (p2, d2) = lines[(k - 1) % 4], lines[k]
        A = np.column_stack([d1, -d2])
        if abs(np.linalg.det(A)) < 1e-6:
            return None
        s1, _ = np.linalg.solve(A, p2 - p1)
        out[k] = p1 + s1 * d1
    return out


MARKER_PATCH_MARGIN_PX = 12
"""Margin of the patch around a marker's corners that :func:`refine_marker_corners` samples: its profiles
reach 4 px (search) + 2.5 px (second pass) + 1 px (side lines) + 1 px (bilinear) beyond the sides."""


def marker_patch(image: np.ndarray, corners_px: np.ndarray) -> tuple[np.ndarray, tuple[int, int]]:
    """The part of ``image`` (H, W[, C]) that :func:`refine_marker_corners` reads for a marker's corners
    (4, 2) px: ``(patch, (x0, y0) of its top-left pixel)``. The luminance of a patch instead of the whole
    photo's (3 MP) saves a tenth of the reference's time; the samples are the same but for the float32
    rounding of their positions (corners within 1e-3 px)."""
    h, w = image.shape[:2]
    lo = np.floor(corners_px.min(axis=0)).astype(int) - MARKER_PATCH_MARGIN_PX
    hi = np.ceil(corners_px.max(axis=0)).astype(int) + MARKER_PATCH_MARGIN_PX + 1
    x0, y0 = max(0, int(lo[0])), max(0, int(lo[1]))
    x1, y1 = min(w, int(hi[0])), min(h, int(hi[1]))
    return image[y0:y1, x0:x1], (x0, y0)


def homography_mapping(px: np.ndarray, plane_mm: np.ndarray, *, image_size: tuple[int, int],
                       intrinsics: CameraIntrinsics | None, method: str, details: dict[str, Any],
                       centre_px: np.ndarray | None = None, undistorted: bool = False
                       ) -> tuple[PlaneMapping, list[str]]:
    """A :class:`PlaneMapping` from point correspondences on the table plane.

    ``px`` are pixels as taken (distorted) unless ``undistorted``.
    """
    import cv2

    w, h = image_size
    if intrinsics is not None and (intrinsics.width, intrinsics.height) != (w, h):
        from asbuilt.errors import CalibrationError

        raise CalibrationError(f"the calibration is for {intrinsics.width} x {intrinsics.height} images, the photo "
                               f"is {w} x {h}", hint="calibrate with photos from the same camera at the same size")
    distorted = intrinsics is not None and intrinsics.has_distortion and not undistorted
    ideal = intrinsics.undistort_points(px) if distorted and intrinsics is not None else px
    H, inliers = cv2.findHomography(ideal, plane_mm, cv2.RANSAC, 3.0 * _mm_per_px_guess(ideal, plane_mm))
    if H is None:
        raise DetectionError(f"the {method} reference's points do not define a plane mapping")
    keep = inliers.ravel().astype(bool)
    if keep.sum() < 4:
        raise DetectionError(f"too few consistent {method} reference points ({int(keep.sum())})")
    H, _ = cv2.findHomography(ideal[keep], plane_mm[keep], 0)
    residual = np.linalg.norm(apply_homography(H, ideal[keep]) - plane_mm[keep], axis=1)
    rms_mm = float(np.sqrt(np.mean(residual**2)))
    centre = ideal[keep].mean(axis=0) if centre_px is None else centre_px
    mm_per_px = _local_scale(H, centre)
    spread = float(np.sqrt(np.mean(np.sum((plane_mm[keep] - plane_mm[keep].mean(axis=0)) ** 2, axis=1))))
    n = int(keep.sum())
    dof = max(1, n - 4)
    rel = rms_mm * math.sqrt(n / dof) / (spread * math.sqrt(n / 2.0)) if spread > 0 else math.inf
    camera, exact, note = camera_center_from_homography(H, intrinsics, w, h)
    notes = [note] if note else []
    if intrinsics is None:
        notes.append("no --calibration: lens distortion is not corrected (measure with a calibrated camera for "
                     "accuracy better than ~0.1 %)")
    details = {**details, "points": n, "outliers": int((~keep).sum()), "rms_mm": rms_mm,
               "rms_px": rms_mm / mm_per_px}
    return PlaneMapping(H, 0.0, camera, exact, intrinsics, method, mm_per_px, mm_per_px * rel, True, details), notes


def _mm_per_px_guess(px: np.ndarray, mm: np.ndarray) -> float:
    dp = np.linalg.norm(px - px.mean(axis=0), axis=1).mean()
    dm = np.linalg.norm(mm - mm.mean(axis=0), axis=1).mean()
    return float(dm / dp) if dp > 0 else 1.0


def _local_scale(H: np.ndarray, at_px: np.ndarray, step: float = 1.0) -> float:
    """sqrt(|det J|) of the homography at a pixel: mm per px there."""
    p = np.array([at_px, at_px + [step, 0.0], at_px + [0.0, step]])
    q = apply_homography(H, p)
    J = np.column_stack([q[1] - q[0], q[2] - q[0]]) / step
    return float(math.sqrt(abs(np.linalg.det(J))))


def marker_mapping(image: np.ndarray, layout: MatLayout, *, intrinsics: CameraIntrinsics | None = None
                   ) -> tuple[Reference, list[str]]:
    """Find the layout's markers and rectify onto the mat plane.

    Returns ``(reference, notes)``; ``notes`` are warnings for the result (missing markers...).

    Raises
    ------
    DetectionError
        No marker of the layout is in view, or fewer than 4 point correspondences are consistent.
    """
    from asbuilt.profile.outline import linear_gray

    found = detect_mat_markers(image, layout.dictionary)
    index = {int(i): k for k, i in enumerate(layout.ids)}
    used = sorted(i for i in found if i in index)
    if not used:
        others = sorted(found)
        raise DetectionError(
            "no ArUco marker of the layout was found in the photo"
            + (f" (found ids {others} that the layout does not list)" if others else ""),
            hint=f"check that the whole mat ({layout.dictionary}) is in view, sharp and not glared, and that "
                 "--markers names the layout that was printed",
        )
    refined = {}
    for i in used:
        patch, origin = marker_patch(image, found[i])
        refined[i] = refine_marker_corners(linear_gray(patch), found[i], intrinsics, origin_px=origin)
    ideal = {i: (r if r is not None else (intrinsics.undistort_points(found[i]) if intrinsics is not None
                                          and intrinsics.has_distortion else found[i])) for i, r in refined.items()}
    px = np.vstack([ideal[i] for i in used])
    mm = np.vstack([layout.corners_mm[index[i]] for i in used])
    h, w = image.shape[:2]
    region = None
    all_px = np.vstack([found[i] for i in used])
    mapping, notes = homography_mapping(px, mm, image_size=(w, h), intrinsics=intrinsics, method="aruco",
                                        details={"markers_found": used, "markers_in_layout": len(layout.ids),
                                                 "edge_refined": sum(r is not None for r in refined.values())},
                                        centre_px=np.array([(w - 1) / 2.0, (h - 1) / 2.0]), undistorted=True)
    if len(used) < len(layout.ids):
        notes.append(f"{len(used)} of the layout's {len(layout.ids)} markers were found (ids {used})")
    unlisted = sorted(set(found) - set(index))
    if unlisted:
        notes.append(f"ArUco markers {unlisted} ({layout.dictionary}) are in view but not in the layout: if they "
                     "are on the mat, --markers names another layout than the one printed, and the scale is wrong")
    if len(used) >= 3:
        import cv2

        hull = cv2.convexHull(all_px.astype(np.float32)).reshape(-1, 2).astype(np.float64)
        region = hull
    # each marker with a quiet margin of 1/6 of its side, in the distorted image
    exclude = []
    for i in used:
        c = found[i]
        centre = c.mean(axis=0)
        exclude.append(centre + (c - centre) * 1.35)
    return Reference(mapping, tuple(exclude), region), notes
