"""Images: OpenCV conventions, EXIF orientation honoured, 16-bit kept, every failure an InputError."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image, ImageOps

from asbuilt.errors import InputError, InvalidValueError
from asbuilt.io import read_image, write_image

Writer = Callable[[str, bytes], Path]


def _pattern(rng: np.random.Generator, h: int = 24, w: int = 40) -> np.ndarray:
    """A BGR image that has no symmetry, with a bright red block in the top-left corner."""
    image = rng.integers(0, 256, (h, w, 3)).astype(np.uint8)
    image[:6, :6] = (0, 0, 255)
    return image


def _smooth(h: int = 48, w: int = 64) -> np.ndarray:
    """A smooth BGR gradient (what lossy codecs are made for)."""
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([x * 255 // (w - 1), y * 255 // (h - 1), (x + y) * 255 // (w + h - 2)], axis=-1).astype(np.uint8)


@pytest.mark.parametrize("ext", ["png", "bmp", "tiff", "webp"])
def test_lossless_round_trip(tmp_path: Path, rng: np.random.Generator, ext: str) -> None:
    image = _pattern(rng)
    path = tmp_path / f"img.{ext}"
    if ext == "webp":
        write_image(path, _smooth(), jpeg_quality=100)  # WebP quality 100 is still lossy: checked loosely
        assert np.abs(read_image(path).astype(int) - _smooth()).mean() < 3.0
        return
    write_image(path, image)
    np.testing.assert_array_equal(read_image(path), image)


def test_jpeg_round_trip_is_close(tmp_path: Path, rng: np.random.Generator) -> None:
    image = _smooth()
    write_image(tmp_path / "img.jpg", image, jpeg_quality=98)
    back = read_image(tmp_path / "img.jpg")
    assert back.shape == image.shape and back.dtype == np.uint8
    assert np.abs(back.astype(int) - image).mean() < 3.0


def test_gray_and_sixteen_bit_depth(tmp_path: Path, rng: np.random.Generator) -> None:
    depth = rng.integers(0, 65536, (30, 20)).astype(np.uint16)
    write_image(tmp_path / "depth.png", depth)
    back = read_image(tmp_path / "depth.png", mode="unchanged")
    assert back.dtype == np.uint16
    np.testing.assert_array_equal(back, depth)
    color = _pattern(rng)
    write_image(tmp_path / "c.png", color)
    np.testing.assert_array_equal(read_image(tmp_path / "c.png", mode="gray"), cv2.cvtColor(color, cv2.COLOR_BGR2GRAY))
    # colour mode of a 16-bit grey image: 3 channels of 8 bits, as OpenCV gives it
    assert read_image(tmp_path / "depth.png").shape == (30, 20, 3)


def test_alpha_kept_in_unchanged_mode(tmp_path: Path, rng: np.random.Generator) -> None:
    bgra = rng.integers(0, 256, (10, 12, 4)).astype(np.uint8)
    write_image(tmp_path / "a.png", bgra)
    np.testing.assert_array_equal(read_image(tmp_path / "a.png", mode="unchanged"), bgra)
    np.testing.assert_array_equal(read_image(tmp_path / "a.png"), bgra[:, :, :3])


def test_bool_mask_written_as_0_255(tmp_path: Path) -> None:
    mask = np.zeros((5, 6), bool)
    mask[1:3, 2:5] = True
    write_image(tmp_path / "m.png", mask)
    np.testing.assert_array_equal(read_image(tmp_path / "m.png", mode="unchanged"), mask.astype(np.uint8) * 255)


@pytest.mark.parametrize("orientation", range(1, 9))
def test_exif_orientation_matches_pillow(tmp_path: Path, rng: np.random.Generator, orientation: int) -> None:
    rgb = _pattern(rng)[:, :, ::-1]
    exif = Image.Exif()
    exif[0x0112] = orientation
    path = tmp_path / "o.png"
    Image.fromarray(np.ascontiguousarray(rgb)).save(path, exif=exif)
    expected = np.asarray(ImageOps.exif_transpose(Image.open(path)))[:, :, ::-1]
    np.testing.assert_array_equal(read_image(path), expected)
    np.testing.assert_array_equal(read_image(path, mode="unchanged"), expected)


def test_exif_orientation_6_jpeg_comes_out_upright(tmp_path: Path, rng: np.random.Generator) -> None:
    """A phone photo stored landscape with tag 6 ('rotate 90 degrees clockwise to view')."""
    stored = cv2.GaussianBlur(_pattern(rng, 48, 80), (3, 3), 0)
    stored[:12, :12] = (0, 0, 255)  # red block at the stored top-left
    exif = Image.Exif()
    exif[0x0112] = 6
    path = tmp_path / "phone.jpg"
    Image.fromarray(np.ascontiguousarray(stored[:, :, ::-1])).save(path, exif=exif, quality=95)
    upright = read_image(path)
    assert upright.shape == (80, 48, 3)
    # rotating clockwise moves the stored top-left corner to the top-right
    assert upright[:10, -10:, 2].mean() > 200 and upright[:10, -10:, :2].mean() < 60
    expected = np.asarray(ImageOps.exif_transpose(Image.open(path)))[:, :, ::-1]
    assert np.abs(upright.astype(int) - expected).mean() < 2.0


# --------------------------------------------------------------------------------------------- errors


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such file"):
        read_image(tmp_path / "nope.png")


@pytest.mark.parametrize("ext", ["png", "jpg"])
def test_empty_truncated_corrupt(tmp_path: Path, rng: np.random.Generator, write_bytes: Writer, ext: str) -> None:
    write_image(tmp_path / f"good.{ext}", _pattern(rng, 64, 64))
    good = (tmp_path / f"good.{ext}").read_bytes()
    cases = {
        f"empty.{ext}": b"",
        f"truncated.{ext}": good[: len(good) // 2],
        f"corrupt.{ext}": good[:16] + bytes(rng.integers(0, 256, 400).astype(np.uint8)),
    }
    for name, data in cases.items():
        path = write_bytes(name, data)
        with pytest.raises(InputError) as info:
            read_image(path)
        assert name in str(info.value)


def test_wrong_format(write_bytes: Writer) -> None:
    path = write_bytes("cloud.png", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n")
    with pytest.raises(InputError, match=r"cloud\.png: not an image"):
        read_image(path)


def test_floating_point_tiff_is_named_as_such(tmp_path: Path, rng: np.random.Generator) -> None:
    """A 32-bit float TIFF (a depth or a processed photo) is an image, only not one photos are read from: the
    message says so rather than "OpenCV cannot decode"; read as it is, it decodes."""
    from PIL import Image

    path = tmp_path / "float.tif"
    Image.fromarray(rng.random((20, 30)).astype(np.float32), mode="F").save(path)
    with pytest.raises(InputError, match=r"float\.tif: a 32-bit floating-point TIFF image") as info:
        read_image(path)
    assert "8- or 16-bit" in (info.value.hint or "")
    assert read_image(path, mode="unchanged").dtype == np.float32


def test_a_folder_is_no_image(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="is a folder, expected an image file"):
        read_image(tmp_path)


def test_unknown_extension_lists_supported(write_bytes: Writer, png_bytes: bytes) -> None:
    with pytest.raises(InputError, match="not a supported image format") as info:
        read_image(write_bytes("pic.gif", png_bytes))
    assert ".png" in str(info.value) and ".jpg" in str(info.value)


def test_write_rejects_bad_arrays(tmp_path: Path) -> None:
    with pytest.raises(InvalidValueError, match="uint8 or uint16"):
        write_image(tmp_path / "f.png", np.zeros((4, 4), np.float32))
    with pytest.raises(InvalidValueError, match="16-bit"):
        write_image(tmp_path / "f.jpg", np.zeros((4, 4), np.uint16))
    with pytest.raises(InvalidValueError, match="shape"):
        write_image(tmp_path / "f.png", np.zeros((4, 4, 2), np.uint8))
    with pytest.raises(InvalidValueError, match="mode"):
        read_image(tmp_path / "f.png", mode="rgb")  # type: ignore[arg-type]
    assert list(tmp_path.iterdir()) == []
