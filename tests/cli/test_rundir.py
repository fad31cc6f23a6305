"""Run folders appear whole or not at all."""

from __future__ import annotations

from pathlib import Path

import pytest

from asbuilt.io.rundir import staged_output_dir


def test_success_replaces_previous_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with staged_output_dir(out) as staging:
        assert staging != out and staging.parent == out.parent
        (staging / "new.txt").write_text("new")
        assert (out / "old.txt").exists()  # the old run stays until the new one is complete
    assert sorted(p.name for p in out.iterdir()) == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_failure_leaves_previous_run_untouched(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(RuntimeError), staged_output_dir(out) as staging:
        (staging / "half.txt").write_text("half")
        raise RuntimeError("boom")
    assert sorted(p.name for p in out.iterdir()) == ["old.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
