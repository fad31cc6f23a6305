"""Validation of the arrays held by asbuilt's value types.

Every value type stores read-only numpy arrays. These helpers convert, check and freeze them, and
raise :class:`~asbuilt.errors.InvalidValueError` naming the field, the expected and the actual shape.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InvalidValueError

ShapeSpec = Sequence[int | None]


def finite_rows(points: np.ndarray) -> np.ndarray:
    """(N,) bool: the rows of an (N, k) float array whose k values are all finite.

    Column by column: ``np.isfinite(points).all(axis=1)`` reduces every short row on its own, ~5x
    slower (16 vs 3 ms for 1M points of 3 coordinates).
    """
    valid = np.isfinite(points[:, 0])
    for k in range(1, points.shape[1]):
        valid &= np.isfinite(points[:, k])
    return valid


def unique_with_inverse(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``np.unique(keys, return_inverse=True, return_counts=True)`` for (N,) non-negative int64 keys.

    Same answer: the sorted distinct keys (U,), the index of each key among them (N,) and their counts
    (U,). When every key times N fits in 62 bits, each key is packed with its row number into one int64
    and the packed values are sorted, which gives the order without an argsort: ~2x faster at a million
    keys (0.10 vs 0.23 s), as numpy's argsort of int64 is several times slower than its sort. Otherwise
    it is ``np.unique``.
    """
    keys = np.asarray(keys, dtype=np.int64)
    n = keys.shape[0]
    shift = max(n - 1, 1).bit_length()
    if n == 0 or int(keys.min()) < 0 or int(keys.max()) >= 1 << (62 - shift):
        distinct, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
        return distinct, inverse.reshape(-1), counts
    packed = np.sort((keys << shift) | np.arange(n, dtype=np.int64))
    ordered = packed >> shift
    first = np.empty(n, dtype=bool)
    first[0] = True
    np.not_equal(ordered[1:], ordered[:-1], out=first[1:])
    starts = np.flatnonzero(first)
    inverse = np.empty(n, dtype=np.int64)
    inverse[packed & ((1 << shift) - 1)] = np.cumsum(first) - 1
    return ordered[starts], inverse, np.diff(np.append(starts, n))


def _shape_text(shape: ShapeSpec) -> str:
    parts = ["N" if s is None else str(s) for s in shape]
    return "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"


def frozen_array(
    value: npt.ArrayLike,
    field: str,
    shape: ShapeSpec,
    *,
    dtype: npt.DTypeLike = np.float64,
    allow_nan: bool = False,
    owner: str = "",
) -> np.ndarray:
    """Return ``value`` as a read-only C-contiguous array of ``dtype`` after checking its shape.

    Parameters
    ----------
    value : array_like
        The data.
    field : str
        Field name used in error messages, e.g. ``"points_mm"``.
    shape : sequence of int or None
        Expected shape; ``None`` matches any length on that axis.
    dtype : numpy dtype
        Target dtype. Floating targets are checked for finiteness.
    allow_nan : bool
        Accept NaN (never infinity) in floating arrays: NaN marks "no value".
    owner : str
        Type name used in error messages.

    Raises
    ------
    InvalidValueError
        Wrong shape, a value that cannot be converted, or non-finite numbers.
    """
    where = f"{owner}.{field}" if owner else field
    try:
        array = np.array(value, dtype=dtype, copy=True, order="C")
    except (TypeError, ValueError) as exc:
        raise InvalidValueError(f"{where}: cannot convert to {np.dtype(dtype).name} array ({exc})") from None
    if array.ndim != len(shape) or any(e is not None and e != a for e, a in zip(shape, array.shape, strict=False)):
        raise InvalidValueError(
            f"{where}: expected shape {_shape_text(shape)}, got {tuple(array.shape)}"
        )
    if np.issubdtype(array.dtype, np.floating):
        bad = np.isinf(array) if allow_nan else ~np.isfinite(array)
        if bad.any():
            kind = "infinite" if allow_nan else "non-finite (NaN or inf)"
            raise InvalidValueError(f"{where}: {int(bad.sum())} {kind} value(s)")
    array.setflags(write=False)
    return array


def frozen_optional(
    value: npt.ArrayLike | None,
    field: str,
    shape: ShapeSpec,
    **kwargs: object,
) -> np.ndarray | None:
    """Like :func:`frozen_array` but passes ``None`` through."""
    if value is None:
        return None
    return frozen_array(value, field, shape, **kwargs)  # type: ignore[arg-type]
