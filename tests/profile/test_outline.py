"""Sub-pixel edge location along normals on an exactly anti-aliased, blurred disc."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.profile.fit import fit_circle
from asbuilt.profile.outline import linear_gray, refine_ring, trace_regions


@pytest.mark.parametrize("blur", [0.5, 1.2])
def test_disc_edge_subpixel(blur: float, rng: np.random.Generator) -> None:
    import cv2

    h, w, k = 200, 240, 8
    cx, cy, r = 117.37, 96.81, 41.6
    yy, xx = np.mgrid[0:h * k, 0:w * k]
    inside = ((xx + 0.5) / k - 0.5 - cx) ** 2 + ((yy + 0.5) / k - 0.5 - cy) ** 2 < r * r
    lin = cv2.resize(np.where(inside, 0.15, 0.8).astype(np.float64), (w, h), interpolation=cv2.INTER_AREA)
    lin = cv2.GaussianBlur(lin, (0, 0), blur) + rng.normal(0, 0.005, (h, w))
    image = np.clip(np.rint(255 * np.clip(lin, 0, 1) ** (1 / 2.2)), 0, 255).astype(np.uint8)
    mask = np.zeros((h, w), np.uint8)
    cv2.circle(mask, (int(cx), int(cy)), int(r) - 1, 1, -1)  # a mask a pixel or two off
    (outer, _holes), = trace_regions(mask.astype(bool))
    pts, normals, ok = refine_ring(linear_gray(image), outer, inside_mask=mask.astype(bool), search_px=4)
    assert ok.mean() > 0.95
    f = fit_circle(pts[ok])
    # known biases of a curved edge: the blurred disc's half level lies sigma^2 / (2 r) inside, the two side
    # profiles (1 px along the tangent) see the edge 1 / (2 r) inside; plus 0.03 px for noise and sampling
    bound = 0.03 + blur**2 / (2 * r) + 1.0 / (2 * r)
    assert abs(f.radius_mm - r) < bound and np.allclose(f.center_mm, [cx, cy], atol=0.03)
    # normals point outwards
    assert np.mean(np.sum((pts - [cx, cy]) * normals, axis=1)) > 0
