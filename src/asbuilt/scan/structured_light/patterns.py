"""Projector pattern sequences and their manifest (``patterns.json``).

A :class:`PatternSequence` says, for every image the projector shows, what it encodes: a white or
black reference, one bit of a Gray code (or its inverse) along an axis, one shift of a sinusoid of a
given period, or the static grid of the source method. Decoding reads the same description, so a
capture folder only needs its images named as the manifest says; foreign layouts (OpenCV's
``GrayCodePattern`` order, kamino410's 3-step phase shifting) are described by the same entries
(:func:`opencv_graycode_sequence`, :func:`kamino_phase_sequence`).

Conventions. Projector pixels (x, y) = (column, row), origin at the centre of the top-left pixel.
A Gray code encodes the *block index* ``floor(x / block_px)``, most significant bit first; ``bit``
0 is the most significant of ``bits``. A sinusoid shows ``0.5 + 0.5 cos(2 pi x / period_px +
shift_rad)`` at column x (rows for axis ``"y"``); the decoded phase is therefore ``2 pi x / period_px``
modulo ``2 pi``. The static grid is a checkerboard of ``grid_px`` squares whose top-left square is
black, with a white dot in the black square at ``grid_origin`` that anchors the indexing.

manifest schema ``asbuilt.sl.patterns/1``::

    {"schema": "asbuilt.sl.patterns/1", "kind": "graycode+phase",
     "projector": {"width": 1280, "height": 800},
     "images": [{"index": 0, "pattern": "pattern_000.png", "capture": "capture_000.png",
                 "role": "white"}, {"role": "gray", "axis": "x", "bit": 0, "bits": 11, "block_px": 1}, ...]}
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from asbuilt.errors import InputError, InvalidValueError

__all__ = [
    "PATTERNS_SCHEMA",
    "PATTERN_KINDS",
    "PatternEntry",
    "PatternSequence",
    "gray_bits",
    "kamino_phase_sequence",
    "make_patterns",
    "opencv_graycode_sequence",
]

PATTERNS_SCHEMA = "asbuilt.sl.patterns/1"
PATTERN_KINDS = ("graycode", "graycode+phase", "grid")
Role = Literal["white", "black", "gray", "gray_inverse", "phase", "grid"]
_ROLES = ("white", "black", "gray", "gray_inverse", "phase", "grid")
Axis = Literal["x", "y"]


def gray_bits(count: int) -> int:
    """Number of bits of a Gray code that numbers ``count`` blocks (at least 1)."""
    return max(1, math.ceil(math.log2(max(int(count), 2))))


@dataclass(frozen=True, slots=True)
class PatternEntry:
    """One projected image and what it encodes.

    Attributes
    ----------
    role : {"white", "black", "gray", "gray_inverse", "phase", "grid"}
    pattern : str
        File name of the pattern image (in the patterns folder).
    capture : str
        File name of the camera frame taken under this pattern (in a capture folder).
    axis : {"x", "y"} or None
        Projector axis the entry encodes (columns for ``"x"``).
    bit, bits : int
        Gray code: bit index (0 = most significant) and the code length.
    block_px : int
        Gray code: width of one code block in projector pixels.
    period_px : float
        Phase shift: period of the sinusoid in projector pixels.
    shift_rad : float
        Phase shift: the shift added to ``2 pi x / period_px``.
    grid_px : int
        Static grid: square size in projector pixels.
    grid_origin : (int, int)
        Static grid: (column, row) of the black square holding the anchor dot.
    """

    role: Role
    pattern: str
    capture: str
    axis: Axis | None = None
    bit: int = 0
    bits: int = 0
    block_px: int = 1
    period_px: float = 0.0
    shift_rad: float = 0.0
    grid_px: int = 0
    grid_origin: tuple[int, int] = (0, 0)

    def __post_init__(self) -> None:
        if self.role not in _ROLES:
            raise InvalidValueError(f"PatternEntry.role: expected one of {_ROLES}, got {self.role!r}")
        if self.role in ("gray", "gray_inverse", "phase") and self.axis not in ("x", "y"):
            raise InvalidValueError(f"PatternEntry.axis: a {self.role} image needs axis 'x' or 'y', got {self.axis!r}")
        if self.role in ("gray", "gray_inverse") and not (0 <= self.bit < self.bits and self.block_px >= 1):
            raise InvalidValueError(f"PatternEntry: Gray bit {self.bit} of {self.bits} with block {self.block_px} px")
        if self.role == "phase" and not (math.isfinite(self.period_px) and self.period_px >= 2.0):
            raise InvalidValueError(f"PatternEntry.period_px: must be >= 2 px, got {self.period_px}")
        if self.role == "grid" and self.grid_px < 4:
            raise InvalidValueError(f"PatternEntry.grid_px: must be >= 4 px, got {self.grid_px}")

    def to_dict(self) -> dict[str, Any]:
        """JSON form (only the fields the role uses)."""
        d: dict[str, Any] = {"pattern": self.pattern, "capture": self.capture, "role": self.role}
        if self.role in ("gray", "gray_inverse"):
            d.update(axis=self.axis, bit=self.bit, bits=self.bits, block_px=self.block_px)
        elif self.role == "phase":
            d.update(axis=self.axis, period_px=self.period_px, shift_rad=self.shift_rad)
        elif self.role == "grid":
            d.update(grid_px=self.grid_px, grid_origin=list(self.grid_origin))
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "entry") -> PatternEntry:
        try:
            origin = data.get("grid_origin", (0, 0))
            return cls(role=data["role"], pattern=str(data.get("pattern", "")), capture=str(data["capture"]),
                       axis=data.get("axis"), bit=int(data.get("bit", 0)), bits=int(data.get("bits", 0)),
                       block_px=int(data.get("block_px", 1)), period_px=float(data.get("period_px", 0.0)),
                       shift_rad=float(data.get("shift_rad", 0.0)), grid_px=int(data.get("grid_px", 0)),
                       grid_origin=(int(origin[0]), int(origin[1])))
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise InputError(f"{where}: not a valid pattern entry ({type(exc).__name__}: {exc})",
                             hint="regenerate the manifest with `asbuilt sl patterns`") from None


@dataclass(frozen=True, slots=True)
class PatternSequence:
    """The images a projector shows, in order, with what each encodes.

    Attributes
    ----------
    width, height : int
        Projector resolution in pixels.
    kind : str
        ``"graycode"``, ``"graycode+phase"``, ``"grid"`` or a foreign layout's name.
    entries : tuple of PatternEntry
    """

    width: int
    height: int
    kind: str
    entries: tuple[PatternEntry, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if int(self.width) < 2 or int(self.height) < 2:
            raise InvalidValueError(f"PatternSequence: projector size must be at least 2x2, "
                                    f"got {self.width}x{self.height}")
        object.__setattr__(self, "entries", tuple(self.entries))
        captures = [e.capture for e in self.entries]
        if len(set(captures)) != len(captures):
            raise InvalidValueError("PatternSequence: two entries share a capture file name")

    def __len__(self) -> int:
        return len(self.entries)

    @property
    def size(self) -> tuple[int, int]:
        return (int(self.width), int(self.height))

    def find(self, role: str, axis: str | None = None) -> list[int]:
        """Indices of the entries with ``role`` (and ``axis``), in sequence order."""
        return [i for i, e in enumerate(self.entries) if e.role == role and (axis is None or e.axis == axis)]

    @property
    def axes(self) -> tuple[str, ...]:
        """Axes encoded by Gray code or phase images."""
        return tuple(a for a in ("x", "y") if any(e.axis == a for e in self.entries))

    def image(self, index: int) -> np.ndarray:
        """The pattern image of entry ``index``: (height, width) uint8."""
        return render_entry(self.entries[index], self.width, self.height)

    def images(self) -> list[np.ndarray]:
        return [self.image(i) for i in range(len(self.entries))]

    def to_manifest(self) -> dict[str, Any]:
        """The ``patterns.json`` content."""
        return {"schema": PATTERNS_SCHEMA, "kind": self.kind,
                "projector": {"width": int(self.width), "height": int(self.height)},
                "images": [{"index": i, **e.to_dict()} for i, e in enumerate(self.entries)]}

    @classmethod
    def from_manifest(cls, data: Any, where: str = "patterns.json") -> PatternSequence:
        """Inverse of :meth:`to_manifest`; a malformed manifest is an :class:`InputError` naming ``where``."""
        if not isinstance(data, Mapping) or data.get("schema") != PATTERNS_SCHEMA:
            found = data.get("schema") if isinstance(data, Mapping) else type(data).__name__
            raise InputError(f"{where}: not an asbuilt pattern manifest (schema {found!r}, "
                             f"expected {PATTERNS_SCHEMA!r})",
                             hint="write one with `asbuilt sl patterns`")
        try:
            projector = data["projector"]
            width, height = int(projector["width"]), int(projector["height"])
            images = list(data["images"])
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{where}: missing projector size or image list ({exc})") from None
        entries = tuple(PatternEntry.from_dict(d, f"{where} images[{i}]") for i, d in enumerate(images))
        try:
            return cls(width, height, str(data.get("kind", "custom")), entries)
        except InvalidValueError as exc:
            raise InputError(f"{where}: {exc.message}") from None

    def with_capture_names(self, template: str) -> PatternSequence:
        """The same sequence with capture files named ``template.format(index)``, e.g. ``"pat{:02d}.png"``."""
        return replace(self, entries=tuple(replace(e, capture=template.format(i)) for i, e in enumerate(self.entries)))


def _coordinate(axis: str | None, width: int, height: int) -> np.ndarray:
    """(H, W) int64 projector column (axis x) or row (axis y) of every pattern pixel."""
    if axis == "x":
        return np.broadcast_to(np.arange(width, dtype=np.int64)[None, :], (height, width))
    return np.broadcast_to(np.arange(height, dtype=np.int64)[:, None], (height, width))


def render_entry(entry: PatternEntry, width: int, height: int) -> np.ndarray:
    """Draw one pattern image, (height, width) uint8 (0 or 255, or 0..255 for sinusoids)."""
    if entry.role == "white":
        return np.full((height, width), 255, np.uint8)
    if entry.role == "black":
        return np.zeros((height, width), np.uint8)
    if entry.role in ("gray", "gray_inverse"):
        block = _coordinate(entry.axis, width, height) // entry.block_px
        gray = block ^ (block >> 1)
        on = ((gray >> (entry.bits - 1 - entry.bit)) & 1).astype(bool)
        if entry.role == "gray_inverse":
            on = ~on
        return np.where(on, 255, 0).astype(np.uint8)
    if entry.role == "phase":
        x = _coordinate(entry.axis, width, height).astype(np.float64)
        value = 0.5 + 0.5 * np.cos(2.0 * np.pi * x / entry.period_px + entry.shift_rad)
        return np.rint(255.0 * value).astype(np.uint8)
    # static grid: checkerboard, top-left square black, a white dot in the anchor's black square
    s = entry.grid_px
    cols = np.arange(width) // s
    rows = np.arange(height) // s
    white = ((cols[None, :] + rows[:, None]) % 2) == 1
    image = np.where(white, 255, 0).astype(np.uint8)
    ox, oy = entry.grid_origin
    r = max(1, s // 6)
    cx, cy = ox * s + s // 2, oy * s + s // 2
    image[max(0, cy - r):cy + r, max(0, cx - r):cx + r] = 255
    return image


def _phase_entries(axis: str, period_px: float, steps: int, start: int) -> list[PatternEntry]:
    return [PatternEntry("phase", f"pattern_{start + k:03d}.png", f"capture_{start + k:03d}.png", axis=axis,  # type: ignore[arg-type]
                         period_px=float(period_px), shift_rad=2.0 * np.pi * k / steps) for k in range(steps)]


def make_patterns(
    kind: str,
    width: int,
    height: int,
    *,
    axes: str = "xy",
    phase_steps: int = 8,
    phase_periods_px: Sequence[float] = (16.0,),
    grid_px: int | None = None,
) -> PatternSequence:
    """The pattern sequence of ``kind`` for a ``width`` x ``height`` projector.

    Parameters
    ----------
    kind : {"graycode", "graycode+phase", "grid"}
        ``graycode``: white, black, then for each axis every Gray bit followed by its inverse
        (full resolution: one block per projector pixel). ``graycode+phase``: the same, then for each
        axis and period ``phase_steps`` sinusoids shifted by ``2 pi k / phase_steps``; the Gray code
        unwraps the phase. ``grid``: white, black and the source's single static grid.
    axes : {"xy", "x", "y"}
        Projector axes to encode: columns (``x``, enough for ray–plane triangulation), rows, or both
        (needed for projector calibration and ray–ray triangulation).
    phase_steps : int
        Shifts per sinusoid (>= 3). More steps average noise and cancel more harmonics of a
        projector's gamma: N steps are blind to harmonics below N - 1.
    phase_periods_px : sequence of float
        Sinusoid periods in projector pixels (each >= 4).
    grid_px : int, optional
        Grid square size (default: the projector width / 32, at least 8 px).
    """
    w, h = int(width), int(height)
    if kind not in PATTERN_KINDS:
        raise InputError(f"unknown pattern kind {kind!r}", hint=f"use one of: {', '.join(PATTERN_KINDS)}")
    if w < 8 or h < 8:
        raise InputError(f"projector size {w}x{h} is too small (at least 8x8)")
    if axes not in ("xy", "x", "y"):
        raise InputError(f"axes {axes!r}: expected 'xy', 'x' or 'y'")
    entries: list[PatternEntry] = []

    def add(role: Role, **kw: Any) -> None:
        i = len(entries)
        entries.append(PatternEntry(role, f"pattern_{i:03d}.png", f"capture_{i:03d}.png", **kw))

    add("white")
    add("black")
    if kind == "grid":
        s = int(grid_px) if grid_px is not None else max(8, w // 32)
        if s < 4 or s * 3 > min(w, h):
            raise InputError(f"grid square {s} px does not fit a {w}x{h} projector three times")
        ox, oy = (w // s) // 2, (h // s) // 2
        add("grid", grid_px=s, grid_origin=(ox - (ox + oy) % 2, oy))  # the anchor square is black
        return PatternSequence(w, h, kind, tuple(entries))
    for axis in axes:
        n = w if axis == "x" else h
        bits = gray_bits(n)
        for bit in range(bits):
            add("gray", axis=axis, bit=bit, bits=bits, block_px=1)
            add("gray_inverse", axis=axis, bit=bit, bits=bits, block_px=1)
    if kind == "graycode+phase":
        if int(phase_steps) < 3:
            raise InputError(f"phase_steps: need at least 3 shifts, got {phase_steps}")
        periods = [float(p) for p in phase_periods_px]
        if not periods or min(periods) < 4.0:
            raise InputError(f"phase periods {periods}: each must be >= 4 projector pixels")
        for axis in axes:
            for period in periods:
                entries += _phase_entries(axis, period, int(phase_steps), len(entries))
    return PatternSequence(w, h, kind, tuple(entries))


def opencv_graycode_sequence(width: int, height: int, *, block_px: int = 1, capture: str = "graycode_{:02d}.png",
                             references: bool = True) -> PatternSequence:
    """The order of OpenCV's ``structured_light.GrayCodePattern(width, height).generate()``, then white, black.

    OpenCV shows, for columns then rows, every Gray bit from the most significant, each followed by
    its inverse; the procam-calibration tools append a white and a black frame. ``block_px`` > 1
    describes patterns drawn at ``width x height`` blocks of ``block_px`` projector pixels each.
    """
    entries: list[PatternEntry] = []
    for axis, n in (("x", width), ("y", height)):
        bits = gray_bits(n)
        for bit in range(bits):
            for role in ("gray", "gray_inverse"):
                i = len(entries)
                entries.append(PatternEntry(role, f"pattern_{i:03d}.png", capture.format(i), axis=axis,  # type: ignore[arg-type]
                                            bit=bit, bits=bits, block_px=block_px))
    if references:
        for role in ("white", "black"):
            i = len(entries)
            entries.append(PatternEntry(role, f"pattern_{i:03d}.png", capture.format(i)))  # type: ignore[arg-type]
    return PatternSequence(width * block_px, height * block_px, "opencv-graycode", tuple(entries))


def kamino_phase_sequence(display_width: int, display_height: int, step_px: int, *,
                          capture: str = "pat{:02d}.png") -> PatternSequence:
    """The layout of kamino410/phase-shifting (``phase_shifting.py gen``): 3-step phase shift at periods
    ``step/3`` and ``step/2`` for x then y, OpenCV Gray code of ``step/2`` blocks, white, black."""
    entries: list[PatternEntry] = []

    def add(entry: PatternEntry) -> None:
        entries.append(replace(entry, pattern=f"pattern_{len(entries):03d}.png", capture=capture.format(len(entries))))

    for axis in ("x", "y"):
        for period in (step_px / 3.0, step_px / 2.0):
            for phs in (1, 2, 3):
                add(PatternEntry("phase", "", "", axis=axis, period_px=period,
                                 shift_rad=np.pi * (phs - 2) * 2.0 / 3.0))
    block = step_px // 2
    gray = opencv_graycode_sequence((display_width - 1) // block + 1, (display_height - 1) // block + 1,
                                    block_px=block, references=True)
    for e in gray.entries:
        add(e)
    return PatternSequence(display_width, display_height, "kamino-phase-shift", tuple(entries))
