"""``asbuilt sl ...`` end to end on a rendered capture folder (sphere on a table, truth calibration).

One reconstruction (module fixture) is checked against the output contracts with ``check-outputs`` and
against the renderer's truth; bad inputs are checked for their exit codes and for leaving no output.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from asbuilt.cli.app import run
from asbuilt.errors import CalibrationError, ImageQualityError, InputError
from asbuilt.io import read_point_cloud, write_image
from asbuilt.scan.structured_light.patterns import make_patterns
from asbuilt.synth import SensorNoise

CHECK_OUTPUTS = Path(__file__).resolve().parents[3] / "shared" / "tools" / "check-outputs"


def _rigs() -> ModuleType:
    name = "asbuilt_scan_test_rigs"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, Path(__file__).resolve().parents[1] / "scan" / "_rigs.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _write_capture(folder: Path, rig, seq, **render) -> None:  # type: ignore[no-untyped-def]
    options = {"grayscale": False, "blur_sigma_px": 0.7, "noise": SensorNoise(3000.0, 2.0), "gamma": 2.2, "rng": 11}
    options.update(render)
    out = rig.setup.capture(seq.images(), **options)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "patterns.json").write_text(json.dumps(seq.to_manifest()))
    for entry, image in zip(seq.entries, out.images, strict=True):
        write_image(folder / entry.capture, image)


@pytest.fixture(scope="module")
def scanned(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    rigs = _rigs()
    rig = rigs.sphere_rig()
    root = tmp_path_factory.mktemp("sl")
    patterns = root / "patterns"
    assert run(["-q", "sl", "patterns", "--projector", "256x160", "--kind", "graycode+phase", "--steps", "6",
                "--out", str(patterns)]) == 0
    from asbuilt.scan.structured_light.capture import read_manifest

    seq = read_manifest(patterns)
    capture = root / "capture"
    _write_capture(capture, rig, seq)
    calib = rigs.truth_calibration(rig)
    calib_path = root / "calib.json"
    calib_path.write_text(json.dumps(calib.to_dict()))
    out = root / "scan"
    code = run(["-q", "sl", "reconstruct", str(capture), "--calibration", str(calib_path), "--out", str(out),
                "--watertight", "--poisson-depth", "7"])
    return rig, seq, capture, calib_path, out, code


def test_contract_files_and_accuracy(scanned) -> None:  # type: ignore[no-untyped-def]
    rig, _seq, _, _, out, code = scanned
    assert code == 0
    for name in ("cloud.ply", "mesh.ply", "mesh.stl", "watertight.ply", "depth.png", "validity.png",
                 "reconstruction.json"):
        assert (out / name).stat().st_size > 0, name
    if CHECK_OUTPUTS.exists():
        result = subprocess.run([sys.executable, str(CHECK_OUTPUTS), str(out)], capture_output=True, text=True)
        assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads((out / "reconstruction.json").read_text())
    assert report["schema"] == "asbuilt.sl.reconstruction/1" and report["frame"] == "camera"
    assert report["triangulation"]["method"] == "ray-ray"
    assert report["counts"]["points"] > 0.6 * 320 * 240 and report["mesh"]["watertight"]["faces"] > 0
    assert set(report["files"]) >= {"cloud.ply", "mesh.ply", "reconstruction.json"}
    assert report["provenance"]["inputs"]["calibration"]["sha256"]
    cloud = read_point_cloud(out / "cloud.ply")
    assert len(cloud) == report["counts"]["points"]
    px = cloud.fields["pixel_x"].astype(int)
    py = cloud.fields["pixel_y"].astype(int)
    truth_world = np.asarray(rig.setup.truth.points_world_mm)[py, px]
    truth = rig.camera.cam_from_world.apply(truth_world)
    err = np.linalg.norm(cloud.points_mm - truth, axis=1)
    # ~0.05 px decoding noise x 4.5 mm/px depth sensitivity of this small rig (see test_triangulate)
    assert np.median(err) < 0.35 and np.percentile(err, 99) < 2.0
    depth = __import__("cv2").imread(str(out / "depth.png"), -1)
    assert depth.dtype == np.uint16
    scale = report["depth_image"]["scale_mm"]
    np.testing.assert_allclose(depth[py, px] * scale, cloud.points_mm[:, 2], atol=scale)


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def test_missing_extra_and_miscounted_images(scanned, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    _, seq, capture, calib_path, _, _ = scanned
    out = tmp_path / "out"
    broken = _copy(capture, tmp_path / "missing")
    (broken / "capture_005.png").unlink()
    assert run(["-q", "sl", "reconstruct", str(broken), "--calibration", str(calib_path), "--out", str(out)]) == \
        InputError.exit_code
    assert not out.exists()
    extra = _copy(capture, tmp_path / "extra")
    shutil.copy(extra / "capture_000.png", extra / f"capture_{len(seq):03d}.png")
    from asbuilt.pipelines.sl import reconstruct_folder

    with pytest.raises(InputError, match=f"capture_{len(seq):03d}.png"):
        reconstruct_folder(extra, calib_path)
    fewer = _copy(capture, tmp_path / "fewer")  # a manifest for other patterns than were captured
    other = make_patterns("graycode+phase", 256, 160, phase_steps=4)
    (fewer / "patterns.json").write_text(json.dumps(other.to_manifest()))
    with pytest.raises(InputError, match="not in the pattern manifest"):
        reconstruct_folder(fewer, calib_path)
    with pytest.raises(InputError, match="does not exist"):
        reconstruct_folder(tmp_path / "nowhere", calib_path)


def test_calibration_mismatch_and_exposure(scanned, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    rig, seq, capture, calib_path, _, _ = scanned
    data = json.loads(calib_path.read_text())
    data["camera"]["size"] = [640, 480]
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps(data))
    out = tmp_path / "out"
    assert run(["-q", "sl", "reconstruct", str(capture), "--calibration", str(wrong), "--out", str(out)]) == \
        CalibrationError.exit_code
    assert not out.exists()
    bright = tmp_path / "bright"
    _write_capture(bright, rig, seq, exposure=30.0, noise=None)
    from asbuilt.pipelines.sl import reconstruct_folder

    with pytest.raises(ImageQualityError, match="over-exposed"):
        reconstruct_folder(bright, calib_path)
    assert run(["-q", "sl", "reconstruct", str(capture), "--calibration", str(tmp_path / "none.json"),
                "--out", str(out)]) == InputError.exit_code


def test_calibrate_command_writes_calib_json(tmp_path: Path) -> None:
    from asbuilt.errors import DetectionError

    rigs = _rigs()
    _, _, setups = rigs.board_setups(views=3)
    seq = make_patterns("graycode+phase", 256, 160, phase_steps=4)
    folders = []
    for i, setup in enumerate(setups):
        folder = tmp_path / f"pose_{i}"
        folder.mkdir()
        out = setup.capture(seq.images(), grayscale=True, blur_sigma_px=0.6, noise=SensorNoise(5000.0, 1.0), rng=i)
        (folder / "patterns.json").write_text(json.dumps(seq.to_manifest()))
        for entry, image in zip(seq.entries, out.images, strict=True):
            write_image(folder / entry.capture, image)
        folders.append(str(folder))
    calib = tmp_path / "calib.json"
    assert run(["-q", "sl", "calibrate", *folders, "--board", "checker:8x6:18", "--out", str(calib)]) == 0
    data = json.loads(calib.read_text())
    assert data["schema"] == "asbuilt.sl.calibration/1"
    assert set(data["rms_px"]) == {"camera", "projector", "stereo"} and max(data["rms_px"].values()) < 0.2
    assert np.asarray(data["projector_from_camera"]).shape == (4, 4)
    assert data["camera"]["size"] == [320, 240] and data["projector"]["size"] == [256, 160]
    assert abs(data["baseline_mm"] - 120.0) < 1.0
    assert data["info"]["provenance"]["inputs"]["patterns/0"]["sha256"]
    assert run(["-q", "sl", "calibrate", *folders[:2], "--board", "checker:10x8:18", "--out",
                str(tmp_path / "c2.json")]) == DetectionError.exit_code
    assert not (tmp_path / "c2.json").exists()


def test_static_grid_reconstruction(tmp_path: Path) -> None:
    rigs = _rigs()
    rig = rigs.block_rig()
    patterns = tmp_path / "patterns"
    assert run(["-q", "sl", "patterns", "--projector", "256x160", "--kind", "grid", "--grid", "16",
                "--out", str(patterns)]) == 0
    from asbuilt.scan.structured_light.capture import read_manifest

    seq = read_manifest(patterns)
    capture = tmp_path / "capture"
    _write_capture(capture, rig, seq, grayscale=True)
    calib = tmp_path / "calib.json"
    calib.write_text(json.dumps(rigs.truth_calibration(rig).to_dict()))
    out = tmp_path / "scan"
    assert run(["-q", "sl", "reconstruct", str(capture), "--calibration", str(calib), "--out", str(out)]) == 0
    report = json.loads((out / "reconstruction.json").read_text())
    assert report["decode"]["method"]["decoding"] == "static grid"
    assert report["counts"]["points"] > 80 and report["mesh"]["faces"] > 100
    if CHECK_OUTPUTS.exists():
        result = subprocess.run([sys.executable, str(CHECK_OUTPUTS), str(out)], capture_output=True, text=True)
        assert result.returncode == 0, result.stdout + result.stderr


def test_merge_command_recovers_a_turntable_turn(scanned, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """The reconstructed sphere scene, and the same cloud turned by 40 deg about an axis: merged back."""
    from asbuilt import PointCloud
    from asbuilt.io import write_point_cloud
    from asbuilt.scan.structured_light.merge import turntable_pose

    _, _, _, _, out, _ = scanned
    cloud = read_point_cloud(out / "cloud.ply")
    axis_point, axis_dir = np.array([0.0, 30.0, 400.0]), np.array([0.0, -0.6, -0.8])
    turned = turntable_pose(-40.0, axis_point, axis_dir).apply(cloud.points_mm)  # the part turned by +40 deg
    write_point_cloud(tmp_path / "b.ply", PointCloud(turned))
    merged = tmp_path / "merged"
    assert run(["-q", "sl", "merge", str(out), str(tmp_path / "b.ply"), "--angles", "0,40",
                "--axis-point", "0,30,400", "--axis-dir", "0,-0.6,-0.8", "--poisson-depth", "6",
                "--out", str(merged)]) == 0
    report = json.loads((merged / "merge.json").read_text())
    pose = np.asarray(report["first_from_scan"][1])
    back = turned @ pose[:3, :3].T + pose[:3, 3]
    # the copies are voxel-sampled differently, and ICP against samples settles within ~voxel / 10
    # (voxel = 1/100 of the part: 0.6 mm here)
    assert np.abs(back - cloud.points_mm).max() < 0.1 and report["fitness"][1] > 0.9
    assert run(["-q", "sl", "merge", str(out), "--angles", "0,1,2", "--out", str(merged)]) == InputError.exit_code


def test_capture_command_reports_a_missing_camera(tmp_path: Path) -> None:
    patterns = tmp_path / "patterns"
    assert run(["-q", "sl", "patterns", "--projector", "64x32", "--kind", "graycode", "--out", str(patterns)]) == 0
    out = tmp_path / "capture"
    code = run(["-q", "sl", "capture", "--camera", "/nonexistent/stream.mp4", "--patterns", str(patterns),
                "--out", str(out)])
    assert code == InputError.exit_code and not out.exists()
