"""``asbuilt reverse``: front, top and side renders (``fixed_views``) of an L bracket (varying section) and a
plate with holes (uniform section) -> a solid, checked against the parts' truth and with ``check-outputs``."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from asbuilt.cli.app import run
from asbuilt.errors import DetectionError, InputError

CHECK_OUTPUTS = Path(__file__).resolve().parents[3] / "shared" / "tools" / "check-outputs"
SIZE = (640, 480)
# Size tolerance: at ~0.27 mm/px the scale comes from a 6 mm sticker ~22 px across whose edge is found to
# ~0.1 px (~0.3 % of scale), the outline to ~0.1 px (0.03 mm); the perspective model of the views adds
# a few tenths of a pixel where faces recede. 1 % of each size covers these with margin; the volume,
# which sums three of them, 3 %.
REL_SIZE, REL_VOLUME = 0.01, 0.03


def _face(origin: tuple[float, float, float], x_axis: tuple[float, float, float],
          normal: tuple[float, float, float]) -> Any:
    from asbuilt.frames import Rigid3

    x, z = np.asarray(x_axis, float), np.asarray(normal, float)
    return Rigid3(np.column_stack([x, np.cross(z, x), z]), np.asarray(origin, float))


def _render_views(folder: Path, kind: str, seed: int, turn_deg: float = 0.0) -> tuple[dict[str, Path], Any]:
    """Photos of ``kind`` ("bracket" or "plate") from the front, top and side, a 6 mm red sticker on the face
    each camera sees, a light beside each camera (as a flash), a table and a grey backdrop; the part turned by
    ``turn_deg`` about the vertical to the cameras."""
    import cv2

    from asbuilt.frames import Rigid3
    from asbuilt.geometry.camera import CameraIntrinsics
    from asbuilt.synth import (
        CircleSticker,
        Material,
        PinholeCamera,
        PointLight,
        Scene,
        SceneObject,
        SensorNoise,
        Table,
        fixed_views,
        l_bracket,
        plate_with_holes,
        render_photo,
    )

    if kind == "bracket":
        length, width, t = 80.0, 50.0, 15.0
        part = l_bracket(length, width, 60.0, t)
        centre_z = 30.0
    else:
        length, width, t = 90.0, 60.0, 12.0
        part = plate_with_holes(length, width, t, ((-25.0, -12.0, 10.0), (25.0, 10.0, 14.0)))
        centre_z = t / 2.0
    on_top = (0.0, 18.0, t) if kind == "plate" else (15.0, 0.0, t)
    stickers = (CircleSticker(6.0, _face(on_top, (1, 0, 0), (0, 0, 1)), parent_id=1),
                CircleSticker(6.0, _face((15.0, -width / 2, t / 2), (1, 0, 0), (0, -1, 0)), parent_id=1),
                CircleSticker(6.0, _face((length / 2, 8.0, t / 2), (0, 1, 0), (1, 0, 0)), parent_id=1))
    table = Table(Material(np.array([0.8, 0.8, 0.78]), texture="noise", texture_scale_mm=20.0, texture_contrast=0.1,
                           texture_seed=seed), half_size_mm=np.array([400.0, 400.0]))
    metal = Material(np.array([0.36, 0.37, 0.39]), specular=0.25, shininess=30.0, texture="noise",
                     texture_scale_mm=2.5, texture_contrast=0.2, texture_seed=seed + 1)
    intrinsics = CameraIntrinsics.from_fov(*SIZE, hfov_deg=16.0, dist=[-0.02, 0.0, 0.0, 0.0, 0.0])
    photos = {}
    for name, pose in fixed_views([0.0, 0.0, centre_z], 650.0).items():
        camera = PinholeCamera(intrinsics, pose)
        c, s = math.cos(math.radians(turn_deg)), math.sin(math.radians(turn_deg))
        turned = Rigid3(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.zeros(3))
        scene = Scene((SceneObject.from_part(part, turned, material=metal, object_id=1),), table=table,
                      markers=stickers, ambient=0.4, background_rgb=np.array([0.85, 0.85, 0.85]),
                      lights=(PointLight(camera.center_world_mm + 5.0, 0.6),))
        image = render_photo(scene, camera, supersample=3, blur_sigma_px=0.6, noise=SensorNoise(3000.0, 4.0),
                             gamma=2.2, rng=seed).image
        photos[name] = folder / f"{kind}_{name}.png"
        cv2.imwrite(str(photos[name]), image)
    (folder / "camera.json").write_text(json.dumps({"camera": intrinsics.to_dict()}))
    return photos, part


@pytest.fixture(scope="module")
def bracket(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Path], Any, Path, int]:
    folder = tmp_path_factory.mktemp("reverse_bracket")
    photos, part = _render_views(folder, "bracket", 3)
    out = folder / "run"
    code = run(["-q", "reverse", "--top", str(photos["top"]), "--front", str(photos["front"]), "--side",
                str(photos["side"]), "--reference", "circle:6", "--calibration", str(folder / "camera.json"),
                "--out", str(out)])
    return folder, photos, part, out, code


def test_bracket_contract_and_files(bracket: tuple[Path, dict[str, Path], Any, Path, int]) -> None:
    _, _, _, out, code = bracket
    assert code == 0
    for name in ("part.step", "part.stl", "reverse.json", "measurement.json", "report.html", "overlay_top.png",
                 "profile_front.svg"):
        assert (out / name).stat().st_size > 0, name
    if CHECK_OUTPUTS.exists():
        result = subprocess.run([sys.executable, str(CHECK_OUTPUTS), str(out)], capture_output=True, text=True)
        assert result.returncode == 0, result.stdout + result.stderr
    r = json.loads((out / "reverse.json").read_text())
    assert r["schema"] == "asbuilt.reverse/1" and set(r["views"]) == {"top", "front", "side"}
    assert r["views"]["front"]["axes"] == ["x", "z"] and r["views"]["side"]["viewing_axis"] == "x"
    assert "sha256" in json.dumps(r["provenance"]) and isinstance(r["warnings"], list)
    m = json.loads((out / "measurement.json").read_text())
    assert [o["view"] for o in m["objects"]] == ["top", "front", "side"]
    assert "https://" not in (out / "report.html").read_text()


def test_bracket_solid_against_truth(bracket: tuple[Path, dict[str, Path], Any, Path, int]) -> None:
    import trimesh

    from asbuilt.io import read_cad

    _, _, part, out, _ = bracket
    r = json.loads((out / "reverse.json").read_text())
    assert r["method"]["mode"] == "intersect"  # the L's front silhouette is no rectangle
    dims = part.dimensions
    np.testing.assert_allclose(r["solid"]["size_mm"], [dims["length_mm"], dims["width_mm"], dims["height_mm"]],
                               rtol=REL_SIZE)
    assert abs(r["solid"]["volume_mm3"] - dims["volume_mm3"]) / dims["volume_mm3"] < REL_VOLUME
    assert r["solid"]["bbox_min_mm"][2] == pytest.approx(0.0, abs=1e-6)  # standing on the table
    step = read_cad(out / "part.step")
    assert step.shape.volume == pytest.approx(r["solid"]["volume_mm3"], rel=1e-6)
    stl = trimesh.load(out / "part.stl")
    assert stl.is_watertight and stl.volume == pytest.approx(r["solid"]["volume_mm3"], rel=2e-3)
    # the perspective correction put the flange's top (45 mm above the top view's sticker) on its own plane
    assert r["views"]["top"]["perspective"]["depth_range_mm"][1] == pytest.approx(45.0, abs=1.0)
    for c in r["consistency"]:
        assert c["relative"] < REL_SIZE, c


def test_without_perspective_correction_the_views_disagree(
        bracket: tuple[Path, dict[str, Path], Any, Path, int]) -> None:
    from asbuilt.pipelines.measure import ReferenceSpec
    from asbuilt.pipelines.reverse import reverse_views

    folder, photos, _, _, _ = bracket
    spec = ReferenceSpec("circle", diameter_mm=6.0, source="circle:6")
    model, _ = reverse_views(photos, spec, calibration=folder / "camera.json", passes=0)
    # each silhouette in its sticker's plane: the flange 65 mm behind the side view's sticker reads ~10 % small
    z = next(c for c in model.consistency if c["axis"] == "z")
    assert z["relative"] > 0.03
    assert any("disagree" in w for w in model.warnings)


def test_a_wrong_camera_model_falls_back_to_no_correction(
        bracket: tuple[Path, dict[str, Path], Any, Path, int], tmp_path: Path) -> None:
    from asbuilt.geometry.camera import CameraIntrinsics
    from asbuilt.pipelines.measure import ReferenceSpec
    from asbuilt.pipelines.reverse import reverse_views

    folder, photos, _, _, _ = bracket
    true = CameraIntrinsics.from_dict(json.loads((folder / "camera.json").read_text())["camera"])
    wide = CameraIntrinsics(true.K * np.array([[0.3], [0.3], [1.0]]), true.dist, true.width, true.height)
    (tmp_path / "wide.json").write_text(json.dumps({"camera": wide.to_dict()}))
    spec = ReferenceSpec("circle", diameter_mm=6.0, source="circle:6")
    flat, _ = reverse_views(photos, spec, calibration=folder / "camera.json", passes=0)
    model, _ = reverse_views(photos, spec, calibration=tmp_path / "wide.json")
    # a 3x too wide field of view over-corrects; the views would disagree more than uncorrected
    assert any("perspective correction made the views disagree more" in w for w in model.warnings)
    np.testing.assert_allclose(model.solid["size_mm"], flat.solid["size_mm"], rtol=0.02)


def test_plate_uniform_section_extruded(tmp_path: Path) -> None:
    from asbuilt.io import read_cad

    photos, part = _render_views(tmp_path, "plate", 5)
    out = tmp_path / "run"
    code = run(["-q", "reverse", "--top", str(photos["top"]), "--front", str(photos["front"]), "--side",
                str(photos["side"]), "--reference", "circle:6", "--calibration", str(tmp_path / "camera.json"),
                "--out", str(out)])
    assert code == 0
    r = json.loads((out / "reverse.json").read_text())
    dims = part.dimensions
    assert r["method"]["mode"] == "extrude" and r["method"]["thickness_from"] == ["front", "side"]
    assert r["method"]["thickness_mm"] == pytest.approx(dims["thickness_mm"], rel=REL_SIZE)
    np.testing.assert_allclose(r["solid"]["size_mm"], [dims["length_mm"], dims["width_mm"], dims["thickness_mm"]],
                               rtol=REL_SIZE)
    assert r["views"]["top"]["holes"] == 2
    assert abs(r["solid"]["volume_mm3"] - dims["volume_mm3"]) / dims["volume_mm3"] < REL_VOLUME
    step = read_cad(out / "part.step")
    # two round through holes: the solid has 4 side faces, top, bottom and 2 cylindrical walls
    assert step.n_faces == 8
    # every view of a plate is a rectangle: four straight edges (the front view's 12 mm end was an arc of
    # 147 mm, its end points following the rounded corners)
    measured = json.loads((out / "measurement.json").read_text())
    for view in measured["objects"]:
        assert [p["type"] for p in view["primitives"]] == ["line"] * 4, view["view"]


@pytest.mark.parametrize(("make", "code", "message"), [
    ("no_front", InputError.exit_code, "--front"),
    ("bad_mode", InputError.exit_code, "--mode"),
    ("bad_cameras", InputError.exit_code, "--cameras"),
    ("no_sticker", DetectionError.exit_code, "circular reference sticker"),
    ("corrupt", InputError.exit_code, "top.png"),
    ("same_photo", InputError.exit_code, "same photo"),
])
def test_bad_inputs(bracket: tuple[Path, dict[str, Path], Any, Path, int], tmp_path: Path, make: str,
                    code: int, message: str, capsys: pytest.CaptureFixture[str]) -> None:
    import cv2

    _, photos, _, _, _ = bracket
    top, front = photos["top"], photos["front"]
    args = ["--reference", "circle:6"]
    if make == "no_front":
        views = ["--top", str(top)]
    elif make == "bad_mode":
        views = ["--top", str(top), "--front", str(front), "--mode", "loft"]
    elif make == "bad_cameras":
        views = ["--top", str(top), "--front", str(front), "--cameras", "tripod"]
    elif make == "same_photo":
        views = ["--top", str(top), "--front", str(top)]
    elif make == "no_sticker":
        grey = cv2.cvtColor(cv2.imread(str(top)), cv2.COLOR_BGR2GRAY)  # the red sticker turns grey
        cv2.imwrite(str(tmp_path / "top.png"), cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR))
        views = ["--top", str(tmp_path / "top.png"), "--front", str(front)]
    else:
        data = top.read_bytes()
        (tmp_path / "top.png").write_bytes(data[: len(data) // 3])
        views = ["--top", str(tmp_path / "top.png"), "--front", str(front)]
    out = tmp_path / "run"
    assert run(["-q", "reverse", *views, *args, "--out", str(out)]) == code
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists()


def test_uncalibrated_views_find_the_camera_distance(
        bracket: tuple[Path, dict[str, Path], Any, Path, int]) -> None:
    """Without --calibration the mappings assume a 55° field of view (the cameras here have 16°): the views'
    agreement gives the distance instead, and the solid comes out as with the calibration."""
    from asbuilt.pipelines.measure import ReferenceSpec
    from asbuilt.pipelines.reverse import reverse_views

    _, photos, part, _, _ = bracket
    model, _ = reverse_views(photos, ReferenceSpec("circle", diameter_mm=6.0, source="circle:6"))
    distance = model.method["camera_distance"]
    assert distance["source"] == "views" and distance["hfov_deg"] == pytest.approx(16.0, rel=0.15)
    assert distance["disagreement"] < 0.5 * min(distance["disagreement_assumed"], distance["disagreement_flat"])
    assert any("distance was taken from the views' agreement" in w for w in model.warnings)
    assert not any("55°" in w for w in model.warnings)
    dims = part.dimensions
    np.testing.assert_allclose(model.solid["size_mm"], [dims["length_mm"], dims["width_mm"], dims["height_mm"]],
                               rtol=REL_SIZE)


def test_a_part_turned_to_the_rig_is_rebuilt_with_its_cameras_placed_for_the_turn(tmp_path: Path) -> None:
    """A part turned by 1.5° to cameras mounted square to each other: the front and side cameras stand 17 mm
    aside of where a sticker's mapping puts them (square in front of its face). Placed for the turn the top view
    shows, the views agree and the solid has the part's sizes; taken as hand-held (the old behaviour), the
    flange's perspective correction moves it sideways: the width is 1.4 % off and the volume 5 % short."""
    from asbuilt.pipelines.measure import ReferenceSpec
    from asbuilt.pipelines.reverse import reverse_views

    photos, part = _render_views(tmp_path, "bracket", 5, turn_deg=1.5)
    spec = ReferenceSpec("circle", diameter_mm=6.0, source="circle:6")
    dims = part.dimensions
    truth = np.array([dims["length_mm"], dims["width_mm"], dims["height_mm"]])
    rig, _ = reverse_views(photos, spec, calibration=tmp_path / "camera.json")
    assert rig.method["part_turn"]["yaw_deg"] == pytest.approx(1.5, abs=0.1)
    assert any("turned by 1.5° to the cameras" in w for w in rig.warnings)
    np.testing.assert_allclose(rig.solid["size_mm"], truth, rtol=REL_SIZE)
    assert rig.solid["volume_mm3"] == pytest.approx(dims["volume_mm3"], rel=REL_VOLUME)
    assert max(c["relative"] for c in rig.consistency) < 0.01
    # measured: the views disagree by 0.7 % (rig) and 2.5 % (hand-held); the volume is 0.2 % and 4.8 % off
    handheld, _ = reverse_views(photos, spec, calibration=tmp_path / "camera.json", cameras="handheld")
    assert handheld.method["part_turn"]["yaw_deg"] == 0.0
    assert max(c["relative"] for c in handheld.consistency) > 2.0 * max(c["relative"] for c in rig.consistency)
    assert abs(handheld.solid["volume_mm3"] / dims["volume_mm3"] - 1.0) > REL_VOLUME


