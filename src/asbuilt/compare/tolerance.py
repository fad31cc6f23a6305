"""Tolerance bands on the signed deviation, and pass/fail verdicts (overall and per B-rep face).

A point is *within* the band when ``lower_mm <= deviation <= upper_mm`` (both edges included).
The verdict is *pass* iff every measured point is within; NaN points (excluded as clutter or
outliers) take no part. ``asbuilt inspect`` maps *fail* to exit code
:data:`asbuilt.errors.EXIT_VERDICT_FAIL`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InputError, InvalidValueError

__all__ = ["Tolerance", "Verdict", "face_verdicts", "share_within_pct", "verdict"]

Verdict = Literal["pass", "fail"]


@dataclass(frozen=True, slots=True)
class Tolerance:
    """An allowed band of signed deviation.

    Attributes
    ----------
    upper_mm : float
        Largest allowed deviation (mm); positive = excess material.
    lower_mm : float
        Smallest allowed deviation (mm); negative = missing material. ``lower_mm <= upper_mm``.
        The usual band has ``lower_mm <= 0 <= upper_mm``, but any ordered band is accepted (e.g.
        ``[0.05, 0.2]`` for a part that must keep stock for machining).
    """

    upper_mm: float
    lower_mm: float

    def __post_init__(self) -> None:
        for name in ("upper_mm", "lower_mm"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
                raise InvalidValueError(f"Tolerance.{name}: expected a number, got {type(value).__name__}")
            if not math.isfinite(float(value)):
                raise InvalidValueError(f"Tolerance.{name}: must be finite, got {value}")
            object.__setattr__(self, name, float(value))
        if self.upper_mm < self.lower_mm:
            raise InvalidValueError(
                f"Tolerance: upper_mm ({self.upper_mm:g}) is below lower_mm ({self.lower_mm:g})",
                hint="give the band as --upper MM --lower MM with upper >= lower (e.g. --upper 0.1 --lower -0.1)",
            )

    @classmethod
    def symmetric(cls, tolerance_mm: float) -> Tolerance:
        """The band ``[-tolerance_mm, +tolerance_mm]`` (``tolerance_mm >= 0``)."""
        if isinstance(tolerance_mm, bool) or not isinstance(tolerance_mm, int | float | np.integer | np.floating):
            raise InvalidValueError(f"Tolerance.symmetric: expected a number, got {type(tolerance_mm).__name__}")
        t = float(tolerance_mm)
        if not math.isfinite(t) or t < 0.0:
            raise InvalidValueError(
                f"Tolerance.symmetric: the tolerance must be a finite number >= 0, got {tolerance_mm}",
                hint="--tolerance 0.1 allows deviations from -0.1 to +0.1 mm",
            )
        return cls(t, -t)

    @classmethod
    def from_options(
        cls, tolerance_mm: float | None = None, *, upper_mm: float | None = None, lower_mm: float | None = None
    ) -> Tolerance | None:
        """The band from command-line style options: ``--tolerance`` alone, or ``--upper`` with ``--lower``.

        Returns None when none is given.

        Raises
        ------
        InvalidValueError
            Both forms given, only one of upper/lower, or an invalid band.
        """
        if tolerance_mm is not None:
            if upper_mm is not None or lower_mm is not None:
                raise InvalidValueError(
                    "give either --tolerance or --upper/--lower, not both",
                    hint="--tolerance T means --upper T --lower -T",
                )
            return cls.symmetric(tolerance_mm)
        if upper_mm is None and lower_mm is None:
            return None
        if upper_mm is None or lower_mm is None:
            raise InvalidValueError("--upper and --lower must be given together",
                                    hint="for a symmetric band use --tolerance MM")
        return cls(upper_mm, lower_mm)

    def contains(self, distance_mm: npt.ArrayLike) -> np.ndarray:
        """Boolean array, True where ``lower_mm <= d <= upper_mm`` (False for NaN)."""
        d = np.asarray(distance_mm, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            return (d >= self.lower_mm) & (d <= self.upper_mm)

    def to_dict(self) -> dict[str, float]:
        """``{"upper_mm": ..., "lower_mm": ...}`` as written in ``inspection.json``."""
        return {"upper_mm": self.upper_mm, "lower_mm": self.lower_mm}


def _measured(distances: npt.ArrayLike, what: str) -> np.ndarray:
    d = np.asarray(distances, dtype=np.float64).reshape(-1)
    if np.isinf(d).any():
        raise InvalidValueError(f"{what}: {int(np.isinf(d).sum())} infinite deviation(s)")
    kept = d[np.isfinite(d)]
    if kept.size == 0:
        raise InputError(
            f"{what}: no measured deviation ({d.size} value(s), all NaN)" if d.size else f"{what}: no deviations",
            hint="nothing of the scan was kept; check the clean-up settings and the alignment",
        )
    return kept


def share_within_pct(distances: npt.ArrayLike, tolerance: Tolerance) -> float:
    """Percentage (0-100) of the measured (non-NaN) deviations inside the band.

    Raises
    ------
    InputError
        No measured deviation.
    """
    kept = _measured(distances, "share_within_pct")
    return float(100.0 * np.count_nonzero(tolerance.contains(kept)) / kept.size)


def verdict(distances: npt.ArrayLike, tolerance: Tolerance) -> Verdict:
    """``"pass"`` iff every measured (non-NaN) deviation lies in the band, else ``"fail"``.

    Parameters
    ----------
    distances : (N,) float64 array_like
        Signed deviations (mm); NaN = excluded point.
    tolerance : Tolerance
        The band.

    Raises
    ------
    InputError
        No measured deviation (empty or all NaN): there is nothing to judge.
    """
    kept = _measured(distances, "verdict")
    return "pass" if bool(tolerance.contains(kept).all()) else "fail"


def face_verdicts(
    distances: npt.ArrayLike, face_id: npt.ArrayLike, tolerance: Tolerance, n_faces: int
) -> list[Verdict | None]:
    """Verdict of every B-rep face from the points measured on it.

    Parameters
    ----------
    distances : (N,) float64 array_like
        Signed deviations (mm); NaN = excluded.
    face_id : (N,) int64 array_like
        B-rep face of each point (``DeviationResult.face_id``); -1 = none.
    tolerance : Tolerance
        The band.
    n_faces : int
        Number of B-rep faces.

    Returns
    -------
    list of {"pass", "fail", None}
        One per face; None for a face without measured points (not judged).
    """
    d = np.asarray(distances, dtype=np.float64).reshape(-1)
    f = np.asarray(face_id, dtype=np.int64).reshape(-1)
    if d.shape != f.shape:
        raise InvalidValueError(f"face_verdicts: distances {d.shape} and face_id {f.shape} differ in length")
    kept = np.isfinite(d) & (f >= 0) & (f < n_faces)
    measured = np.bincount(f[kept], minlength=n_faces)
    failing = np.bincount(f[kept & ~tolerance.contains(d)], minlength=n_faces)
    return [None if measured[i] == 0 else ("fail" if failing[i] else "pass") for i in range(n_faces)]
