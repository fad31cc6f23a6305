"""Camera paths and object motions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asbuilt.errors import InvalidValueError
from asbuilt.frames import Rigid3
from asbuilt.geometry import CameraIntrinsics
from asbuilt.synth import PinholeCamera, conveyor, fixed_views, orbit, turntable

INTR = CameraIntrinsics.from_fov(320, 240, hfov_deg=40)


def test_fixed_views_look_along_the_axes() -> None:
    target = np.array([5.0, -2.0, 20.0])
    views = fixed_views(target, 500.0, ("front", "top", "side", "back", "left"))
    expected_eye = {"front": (0, -500, 0), "top": (0, 0, 500), "side": (500, 0, 0), "back": (0, 500, 0),
                    "left": (-500, 0, 0)}
    for name, pose in views.items():
        cam = PinholeCamera(INTR, pose)
        np.testing.assert_allclose(cam.center_world_mm, target + expected_eye[name], atol=1e-9)
        np.testing.assert_allclose(cam.project([target])[0], INTR.K[:2, 2], atol=1e-9)
    # world up appears up (smaller row) in front/side, +y appears up in the top view
    front = PinholeCamera(INTR, views["front"])
    assert front.project([target + (0, 0, 10)])[0, 1] < INTR.K[1, 2]
    assert front.project([target + (10, 0, 0)])[0, 0] > INTR.K[0, 2]  # +x to the right seen from the front
    top = PinholeCamera(INTR, views["top"])
    assert top.project([target + (0, 10, 0)])[0, 1] < INTR.K[1, 2]
    assert top.project([target + (10, 0, 0)])[0, 0] > INTR.K[0, 2]
    with pytest.raises(InvalidValueError):
        fixed_views(target, 100.0, ("diagonal",))


def test_orbit_keeps_radius_and_elevation() -> None:
    target = np.array([0.0, 10.0, 30.0])
    poses = orbit(target, 600.0, 35.0, 12)
    assert len(poses) == 12
    azimuths = []
    for pose in poses:
        cam = PinholeCamera(INTR, pose)
        offset = cam.center_world_mm - target
        assert np.linalg.norm(offset) == pytest.approx(600.0, rel=1e-12)
        assert math.degrees(math.asin(offset[2] / 600.0)) == pytest.approx(35.0, abs=1e-9)
        np.testing.assert_allclose(cam.project([target])[0], INTR.K[:2, 2], atol=1e-9)
        azimuths.append(math.atan2(offset[1], offset[0]))
    steps = np.diff(np.unwrap(azimuths))
    np.testing.assert_allclose(steps, 2 * math.pi / 12, atol=1e-12)
    assert math.degrees(azimuths[0]) == pytest.approx(-90.0)
    top = orbit(target, 100.0, 90.0, 2)  # straight above: still a valid look-at
    np.testing.assert_allclose(PinholeCamera(INTR, top[0]).center_world_mm, target + (0, 0, 100), atol=1e-9)


def test_turntable_and_conveyor() -> None:
    base = Rigid3.from_rotvec([0.0, 0.0, 0.2], [30.0, 0.0, 0.0])
    poses = turntable(4, base_pose=base, axis_point_mm=(10.0, 0.0, 0.0))
    point = np.array([5.0, 5.0, 7.0])
    world = np.array([p.apply(point) for p in poses])
    np.testing.assert_allclose(world[:, 2], 7.0)  # turns about a vertical axis
    radius = np.linalg.norm(world[:, :2] - (10.0, 0.0), axis=1)
    np.testing.assert_allclose(radius, radius[0], rtol=1e-12)
    np.testing.assert_allclose(world[2, :2] - (10.0, 0.0), -(world[0, :2] - (10.0, 0.0)), atol=1e-12)
    np.testing.assert_allclose(poses[0].as_matrix(), base.as_matrix(), atol=1e-15)
    belt = conveyor(3, base_pose=base, start_mm=-50.0, step_mm=25.0, direction=(2.0, 0.0, 0.0))
    np.testing.assert_allclose([p.translation_mm[0] for p in belt], [-20.0, 5.0, 30.0])
    with pytest.raises(InvalidValueError):
        conveyor(2, direction=(0.0, 0.0, 0.0))
