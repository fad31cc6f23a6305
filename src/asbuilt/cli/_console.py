"""The only place that prints. Human text goes to stderr through rich; ``--json`` results to stdout.

Commands call :func:`configure` once (from the global ``-v/-q`` options), then :func:`info`,
:func:`warn`, :func:`progress` and :func:`emit_json`.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from rich.console import Console
from rich.logging import RichHandler
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from asbuilt.errors import AsbuiltError

ProgressCallback = Callable[[int, int], None]


@dataclass(slots=True)
class _State:
    verbosity: int = 0  # -1 quiet, 0 normal, 1 verbose (debug logs and tracebacks)
    json_mode: bool = False


_state = _State()
_stderr = Console(stderr=True, highlight=False, soft_wrap=True)
_stdout = Console(highlight=False, soft_wrap=True)


def configure(*, verbose: bool = False, quiet: bool = False) -> None:
    """Set verbosity and install the log handler for the CLI's own process (the library adds none)."""
    _state.verbosity = 1 if verbose else (-1 if quiet else 0)
    level = logging.DEBUG if verbose else (logging.ERROR if quiet else logging.WARNING)
    root = logging.getLogger("asbuilt")
    root.handlers[:] = [RichHandler(console=_stderr, show_path=False, show_time=False)]
    root.setLevel(level)


def set_json_mode(enabled: bool) -> None:
    """In JSON mode, stdout carries only the JSON result; human text stays on stderr."""
    _state.json_mode = enabled


def is_verbose() -> bool:
    return _state.verbosity > 0


def info(message: str, *, markup: bool = False) -> None:
    """A line of progress or result text for a person (suppressed by ``-q``)."""
    if _state.verbosity >= 0:
        _stderr.print(message, markup=markup)


def warn(message: str) -> None:
    """A warning: the result exists but deserves attention."""
    if _state.verbosity >= 0:
        _stderr.print(f"[yellow]warning:[/yellow] {_escape(message)}", markup=True)


def error(exc: AsbuiltError) -> None:
    """An error the user can act on: the message, then the hint."""
    _stderr.print(f"[bold red]error:[/bold red] {_escape(exc.message)}", markup=True)
    if exc.hint:
        _stderr.print(f"[cyan]hint:[/cyan] {_escape(exc.hint)}", markup=True)


def internal_error(exc: BaseException) -> None:
    """An unexpected failure: a bug. The traceback is shown with ``-v``."""
    _stderr.print(
        f"[bold red]internal error:[/bold red] {_escape(type(exc).__name__)}: {_escape(str(exc))}", markup=True
    )
    if is_verbose():
        _stderr.print_exception(show_locals=False)
    else:
        _stderr.print("This is a bug in asbuilt. Run again with -v for the traceback and report it.")


def out(text: str) -> None:
    """A plain result line on stdout (e.g. ``--version``)."""
    _stdout.out(text)


def emit_json(payload: Any) -> None:
    """Print a machine-readable result on stdout (``--json``)."""
    _stdout.out(json.dumps(payload, indent=2, allow_nan=False, default=str))


@contextmanager
def progress(description: str) -> Iterator[ProgressCallback]:
    """A rich progress bar on stderr; yields a ``callback(done, total)`` for the library to call."""
    if _state.verbosity < 0:
        yield lambda done, total: None
        return
    with Progress(
        TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(), console=_stderr, transient=True,
    ) as bar:
        task = bar.add_task(description, total=None)

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        yield update


def _escape(text: str) -> str:
    from rich.markup import escape

    return escape(text)
