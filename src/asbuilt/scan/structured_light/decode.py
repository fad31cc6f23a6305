"""Decoding a capture: camera pixel -> projector pixel (sub-pixel with phase shift), with quality masks.

Steps, per camera pixel:

1. **Validity.** ``contrast = white - black``. Below ``min_contrast`` (a fraction of full scale) the
   projector does not reach the pixel: *shadow* (occluded, facing away, outside the projector's
   frustum, or black material). A white frame at full scale is *saturated*: the pattern is clipped there.
2. **Gray code.** A bit is ``pattern > inverse`` (or ``pattern > (white + black) / 2`` without
   inverses); its margin ``|pattern - inverse| / contrast`` says how sure it is. Gray -> binary is a
   running XOR from the most significant bit. At a stripe edge exactly one Gray bit is uncertain,
   which moves the code by one block at most, so only pixels with two or more uncertain bits are
   flagged (*gray_error*). For phase unwrapping only the bits down to a block of a quarter of the
   coarsest period are used: the finest stripes are the first to blur away and are not needed.
3. **Phase shift.** For each axis and period the ``N`` shifted frames are fitted in the least-squares
   sense by ``A + B cos(phi + shift_k)`` (any shifts, e.g. OpenCV-free 3-step layouts), giving the
   wrapped phase ``phi`` and the modulation ``B``. A modulation below ``min_modulation`` of the
   contrast is *low_modulation* (blur across an edge, mixed pixels, inter-reflections).
4. **Unwrapping** (hand-written: OpenCV's ``phase_unwrapping`` module unwraps spatially, which
   fails across depth steps; temporal unwrapping with the Gray code does not). Levels go from
   coarse to fine: the beat of the two coarsest periods when it is longer than both (the
   heterodyne of multi-frequency layouts), then each period. The first level takes the period
   number that puts the phase position nearest the centre of the Gray block; each next level the
   number that puts it nearest the previous level's position. A pixel whose positions disagree by
   more than a quarter period is *unwrap_error*.

Projector coordinates use the patterns' convention: the phase of column x is ``2 pi x / period``, so
position x is a projector pixel centre; a Gray-only decode gives the centre of the decoded block.
"""

from __future__ import annotations

import logging
import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from asbuilt.errors import ImageQualityError, InputError, ReconstructionError
from asbuilt.scan.structured_light.capture import Capture
from asbuilt.scan.structured_light.patterns import PatternSequence

__all__ = ["DecodeOptions", "Decoded", "decode_capture", "decode_gray", "phase_from_frames"]

log = logging.getLogger(__name__)

_BAND_ROWS = 32  # camera rows decoded at a time: float temporaries of ~250 kB at 2 MP


@dataclass(frozen=True, slots=True)
class DecodeOptions:
    """Thresholds of :func:`decode_capture` (fractions of the frames' full scale or of the contrast).

    Attributes
    ----------
    min_contrast : float
        ``(white - black) / full_scale`` below which a pixel is in shadow.
    saturation : float
        White frame values at or above ``saturation * full_scale`` are saturated.
    min_bit_margin : float
        A Gray bit with ``|pattern - inverse| < min_bit_margin * contrast`` is uncertain.
    min_modulation : float
        Phase modulation ``B`` below ``min_modulation * contrast / 2`` is too low to trust.
    gray_block_fraction : float
        Coarsest Gray block used for unwrapping, as a fraction of the coarsest phase period.
    unwrap_tolerance : float
        Largest disagreement between two unwrapping levels, as a fraction of the finer period
        (0.5 disables the check).
    """

    min_contrast: float = 0.04
    saturation: float = 0.99
    min_bit_margin: float = 0.15
    min_modulation: float = 0.25
    gray_block_fraction: float = 0.25
    unwrap_tolerance: float = 0.25

    def __post_init__(self) -> None:
        for name in ("min_contrast", "saturation", "min_bit_margin", "min_modulation", "gray_block_fraction",
                     "unwrap_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise InputError(f"DecodeOptions.{name} = {value}: a fraction, from 0 to 1",
                                 hint=f"--{name.replace('_', '-')} takes a fraction such as 0.05")

    def to_dict(self) -> dict[str, float]:
        return {"min_contrast": self.min_contrast, "saturation": self.saturation,
                "min_bit_margin": self.min_bit_margin, "min_modulation": self.min_modulation,
                "gray_block_fraction": self.gray_block_fraction, "unwrap_tolerance": self.unwrap_tolerance}


