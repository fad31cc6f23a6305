"""Statistics against numpy on known arrays; tolerance bands and verdicts at their edges."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

import asbuilt.compare as compare
from asbuilt.compare import (
    STATISTICS_KEYS,
    Tolerance,
    deviation_statistics,
    face_verdicts,
    share_within_pct,
    verdict,
)
from asbuilt.errors import InputError, InvalidValueError


def test_statistics_keys_are_the_output_contract() -> None:
    stats = deviation_statistics(np.array([0.1, -0.2, 0.3]))
    assert tuple(stats) == STATISTICS_KEYS == (
        "count", "excluded", "min_mm", "max_mm", "mean_mm", "std_mm", "rms_mm", "hausdorff_mm",
        "hausdorff_symmetric_mm", "p05_mm", "p50_mm", "p95_mm", "p99_mm", "within_tolerance_pct",
    )  # fmt: skip
    assert stats["within_tolerance_pct"] is None and stats["hausdorff_symmetric_mm"] is None
    assert isinstance(stats["count"], int) and isinstance(stats["excluded"], int)


def test_statistics_match_numpy(rng: np.random.Generator) -> None:
    d = rng.normal(0.02, 0.05, 10001)
    d[[3, 500, 9000]] = np.nan
    kept = d[np.isfinite(d)]
    band = Tolerance(0.08, -0.05)
    stats = deviation_statistics(d, tolerance=band, cad_to_scan_mm=0.1)
    assert stats["count"] == 9998 and stats["excluded"] == 3
    assert stats["min_mm"] == kept.min() and stats["max_mm"] == kept.max()
    assert stats["mean_mm"] == pytest.approx(kept.mean(), rel=1e-12)
    assert stats["std_mm"] == pytest.approx(kept.std(ddof=0), rel=1e-12)
    assert stats["rms_mm"] == pytest.approx(math.sqrt(np.mean(kept**2)), rel=1e-12)
    assert stats["hausdorff_mm"] == np.abs(kept).max()
    assert stats["hausdorff_symmetric_mm"] == max(np.abs(kept).max(), 0.1)
    for key, q in (("p05_mm", 5), ("p50_mm", 50), ("p95_mm", 95), ("p99_mm", 99)):
        assert stats[key] == pytest.approx(np.percentile(kept, q, method="linear"), rel=1e-12)
    assert stats["within_tolerance_pct"] == pytest.approx(100.0 * np.mean((kept >= -0.05) & (kept <= 0.08)))


def test_statistics_on_a_known_small_array() -> None:
    stats = deviation_statistics(np.array([-2.0, -1.0, 0.0, 1.0, 2.0, np.nan]), tolerance=Tolerance.symmetric(1.0))
    assert stats["count"] == 5 and stats["excluded"] == 1
    assert stats["mean_mm"] == 0.0 and stats["std_mm"] == pytest.approx(math.sqrt(2.0), rel=1e-15)
    assert stats["rms_mm"] == pytest.approx(math.sqrt(2.0), rel=1e-15)
    assert stats["p50_mm"] == 0.0 and stats["p05_mm"] == pytest.approx(-1.8) and stats["p99_mm"] == pytest.approx(1.96)
    assert stats["hausdorff_mm"] == 2.0 and stats["within_tolerance_pct"] == 60.0
    one = deviation_statistics(np.array([0.25]))
    assert one["std_mm"] == 0.0 and one["p05_mm"] == one["p99_mm"] == 0.25


def test_statistics_reject_nothing_to_measure() -> None:
    with pytest.raises(InputError, match="no measured deviation"):
        deviation_statistics(np.array([]))
    with pytest.raises(InputError, match="all 4 NaN"):
        deviation_statistics(np.full(4, np.nan))
    with pytest.raises(InvalidValueError, match="infinite"):
        deviation_statistics(np.array([0.0, np.inf]))
    with pytest.raises(InvalidValueError, match="shape"):
        deviation_statistics(np.zeros((2, 2)))


def test_tolerance_validation_and_forms() -> None:
    assert Tolerance.symmetric(0.1) == Tolerance(0.1, -0.1)
    assert Tolerance.symmetric(0).to_dict() == {"upper_mm": 0.0, "lower_mm": -0.0}
    assert Tolerance(0.2, 0.05).lower_mm == 0.05  # any ordered band (stock left for machining)
    for bad in ((-0.1, 0.1), (math.nan, 0.0), (0.1, -math.inf)):
        with pytest.raises(InvalidValueError):
            Tolerance(*bad)
    with pytest.raises(InvalidValueError, match=">= 0"):
        Tolerance.symmetric(-0.1)
    with pytest.raises(InvalidValueError, match="number"):
        Tolerance("0.1", -0.1)  # type: ignore[arg-type]
    assert Tolerance.from_options(0.1) == Tolerance(0.1, -0.1)
    assert Tolerance.from_options(upper_mm=0.2, lower_mm=-0.1) == Tolerance(0.2, -0.1)
    assert Tolerance.from_options() is None
    with pytest.raises(InvalidValueError, match="not both"):
        Tolerance.from_options(0.1, upper_mm=0.2, lower_mm=-0.1)
    with pytest.raises(InvalidValueError, match="together"):
        Tolerance.from_options(upper_mm=0.2)


def test_verdicts_at_the_band_edges() -> None:
    band = Tolerance(0.1, -0.05)
    assert verdict([0.1, -0.05, 0.0], band) == "pass"  # both edges are inside
    assert verdict([np.nextafter(0.1, 1.0)], band) == "fail"
    assert verdict([np.nextafter(-0.05, -1.0)], band) == "fail"
    assert verdict([0.0, np.nan, 0.1], band) == "pass"  # excluded points take no part
    assert share_within_pct([0.1, 0.2, np.nan, -0.05, -0.06], band) == 50.0
    with pytest.raises(InputError, match="all NaN"):
        verdict([np.nan, np.nan], band)
    with pytest.raises(InputError, match="no deviations"):
        share_within_pct([], band)


def test_face_verdicts() -> None:
    band = Tolerance.symmetric(0.1)
    d = np.array([0.05, 0.1, 0.2, -0.01, np.nan, 0.3, 0.0])
    faces = np.array([0, 0, 1, 1, 2, 2, -1])
    assert face_verdicts(d, faces, band, 4) == ["pass", "fail", "fail", None]  # face 3: no point at all
    d[5] = np.nan
    assert face_verdicts(d, faces, band, 3)[2] is None  # only NaN left on face 2: not judged
    with pytest.raises(InvalidValueError, match="differ in length"):
        face_verdicts(d, faces[:3], band, 3)


def test_public_api_is_all_and_import_is_cheap() -> None:
    for name in compare.__all__:
        assert hasattr(compare, name), name
    code = ("import sys, asbuilt.compare;"
            "heavy = ('open3d', 'OCP', 'build123d', 'trimesh', 'scipy.spatial');"
            "print(','.join(m for m in heavy if m in sys.modules))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert loaded == ""
