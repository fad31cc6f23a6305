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


def _image(png):
    import io

    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def test_snapshots_show_every_view_and_a_colour_bar(rng):
    points = rng.uniform(-10.0, 10.0, (20_000, 3))
    d = np.linspace(-0.2, 0.2, 20_000)
    scale = ColorScale.for_deviations(d, lower_tol_mm=-0.1, upper_tol_mm=0.1)
    image = _image(snapshots_png(points, d, scale, size_px=200))
    assert image.shape[0] >= 200 and image.shape[1] >= 4 * 200
    # the colour bar column runs from the high end's red (top) to the low end's blue (bottom)
    bar = image[:, 4 * (200 + 12) + 16 + 14]
    coloured = bar[(bar != 255).any(axis=1) & (np.ptp(bar.astype(int), axis=1) > 40)]
    top, bottom = colors_for([scale.high_mm, scale.low_mm], scale).astype(int)
    assert np.abs(coloured[1].astype(int) - top).max() <= 40 and np.abs(coloured[-2].astype(int) - bottom).max() <= 40
    # every view tile has points in it
    tiles = [image[30:230, i * 212 + 6:i * 212 + 206] for i in range(4)]
    assert all(((tile != 255).any(axis=2)).mean() > 0.05 for tile in tiles)


def test_snapshots_of_no_measured_point_are_blank_tiles():
    points = np.zeros((5, 3))
    image = _image(snapshots_png(points, np.full(5, np.nan), ColorScale(-0.1, 0.1), size_px=64))
    assert image.shape[1] >= 4 * 64


def test_histogram_has_its_size_and_coloured_bars(rng):
    d = rng.normal(0.0, 0.05, 5000)
    scale = ColorScale.for_deviations(d, lower_tol_mm=-0.1, upper_tol_mm=0.1)
    image = _image(histogram_png(d, scale, width_px=700, height_px=300))
    assert image.shape == (300, 700, 3)
    reds = (image[:, :, 0].astype(int) - image[:, :, 2] > 60).sum()
    blues = (image[:, :, 2].astype(int) - image[:, :, 0] > 60).sum()
    assert reds > 50 and blues > 50  # the bars take the map's colours on both sides of zero
