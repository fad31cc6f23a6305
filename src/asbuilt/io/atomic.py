"""Atomic file writes: a file appears under its name complete, or not at all.

Data goes to a temporary file in the target's folder (same file system, so the final
:func:`os.replace` is atomic); it is flushed and synced, then renamed over the target. If anything
fails, the temporary file is removed and an existing target is left exactly as it was.

>>> from asbuilt.io.atomic import atomic_write
>>> with atomic_write("result.json", "w") as fh:  # doctest: +SKIP
...     fh.write("{}")
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

__all__ = ["atomic_path", "atomic_write", "atomic_write_bytes", "atomic_write_text"]

_umask_cache: list[int] = []


def _default_mode() -> int:
    """Permission bits a plain ``open(path, "w")`` would give a new file (0o666 minus the umask)."""
    if not _umask_cache:
        # Reading the umask means setting it; done once, the value is then cached.
        current = os.umask(0o022)
        os.umask(current)
        _umask_cache.append(current)
    return 0o666 & ~_umask_cache[0]


def _temp_name(target: Path) -> Path:
    """A new, unique, hidden file beside ``target`` whose name ends with ``target``'s suffix.

    Engines that pick their format from the extension (Open3D, pye57, OCCT) then see the right one.

    Raises
    ------
    InputError
        ``target`` is a folder, its folder does not exist, or it cannot be written in.
    """
    from asbuilt.errors import InputError

    if target.is_dir():
        raise InputError(f"cannot write {target}: it is a folder", hint="give a file name (with its extension)")
    if not target.parent.is_dir():
        raise InputError(f"cannot write {target}: the folder {target.parent} does not exist",
                         hint="create the folder first, or choose another path")
    try:
        fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=f".tmp{target.suffix}", dir=target.parent)
    except OSError as exc:
        raise InputError(f"cannot write in {target.parent}: {exc.strerror}", hint="choose another path") from None
    os.close(fd)
    return Path(name)


def _commit(tmp: Path, target: Path) -> None:
    """Give ``tmp`` the target's permissions, sync it, and rename it to ``target``."""
    try:
        mode = stat.S_IMODE(target.stat().st_mode)
    except OSError:
        mode = _default_mode()
    os.chmod(tmp, mode)
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, target)
    # Make the rename itself durable where the platform allows syncing a folder.
    with contextlib.suppress(OSError):
        dir_fd = os.open(target.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path to write to; it replaces ``path`` when the block ends without error.

    For engines that write to a file name themselves (OCCT's STEP writer, pye57, Open3D). The
    temporary file lies in ``path``'s folder and ends with ``path``'s suffix; it exists (empty)
    when the block starts. On an exception it is removed and ``path`` is left untouched.

    Parameters
    ----------
    path : str or os.PathLike
        The file to create or replace.
    """
    target = Path(os.fspath(path))
    tmp = _temp_name(target)
    try:
        yield tmp
        if not tmp.exists():
            raise OSError(f"the writer left no file at {tmp}")
        _commit(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


@contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "wb", **open_kwargs: Any) -> Iterator[IO[Any]]:
    """Open a temporary file for writing; it replaces ``path`` when the block ends without error.

    Parameters
    ----------
    path : str or os.PathLike
        The file to create or replace.
    mode : str
        ``"wb"`` (default) or ``"w"`` (text; pass ``encoding=`` and ``newline=`` as keywords).
    **open_kwargs
        Passed to :func:`open` (``encoding``, ``newline``).

    Yields
    ------
    file object
        The open temporary file. Closing it is done for you.

    Raises
    ------
    ValueError
        ``mode`` is not ``"w"``, ``"wt"`` or ``"wb"``.
    """
    if mode not in ("w", "wt", "wb"):
        raise ValueError(f"atomic_write: mode must be 'w', 'wt' or 'wb', got {mode!r}")
    open_mode = mode
    if "b" not in open_mode and "encoding" not in open_kwargs:
        open_kwargs["encoding"] = "utf-8"
    with atomic_path(path) as tmp, open(tmp, open_mode, **open_kwargs) as fh:
        yield fh
        fh.flush()


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_write(path, "wb") as fh:
        fh.write(data)


def atomic_write_text(path: str | os.PathLike[str], text: str, *, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` atomically (``\\n`` line ends, no translation)."""
    with atomic_write(path, "w", encoding=encoding, newline="") as fh:
        fh.write(text)
