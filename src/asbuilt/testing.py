"""Assertion helpers for users' and asbuilt's own tests, with tolerances in mm and radians."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from asbuilt.frames import Rigid3

__all__ = ["assert_points_close", "assert_transform_close", "transform_error"]


def assert_points_close(actual_mm: npt.ArrayLike, expected_mm: npt.ArrayLike, *, atol_mm: float) -> None:
    """Assert that two (N, 3) point sets agree point by point within ``atol_mm`` (Euclidean distance).

    NaN rows must be NaN in both.
    """
    a = np.asarray(actual_mm, dtype=np.float64)
    b = np.asarray(expected_mm, dtype=np.float64)
    if a.shape != b.shape:
        raise AssertionError(f"shapes differ: {a.shape} vs {b.shape}")
    nan_a, nan_b = np.isnan(a).any(axis=-1), np.isnan(b).any(axis=-1)
    if not np.array_equal(nan_a, nan_b):
        raise AssertionError(f"NaN rows differ at {np.flatnonzero(nan_a != nan_b)[:10].tolist()}")
    distance = np.linalg.norm((a - b)[~nan_a].reshape(-1, a.shape[-1]), axis=-1)
    if distance.size and distance.max() > atol_mm:
        worst = int(np.argmax(distance))
        raise AssertionError(
            f"{int((distance > atol_mm).sum())} of {distance.size} points differ by more than {atol_mm} mm; "
            f"worst {distance[worst]:.3g} mm at valid index {worst}"
        )


def transform_error(actual: Rigid3, expected: Rigid3) -> tuple[float, float]:
    """(translation error in mm, rotation error in rad) of ``actual`` against ``expected``."""
    delta = actual.inverse() @ expected
    return float(np.linalg.norm(actual.translation_mm - expected.translation_mm)), delta.angle_rad


def assert_transform_close(actual: Rigid3, expected: Rigid3, *, atol_mm: float, atol_rad: float) -> None:
    """Assert two rigid transforms agree within ``atol_mm`` in translation and ``atol_rad`` in rotation."""
    dt, dr = transform_error(actual, expected)
    if dt > atol_mm or dr > atol_rad:
        raise AssertionError(
            f"transforms differ by {dt:.3g} mm (tolerance {atol_mm}) and {dr:.3g} rad (tolerance {atol_rad})"
        )
