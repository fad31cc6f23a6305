"""Exceptions and warnings raised by asbuilt, and the exit codes the CLI maps them to.

The tree::

    AsbuiltError                  1   base class; anything asbuilt raises on purpose
    ├── InputError                3   a file or value we were given is unusable
    │   │                             (missing, empty, corrupt, truncated, wrong format, NaN, wrong units)
    │   └── InvalidValueError     3   a typed value built with a wrong shape, dtype or non-finite number
    │                                 (also a ``ValueError``)
    ├── DetectionError            4   a reference (sticker, marker, board) that must be in view was not found
    ├── ImageQualityError         5   a photo too blurred, over- or under-exposed to measure
    ├── SegmentationError         6   nothing could be separated from the background, or a part touches the border
    ├── RegistrationError         7   alignment failed, e.g. the scan does not overlap its CAD
    ├── CalibrationError          8   a calibration could not be computed or does not fit the data
    └── ReconstructionError       9   decoding / triangulation / fusion produced no usable geometry

    AsbuiltWarning                    base class of warnings (a result exists but deserves attention)
    └── UnitsWarning                  a file's extent looks ~1000x off for its declared units

Exit codes that are not errors: ``0`` success (and inspection verdict *pass*), ``2`` bad command-line
usage (typer/click), ``10`` inspection verdict *fail*, ``70`` an unexpected internal error (a bug:
please report it with the traceback printed by ``-v``).

Every error carries a ``message`` a user can act on and, where there is a likely fix, a ``hint``.
"""

from __future__ import annotations

__all__ = [
    "EXIT_INTERNAL",
    "EXIT_OK",
    "EXIT_USAGE",
    "EXIT_VERDICT_FAIL",
    "AsbuiltError",
    "AsbuiltWarning",
    "CalibrationError",
    "DetectionError",
    "ImageQualityError",
    "InputError",
    "InvalidValueError",
    "ReconstructionError",
    "RegistrationError",
    "SegmentationError",
    "UnitsWarning",
]

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_VERDICT_FAIL = 10
EXIT_INTERNAL = 70


class AsbuiltError(Exception):
    """Base class of every error asbuilt raises on purpose.

    Parameters
    ----------
    message : str
        What is wrong, in words a user understands (name the file or the field).
    hint : str, optional
        What to do about it, when there is a likely fix.
    """

    exit_code: int = 1

    def __init__(self, message: str, *, hint: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.hint = hint

    def __str__(self) -> str:
        return self.message if not self.hint else f"{self.message} (hint: {self.hint})"


class InputError(AsbuiltError):
    """A file or value given to asbuilt is unusable: missing, empty, corrupt, wrong format or units."""

    exit_code = 3


class InvalidValueError(InputError, ValueError):
    """A typed value was built with a wrong shape, dtype or non-finite numbers."""


class DetectionError(AsbuiltError):
    """A reference object (sticker, ArUco marker, board) that must be in view was not found."""

    exit_code = 4


class ImageQualityError(AsbuiltError):
    """A photo is too blurred, over- or under-exposed to be measured."""

    exit_code = 5


class SegmentationError(AsbuiltError):
    """No part could be separated from the background, or a part touches the image border."""

    exit_code = 6


class RegistrationError(AsbuiltError):
    """Alignment failed, for example because the scan does not overlap its CAD."""

    exit_code = 7


class CalibrationError(AsbuiltError):
    """A calibration could not be computed, or it does not match the data it is used with."""

    exit_code = 8


class ReconstructionError(AsbuiltError):
    """Decoding, triangulation or fusion produced no usable geometry."""

    exit_code = 9


class AsbuiltWarning(UserWarning):
    """Base class of asbuilt's warnings: a result exists but deserves the user's attention."""


class UnitsWarning(AsbuiltWarning):
    """A file's extent looks about 1000x (or 25.4x) off for the units it was declared in."""
