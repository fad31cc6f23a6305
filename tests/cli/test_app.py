"""The CLI shell: version, usage errors and the mapping of errors to documented exit codes."""

from __future__ import annotations

import pytest

from asbuilt import __version__
from asbuilt.cli.app import run
from asbuilt.errors import EXIT_USAGE, InputError


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    assert run(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"asbuilt {__version__}"


def test_help_lists_commands(capsys: pytest.CaptureFixture[str]) -> None:
    assert run(["--help"]) == 0
    out = capsys.readouterr().out
    assert "synth" in out and "demo" in out
    assert "Exit codes" in out and "70 internal error" in " ".join(out.split())


def test_unknown_option_is_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert run(["synth", "--no-such-option"]) == EXIT_USAGE
    assert "No such option" in capsys.readouterr().err


def test_unknown_dataset_kind_is_input_error(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    code = run(["synth", "nonsense", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == InputError.exit_code
    assert "unknown dataset kind 'nonsense'" in err and "hint:" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_output_folder_that_is_a_file(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "out"
    target.write_text("keep me")
    assert run(["-q", "synth", "photo", str(target)]) == InputError.exit_code
    assert "exists and is a file" in capsys.readouterr().err
    assert target.read_text() == "keep me"


def test_sigterm_stops_a_command_like_ctrl_c_and_leaves_no_staging_folder(tmp_path) -> None:
    import signal
    import subprocess
    import sys
    import time

    command = [sys.executable, "-c", "import sys; from asbuilt.cli.app import main; sys.argv[0] = 'asbuilt'; main()",
               "-q", "synth", "views", str(tmp_path / "out")]
    with subprocess.Popen(command, stderr=subprocess.PIPE) as process:
        deadline = time.monotonic() + 60.0
        # stopped once the first photo is in the staging folder: the engines are imported by then (a signal
        # while a C extension initialises can abort the interpreter before any clean-up)
        while not list(tmp_path.glob(".out.partial-*/*")) and time.monotonic() < deadline and process.poll() is None:
            time.sleep(0.05)
        assert process.poll() is None, "the command ended before it could be stopped"
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err.decode()[-3000:]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", [
    ["inspect", "scan.ply", "--cad", "part.stl"],
    ["measure", "photo.png", "--markers", "A4"],
    ["reverse", "--top", "top.png", "--front", "front.png", "--reference", "circle:10"],
    ["sl", "reconstruct", "capture", "--calibration", "calib.json"],
    ["sl", "merge", "a", "b", "--angles", "0,90", "--axis-point", "0,0,0", "--axis-dir", "0,0,1"],
])
def test_a_foreign_out_folder_is_refused_before_any_input_is_read(tmp_path, command: list[str],
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    # the inputs do not exist: refused for --out first means refused before the work
    (tmp_path / "notes.txt").write_text("the user's")
    assert run(["-q", *command, "--out", str(tmp_path)]) == InputError.exit_code
    assert "no asbuilt run wrote" in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


@pytest.mark.parametrize("command", [
    ["measure", "photo.png", "--markers", "A4", "--tolerance", "nan"],
    ["measure", "photo.png", "--markers", "A4", "--thickness", "-2"],
    ["sl", "reconstruct", "capture", "--calibration", "calib.json", "--min-contrast", "-1"],
])
def test_a_value_out_of_its_range_is_refused_before_any_input_is_read(tmp_path, command: list[str],
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    assert run(["-q", *command, "--out", str(tmp_path / "run")]) == InputError.exit_code
    err = capsys.readouterr().err
    assert "no such file" not in err and ("--tolerance" in err or "--thickness" in err or "min_contrast" in err)
