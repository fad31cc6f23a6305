"""Small rendered structured-light rigs (camera 320x240, projector 256x160) shared by the scan tests."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from asbuilt.frames import Rigid3
from asbuilt.geometry import CameraIntrinsics
from asbuilt.synth import Material, PinholeCamera, Scene, SceneObject, Table, prepare_capture, sphere
from asbuilt.synth.projector import ProjectorSetup

CAMERA_SIZE = (320, 240)
PROJECTOR_SIZE = (256, 160)
TARGET_MM = np.array([0.0, 0.0, 20.0])


@dataclass(frozen=True)
class Rig:
    camera: PinholeCamera
    projector: PinholeCamera
    setup: ProjectorSetup
    scene: Scene

    @property
    def projector_from_camera(self) -> Rigid3:
        return self.projector.cam_from_world @ self.camera.cam_from_world.inverse()


def rig_cameras(*, distortion: bool = False) -> tuple[PinholeCamera, PinholeCamera]:
    """Camera left, projector right (baseline ~120 mm) at ~400 mm from a target above the table."""
    dist = (-0.08, 0.03, 0.0005, -0.0003, 0.0) if distortion else ()
    cam_k = CameraIntrinsics.from_fov(*CAMERA_SIZE, hfov_deg=40.0, dist=dist)
    prj_k = CameraIntrinsics.from_fov(*PROJECTOR_SIZE, hfov_deg=45.0, dist=(0.02, 0.0, 0.0, 0.0) if distortion else ())
    camera = PinholeCamera.look_at(cam_k, [-40.0, -150.0, 380.0], TARGET_MM, up=[0.0, 1.0, 0.0])
    projector = PinholeCamera.look_at(prj_k, [80.0, -150.0, 380.0], TARGET_MM, up=[0.0, 1.0, 0.0])
    return camera, projector


@cache
def sphere_rig(distortion: bool = False, diameter_mm: float = 60.0) -> Rig:
    """A matte sphere on a grey table."""
    camera, projector = rig_cameras(distortion=distortion)
    scene = Scene((SceneObject.from_part(sphere(diameter_mm), Rigid3(np.eye(3), np.zeros(3)),
                                         material=Material(np.array([0.7, 0.7, 0.7]))),),
                  table=Table(Material(np.array([0.6, 0.6, 0.6]))))
    return Rig(camera, projector, prepare_capture(scene, camera, projector, supersample=3), scene)




def truth_calibration(rig: Rig):  # type: ignore[no-untyped-def]
    """The rig's exact calibration."""
    from asbuilt.scan.structured_light.triangulate import ProCamCalibration

    return ProCamCalibration(rig.camera.intrinsics, rig.projector.intrinsics, rig.projector_from_camera,
                             {"camera": 0.0, "projector": 0.0, "stereo": 0.0})


BOARD_POSES_RAD = ((0.35, 0.0, 0.1), (-0.3, 0.25, -0.1), (0.1, -0.4, 0.3), (-0.2, -0.2, -0.35), (0.3, 0.35, 0.0))


def board_setups(distortion: bool = False, views: int = 4, supersample: int = 3):  # type: ignore[no-untyped-def]
    """Ray-cast rigs of a 8x6-square (7x5 inner corners) 18 mm checkerboard on a plate, tilted per view."""
    from asbuilt.synth import Checkerboard, box

    camera, projector = rig_cameras(distortion=distortion)
    plate = box(200.0, 160.0, 3.0)
    board = Checkerboard((8, 6), 18.0, Rigid3(np.eye(3), np.array([0.0, 0.0, 3.0])), parent_id=1)
    out = []
    for rv in BOARD_POSES_RAD[:views]:
        pose = Rigid3.from_rotvec(rv, TARGET_MM - np.array([0.0, 0.0, 10.0]))
        scene = Scene((SceneObject.from_part(plate, pose, material=Material(np.array([0.5, 0.5, 0.5]))),),
                      table=None, markers=(board,))
        out.append(prepare_capture(scene, camera, projector, supersample=supersample))
    return camera, projector, out


@cache
def block_rig() -> Rig:
    """A 80 x 60 x 12 mm block in the middle of a grey table (for the static grid: its anchor lands on the block)."""
    from asbuilt.synth import box

    camera, projector = rig_cameras()
    scene = Scene((SceneObject.from_part(box(80.0, 60.0, 12.0), Rigid3.from_rotvec([0.0, 0.0, 0.2], [5.0, 0.0, 0.0]),
                                         material=Material(np.array([0.7, 0.7, 0.7]))),),
                  table=Table(Material(np.array([0.6, 0.6, 0.6]))))
    return Rig(camera, projector, prepare_capture(scene, camera, projector, supersample=3), scene)
