"""Reading and writing images (PNG, JPEG, TIFF, BMP, WebP) as OpenCV-style numpy arrays.

Arrays follow OpenCV's conventions: ``(H, W, 3)`` uint8 in **BGR** order for colour, ``(H, W)`` for
grey, pixel (x, y) = (column, row) with the origin at the centre of the top-left pixel.

The EXIF orientation tag of a photo is honoured in every mode, explicitly: the pixels are decoded
without rotation and then turned as the tag says, so a portrait photo taken with a phone held upright
comes out upright whichever decoder flag is used. Pillow checks the file first (it notices truncated
and corrupt data that OpenCV's decoders would silently fill with grey); OpenCV decodes the pixels
(it keeps 16-bit colour, which Pillow reduces to 8 bits).
"""

from __future__ import annotations

import io
import logging
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InputError, InvalidValueError
from asbuilt.io._files import PathLike, engine_errors, format_of, input_file, output_file, short, write_errors
from asbuilt.io.atomic import atomic_write_bytes

__all__ = ["IMAGE_READ_FORMATS", "IMAGE_WRITE_FORMATS", "read_image", "write_image"]

logger = logging.getLogger(__name__)

IMAGE_READ_FORMATS: tuple[str, ...] = ("png", "jpg", "jpeg", "tif", "tiff", "bmp", "webp")
"""Extensions :func:`read_image` accepts (without the dot)."""

IMAGE_WRITE_FORMATS: tuple[str, ...] = ("png", "jpg", "jpeg", "tif", "tiff", "bmp", "webp")
"""Extensions :func:`write_image` writes (16-bit only to PNG and TIFF)."""

_SIXTEEN_BIT_FORMATS = frozenset({"png", "tif", "tiff"})
_EXIF_ORIENTATION = 0x0112

ImageMode = Literal["color", "gray", "unchanged"]


def _apply_orientation(pixels: np.ndarray, orientation: int) -> np.ndarray:
    """Turn ``pixels`` ``(H, W[, C])`` as EXIF orientation ``orientation`` (1..8) asks (as Pillow does)."""
    if orientation == 2:
        out = pixels[:, ::-1]
    elif orientation == 3:
        out = pixels[::-1, ::-1]
    elif orientation == 4:
        out = pixels[::-1]
    elif orientation == 5:
        out = np.swapaxes(pixels, 0, 1)
    elif orientation == 6:
        out = np.rot90(pixels, -1)
    elif orientation == 7:
        out = np.swapaxes(np.rot90(pixels, 2), 0, 1)
    elif orientation == 8:
        out = np.rot90(pixels, 1)
    else:
        out = pixels
    return np.ascontiguousarray(out)


def read_image(path: PathLike, *, mode: ImageMode = "color") -> np.ndarray:
    """Read an image file into a numpy array, upright as its EXIF orientation tag says.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.png``, ``.jpg``/``.jpeg``, ``.tif``/``.tiff``, ``.bmp`` or ``.webp`` file.
    mode : {"color", "gray", "unchanged"}
        ``"color"``: ``(H, W, 3)`` uint8 BGR (16-bit images are reduced to 8 bits, grey is
        replicated, alpha is dropped). ``"gray"``: ``(H, W)`` uint8 (luma 0.299 R + 0.587 G + 0.114 B).
        ``"unchanged"``: depth and channels as stored, e.g. ``(H, W)`` uint16 for a 16-bit depth PNG,
        ``(H, W, 4)`` uint8 BGRA for a PNG with alpha.

    Returns
    -------
    np.ndarray
        ``(H, W, 3)`` uint8, ``(H, W)`` uint8, or as stored (see ``mode``); C-contiguous, writable.

    Raises
    ------
    InputError
        The file is missing, empty, truncated, corrupt, not an image, or of an unsupported extension.
    """
    if mode not in ("color", "gray", "unchanged"):
        raise InvalidValueError(f"read_image: mode must be 'color', 'gray' or 'unchanged', got {mode!r}")
    p = input_file(path, "image")
    format_of(p, None, IMAGE_READ_FORMATS, "image")
    data = p.read_bytes()
    if data.startswith(_PNG_SIGNATURE) and b"eXIf" not in data:
        return _decode_png(p, data, mode)

    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(data)) as im:
            kind, pixel_mode = im.format, im.mode
            orientation = int(im.getexif().get(_EXIF_ORIENTATION, 1) or 1)
            im.load()  # decodes everything: raises on truncated or corrupt data
    except UnidentifiedImageError:
        raise InputError(
            f"{p.name}: not an image file (its content is not PNG, JPEG, TIFF, BMP or WebP)",
            hint="check that the file is an image and not renamed from another format",
        ) from None
    except Exception as exc:
        logger.debug("Pillow failed on %s", p, exc_info=True)
        raise InputError(
            f"{p.name}: the image is truncated or corrupt ({short(exc)})",
            hint="copy or export the image again",
        ) from None

    if mode != "unchanged" and pixel_mode in _WIDE_PIXEL_MODES:
        # OpenCV's colour and grey decoders refuse these (with a warning of their own on stderr)
        raise InputError(f"{p.name}: a {_WIDE_PIXEL_MODES[pixel_mode]} {kind} image; photos are read as 8- or "
                         "16-bit integers", hint="save it as an 8- or 16-bit PNG or TIFF")
    pixels = _opencv_decode(p, data, mode)
    if pixels is None:
        raise InputError(f"{p.name}: OpenCV cannot decode this {kind} image", hint="convert it to PNG")
    if orientation != 1:
        logger.debug("%s: applying EXIF orientation %d", p.name, orientation)
    return _apply_orientation(pixels, orientation)


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: Pillow's modes of 32-bit pixels, which OpenCV decodes as they are but not to colour or grey
_WIDE_PIXEL_MODES = {"F": "32-bit floating-point", "I": "32-bit integer"}


