"""The reverse direction: CAD area covered by the scan, and CAD -> scan Hausdorff over it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asbuilt.compare import COVERAGE_RADIUS_FACTOR, deviation_statistics, scan_coverage, signed_distances
from asbuilt.errors import InputError, InvalidValueError
from asbuilt.register._surface import MeshSurface
from asbuilt.synth.parts import sphere

RADIUS = 20.0
SAMPLES = 20000
# A Poisson scan leaves a CAD point uncovered with probability 2^-(factor^2) (module notes of coverage);
# the measured share scatters by sqrt(p / samples): allow 5 of those.
P_MISS = 2.0 ** -(COVERAGE_RADIUS_FACTOR**2)
MIN_FULL_PCT = 100.0 * (1.0 - P_MISS - 5.0 * math.sqrt(P_MISS / SAMPLES))


@pytest.fixture(scope="module")
def ball():
    return sphere(2 * RADIUS, subdivisions=4).mesh


def _scan(mesh, count: int, rng: np.random.Generator) -> np.ndarray:
    return MeshSurface(mesh).sample(count, rng)[0]


def test_dense_scan_covers_everything(ball, rng: np.random.Generator) -> None:
    points = _scan(ball, 100000, rng)
    cover = scan_coverage(points, ball, samples=SAMPLES, rng=1)
    assert cover.covered_pct >= MIN_FULL_PCT
    assert cover.radius_mm == pytest.approx(COVERAGE_RADIUS_FACTOR * cover.spacing_mm)
    # Poisson spacing: median nearest-neighbour distance sqrt(ln 2 / (pi rho)), rho = N / area
    expected = math.sqrt(math.log(2.0) / (math.pi * 100000 / ball.area_mm2()))
    assert cover.spacing_mm == pytest.approx(expected, rel=0.05)  # 20000 probes: median to ~1 %
    assert cover.face_covered_pct is None and (cover.sample_face_id == -1).all()
    assert cover.sample_weight_mm2.sum() == pytest.approx(ball.area_mm2(), rel=1e-12)


def test_half_scanned_sphere_reads_half(ball, rng: np.random.Generator) -> None:
    points = _scan(ball, 100000, rng)
    upper = points[points[:, 2] > RADIUS]  # the sphere's centre is at z = RADIUS
    cover = scan_coverage(upper, ball, samples=SAMPLES, rng=1)
    # a band of the radius' width beyond the scan's edge also reads covered: r / (2 R) of the area
    band_pct = 100.0 * cover.radius_mm / (2.0 * RADIUS)
    assert 50.0 - 1.0 <= cover.covered_pct <= 50.0 + band_pct + 1.0  # 1 % ≈ 7 sigma of the sampling
    assert not cover.covered[cover.sample_points_mm[:, 2] < RADIUS - 2.0 * cover.radius_mm].any()


def test_deviating_scan_still_covers_and_hausdorff_holds_the_offset(ball, rng: np.random.Generator) -> None:
    centre = np.array([0.0, 0.0, RADIUS])
    points = _scan(ball, 100000, rng)
    offset = 2.0
    bumped = centre + (points - centre) * (RADIUS + offset) / RADIUS  # scanned 2 mm too large everywhere
    deviation = signed_distances(bumped, ball)
    cover = scan_coverage(bumped, ball, deviation, samples=SAMPLES, rng=1)
    assert cover.covered_pct >= MIN_FULL_PCT  # coverage is judged on the feet, not on the raw points
    assert offset <= cover.cad_to_scan_hausdorff_mm <= offset + 2.0 * cover.radius_mm
    stats = deviation_statistics(deviation.distance_mm, cad_to_scan_mm=cover.cad_to_scan_hausdorff_mm)
    assert stats["hausdorff_symmetric_mm"] == max(stats["hausdorff_mm"], cover.cad_to_scan_hausdorff_mm)


def test_per_face_coverage_of_a_cad_part(make_cad, rng: np.random.Generator) -> None:
    bd = pytest.importorskip("build123d")
    cad = make_cad(bd.Box(40, 30, 20), chordal_tolerance_mm=0.1)
    points = _scan(cad.mesh, 60000, rng)
    points[points[:, 2] > 10.0 - 1e-9] = np.nan  # the top face was not scanned (rows stay, as NaN)
    cover = scan_coverage(points, cad, samples=SAMPLES, rng=1)
    top = next(i for i, f in enumerate(cad.faces) if abs(f.center().Z - 10.0) < 1e-9)
    assert cover.face_covered_pct is not None and cover.face_covered_pct.shape == (6,)
    # only a band of the radius' width along the top's edges reads covered
    band_pct = 100.0 * cover.radius_mm * 2.0 * (40.0 + 30.0) / (40.0 * 30.0)
    assert cover.face_covered_pct[top] <= band_pct + 1.0
    others = np.delete(cover.face_covered_pct, top)
    assert others.min() >= 100.0 * (1.0 - P_MISS) - 2.0  # fewer samples per face: wider scatter
    assert np.bincount(cover.sample_face_id, minlength=6).min() >= 64
    expected = 100.0 * (cover.sample_weight_mm2 * cover.covered).sum() / cover.sample_weight_mm2.sum()
    assert cover.covered_pct == pytest.approx(expected)


def test_coverage_is_seeded_and_validates(ball, rng: np.random.Generator) -> None:
    points = _scan(ball, 5000, rng)
    a = scan_coverage(points, ball, samples=2000, rng=7)
    b = scan_coverage(points, ball, samples=2000, rng=np.random.default_rng(7))
    assert np.array_equal(a.sample_points_mm, b.sample_points_mm) and a.covered_pct == b.covered_pct
    fixed = scan_coverage(points, ball, samples=2000, radius_mm=0.5, rng=7)
    assert fixed.radius_mm == 0.5
    with pytest.raises(InvalidValueError, match="radius_mm"):
        scan_coverage(points, ball, radius_mm=0.0)
    with pytest.raises(InvalidValueError, match="samples"):
        scan_coverage(points, ball, samples=0)
    with pytest.raises(InvalidValueError, match="rows"):
        scan_coverage(points[:10], ball, signed_distances(points, ball))
    with pytest.raises(InputError, match="NaN"):
        scan_coverage(np.full((5, 3), np.nan), ball)


def test_a_given_points_tree_gives_the_same_coverage(ball, rng: np.random.Generator) -> None:
    from scipy.spatial import cKDTree

    points = _scan(ball, 20000, rng)
    points[::97] = np.nan  # rows without a point
    deviation = signed_distances(points, ball)
    # rows excluded after the tree was built (as the inspection's strays): NaN deviation, finite point;
    # a cluster of them, so that some samples' nearest points are all excluded
    near = np.linalg.norm(points - points[5], axis=1) < 2.0
    excluded = deviation.excluding(near | (np.arange(len(points)) % 13 == 0))
    finite = np.isfinite(points).all(axis=1)
    tree = cKDTree(points[finite])
    own = scan_coverage(points, ball, excluded, samples=2000, rng=3)
    reused = scan_coverage(points, ball, excluded, samples=2000, rng=3, points_tree=tree)
    np.testing.assert_array_equal(reused.distance_mm, own.distance_mm)
    assert reused.cad_to_scan_hausdorff_mm == own.cad_to_scan_hausdorff_mm
    with pytest.raises(InvalidValueError, match="points_tree"):
        scan_coverage(points, ball, excluded, samples=2000, rng=3, points_tree=cKDTree(points[finite][:-1]))