@dataclass(frozen=True, slots=True)
class Decoded:
    """Per camera pixel: the projector pixel it sees and why it may not.

    Attributes
    ----------
    projector_x, projector_y : (H, W) float64
        Projector column / row (pixel-centre convention), NaN where not decoded (or not encoded).
    valid : (H, W) bool
        Every encoded axis decoded and no mask below set.
    shadow, saturated, gray_error, low_modulation, unwrap_error : (H, W) bool
        Why pixels are not valid (a pixel may have several reasons).
    contrast : (H, W) float32
        ``(white - black) / full_scale``.
    modulation : (H, W) float32
        Smallest relative phase modulation over the axes (1 = full sinusoid), NaN without phase.
    white : (H, W) float32
        The white frame divided by full scale (for colour and display).
    axes : tuple of str
        Axes decoded (``"x"``, ``"y"``).
    method : dict
        Per axis ``"phase"`` or ``"gray"``, the Gray block used and the unwrapping levels.
    projector_size : (int, int)
    """

    projector_x: np.ndarray
    projector_y: np.ndarray
    valid: np.ndarray
    shadow: np.ndarray
    saturated: np.ndarray
    gray_error: np.ndarray
    low_modulation: np.ndarray
    unwrap_error: np.ndarray
    contrast: np.ndarray
    modulation: np.ndarray
    white: np.ndarray
    axes: tuple[str, ...]
    method: dict[str, Any] = field(default_factory=dict)
    projector_size: tuple[int, int] = (0, 0)

    @property
    def shape(self) -> tuple[int, int]:
        h, w = self.valid.shape
        return (int(h), int(w))

    @property
    def coverage(self) -> float:
        """Share of camera pixels decoded (0–1)."""
        return float(self.valid.mean()) if self.valid.size else 0.0

    def counts(self) -> dict[str, int]:
        """Pixel counts of each mask (JSON-ready)."""
        return {"pixels": int(self.valid.size), "valid": int(self.valid.sum()), "shadow": int(self.shadow.sum()),
                "saturated": int(self.saturated.sum()), "gray_error": int(self.gray_error.sum()),
                "low_modulation": int(self.low_modulation.sum()), "unwrap_error": int(self.unwrap_error.sum())}


def _float(image: np.ndarray) -> np.ndarray:
    return image.astype(np.float32, copy=False)