def _decode_png(p: Path, data: bytes, mode: ImageMode) -> np.ndarray:
    """A PNG without EXIF (no orientation to apply), decoded once by OpenCV's libpng.

    Pillow's check-decode is skipped for these: libpng itself rejects truncated and corrupt data
    (CRC and zlib errors), and decoding once halves the time of reading a structured-light capture.
    """
    pixels = _opencv_decode(p, data, mode)
    if pixels is None:
        raise InputError(f"{p.name}: the image is truncated or corrupt (libpng could not decode it)",
                         hint="copy or export the image again")
    return np.ascontiguousarray(pixels)


def _opencv_decode(p: Path, data: bytes, mode: ImageMode) -> np.ndarray | None:
    """The file's bytes decoded by OpenCV in ``mode`` (EXIF orientation not applied); None if it cannot."""
    import cv2

    # Grey is converted here with cvtColor, not by the decoder: libpng's and libjpeg's own grey
    # conversions differ from OpenCV's luma by up to 1 level, and differently per format.
    flags = (cv2.IMREAD_UNCHANGED if mode == "unchanged" else cv2.IMREAD_COLOR) | cv2.IMREAD_IGNORE_ORIENTATION
    with engine_errors(p, "image"):
        pixels = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
        if pixels is not None and mode == "gray":
            pixels = cv2.cvtColor(pixels, cv2.COLOR_BGR2GRAY)
    return pixels


def write_image(path: PathLike, image: npt.ArrayLike, *, jpeg_quality: int = 95) -> None:
    """Write an OpenCV-style array to an image file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Target file; its extension picks the format (see :data:`IMAGE_WRITE_FORMATS`).
    image : (H, W), (H, W, 1), (H, W, 3) or (H, W, 4) uint8 or uint16, or (H, W) bool
        Pixels in BGR(A) order. uint16 only for PNG and TIFF. A bool mask is written as 0 / 255.
    jpeg_quality : int
        JPEG and WebP quality, 1..100.

    Raises
    ------
    InvalidValueError
        Wrong shape or dtype for the format.
    InputError
        Unsupported extension, missing folder, or the write failed (the target is then untouched).
    """
    p = output_file(path)
    fmt = format_of(p, None, IMAGE_WRITE_FORMATS, "image")
    array = np.asarray(image)
    if array.dtype == np.bool_:
        array = array.astype(np.uint8) * np.uint8(255)
    if array.ndim == 3 and array.shape[2] == 1:
        array = array[:, :, 0]
    if array.ndim not in (2, 3) or (array.ndim == 3 and array.shape[2] not in (3, 4)) or 0 in array.shape:
        raise InvalidValueError(
            f"write_image: expected shape (H, W), (H, W, 3) or (H, W, 4) with H, W > 0, got {array.shape}"
        )
    if array.dtype not in (np.uint8, np.uint16):
        raise InvalidValueError(
            f"write_image: expected uint8 or uint16 pixels, got {array.dtype}",
            hint="scale and convert first, e.g. np.clip(x * 255, 0, 255).astype(np.uint8)",
        )
    if array.dtype == np.uint16 and fmt not in _SIXTEEN_BIT_FORMATS:
        raise InvalidValueError(f"write_image: {fmt.upper()} cannot hold 16-bit pixels; use .png or .tiff")
    if not 1 <= int(jpeg_quality) <= 100:
        raise InvalidValueError(f"write_image: jpeg_quality must lie in 1..100, got {jpeg_quality}")

    import cv2

    params: list[int] = []
    if fmt in ("jpg", "jpeg"):
        params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)]
    elif fmt == "webp":
        params = [cv2.IMWRITE_WEBP_QUALITY, int(jpeg_quality)]
    with write_errors(p, "image"):
        ok, encoded = cv2.imencode("." + fmt, np.ascontiguousarray(array), params)
        if not ok:
            raise InputError(f"{p.name}: OpenCV could not encode the image as {fmt.upper()}")
        atomic_write_bytes(p, encoded.tobytes())
