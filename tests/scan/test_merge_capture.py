"""Several turntable scans merged into one frame; the capture loop with a fake camera that renders."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.errors import InputError
from asbuilt.frames import Rigid3
from asbuilt.pipelines.sl import reconstruct
from asbuilt.scan.structured_light import Capture, decode_capture, make_patterns, run_capture
from asbuilt.scan.structured_light.merge import merge_scans, turntable_pose
from asbuilt.synth import Material, Scene, SceneObject, SensorNoise, Table, box, prepare_capture, sphere, turntable

ANGLES = (0.0, 30.0, 60.0)


@pytest.fixture(scope="module")
def turntable_scans(rigs):  # type: ignore[no-untyped-def]
    camera, projector = rigs.rig_cameras()
    calib = rigs.truth_calibration(rigs.Rig(camera, projector, None, None))  # type: ignore[arg-type]
    poses = turntable(len(ANGLES), sweep_deg=90.0)
    seq = make_patterns("graycode+phase", 256, 160, phase_steps=4)
    grey = Material(np.array([0.7, 0.7, 0.7]))
    scans = []
    for k, pose in enumerate(poses):
        scene = Scene((SceneObject.from_part(box(40, 30, 20), pose @ Rigid3.from_rotvec([0, 0, 0.3], [-22, 0, 0]),
                                             material=grey),
                       SceneObject.from_part(sphere(30), pose @ Rigid3(np.eye(3), np.array([22.0, 8.0, 0.0])),
                                             material=grey, object_id=2)),
                      table=Table(Material(np.array([0.6, 0.6, 0.6]))))
        setup = prepare_capture(scene, camera, projector, supersample=2)
        out = setup.capture(seq.images(), grayscale=True, blur_sigma_px=0.7, noise=SensorNoise(3000.0, 2.0), rng=k)
        scans.append(reconstruct(Capture(seq, out.images), calib).cloud.points_mm)
    return camera, poses, scans


def _truth(camera, poses, k: int) -> Rigid3:  # type: ignore[no-untyped-def]
    c = camera.cam_from_world
    return c @ poses[0] @ poses[k].inverse() @ c.inverse()


def test_turntable_pose_is_exact(turntable_scans) -> None:  # type: ignore[no-untyped-def]
    camera, poses, _ = turntable_scans
    c = camera.cam_from_world
    for k, angle in enumerate(ANGLES):
        pose = turntable_pose(angle, c.apply(np.zeros((1, 3)))[0], c.rotation @ [0.0, 0.0, 1.0])
        assert (pose @ _truth(camera, poses, k).inverse()).angle_rad < 1e-12


@pytest.mark.parametrize("with_angles", [True, False])
def test_scans_merge_into_the_first_frame(turntable_scans, with_angles: bool) -> None:  # type: ignore[no-untyped-def]
    camera, poses, scans = turntable_scans
    c = camera.cam_from_world
    merged = merge_scans(scans, angles_deg=ANGLES if with_angles else None,
                         axis_point_mm=c.apply(np.zeros((1, 3)))[0], axis_direction=c.rotation @ [0.0, 0.0, 1.0])
    assert len(merged.first_from_scan) == 3 and merged.source.max() == 2
    for k in (1, 2):
        truth = _truth(camera, poses, k)
        probe = scans[k][::25]
        moved = np.abs(merged.first_from_scan[k].apply(probe) - truth.apply(probe)).max()
        # ~0.2 mm noise per point and ~2000 part points per 320x240 scan: a fraction of a degree; without the
        # angles the fit is flat within about a degree (measured on 40 seeds of the RANSAC: at most 1.13°)
        limit_deg, limit_mm = (0.5, 1.5) if with_angles else (1.5, 5.0)
        assert np.degrees((merged.first_from_scan[k] @ truth.inverse()).angle_rad) < limit_deg
        assert moved < limit_mm
    with pytest.raises(InputError, match="need the axis"):
        merge_scans(scans, angles_deg=ANGLES)


class _FakeProjector:
    """A 'display' that remembers the last pattern shown."""

    def __init__(self) -> None:
        self.shown: list[np.ndarray] = []

    def show(self, image: np.ndarray) -> None:
        self.shown.append(image)


class _FakeCamera:
    """Renders the scene under the projector's last pattern (colour frames, like a webcam)."""

    def __init__(self, setup, display: _FakeProjector) -> None:  # type: ignore[no-untyped-def]
        self.setup, self.display = setup, display
        self.rng = np.random.default_rng(3)

    def grab(self) -> np.ndarray:
        return self.setup.render(self.display.shown[-1], blur_sigma_px=0.7, noise=SensorNoise(3000.0, 2.0),
                                 rng=self.rng)


def test_capture_loop_with_a_fake_camera(rig) -> None:  # type: ignore[no-untyped-def]
    seq = make_patterns("graycode+phase", 256, 160, phase_steps=4)
    display = _FakeProjector()
    waits: list[float] = []
    progress: list[int] = []
    capture = run_capture(_FakeCamera(rig.setup, display), display, seq, settle_s=0.05, sleep=waits.append,
                          progress=lambda done, total: progress.append(done))
    assert len(display.shown) == len(seq) == len(capture.images) and waits == [0.05] * len(seq)
    assert progress[-1] == len(seq) and capture.color is not None and capture.color.shape == (240, 320, 3)
    d = decode_capture(capture)
    both = d.valid & np.isfinite(rig.setup.projector_xy[..., 0])
    assert np.median(np.abs(d.projector_x[both] - rig.setup.projector_xy[..., 0][both])) < 0.1

    class Shaky(_FakeCamera):
        def grab(self) -> np.ndarray:
            frame = super().grab()
            return frame if len(self.display.shown) < 3 else frame[:200]

    fresh = _FakeProjector()
    with pytest.raises(InputError, match="frame 2 is 320x200"):
        run_capture(Shaky(rig.setup, fresh), fresh, seq, settle_s=0.0)
