"""Datasets on disk: every kind writes its images and a readable truth; same seed, same bytes."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from asbuilt.errors import InputError
from asbuilt.synth import DATASET_KINDS, FrameTruth, PinholeCamera, read_truth, write_dataset


@pytest.mark.parametrize("kind", DATASET_KINDS)
def test_write_dataset(kind: str, tmp_path: Path) -> None:
    calls: list[tuple[int, int]] = []
    summary = write_dataset(kind, tmp_path / kind, seed=7, size=(160, 120), frames=2,
                            progress=lambda done, total: calls.append((done, total)))
    out = tmp_path / kind
    assert summary["kind"] == kind and "truth.json" in summary["files"] and "truth.npz" in summary["files"]
    assert calls and calls[-1][0] == calls[-1][1]
    data, arrays = read_truth(out)
    assert data["kind"] == kind and data["seed"] == 7
    images = [f["image"] for f in data.get("frames", [])] + [c["image"] for c in data.get("captures", [])]
    assert images
    for name in images:
        image = cv2.imread(str(out / name))
        assert image is not None and image.shape == (120, 160, 3)
    frames = data.get("frames") or [data["camera"]]
    for frame in frames:
        truth = FrameTruth.from_json(frame, arrays, data["scene"])
        assert truth.depth_mm.shape == (120, 160) and (truth.object_id == 1).any()
    if kind == "photo":
        # the mat's markers lie in the photo where the truth says
        camera = PinholeCamera.from_dict(data["frames"][0]["camera"])
        corners = np.vstack([m["corners_world_mm"] for m in data["scene"]["markers"] if m["kind"] == "aruco"])
        px = camera.project(corners)
        assert np.all((px > 0) & (px < (160, 120)))
        assert len(data["layout"]["markers"]) == 8
        assert data["scene"]["objects"][0]["dimensions"]["holes"]
    if kind == "rgbd":
        depth = cv2.imread(str(out / data["frames"][0]["depth_image"]), cv2.IMREAD_UNCHANGED)
        assert depth.dtype == np.uint16 and depth.shape == (120, 160) and (depth > 0).mean() > 0.5
        assert len(data["frames"]) == 2
    if kind == "projector":
        assert {"K", "dist", "size", "projector_from_world", "projector_from_camera"} <= set(data["projector"])
        assert arrays[data["projector_maps"]["projector_xy"]].shape == (120, 160, 2)
        assert all((out / c["pattern"]).exists() for c in data["captures"])


def test_same_seed_same_bytes(tmp_path: Path) -> None:
    a = write_dataset("photo", tmp_path / "a", seed=3, size=(96, 72))
    b = write_dataset("photo", tmp_path / "b", seed=3, size=(96, 72))
    write_dataset("photo", tmp_path / "c", seed=4, size=(96, 72))
    assert a["files"] == b["files"]
    assert (tmp_path / "a" / "photo.png").read_bytes() == (tmp_path / "b" / "photo.png").read_bytes()
    assert (tmp_path / "a" / "photo.png").read_bytes() != (tmp_path / "c" / "photo.png").read_bytes()
    assert read_truth(tmp_path / "a")[0]["scene"] == read_truth(tmp_path / "b")[0]["scene"]


def test_unknown_kind(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="unknown dataset kind"):
        write_dataset("video", tmp_path)
