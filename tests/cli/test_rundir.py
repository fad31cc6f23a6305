"""Run folders appear whole or not at all."""

from __future__ import annotations

from pathlib import Path

import pytest

from asbuilt.errors import InputError
from asbuilt.io.rundir import RUN_MARK, staged_output_dir


def test_success_replaces_previous_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("old")
    (out / RUN_MARK).write_text("")
    with staged_output_dir(out) as staging:
        assert staging != out and staging.parent == out.parent
        (staging / "new.txt").write_text("new")
        assert (out / "old.txt").exists()  # the old run stays until the new one is complete
    assert sorted(p.name for p in out.iterdir()) == sorted([RUN_MARK, "new.txt"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    with staged_output_dir(out) as staging:  # a run's folder is marked: the next run replaces it
        (staging / "newer.txt").write_text("newer")
    assert sorted(p.name for p in out.iterdir()) == sorted([RUN_MARK, "newer.txt"])


def test_a_folder_no_run_wrote_is_refused_before_the_run(tmp_path: Path) -> None:
    (tmp_path / "scan.ply").write_text("the user's input")
    with pytest.raises(InputError, match="no asbuilt run wrote"), staged_output_dir(tmp_path):
        raise AssertionError("the run must not start")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scan.ply"]
    empty = tmp_path / "empty"
    empty.mkdir()
    with staged_output_dir(empty) as staging:
        (staging / "result.txt").write_text("result")
    assert (empty / "result.txt").is_file()


def test_a_run_folder_is_as_open_as_the_umask_makes_folders(tmp_path: Path) -> None:
    with staged_output_dir(tmp_path / "run"):
        pass
    made = tmp_path / "made"
    made.mkdir()
    assert (tmp_path / "run").stat().st_mode & 0o777 == made.stat().st_mode & 0o777


def test_failure_leaves_previous_run_untouched(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("old")
    (out / RUN_MARK).write_text("")
    with pytest.raises(RuntimeError), staged_output_dir(out) as staging:
        (staging / "half.txt").write_text("half")
        raise RuntimeError("boom")
    assert sorted(p.name for p in out.iterdir()) == sorted([RUN_MARK, "old.txt"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_an_earlier_runs_folder_that_holds_an_input_is_refused(tmp_path: Path) -> None:
    from asbuilt.io.rundir import check_output_dir

    capture = tmp_path / "capture"
    with staged_output_dir(capture) as staging:
        (staging / "frame_000.png").write_bytes(b"frame")
    assert check_output_dir(capture) == capture.resolve()  # a marked run folder may be replaced...
    with pytest.raises(InputError, match="holds the input"):  # ...but not by a run that reads it
        check_output_dir(capture, [tmp_path / "calib.json", capture])
    with pytest.raises(InputError, match="holds the input"):
        check_output_dir(capture, [capture / "frame_000.png"])
    assert check_output_dir(capture, [None, tmp_path / "not-there"]) == capture.resolve()


def test_a_stop_during_the_swap_of_folders_waits_until_it_is_done() -> None:
    import os
    import signal

    from asbuilt.io.rundir import _signals_held

    seen: list[int] = []
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: seen.append(signum))
    try:
        with _signals_held():
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):  # Python runs a handler between bytecodes: give it the chance
                pass
            assert seen == []  # held back while the old run is moved aside and the new one in
        assert seen == [signal.SIGTERM]
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_the_current_folder_is_no_output_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from asbuilt.io.rundir import check_output_dir

    run = tmp_path / "run"
    with staged_output_dir(run):
        pass
    monkeypatch.chdir(run)  # an earlier run's folder, marked, but the shell stands in it
    with pytest.raises(InputError, match="current folder"):
        check_output_dir(".")
    assert check_output_dir("below") == run.resolve() / "below"
