"""A call in a second process gives what the same call gives here, errors included."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

from asbuilt.errors import InputError
from asbuilt.geometry import PointCloud
from asbuilt.io import read_point_cloud, write_point_cloud
from asbuilt.pipelines._worker import BackgroundCall
from asbuilt.pipelines.inspect import _cleanup_running


def _scan(rng: np.random.Generator) -> np.ndarray:
    """A 40x40 mm plate 5 mm thick seen from above, on a wider table, with a few stray points."""
    top = np.column_stack([rng.uniform(-20, 20, (3000, 2)), np.full(3000, 5.0)])
    table = np.column_stack([rng.uniform(-60, 60, (6000, 2)), np.zeros(6000)])
    table = table[(np.abs(table[:, 0]) > 20) | (np.abs(table[:, 1]) > 20)]
    strays = rng.uniform(-60, 60, (30, 3))
    points = np.vstack([top, table, strays]) + rng.normal(0.0, 0.01, (len(top) + len(table) + 30, 3))
    points[7] = np.nan
    return points


def test_background_cleanup_is_the_same_as_here(rng, tmp_path):
    path = tmp_path / "scan.ply"
    write_point_cloud(path, PointCloud(_scan(rng)))
    points = read_point_cloud(path).points_mm
    results = []
    for background in (False, True):
        with _cleanup_running(path, "mm", background=background, remove_plane=True, crop=None,
                              rng=np.random.default_rng(5)) as cleaned:
            results.append(cleaned(points))
    here, there = results
    np.testing.assert_array_equal(here.keep, there.keep)
    assert here.reasons == there.reasons
    assert here.support_plane is not None and there.support_plane is not None
    np.testing.assert_array_equal(here.support_plane.normal, there.support_plane.normal)


def test_background_error_is_raised_here_with_its_hint():
    call = BackgroundCall(np.asarray, 1.0)  # any function: the error below comes from the one asked
    assert call.result() == 1.0
    from asbuilt.segment import clean_scan

    call = BackgroundCall(clean_scan, np.full((5, 3), np.nan))
    with pytest.raises(InputError) as error:
        call.result()
    assert error.value.hint is not None


def test_background_output_on_stdout_does_not_spoil_the_answer(capfd):
    assert BackgroundCall(print, "noise from an engine").result() is None
    assert "noise from an engine" in capfd.readouterr().err


def test_background_call_runs_here_when_the_process_dies():
    # sys.exit ends the second process without an answer; the call is then made here
    with pytest.raises(SystemExit):
        BackgroundCall(sys.exit, 3).result()


def test_core_free_answers():
    from asbuilt.pipelines.inspect import _core_free

    assert _core_free() in (True, False)


def test_the_second_process_runs_blas_on_one_thread():
    assert BackgroundCall(os.getenv, "OPENBLAS_NUM_THREADS").result() == "1"
