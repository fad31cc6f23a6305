"""Edge points in view -> the part's outline on the table, each read at its face's height."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from shapely import MultiPoint, Polygon, points
from shapely.geometry.polygon import orient

from asbuilt.calibrate.plane import PlaneMapping
from asbuilt.profile.rectify import outline_to_mm, parallax_px

THICKNESS = 10.0
SQUARE = np.array([[150.0, 150.0], [250.0, 150.0], [250.0, 250.0], [150.0, 250.0]])  # mm on the table


def _mapping(nadir: tuple[float, float]) -> PlaneMapping:
    """Pixels = mm on the table, camera 300 mm above ``nadir``: 8-12 px of parallax at the square."""
    return PlaneMapping(np.eye(3), 0.0, np.array([nadir[0], nadir[1], 300.0]), True, None, "board", 1.0, 0.0, True)


def _outline_in_view(mapping: PlaneMapping, thickness: float = THICKNESS) -> tuple[np.ndarray, np.ndarray]:
    """The block's outline in view (the hull of its top face's and its foot's images) sampled 1 px apart,
    counter-clockwise, with the outward normals of its sides: ``(points (N, 2), normals (N, 2))``."""
    hull = MultiPoint(np.vstack([SQUARE, mapping.px_from_plane(SQUARE, thickness)])).convex_hull
    ring = np.asarray(orient(hull, 1.0).exterior.coords)  # shapely's hull runs clockwise
    pts, nrm = [], []
    for a, b in itertools.pairwise(ring):
        n = max(2, int(np.linalg.norm(b - a)))
        t = (np.arange(n) + 0.5) / n
        pts.append(a + t[:, None] * (b - a))
        d = (b - a) / np.linalg.norm(b - a)
        nrm.append(np.tile([d[1], -d[0]], (n, 1)))  # outward for a counter-clockwise ring
    return np.vstack(pts), np.vstack(nrm)


GREY = {"table": (0.7, 0.7, 0.7), "wall": (0.15, 0.15, 0.15), "top": (0.35, 0.35, 0.35)}
# a blue part whose wall is lit as brightly as the grey table (linear BGR; luminance 0.5 both)
BLUE_LIT_WALL = {"table": (0.5, 0.5, 0.5), "wall": (0.195, 0.39, 0.977), "top": (0.1, 0.2, 0.5)}


def _photo(mapping: PlaneMapping, colours: dict[str, tuple[float, float, float]] = GREY,
           shadow_mm: tuple[float, float] | None = None, thickness: float = THICKNESS) -> np.ndarray:
    """(280, 280, 3) linear photo of the block (grey top face, dark wall, bright table unless ``colours``
    say otherwise), blurred 1 px; with ``shadow_mm``, the block's shadow on the table (``colours["shadow"]``)
    reaches that far beyond its foot."""
    import cv2

    scale = 4
    image = np.zeros((280 * scale, 280 * scale, 3), np.float32)
    image[:] = colours["table"]
    hull = MultiPoint(np.vstack([SQUARE, mapping.px_from_plane(SQUARE, thickness)])).convex_hull
    layers = [(np.asarray(hull.exterior.coords), "wall"), (mapping.px_from_plane(SQUARE, thickness), "top")]
    if shadow_mm is not None:
        cast = MultiPoint(np.vstack([SQUARE, SQUARE + np.asarray(shadow_mm)])).convex_hull
        layers.insert(0, (np.asarray(cast.exterior.coords), "shadow"))
    for ring, name in layers:
        corners = np.rint(((ring + 0.5) * scale - 0.5) * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.fillPoly(image, [corners], colours[name], lineType=cv2.LINE_8, shift=4)
    small = cv2.resize(image, (280, 280), interpolation=cv2.INTER_AREA)
    return np.asarray(cv2.GaussianBlur(small, (0, 0), 1.0), dtype=np.float32)


@pytest.mark.parametrize("nadir", [(0.0, 210.0), (200.0, -60.0), (-40.0, -40.0)])
def test_no_point_is_read_off_the_part_with_wobbling_normals(nadir: tuple[float, float],
                                                            rng: np.random.Generator) -> None:
    """A 10 mm block seen with 8-12 px of parallax, its outline's normals off by up to 20 degrees (as the
    mask's are): the wall's sign from them flips on sides seen nearly edge-on, and the outline runs
    along the images of two vertical corner edges, whose points lie at neither height. Every point kept
    lies on the block's outline to 1 px, none is read 2 px or more off it (up to 12 px before the
    readings were checked against the outline), and the points left out are few."""
    mapping = _mapping(nadir)
    pts, nrm = _outline_in_view(mapping)
    turn = np.radians(rng.uniform(-20.0, 20.0, len(pts)))
    c, s = np.cos(turn), np.sin(turn)
    wobbly = np.column_stack([c * nrm[:, 0] - s * nrm[:, 1], s * nrm[:, 0] + c * nrm[:, 1]])
    mm, on_top, kept = outline_to_mm(_photo(mapping), pts, wobbly, mapping, THICKNESS)
    off = np.asarray(Polygon(SQUARE).exterior.distance(points(mm)))
    assert len(mm) == kept.sum() == len(on_top)
    assert off.max() < 2.0
    assert np.median(off) < 0.05
    assert kept.mean() > 0.9


def test_a_thin_wall_in_view_is_read_at_its_foot_not_at_the_shadow_band_beyond_it() -> None:
    """A 1 mm plate's side whose wall is 0.5 px in view, with a 5 px shadow band beyond it as dark as the
    part (benchmark photo 4242/20, a side light): the step found is the band's outer edge, and a crease
    fitted there was read one wall inside it (+5 px: width +0.75 %); the place where the part's colour
    ends, the foot, is read now. The points on the other sides, away from its corners, stay where they are."""
    thickness = 1.0
    mapping = _mapping((400.0, 200.0))  # the right side faces the nadir: its wall is in view
    colours = {"table": (0.7, 0.7, 0.7), "shadow": (0.17, 0.17, 0.17), "wall": (0.15, 0.13, 0.12),
               "top": (0.26, 0.2, 0.18)}  # a bluish part; the shadow is the table's grey, dimmed
    image = _photo(mapping, colours, shadow_mm=(5.0, 0.0), thickness=thickness)
    pts, nrm = _outline_in_view(mapping, thickness)
    right = nrm[:, 0] > 0.99
    found = pts + np.where(right[:, None], 5.0 * nrm, 0.0)  # on the right, the shadow's outer edge
    mm, _, kept = outline_to_mm(image, found, nrm, mapping, thickness)
    assert kept.all()
    assert abs(float(np.median(mm[right, 0])) - 250.0) < 0.3
    plain, _, _ = outline_to_mm(image, pts, nrm, mapping, thickness)
    away = ~right & (pts[:, 0] < 240.0)  # near the right corners the readings check sees the moved side
    np.testing.assert_allclose(mm[away], plain[away], atol=1e-9)


def test_a_wrong_thickness_leaves_most_points_unreadable() -> None:
    """Given 15 times the block's thickness, most of the outline fits neither face (``asbuilt measure`` warns
    below half); with the right one nearly all of it does."""
    mapping = _mapping((0.0, 210.0))
    pts, nrm = _outline_in_view(mapping)
    image = _photo(mapping)
    assert outline_to_mm(image, pts, nrm, mapping, THICKNESS)[2].mean() > 0.95
    assert outline_to_mm(image, pts, nrm, mapping, 15.0 * THICKNESS)[2].mean() < 0.5


def test_points_placed_by_colour_alone_are_left_out_where_the_wall_is_in_view() -> None:
    """Every third point placed by the chromaticity alone, 3 px inside the silhouette (as a JPEG's colour ends
    on a dark wall): where the wall is in view (the silhouette is its foot) those points are left out, where
    it is hidden (a part as dark as its shadow beyond the top edge) they are kept. Without the flags the
    points on the walls in view are read 3 px inside."""
    mapping = _mapping((0.0, 210.0))
    pts, nrm = _outline_in_view(mapping)
    image = _photo(mapping)
    by_colour = np.zeros(len(pts), bool)
    by_colour[::3] = True
    moved = pts - 3.0 * by_colour[:, None] * nrm
    wall = np.sum(parallax_px(pts, mapping, THICKNESS) * nrm, axis=1)
    in_view = wall > 0.25
    assert 0.2 < in_view.mean() < 0.8
    mm, _, kept = outline_to_mm(image, moved, nrm, mapping, THICKNESS, by_colour=by_colour)
    assert not kept[by_colour & in_view].any()
    assert kept[by_colour & ~in_view].mean() > 0.8  # a few near the corners fit neither height
    assert kept[~by_colour].mean() > 0.9
    off = np.asarray(Polygon(SQUARE).exterior.distance(points(mm)))
    assert np.median(off[~by_colour[kept]]) < 0.05
    mm_unflagged, _, kept_unflagged = outline_to_mm(image, moved, nrm, mapping, THICKNESS)
    off_unflagged = np.asarray(Polygon(SQUARE).exterior.distance(points(mm_unflagged)))
    assert np.percentile(off_unflagged[(by_colour & in_view)[kept_unflagged]], 50) > 2.0


def test_a_holes_points_placed_by_colour_are_not_trusted_on_its_near_side_only() -> None:
    """A 40 mm hole seen from a camera off to its side: of every other point flagged as placed by the
    chromaticity alone, those on the near side (top edge read) are not trusted and those on the far side
    (foot read) are; when leaving them out would leave under half of the ring or under 12 points, every
    point is."""
    from asbuilt.profile.rectify import hole_to_mm, ring_to_mm

    mapping = _mapping((0.0, 210.0))
    angle = np.linspace(0.0, 2.0 * np.pi, 400, endpoint=False)
    pts = np.column_stack([200.0 + 20.0 * np.cos(angle), 200.0 + 20.0 * np.sin(angle)])
    into_hole = -np.column_stack([np.cos(angle), np.sin(angle)])
    _, on_top = ring_to_mm(pts, into_hole, mapping, THICKNESS)
    assert 0.3 < on_top.mean() < 0.7
    flagged = np.zeros(len(pts), bool)
    flagged[::2] = True
    mm, top, other, trusted = hole_to_mm(pts, into_hole, mapping, THICKNESS, flagged)
    assert len(mm) == len(top) == len(trusted) == len(pts)
    assert np.array_equal(trusted, ~(flagged & on_top)) and np.array_equal(top, on_top)
    # where the wall is in view the top edge is the other reading; where it is hidden there is none
    assert np.isnan(other[top]).all()
    assert np.allclose(other[~top], mapping.to_plane(pts[~top], THICKNESS))
    few = slice(None, None, 20)  # 20 points, 9 of them read at the top: 11 would remain
    assert hole_to_mm(pts[few], into_hole[few], mapping, THICKNESS, np.ones(20, bool))[3].all()


@pytest.mark.parametrize("colours", [GREY, BLUE_LIT_WALL], ids=["dark wall", "wall as bright as the table"])
def test_a_walls_crease_taken_for_its_edge_is_read_on_the_top_face(colours: dict[str, tuple[float, float, float]]
                                                                   ) -> None:
    """Beside a wall wider than the blur (10 px here) the step found may be its top edge (the crease) as
    well as its foot: in runs of 20 points, the points on the walls in view are moved onto the crease. Those
    are read on the top face, the others at the foot: every point lands on the block, whether the wall's
    foot shows as a step (a dark wall) or only its colour tells the wall from the table. Read at the foot's
    height, as before, a crease lands one wall's width inside."""
    mapping = _mapping((-40.0, -40.0))  # walls of 10 px in view on two sides
    pts, nrm = _outline_in_view(mapping)
    image = _photo(mapping, colours)
    wall = np.sum(parallax_px(pts, mapping, THICKNESS) * nrm, axis=1)
    crease = (wall > 6.0) & ((np.arange(len(pts)) // 20) % 2 == 0)
    assert crease.sum() > 80
    found = pts.copy()
    for _ in range(3):  # the crease: the top-edge point whose foot, along the normal, is the point in view
        found[crease] = pts[crease] - np.sum(parallax_px(found[crease], mapping, THICKNESS) * nrm[crease],
                                             axis=1)[:, None] * nrm[crease]
    mm, on_top, kept = outline_to_mm(image, found, nrm, mapping, THICKNESS)
    off = np.asarray(Polygon(SQUARE).exterior.distance(points(mm)))
    assert kept[crease].mean() > 0.95 and on_top[crease[kept]].mean() > 0.9  # a corner's few are not
    assert np.median(off[crease[kept]]) < 0.1 and np.percentile(off, 99) < 1.0
    at_foot = mapping.to_plane(found[crease], 0.0)
    assert np.median(np.asarray(Polygon(SQUARE).exterior.distance(points(at_foot)))) > 5.0


def test_a_narrow_walls_crease_is_read_on_the_top_face_with_wobbling_normals(rng: np.random.Generator) -> None:
    """A 1.4 px wall in view whose side is seen with 7-10 px of parallax along it, its edge found on the
    crease (the wall as bright as the table), the mask's normals off by up to 12 degrees: across those
    normals the parallax along the side made the wall 0-3.5 px wide (and the points were read at the
    foot, a wall's width inside: fresh benchmark photo 8080/19, height -0.33 %); across the side's own
    direction it is 1.4 px, and the side's points land on it."""
    mapping = _mapping((-60.0, 107.0))
    pts, nrm = _outline_in_view(mapping)
    bottom = np.abs(nrm[:, 1] + 1.0) < 1e-9
    wall = np.sum(parallax_px(pts, mapping, THICKNESS) * nrm, axis=1)
    assert np.allclose(wall[bottom], 1.43, atol=0.01)
    found = pts.copy()
    for _ in range(3):  # the crease: the top-edge point whose foot, along the normal, is the point in view
        found[bottom] = pts[bottom] - np.sum(parallax_px(found[bottom], mapping, THICKNESS) * nrm[bottom],
                                             axis=1)[:, None] * nrm[bottom]
    turn = np.radians(rng.uniform(-12.0, 12.0, len(pts)))
    c, s = np.cos(turn), np.sin(turn)
    wobbly = np.column_stack([c * nrm[:, 0] - s * nrm[:, 1], s * nrm[:, 0] + c * nrm[:, 1]])
    mm, on_top, kept = outline_to_mm(_photo(mapping, BLUE_LIT_WALL), found, wobbly, mapping, THICKNESS)
    side = bottom[kept] & (mm[:, 0] > 160.0) & (mm[:, 0] < 240.0)  # away from the corners
    assert side.sum() > 60 and on_top[side].mean() > 0.9  # read on the top face
    assert abs(np.median(mm[side, 1]) - 150.0) < 0.3


# a reddish part whose wall in view is as dark as its shadow on the grey table (linear BGR; luminance 0.15)
DARK_WALL_AND_SHADOW = {"table": (0.5, 0.5, 0.5), "shadow": (0.154, 0.154, 0.154), "wall": (0.06, 0.12, 0.3),
                        "top": (0.25, 0.5, 1.0)}


def test_a_dark_walls_foot_placed_by_colour_beside_its_shadow_is_read_on_the_crease() -> None:
    """A 5 px wall in view as dark as the shadow 5 px wide beyond its foot (a light beside the camera):
    the foot shows only in colour, and the step found by luminance is the shadow's outer edge. In runs of
    10 points, 9 are placed by colour on the foot and 1 on the shadow's edge. The points placed by colour,
    all left out before, are kept and read on the crease (a sharp step one wall inside them); the points
    on the shadow's edge, read at the foot 5 px out before, are left out (the crease lies deeper than one
    wall inside them). Benchmark seed 6060, photo 29: height +1.14 % before, +0.002 % now."""
    mapping = _mapping((0.0, 200.0))
    pts, nrm = _outline_in_view(mapping)
    wall = np.sum(parallax_px(pts, mapping, THICKNESS) * nrm, axis=1)
    side = (np.abs(nrm[:, 0] + 1.0) < 1e-9) & (np.abs(pts[:, 1] - 200.0) < 40.0)  # x = 150, off the corners
    assert np.allclose(wall[side], 5.0, atol=0.1)
    image = _photo(mapping, DARK_WALL_AND_SHADOW, shadow_mm=(-5.0, 0.0))
    by_colour = side & (np.arange(len(pts)) % 10 != 0)
    on_shadow_edge = side & ~by_colour
    found = pts + 5.0 * on_shadow_edge[:, None] * nrm
    mm, on_top, kept = outline_to_mm(image, found, nrm, mapping, THICKNESS, by_colour=by_colour)
    assert kept[by_colour].mean() > 0.95 and not kept[on_shadow_edge].any()
    read = by_colour[kept]
    assert on_top[read].all()
    assert np.abs(mm[read, 0] - 150.0).max() < 0.2 and abs(np.median(mm[read, 0]) - 150.0) < 0.05
