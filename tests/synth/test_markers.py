"""Markers: detected by OpenCV where the truth says, bitmaps as OpenCV prints them, mat layouts."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from asbuilt.errors import InvalidValueError
from asbuilt.frames import Rigid3
from asbuilt.geometry import CameraIntrinsics
from asbuilt.synth import (
    ArucoMarker,
    CharucoBoard,
    Checkerboard,
    CircleSticker,
    DirectionalLight,
    Material,
    PaperSheet,
    PinholeCamera,
    Scene,
    Table,
    aruco_mat_layout,
    markers_from_layout,
    render_photo,
    table_pose,
    world_from_mat_centered,
)

LIGHT = (DirectionalLight(np.array([0.1, -0.2, 1.0]), 0.6),)


def _detector() -> cv2.aruco.ArucoDetector:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 4
    params.cornerRefinementMinAccuracy = 0.001
    params.cornerRefinementMaxIterations = 100
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), params)


def _bilinear(image: np.ndarray, points: np.ndarray) -> np.ndarray:
    x, y = points[:, 0], points[:, 1]
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    return (image[y0, x0] * (1 - fx) * (1 - fy) + image[y0, x0 + 1] * fx * (1 - fy)
            + image[y0 + 1, x0] * (1 - fx) * fy + image[y0 + 1, x0 + 1] * fx * fy)


def _line_fit_corners(image: np.ndarray, approx: np.ndarray) -> np.ndarray:
    """Corners (4, 2) of a dark quadrilateral: 50 % crossings across each side, a line per side, intersections."""
    lines = []
    for k in range(4):
        a, b = approx[k], approx[(k + 1) % 4]
        t = (b - a) / np.linalg.norm(b - a)
        normal = np.array([-t[1], t[0]])
        offsets = np.linspace(-3.0, 3.0, 61)
        points = []
        for s in np.linspace(0.2, 0.8, 25):
            base = a + s * (b - a)
            profile = _bilinear(image, base + offsets[:, None] * normal)
            v = profile - 0.5 * (profile[0] + profile[-1])
            j = np.flatnonzero(np.sign(v[:-1]) != np.sign(v[1:]))[0]
            points.append(base + (offsets[j] + (offsets[1] - offsets[0]) * v[j] / (v[j] - v[j + 1])) * normal)
        pts = np.asarray(points)
        centre = pts.mean(axis=0)
        lines.append((centre, np.linalg.svd(pts - centre)[2][0]))
    corners = []
    for k in range(4):
        (p1, d1), (p2, d2) = lines[k - 1], lines[k]
        s = np.linalg.solve(np.column_stack([d1, -d2]), p2 - p1)
        corners.append(p1 + s[0] * d1)
    return np.asarray(corners)


def test_mat_markers_are_detected_at_their_true_corners() -> None:
    """OpenCV finds every marker with the right id and corner order; the printed squares sit where the truth says.

    OpenCV's sub-pixel corner refinement is itself biased on an ideal outer (L-shaped) corner — it
    pulls the corner ~0.2–0.3 px inwards under a little blur — so its corners are checked to 0.5 px;
    corners measured without that bias (lines fitted to the marker's sides) must agree to 0.05 px.
    """
    layout = aruco_mat_layout("A4", marker_mm=30.0)
    world_from_mat = world_from_mat_centered(layout, 5.0, -3.0, 0.08)
    scene = Scene(table=Table(Material(np.array([0.35, 0.3, 0.25]))),
                  markers=markers_from_layout(layout, world_from_mat), lights=LIGHT, ambient=0.4)
    intr = CameraIntrinsics.from_fov(640, 480, hfov_deg=55)
    camera = PinholeCamera.look_at(intr, [15.0, -25.0, 380.0], [0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0])
    render = render_photo(scene, camera, supersample=8, blur_sigma_px=0.6)
    corners, ids, _ = _detector().detectMarkers(cv2.cvtColor(render.image, cv2.COLOR_BGR2GRAY))
    assert ids is not None
    truth = {m["id"]: np.asarray(m["corners_world_mm"]) for m in scene.markers_truth() if m["kind"] == "aruco"}
    assert sorted(ids.ravel().tolist()) == sorted(truth) == list(range(8))
    linear = render.linear[..., 1].astype(np.float64)
    for c, marker_id in zip(corners, ids.ravel(), strict=True):
        expected = camera.project(truth[int(marker_id)])
        assert np.linalg.norm(c.reshape(4, 2) - expected, axis=1).max() < 0.5
        fitted = _line_fit_corners(linear, c.reshape(4, 2).astype(np.float64))
        assert np.linalg.norm(fitted - expected, axis=1).max() < 0.05


def test_layout_format_and_markers_from_layout() -> None:
    layout = aruco_mat_layout("A4", landscape=True, marker_mm=25.0, margin_mm=8.0, per_side=3)
    json.dumps(layout)
    assert layout["dictionary"] == "DICT_4X4_50" and layout["size_mm"] == [297.0, 210.0]
    assert [m["id"] for m in layout["markers"]] == list(range(8))
    for m in layout["markers"]:
        c = np.asarray(m["corners_mm"])
        # top-left, top-right, bottom-right, bottom-left with y up the sheet
        np.testing.assert_allclose(c[1] - c[0], [25.0, 0.0])
        np.testing.assert_allclose(c[0] - c[3], [0.0, 25.0])
        assert c.min() >= 8.0 - 1e-12 and c[:, 0].max() <= 297.0 - 8.0 + 1e-12 and c[:, 1].max() <= 210 - 8 + 1e-12
    pose = world_from_mat_centered(layout, 10.0, 20.0, 0.3)
    built = markers_from_layout(layout, pose)
    assert isinstance(built[0], PaperSheet) and len(built) == 9
    scene = Scene(markers=built)
    truth = [m for m in scene.markers_truth() if m["kind"] == "aruco"]
    for m, t in zip(layout["markers"], truth, strict=True):
        c = np.column_stack([np.asarray(m["corners_mm"]), np.zeros(4)])
        np.testing.assert_allclose(t["corners_world_mm"], pose.apply(c), atol=1e-12)
    sheet = np.asarray(scene.markers_truth()[0]["corners_world_mm"])
    np.testing.assert_allclose(sheet.mean(axis=0), [10.0, 20.0, 0.0], atol=1e-12)
    with pytest.raises(InvalidValueError):
        markers_from_layout(layout, Rigid3.from_rotvec([0.2, 0.0, 0.0]))  # not lying on the table
    with pytest.raises(InvalidValueError):
        aruco_mat_layout("A6")
    with pytest.raises(InvalidValueError):
        aruco_mat_layout("A5", marker_mm=60.0, per_side=4)


def test_aruco_bits_match_opencv_bitmap(rng: np.random.Generator) -> None:
    marker = ArucoMarker(11, 36.0, quiet_zone_bits=1)
    bitmap = cv2.aruco.generateImageMarker(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), 11, 6)
    bit = 6.0
    rows, cols = np.mgrid[0:6, 0:6]
    centres = np.column_stack([(cols.ravel() + 0.5) * bit - 18.0, 18.0 - (rows.ravel() + 0.5) * bit])
    inside, rgb = marker.sample(centres)
    assert inside.all()
    np.testing.assert_array_equal(rgb[:, 0] > 0.5, bitmap.ravel() > 127)
    # the quiet zone is white paper, and the marker ends one bit beyond it
    inside, rgb = marker.sample(np.array([[-20.0, 0.0], [0.0, 23.9], [0.0, 24.1]]))
    np.testing.assert_array_equal(inside, [True, True, False])
    assert rgb[0, 0] > 0.5


def test_charuco_matches_opencv_image() -> None:
    board = CharucoBoard((5, 4), 24.0, 18.0)  # 48 px per square: markers fall on whole pixels
    image = board.opencv_board().generateImage((5 * 48, 4 * 48), marginSize=0, borderBits=1)
    rows, cols = np.mgrid[0:4 * 48, 0:5 * 48]
    mm_per_px = 24.0 / 48.0
    local = np.column_stack([(cols.ravel() + 0.5) * mm_per_px - 60.0, 48.0 - (rows.ravel() + 0.5) * mm_per_px])
    inside, rgb = board.sample(local)
    assert inside.all()
    np.testing.assert_array_equal((rgb[:, 0] > 0.5).reshape(image.shape), image > 127)
    truth = board.truth(Rigid3.identity())
    assert len(truth["chessboard_corners_world_mm"]) == 12 and len(truth["markers"]) == 10


def test_charuco_and_checkerboard_are_detected_at_their_truth() -> None:
    charuco = CharucoBoard((6, 5), 20.0, 15.0, table_pose(-70.0, 0.0, 0.1))
    checker = Checkerboard((7, 6), 12.0, table_pose(75.0, 0.0, -0.15))
    scene = Scene(table=Table(Material(np.array([0.3, 0.3, 0.3]))), markers=(charuco, checker), lights=LIGHT,
                  ambient=0.4)
    intr = CameraIntrinsics.from_fov(640, 480, hfov_deg=50)
    camera = PinholeCamera.look_at(intr, [0.0, -60.0, 330.0], [0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0])
    gray = cv2.cvtColor(render_photo(scene, camera, supersample=4, blur_sigma_px=0.6).image, cv2.COLOR_BGR2GRAY)
    truth = scene.markers_truth()
    # ChArUco corners, by id
    detector = cv2.aruco.CharucoDetector(charuco.opencv_board())
    corners, ids, _, _ = detector.detectBoard(gray)
    assert ids is not None and len(ids) >= 15
    expected = camera.project(np.asarray(truth[0]["chessboard_corners_world_mm"]))[ids.ravel()]
    error = np.linalg.norm(corners.reshape(-1, 2) - expected, axis=1)
    assert np.median(error) < 0.06 and error.max() < 0.15
    # checkerboard inner corners (OpenCV may list them in either direction)
    found, cb = cv2.findChessboardCorners(gray, (6, 5))
    assert found
    cb = cv2.cornerSubPix(gray, cb, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4))
    expected = camera.project(np.asarray(truth[1]["inner_corners_world_mm"]))
    cb = cb.reshape(-1, 2)
    error = min(np.linalg.norm(cb - expected, axis=1).max(), np.linalg.norm(cb[::-1] - expected, axis=1).max())
    assert error < 0.1
    np.testing.assert_allclose(np.asarray(truth[1]["world_from_board"])[:3, 3],
                               table_pose(75.0, 0.0, -0.15).apply([-42.0, 36.0, 0.0]), atol=1e-12)


def test_sticker_on_an_object_face() -> None:
    from asbuilt.synth import SceneObject, box

    face = Rigid3(np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]), np.array([0.0, -15.0, 10.0]))
    sticker = CircleSticker(8.0, face, parent_id=1)
    obj = SceneObject.from_part(box(40.0, 30.0, 20.0), Rigid3.from_rotvec([0, 0, 0.5], [10.0, 0.0, 0.0]))
    scene = Scene((obj,), markers=(sticker,), lights=LIGHT)
    truth = scene.markers_truth()[0]
    np.testing.assert_allclose(truth["center_world_mm"], obj.world_from_object.apply([0.0, -15.0, 10.0]))
    intr = CameraIntrinsics.from_fov(200, 150, hfov_deg=40)
    camera = PinholeCamera.look_at(intr, obj.world_from_object.apply([0.0, -200.0, 10.0]),
                                   obj.world_from_object.apply([0.0, 0.0, 10.0]))
    render = render_photo(scene, camera, supersample=4)
    seen = render.truth.marker_index == 0
    # the sticker's area in the image matches the projected disc (8 mm at 185 mm)
    f = intr.K[0, 0]
    expected_px = math.pi * (4.0 * f / 185.0) ** 2
    assert abs(seen.sum() / expected_px - 1.0) < 0.05
    with pytest.raises(InvalidValueError):
        Scene(markers=(CircleSticker(5.0, parent_id=3),))
