"""Photo quality checks and GrabCut part segmentation on rendered photos."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from asbuilt.errors import ImageQualityError, SegmentationError
from asbuilt.segment.image import check_image_quality, segment_parts
from asbuilt.synth import PointLight, SensorNoise, photo_gauging_scene, render_photo


@pytest.fixture(scope="module")
def photo():  # type: ignore[no-untyped-def]
    scene, cam, layout = photo_gauging_scene(7, (640, 480))
    scene = dataclasses.replace(scene, lights=(PointLight(cam.center_world_mm, 0.5),))
    return cam, layout, render_photo(scene, cam, supersample=3, blur_sigma_px=0.6, noise=SensorNoise(3000.0, 4.0),
                                     gamma=2.2, rng=2)


def test_quality_passes_sharp_and_flags_blur_and_clipping(photo) -> None:  # type: ignore[no-untyped-def]
    import cv2

    _, _, render = photo
    q = check_image_quality(render.image)
    assert q.edge_sigma_px < 2.0 and q.clipped_pct < 1.0
    with pytest.raises(ImageQualityError, match="focus"):
        check_image_quality(cv2.GaussianBlur(render.image, (0, 0), 6.0))
    with pytest.raises(ImageQualityError, match="overexposed"):
        check_image_quality(cv2.convertScaleAbs(render.image, alpha=3.0))
    with pytest.raises(ImageQualityError, match="underexposed"):
        check_image_quality((render.image // 40).astype(np.uint8))


def test_segmentation_finds_the_plate(photo) -> None:  # type: ignore[no-untyped-def]
    from asbuilt.calibrate.markers import marker_mapping
    from asbuilt.calibrate.mat import MatLayout

    cam, layout, render = photo
    ref, _ = marker_mapping(render.image, MatLayout.from_dict(layout), intrinsics=cam.intrinsics)
    parts = segment_parts(render.image, exclude_px=ref.exclude_px, region_px=ref.region_px)
    assert len(parts) == 1
    truth = render.truth.object_id == 1
    iou = (parts[0].mask & truth).sum() / (parts[0].mask | truth).sum()
    assert iou > 0.97


def test_part_at_border_and_nothing_to_segment(rng: np.random.Generator) -> None:
    image = np.full((200, 300, 3), 200, np.uint8) + rng.integers(0, 4, (200, 300, 3), dtype=np.uint8)
    with pytest.raises(SegmentationError, match=r"nothing|stands out"):
        segment_parts(image)
    image[60:140, 0:120] = (60, 70, 80)
    with pytest.raises(SegmentationError, match="border"):
        segment_parts(image)