def decode_gray(capture: Capture, axis: str, *, contrast: np.ndarray, threshold: np.ndarray | None,
                min_bit_margin: float, use_bits: int | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """Gray-decode one axis: ``(block index (H, W) int64, gray_error (H, W) bool, block_px)``.

    Uses the ``use_bits`` most significant bits (all by default); ``block_px`` is the width of the
    decoded block in projector pixels. ``threshold`` is the per-pixel level for frames without an
    inverse (``(white + black) / 2``).
    """
    seq = capture.sequence
    plain = {seq.entries[i].bit: i for i in seq.find("gray", axis)}
    inverse = {seq.entries[i].bit: i for i in seq.find("gray_inverse", axis)}
    if not plain:
        raise InputError(f"the pattern sequence has no Gray code for axis {axis}")
    first = seq.entries[next(iter(plain.values()))]
    bits, block_px = first.bits, first.block_px
    if sorted(plain) != list(range(bits)):
        raise InputError(f"the Gray code of axis {axis} lacks bits {sorted(set(range(bits)) - set(plain))}",
                         hint="the manifest must list every bit of the code")
    used = bits if use_bits is None else max(1, min(bits, int(use_bits)))
    h, w = capture.images[0].shape
    binary = np.zeros((h, w), dtype=bool)
    value = np.zeros((h, w), dtype=np.int64)
    uncertain = np.zeros((h, w), dtype=np.int8)
    limit = np.float32(min_bit_margin) * contrast
    for bit in range(used):
        p = _float(capture.images[plain[bit]])
        if bit in inverse:
            d = p - _float(capture.images[inverse[bit]])
            m = np.abs(d) < limit
        else:
            if threshold is None:
                raise InputError("Gray code without inverse frames needs white and black references")
            d = p - threshold
            m = np.abs(d) < 0.5 * limit
        binary ^= d > 0
        value = (value << 1) | binary
        uncertain += m
    return value, uncertain >= 2, block_px * (1 << (bits - used))


def _phase_weights(shifts: np.ndarray) -> np.ndarray:
    """(3, N) least-squares weights giving ``(A, B cos phi, B sin phi)`` from N frames with ``shifts``."""
    # I_k = A + B cos(phi + s_k) = A + (B cos phi) cos s_k - (B sin phi) sin s_k
    M = np.column_stack([np.ones_like(shifts), np.cos(shifts), -np.sin(shifts)])
    if np.linalg.matrix_rank(M) < 3:
        raise InputError(f"phase shifts {np.round(shifts, 4).tolist()} do not determine a phase (need 3 distinct)")
    return np.linalg.pinv(M)


def phase_from_frames(frames: list[np.ndarray], shifts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wrapped phase in [0, 2 pi) and amplitude ``B`` (frame units), both (H, W) float32, from shifted frames."""
    W = _phase_weights(np.asarray(shifts, dtype=np.float64)).astype(np.float32)
    c = np.zeros(frames[0].shape, np.float32)
    s = np.zeros(frames[0].shape, np.float32)
    for k, f in enumerate(frames):
        v = _float(f)
        c += W[1, k] * v
        s += W[2, k] * v
    phase = np.arctan2(s, c)
    phase[phase < 0] += np.float32(2.0 * np.pi)
    return phase, np.hypot(c, s)


@dataclass(frozen=True, slots=True)
class _AxisPlan:
    """How one axis is decoded, from the pattern sequence and the options alone.

    Attributes
    ----------
    axis : str
    levels_px : tuple of float
        Unwrapping levels, coarsest first: the beat of the two coarsest phase periods when it is
        longer than both, then each period; empty for Gray code alone.
    gray_bits : int or None
        Most significant Gray bits decoded; None for an absolute phase (no Gray code needed).
    method : dict
        What ``Decoded.method`` reports for the axis.
    """

    axis: str
    levels_px: tuple[float, ...]
    gray_bits: int | None
    method: dict[str, Any]


def _plan_axis(seq: PatternSequence, axis: str, options: DecodeOptions) -> _AxisPlan:
    """The decoding of ``axis``; :class:`InputError` when its phase cannot be unwrapped."""
    periods = sorted({seq.entries[i].period_px for i in seq.find("phase", axis)}, reverse=True)
    gray = seq.find("gray", axis)
    first = seq.entries[gray[0]] if gray else None
    if not periods:
        if first is None:
            raise InputError(f"the pattern sequence has no Gray code for axis {axis}")
        return _AxisPlan(axis, (), first.bits, {"decoding": "gray", "gray_block_px": first.block_px})
    levels: list[float] = []
    if len(periods) >= 2:
        pa, pb = periods[0], periods[1]
        beat = pa * pb / (pa - pb)
        if beat > pa * 1.01:
            levels.append(beat)
    levels += periods
    n_axis = seq.width if axis == "x" else seq.height
    coarsest = levels[0]
    method: dict[str, Any] = {"decoding": "phase", "periods_px": periods, "levels_px": levels}
    if coarsest >= n_axis:  # one period covers the whole axis: absolute phase
        return _AxisPlan(axis, tuple(levels), None, {**method, "gray_block_px": None})
    if first is None:
        raise InputError(f"axis {axis}: the phase period {coarsest:g} px is shorter than the projector "
                         f"({n_axis} px) and there is no Gray code to unwrap it",
                         hint="add Gray code frames or a period covering the projector")
    target_block = max(1.0, options.gray_block_fraction * coarsest)
    drop = max(0, math.floor(math.log2(target_block / first.block_px))) if target_block > first.block_px else 0
    drop = min(drop, first.bits - 1)
    block_px = first.block_px * (1 << drop)
    if block_px * 2 > coarsest:
        log.warning("axis %s: Gray block %d px is more than half the coarsest period %.1f px; unwrapping "
                    "may fail at block edges", axis, block_px, coarsest)
    return _AxisPlan(axis, tuple(levels), first.bits - drop, {**method, "gray_block_px": block_px})


def _decode_axis(capture: Capture, plan: _AxisPlan, contrast: np.ndarray, threshold: np.ndarray,
                 options: DecodeOptions) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    """Decode one axis of (a band of rows of) a capture.

    Returns ``position`` (h, w) float64 projector px, ``gray_error`` (h, w) bool, the relative phase
    modulation (h, w) float32 (None without phase) and ``unwrap_error`` (h, w) bool.
    """
    seq = capture.sequence
    axis = plan.axis
    unwrap_error = np.zeros(contrast.shape, dtype=bool)
    if not plan.levels_px:
        block, gray_error, block_px = decode_gray(capture, axis, contrast=contrast, threshold=threshold,
                                                  min_bit_margin=options.min_bit_margin)
        return block.astype(np.float64) * block_px + (block_px - 1) / 2.0, gray_error, None, unwrap_error
    groups: dict[float, list[int]] = {}
    for i in seq.find("phase", axis):
        groups.setdefault(seq.entries[i].period_px, []).append(i)
    periods = sorted(groups, reverse=True)
    phases: dict[float, np.ndarray] = {}
    rel_mod = np.full(contrast.shape, np.inf, np.float32)
    half = np.maximum(contrast * np.float32(0.5), np.float32(1e-6))
    for p in periods:
        idx = groups[p]
        phi, amp = phase_from_frames([capture.images[i] for i in idx],
                                     np.array([seq.entries[i].shift_rad for i in idx]))
        phases[p] = phi
        rel_mod = np.minimum(rel_mod, amp / np.float32(capture.full_scale) / half)  # 1 = full-swing sinusoid
    levels = [(period, phases[period]) for period in periods]
    if len(plan.levels_px) > len(periods):  # the beat of the two coarsest periods comes first
        levels.insert(0, (plan.levels_px[0], np.mod(phases[periods[1]] - phases[periods[0]], np.float32(2.0 * np.pi))))
    coarsest = plan.levels_px[0]
    if plan.gray_bits is None:  # absolute phase
        position = levels[0][1].astype(np.float64) * (coarsest / (2.0 * np.pi))
        gray_error = np.zeros(contrast.shape, dtype=bool)
    else:
        block, gray_error, block_px = decode_gray(capture, axis, contrast=contrast, threshold=threshold,
                                                  min_bit_margin=options.min_bit_margin, use_bits=plan.gray_bits)
        position = block.astype(np.float64) * block_px + (block_px - 1) / 2.0
    for k, (period, phi) in enumerate(levels):
        if k == 0 and plan.gray_bits is None:
            continue
        local = phi.astype(np.float64) * (period / (2.0 * np.pi))
        order = np.rint((position - local) / period)
        new = order * period + local
        if k > 0:
            unwrap_error |= np.abs(new - position) > period * options.unwrap_tolerance
        position = new
    return position, gray_error, rel_mod, unwrap_error


def decode_capture(capture: Capture, options: DecodeOptions | None = None, *, workers: int | None = None) -> Decoded:
    """Decode every camera pixel of a Gray-code or Gray-code + phase capture.

    The exposure checks look at the whole white and black frames; the pixels are then decoded in
    bands of rows by ``workers`` threads (default: one per CPU).

    Raises
    ------
    ImageQualityError
        The capture is under-exposed (the projector's light hardly shows) or over-exposed (most lit
        pixels saturate); the message names the white frame.
    InputError
        The sequence lacks white/black references or a Gray code bit; white and black look swapped.
    ReconstructionError
        No pixel could be decoded.
    """
    opt = options or DecodeOptions()
    seq = capture.sequence
    full = np.float32(capture.full_scale)
    white_idx, black_idx = seq.find("white"), seq.find("black")
    if not white_idx or not black_idx:
        raise InputError("the capture needs a white and a black reference frame",
                         hint="generate patterns with `asbuilt sl patterns` (they include both)")
    white_name, black_name = capture.names[white_idx[0]], capture.names[black_idx[0]]
    white = _float(capture.images[white_idx[0]])
    black = _float(capture.images[black_idx[0]])
    contrast = (white - black) / full
    lit_share = float((contrast >= opt.min_contrast).mean())
    if float(np.median(contrast)) < -opt.min_contrast and lit_share < 0.01:
        raise InputError(f"{white_name} is darker than {black_name}: the white and black frames look swapped",
                         hint="check the order of the frames against patterns.json")
    saturated = white >= np.float32(opt.saturation) * full
    if lit_share < 0.01:
        raise ImageQualityError(
            f"{white_name}: under-exposed, the projector's light raises only {100 * lit_share:.2f} % of the pixels by "
            f"{100 * opt.min_contrast:.0f} % of full scale over {black_name}",
            hint="increase the exposure or the projector brightness, darken the room, or check that the projector "
                 "lights the part")
    lit = contrast >= opt.min_contrast
    sat_share = float(saturated[lit].mean()) if lit.any() else 0.0
    if sat_share > 0.5:
        raise ImageQualityError(f"{white_name}: over-exposed, {100 * sat_share:.0f} % of the lit pixels saturate",
                                hint="lower the camera exposure or gain, or the projector brightness")
    shadow = ~lit
    threshold = 0.5 * (white + black)
    h, w = white.shape
    axes = seq.axes
    if not axes:
        raise InputError("the pattern sequence encodes no axis (no Gray code or phase frames)",
                         hint="use --kind graycode or graycode+phase for reconstruction")
    plans = [_plan_axis(seq, axis, opt) for axis in axes]
    safe_contrast = np.maximum(contrast, np.float32(1e-6))
    position = {axis: np.empty((h, w)) for axis in axes}
    gray_error = np.zeros((h, w), dtype=bool)
    low_mod = np.zeros((h, w), dtype=bool)
    unwrap = np.zeros((h, w), dtype=bool)
    modulation = np.full((h, w), np.nan, np.float32)

    def band(top: int) -> None:
        """Decode rows ``top`` to ``top + _BAND_ROWS`` into the full-size arrays."""
        rows = slice(top, min(top + _BAND_ROWS, h))
        part = Capture(seq, tuple(image[rows] for image in capture.images), names=capture.names)
        for plan in plans:
            pos, ge, rel, ue = _decode_axis(part, plan, safe_contrast[rows], threshold[rows], opt)
            n_axis = seq.width if plan.axis == "x" else seq.height
            gray_error[rows] |= ge | (pos < -0.5) | (pos > n_axis - 0.5)
            unwrap[rows] |= ue
            if rel is not None:
                low_mod[rows] |= rel < opt.min_modulation
                modulation[rows] = np.fmin(modulation[rows], rel)
            position[plan.axis][rows] = pos

    # bands of rows whose temporaries fit in the CPU cache, decoded in parallel (numpy releases the GIL)
    with ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        list(pool.map(band, range(0, h, _BAND_ROWS)))
    valid = lit & ~saturated & ~gray_error & ~low_mod & ~unwrap
    for pos in position.values():
        pos[~valid] = np.nan
    px = position["x"] if "x" in position else np.full((h, w), np.nan)
    py = position["y"] if "y" in position else np.full((h, w), np.nan)
    if not valid.any():
        raise ReconstructionError("no camera pixel could be decoded",
                                  hint="check that the projector lights the part, the exposure, and the frame order")
    white_rel = white / full
    arrays = [px, py, valid, shadow, saturated, gray_error, low_mod, unwrap, contrast, modulation, white_rel]
    for a in arrays:
        a.setflags(write=False)
    return Decoded(px, py, valid, shadow, saturated, gray_error, low_mod, unwrap, contrast, modulation, white_rel,
                   axes, {plan.axis: plan.method for plan in plans}, seq.size)
