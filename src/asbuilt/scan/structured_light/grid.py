"""The source's method (``001_*``): one static black/white grid, corners, grid lines, triangulation.

The projector shows a single checkerboard of ``grid_px`` squares (:func:`~.patterns.make_patterns`
``kind="grid"``); a white dot in one black square (``grid_origin``) anchors the numbering. From the
frame under the grid (normalised by the white and black frames):

1. **Corners**: Harris response (``cv2.cornerHarris``, as the source), local maxima, then
   ``cv2.cornerSubPix``. A checker corner is an X-junction: on a small circle around it the image
   alternates dark/bright four times; Harris also fires on the anchor dot's corners (two alternations),
   which this test drops.
2. **Grid lines** (hand-written: OpenCV's ``findChessboardCorners`` wants the whole, flat board in
   view): the anchor dot is found as a small bright blob inside a dark square; its square's four
   corners get their lattice indices, then a breadth-first walk predicts each neighbour one lattice
   step away along the local grid directions and takes the nearest corner within a third of a step.
   Walking corner to corner follows the grid over curved surfaces; across a depth step the predicted
   position misses and the walk stops there, so wrong indices are not propagated.
3. **Triangulation**: corner ``(i, j)`` of the lattice is projector pixel ``(i * grid_px - 0.5,
   j * grid_px - 0.5)`` exactly; the camera corner and that projector point are triangulated ray to ray.
4. **Mesh**: the lattice is a grid: two triangles per cell, split along the shorter diagonal.

Assumes the projector's image is neither mirrored nor turned by more than 45 degrees in the camera
(projector up ~ camera up), which is how such rigs are set up.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from asbuilt.errors import DetectionError, InputError, ReconstructionError
from asbuilt.geometry.mesh import Mesh
from asbuilt.scan.structured_light.capture import Capture
from asbuilt.scan.structured_light.mesh import grid_mesh
from asbuilt.scan.structured_light.triangulate import ProCamCalibration, triangulate_pairs

__all__ = ["GridScan", "detect_grid_corners", "index_grid", "scan_grid"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class GridScan:
    """Result of the static-grid method.

    Attributes
    ----------
    camera_px : (N, 2) float64
        Sub-pixel camera corners that got a lattice index.
    lattice : (N, 2) int64
        Their (i, j) lattice indices (projector corner columns and rows).
    projector_px : (N, 2) float64
        The projector pixels of those lattice corners.
    points_mm : (N, 3) float64
        Triangulated corners, camera frame.
    gap_mm : (N,) float64
        Distance between the camera and projector rays.
    mesh : Mesh
        Lattice mesh (vertex k = point k).
    corners_found : int
        X-junctions detected before indexing.
    """

    camera_px: np.ndarray
    lattice: np.ndarray
    projector_px: np.ndarray
    points_mm: np.ndarray
    gap_mm: np.ndarray
    mesh: Mesh
    corners_found: int


def _normalised(capture: Capture, min_contrast: float) -> tuple[np.ndarray, np.ndarray]:
    grid_idx = capture.sequence.find("grid")
    if not grid_idx:
        raise InputError("the capture has no grid frame", hint="use `asbuilt sl patterns --kind grid`")
    full = capture.full_scale
    white = capture.image("white").astype(np.float32)
    black = capture.image("black").astype(np.float32)
    grid = capture.images[grid_idx[0]].astype(np.float32)
    contrast = white - black
    lit = contrast >= min_contrast * full
    with np.errstate(divide="ignore", invalid="ignore"):
        norm = np.where(lit, (grid - black) / contrast, 0.5)
    return np.clip(norm, 0.0, 1.0).astype(np.float32), lit


def _square_size(binary: np.ndarray) -> float:
    """Median side (camera px) of the checker squares: connected components of both colours (4-connected)."""
    import cv2

    sides = []
    for img in (binary, ~binary):
        _n, _, stats, _ = cv2.connectedComponentsWithStats(img.astype(np.uint8), connectivity=4)
        area = stats[1:, cv2.CC_STAT_AREA]
        w, h = stats[1:, cv2.CC_STAT_WIDTH], stats[1:, cv2.CC_STAT_HEIGHT]
        squareish = (area > 16) & (area > 0.5 * w * h) & (np.maximum(w, h) < 3 * np.minimum(w, h))
        sides.append(np.sqrt(area[squareish]))
    all_sides = np.concatenate(sides)
    if all_sides.size < 4:
        raise DetectionError("no grid squares found in the grid frame",
                             hint="check that the projector shows the grid and the camera is focused")
    return float(np.median(all_sides))


def detect_grid_corners(norm: np.ndarray, lit: np.ndarray, square_px: float) -> np.ndarray:
    """X-junction corners (N, 2) of a normalised checker image: Harris, local maxima, sub-pixel, ring test."""
    import cv2

    block = max(2, round(square_px / 5))
    response = cv2.cornerHarris(norm, block, 3, 0.04)
    peak = cv2.dilate(response, np.ones((3, 3), np.uint8))
    strong = (response == peak) & (response > 0.05 * float(response.max())) & lit
    ys, xs = np.nonzero(strong)
    if xs.size == 0:
        return np.zeros((0, 2))
    pts = np.column_stack([xs, ys]).astype(np.float64)
    score = response[ys, xs]
    # blurred, sheared junctions give Harris two lobes beside the saddle: refine every peak to the saddle
    # first (cornerSubPix), then test and merge
    win = max(2, round(square_px / 4))
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
    image8 = np.clip(norm * 255.0, 0, 255).astype(np.uint8)
    refined = cv2.cornerSubPix(image8, pts.astype(np.float32).reshape(-1, 1, 2), (win, win), (-1, -1), criteria)
    moved = np.asarray(refined, dtype=np.float64).reshape(-1, 2)
    stayed = np.linalg.norm(moved - pts, axis=1) < square_px / 4.0  # must not wander off to another feature
    keep = stayed & _x_junction(norm, moved, square_px)
    pts, score = moved[keep], score[keep]
    if len(pts) == 0:
        return np.zeros((0, 2))
    # one corner per cluster (two lobes refine to the same saddle): keep the strongest within a third of a square
    from scipy.spatial import cKDTree

    order = np.argsort(-score)
    pts = pts[order]
    tree = cKDTree(pts)
    taken = np.zeros(len(pts), dtype=bool)
    chosen = []
    for k in range(len(pts)):
        if taken[k]:
            continue
        chosen.append(k)
        taken[tree.query_ball_point(pts[k], square_px / 3.0)] = True
    return np.asarray(pts[chosen])


def _x_junction(norm: np.ndarray, pts: np.ndarray, square_px: float) -> np.ndarray:
    """(N,) bool: on a circle of 0.3 squares around the point the image alternates dark/bright four times,
    each of the four runs spanning at least 3 of 24 samples."""
    import cv2

    angles = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    radius = 0.3 * square_px
    rx = pts[:, 0:1] + radius * np.cos(angles)[None, :]
    ry = pts[:, 1:2] + radius * np.sin(angles)[None, :]
    h, w = norm.shape
    inside = (rx.min(axis=1) >= 0) & (ry.min(axis=1) >= 0) & (rx.max(axis=1) <= w - 1) & (ry.max(axis=1) <= h - 1)
    samples = cv2.remap(norm, rx.astype(np.float32), ry.astype(np.float32), cv2.INTER_LINEAR)
    bright = samples > 0.5
    changes = bright != np.roll(bright, 1, axis=1)
    n_changes = changes.sum(axis=1)
    # run lengths: distances between consecutive changes around the circle
    shortest = np.zeros(len(pts), dtype=np.int64)
    for k in np.flatnonzero(n_changes == 4):
        at = np.flatnonzero(changes[k])
        shortest[k] = int(np.min(np.diff(np.r_[at, at[0] + 24])))
    return np.asarray(inside & (n_changes == 4) & (shortest >= 3))


def _anchor(norm: np.ndarray, lit: np.ndarray, square_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Camera position (2,) of the anchor dot (a small bright blob enclosed by dark) and its pixels (H, W) bool."""
    import cv2

    bright = ((norm > 0.5) & lit).astype(np.uint8)
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(bright, connectivity=4)
    expected = (square_px / 3.0) ** 2
    best, best_score, best_label = None, np.inf, -1
    for k in range(1, n):
        area = stats[k, cv2.CC_STAT_AREA]
        if not (0.2 * expected < area < 3.0 * expected):
            continue
        x, y, w, h = (int(stats[k, i]) for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH,
                                                   cv2.CC_STAT_HEIGHT))
        pad = max(2, int(square_px / 6))
        y0, y1 = max(0, y - pad), min(norm.shape[0], y + h + pad)
        x0, x1 = max(0, x - pad), min(norm.shape[1], x + w + pad)
        ring = norm[y0:y1, x0:x1][labels[y0:y1, x0:x1] != k]
        if ring.size == 0 or np.mean(ring < 0.5) < 0.9:
            continue  # not enclosed by a dark square
        score = abs(np.log(area / expected))
        if score < best_score:
            best, best_score, best_label = centroids[k], score, k
    if best is None:
        raise DetectionError("the grid's anchor dot was not found",
                             hint="the centre of the projected grid must fall on the part or the background, "
                                  "lit and in focus")
    blob = cv2.dilate((labels == best_label).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    return np.asarray(best, dtype=np.float64), blob


def index_grid(corners: np.ndarray, anchor_px: np.ndarray, origin: tuple[int, int], square_px: float,
               depth: Callable[[int, tuple[int, int]], float] | None = None,
               max_depth_step: Callable[[float], float] | None = None,
               norm: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Lattice indices of corners by a walk from the anchor square: ``(corner rows (M,), lattice (M, 2))``.

    With ``depth(corner, (i, j))`` (the depth the corner would have with that index) and
    ``max_depth_step(z)``, a step whose depth jumps more than ``max_depth_step`` is refused: across a
    depth edge the lattice seen by the camera shifts, often by about a whole period, which the
    positions alone cannot tell. With ``norm`` (the normalised grid frame) a corner must also show
    the checker parity of its index: the square below-right of lattice corner (i, j) is dark when
    i + j is even, so an index off by one column or row is refused.
    """
    from scipy.spatial import cKDTree

    if len(corners) < 4:
        raise DetectionError(f"only {len(corners)} grid corners found", hint="check focus and exposure")
    tree = cKDTree(corners)
    # the anchor square's corners: the (three or) four corners nearest the dot, in angular order around
    # it (robust to the shear a tilted surface gives the lattice); a missing fourth corner is completed
    # as a parallelogram; top-left is the one with the smallest x + y, then clockwise in the image
    rel = corners - anchor_px
    dist = np.linalg.norm(rel, axis=1)
    near = [int(k) for k in np.argsort(dist)[:4] if dist[k] < 1.2 * square_px]
    if len(near) < 3:
        raise DetectionError("the corners around the grid's anchor square were not found",
                             hint="the grid's centre must fall on a lit, in-focus surface")
    if len(near) == 4:
        angle4 = np.arctan2(rel[near, 1], rel[near, 0])
        ring = [near[k] for k in np.argsort(angle4)]
        if max(np.diff(np.sort(np.r_[angle4, angle4.min() + 2 * np.pi]))) > 0.75 * np.pi:
            near = near[:3]  # four corners that do not surround the dot: drop the farthest
    if len(near) == 3:
        angle3 = np.arctan2(rel[near, 1], rel[near, 0])
        order = np.argsort(angle3)
        sorted3 = [near[k] for k in order]
        gaps = np.diff(np.r_[np.sort(angle3), np.sort(angle3)[0] + 2 * np.pi])
        g = int(np.argmax(gaps))  # the missing corner lies after sorted3[g]
        ring = [*sorted3[g + 1:], *sorted3[:g + 1]]  # starts just after the gap: a, b, c (missing one after c)
        virtual = corners[ring[2]] + corners[ring[0]] - corners[ring[1]]
        slots: list[int | None] = [*ring, None]
        xy = [corners[k] for k in ring] + [virtual]
    else:
        slots = list(ring)
        xy = [corners[k] for k in ring]
    start = int(np.argmin([p[0] + p[1] for p in xy]))
    slots = slots[start:] + slots[:start]
    xy = xy[start:] + xy[:start]
    # clockwise in the image (y down) from top-left: TL, TR, BR, BL
    tl_xy, tr_xy, br_xy, bl_xy = xy
    u0 = 0.5 * ((tr_xy - tl_xy) + (br_xy - bl_xy))
    v0 = 0.5 * ((bl_xy - tl_xy) + (br_xy - tr_xy))
    tl, tr, br, bl = slots
    picks = [tl, tr, bl, br]
    ox, oy = origin
    index: dict[int, tuple[int, int]] = {k: ij for k, ij in zip(
        picks, ((ox, oy), (ox + 1, oy), (ox, oy + 1), (ox + 1, oy + 1)), strict=True) if k is not None}
    axes: dict[int, tuple[np.ndarray, np.ndarray]] = {k: (u0, v0) for k in index}
    taken: dict[tuple[int, int], int] = {v: k for k, v in index.items()}
    queue = deque(index)
    conflicts: set[int] = set()
    while queue:
        k = queue.popleft()
        i, j = index[k]
        u, v = axes[k]
        for di, dj, step in ((1, 0, u), (-1, 0, -u), (0, 1, v), (0, -1, -v)):
            target = (i + di, j + dj)
            if target in taken:
                continue
            guess = corners[k] + step
            d, m = tree.query(guess)
            if d > np.linalg.norm(step) / 3.0:
                continue
            m = int(m)
            if m in index:
                if index[m] != target:
                    conflicts.add(m)
                continue
            if norm is not None and _dark_below_right(norm, corners[m], u, v) != ((target[0] + target[1]) % 2 == 0):
                continue
            if depth is not None and max_depth_step is not None:
                z0, z1 = depth(k, (i, j)), depth(m, target)
                if not (np.isfinite(z1) and abs(z1 - z0) <= max_depth_step(z0)):
                    continue
            index[m] = target
            taken[target] = m
            found = corners[m] - corners[k]
            axes[m] = (found * di, v) if di else (u, found * dj)
            queue.append(m)
    rows = np.array([k for k in index if k not in conflicts], dtype=np.int64)
    lattice = np.array([index[int(k)] for k in rows], dtype=np.int64).reshape(-1, 2)
    return rows, lattice


def _dark_below_right(norm: np.ndarray, p: np.ndarray, u: np.ndarray, v: np.ndarray) -> bool | None:
    """Whether the square below-right of a corner (along the local steps u, v) is darker than the one
    below-left; None when the samples fall outside the image."""
    h, w = norm.shape
    a = p + 0.3 * (u + v)
    b = p + 0.3 * (v - u)
    if not all(0 <= q[0] <= w - 1 and 0 <= q[1] <= h - 1 for q in (a, b)):
        return None
    va = norm[round(a[1]), round(a[0])]
    vb = norm[round(b[1]), round(b[0])]
    return bool(va < vb)


def scan_grid(capture: Capture, calibration: ProCamCalibration, *, min_contrast: float = 0.04,
              max_gap_px: float = 2.0, max_depth_step: float = 1.5) -> GridScan:
    """Reconstruct the corners of a static-grid capture (white, black, grid frames).

    ``max_gap_px``: drop corners whose rays pass farther apart than this many projector pixels'
    footprint (a wrong row index shows as a large gap). ``max_depth_step``: largest depth change
    between neighbouring corners, in lattice steps' footprint (a wrong column index shows as a jump).
    """
    seq = capture.sequence
    entry = seq.entries[seq.find("grid")[0]] if seq.find("grid") else None
    if entry is None:
        raise InputError("the capture has no grid frame", hint="use `asbuilt sl patterns --kind grid`")
    calibration.check_sizes(capture.camera_size, seq.size, where="grid capture")
    norm, lit = _normalised(capture, min_contrast)
    square = _square_size((norm > 0.5) & lit)
    anchor, blob = _anchor(norm, lit, square)
    # paint the dot black: its edges would otherwise disturb the corners of the anchor square
    norm = norm.copy()
    norm[blob] = 0.0
    corners = detect_grid_corners(norm, lit, square)
    s = float(entry.grid_px)
    fp = float(calibration.projector.K[0, 0])

    def depth(k: int, ij: tuple[int, int]) -> float:
        p, _, _ = triangulate_pairs(corners[k:k + 1], np.array([[ij[0] * s - 0.5, ij[1] * s - 0.5]]), calibration)
        return float(p[0, 2])

    # a wrong column index moves a corner's depth by one lattice step's footprint times z / baseline (2-5 in
    # usual rigs); neighbours on a surface up to ~55 deg steep differ by at most 1.5 footprints
    rows, lattice = index_grid(corners, anchor, entry.grid_origin, square, depth=depth,
                               max_depth_step=lambda z: max_depth_step * s * abs(z) / fp, norm=norm)
    projector_px = lattice.astype(np.float64) * s - 0.5
    inside = ((lattice[:, 0] > 0) & (lattice[:, 1] > 0) & (projector_px[:, 0] < seq.width - 1)
              & (projector_px[:, 1] < seq.height - 1))
    rows, lattice, projector_px = rows[inside], lattice[inside], projector_px[inside]
    cam_px = corners[rows]
    points, gap, angle = triangulate_pairs(cam_px, projector_px, calibration)
    footprint = np.abs(points[:, 2]) / calibration.projector.K[0, 0]
    good = np.isfinite(points).all(axis=1) & (points[:, 2] > 0) & (gap <= max_gap_px * footprint)
    good &= angle > np.radians(1.0)
    if good.sum() < 3:
        raise ReconstructionError(f"the static grid gave {int(good.sum())} usable corners",
                                  hint="check the calibration and that the grid is in focus on the part")
    cam_px, lattice, projector_px = cam_px[good], lattice[good], projector_px[good]
    points, gap = points[good], gap[good]
    i0, j0 = lattice.min(axis=0)
    ni, nj = lattice.max(axis=0) - (i0, j0) + 1
    organised = np.full((nj, ni, 3), np.nan)
    organised[lattice[:, 1] - j0, lattice[:, 0] - i0] = points
    mesh, vindex = grid_mesh(organised, max_edge_mm=None)
    # reorder so that vertex k is point k
    order = vindex[lattice[:, 1] - j0, lattice[:, 0] - i0]
    inverse = np.empty(len(order), dtype=np.int64)
    inverse[order] = np.arange(len(order))
    # drop cells spanning a depth step: longer than 3 lattice steps at the cell's depth
    faces = inverse[mesh.faces]
    v = points
    longest = np.max(np.stack([np.linalg.norm(v[faces[:, a]] - v[faces[:, b]], axis=1)
                               for a, b in ((0, 1), (1, 2), (2, 0))]), axis=0)
    step_mm = s * np.abs(v[faces[:, 0], 2]) / calibration.projector.K[0, 0]
    faces = faces[longest <= 3.0 * step_mm]
    return GridScan(cam_px, lattice, projector_px, points, gap, Mesh(points, faces), len(corners))
