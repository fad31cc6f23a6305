"""Capture folders: the camera frames taken under each pattern, and the capture loop that makes them.

A capture folder holds ``patterns.json`` (the manifest, :mod:`.patterns`) and one image per entry,
named as the entry's ``capture`` field says (``capture_000.png`` ...). :func:`load_capture` checks
it before anything is decoded: a missing, extra, unreadable or differently sized image is an
:class:`~asbuilt.errors.InputError` naming the file and the fix.

:func:`run_capture` shows each pattern and grabs one frame per pattern through two small protocols,
:class:`FrameSource` (a camera) and :class:`PatternDisplay` (a projector); :class:`OpenCVCamera` and
:class:`OpenCVWindowDisplay` are the real ones (a second screen, a USB or network camera) and tests
pass a fake camera that renders the scene under whatever pattern was last shown.
"""

from __future__ import annotations

import json
import logging
import os
import re
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from asbuilt.errors import AsbuiltError, InputError
from asbuilt.scan.structured_light.patterns import PatternSequence

__all__ = [
    "MANIFEST",
    "Capture",
    "FrameSource",
    "OpenCVCamera",
    "OpenCVWindowDisplay",
    "PatternDisplay",
    "load_capture",
    "read_manifest",
    "run_capture",
    "to_gray",
]

log = logging.getLogger(__name__)

MANIFEST = "patterns.json"
_IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".bmp", ".jpg", ".jpeg")


def to_gray(image: np.ndarray) -> np.ndarray:
    """(H, W) grey of an (H, W) or (H, W, 3) BGR image, keeping uint8 / uint16."""
    a = np.asarray(image)
    if a.ndim == 2:
        return a
    if a.ndim == 3 and a.shape[2] == 1:
        return a[..., 0]
    if a.ndim == 3 and a.shape[2] in (3, 4):
        import cv2

        return np.asarray(cv2.cvtColor(np.ascontiguousarray(a[..., :3]), cv2.COLOR_BGR2GRAY))
    raise InputError(f"expected a grey or BGR image, got shape {a.shape}")


@dataclass(frozen=True, slots=True)
class Capture:
    """The frames of one capture, in pattern order.

    Attributes
    ----------
    sequence : PatternSequence
        What each frame shows.
    images : tuple of (H, W) uint8 or uint16
        Grey frames, one per entry of ``sequence``.
    color : (H, W, 3) uint8 or None
        The white-reference frame in colour (BGR), for point colours, when it was colour.
    names : tuple of str
        Where each frame came from (file names), for messages.
    """

    sequence: PatternSequence
    images: tuple[np.ndarray, ...]
    color: np.ndarray | None = None
    names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        images = tuple(np.asarray(i) for i in self.images)
        names = tuple(self.names) or tuple(e.capture for e in self.sequence.entries)
        if len(images) != len(self.sequence):
            raise InputError(f"the capture has {len(images)} images for {len(self.sequence)} patterns",
                             hint="capture exactly one frame per pattern of patterns.json")
        if not images:
            raise InputError("the capture has no images")
        shape = images[0].shape
        for name, image in zip(names, images, strict=True):
            if image.ndim != 2:
                raise InputError(f"{name}: expected a grey frame (H, W), got shape {image.shape}")
            if image.shape != shape:
                raise InputError(f"{name}: size {image.shape[1]}x{image.shape[0]} differs from "
                                 f"{names[0]} ({shape[1]}x{shape[0]})", hint="capture every frame with one camera mode")
            if image.dtype not in (np.uint8, np.uint16):
                raise InputError(f"{name}: expected 8- or 16-bit pixels, got {image.dtype}")
        object.__setattr__(self, "images", images)
        object.__setattr__(self, "names", names)

    @property
    def camera_size(self) -> tuple[int, int]:
        """(width, height) of the frames."""
        h, w = self.images[0].shape
        return (int(w), int(h))

    @property
    def full_scale(self) -> float:
        """The largest pixel value of the frames' type (255 or 65535)."""
        return 65535.0 if self.images[0].dtype == np.uint16 else 255.0

    def image(self, role: str, axis: str | None = None) -> np.ndarray:
        """The first frame with ``role``; :class:`InputError` when the sequence has none."""
        found = self.sequence.find(role, axis)
        if not found:
            raise InputError(f"the capture has no {role} image",
                             hint="use a pattern sequence with white and black references")
        return self.images[found[0]]


def read_manifest(path: str | Path) -> PatternSequence:
    """Read ``patterns.json`` (a file, or the folder holding it)."""
    p = Path(path)
    if p.is_dir():
        p = p / MANIFEST
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        raise InputError(f"{p}: no pattern manifest",
                         hint="copy patterns.json from `asbuilt sl patterns` into the capture folder") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"{p}: cannot read the pattern manifest ({exc})") from None
    return PatternSequence.from_manifest(data, where=str(p))


