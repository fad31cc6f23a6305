"""Run folders written all at once: results appear only when a command has finished.

A command writes into a hidden staging folder beside ``--out``; on success the staging folder
replaces ``--out`` (an older run there is moved aside first, then removed); on any error the staging
folder is removed and ``--out`` is left as it was. A crash never leaves a half-written run folder.

Replacing ``--out`` removes what it held, so only a folder that is empty or that an earlier asbuilt
run wrote (it holds the mark file ``RUN_MARK``) is replaced; any other folder (a folder of photos or
scans, the inputs' own) is refused before the command starts.
"""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from asbuilt.errors import InputError

__all__ = ["RUN_MARK", "check_output_dir", "staged_output_dir"]

#: the file every run folder holds: a folder with it may be replaced by a new run
RUN_MARK = ".asbuilt-run"


def _replaceable(folder: Path) -> bool:
    """May ``folder`` (an existing folder) be replaced by a run: is it empty or an earlier run's?"""
    return (folder / RUN_MARK).is_file() or not any(folder.iterdir())


def check_output_dir(outdir: str | Path, inputs: Iterable[str | Path | None] = ()) -> Path:
    """``outdir`` resolved, if a run may write it (see the module notes) and it holds none of the
    command's ``inputs`` (an earlier run's folder, a capture, read and then replaced, would be lost);
    a command that works before it writes calls this first, so that a wrong ``--out`` is refused
    before the work.

    Raises
    ------
    InputError
        ``outdir`` exists and is a file, or a folder that holds files no asbuilt run wrote or one of
        ``inputs``, it is (or holds) the current folder, or it (or the folder it goes in) cannot be read
        or written.
    """
    target = Path(outdir).expanduser().resolve()
    try:
        if target.exists() and not target.is_dir():
            raise InputError(f"output folder {target} exists and is a file", hint="choose another --out")
        if target.is_dir() and not _replaceable(target):
            raise InputError(
                f"output folder {target} holds files that no asbuilt run wrote; a run replaces its --out "
                "folder whole, and would delete them",
                hint="give --out a new or empty folder (or the folder of an earlier run, which is replaced)",
            )
    except OSError as exc:
        raise InputError(f"cannot read the output folder {target}: {exc.strerror}", hint="check --out") from None
    for item in inputs:
        if item is None:
            continue
        path = Path(item).expanduser().resolve()
        if path.exists() and (path == target or path.is_relative_to(target)):
            raise InputError(f"--out {target} holds the input {path}: the run would replace it",
                             hint="give --out another folder")
    try:
        here = Path.cwd().resolve()
    except OSError:  # the current folder was removed: nothing to keep it from
        here = None
    if here is not None and (here == target or here.is_relative_to(target)):
        raise InputError(f"--out {target} is the current folder (or holds it): the run would replace it "
                         "from under the shell", hint="give --out a folder beside or below the current one")
    parent = next((p for p in target.parents if p.exists()), target.anchor)
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"cannot create the output folder {target}: {parent} is not writable", hint="check --out")
    return target


@contextmanager
def staged_output_dir(outdir: str | Path) -> Iterator[Path]:
    """Yield an empty staging folder that becomes ``outdir`` when the block ends without error.

    Raises
    ------
    InputError
        ``outdir`` may not be written (:func:`check_output_dir`), or its parent folder cannot be written.
    """
    from asbuilt import __version__

    target = check_output_dir(outdir)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-", dir=target.parent))
    except OSError as exc:
        raise InputError(f"cannot create the output folder {target}: {exc.strerror}", hint="check --out") from None
    umask = os.umask(0)
    os.umask(umask)
    staging.chmod(0o777 & ~umask)  # mkdtemp makes it private (0700); a run folder is as open as any folder made
    try:
        yield staging
        (staging / RUN_MARK).write_text(f"written by asbuilt {__version__}; a new run with this folder as --out "
                                        "replaces it whole\n")
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    old = None
    # a stop between the two renames would leave neither run at --out, one before the removal the old run
    with _signals_held():
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
            target.rename(old / target.name)
        staging.rename(target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


@contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM held back for the block and raised after it (from the main thread; elsewhere
    Python cannot set handlers). Masking the signal would not do: another thread (a BLAS or OpenMP
    pool's) takes it, and Python runs its handler in the main thread all the same."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    previous = {signum: signal.signal(signum, lambda number, frame: held.append(number))
                for signum in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for number in held:
            signal.raise_signal(number)
