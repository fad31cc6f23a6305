"""Synthetic scans of CAD parts: the truth (pose, labels, deviations) is what the geometry says."""

from __future__ import annotations

import numpy as np

from asbuilt.synth import box
from asbuilt.synth.scan import LABEL_CLUTTER, LABEL_OUTLIER, LABEL_PART, LABEL_TABLE, Bump, scan_cad


def test_scan_of_a_box_with_a_bump_carries_its_truth(rng: np.random.Generator) -> None:
    part = box(40.0, 30.0, 20.0)  # resting on z = 0, centred on the z axis
    bump = Bump((5.0, 0.0, 20.0), 3.0, 0.25)
    scan = scan_cad(part.mesh, bumps=[bump], spacing_mm=0.5, outlier_fraction=0.05, clutter=True, rng=rng)
    counts = scan.truth()["counts"]
    assert min(counts.values()) > 0 and sum(counts.values()) == len(scan.points_mm)
    assert abs(counts["outliers"] / len(scan.points_mm) - 0.05) < 0.002
    cad = scan.cad_from_scan.apply(scan.points_mm)
    top = (scan.label == LABEL_PART) & (np.abs(cad[:, 2] - 20.0) < 1.0) & (np.abs(cad[:, 0]) < 19) \
        & (np.abs(cad[:, 1]) < 14)
    # on the top face the designed deviation is the height above it, exactly
    np.testing.assert_allclose(cad[top, 2] - 20.0, scan.true_deviation_mm[top], atol=1e-9)
    assert abs(np.nanmax(scan.true_deviation_mm) - 0.25) < 0.01
    far = (scan.label == LABEL_PART) & (np.linalg.norm(cad - bump.center_mm, axis=1) > 20)
    np.testing.assert_allclose(scan.true_deviation_mm[far], 0.0, atol=1e-9)
    assert np.isnan(scan.true_deviation_mm[scan.label != LABEL_PART]).all()
    np.testing.assert_allclose(cad[scan.label == LABEL_TABLE, 2], 0.0, atol=1e-9)
    assert (cad[scan.label == LABEL_CLUTTER, 0] > 20.0).all()  # the clutter box stands beside the part
    assert (scan.label == LABEL_OUTLIER).sum() == counts["outliers"]
    assert not scan.near_edge[top & (np.abs(cad[:, 0]) < 10) & (np.abs(cad[:, 1]) < 8)].any()  # far from edges


def test_shrinkage_reads_as_the_scaled_faces(rng: np.random.Generator) -> None:
    part = box(40.0, 30.0, 20.0)
    scan = scan_cad(part.mesh, shrinkage=0.01, spacing_mm=1.0, table=False, rng=rng)
    cad = scan.cad_from_scan.apply(scan.points_mm)
    side = (np.abs(cad[:, 0] - 20.0 * 0.99) < 0.05) & ~scan.near_edge  # the +x face, moved in by 0.2 mm
    assert side.sum() > 50
    centroid_x = part.mesh.vertices_mm[:, 0].mean()
    np.testing.assert_allclose(scan.true_deviation_mm[side], -0.01 * (20.0 - centroid_x), atol=1e-9)