def _numbered_like(names: Sequence[str]) -> re.Pattern[str] | None:
    """A regex matching file names of the numbered family of ``names`` (``capture_000.png``: ``capture_\\d+.png``)."""
    stems = {re.sub(r"\d+", "#", Path(n).stem) + Path(n).suffix.lower() for n in names}
    if len(stems) != 1:
        return None
    stem = next(iter(stems))
    return re.compile("^" + re.escape(stem).replace("\\#", r"\d+").replace("#", r"\d+") + "$", re.IGNORECASE)


def load_capture(folder: str | Path, sequence: PatternSequence | None = None, *,
                 check_extra: bool = True, workers: int | None = None) -> Capture:
    """Read a capture folder: one frame per pattern, named as the manifest says.

    PNG frames (what ``asbuilt sl capture`` writes) are decoded by OpenCV alone: libpng refuses
    truncated and corrupt files, so the Pillow check of :func:`asbuilt.io.read_image` (a second full
    decode, half the reading time) is not needed for them; other formats go through ``read_image``.

    Parameters
    ----------
    folder : path
        The capture folder.
    sequence : PatternSequence, optional
        The patterns (default: the folder's ``patterns.json``).
    check_extra : bool
        Refuse numbered images of the same family that the manifest does not list (a capture with
        more frames than patterns usually means frames were shifted by one).
    workers : int, optional
        Threads reading images (default: one per CPU; OpenCV's decoders release the GIL).

    Raises
    ------
    InputError
        Missing folder, manifest or image, extra images, unreadable or differently sized images.
    """
    root = Path(folder)
    if not root.is_dir():
        raise InputError(f"capture folder {root} does not exist",
                         hint="give the folder written by `asbuilt sl capture`")
    seq = sequence if sequence is not None else read_manifest(root)
    names = [e.capture for e in seq.entries]
    missing = [n for n in names if not (root / n).is_file()]
    if missing:
        shown = ", ".join(missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
        raise InputError(f"{root}: {len(missing)} of {len(names)} capture images are missing: {shown}",
                         hint="capture one frame per pattern of patterns.json (or fix the names there)")
    if check_extra:
        family = _numbered_like(names)
        if family is not None:
            listed = {n.lower() for n in names}
            extra = sorted(p.name for p in root.iterdir()
                           if family.match(p.name) and p.name.lower() not in listed)
            if extra:
                raise InputError(f"{root}: {len(extra)} image(s) not in the pattern manifest: {', '.join(extra[:5])}",
                                 hint=f"the manifest lists {len(names)} patterns; remove the extra frames or "
                                      "use the manifest the capture was made with")
    white = seq.find("white")[:1]

    def read(i: int) -> tuple[np.ndarray, np.ndarray | None]:
        raw = _read_frame(root / names[i])
        colour = None
        if i in white and raw.ndim == 3 and raw.shape[2] >= 3 and raw.dtype == np.uint8:
            colour = np.ascontiguousarray(raw[..., :3])
        try:
            return to_gray(raw), colour
        except InputError as exc:
            raise InputError(f"{root / names[i]}: {exc.message}") from None

    with ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        results = list(pool.map(read, range(len(names))))
    color = next((c for _, c in results if c is not None), None)
    return Capture(seq, tuple(g for g, _ in results), color, tuple(names))


def _read_frame(path: Path) -> np.ndarray:
    """One frame as stored: (H, W) or (H, W, 3|4) BGR(A), uint8 or uint16."""
    from asbuilt.io import read_image

    return read_image(path, mode="unchanged")


class FrameSource(Protocol):
    """A camera: ``grab()`` returns one frame (H, W) or (H, W, 3) uint8/uint16."""

    def grab(self) -> np.ndarray: ...


class PatternDisplay(Protocol):
    """A projector: ``show(image)`` puts one (H, W) uint8 pattern on screen and returns when it is shown."""

    def show(self, image: np.ndarray) -> None: ...


class OpenCVCamera:
    """A camera opened with ``cv2.VideoCapture`` (an index or a URL), exposure locked where the driver allows.

    Parameters
    ----------
    source : int or str
        Device index (``0``) or stream URL.
    width, height : int, optional
        Requested frame size.
    exposure : float, optional
        Manual exposure value (driver units); auto exposure is switched off either way.
    flush : int
        Frames read and dropped before each grab (drivers buffer a few; the frame must show the new pattern).
    """

    def __init__(self, source: int | str, *, width: int | None = None, height: int | None = None,
                 exposure: float | None = None, flush: int = 2) -> None:
        import cv2

        self._cv2 = cv2
        self._cap = cv2.VideoCapture(source)
        if not self._cap.isOpened():
            raise InputError(f"camera {source!r} cannot be opened",
                             hint="check the index (0, 1, ...) or the URL, and that no other program uses it")
        if width:
            self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, float(width))
        if height:
            self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, float(height))
        # 0.25 is "manual" for V4L2 through OpenCV, 1 for DirectShow/MSMF; either is refused silently elsewhere
        locked = self._cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 0.25) or self._cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1.0)
        if exposure is not None:
            locked = self._cap.set(cv2.CAP_PROP_EXPOSURE, float(exposure)) and locked
        self.exposure_locked = bool(locked)
        if not locked:
            log.warning("camera %r: the driver did not accept an exposure lock; keep the light constant", source)
        self._flush = int(flush)

    def grab(self) -> np.ndarray:
        for _ in range(self._flush):
            self._cap.grab()
        ok, frame = self._cap.read()
        if not ok or frame is None:
            raise InputError("the camera returned no frame", hint="check the cable or stream, then capture again")
        return np.asarray(frame)

    def close(self) -> None:
        self._cap.release()