def test_a_crossed_outline_is_untangled() -> None:
    """Points moved onto different planes can cross where the plane changes: the ring's largest loop is kept,
    in the ring's own direction; a simple ring is returned as it is."""
    import shapely

    from asbuilt.pipelines.reverse import _untangled

    square = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    assert _untangled(square) is square
    # a fold at the bottom edge: the ring runs past x = 6, back to x = 4 and on, crossing itself
    folded = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 0.3], [4.0, -0.3], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    assert not shapely.Polygon(folded).is_valid
    for ring in (folded, folded[::-1]):
        out = _untangled(ring)
        assert shapely.Polygon(out).is_valid
        assert shapely.LinearRing(out).is_ccw == shapely.LinearRing(ring).is_ccw
        assert shapely.Polygon(out).area == pytest.approx(100.0, abs=1.0)


def test_view_helpers(rng: np.random.Generator) -> None:
    from asbuilt.pipelines.reverse import _extreme_at, _outward_normals, _straighten_deg, _windowed_extreme

    square = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [1.0, 2.0], [1.0, 6.0], [0.0, 6.0]])  # an L, CCW
    # along x (axis 0): the top of the L at each x
    np.testing.assert_allclose(_extreme_at(square, 0, np.array([0.5, 2.0, 3.5]), take_max=True), [6.0, 2.0, 2.0])
    np.testing.assert_allclose(_extreme_at(square, 0, np.array([2.0, 9.0]), take_max=False), [0.0, np.nan])
    # the window reaches over the step at x = 1 and reads beyond the ends as at the ends
    w = _windowed_extreme(square, 0, np.array([1.05, 3.0, 7.0]), take_max=True)
    np.testing.assert_allclose(w, [6.0, 2.0, 2.0], atol=1e-9)
    t = np.linspace(0.0, 2.0 * math.pi, 200, endpoint=False)
    circle = np.column_stack([np.cos(t), np.sin(t)]) * 5.0 + rng.uniform(-10, 10, 2)
    centre = circle.mean(axis=0)
    out_ccw = np.sum(_outward_normals(circle, False) * (circle - centre), axis=1)
    out_cw = np.sum(_outward_normals(circle[::-1], False) * (circle[::-1] - centre), axis=1)
    into_hole = np.sum(_outward_normals(circle, True) * (circle - centre), axis=1)
    assert (out_ccw > 0).all() and (out_cw > 0).all() and (into_hole < 0).all()
    assert _straighten_deg(88.0) == pytest.approx(-2.0) and _straighten_deg(-3.0) == pytest.approx(-3.0)
    assert _straighten_deg(46.0) == pytest.approx(-44.0)


def test_segmentation_of_a_side_view(tmp_path: Path) -> None:
    """The ``views`` dataset's front photo: the table's far edge (a thin band along both sides of the photo)
    is background, and the 10 mm sticker 2.5 mm from the base's edges is filled into the part: one part, the
    L, holding the sticker (before, the band joined the part to the borders and the sticker cut a notch)."""
    import cv2

    from asbuilt.calibrate.circle import circle_mapping
    from asbuilt.segment.image import segment_parts
    from asbuilt.synth import write_dataset

    write_dataset("views", tmp_path, seed=0, size=SIZE)
    image = cv2.imread(str(tmp_path / "front.jpg"))
    ref, sticker, _ = circle_mapping(image, 10.0)
    parts = segment_parts(image, exclude_px=ref.exclude_px, keep_inside=ref.exclude_px)
    assert len(parts) == 1
    cx, cy = (round(v) for v in sticker.center_px)
    r = round(sticker.axes_px[0] / 2)
    assert parts[0].mask[cy - r - 2:cy + r + 3, cx].all()  # across the sticker, to the base's edges and beyond
    _, _, w, h = parts[0].bbox_px
    assert w / h < 2.0  # the L and its shadow's sliver (80 x 60 mm), not a band across the photo
