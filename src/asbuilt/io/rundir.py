"""Run folders written all at once: results appear only when a command has finished.

A command writes into a hidden staging folder beside ``--out``; on success the staging folder
replaces ``--out`` (an older run there is moved aside first, then removed); on any error the staging
folder is removed and ``--out`` is left as it was. A crash never leaves a half-written run folder.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from asbuilt.errors import InputError

__all__ = ["staged_output_dir"]


@contextmanager
def staged_output_dir(outdir: str | Path) -> Iterator[Path]:
    """Yield an empty staging folder that becomes ``outdir`` when the block ends without error.

    Raises
    ------
    InputError
        ``outdir`` exists and is a file, or its parent folder cannot be written.
    """
    target = Path(outdir).expanduser().resolve()
    if target.exists() and not target.is_dir():
        raise InputError(f"output folder {target} exists and is a file", hint="choose another --out")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-", dir=target.parent))
    except OSError as exc:
        raise InputError(f"cannot create the output folder {target}: {exc.strerror}", hint="check --out") from None
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    old = None
    if target.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
        target.rename(old / target.name)
    staging.rename(target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
