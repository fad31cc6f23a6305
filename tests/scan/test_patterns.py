"""Pattern sequences: exact images (OpenCV's Gray code order), the manifest, and self-decoding."""

from __future__ import annotations

import json

import numpy as np
import pytest

from asbuilt.errors import InputError
from asbuilt.scan.structured_light.capture import Capture
from asbuilt.scan.structured_light.decode import decode_capture
from asbuilt.scan.structured_light.patterns import (
    PatternSequence,
    gray_bits,
    kamino_phase_sequence,
    make_patterns,
    opencv_graycode_sequence,
)


def test_opencv_order_matches_graycodepattern() -> None:
    import cv2

    _ok, reference = cv2.structured_light.GrayCodePattern.create(100, 37).generate()
    seq = opencv_graycode_sequence(100, 37)
    ours = seq.images()
    assert len(ours) == len(reference) + 2  # + white, black
    for i, ref in enumerate(reference):
        np.testing.assert_array_equal(ours[i], np.asarray(ref), err_msg=seq.entries[i].to_dict().__repr__())


def test_gray_code_changes_one_bit_between_neighbours() -> None:
    seq = make_patterns("graycode", 300, 20, axes="x")
    stack = np.stack([seq.image(i)[0] > 0 for i in seq.find("gray", "x")])  # (bits, W)
    assert stack.shape[0] == gray_bits(300) == 9
    changes = (stack[:, 1:] != stack[:, :-1]).sum(axis=0)
    np.testing.assert_array_equal(changes, 1)
    for i in seq.find("gray_inverse", "x"):
        entry = seq.entries[i]
        plain = seq.find("gray", "x")[entry.bit]
        np.testing.assert_array_equal(seq.image(i), 255 - seq.image(plain))


@pytest.mark.parametrize("kind", ["graycode", "graycode+phase"])
def test_patterns_decode_themselves(kind: str) -> None:
    """A 'camera' that sees the pattern images pixel for pixel decodes every projector pixel."""
    w, h = 200, 120
    seq = make_patterns(kind, w, h, phase_steps=4, phase_periods_px=(16.0,))
    capture = Capture(seq, tuple(i.astype(np.uint16) * 200 for i in seq.images()))  # 16-bit, no saturation
    d = decode_capture(capture)
    cols, rows = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    assert d.valid.all()
    # uint8 rounding of the sinusoids: phase error <= (0.5 / 127.5) / sqrt(N / 2) rad -> x P / 2 pi px
    atol = 0.0 if kind == "graycode" else 16.0 / (2 * np.pi) * (0.5 / 127.5) / np.sqrt(2.0) * 3  # k = 3
    np.testing.assert_allclose(d.projector_x, cols, atol=atol + 1e-9)
    np.testing.assert_allclose(d.projector_y, rows, atol=atol + 1e-9)


def test_manifest_round_trip_and_errors(tmp_path) -> None:  # type: ignore[no-untyped-def]
    seq = make_patterns("graycode+phase", 128, 64, phase_steps=5, phase_periods_px=(16.0, 12.0))
    data = json.loads(json.dumps(seq.to_manifest()))
    again = PatternSequence.from_manifest(data)
    assert again == seq
    assert [e["index"] for e in data["images"]] == list(range(len(seq)))
    with pytest.raises(InputError, match="schema"):
        PatternSequence.from_manifest({"schema": "other/1"})
    bad = dict(data, images=[{"role": "gray", "capture": "a.png"}])
    with pytest.raises(InputError, match="images\\[0\\]"):
        PatternSequence.from_manifest(bad)
    with pytest.raises(InputError, match="unknown pattern kind"):
        make_patterns("moire", 64, 64)


def test_grid_and_foreign_layouts() -> None:
    grid = make_patterns("grid", 256, 160, grid_px=16)
    assert [e.role for e in grid.entries] == ["white", "black", "grid"]
    image = grid.image(2)
    assert image[0, 0] == 0 and image[0, 16] == 255 and image[16, 16] == 0
    ox, oy = grid.entries[2].grid_origin
    assert image[oy * 16 + 8, ox * 16 + 8] == 255 and (ox + oy) % 2 == 0  # the anchor dot in a black square
    kam = kamino_phase_sequence(1920, 1080, 200)
    assert len(kam) == 32 and kam.entries[30].role == "white" and kam.entries[31].role == "black"
    assert kam.entries[12].capture == "pat12.png" and kam.entries[12].block_px == 100
