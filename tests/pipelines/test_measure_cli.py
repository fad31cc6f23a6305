"""``asbuilt measure`` / ``asbuilt mat`` end to end on a rendered photo, checked with ``check-outputs``."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from asbuilt.cli.app import run
from asbuilt.errors import DetectionError, ImageQualityError, InputError

CHECK_OUTPUTS = Path(__file__).resolve().parents[3] / "shared" / "tools" / "check-outputs"


@pytest.fixture(scope="module")
def measured(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    import cv2

    from asbuilt.synth import PointLight, SensorNoise, photo_gauging_scene, render_photo

    folder = tmp_path_factory.mktemp("measure")
    scene, cam, layout = photo_gauging_scene(11, (800, 600))
    scene = dataclasses.replace(scene, lights=(PointLight(cam.center_world_mm, 0.5),))
    render = render_photo(scene, cam, supersample=4, blur_sigma_px=0.6, noise=SensorNoise(3000.0, 4.0), gamma=2.2,
                          rng=4)
    photo = folder / "photo.png"
    cv2.imwrite(str(photo), render.image)
    (folder / "mat.json").write_text(json.dumps(layout))
    (folder / "camera.json").write_text(json.dumps({"camera": cam.intrinsics.to_dict()}))
    out = folder / "run"
    code = run(["-q", "measure", str(photo), "--markers", str(folder / "mat.json"), "--calibration",
                str(folder / "camera.json"), "--thickness", "6", "--out", str(out)])
    return folder, photo, out, code, scene


def test_contract_and_files(measured) -> None:  # type: ignore[no-untyped-def]
    _, _, out, code, _ = measured
    assert code == 0
    for name in ("measurement.json", "profile.dxf", "profile.svg", "part.step", "part.stl", "part.FCMacro",
                 "part.CATScript", "overlay.png", "report.html"):
        assert (out / name).stat().st_size > 0, name
    if CHECK_OUTPUTS.exists():
        result = subprocess.run([sys.executable, str(CHECK_OUTPUTS), str(out)], capture_output=True, text=True)
        assert result.returncode == 0, result.stdout + result.stderr
    m = json.loads((out / "measurement.json").read_text())
    assert m["schema"] == "asbuilt.measurement/1" and m["scale"]["method"] == "aruco" and m["scale"]["rectified"]
    assert "sha256" in json.dumps(m["provenance"])
    assert "https://" not in (out / "report.html").read_text()


def test_dimensions_against_truth(measured) -> None:  # type: ignore[no-untyped-def]
    _, _, out, _, scene = measured
    m = json.loads((out / "measurement.json").read_text())
    (obj,) = m["objects"]
    assert not any("departs from the fitted" in w for w in m["warnings"])  # a clean outline: no warning
    # the reported standard uncertainties hold the errors within 3 of them
    assert abs(obj["bbox"]["width_mm"] - scene.objects[0].dimensions["length_mm"]) < 3 * obj["uncertainty"]["width_mm"]
    dims = scene.objects[0].dimensions
    # 0.37 mm/px here: a quarter pixel on each edge
    assert abs(obj["bbox"]["width_mm"] - dims["length_mm"]) < 0.1
    assert abs(obj["bbox"]["height_mm"] - dims["width_mm"]) < 0.1
    found = sorted(h["circle"]["diameter_mm"] for h in obj["holes"])
    true = sorted(h["diameter_mm"] for h in dims["holes"])
    assert len(found) == len(true)
    np.testing.assert_allclose(found, true, atol=0.25)
    assert abs(obj["area_mm2"] - dims["area_mm2"]) / dims["area_mm2"] < 5e-3


def test_roundness_of_a_round_hole_is_its_rims_not_the_walls_beside_it() -> None:
    """The ``photo`` dataset's seed 3 (``asbuilt synth photo --seed 3``): a light off to the side shows the
    holes' walls beside their rims. The diameters come from the rim points; so does the roundness, which for
    these perfect holes is edge noise under a pixel peak to valley (over the whole ring, walls included, the
    8 mm holes read 0.43-0.84 mm out of round at 0.32 mm/px)."""
    from asbuilt.calibrate.mat import MatLayout
    from asbuilt.pipelines.measure import ReferenceSpec, measure_photo
    from asbuilt.synth import SensorNoise, photo_gauging_scene, render_photo

    scene, cam, layout = photo_gauging_scene(3, (1280, 960))
    render = render_photo(scene, cam, supersample=4, blur_sigma_px=0.5, noise=SensorNoise(3000.0, 4.0),
                          vignetting=0.3, gamma=2.2, rng=np.random.default_rng([3, 1]))
    spec = ReferenceSpec("aruco", layout=MatLayout.from_dict(layout), source="layout")
    result = measure_photo("photo.png", spec, intrinsics=cam.intrinsics, thickness_mm=6.0, image=render.image)
    (obj,) = result.objects
    circles = [h.circle for h in obj.holes if h.circle is not None]
    assert len(circles) >= 3
    assert max(c.roundness_mm for c in circles) < result.reference.mapping.mm_per_px


def test_step_matches_profile(measured) -> None:  # type: ignore[no-untyped-def]
    from asbuilt.io import read_cad

    _, _, out, _, _ = measured
    m = json.loads((out / "measurement.json").read_text())
    part = read_cad(out / "part.step")
    area = m["objects"][0]["area_mm2"]
    # the face of the extruded fitted profile against the area of the sampled fitted profile
    assert abs(part.shape.volume / 6.0 - area) / area < 1e-4


def test_mat_command(tmp_path: Path) -> None:
    assert run(["-q", "mat", "--size", "A4", "--out", str(tmp_path / "mat.pdf")]) == 0
    layout = json.loads((tmp_path / "mat.json").read_text())
    assert layout["dictionary"] == "DICT_4X4_50" and len(layout["markers"]) == 8
    assert (tmp_path / "mat.svg").read_text().startswith("<svg")


def test_mat_writes_all_three_files_or_none(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "mat.json").mkdir()  # the layout's name is taken by a folder: refused before the PDF is written
    assert run(["-q", "mat", "--out", str(tmp_path / "mat.pdf")]) == InputError.exit_code
    assert "is a folder" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mat.json"]
    assert run(["-q", "mat", "--marker-mm", "-5", "--out", str(tmp_path / "neg.pdf")]) == InputError.exit_code
    assert "positive" in capsys.readouterr().err


@pytest.mark.parametrize(("make", "code", "message"), [
    ("no_reference", DetectionError.exit_code, "no ArUco marker"),
    ("blurred", ImageQualityError.exit_code, "focus"),
    ("corrupt", InputError.exit_code, "photo.png"),
    ("bad_reference", InputError.exit_code, "circle:DIAMETER_MM"),
    ("too_thick", InputError.exit_code, "above the table"),
    ("tiny", InputError.exit_code, "too small"),
    ("second_of_two_blurred", ImageQualityError.exit_code, "photo.png: "),
])
def test_bad_inputs(measured, tmp_path: Path, make: str, code: int, message: str,  # type: ignore[no-untyped-def]
                    capsys: pytest.CaptureFixture[str]) -> None:
    import cv2

    folder, photo, _, _, _ = measured
    bad = tmp_path / "photo.png"
    image = cv2.imread(str(photo))
    ref = ["--markers", str(folder / "mat.json")]
    if make == "no_reference":
        cv2.imwrite(str(bad), cv2.GaussianBlur(image, (0, 0), 0.1)[:, :] * 0 + image[300:301, 400:401])
        noise = np.random.default_rng(0).integers(0, 60, image.shape, dtype=np.uint8)
        cv2.imwrite(str(bad), cv2.add(cv2.imread(str(bad)), noise))
    elif make == "blurred":
        cv2.imwrite(str(bad), cv2.GaussianBlur(image, (0, 0), 6.0))
    elif make == "corrupt":
        data = photo.read_bytes()
        bad.write_bytes(data[: len(data) // 3])
    elif make == "too_thick":  # thicker than the camera is high (once a remap assertion, exit 70)
        cv2.imwrite(str(bad), image)
        ref += ["--thickness", "1e9"]
    elif make == "tiny":  # once blamed on focus
        cv2.imwrite(str(bad), image[:1, :1])
    elif make == "second_of_two_blurred":  # the message names which photo
        cv2.imwrite(str(bad), cv2.GaussianBlur(image, (0, 0), 6.0))
        ref = [str(photo), *ref]
    else:
        cv2.imwrite(str(bad), image)
        ref = ["--reference", "disc:20"]
    out = tmp_path / "run"
    assert run(["-q", "measure", str(bad), *ref, "--out", str(out)]) == code
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists()


def test_an_outline_far_from_its_primitives_is_warned_of() -> None:
    """Every other stretch of 50 edge points read 4 px outside (a shadow's edge taken for the part's, at
    0.05 mm/px) makes the outline depart from its lines by more than MAX_DEPARTURE_PX: the user is told;
    a clean outline is not."""
    from asbuilt.pipelines.measure import MAX_DEPARTURE_PX, departure_warning
    from asbuilt.profile.dimensions import measure_profile

    rng = np.random.default_rng(2)
    s = np.linspace(0, 1, 800, endpoint=False)[:, None]
    a, b, c, d = np.array([0, 0.0]), np.array([60.0, 0]), np.array([60.0, 40]), np.array([0, 40.0])
    ring = np.vstack([a + s * (b - a), b + s * (c - b), c + s * (d - c), d + s * (a - d)]) \
        + rng.normal(0, 0.005, (3200, 2))
    assert departure_warning(measure_profile(ring, [], pixel_mm=0.05), 0.05) is None
    outward = [np.array(v, float) for v in ((0, -1), (1, 0), (0, 1), (-1, 0))]  # of the four sides, in order
    for start in range(0, 3200, 100):
        ring[start:start + 50] += 0.2 * outward[start // 800]
    warned = measure_profile(ring, [], pixel_mm=0.05)
    assert warned.uncertainty["outline_departure_mm"] / 0.05 > MAX_DEPARTURE_PX
    message = departure_warning(warned, 0.05)
    assert message is not None and "shadow" in message
