"""``asbuilt demo`` end to end: the README's first command writes a run folder that passes the contracts
and finds the known defects it put in."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from asbuilt.cli.app import run
from asbuilt.pipelines.demo import DEMO_NOISE_MM

CHECK_OUTPUTS = Path(__file__).resolve().parents[3] / "shared" / "tools" / "check-outputs"


@pytest.mark.slow
def test_demo_finds_its_known_defects(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "demo"
    assert run(["demo", "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["verdict"] == "fail"  # the defects exceed the demo's tolerance
    for defect in result["defects"]:
        # the peak reads the defect plus the noise at its top: within 4 noise sigmas
        assert abs(defect["measured_mm"] - defect["true_mm"]) < 4 * DEMO_NOISE_MM, defect
    assert result["pose_error_mm"] < 0.01
    assert result["deviation_error_p99_mm"] < 3 * DEMO_NOISE_MM  # the bound for noisy scans
    for name in ("index.html", "report.html", "inspection.json", "deviations.ply", "colormap.glb",
                 "histogram.png", "snapshots.png", "faces.csv", "inputs/part.step", "inputs/scan.ply",
                 "renderer/index.html"):
        assert (out / name).is_file(), name
    page = (out / "index.html").read_text()
    assert "report.html" in page and "dent" in page
    report = json.loads((out / "inspection.json").read_text())
    # the inputs are named where they are, not in the staging folder the demo ran in
    assert report["provenance"]["inputs"]["scan"]["path"] == str((out / "inputs" / "scan.ply").resolve())
    assert report["provenance"]["inputs"]["cad"]["path"] == str((out / "inputs" / "part.step").resolve())
    # the extremes are the defects' (stray points kept beside the rims of the top face and the bores
    # once read -0.64 mm and failed the bores)
    true = sorted(d["true_mm"] for d in result["defects"])
    assert abs(report["deviation"]["min_mm"] - true[0]) < 4 * DEMO_NOISE_MM
    assert abs(report["deviation"]["max_mm"] - true[-1]) < 4 * DEMO_NOISE_MM
    assert sum(face["verdict"] == "fail" for face in report["faces"]) == len(result["defects"])
    if CHECK_OUTPUTS.exists():
        check = subprocess.run([sys.executable, str(CHECK_OUTPUTS), str(out), "--input", str(out / "inputs/scan.ply")],
                               capture_output=True, text=True)
        assert check.returncode == 0, check.stdout + check.stderr
