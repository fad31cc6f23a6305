"""The ``asbuilt`` command: global options, command groups, and the mapping of errors to exit codes.

Exit codes are documented in :mod:`asbuilt.errors` and the README.
"""

from __future__ import annotations

import signal
import sys
import warnings
from collections.abc import Sequence
from typing import Annotated

import typer
from typer.exceptions import TyperException

from asbuilt import __version__, _open3d_import
from asbuilt.cli import _console
from asbuilt.cli.demo import demo_command
from asbuilt.cli.inspect import inspect_command
from asbuilt.cli.synth import synth_command
from asbuilt.errors import EXIT_INTERNAL, EXIT_USAGE, AsbuiltError, AsbuiltWarning

_open3d_import.install()  # before a command imports Open3D

app = typer.Typer(
    name="asbuilt",
    help="Vision-based dimensional inspection and reverse engineering.",
    epilog=("Exit codes: 0 success (an inspection's verdict pass), 1 other error (no projector window), "
            "2 command-line usage, 3 unusable file or value, "
            "4 reference not found, 5 photo blurred or badly exposed, 6 nothing segmented, 7 alignment failed, "
            "8 calibration failed, 9 no usable geometry, 10 inspection verdict fail, 70 internal error (a bug: "
            "run with -v), 130 interrupted."),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        _console.out(f"asbuilt {__version__}")
        raise typer.Exit()


@app.callback()
def _global_options(
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Debug logs and tracebacks.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Only errors.")] = False,
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
) -> None:
    """Vision-based dimensional inspection and reverse engineering."""
    _console.configure(verbose=verbose, quiet=quiet)


app.command("inspect")(inspect_command)
app.command("synth")(synth_command)
app.command("demo")(demo_command)
# photo gauging (issue 3): measure, mat, calibrate camera, reverse
from asbuilt.cli.measure import calibrate_app, mat_command, measure_command, reverse_command  # noqa: E402

app.command("measure")(measure_command)
app.command("reverse")(reverse_command)
app.command("mat")(mat_command)
app.add_typer(calibrate_app, name="calibrate")

from asbuilt.cli.sl import sl_app  # noqa: E402  (structured light: patterns, capture, calibrate, reconstruct)

app.add_typer(sl_app, name="sl")


def _show_warning(message: Warning | str, category: type[Warning], *args: object, **kwargs: object) -> None:
    """asbuilt's warnings go to the console; third-party ones only with ``-v``."""
    if issubclass(category, AsbuiltWarning):
        _console.warn(str(message))
    elif _console.is_verbose():
        _console.warn(f"{category.__name__}: {message}")


def run(argv: Sequence[str] | None = None) -> int:
    """Run the CLI with ``argv`` (default ``sys.argv[1:]``) and return the exit code.

    Library warnings (``AsbuiltWarning``) are shown once each; commands that write JSON also store them
    in their result's ``warnings`` list.
    """
    command = typer.main.get_command(app)
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = _show_warning
            returned = command.main(args=args, prog_name="asbuilt", standalone_mode=False)
    except typer.Exit as exc:
        return int(exc.exit_code)
    except typer.Abort:
        _console.info("aborted")
        return 130
    except TyperException as exc:  # usage errors: unknown option, missing argument, bad value
        show = getattr(exc, "show", None)
        if show is not None:
            show()
        return int(getattr(exc, "exit_code", 0) or EXIT_USAGE)
    except AsbuiltError as exc:
        _console.error(exc)
        return exc.exit_code
    except KeyboardInterrupt:
        _console.info("interrupted")
        return 130
    except Exception as exc:
        if _stopped:  # a stop during an engine's import surfaces as that engine's ImportError
            _console.info("interrupted")
            return 130
        _console.internal_error(exc)
        return EXIT_INTERNAL
    return returned if isinstance(returned, int) else 0


#: set by :func:`main`'s signal handler: a stop was asked for
_stopped: list[int] = []


def _stop(signum: int, frame: object) -> None:
    """SIGINT / SIGTERM: note it and raise KeyboardInterrupt (which removes a staging folder)."""
    _stopped.append(signum)
    raise KeyboardInterrupt


def main() -> None:
    """Console-script entry point. SIGTERM (``kill``, a job scheduler) stops a command as Ctrl-C does:
    its staging folder is removed and it exits with 130."""
    for signum in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(signum) is not signal.SIG_IGN:  # a job started to ignore it keeps ignoring it
            signal.signal(signum, _stop)
    sys.exit(run())
