"""Length units. Everything inside asbuilt is millimetres (float64); units are declared at I/O.

>>> to_mm(1.0, "in")
25.4
"""

from __future__ import annotations

import math
import warnings
from typing import Literal, get_args

from asbuilt.errors import InputError, UnitsWarning

__all__ = ["IN", "MM", "UM", "LengthUnit", "M", "check_extent_plausible", "mm_per_unit", "to_mm"]

MM = 1.0
UM = 1e-3 * MM
M = 1000.0 * MM
IN = 25.4 * MM

LengthUnit = Literal["mm", "m", "in", "um", "cm"]
_SCALE_MM: dict[str, float] = {"mm": MM, "m": M, "in": IN, "um": UM, "cm": 10.0 * MM}

# A part measured by asbuilt is between a few tenths of a millimetre and a few tens of metres across.
_PLAUSIBLE_EXTENT_MM = (0.5, 50_000.0)


def mm_per_unit(units: str) -> float:
    """Millimetres in one ``units`` (``"mm"``, ``"m"``, ``"in"``, ``"cm"``, ``"um"``).

    Raises
    ------
    InputError
        For an unknown unit name.
    """
    try:
        return _SCALE_MM[units.strip().lower()]
    except (KeyError, AttributeError):
        raise InputError(
            f"unknown length unit {units!r}",
            hint=f"use one of {', '.join(get_args(LengthUnit))}",
        ) from None


def to_mm(value: float, units: str) -> float:
    """Convert a length ``value`` given in ``units`` to millimetres."""
    return float(value) * mm_per_unit(units)


def check_extent_plausible(extent_mm: float, *, source: str, declared: str) -> str | None:
    """Warn when a file's size looks ~1000x off for its declared units.

    Units are never guessed: this only warns (``UnitsWarning``) and names the ``--units`` option.

    Parameters
    ----------
    extent_mm : float
        Diagonal of the data's bounding box, after conversion with the declared units (mm).
    source : str
        What the data came from (a file name), used in the message.
    declared : str
        The units the data was declared in.

    Returns
    -------
    str or None
        The warning's text when one was issued, else ``None``.
    """
    if not math.isfinite(extent_mm) or extent_mm <= 0.0:
        return None
    low, high = _PLAUSIBLE_EXTENT_MM
    message = None
    if extent_mm < low:
        message = (
            f"{source}: the data spans only {extent_mm:.4g} mm with --units {declared}; "
            f"if the file is in metres, pass --units m"
        )
    elif extent_mm > high:
        message = (
            f"{source}: the data spans {extent_mm / 1000.0:.4g} m with --units {declared}; "
            f"if the file is in millimetres, pass --units mm"
        )
    if message is not None:
        warnings.warn(message, UnitsWarning, stacklevel=2)
    return message
