"""The source's static-grid method on a rendered block: every numbered corner against the renderer's truth."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.errors import DetectionError, InputError
from asbuilt.scan.structured_light.capture import Capture
from asbuilt.scan.structured_light.grid import scan_grid
from asbuilt.scan.structured_light.patterns import make_patterns
from asbuilt.synth import SensorNoise

GRID_PX = 16


def _grid_capture(rig, **render):  # type: ignore[no-untyped-def]
    seq = make_patterns("grid", 256, 160, grid_px=GRID_PX)
    options = {"grayscale": True, "blur_sigma_px": 0.7, "noise": SensorNoise(3000.0, 2.0), "gamma": 2.2, "rng": 2}
    options.update(render)
    out = rig.setup.capture(seq.images(), **options)
    return Capture(seq, out.images)


def _truth_lattice(rig, camera_px: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    xy = np.asarray(rig.setup.projector_xy)
    p = np.rint(camera_px).astype(int)
    return (xy[p[:, 1], p[:, 0]] + 0.5) / GRID_PX


def test_block_corners_are_numbered_and_triangulated(rigs) -> None:  # type: ignore[no-untyped-def]
    rig = rigs.block_rig()
    grid = scan_grid(_grid_capture(rig), rigs.truth_calibration(rig))
    assert len(grid.points_mm) >= 0.9 * grid.corners_found and len(grid.points_mm) > 80
    expected = _truth_lattice(rig, grid.camera_px)
    known = np.isfinite(expected).all(axis=1)
    np.testing.assert_array_equal(np.rint(expected[known]), grid.lattice[known])  # no corner numbered wrongly
    # accuracy: distance to the true surface along the camera ray is the depth error; corner noise
    # ~0.05 camera px -> ~0.2 mm at this rig's 4.5 mm per projector px (0.7 projector px per camera px)
    world = rig.camera.cam_from_world.inverse().apply(grid.points_mm)
    on_block = world[:, 2] > 6.0
    assert on_block.sum() > 10 and (~on_block).sum() > 10  # the walk crossed the 12 mm block edges
    # corners whose square spans the block's edge and the table are biased: a few percent may be off
    err = np.where(on_block, world[:, 2] - 12.0, world[:, 2])
    assert np.mean(np.abs(err) < 0.6) > 0.95
    assert abs(np.median(world[on_block, 2]) - np.median(world[~on_block, 2]) - 12.0) < 0.12  # 1 % of the step
    # lattice mesh: two triangles per full cell, facing the camera
    n = grid.mesh.face_normals() if callable(grid.mesh.face_normals) else grid.mesh.face_normals
    assert len(grid.mesh.faces) > 100 and np.all(n[:, 2] < 0)


def test_depth_edges_stop_the_walk_instead_of_misnumbering(rigs) -> None:  # type: ignore[no-untyped-def]
    """On the sphere the anchor sits near the limb: a line off by one period there fits the depth of the
    table behind exactly; parity and depth checks must refuse it."""
    rig = rigs.sphere_rig()
    grid = scan_grid(_grid_capture(rig), rigs.truth_calibration(rig))
    expected = _truth_lattice(rig, grid.camera_px)
    known = np.isfinite(expected).all(axis=1)
    np.testing.assert_array_equal(np.rint(expected[known]), grid.lattice[known])


def test_grid_errors(rigs) -> None:  # type: ignore[no-untyped-def]
    rig = rigs.block_rig()
    dark = _grid_capture(rig, exposure=0.0, noise=None)
    with pytest.raises(DetectionError):
        scan_grid(dark, rigs.truth_calibration(rig))
    seq = make_patterns("graycode", 256, 160, axes="x")
    with pytest.raises(InputError, match="no grid frame"):
        scan_grid(Capture(seq, tuple(np.zeros((240, 320), np.uint8) for _ in seq.entries)),
                  rigs.truth_calibration(rig))
