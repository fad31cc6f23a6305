"""Truth files: round trips through truth.json + truth.npz, and clear errors for bad folders."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from asbuilt.errors import InputError
from asbuilt.frames import Rigid3
from asbuilt.geometry import CameraIntrinsics
from asbuilt.synth import (
    ArucoMarker,
    FrameTruth,
    PinholeCamera,
    Scene,
    SceneObject,
    box,
    read_truth,
    render_photo,
    table_pose,
    write_truth,
)


def test_frame_truth_round_trips(tmp_path: Path, rng: np.random.Generator) -> None:
    scene = Scene((SceneObject.from_part(box(), Rigid3.from_rotvec([0, 0, 0.4], [3.0, 4.0, 0.0])),),
                  markers=(ArucoMarker(5, 25.0, table_pose(-40.0, 10.0)),))
    camera = PinholeCamera.look_at(CameraIntrinsics.from_fov(96, 72, hfov_deg=50, dist=[-0.1, 0.02, 0.001, 0, 0]),
                                   [30.0, -90.0, 150.0], [0.0, 0.0, 0.0])
    render = render_photo(scene, camera, supersample=2)
    frame, arrays = render.truth.to_json("f0_")
    path = write_truth(tmp_path, {"kind": "test", "scene": scene.to_dict(), "frames": [{"image": "x.png", **frame}]},
                       arrays)
    assert path == tmp_path / "truth.json"
    data, loaded = read_truth(tmp_path)
    json.loads((tmp_path / "truth.json").read_text())  # plain JSON (no NaN)
    assert data["schema"] == "asbuilt.synth.truth/1" and data["units"] == "mm"
    assert set(data["arrays"]) == set(arrays)
    back = FrameTruth.from_json(data["frames"][0], loaded, data["scene"])
    t = render.truth
    np.testing.assert_array_equal(back.depth_mm, t.depth_mm)
    np.testing.assert_array_equal(back.object_id, t.object_id)
    np.testing.assert_array_equal(back.marker_index, t.marker_index)
    np.testing.assert_array_equal(back.lit_by, t.lit_by)
    np.testing.assert_allclose(back.normals_world, t.normals_world, atol=1e-7)
    hit = t.hit_mask
    np.testing.assert_allclose(back.points_world_mm[hit], t.points_world_mm[hit], rtol=0, atol=1e-9)
    assert np.isnan(back.points_world_mm[~hit]).all()
    np.testing.assert_array_equal(back.camera.intrinsics.K, camera.intrinsics.K)
    np.testing.assert_array_equal(back.camera.cam_from_world.as_matrix(), camera.cam_from_world.as_matrix())
    np.testing.assert_array_equal(back.object_poses[1].as_matrix(), scene.objects[0].world_from_object.as_matrix())
    corners = data["scene"]["markers"][0]["corners_world_mm"]
    np.testing.assert_allclose(corners, scene.markers_truth()[0]["corners_world_mm"])
    assert data["scene"]["objects"][0]["dimensions"]["height_mm"] == 20.0


def test_read_truth_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not found"):
        read_truth(tmp_path / "missing")
    (tmp_path / "truth.json").write_text("{not json")
    with pytest.raises(InputError, match="unreadable"):
        read_truth(tmp_path)
    (tmp_path / "truth.json").write_text(json.dumps({"schema": "other/1"}))
    with pytest.raises(InputError, match="schema"):
        read_truth(tmp_path)
    write_truth(tmp_path, {"a": np.float32(1.5), "b": np.arange(3), "pose": Rigid3.identity()}, {"m": np.zeros(2)})
    data, arrays = read_truth(tmp_path)
    np.testing.assert_array_equal(arrays["m"], np.zeros(2))
    assert data["a"] == 1.5 and data["b"] == [0, 1, 2] and len(data["pose"]) == 4
    (tmp_path / "truth.npz").unlink()
    with pytest.raises(InputError, match="unreadable"):
        read_truth(tmp_path)
    assert not list(tmp_path.glob(".truth*"))  # no temporary files left behind