class OpenCVWindowDisplay:
    """Full-screen patterns in an OpenCV window moved onto the projector's screen.

    ``offset`` is the projector screen's top-left corner on the virtual desktop (e.g. ``(1920, 0)``
    for a projector right of a 1920-pixel monitor). Needs an OpenCV build with a GUI backend (the
    ``-headless`` wheels have none).
    """

    def __init__(self, offset: tuple[int, int] = (0, 0), *, name: str = "asbuilt-sl") -> None:
        import cv2

        self._cv2 = cv2
        self._name = name
        try:
            cv2.namedWindow(name, cv2.WINDOW_NORMAL)
            cv2.moveWindow(name, int(offset[0]), int(offset[1]))
            cv2.setWindowProperty(name, cv2.WND_PROP_FULLSCREEN, cv2.WINDOW_FULLSCREEN)
        except cv2.error as exc:
            raise AsbuiltError("this OpenCV build cannot open windows, so it cannot drive the projector",
                               hint="capture with an OpenCV that has a GUI backend (opencv-contrib-python, in its "
                                    "own environment), or show patterns_dir/pattern_*.png yourself and save one "
                                    f"frame per pattern as the manifest names them ({str(exc).strip()[:80]})"
                               ) from None

    def show(self, image: np.ndarray) -> None:
        self._cv2.imshow(self._name, image)
        self._cv2.waitKey(1)

    def close(self) -> None:
        self._cv2.destroyWindow(self._name)


def run_capture(camera: FrameSource, display: PatternDisplay, sequence: PatternSequence, *,
                patterns: Sequence[np.ndarray] | None = None, settle_s: float = 0.2,
                sleep: Callable[[float], None] = time.sleep,
                progress: Callable[[int, int], None] | None = None) -> Capture:
    """Show each pattern, wait ``settle_s`` for the projector and the camera's exposure, grab one frame.

    Returns the frames as a :class:`Capture` (grey frames; the white frame's colour is kept).
    """
    images = list(patterns) if patterns is not None else sequence.images()
    if len(images) != len(sequence):
        raise InputError(f"{len(images)} pattern images for a sequence of {len(sequence)}")
    frames: list[np.ndarray] = []
    color = None
    white = sequence.find("white")
    first_shape: tuple[int, ...] | None = None
    for i, pattern in enumerate(images):
        display.show(pattern)
        if settle_s > 0:
            sleep(settle_s)
        frame = np.asarray(camera.grab())
        if first_shape is None:
            first_shape = frame.shape[:2]
        elif frame.shape[:2] != first_shape:
            raise InputError(f"frame {i} is {frame.shape[1]}x{frame.shape[0]}, the first was "
                             f"{first_shape[1]}x{first_shape[0]}", hint="fix the camera mode before capturing")
        if i in white[:1] and frame.ndim == 3:
            color = np.ascontiguousarray(frame[..., :3])
        frames.append(to_gray(frame))
        if progress is not None:
            progress(i + 1, len(images))
    return Capture(sequence, tuple(frames), color)


def capture_files(capture: Capture) -> dict[str, Any]:
    """``{file name: (H, W[, 3]) image}`` to write a capture folder (the white frame in colour when known)."""
    white = capture.sequence.find("white")
    out: dict[str, Any] = {}
    for i, (entry, image) in enumerate(zip(capture.sequence.entries, capture.images, strict=True)):
        out[entry.capture] = capture.color if (i in white[:1] and capture.color is not None) else image
    return out
