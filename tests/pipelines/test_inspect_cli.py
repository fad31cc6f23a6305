"""``asbuilt inspect`` end to end on a synthetic scan of a STEP part with a known bump.

One full run (module fixture) is checked against the output contracts with ``check-outputs``;
bad inputs are checked for their documented exit codes and for leaving no output folder.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from asbuilt import PointCloud, Rigid3
from asbuilt.cli.app import run
from asbuilt.errors import EXIT_VERDICT_FAIL, InputError, RegistrationError
from asbuilt.io import read_point_cloud, write_point_cloud

BUMP_MM = 0.3
NOISE_MM = 0.005
CHECK_OUTPUTS = Path(__file__).resolve().parents[3] / "shared" / "tools" / "check-outputs"


def _make_inputs(folder: Path) -> tuple[Path, Path, Rigid3]:
    """A 60x40x15 block with a through hole (STEP), scanned from above with a Gaussian bump on the top.

    The hole is off both of the block's mid-planes: with the hole on one of them, the block turned over
    about the other axis fits the scan (top and sides, no bottom) as well as the true pose does, and the
    pose is then ambiguous, not wrong.
    """
    import trimesh
    from build123d import Box, Cylinder, Pos

    from asbuilt.io import read_cad, write_step

    part = Pos(0, 0, 7.5) * (Box(60, 40, 15) - Pos(12, 6, 0) * Cylinder(6, 15))
    step = folder / "part.step"
    write_step(step, part)
    cad = read_cad(step, chordal_tolerance_mm=0.005)
    mesh = cad.mesh.to_trimesh()
    rng = np.random.default_rng(7)
    points, face = trimesh.sample.sample_surface_even(mesh, 30000, seed=7)
    points = points[mesh.face_normals[face][:, 2] > -0.5]  # the bottom rests on the table
    radius = np.linalg.norm(points[:, :2] - [-15.0, -8.0], axis=1)
    top = points[:, 2] > 15.0 - 1e-6
    points[top, 2] += BUMP_MM * np.exp(-((radius[top] / 4.0) ** 2))
    points += rng.normal(0.0, NOISE_MM, points.shape)
    table = np.column_stack([rng.uniform(-90, 90, (12000, 2)), rng.normal(0.0, NOISE_MM, 12000)])
    table = table[~((np.abs(table[:, 0]) < 31) & (np.abs(table[:, 1]) < 21))]
    cad_from_scan = Rigid3.from_rotvec([0.05, -0.1, 0.8], [10.0, -5.0, 3.0]).inverse()
    scan = folder / "scan.ply"
    write_point_cloud(scan, PointCloud(cad_from_scan.inverse().apply(np.vstack([points, table]))))
    return scan, step, cad_from_scan


@pytest.fixture(scope="module")
def inspected(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path, Rigid3, int]:
    folder = tmp_path_factory.mktemp("inspect")
    scan, step, truth = _make_inputs(folder)
    out = folder / "run"
    code = run(["-q", "inspect", str(scan), "--cad", str(step), "--tolerance", "0.1", "--out", str(out)])
    return scan, step, out, truth, code


def test_contract_and_files(inspected: tuple[Path, Path, Path, Rigid3, int]) -> None:
    scan, _, out, _, code = inspected
    assert code == EXIT_VERDICT_FAIL  # the 0.3 mm bump exceeds the 0.1 mm tolerance
    for name in ("inspection.json", "deviations.ply", "colormap.glb", "histogram.png", "snapshots.png",
                 "faces.csv", "report.html"):
        assert (out / name).stat().st_size > 0, name
    if CHECK_OUTPUTS.exists():
        result = subprocess.run([sys.executable, str(CHECK_OUTPUTS), str(out), "--input", str(scan)],
                                capture_output=True, text=True)
        assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads((out / "inspection.json").read_text())
    assert report["schema"] == "asbuilt.inspection/1" and report["verdict"] == "fail"
    html = (out / "report.html").read_text()
    assert "FAIL" in html and "https://" not in html.split("<script>")[0]  # nothing fetched from a CDN


def test_alignment_and_deviations(inspected: tuple[Path, Path, Path, Rigid3, int]) -> None:
    scan, _, out, truth, _ = inspected
    report = json.loads((out / "inspection.json").read_text())
    found = Rigid3.from_matrix(report["alignment"]["scan_to_cad"])
    original = read_point_cloud(scan).points_mm
    # pose: the scan's points land where the true pose puts them (noise 5 µm, ~20k points)
    moved = np.linalg.norm(found.apply(original) - truth.apply(original), axis=1)
    assert moved.max() < 0.01
    dev = read_point_cloud(out / "deviations.ply")
    assert len(dev) == len(original)
    d = dev.fields["deviation"]
    kept = np.isfinite(d)
    # the table is excluded, the part kept; the bump reads positive (excess material) at its height
    assert (~kept).sum() >= 0.95 * 12000 * (1 - (62 * 42) / (180 * 180))
    assert 0.27 < np.nanmax(d) < 0.33
    flat = kept & (np.abs(d) < 0.05)
    assert abs(np.median(d[flat])) < 3 * NOISE_MM / np.sqrt(flat.sum()) + 1e-3


def test_pass_with_wide_tolerance(inspected: tuple[Path, Path, Path, Rigid3, int], tmp_path: Path) -> None:
    scan, step, _, truth, _ = inspected
    initial = tmp_path / "initial.json"
    initial.write_text(json.dumps({"cad_from_scan": truth.to_list()}))
    code = run(["-q", "inspect", str(scan), "--cad", str(step), "--upper", "0.5", "--lower", "-0.5",
                "--initial", str(initial), "--out", str(tmp_path / "run")])
    assert code == 0
    assert json.loads((tmp_path / "run" / "inspection.json").read_text())["verdict"] == "pass"


@pytest.mark.parametrize(
    ("make", "code", "message"),
    [
        ("empty", InputError.exit_code, "scan.ply"),
        ("all_nan", InputError.exit_code, "no valid"),
        ("metres", InputError.exit_code, "--units"),
        ("corrupt", InputError.exit_code, "scan.ply"),
        ("far_away", RegistrationError.exit_code, "overlap"),
        ("one_place", InputError.exit_code, "one place"),
    ],
)
def test_bad_inputs(inspected: tuple[Path, Path, Path, Rigid3, int], tmp_path: Path, make: str, code: int,
                    message: str, capsys: pytest.CaptureFixture[str]) -> None:
    scan, step, _, _, _ = inspected
    bad = tmp_path / "scan.ply"
    points = read_point_cloud(scan).points_mm
    if make == "empty":
        bad.write_bytes(b"")
    elif make == "all_nan":
        bad.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                       "property float z\nend_header\nnan nan nan\nnan nan nan\nnan nan nan\n")
    elif make == "metres":
        write_point_cloud(bad, PointCloud(points / 1000.0))
    elif make == "corrupt":
        shutil.copy(scan, bad)
        with open(bad, "r+b") as handle:
            handle.truncate(os.path.getsize(bad) // 2)
    elif make == "one_place":  # 500 copies of one point: no size to compare with the CAD's
        write_point_cloud(bad, PointCloud(np.repeat(points[:1], 500, axis=0)))
    else:
        cube = np.random.default_rng(1).uniform(0, 20, (5000, 3))
        write_point_cloud(bad, PointCloud(np.vstack([cube + [500, 0, 0], cube * [5, 0.01, 5] + [0, 300, 0]])))
    out = tmp_path / "run"
    assert run(["-q", "inspect", str(bad), "--cad", str(step), "--out", str(out)]) == code
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists()


def test_an_out_folder_holding_other_files_is_refused_and_kept(inspected: tuple[Path, Path, Path, Rigid3, int],
                                                               tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    scan, step, _, _, _ = inspected
    folder = tmp_path / "work"
    folder.mkdir()
    shutil.copy(scan, folder / "scan.ply")
    (folder / "notes.txt").write_text("the user's")
    assert run(["-q", "inspect", str(folder / "scan.ply"), "--cad", str(step), "--out", str(folder)]) \
        == InputError.exit_code
    assert "no asbuilt run wrote" in capsys.readouterr().err
    assert sorted(p.name for p in folder.iterdir()) == ["notes.txt", "scan.ply"]
    assert run(["-q", "inspect", str(scan), "--cad", str(step), "--seed", "-1", "--out", str(tmp_path / "r")]) == 2


def test_inspect_runs_blas_on_one_thread(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from threadpoolctl import threadpool_info

    import asbuilt.pipelines.inspect as pipeline

    seen: list[int] = []

    def record(*args: object, **kwargs: object) -> None:
        seen.extend(lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas")
        raise InputError("stop here")

    monkeypatch.setattr(pipeline, "inspect_scan", record)
    assert run(["-q", "inspect", str(tmp_path / "scan.ply"), "--cad", str(tmp_path / "cad.stl"),
                "--out", str(tmp_path / "out")]) != 0
    assert seen and set(seen) == {1}


def _displacement_mm(a: Rigid3, b: Rigid3, points: np.ndarray) -> float:
    return float(np.linalg.norm(a.apply(points) - b.apply(points), axis=1).max())


def test_a_large_scans_result_does_not_depend_on_where_its_full_cleanup_runs(
        inspected: tuple[Path, Path, Path, Rigid3, int], monkeypatch: pytest.MonkeyPatch) -> None:
    """Aligned on the clean-up of a subset, with the full clean-up in a second process or here."""
    import asbuilt.pipelines.inspect as pipeline

    scan, step, _, truth, _ = inspected
    monkeypatch.setattr(pipeline, "ALIGNMENT_SUBSET_POINTS", 10_000)  # the 32k-point scan counts as large
    monkeypatch.setattr(pipeline, "BACKGROUND_CLEANUP_BYTES", 0)
    results = []
    for free in (False, True):
        monkeypatch.setattr(pipeline, "_core_free", lambda free=free: free)
        results.append(pipeline.inspect_scan(scan, step, rng=3))
    here, there = results
    points = read_point_cloud(scan).points_mm
    poses = [Rigid3.from_matrix(r.report.alignment.scan_to_cad) for r in results]
    assert _displacement_mm(poses[0], poses[1], points) < 1e-6
    assert _displacement_mm(poses[0], truth, points) < 0.01
    np.testing.assert_array_equal(np.isnan(here.deviation_mm), np.isnan(there.deviation_mm))
    np.testing.assert_allclose(here.deviation_mm, there.deviation_mm, atol=1e-6)
    assert here.report.cleanup == there.report.cleanup


def test_a_large_scan_is_aligned_again_when_its_subsets_cleanup_kept_excluded_points(
        inspected: tuple[Path, Path, Path, Rigid3, int], monkeypatch: pytest.MonkeyPatch,
        caplog: pytest.LogCaptureFixture) -> None:
    import logging

    import asbuilt.pipelines.inspect as pipeline

    scan, step, _, truth, _ = inspected
    monkeypatch.setattr(pipeline, "ALIGNMENT_SUBSET_POINTS", 10_000)
    monkeypatch.setattr(pipeline, "SUBSET_EXCLUDED_MAX", -1.0)  # any share is too large
    with caplog.at_level(logging.INFO, logger="asbuilt.pipelines.inspect"):
        result = pipeline.inspect_scan(scan, step, rng=3)
    assert "aligning on the full clean-up's points" in caplog.text
    pose = Rigid3.from_matrix(result.report.alignment.scan_to_cad)
    assert _displacement_mm(pose, truth, read_point_cloud(scan).points_mm) < 0.01


@pytest.mark.parametrize("matrix", [np.eye(3).tolist(), (2.0 * np.eye(4)).tolist(), {"x": 1}])
def test_a_bad_initial_pose_names_the_option(tmp_path: Path, matrix: object) -> None:
    from asbuilt.cli.inspect import _read_initial

    path = tmp_path / "pose.json"
    path.write_text(json.dumps(matrix))
    with pytest.raises(InputError, match="--initial") as info:
        _read_initial(path)
    assert info.value.hint is not None and "scan_to_cad" in info.value.hint
