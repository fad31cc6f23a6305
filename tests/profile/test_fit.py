"""Primitive fitting and dimensions on analytic profiles (exact, noisy, degenerate)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asbuilt.errors import InvalidValueError
from asbuilt.geometry.profile import Arc2D, Circle2D, Line2D
from asbuilt.profile.dimensions import DEPARTURE_GAIN, HoleEdge, measure_profile
from asbuilt.profile.fit import fit_circle, fit_primitives, sample_primitives
from asbuilt.profile.outline import EDGE_BIAS_PX


def _rounded_rect(length: float, width: float, r: float, spacing: float) -> np.ndarray:
    hx, hy = length / 2, width / 2
    pts = []
    corners = [((hx - r, -hy + r), -math.pi / 2), ((hx - r, hy - r), 0.0), ((-hx + r, hy - r), math.pi / 2),
               ((-hx + r, -hy + r), math.pi)]
    for k, (c, a0) in enumerate(corners):
        n = max(4, int(r * math.pi / 2 / spacing))
        t = a0 + np.linspace(0, math.pi / 2, n, endpoint=False)
        pts.append(np.column_stack([c[0] + r * np.cos(t), c[1] + r * np.sin(t)]))
        end = np.array([c[0] + r * math.cos(a0 + math.pi / 2), c[1] + r * math.sin(a0 + math.pi / 2)])
        nxt = corners[(k + 1) % 4]
        start = np.array([nxt[0][0] + r * math.cos(nxt[1]), nxt[0][1] + r * math.sin(nxt[1])])
        m = max(2, int(np.linalg.norm(start - end) / spacing))
        s = np.linspace(0, 1, m, endpoint=False)[:, None]
        pts.append(end + s * (start - end))
    return np.vstack(pts)


def test_fit_circle_exact() -> None:
    t = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    p = np.column_stack([3.0 + 7.5 * np.cos(t), -2.0 + 7.5 * np.sin(t)])
    f = fit_circle(p)
    assert abs(f.radius_mm - 7.5) < 1e-9 * 7.5 and np.allclose(f.center_mm, [3, -2], atol=1e-9)
    with pytest.raises(InvalidValueError):
        fit_circle(p[:2])


def test_noisy_circle_radius_within_noise(rng: np.random.Generator) -> None:
    n, sigma = 400, 0.01
    t = rng.uniform(0, 2 * np.pi, n)
    r = 5.0 + rng.normal(0, sigma, n)
    f = fit_circle(np.column_stack([r * np.cos(t), r * np.sin(t)]))
    assert abs(f.radius_mm - 5.0) < 4 * sigma / math.sqrt(n)  # k = 4


def test_nearly_straight_runs_fit_a_circle_as_well_as_their_noise(rng: np.random.Generator) -> None:
    """20 mm runs of a 20 m circle, 0.007 mm of noise, at a slant (straight edges the primitive fitter tries
    as arcs): the Gauss-Newton steps' normal equations are too poorly conditioned to solve by hand there,
    and every fit must still converge (solved by hand, 5 of these 20 went off to radii of km with
    residuals of metres)."""
    turn = np.array([[math.cos(0.5), -math.sin(0.5)], [math.sin(0.5), math.cos(0.5)]])
    for _ in range(20):
        t = np.linspace(-0.0005, 0.0005, 170)
        radius = 20000.0 + rng.normal(0, 0.007, t.size)
        points = np.column_stack([radius * np.sin(t), radius * np.cos(t) - 20000.0]) @ turn.T + [40.0, 25.0]
        assert fit_circle(points).rms_mm < 0.014


def test_rounded_rectangle_primitives(rng: np.random.Generator) -> None:
    pts = _rounded_rect(100.0, 60.0, 10.0, 0.1) + rng.normal(0, 0.005, (1, 2)) * 0
    noisy = pts + rng.normal(0, 0.004, pts.shape)
    prims = fit_primitives(noisy, tolerance_mm=0.03)
    kinds = sorted(p.kind for p in prims)
    assert kinds == ["arc"] * 4 + ["line"] * 4
    for p in prims:
        if isinstance(p.shape, Arc2D):
            assert abs(p.shape.radius_mm - 10.0) < 0.02
    ring = sample_primitives(prims)
    from shapely import Polygon

    area = Polygon(ring).area
    true = 100 * 60 - (4 - math.pi) * 100
    # edge noise 0.004 mm over a 300 mm perimeter moves the area by ~1.2 mm^2; allow twice that
    assert abs(area - true) < 2 * 300 * 0.004


def test_rectangle_dimensions_and_holes(rng: np.random.Generator) -> None:
    s = np.linspace(0, 1, 400, endpoint=False)[:, None]
    a, b, c, d = np.array([0, 0.0]), np.array([120.0, 0]), np.array([120.0, 80]), np.array([0, 80.0])
    ring = np.vstack([a + s * (b - a), b + s * (c - b), c + s * (d - c), d + s * (a - d)])
    angle = 0.3
    R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    ring = ring @ R.T + [10, 5]
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    hole = np.column_stack([30 + 4 * np.cos(t), 20 + 4 * np.sin(t)]) @ R.T + [10, 5]
    hole2 = np.column_stack([90 + 6 * np.cos(t), 60 + 6 * np.sin(t)]) @ R.T + [10, 5]
    m = measure_profile(ring + rng.normal(0, 0.003, ring.shape), [HoleEdge(hole), HoleEdge(hole2)])
    assert abs(m.bbox["width_mm"] - 120) < 0.01 and abs(m.bbox["height_mm"] - 80) < 0.01
    assert abs(m.bbox["angle_deg"] - math.degrees(angle)) < 0.02
    assert sorted(p.kind for p in m.primitives) == ["line"] * 4
    for e in m.edges:
        assert abs(e["angle_to_next_deg"] - 90.0) < 0.05
    diam = sorted(2 * h.circle.radius_mm for h in m.holes if h.circle is not None)
    assert np.allclose(diam, [8.0, 12.0], atol=1e-6)
    assert abs(m.hole_distances[0]["distance_mm"] - math.hypot(60, 40)) < 1e-6
    assert abs(m.area_mm2 - (9600 - math.pi * (16 + 36))) < 0.5
    assert isinstance(m.holes[0].primitives[0].shape, Circle2D)
    assert all(isinstance(p.shape, Line2D) for p in m.primitives)


def test_degenerate_rings() -> None:
    with pytest.raises(InvalidValueError):
        fit_primitives(np.zeros((5, 2)), tolerance_mm=0.05)


def test_slow_edge_wander_is_not_shape() -> None:
    """A straight edge located with a slow wander (~0.25 px over tens of pixels: texture, a shadow narrower
    than the blur) stays one line when the pixel size is known; without it the wander splits the edges."""
    rng = np.random.default_rng(3)
    px = 0.5  # mm per pixel; edge points ~1 px apart
    corners = [np.array(c, float) for c in ((0, 0), (120, 0), (120, 80), (0, 80))]
    ring = []
    for p, q in zip(corners, corners[1:] + corners[:1], strict=True):
        length = float(np.linalg.norm(q - p))
        t = np.arange(0.0, 1.0, px / length)
        e = (q - p) / length
        outward = np.array([e[1], -e[0]])  # the ring runs counter-clockwise
        wander = 0.12 * np.sin(2 * np.pi * t * length / 15.0 + rng.uniform(0, 2 * np.pi))
        ring.append(p + t[:, None] * (q - p) + (wander + rng.normal(0, 0.01, len(t)))[:, None] * outward)
    outline = np.vstack(ring)
    assert len(measure_profile(outline, []).primitives) > 4
    m = measure_profile(outline, [], pixel_mm=px)
    assert [p.kind for p in m.primitives] == ["line"] * 4
    assert abs(m.bbox["width_mm"] - 120) < 0.05 and abs(m.bbox["height_mm"] - 80) < 0.05


@pytest.mark.parametrize("where", [0.2, 0.5])
def test_stray_run_of_edge_points_does_not_stand_out(where: float, rng: np.random.Generator) -> None:
    """15 consecutive edge points (of 400 along a side, 0.3 mm apart) taken 1.2 mm outside the part (a
    shadow's edge) would be a short line of their own and push the rectangle out; they are dropped."""
    s = np.linspace(0, 1, 400, endpoint=False)[:, None]
    a, b, c, d = np.array([0, 0.0]), np.array([120.0, 0]), np.array([120.0, 80]), np.array([0, 80.0])
    ring = np.vstack([a + s * (b - a), b + s * (c - b), c + s * (d - c), d + s * (a - d)])
    k = round(where * 400)
    ring[k:k + 15, 1] -= 1.2  # the bottom side: outwards is -y
    ring += rng.normal(0, 0.01, ring.shape)
    m = measure_profile(ring, [], pixel_mm=0.1)
    assert abs(m.bbox["width_mm"] - 120) < 0.02 and abs(m.bbox["height_mm"] - 80) < 0.02
    assert sorted(p.kind for p in m.primitives) == ["line"] * 4
    assert abs(m.area_mm2 - 9600) < 2.0
    # a real step of the outline (a tab 18 mm long, 4 % of the ring's points) is kept
    tab = np.vstack([a + s * (b - a), b + s * (c - b), c + s * (d - c), d + s * (a - d)])
    tab[100:160, 1] -= 1.2
    kept = [p.shape for p in measure_profile(tab, [], pixel_mm=0.1).primitives if isinstance(p.shape, Line2D)]
    assert any(abs(ln.length_mm - 18.0) < 0.5 and ln.start_mm[1] + ln.end_mm[1] < -1.0 for ln in kept)


def test_rectangle_sides_sit_on_the_straight_edges_not_on_a_run_of_stray_points(rng: np.random.Generator) -> None:
    """60 consecutive edge points (6 mm of a 120 mm side) located 2.5 px outside the part (a narrow shadow's
    edge taken for the part's) are a primitive of their own and would widen the rectangle by 0.25 mm; the
    side is placed on the straight edge. A feature standing out by more than 6 px stays in, and an arc's
    apex (a stadium's round ends) still sets its side."""
    px = 0.1
    s = np.linspace(0, 1, 1200, endpoint=False)[:, None]
    a, b, c, d = np.array([0, 0.0]), np.array([120.0, 0]), np.array([120.0, 80]), np.array([0, 80.0])
    square = np.vstack([a + s * (b - a), b + s[::3] * (c - b), c + s * (d - c), d + s[::3] * (a - d)])
    ring = square + rng.normal(0, 0.01, square.shape)
    ring[300:360, 1] -= 0.25
    m = measure_profile(ring, [], pixel_mm=px)
    assert abs(m.bbox["width_mm"] - 120) < 0.01 and abs(m.bbox["height_mm"] - 80) < 0.01
    assert abs(m.bbox["center_mm"][1] - 40) < 0.01
    corners = np.array([[0, 0], [30, 0], [30, -1.2], [48, -1.2], [48, 0], [120, 0], [120, 80], [0, 80.0]])
    tab = np.vstack([p + np.linspace(0, 1, max(2, round(np.linalg.norm(q - p) / px)), endpoint=False)[:, None] * (q - p)
                     for p, q in zip(corners, np.roll(corners, -1, axis=0), strict=True)])
    assert abs(measure_profile(tab, [], pixel_mm=px).bbox["height_mm"] - 81.2) < 0.02  # 12 px out: the part's
    t = np.linspace(-math.pi / 2, math.pi / 2, 300)
    stadium = np.vstack([np.column_stack([100 + 20 * np.cos(t), 20 * np.sin(t)]),
                         np.column_stack([np.linspace(100, 0, 500, endpoint=False), np.full(500, 20.0)]),
                         np.column_stack([-20 * np.cos(t), -20 * np.sin(t)]),
                         np.column_stack([np.linspace(0, 100, 500, endpoint=False), np.full(500, -20.0)])])
    m = measure_profile(stadium + rng.normal(0, 0.005, stadium.shape), [], pixel_mm=px)
    assert abs(m.bbox["width_mm"] - 140) < 0.02 and abs(m.bbox["height_mm"] - 40) < 0.02


def test_a_tab_seen_only_by_colour_in_a_half_resolution_colour_photo_does_not_set_a_side(
        rng: np.random.Generator) -> None:
    """A 120 x 80 mm plate whose bottom side carries a 4 mm run standing 2 mm (20 px) out: the mask went into
    a shadow as dark as the part, and the points there were placed by colour alone in a JPEG (held-out
    photo 6464/11: width +1.89 %, the worst of 12 seeds). Flagged ``unsure`` with most of that side's
    points, it does not set the side; located by luminance, the same run is a tab of the part and does."""
    px = 0.1
    corners = np.array([[0, 0], [30, 0], [30, -2.0], [34, -2.0], [34, 0], [120, 0], [120, 80], [0, 80.0]])
    ring = np.vstack([p + np.linspace(0, 1, max(2, round(np.linalg.norm(q - p) / px)), endpoint=False)[:, None]
                      * (q - p) for p, q in zip(corners, np.roll(corners, -1, axis=0), strict=True)])
    ring += rng.normal(0, 0.01, ring.shape)
    bottom = ring[:, 1] < 0.05
    unsure = bottom & ((ring[:, 1] < -0.05) | (rng.uniform(size=len(ring)) < 0.7))
    assert abs(measure_profile(ring, [], pixel_mm=px).bbox["height_mm"] - 82.0) < 0.02  # a tab: the part's
    m = measure_profile(ring, [], pixel_mm=px, unsure=unsure)
    assert abs(m.bbox["height_mm"] - 80.0) < 0.02 and abs(m.bbox["width_mm"] - 120.0) < 0.02
    # the flags follow the points when the outline is given clockwise
    flipped = measure_profile(ring[::-1], [], pixel_mm=px, unsure=unsure[::-1])
    assert abs(flipped.bbox["height_mm"] - 80.0) < 0.02
    with pytest.raises(InvalidValueError, match="unsure has"):
        measure_profile(ring, [], pixel_mm=px, unsure=unsure[:-1])


def test_a_folded_shallow_run_is_not_sampled_the_long_way_round(rng: np.random.Generator) -> None:
    """A short run of edge points that doubles back on itself (points read at two heights slide along the
    edge past each other) fitted as an arc keeps the run's own small sweep: a which-side test on its
    middle point sent the arc the long way round, a circle of 0.5 m that made the rectangle of a 140 mm
    part 435 mm wide."""
    from asbuilt.profile.fit import _make

    t = np.concatenate([np.linspace(-0.01, 0.012, 30), np.linspace(0.012, 0.004, 12)])
    run = np.column_stack([260.0 * np.sin(t), 260.0 * (1 - np.cos(t))]) + rng.normal(0, 0.005, (42, 2))
    fitted = _make(run, 0, len(run) - 1, "arc")
    assert isinstance(fitted.shape, (Arc2D, Line2D))
    assert np.ptp(sample_primitives([fitted]), axis=0).max() < 10.0


def test_rectangle_takes_its_angle_from_a_long_fitted_edge() -> None:
    """Two short runs of stray points at diagonally opposite ends of a 120 x 80 mm plate tilt its
    minimum-area rectangle by ~0.3° (which moves a side by 0.6 mm over 120 mm); turned onto the long
    edge's own direction, and with its sides on the edges, it is the plate's."""
    from asbuilt.profile.dimensions import _min_rect

    s = np.linspace(0, 1, 1200, endpoint=False)[:, None]
    a, b, c, d = np.array([0, 0.0]), np.array([120.0, 0]), np.array([120.0, 80]), np.array([0, 80.0])
    ring = np.vstack([a + s * (b - a), b + s[::3] * (c - b), c + s * (d - c), d + s[::3] * (a - d)])
    ring[1100:1130, 1] -= 0.6  # bottom side, right end
    ring[2700:2730, 1] += 0.6  # top side, left end
    assert abs(_min_rect(ring)["angle_deg"]) > 0.1
    r = _min_rect(ring, ring, band_mm=0.6, edges=[(np.array([1.0, 0.0]), 120.0)])
    assert abs(r["angle_deg"]) < 1e-9
    assert abs(r["width_mm"] - 120.0) < 0.01 and abs(r["height_mm"] - 80.0) < 0.01


def test_rectangle_never_reaches_beyond_the_located_edge() -> None:
    """A fitted profile whose junction of two short noisy lines lies 1.5 mm beyond a 40 x 20 mm plate's
    located edge (as on a side split into many short lines): the rectangle's side stays within half a
    pixel (band / 12) of the outermost edge point, not at the junction."""
    from asbuilt.profile.dimensions import _min_rect

    s = np.linspace(0, 1, 400, endpoint=False)[:, None]
    a, b, c, d = np.array([0, 0.0]), np.array([40.0, 0]), np.array([40.0, 20]), np.array([0, 20.0])
    edge = np.vstack([a + s * (b - a), b + s[::2] * (c - b), c + s * (d - c), d + s[::2] * (a - d)])
    fitted = np.vstack([edge[:600], [[30.0, 21.5]], edge[600:]])  # the top side's stray junction
    r = _min_rect(fitted, edge, band_mm=0.6)
    assert abs(r["height_mm"] - 20.0) <= 0.05 + 1e-9
    assert abs(r["width_mm"] - 40.0) < 1e-6


def test_one_or_two_points_standing_out_alone_do_not_set_a_side(rng: np.random.Generator) -> None:
    """A 40 x 20 mm plate whose top and right sides were located with 1.2 px of noise (placed by colour),
    so that no straight edge stands out under strays there, with one point 8 px out on the top side and
    two 7 px out on the right side, beyond the 6 px band within which a side moves onto its edge: those
    points moved the sides out before (height +0.23-0.28 mm, width +0.13-0.17 mm over 5 noise seeds;
    benchmark seed 7070's photo 4 has such points, and so had its photo 5 with its edge points placed by
    colour located otherwise); now the rectangle is the one without them."""
    from asbuilt.profile.dimensions import _min_rect

    px = 0.1
    s = np.linspace(0, 1, 400, endpoint=False)[:, None]
    a, b, c, d = np.array([0, 0.0]), np.array([40.0, 0]), np.array([40.0, 20]), np.array([0, 20.0])
    edge = np.vstack([a + s * (b - a), b + s[::2] * (c - b), c + s * (d - c), d + s[::2] * (a - d)])
    noisy = (edge[:, 1] > 19.99) | (edge[:, 0] > 39.99)
    edge += rng.normal(0, 0.01, edge.shape) + np.where(noisy[:, None], rng.normal(0, 1.2 * px, edge.shape), 0.0)
    strays = edge.copy()
    strays[700, 1] = 20.0 + 8 * px  # the top side
    strays[[500, 501], 0] = 40.0 + 7 * px  # the right side
    r, clean = _min_rect(strays, strays, band_mm=6 * px), _min_rect(edge, edge, band_mm=6 * px)
    assert abs(clean["height_mm"] - 20.0) < 0.03 and abs(clean["width_mm"] - 40.0) < 0.03
    assert abs(r["height_mm"] - clean["height_mm"]) < 0.02 and abs(r["width_mm"] - clean["width_mm"]) < 0.03


def test_a_short_straight_edge_places_its_side_over_a_few_stray_points(rng: np.random.Generator) -> None:
    """An L bracket (100 x 60 mm, its arm 22 mm wide) whose arm's end, the only edge on the top side of
    its rectangle, carries 5 points located 1.3 px out: the side sits on that edge, not on the stray points
    (at the 40 % of the side the edge had to span before, the height came out 0.13 mm too large)."""
    from asbuilt.profile.dimensions import _min_rect

    px = 0.1
    corners = np.array([[0, 0], [100.0, 0], [100.0, 20], [22.0, 20], [22.0, 60], [0, 60.0]])
    sides = [p + np.linspace(0, 1, max(2, round(np.linalg.norm(q - p) / px)), endpoint=False)[:, None] * (q - p)
             for p, q in zip(corners, np.roll(corners, -1, axis=0), strict=True)]
    ring = np.vstack(sides) + rng.normal(0, 0.01, (sum(len(side) for side in sides), 2))
    top = np.flatnonzero((np.abs(ring[:, 1] - 60.0) < 0.05) & (ring[:, 0] > 8.0) & (ring[:, 0] < 14.0))[:5]
    ring[top, 1] += 1.3 * px
    r = _min_rect(ring, ring, band_mm=6 * px)
    assert abs(r["height_mm"] - 60.0) < 0.02
    assert abs(r["width_mm"] - 100.0) < 0.02
    assert _min_rect(ring, ring, band_mm=6 * px, min_support=0.4)["height_mm"] - 60.0 > 0.1


def test_a_sliver_that_encloses_nothing_is_refused() -> None:
    """A 0.4 x 9 mm sliver of edge points at a chord tolerance of 1 mm fits two lines back and forth, which
    enclose nothing: a clear error instead of shapely's about too few coordinates (``asbuilt measure``
    skips such a region with a warning)."""
    y = np.linspace(0.0, 9.0, 24)
    sliver = np.vstack([np.column_stack([np.zeros(24), y]), np.column_stack([np.full(24, 0.4), y[::-1]])])
    with pytest.raises(InvalidValueError, match="enclose nothing"):
        measure_profile(sliver, [], tolerance_mm=1.0)


def test_a_hole_that_is_a_sliver_is_left_out() -> None:
    """A hole whose points fit two lines back and forth (a slit of table 0.4 mm wide seen through the part)
    describes no area: the part is measured without it instead of failing in shapely."""
    square = np.array([[0.0, 0.0], [40.0, 0.0], [40.0, 30.0], [0.0, 30.0]])
    outline = np.vstack([np.linspace(square[k], square[(k + 1) % 4], 60, endpoint=False) for k in range(4)])
    y = np.linspace(10.0, 19.0, 24)
    slit = np.vstack([np.column_stack([np.full(24, 20.0), y]), np.column_stack([np.full(24, 20.4), y[::-1]])])
    angle = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    hole = np.column_stack([12.0 + 3.0 * np.cos(angle), 15.0 + 3.0 * np.sin(angle)])
    measured = measure_profile(outline, [HoleEdge(slit), HoleEdge(hole)], tolerance_mm=1.0)
    assert len(measured.holes) == 1 and measured.holes[0].circle is not None
    assert measured.holes[0].circle.radius_mm == pytest.approx(3.0, abs=1e-3)
    assert measured.area_mm2 == pytest.approx(1200.0 - np.pi * 9.0, rel=1e-3)


def test_a_slots_untrusted_near_side_is_kept_and_a_round_holes_left_out() -> None:
    """Points of a hole's near side placed by colour are not trusted (:func:`asbuilt.profile.rectify.
    hole_to_mm`): a round hole is fitted without them, but a slot keeps them, else its outline closes with
    a chord across its missing side (held-out benchmark photo 6464/26: both slots' centres 2.1-2.4 mm off,
    so neither was found)."""
    square = np.array([[0.0, 0.0], [60.0, 0.0], [60.0, 40.0], [0.0, 40.0]])
    outline = np.vstack([np.linspace(square[k], square[(k + 1) % 4], 80, endpoint=False) for k in range(4)])
    slot = _rounded_rect(16.0, 6.0, 3.0, 0.1) + [20.0, 20.0]  # centred on (20, 20), 16 x 6 mm, round ends
    near = slot[:, 1] < 20.0
    round_hole = np.column_stack([45.0 + 4.0 * np.cos(a := np.linspace(0, 2 * np.pi, 200, endpoint=False)),
                                  20.0 + 4.0 * np.sin(a)])
    # the round hole's near side placed 0.5 mm inside the opening, as colour did on the benchmark's photos
    inside = round_hole[:, 1] < 20.0
    shifted = round_hole - 0.5 * np.where(inside[:, None], (round_hole - [45.0, 20.0]) / 4.0, 0.0)
    measured = measure_profile(outline, [HoleEdge(slot, trusted=~near), HoleEdge(shifted, trusted=~inside)],
                               pixel_mm=0.1)
    slot_hole, circle_hole = sorted(measured.holes, key=lambda h: h.outline_mm[:, 0].mean())
    assert slot_hole.circle is None
    assert np.allclose(slot_hole.outline_mm.mean(axis=0), [20.0, 20.0], atol=0.05)
    assert len(slot_hole.outline_mm) == len(slot)
    assert circle_hole.circle is not None and circle_hole.circle.radius_mm == pytest.approx(4.0, abs=0.01)
    assert measured.area_mm2 == pytest.approx(2400.0 - (16.0 * 6.0 - (4.0 - np.pi) * 9.0) - np.pi * 16.0, rel=2e-3)


def test_p99_of_the_spans_is_numpys_quantile() -> None:
    """The spans' 99th-percentile residual, taken from a partial sort, is the number ``np.quantile`` gives
    (its index, weight and interpolation), so that a span fits or not exactly as before."""
    from asbuilt.profile.fit import _p99_abs

    rng = np.random.default_rng(7)
    for n in [1, 2, 3, 7, 99, 100, 101, 250, 1000]:
        for _ in range(30):
            residuals = rng.normal(size=n) * rng.uniform(1e-3, 10.0)
            assert _p99_abs(residuals) == float(np.quantile(np.abs(residuals), 0.99))


def _rectangle_ring(rng: np.random.Generator, noise_mm: float) -> np.ndarray:
    s = np.linspace(0, 1, 400, endpoint=False)[:, None]
    a, b, c, d = np.array([0, 0.0]), np.array([120.0, 0]), np.array([120.0, 80]), np.array([0, 80.0])
    return np.vstack([a + s * (b - a), b + s * (c - b), c + s * (d - c), d + s * (a - d)]) \
        + rng.normal(0, noise_mm, (1600, 2))


def test_uncertainty_holds_the_systematic_edge_offset(rng: np.random.Generator) -> None:
    """Edge noise averages out along a side; a located edge's systematic offset does not. With the pixel
    size known, each side's standard uncertainty holds EDGE_BIAS_PX of a pixel, and it grows with the
    outline's departure from its primitives (a stretch of a side read 2 px off): the old model's
    noise / sqrt(points) claimed ~0.001 mm where the benchmark's errors are ~0.01 mm."""
    ring = _rectangle_ring(rng, 0.01)
    random_only = measure_profile(ring, [])
    clean = measure_profile(ring, [], pixel_mm=0.1)
    assert random_only.bbox["width_sigma_mm"] < 0.002  # noise 0.01 mm over 400 points a side, both sides
    assert clean.uncertainty["side_position_mm"] >= EDGE_BIAS_PX * 0.1
    assert clean.bbox["width_sigma_mm"] >= math.sqrt(2.0) * EDGE_BIAS_PX * 0.1
    hole = np.column_stack([60 + 5 * np.cos(np.linspace(0, 2 * np.pi, 150, endpoint=False)),
                            40 + 5 * np.sin(np.linspace(0, 2 * np.pi, 150, endpoint=False))])
    with_hole = measure_profile(ring, [HoleEdge(hole + rng.normal(0, 0.01, hole.shape))], pixel_mm=0.1)
    assert with_hole.holes[0].circle_sigma_mm[1] >= 2.0 * EDGE_BIAS_PX * 0.1
    stepped = ring.copy()
    stepped[100:300, 1] -= 0.3  # half the bottom side 3 px outside (a shadow's edge taken for the part's)
    off = measure_profile(stepped, [], pixel_mm=0.1)
    departure = off.uncertainty["outline_departure_mm"]
    assert departure > 3.0 * clean.uncertainty["outline_departure_mm"]
    expected = 0.1 * (EDGE_BIAS_PX + DEPARTURE_GAIN * (departure / 0.1) ** 2)
    assert off.uncertainty["side_position_mm"] == pytest.approx(expected, rel=0.05)
    assert off.bbox["height_sigma_mm"] > 1.5 * clean.bbox["height_sigma_mm"]


def _hole_with_a_stray_quarter(rng: np.random.Generator, *, offset_mm: float, sector_deg: float = 100.0
                               ) -> np.ndarray:
    """A 10 mm hole at (20, 15), 0.1 mm pixels, edge noise 0.01 mm; the points over ``sector_deg`` sit
    ``offset_mm`` further out (a shadow's or a wall's edge taken for the rim)."""
    angle = np.linspace(0.0, 2.0 * np.pi, 300, endpoint=False)
    radius = np.where(np.degrees(angle) < sector_deg, 5.0 + offset_mm, 5.0) + rng.normal(0, 0.01, angle.size)
    return np.column_stack([20.0 + radius * np.cos(angle), 15.0 + radius * np.sin(angle)])


def test_circle_consensus_ignores_a_stray_quarter(rng: np.random.Generator) -> None:
    """A quarter of a hole's edge 2 px off the rim pulls a trimmed least-squares circle (it starts from all
    points) while a consensus holds the rim; where those points' other reading (``alternatives``) lies on
    the rim, the consensus takes it."""
    from asbuilt.profile.fit import fit_circle_consensus, fit_circle_trimmed

    ring = _hole_with_a_stray_quarter(rng, offset_mm=0.2)
    trimmed, _ = fit_circle_trimmed(ring)
    assert abs(trimmed.radius_mm - 5.0) > 0.02
    fit, held, chosen = fit_circle_consensus(ring, 0.04)
    assert abs(fit.radius_mm - 5.0) < 0.003 and np.linalg.norm(fit.center_mm - [20.0, 15.0]) < 0.003
    assert 0.68 < held.mean() < 0.76 and np.array_equal(chosen, ring)
    on_rim = 5.0 * (ring - [20.0, 15.0]) / np.linalg.norm(ring - [20.0, 15.0], axis=1)[:, None] + [20.0, 15.0]
    alternatives = np.where((np.linalg.norm(ring - [20.0, 15.0], axis=1) > 5.1)[:, None], on_rim, np.nan)
    fit2, held2, chosen2 = fit_circle_consensus(ring, 0.04, alternatives=alternatives)
    assert held2.mean() > 0.98 and abs(fit2.radius_mm - 5.0) < 0.003
    assert np.isfinite(alternatives[held2 & ~np.all(chosen2 == ring, axis=1)]).all()


def test_a_hole_with_a_stray_quarter_is_round_and_a_d_shaped_one_is_not(rng: np.random.Generator) -> None:
    """A round hole whose edge is 2 px off over 100 degrees gets its circle and true diameter (the chord
    fit splits it into arcs, and a trimmed circle holds under 80 % of it); a D-shaped hole (a flat over 90
    degrees) and a slot do not."""
    square = np.array([[0.0, 0.0], [40.0, 0.0], [40.0, 30.0], [0.0, 30.0]])
    outline = np.vstack([np.linspace(square[k], square[(k + 1) % 4], 100, endpoint=False) for k in range(4)])
    stray = _hole_with_a_stray_quarter(rng, offset_mm=0.2)
    angle = np.linspace(0.0, 2.0 * np.pi, 300, endpoint=False)
    rim = np.column_stack([20.0 + 5.0 * np.cos(angle), 15.0 + 5.0 * np.sin(angle)])
    h = 5.0 * math.cos(math.radians(45.0))  # the flat: a chord over 90 degrees
    d_shaped = rim.copy()
    flat = rim[:, 0] - 20.0 > h
    d_shaped[flat, 0] = 20.0 + h
    d_shaped += rng.normal(0, 0.01, d_shaped.shape)
    half = np.linspace(-np.pi / 2, np.pi / 2, 120, endpoint=False)
    straight = np.linspace(23.0, 17.0, 30, endpoint=False)
    slot = np.vstack([np.column_stack([23.0 + 3.0 * np.cos(half), 15.0 + 3.0 * np.sin(half)]),
                      np.column_stack([straight, np.full(30, 18.0)]),
                      np.column_stack([17.0 - 3.0 * np.cos(half), 15.0 - 3.0 * np.sin(half)]),
                      np.column_stack([straight[::-1], np.full(30, 12.0)])])
    for ring, diameter in ((stray, 10.0), (d_shaped, None), (slot + rng.normal(0, 0.01, slot.shape), None)):
        hole = measure_profile(outline, [HoleEdge(ring)], pixel_mm=0.1).holes[0]
        if diameter is None:
            assert hole.circle is None
        else:
            assert hole.circle is not None and abs(2.0 * hole.circle.radius_mm - diameter) < 0.005


def test_a_hole_round_over_just_over_half_its_edge_gets_its_diameter(rng: np.random.Generator) -> None:
    """A round hole whose edge is taken on a wall's or a shadow's boundaries, 6 px in and out, over 160
    degrees (a camera light on a hole seen at 22 degrees: benchmark photo 5050/7) still holds 56 % of its
    points on its rim: it is round, and its diameter is the rim's."""
    square = np.array([[0.0, 0.0], [40.0, 0.0], [40.0, 30.0], [0.0, 30.0]])
    outline = np.vstack([np.linspace(square[k], square[(k + 1) % 4], 100, endpoint=False) for k in range(4)])
    angle = np.linspace(0.0, 2.0 * np.pi, 300, endpoint=False)
    stray = np.repeat(np.tile([-0.6, 0.6], 15), 10)  # runs of 10 points 0.6 mm (6 px) in, then out
    radius = 5.0 + np.where(np.degrees(angle) < 160.0, stray, 0.0) + rng.normal(0, 0.01, angle.size)
    ring = np.column_stack([20.0 + radius * np.cos(angle), 15.0 + radius * np.sin(angle)])
    hole = measure_profile(outline, [HoleEdge(ring)], pixel_mm=0.1).holes[0]
    assert hole.circle is not None
    assert abs(2.0 * hole.circle.radius_mm - 10.0) < 0.01
    assert np.linalg.norm(hole.circle.center_mm - [20.0, 15.0]) < 0.01


def test_a_side_sits_on_its_edge_under_stray_runs_spread_into_a_shadow(rng: np.random.Generator) -> None:
    """A 120 x 80 mm plate's bottom side carries 12 runs of 4-22 edge points located 1-12 px out, at depths
    spread within each run (a shadow as dark as a grey part: benchmark photo 8080/1, height +2.1 %): the
    side sits on the straight edge under them. A tab whose straight end is 2 mm (20 px) long, standing
    1 mm out of that side, is the part's and sets it."""
    px = 0.1
    s = np.linspace(0, 1, 1200, endpoint=False)[:, None]
    a, b, c, d = np.array([0, 0.0]), np.array([120.0, 0]), np.array([120.0, 80]), np.array([0, 80.0])
    ring = np.vstack([a + s * (b - a), b + s[::3] * (c - b), c + s * (d - c), d + s[::3] * (a - d)])
    ring += rng.normal(0, 0.01, ring.shape)
    for start, length in zip(np.linspace(50, 1100, 12).astype(int), [4, 10, 7, 22, 8, 6] * 2, strict=True):
        ring[start:start + length, 1] -= rng.uniform(0.1, 1.2, length)  # outwards is -y
    from asbuilt.profile.dimensions import _min_rect

    # the fitted profile follows the runs (long ones are lines of their own), as on the photo
    r = _min_rect(ring, ring, band_mm=6 * px)
    assert abs(r["height_mm"] - 80.0) < 0.02 and abs(r["width_mm"] - 120.0) < 0.02
    m = measure_profile(ring, [], pixel_mm=px)
    assert abs(m.bbox["height_mm"] - 80.0) < 0.02 and abs(m.bbox["width_mm"] - 120.0) < 0.02
    corners = np.array([[0, 0], [50, 0], [50, -1.0], [52, -1.0], [52, 0], [120, 0], [120, 80], [0, 80.0]])
    tab = np.vstack([p + np.linspace(0, 1, max(2, round(np.linalg.norm(q - p) / px)), endpoint=False)[:, None] * (q - p)
                     for p, q in zip(corners, np.roll(corners, -1, axis=0), strict=True)])
    assert abs(measure_profile(tab + rng.normal(0, 0.01, tab.shape), [], pixel_mm=px).bbox["height_mm"] - 81.0) < 0.02
