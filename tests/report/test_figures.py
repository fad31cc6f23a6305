"""Figures: the splatting keeps the nearest point of every pixel; the PNGs are valid images."""

import numpy as np

from asbuilt.report.figures import ColorScale, _splat, colors_for, histogram_png, snapshots_png


def test_splat_nearest_point_wins_whatever_the_order():
    # the top view looks along -z: of the two points on the centre's line of sight, z = 5 is nearer
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 5.0], [-10.0, -10.0, 0.0], [10.0, 10.0, 0.0]])
    rgb = np.array([[255, 0, 0], [0, 0, 255], [0, 0, 0], [0, 0, 0]], dtype=np.uint8)
    for order in ([0, 1, 2, 3], [1, 0, 3, 2]):
        image = _splat(points[order], rgb[order], "top", 21)
        np.testing.assert_array_equal(image[10, 10], [0, 0, 255])


def test_figures_are_png(rng):
    points = rng.uniform(-10.0, 10.0, (5000, 3))
    d = rng.normal(0.0, 0.05, 5000)
    d[:10] = np.nan
    scale = ColorScale.for_deviations(d, lower_tol_mm=-0.1, upper_tol_mm=0.1)
    for png in (histogram_png(d, scale), snapshots_png(points, d, scale)):
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 1000


def test_colors_are_the_colour_map_s(rng):
    import matplotlib

    d = np.concatenate([rng.uniform(-0.3, 0.3, 5000), [-0.15, 0.0, 0.15, np.nan]])
    scale = ColorScale(-0.15, 0.15)
    t = np.clip((d - scale.low_mm) / (scale.high_mm - scale.low_mm), 0.0, 1.0)
    expected = (matplotlib.colormaps["RdBu_r"](np.nan_to_num(t, nan=0.5))[:, :3] * 255.0).round().astype(np.uint8)
    expected[-1] = 150  # NaN: grey
    np.testing.assert_array_equal(colors_for(d, scale), expected)
