"""Decoding rendered and real captures: accuracy against the renderer's truth, masks, bad exposures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from asbuilt.errors import ImageQualityError, InputError
from asbuilt.io import write_image
from asbuilt.scan.structured_light.capture import Capture, load_capture
from asbuilt.scan.structured_light.decode import DecodeOptions, decode_capture
from asbuilt.scan.structured_light.patterns import kamino_phase_sequence, make_patterns
from asbuilt.synth import SensorNoise


def _capture(rig, seq, **render):  # type: ignore[no-untyped-def]
    options = {"grayscale": True, "blur_sigma_px": 0.7, "noise": SensorNoise(3000.0, 2.0), "gamma": 2.2, "rng": 5}
    options.update(render)
    out = rig.setup.capture(seq.images(), **options)
    return Capture(seq, out.images), out


def test_phase_decoding_accuracy_on_a_render(rig) -> None:  # type: ignore[no-untyped-def]
    seq = make_patterns("graycode+phase", 256, 160, phase_steps=8, phase_periods_px=(16.0,))
    capture, truth = _capture(rig, seq)
    d = decode_capture(capture)
    lit = truth.lit_mask
    both = d.valid & np.isfinite(truth.projector_xy[..., 0])
    assert both.sum() > 0.9 * lit.sum()
    for k, axis in enumerate((d.projector_x, d.projector_y)):
        err = np.abs(axis[both] - truth.projector_xy[..., k][both])
        # noise sigma ~ 1/sqrt(3000) of the signal, 8 frames: phase sigma ~ 0.02 rad -> 0.05 px at P = 16
        assert np.median(err) < 0.08, np.median(err)
        assert np.mean(err < 0.5) > 0.99
    # shadow pixels are the ones the projector does not light (away from edges)
    assert np.mean(lit[d.shadow]) < 0.05
    assert d.method["x"]["decoding"] == "phase" and d.method["x"]["gray_block_px"] == 4


def test_gray_only_decoding_is_within_half_a_pixel(rig) -> None:  # type: ignore[no-untyped-def]
    seq = make_patterns("graycode", 256, 160)
    capture, truth = _capture(rig, seq, gamma=None)
    d = decode_capture(capture)
    both = d.valid & np.isfinite(truth.projector_xy[..., 0])
    err = np.abs(d.projector_x[both] - truth.projector_xy[..., 0][both])
    assert np.mean(err <= 1.0) > 0.98  # integer columns: within one column of the truth
    np.testing.assert_array_equal(d.projector_x[both], np.round(d.projector_x[both]))


def test_exposure_errors_name_the_white_frame(rig) -> None:  # type: ignore[no-untyped-def]
    seq = make_patterns("graycode", 256, 160, axes="x")
    dark, _ = _capture(rig, seq, exposure=0.01, noise=None, gamma=None)
    with pytest.raises(ImageQualityError, match=r"capture_000\.png: under-exposed"):
        decode_capture(dark)
    bright, _ = _capture(rig, seq, exposure=20.0, noise=None)
    with pytest.raises(ImageQualityError, match="over-exposed") as info:
        decode_capture(bright)
    assert info.value.hint and "exposure" in info.value.hint
    ok, _ = _capture(rig, seq, noise=None)
    images = list(ok.images)
    images[0], images[1] = images[1], images[0]
    with pytest.raises(InputError, match="swapped"):
        decode_capture(Capture(seq, tuple(images)))


def test_saturated_pixels_are_masked(rig) -> None:  # type: ignore[no-untyped-def]
    seq = make_patterns("graycode+phase", 256, 160, phase_steps=4)
    capture, _ = _capture(rig, seq, exposure=1.6, noise=None)
    d = decode_capture(capture)
    assert d.saturated.any() and not (d.valid & d.saturated).any()


def test_capture_folder_errors(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    import json

    seq = make_patterns("graycode", 256, 160, axes="x")
    capture, _ = _capture(rig, seq, noise=None)
    (tmp_path / "patterns.json").write_text(json.dumps(seq.to_manifest()))
    for entry, image in zip(seq.entries, capture.images, strict=True):
        write_image(tmp_path / entry.capture, image)
    loaded = load_capture(tmp_path)
    assert len(loaded.images) == len(seq) and loaded.camera_size == (320, 240)
    write_image(tmp_path / f"capture_{len(seq):03d}.png", capture.images[0])
    with pytest.raises(InputError, match=f"capture_{len(seq):03d}.png") as info:
        load_capture(tmp_path)
    assert "manifest lists" in (info.value.hint or "")
    (tmp_path / f"capture_{len(seq):03d}.png").unlink()
    (tmp_path / "capture_003.png").unlink()
    with pytest.raises(InputError, match=r"missing: capture_003\.png"):
        load_capture(tmp_path)
    write_image(tmp_path / "capture_003.png", capture.images[3][:100])
    with pytest.raises(InputError, match=r"capture_003\.png: size 320x100"):
        load_capture(tmp_path)
    # frames are decoded by OpenCV alone: libpng's refusals must name the file
    write_image(tmp_path / "capture_003.png", capture.images[3])
    data = (tmp_path / "capture_003.png").read_bytes()
    middle = len(data) // 2
    flipped = data[:middle] + bytes(b ^ 0x5A for b in data[middle:middle + 16]) + data[middle + 16:]
    for broken in (data[:middle], flipped, b""):
        (tmp_path / "capture_003.png").write_bytes(broken)
        with pytest.raises(InputError, match=r"capture_003\.png: .*(truncated or corrupt|empty)") as info:
            load_capture(tmp_path)
        assert "again" in (info.value.hint or "")


def test_decoding_does_not_depend_on_the_row_bands(rig, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    import asbuilt.scan.structured_light.decode as decode_module

    seq = make_patterns("graycode+phase", 256, 160, phase_steps=4, phase_periods_px=(16.0, 13.0))
    capture, _ = _capture(rig, seq)
    monkeypatch.setattr(decode_module, "_BAND_ROWS", 10_000)
    whole = decode_capture(capture, workers=1)
    monkeypatch.setattr(decode_module, "_BAND_ROWS", 7)  # 240 rows: 35 bands, the last one short
    banded = decode_capture(capture, workers=3)
    for name in ("projector_x", "projector_y", "valid", "shadow", "saturated", "gray_error", "low_modulation",
                 "unwrap_error", "contrast", "modulation", "white"):
        np.testing.assert_array_equal(getattr(banded, name), getattr(whole, name), err_msg=name)
    assert banded.method == whole.method and banded.method["x"]["levels_px"][0] > 16.0  # the beat is a level


@pytest.mark.data
def test_real_phase_shift_capture_matches_the_authors_map(shared_data: Path) -> None:
    """kamino410/phase-shifting object1: 3-step phase at two periods + OpenCV Gray code (1920x1080 display)."""
    import cv2

    root = shared_data / "sl-kamino410-phase-shift-object" / "sample_data" / "object1"
    if not root.is_dir():
        pytest.skip(f"{root} not found")
    capture = load_capture(root, kamino_phase_sequence(1920, 1080, 200), check_extra=False)
    d = decode_capture(capture, DecodeOptions(min_contrast=20 / 255))  # the author's black threshold
    viz = cv2.imread(str(root / "vizualized.png"))
    ref_mask = viz[..., 2] == 128  # decoded pixels carry (x mod 256, y mod 256, 128)
    both = ref_mask & d.valid
    assert both.sum() > 0.8 * ref_mask.sum()
    assert (d.valid & ~ref_mask).sum() < 0.02 * d.valid.sum()
    for channel, position in ((0, d.projector_x), (1, d.projector_y)):
        ours = np.mod(np.floor(position[both]), 256)
        diff = np.mod(ours - viz[..., channel][both] + 128, 256) - 128
        assert np.mean(np.abs(diff) <= 1) > 0.99
