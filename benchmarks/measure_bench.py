"""Photo gauging (``asbuilt measure``) against ground truth, beside plain OpenCV on the same rectified photos.

    python -m benchmarks.measure_bench            # everything; JSON in benchmarks/results/measure.json
    python -m benchmarks.measure_bench --quick    # 4 small photos, no speed curve (development)
    python -m benchmarks.measure_bench --held-out # the 44 photos drawn with other seeds, accuracy only
    python -m benchmarks.measure_bench --held-out --seed 4040   # ... drawn with seed 4040 instead
    python -m benchmarks.measure_bench --summary-only   # the tables again from results/measure.json
    python -m benchmarks.measure_bench --renders DIR    # keep the rendered photos in DIR and reuse them
    python -m benchmarks.measure_bench job PHOTO.npz REPEATS   # one speed job in this process (used by the table)

**Photos.** 44 renders from :mod:`asbuilt.synth` (seeded, :func:`_case`): plates with holes, flat L
brackets with holes, slotted bars and rounded plates with holes, of random sizes, lying on an ArUco mat
(A4 with 30 mm markers or A5 with 20 mm markers, with the paper sheet or without it, so that the part
lies on the textured table, at random; the table is a brown wood-like noise texture of random scale and
contrast, the part grey metal with its own texture) or, for 12 photos, beside a red circle sticker of
20–30 mm on the textured table. 2.0–5.0 MP cameras with Brown–Conrady distortion; tilt 0–25° with the
mat, 0–0.5° with the sticker. Every photo has optical blur (0.5–1.3 px), Poisson–Gaussian noise, gamma,
vignetting; about half are JPEG-coded (quality 75–95); the lighting is one of: light beside the camera,
a side light at 35–55° elevation casting hard shadows, a close light with distance fall-off (uneven), or
two lights. The measurement gets the camera calibration (``--calibration``) and the part's thickness
(``--thickness``), as a user would give them.

**Held out.** ``--held-out`` draws the same 44 kinds of photo with another seed (``HELD_OUT_SEED``):
the methods were developed against the photos above, and these tell how far that carries. Some of
those photos have since been looked at to find causes of error (3030: photos 10, 18, 35; 7777: 1, 29), so
``--seed N`` draws the set with a seed of one's choice (``results/measure_held_out_N.json``): a seed
measured once and never looked into is a fresh test.

**Truth.** The part's exact top profile placed in the world; width and height of its minimum-area
rectangle (shapely's ``oriented_envelope``), hole diameters. Holes are matched to the measured ones
by centre (within 2 mm, centres carried into the measurement's frame by the camera and the mapping
found); slots count as holes, only round holes give diameter errors. ``diameters`` counts the round
holes measured as circles (a round hole whose edge fits no circle is found but given no diameter).

**Uncertainty.** Each width, height and hole diameter is reported with a standard uncertainty
(``measurement.json``); the share of errors within one and two of them is printed (for normal errors
68 % and 95 %). The systematic edge offsets in that model (``asbuilt.profile.outline.EDGE_BIAS_PX``,
``asbuilt.profile.dimensions.DEPARTURE_GAIN``) were fitted on the default photos; the held-out seeds
test it.

**Peer.** Plain OpenCV on the same photo with the same homography (ours, so the comparison isolates
the outline method): ``undistort`` + ``warpPerspective`` onto the part's top plane at the photo's
scale, the reference areas painted over, then (a) Gaussian blur + Otsu threshold or (b) Canny +
dilate/erode (the source's), ``findContours``, the largest region's ``minAreaRect`` for width and
height and ``fitEllipse`` of each hole contour for diameters.

**Speed.** ``measure_photo`` on one core (``sched_setaffinity``, one OpenCV thread) in a fresh process
per size (its peak RSS is its own), 2, 3 and 5 MP, median of repeats; the CAD export of the run folder
(``write_measurement``: DXF, SVG, STEP, STL, macros, overlay, report) timed separately; the peer's time
on the same photo (its reference detection is ours, so it is counted in both). The speed scene's walls
are hidden (no crease fit), so the accuracy pass's own times, every photo of every kind, are also
tabled by size (wall-clock, both cores free).

**Real photos.** ``../shared/data``: the ChArUco view ``choriginal.jpg`` rectified by its own ArUco
markers (our ``--markers`` path: edge-refined marker corners, homography) and the 40 mm squares
measured at the ChArUco corners; the 13 left chessboard views (9 x 6 inner corners, 25 units per
square by the calibration file) rectified by the corners of the board's left half
(``homography_mapping``) and the squares of the right half measured, with OpenCV's stored intrinsics.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import print_table, run_job, write_results

DATA = Path(os.environ.get("ASBUILT_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
SEED = 2026  # the benchmark photos' seed (with each photo's index)
HELD_OUT_SEED = 3030  # --held-out's default seed; looked into since (module notes): --seed N for a fresh one
SIZES = [(1632, 1224), (2048, 1536), (2304, 1728), (2592, 1944)]  # 2.0, 3.1, 4.0, 5.0 MP
SPEED_SIZES = [(1632, 1224), (2048, 1536), (2592, 1944)]
N_ARUCO, N_CIRCLE = 32, 12
KINDS = ["plate", "bracket", "slotted", "rounded"]
LIGHTS = ["camera", "side", "uneven", "two"]
MATCH_MM = 2.0


# --------------------------------------------------------------------------- parts with their truth

def _circle_ring(x: float, y: float, r: float) -> np.ndarray:
    from asbuilt.synth import segments_for_radius

    n = segments_for_radius(r)
    t = -2.0 * math.pi * np.arange(n) / n  # clockwise: a hole
    return np.column_stack([x + r * np.cos(t), y + r * np.sin(t)])


def _free_holes(gen: np.random.Generator, inside: Any, count: int, d_range: tuple[float, float],
                margin: float) -> list[tuple[float, float, float]]:
    """Up to ``count`` round holes placed at random inside the shapely polygon ``inside``."""
    from shapely import Point

    holes: list[tuple[float, float, float]] = []
    lo_x, lo_y, hi_x, hi_y = inside.bounds
    for _ in range(400):
        if len(holes) == count:
            break
        d = float(gen.uniform(*d_range))
        x, y = float(gen.uniform(lo_x, hi_x)), float(gen.uniform(lo_y, hi_y))
        disc = Point(x, y).buffer(d / 2.0 + margin)
        if not inside.contains(disc):
            continue
        if any(math.hypot(x - hx, y - hy) < (d + hd) / 2.0 + margin for hx, hy, hd in holes):
            continue
        holes.append((round(x, 3), round(y, 3), round(d, 3)))
    return holes


def _part(kind: str, gen: np.random.Generator, scale: float) -> tuple[Any, dict[str, Any]]:
    """``(synth Part, truth)``; truth: ``outline`` (N, 2) CCW dense ring, ``holes`` [{center, diameter|None}],
    ``thickness``, all in the part frame (mm)."""
    from shapely import Polygon

    from asbuilt import synth
    from asbuilt.geometry.profile import Circle2D
    from asbuilt.profile.fit import sample_primitives

    length = float(gen.uniform(90.0, 150.0)) * scale
    width = float(gen.uniform(50.0, 85.0)) * scale
    t = float(gen.uniform(3.0, 8.0))
    rect = Polygon([(-length / 2, -width / 2), (length / 2, -width / 2), (length / 2, width / 2),
                    (-length / 2, width / 2)])
    if kind == "plate":
        holes = _free_holes(gen, rect, int(gen.integers(2, 6)), (5.0 * scale + 1, 20.0 * scale), 4.0)
        part = synth.plate_with_holes(length, width, t, holes)
    elif kind == "rounded":
        r = float(gen.uniform(5.0, 0.3 * min(length, width)))
        holes = _free_holes(gen, rect.buffer(-r * 0.6), int(gen.integers(1, 4)), (5.0 * scale + 1, 22.0 * scale), 4.0)
        part = synth.rounded_plate(length, width, t, r, holes)
    elif kind == "slotted":
        width = min(width, float(gen.uniform(28.0, 45.0)) * max(scale, 0.8))
        sw = float(gen.uniform(0.25, 0.45)) * width
        n = int(gen.integers(1, 3))
        span = length / n
        slots = [(-length / 2 + span * (k + 0.5), 0.0, float(gen.uniform(1.6, 3.0)) * sw, sw) for k in range(n)]
        slots = [(x, y, min(sl, span - 10.0), sw) for x, y, sl, sw in slots if min(sl, span - 10.0) > sw * 1.2]
        part = synth.slotted_bar(length, width, t, slots or [(0.0, 0.0, 2.0 * sw, sw)])
    else:  # a flat L bracket: a rectangle with one corner cut away, holes in both legs
        a = float(gen.uniform(0.35, 0.6)) * length
        b = float(gen.uniform(0.4, 0.6)) * width
        hx, hy = length / 2, width / 2
        outline = np.array([[-hx, -hy], [hx, -hy], [hx, -hy + b], [-hx + a, -hy + b], [-hx + a, hy], [-hx, hy]])
        poly = Polygon(outline)
        holes = _free_holes(gen, poly, int(gen.integers(2, 5)), (5.0 * scale + 1, 14.0 * scale), 4.0)
        mesh = synth.extrude_profile(outline, [_circle_ring(x, y, d / 2) for x, y, d in holes], height_mm=t)
        top = {"outline": [{"kind": "line", "start_mm": list(p), "end_mm": list(q)}
                           for p, q in zip(outline.tolist(), np.roll(outline, -1, axis=0).tolist(), strict=True)],
               "holes": [[{"kind": "circle", "center_mm": [x, y], "radius_mm": d / 2}] for x, y, d in holes]}
        part = synth.Part("flat_bracket", mesh, {"length_mm": length, "width_mm": width, "thickness_mm": t,
                                                 "top_profile": top})
    outline_prims, hole_prims = synth.profile_primitives(part.dimensions["top_profile"])
    ring = sample_primitives(outline_prims, max_chord_mm=1e-4, max_points=20000)
    truth_holes = []
    for loop in hole_prims:
        pts = sample_primitives(loop, max_chord_mm=1e-4, max_points=20000)
        round_hole = len(loop) == 1 and isinstance(loop[0], Circle2D)
        truth_holes.append({"center": Polygon(pts).centroid.coords[0],
                            "diameter": 2.0 * float(loop[0].radius_mm) if round_hole else None})
    return part, {"outline": ring, "holes": truth_holes, "thickness": float(part.dimensions["thickness_mm"])}


def _min_rect(points: np.ndarray) -> tuple[float, float]:
    from shapely import MultiPoint, oriented_envelope

    env = np.asarray(oriented_envelope(MultiPoint(points)).exterior.coords)[:4]
    a, b = np.linalg.norm(env[1] - env[0]), np.linalg.norm(env[2] - env[1])
    return float(max(a, b)), float(min(a, b))


# --------------------------------------------------------------------------- scenes

def _intrinsics(size: tuple[int, int], hfov_deg: float, gen: np.random.Generator) -> Any:
    from asbuilt.geometry.camera import CameraIntrinsics

    w, h = size
    base = CameraIntrinsics.from_fov(w, h, hfov_deg=hfov_deg)
    K = base.K.copy()
    K[0, 2] += gen.uniform(-0.01, 0.01) * w
    K[1, 2] += gen.uniform(-0.01, 0.01) * h
    dist = np.array([gen.uniform(-0.08, -0.02), gen.uniform(0.0, 0.03), gen.uniform(-5e-4, 5e-4),
                     gen.uniform(-5e-4, 5e-4), 0.0])
    return CameraIntrinsics(K, dist, w, h)


def _camera(intrinsics: Any, target: np.ndarray, tilt_deg: float, azimuth: float, keep_in_view: np.ndarray,
            fill: float) -> Any:
    """The closest camera at this tilt whose image holds every ``keep_in_view`` point within ``fill`` of the frame."""
    from asbuilt.synth import PinholeCamera

    t = math.radians(tilt_deg)
    direction = np.array([math.sin(t) * math.cos(azimuth), math.sin(t) * math.sin(azimuth), math.cos(t)])
    up = [0.0, 1.0, 0.0] if tilt_deg < 60 else [0.0, 0.0, 1.0]
    w, h = intrinsics.width, intrinsics.height
    margin = np.array([w, h]) * (1.0 - fill) / 2.0
    chosen = None
    for d in np.geomspace(2500.0, 150.0, 120):
        cam = PinholeCamera.look_at(intrinsics, target + d * direction, target, up=up)
        px = cam.project(keep_in_view)
        if np.all(px >= margin) and np.all(px <= np.array([w - 1, h - 1]) - margin):
            chosen = cam
        else:
            break
    if chosen is None:
        raise RuntimeError("no camera distance keeps the scene in view")
    return chosen


def _lights(kind: str, gen: np.random.Generator, eye: np.ndarray) -> tuple[tuple[Any, ...], float]:
    from asbuilt.synth import PointLight

    if kind == "camera":
        return (PointLight(eye + gen.uniform(-60, 60, 3), 0.6),), 0.35
    if kind == "side":
        el, az = math.radians(gen.uniform(35.0, 55.0)), gen.uniform(0.0, 2.0 * math.pi)
        d = 1500.0
        p = d * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        return (PointLight(p, 0.75),), 0.2
    if kind == "uneven":
        az = gen.uniform(0.0, 2.0 * math.pi)
        p = np.array([260.0 * math.cos(az), 260.0 * math.sin(az), 330.0])
        return (PointLight(p, 0.8, reference_distance_mm=420.0),), 0.25
    az = gen.uniform(0.0, 2.0 * math.pi)
    return (PointLight(np.array([900 * math.cos(az), 900 * math.sin(az), 1100.0]), 0.45),
            PointLight(np.array([-700 * math.cos(az), -700 * math.sin(az), 1300.0]), 0.35)), 0.25


def _case(index: int, *, quick: bool = False, seed: int = SEED) -> dict[str, Any]:
    """Scene, camera, render options and truth of benchmark photo ``index`` (seeded by it and ``seed``)."""
    from asbuilt.frames import Rigid3
    from asbuilt.synth import (
        CircleSticker,
        Material,
        Scene,
        SceneObject,
        SensorNoise,
        Table,
        aruco_mat_layout,
        markers_from_layout,
        table_pose,
        world_from_mat_centered,
    )

    gen = np.random.default_rng([seed, index])
    circle = index >= N_ARUCO
    kind = KINDS[index % len(KINDS)]
    small = (not circle) and index % 3 == 2  # an A5 mat with 20 mm markers and smaller parts
    size = (1024, 768) if quick else SIZES[(index // 2) % len(SIZES)]
    scale = 0.62 if small else (0.8 if circle else 1.0)
    part, truth = _part(kind, gen, scale)
    grey = gen.uniform(0.25, 0.5)
    material = Material(np.array([grey, grey * 1.02, grey * 1.06]), specular=0.25, shininess=30.0, texture="noise",
                        texture_scale_mm=2.5, texture_contrast=float(gen.uniform(0.1, 0.3)),
                        texture_seed=int(gen.integers(1 << 30)))
    wood = float(gen.uniform(0.4, 0.65))  # a brown, wood-like table: textured, and not the part's grey
    table_rgb = np.array([wood, wood * gen.uniform(0.72, 0.82), wood * gen.uniform(0.5, 0.62)])
    table = Table(Material(table_rgb, texture="noise", texture_scale_mm=float(gen.uniform(4.0, 15.0)),
                           texture_contrast=float(gen.uniform(0.2, 0.45)), texture_seed=int(gen.integers(1 << 30))),
                  half_size_mm=np.array([900.0, 900.0]))
    angle = float(gen.uniform(-0.5, 0.5))
    offset = gen.uniform(-8.0, 8.0, 2) * scale
    world_from_part = Rigid3.from_rotvec([0.0, 0.0, angle], [offset[0], offset[1], 0.0])
    info: dict[str, Any] = {"index": index, "kind": kind, "size": f"{size[0]}x{size[1]}",
                            "megapixels": round(size[0] * size[1] / 1e6, 2), "thickness_mm": truth["thickness"]}
    if circle:
        tilt = float(gen.uniform(0.0, 0.5))
        diameter = float(gen.choice([20.0, 25.0, 30.0]))
        ext = np.abs(truth["outline"]).max(axis=0)
        side = 1.0 if gen.uniform() < 0.5 else -1.0
        sticker_xy = np.array([0.0, side * (ext[1] + diameter / 2 + gen.uniform(8.0, 15.0))])
        markers: tuple[Any, ...] = (CircleSticker(diameter, table_pose(*sticker_xy)),)
        keep = np.vstack([world_from_part.apply(np.column_stack([truth["outline"], np.zeros(len(truth["outline"]))])),
                          [[*sticker_xy + [0, side * diameter], 0.0]]])
        target = np.array([0.0, sticker_xy[1] / 2.0, 0.0])
        info.update(reference="circle", sticker_mm=diameter, sheet=False, mat=None)
        layout = None
    else:
        tilt = float(25.0 * (index % 8) / 7.0 * gen.uniform(0.85, 1.0))
        mat = "A5" if small else "A4"
        layout = aruco_mat_layout(mat, marker_mm=20.0 if small else 30.0)
        sheet = bool(gen.uniform() < 0.5)
        world_from_mat = world_from_mat_centered(layout, 0.0, 0.0, float(gen.uniform(-0.05, 0.05)))
        markers = markers_from_layout(layout, world_from_mat, sheet=sheet)
        corners = np.vstack([m["corners_mm"] for m in layout["markers"]])
        keep = world_from_mat.apply(np.column_stack([corners, np.zeros(len(corners))]))
        target = np.zeros(3)
        info.update(reference="aruco", mat=mat, sheet=sheet)
    intrinsics = _intrinsics(size, float(gen.uniform(40.0, 60.0)), gen)
    camera = _camera(intrinsics, target, tilt, gen.uniform(0.0, 2.0 * math.pi), keep, 0.8 if circle else 0.95)
    light = LIGHTS[(index + index // 4) % len(LIGHTS)]
    lights, ambient = _lights(light, gen, camera.center_world_mm)
    scene = Scene((SceneObject.from_part(part, world_from_part, material=material, object_id=1),), table=table,
                  markers=markers, lights=lights, ambient=ambient)
    options = {"supersample": 4, "blur_sigma_px": float(gen.uniform(0.5, 1.3)),
               "noise": SensorNoise(float(gen.uniform(2000.0, 6000.0)), float(gen.uniform(3.0, 6.0))),
               "vignetting": float(gen.uniform(0.1, 0.4)), "gamma": 2.2,
               "jpeg_quality": int(gen.integers(75, 96)) if gen.uniform() < 0.5 else None}
    info.update(tilt_deg=round(tilt, 3), light=light, blur_sigma_px=round(options["blur_sigma_px"], 3),
                jpeg_quality=options["jpeg_quality"])
    return {"info": info, "scene": scene, "camera": camera, "options": options, "truth": truth,
            "world_from_part": world_from_part, "layout": layout,
            "sticker_mm": info.get("sticker_mm")}


def _render(case: dict[str, Any]) -> np.ndarray:
    from asbuilt.synth import render_photo

    return render_photo(case["scene"], case["camera"], rng=case["info"]["index"], **case["options"]).image


def _spec(case: dict[str, Any]) -> Any:
    from asbuilt.calibrate.mat import MatLayout
    from asbuilt.pipelines.measure import ReferenceSpec

    if case["layout"] is None:
        return ReferenceSpec("circle", diameter_mm=float(case["sticker_mm"]), source=f"circle:{case['sticker_mm']}")
    return ReferenceSpec("aruco", layout=MatLayout.from_dict(case["layout"]), source="layout")


# --------------------------------------------------------------------------- the peer: plain OpenCV

def _raster_from_px(mapping: Any, height_mm: float, res_mm: float, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """3x3: undistorted pixels -> raster pixels of the plane z = height_mm (x right, y down the raster)."""
    C = mapping.camera_center_mm
    f = (C[2] - height_mm) / (C[2] - mapping.reference_height_mm)
    to_height = np.array([[f, 0.0, C[0] * (1 - f)], [0.0, f, C[1] * (1 - f)], [0.0, 0.0, 1.0]])
    to_raster = np.array([[1.0 / res_mm, 0.0, -lo[0] / res_mm], [0.0, -1.0 / res_mm, hi[1] / res_mm], [0, 0, 1.0]])
    return to_raster @ to_height @ mapping.ref_from_px


def opencv_peer(image: np.ndarray, reference: Any, thickness_mm: float, method: str) -> dict[str, Any]:
    """Plain OpenCV on the photo rectified with our homography: width, height (mm) and hole diameters.

    ``method``: ``"otsu"`` (blur + Otsu) or ``"canny"`` (Canny + dilate/erode, the source's). Returns
    ``{"width_mm", "height_mm", "holes": [(centre_mm (2,), diameter_mm)]}`` in the mat frame, or
    ``{"failed": reason}``.
    """
    import cv2

    from asbuilt.calibrate.plane import apply_homography

    mapping = reference.mapping
    h, w = image.shape[:2]
    res = mapping.mm_per_px
    undist = image
    if mapping.intrinsics is not None and mapping.intrinsics.has_distortion:
        K, d = mapping.intrinsics.K, mapping.intrinsics.dist
        undist = cv2.undistort(image, K, d)
    if reference.region_px is not None:
        area = reference.region_px
    else:
        area = np.array([[0.0, 0.0], [w - 1.0, 0.0], [w - 1.0, h - 1.0], [0.0, h - 1.0]])
    area_mm = mapping.to_plane(area, thickness_mm)
    lo, hi = area_mm.min(axis=0), area_mm.max(axis=0)
    size = np.ceil((hi - lo) / res).astype(int) + 1
    M = _raster_from_px(mapping, thickness_mm, res, lo, hi)
    warped = cv2.warpPerspective(undist, M, (int(size[0]), int(size[1])), flags=cv2.INTER_LINEAR)
    valid = cv2.warpPerspective(np.full((h, w), 255, np.uint8), M, (int(size[0]), int(size[1])),
                                flags=cv2.INTER_NEAREST) > 0
    if reference.region_px is not None:
        inside = np.zeros(valid.shape, np.uint8)
        poly = apply_homography(M, mapping.undistort(reference.region_px))
        cv2.fillPoly(inside, [np.rint(poly).astype(np.int32)], 1)
        valid &= inside.astype(bool)
    painted = np.zeros(valid.shape, np.uint8)
    for poly in reference.exclude_px:
        q = apply_homography(M, mapping.undistort(poly))
        cv2.fillPoly(painted, [np.rint(q).astype(np.int32)], 1)
    painted = cv2.dilate(painted, np.ones((5, 5), np.uint8)).astype(bool)
    gray = cv2.cvtColor(warped, cv2.COLOR_BGR2GRAY)
    background = np.uint8(np.median(gray[valid & ~painted])) if (valid & ~painted).any() else np.uint8(128)
    gray[painted | ~valid] = background
    if method == "otsu":
        blurred = cv2.GaussianBlur(gray, (5, 5), 0)
        _, binary = cv2.threshold(blurred, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        band = np.zeros(binary.shape, bool)
        band[:8], band[-8:], band[:, :8], band[:, -8:] = True, True, True, True
        if np.mean(binary[band] > 0) > 0.5:  # the border (background) came out white: the part is dark
            binary = 255 - binary
        binary[~valid] = 0
        region = binary
    else:
        edges = cv2.Canny(cv2.GaussianBlur(gray, (5, 5), 0), 50, 150)
        kernel = np.ones((3, 3), np.uint8)
        region = cv2.erode(cv2.dilate(edges, kernel, iterations=2), kernel, iterations=1)
    contours, hierarchy = cv2.findContours(region, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    if not contours or hierarchy is None:
        return {"failed": "no contour"}
    hier = hierarchy[0]
    outer = [k for k in range(len(contours)) if hier[k][3] < 0]
    best = max(outer, key=lambda k: cv2.contourArea(contours[k]))
    (_, _), (a, b), _ = cv2.minAreaRect(contours[best])
    holes = []
    child = hier[best][2]
    while child >= 0:
        c = contours[child]
        if len(c) >= 12 and cv2.contourArea(c) > 9.0:
            (cx, cy), (ea, eb), _ = cv2.fitEllipse(c)
            centre = apply_homography(np.linalg.inv(M), [[cx, cy]])[0]
            centre_mm = mapping.to_plane(centre[None, :], thickness_mm)[0] if mapping.intrinsics is None else \
                _ideal_to_plane(mapping, centre, thickness_mm)
            holes.append((centre_mm, 0.5 * (ea + eb) * res))
        child = hier[child][0]
    return {"width_mm": float(max(a, b) * res), "height_mm": float(min(a, b) * res), "holes": holes}


def _ideal_to_plane(mapping: Any, ideal_px: np.ndarray, height_mm: float) -> np.ndarray:
    from asbuilt.calibrate.plane import apply_homography

    ref = apply_homography(mapping.ref_from_px, ideal_px[None, :])[0]
    C = mapping.camera_center_mm
    f = (C[2] - height_mm) / (C[2] - mapping.reference_height_mm)
    return np.asarray(C[:2] + (ref - C[:2]) * f)


# --------------------------------------------------------------------------- accuracy

def _truth_in_measurement_frame(case: dict[str, Any], mapping: Any) -> list[dict[str, Any]]:
    """True hole centres carried into the measurement's mat frame (camera projection + our mapping)."""
    t = case["truth"]["thickness"]
    out = []
    for hole in case["truth"]["holes"]:
        world = case["world_from_part"].apply(np.array([[*hole["center"], t]]))
        px = case["camera"].project(world)
        out.append({**hole, "center_mm": mapping.to_plane(px, t)[0]})
    return out


def _match(truth: list[dict[str, Any]], found: list[tuple[np.ndarray, float | None]]
           ) -> tuple[list[float], int, int, list[int]]:
    """``(diameter errors of matched round holes, holes found, false holes, index in found of each error)``."""
    used: set[int] = set()
    errors, hits, which = [], 0, []
    for hole in truth:
        best, dist = None, MATCH_MM
        for k, (c, _) in enumerate(found):
            dd = float(np.linalg.norm(np.asarray(c) - hole["center_mm"]))
            if k not in used and dd < dist:
                best, dist = k, dd
        if best is None:
            continue
        used.add(best)
        hits += 1
        d = found[best][1]
        if hole["diameter"] is not None and d is not None:
            errors.append(float(d - hole["diameter"]))
            which.append(best)
    return errors, hits, len(found) - len(used), which


def _evaluate_case(case: dict[str, Any], image: np.ndarray) -> dict[str, Any]:
    from asbuilt.errors import AsbuiltError
    from asbuilt.pipelines.measure import measure_photo

    info = dict(case["info"])
    world_outline = case["world_from_part"].apply(
        np.column_stack([case["truth"]["outline"], np.zeros(len(case["truth"]["outline"]))]))[:, :2]
    true_w, true_h = _min_rect(world_outline)
    info.update(true_width_mm=true_w, true_height_mm=true_h, true_holes=len(case["truth"]["holes"]),
                true_round_holes=sum(h["diameter"] is not None for h in case["truth"]["holes"]))
    start = time.perf_counter()
    try:
        result = measure_photo(f"case_{info['index']}.png", _spec(case), intrinsics=case["camera"].intrinsics,
                               thickness_mm=case["truth"]["thickness"], image=image)
    except AsbuiltError as exc:
        info.update(failed=f"{type(exc).__name__}: {exc}")
        return info
    info["seconds_2cores"] = time.perf_counter() - start
    mapping = result.reference.mapping
    info["mm_per_px"] = float(mapping.mm_per_px)
    truth_holes = _truth_in_measurement_frame(case, mapping)
    obj = max(result.objects, key=lambda o: o.area_mm2)
    info["objects"] = len(result.objects)
    info["width_rel"] = (obj.bbox["width_mm"] - true_w) / true_w
    info["height_rel"] = (obj.bbox["height_mm"] - true_h) / true_h
    # errors in units of the standard uncertainty the measurement reports for them
    info["width_z"] = (obj.bbox["width_mm"] - true_w) / obj.bbox["width_sigma_mm"]
    info["height_z"] = (obj.bbox["height_mm"] - true_h) / obj.bbox["height_sigma_mm"]
    found = [(h.circle.center_mm if h.circle is not None else np.mean(h.outline_mm, axis=0),
              2.0 * h.circle.radius_mm if h.circle is not None else None) for h in obj.holes]
    errors, hits, false, which = _match(truth_holes, found)
    info.update(hole_errors_mm=errors, holes_found=hits, false_holes=false, false_parts=len(result.objects) - 1,
                warnings=len(result.warnings),
                hole_z=[e / obj.holes[k].circle_sigma_mm[1] for e, k in zip(errors, which, strict=True)])
    for method in ("otsu", "canny"):
        start = time.perf_counter()
        peer = opencv_peer(image, result.reference, case["truth"]["thickness"], method)
        info[f"{method}_seconds"] = time.perf_counter() - start
        if "failed" in peer:
            info[f"{method}_failed"] = peer["failed"]
            continue
        info[f"{method}_width_rel"] = (peer["width_mm"] - true_w) / true_w
        info[f"{method}_height_rel"] = (peer["height_mm"] - true_h) / true_h
        e, hit, fa, _ = _match(truth_holes, [(c, d) for c, d in peer["holes"]])
        info.update({f"{method}_hole_errors_mm": e, f"{method}_holes_found": hit, f"{method}_false_holes": fa})
    return info


def _abs_median(values: list[float]) -> float | None:
    return float(statistics.median(abs(v) for v in values)) if values else None


def _abs_max(values: list[float]) -> float | None:
    return float(max(abs(v) for v in values)) if values else None


def _summary(rows: list[dict[str, Any]], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for ref in ("aruco", "circle"):
        sub = [r for r in rows if r["reference"] == ref and f"{prefix}width_rel" in r]
        rel = [r[f"{prefix}width_rel"] for r in sub] + [r[f"{prefix}height_rel"] for r in sub]
        holes = [e for r in sub for e in r.get(f"{prefix}hole_errors_mm", [])]
        fine = [e for r in sub if r.get("mm_per_px", 1.0) <= 0.12 for e in r.get(f"{prefix}hole_errors_mm", [])]
        out[ref] = {
            "photos": len([r for r in rows if r["reference"] == ref]), "measured": len(sub),
            "median_rel_error_pct": None if not rel else 100 * _abs_median(rel),  # type: ignore[operator]
            "worst_rel_error_pct": None if not rel else 100 * _abs_max(rel),  # type: ignore[operator]
            "hole_diameter_median_abs_error_mm": _abs_median(holes),
            "hole_diameter_median_signed_error_mm": float(statistics.median(holes)) if holes else None,
            "hole_diameter_median_abs_error_mm_at_le_0.12_mm_per_px": _abs_median(fine),
            "hole_diameter_p90_abs_error_mm": float(np.percentile(np.abs(holes), 90)) if holes else None,
            "round_holes_true": sum(r.get("true_round_holes", 0) for r in rows if r["reference"] == ref),
            "round_holes_with_diameter": len(holes),
            "holes_true": sum(r["true_holes"] for r in rows if r["reference"] == ref),
            "holes_found": sum(r.get(f"{prefix}holes_found", 0) for r in sub),
            "false_holes": sum(r.get(f"{prefix}false_holes", 0) for r in sub),
            "false_parts": sum(r.get(f"{prefix}false_parts", 0) for r in sub),
        }
        if not prefix:  # the peers report no uncertainty
            dims = np.abs([r[k] for r in sub for k in ("width_z", "height_z")])
            hole_z = np.abs([z for r in sub for z in r.get("hole_z", [])])
            out[ref].update({
                "width_height_within_1_sigma_pct": _share_pct(dims <= 1.0),
                "width_height_within_2_sigma_pct": _share_pct(dims <= 2.0),
                "hole_diameter_within_1_sigma_pct": _share_pct(hole_z <= 1.0),
                "hole_diameter_within_2_sigma_pct": _share_pct(hole_z <= 2.0),
            })
    return out


def _share_pct(flags: np.ndarray) -> float | None:
    return float(100.0 * flags.mean()) if flags.size else None


def _accuracy(quick: bool, seed: int = SEED, renders: Path | None = None) -> list[dict[str, Any]]:
    """Every photo measured, in turn. With ``renders`` (a folder) each rendered photo is kept there as
    ``{seed}_{index}[_quick].npy`` and read back on the next run (rendering is most of a run's time; the
    renderer is deterministic, so a kept photo is the one it would draw)."""
    indices = [0, 7, 10, N_ARUCO + 2] if quick else list(range(N_ARUCO + N_CIRCLE))
    rows = []
    for i in indices:
        case = _case(i, quick=quick, seed=seed)
        kept = None if renders is None else renders / f"{seed}_{i}{'_quick' if quick else ''}.npy"
        render_s = None  # read back: not rendered in this run
        if kept is not None and kept.exists():
            image = np.load(kept)
        else:
            start = time.perf_counter()
            image = _render(case)
            render_s = time.perf_counter() - start
            if kept is not None:
                kept.parent.mkdir(parents=True, exist_ok=True)
                np.save(kept, image)
        row = _evaluate_case(case, image)
        row["render_s"] = render_s
        rows.append(row)
        print(f"  photo {i:2d} {row['kind']:8s} {row['reference']:6s} {row['size']:9s} tilt {row['tilt_deg']:5.2f} "
              f"{row['light']:6s} " + (row.get("failed") or
                                       f"w {100 * row['width_rel']:+.3f} % h {100 * row['height_rel']:+.3f} % "
                                       f"holes {row['holes_found']}/{row['true_holes']} false {row['false_holes']} "
                                       f"parts {row['objects']}"),
              flush=True)
    return rows


# --------------------------------------------------------------------------- speed (fresh process, one core)

def _vmhwm_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return float(line.split()[1]) / 1024.0
    return math.nan


def _speed_job(path: str, repeats: int) -> dict[str, Any]:
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    import cv2

    cv2.setNumThreads(1)
    from asbuilt.calibrate.mat import MatLayout
    from asbuilt.geometry.camera import CameraIntrinsics
    from asbuilt.io import read_image
    from asbuilt.pipelines.measure import (
        ReferenceSpec,
        _find_reference,
        measure_photo,
        measure_photos,
        write_measurement,
    )

    data = json.loads(Path(path).with_suffix(".json").read_text())
    spec = ReferenceSpec("aruco", layout=MatLayout.from_dict(data["layout"]), source="layout")
    intrinsics = CameraIntrinsics.from_dict(data["camera"])
    photo = Path(path)
    image = read_image(photo)
    times, peer, ref_times = [], [], []
    for _ in range(repeats):
        start = time.perf_counter()
        measure_photo(photo, spec, intrinsics=intrinsics, thickness_mm=data["thickness_mm"])
        times.append(time.perf_counter() - start)
    after_measure_mb = _vmhwm_mb()
    for _ in range(repeats):
        start = time.perf_counter()
        ref, _, _ = _find_reference(image, spec, intrinsics, data["thickness_mm"])
        ref_times.append(time.perf_counter() - start)
        start = time.perf_counter()
        opencv_peer(image, ref, data["thickness_mm"], "otsu")
        peer.append(time.perf_counter() - start)
    cam_file = photo.with_name("camera.json")
    cam_file.write_text(json.dumps({"camera": data["camera"]}))
    layout_file = photo.with_name("layout.json")
    layout_file.write_text(json.dumps(data["layout"]))
    spec_file = ReferenceSpec("aruco", layout=spec.layout, source=str(layout_file))
    model, results = measure_photos([photo], spec_file, calibration=cam_file, thickness_mm=data["thickness_mm"])
    export = []
    for k in range(repeats):
        out = photo.with_name(f"run_{k}")
        out.mkdir(exist_ok=True)
        start = time.perf_counter()
        write_measurement(out, model, results)
        export.append(time.perf_counter() - start)
    return {"seconds": statistics.median(times), "reference_seconds": statistics.median(ref_times),
            "peer_seconds": statistics.median(peer), "export_seconds": statistics.median(export),
            "export_first_seconds": export[0], "measure_peak_rss_mb": after_measure_mb, "repeats": repeats}


def _speed(repeats: int = 3) -> list[dict[str, Any]]:
    import cv2

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for width, height in SPEED_SIZES:
            case = _case(0)  # a plate with holes on the A4 mat, the same scene at every size
            case = _case_at_size(case, (width, height))
            image = _render(case)
            photo = Path(tmp) / f"speed_{width}x{height}.png"
            cv2.imwrite(str(photo), image)
            photo.with_suffix(".json").write_text(json.dumps({
                "layout": case["layout"], "camera": case["camera"].intrinsics.to_dict(),
                "thickness_mm": case["truth"]["thickness"]}))
            result = run_job("benchmarks.measure_bench", ["job", str(photo), str(repeats)])
            mp = width * height / 1e6
            rows.append({"size": f"{width}x{height}", "megapixels": round(mp, 2), "measure_s": result["seconds"],
                         "s_per_mp": result["seconds"] / mp, "reference_s": result["reference_seconds"],
                         "opencv_peer_s": result["peer_seconds"] + result["reference_seconds"],
                         "ratio_to_opencv": result["seconds"] / (result["peer_seconds"] + result["reference_seconds"]),
                         "cad_export_s": result["export_seconds"], "cad_export_first_s": result["export_first_seconds"],
                         "measure_peak_rss_mb": result["measure_peak_rss_mb"], "peak_rss_mb": result["peak_rss_mb"],
                         "repeats": repeats})
            print(f"  speed {width}x{height}: {result['seconds']:.3f} s", flush=True)
    return rows


def _case_at_size(case: dict[str, Any], size: tuple[int, int]) -> dict[str, Any]:
    """The same scene with the camera's intrinsics scaled to ``size`` (same field of view and pose)."""
    from asbuilt.synth import PinholeCamera

    intr = case["camera"].intrinsics.scaled(size[0] / case["camera"].width) if case["camera"].width != size[0] \
        else case["camera"].intrinsics
    return {**case, "camera": PinholeCamera(intr, case["camera"].cam_from_world),
            "info": {**case["info"], "size": f"{size[0]}x{size[1]}"}}


# --------------------------------------------------------------------------- real photos

def _read_yaml_camera(path: Path, size: tuple[int, int]) -> Any:
    import cv2

    from asbuilt.geometry.camera import CameraIntrinsics

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    K = fs.getNode("camera_matrix").mat()
    dist = fs.getNode("distortion_coefficients").mat()
    fs.release()
    return CameraIntrinsics(np.asarray(K, np.float64), np.asarray(dist, np.float64).ravel(), *size)


def _real() -> list[dict[str, Any]]:
    import cv2

    from asbuilt.calibrate.board import BoardSpec, detect_board
    from asbuilt.calibrate.markers import homography_mapping, marker_mapping
    from asbuilt.calibrate.mat import MatLayout

    rows: list[dict[str, Any]] = []
    folder = DATA / "calib-opencv-charuco-aruco"
    photo = folder / "choriginal.jpg"
    if photo.exists():
        image = cv2.imread(str(photo))
        h, w = image.shape[:2]
        intr = _read_yaml_camera(folder / "tutorial_camera_charuco.yml", (w, h))
        spec = BoardSpec.parse("charuco:5x7:40:20:DICT_6X6_250")
        board = spec.opencv_board()
        height = spec.height_mm
        markers = [{"id": int(i), "corners_mm": [[float(p[0]), float(height - p[1])] for p in np.asarray(c)[:, :2]]}
                   for i, c in zip(np.asarray(board.getIds()).ravel(), board.getObjPoints(), strict=True)]
        layout = MatLayout.from_dict({"dictionary": spec.dictionary, "markers": markers})
        ref, _ = marker_mapping(image, layout, intrinsics=intr)
        px, obj = detect_board(image, spec)
        rows.append({"photo": photo.name, "reference": "its 20 mm ArUco markers",
                     "markers_used": len(ref.mapping.details["markers_found"]),
                     **_square_stats(ref.mapping, px, obj, spec.square_mm)})
    folder = DATA / "calib-opencv-chessboard-stereo"
    views = sorted(folder.glob("left*.jpg"))
    if views:
        fs = cv2.FileStorage(str(folder / "left_intrinsics.yml"), cv2.FILE_STORAGE_READ)
        K, dist = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
        fs.release()
        from asbuilt.geometry.camera import CameraIntrinsics

        spec = BoardSpec.parse("checker:10x7:25")
        for view in views:
            image = cv2.imread(str(view))
            h, w = image.shape[:2]
            intr = CameraIntrinsics(np.asarray(K, np.float64), np.asarray(dist, np.float64).ravel(), w, h)
            try:
                px, obj = detect_board(image, spec)
            except Exception as exc:  # a view where the board is not found is reported, not fatal
                rows.append({"photo": view.name, "failed": str(exc)})
                continue
            col = np.rint(obj[:, 0] / spec.square_mm).astype(int)
            fit = col <= np.median(col)
            mat = np.column_stack([obj[:, 0], spec.height_mm - obj[:, 1]])
            mapping, _ = homography_mapping(px[fit], mat[fit], image_size=(w, h), intrinsics=intr, method="board",
                                            details={})
            rows.append({"photo": view.name, "reference": "corners of the board's left half",
                         **_square_stats(mapping, px, obj, spec.square_mm, only=~fit | (col == np.median(col)))})
    return rows


def _square_stats(mapping: Any, px: np.ndarray, obj: np.ndarray, square_mm: float,
                  only: np.ndarray | None = None) -> dict[str, Any]:
    """Sides between neighbouring board corners, measured through ``mapping`` (mm) against ``square_mm``."""
    mm = mapping.to_plane(px, 0.0)
    keep = np.ones(len(px), bool) if only is None else only
    key = {(round(o[0] / square_mm), round(o[1] / square_mm)): k for k, o in enumerate(obj) if keep[k]}
    sides = []
    for (i, j), k in key.items():
        for nb in ((i + 1, j), (i, j + 1)):
            if nb in key:
                sides.append(float(np.linalg.norm(mm[key[nb]] - mm[k])))
    s = np.asarray(sides)
    return {"squares_measured": len(s), "mm_per_px": float(mapping.mm_per_px),
            "median_side_mm": float(np.median(s)), "median_rel_error_pct": float(100 * np.median(s / square_mm - 1)),
            "worst_rel_error_pct": float(100 * np.max(np.abs(s / square_mm - 1))),
            "side_spread_mm": float(np.std(s))}


# --------------------------------------------------------------------------- main

def _by_light(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Median |relative error| of width and height per lighting (ours and Otsu's), to show what shadows do."""
    out = []
    for light in LIGHTS:
        entry: dict[str, Any] = {"light": light}
        for prefix, label in (("", "asbuilt"), ("otsu_", "otsu")):
            sub = [r for r in rows if r["light"] == light and f"{prefix}width_rel" in r]
            rel = [r[f"{prefix}width_rel"] for r in sub] + [r[f"{prefix}height_rel"] for r in sub]
            entry[f"{label}_photos"] = len(sub)
            entry[f"{label}_median_rel_%"] = None if not rel else 100 * _abs_median(rel)  # type: ignore[operator]
        out.append(entry)
    return out


def _times_by_size(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Seconds per photo over the whole accuracy set, by photo size: every kind of part and light, not
    only the speed scene (a plate lit beside the camera, whose walls are hidden and need no crease fit).
    Wall-clock in this process, with both cores free for OpenCV's threads."""
    out = []
    for size in sorted({r["size"] for r in rows if "seconds_2cores" in r}, key=lambda v: int(v.split("x")[0])):
        t = sorted(r["seconds_2cores"] for r in rows if r["size"] == size and "seconds_2cores" in r)
        out.append({"size": size, "photos": len(t), "median_s": statistics.median(t), "max_s": t[-1],
                    "over_1s": sum(v > 1.0 for v in t)})
    return out


def _report(rows: list[dict[str, Any]], speed: list[dict[str, Any]], real: list[dict[str, Any]], name: str) -> None:
    """Summarise, write ``benchmarks/results/NAME.json`` and print the tables."""
    summary: dict[str, Any] = {"asbuilt": _summary(rows), "opencv_otsu": _summary(rows, "otsu_"),
                               "opencv_canny": _summary(rows, "canny_"), "by_light": _by_light(rows),
                               "failures": [{"index": r["index"], "failed": r["failed"]}
                                            for r in rows if "failed" in r],
                               "seconds_by_size": _times_by_size(rows)}
    if speed:
        three = next(r for r in speed if r["size"] == "2048x1536")
        summary["speed_3mp"] = {k: three[k] for k in ("measure_s", "opencv_peer_s", "ratio_to_opencv", "cad_export_s",
                                                      "measure_peak_rss_mb", "peak_rss_mb")}
        summary["growth_s_per_mp"] = [round(r["s_per_mp"], 4) for r in speed]
    real_ok = [r for r in real if "failed" not in r]
    if real_ok:
        summary["real_boards"] = {"photos": len(real_ok),
                                  "median_rel_error_pct": float(statistics.median(r["median_rel_error_pct"]
                                                                                  for r in real_ok)),
                                  "worst_rel_error_pct": float(max(r["worst_rel_error_pct"] for r in real_ok))}
    path = write_results(name, rows, summary={**summary, "speed": speed, "real": real})
    table = []
    for label, key in (("asbuilt", "asbuilt"), ("opencv otsu", "opencv_otsu"), ("opencv canny", "opencv_canny")):
        for ref in ("aruco", "circle"):
            s = summary[key][ref]
            table.append({"method": label, "reference": ref, "photos": f"{s['measured']}/{s['photos']}",
                          "median_rel_%": s["median_rel_error_pct"], "worst_rel_%": s["worst_rel_error_pct"],
                          "hole_d_med_mm": s["hole_diameter_median_abs_error_mm"],
                          "hole_d_med_<=0.12mm/px": s["hole_diameter_median_abs_error_mm_at_le_0.12_mm_per_px"],
                          "hole_d_p90_mm": s["hole_diameter_p90_abs_error_mm"],
                          "diameters": f"{s['round_holes_with_diameter']}/{s['round_holes_true']}",
                          "holes": f"{s['holes_found']}/{s['holes_true']}", "false_holes": s["false_holes"],
                          "false_parts": s["false_parts"]})
    print_table("width/height relative error and holes (|error| medians; circle = sticker-scaled photos)", table,
                ["method", "reference", "photos", "median_rel_%", "worst_rel_%", "hole_d_med_mm",
                 "hole_d_med_<=0.12mm/px", "hole_d_p90_mm", "diameters", "holes", "false_holes", "false_parts"])
    coverage = [{"reference": ref, **{k: summary["asbuilt"][ref][k] for k in (
        "width_height_within_1_sigma_pct", "width_height_within_2_sigma_pct",
        "hole_diameter_within_1_sigma_pct", "hole_diameter_within_2_sigma_pct")}} for ref in ("aruco", "circle")]
    print_table("reported uncertainty: share of errors within 1 and 2 reported standard uncertainties (normal: 68/95)",
                coverage, ["reference", "width_height_within_1_sigma_pct", "width_height_within_2_sigma_pct",
                           "hole_diameter_within_1_sigma_pct", "hole_diameter_within_2_sigma_pct"])
    print_table("median |relative error| of width and height by lighting", summary["by_light"],
                ["light", "asbuilt_photos", "asbuilt_median_rel_%", "otsu_photos", "otsu_median_rel_%"])
    print_table("seconds per photo over the accuracy set (all parts and lights; both cores, wall-clock)",
                summary["seconds_by_size"], ["size", "photos", "median_s", "max_s", "over_1s"])
    if speed:
        print_table("speed on one core (median of repeats; fresh process per size)", speed,
                    ["size", "measure_s", "s_per_mp", "reference_s", "opencv_peer_s", "ratio_to_opencv",
                     "cad_export_s", "measure_peak_rss_mb", "peak_rss_mb"])
    if real:
        print_table("real board photos: squares measured through the mapping", real,
                    ["photo", "reference", "squares_measured", "mm_per_px", "median_side_mm", "median_rel_error_pct",
                     "worst_rel_error_pct", "failed"])
    print(f"\nwrote {path}")


def main(quick: bool = False, held_out: bool = False, renders: Path | None = None,
         seed: int = HELD_OUT_SEED) -> None:
    if held_out:  # the same kinds of photos, seeded apart from the ones the methods were developed on
        name = "measure_held_out" if seed == HELD_OUT_SEED else f"measure_held_out_{seed}"
        _report(_accuracy(False, seed, renders), [], [], name)
        return
    rows = _accuracy(quick, renders=renders)
    speed = [] if quick else _speed()
    real = _real()
    _report(rows, speed, real, "measure_quick" if quick else "measure")


def resummarize(name: str = "measure") -> None:
    """Recompute the summary and the tables of a saved run (``--summary-only``) without measuring again."""
    from benchmarks.common import RESULTS

    saved = json.loads((RESULTS / f"{name}.json").read_text())
    _report(saved["rows"], saved["summary"].get("speed", []), saved["summary"].get("real", []), name)


def _arguments(argv: list[str]) -> Any:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m benchmarks.measure_bench",
                                     description="Photo gauging against ground truth (see the module's docstring).")
    parser.add_argument("--quick", action="store_true", help="4 small photos, no speed curve (development)")
    parser.add_argument("--held-out", action="store_true", help="the 44 photos drawn with another seed, accuracy only")
    parser.add_argument("--seed", type=int, default=HELD_OUT_SEED, help="the held-out set's seed (with --held-out)")
    parser.add_argument("--renders", type=Path, help="keep the rendered photos in this folder and reuse them")
    parser.add_argument("--summary-only", action="store_true", help="the tables again from the saved results")
    return parser.parse_args(argv)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "job":  # one speed job in this process (used by the table)
        print(json.dumps(_speed_job(sys.argv[2], int(sys.argv[3]))))
    else:
        args = _arguments(sys.argv[1:])
        if args.summary_only:
            resummarize("measure_quick" if args.quick else "measure")
        else:
            main(quick=args.quick, held_out=args.held_out, renders=args.renders, seed=args.seed)
