"""What every reader in :mod:`asbuilt.io` does before and around its engine.

Checks that a path names a readable, non-empty file; picks the format from the extension; recognises
the common formats by their first bytes so that a file with the wrong extension gets an error that
says what it really is; and turns an engine's exception into an :class:`~asbuilt.errors.InputError`
that names the file (the engine's own traceback is logged at debug level, never shown to the user).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from asbuilt.errors import AsbuiltError, InputError, InvalidValueError

logger = logging.getLogger(__name__)

PathLike = str | os.PathLike[str]

# (first bytes, what the file is). Only signatures that cannot start a file of another format we read.
_MAGIC: tuple[tuple[bytes, str], ...] = (
    (b"\x89PNG\r\n\x1a\n", "PNG image"),
    (b"\xff\xd8\xff", "JPEG image"),
    (b"II*\x00", "TIFF image"),
    (b"MM\x00*", "TIFF image"),
    (b"GIF87a", "GIF image"),
    (b"GIF89a", "GIF image"),
    (b"%PDF", "PDF document"),
    (b"ply\n", "PLY file"),
    (b"ply\r\n", "PLY file"),
    (b"PK\x03\x04", "ZIP archive (3MF)"),
    (b"glTF", "GLB file"),
    (b"ASTM-E57", "E57 file"),
    (b"ISO-10303-21", "STEP file"),
    (b"# .PCD", "PCD file"),
)


def input_file(path: PathLike, what: str) -> Path:
    """Return ``path`` as a :class:`~pathlib.Path` after checking it is a non-empty readable file.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    what : str
        What the file should hold ("point cloud", "mesh"), used in messages.

    Raises
    ------
    InputError
        The path does not exist, is a folder, cannot be read, or is empty.
    """
    p = Path(os.fspath(path)).expanduser()
    try:
        st = p.stat()
    except FileNotFoundError:
        raise InputError(f"{p}: no such file", hint=f"check the path of the {what} file") from None
    except OSError as exc:
        raise InputError(f"{p}: cannot access the file ({exc.strerror})") from None
    if p.is_dir():
        raise InputError(f"{p}: is a folder, expected {'an' if what[:1] in 'aeiou' else 'a'} {what} file")
    if st.st_size == 0:
        raise InputError(
            f"{p.name}: the file is empty (0 bytes)",
            hint=f"the {what} was not written completely; export it again",
        )
    if not os.access(p, os.R_OK):
        raise InputError(f"{p.name}: permission denied", hint="check the file's permissions")
    return p


def output_file(path: PathLike) -> Path:
    """Return ``path`` as a :class:`~pathlib.Path` after checking its folder exists.

    Raises
    ------
    InputError
        The parent folder does not exist or ``path`` is a folder.
    """
    p = Path(os.fspath(path)).expanduser()
    if p.is_dir():
        raise InputError(f"{p}: is a folder, expected a file name to write")
    if not p.parent.is_dir():
        raise InputError(f"{p}: the folder {p.parent} does not exist", hint="create it first")
    return p


def format_of(path: Path, fmt: str | None, supported: Iterable[str], what: str) -> str:
    """The format name (extension without the dot, lower case) of ``path`` or the explicit ``fmt``.

    Raises
    ------
    InputError
        The format is not one of ``supported``; the message lists them.
    """
    names = tuple(supported)
    name = (fmt if fmt is not None else path.suffix).lower().lstrip(".")
    if name not in names:
        if fmt is not None:
            shown = f"format {fmt!r}"
        else:
            shown = f"extension {path.suffix!r}" if path.suffix else "no extension"
        raise InputError(
            f"{path.name}: {shown} is not a supported {what} format",
            hint="supported: " + ", ".join("." + n for n in names),
        )
    return name


def sniff(path: Path) -> str | None:
    """What the file's first bytes say it is (``"PNG image"``, ``"PLY file"``, ...), or ``None``."""
    try:
        with path.open("rb") as fh:
            head = fh.read(128)
    except OSError:
        return None
    for magic, kind in _MAGIC:
        if head.startswith(magic):
            return kind
    # IGES: 80-column records, the section letter in column 73, a sequence number in columns 74-80.
    first_line = head.split(b"\n", 1)[0].rstrip(b"\r")
    if len(first_line) == 80 and first_line[72:73] in (b"S", b"C") and first_line[73:].strip().isdigit():
        return "IGES file"
    return None


def expect_kind(path: Path, expected: str, *, allowed: Iterable[str] = ()) -> None:
    """Raise when the first bytes show a format other than the one the extension promised.

    Parameters
    ----------
    path : Path
        The file.
    expected : str
        What the extension says (``"PLY file"``), used in the message.
    allowed : iterable of str
        Kinds from :func:`sniff` that this reader accepts. A file with unrecognised first bytes is
        always left to the engine to judge.

    Raises
    ------
    InputError
        The file is recognisably something else.
    """
    kind = sniff(path)
    if kind is not None and kind not in set(allowed):
        raise InputError(
            f"{path.name}: its content is a {kind}, not the {expected} its extension says",
            hint="rename the file to its real extension, or read it with the matching function",
        )


def short(exc: BaseException) -> str:
    """The first line of an exception's text (at most 200 characters), or its type's name."""
    text = str(exc).strip().splitlines()[0].strip() if str(exc).strip() else ""
    if not text:
        return type(exc).__name__
    return text if len(text) <= 200 else text[:197] + "..."


@contextmanager
def engine_errors(path: Path, what: str, *, hint: str | None = None) -> Iterator[None]:
    """Turn any third-party exception raised in the block into an ``InputError`` naming ``path``.

    asbuilt's own errors pass through unchanged; an ``InvalidValueError`` raised while building a
    value type from the file's content gets the file's name prepended.
    """
    try:
        yield
    except InvalidValueError as exc:
        raise InputError(f"{path.name}: {exc.message}", hint=exc.hint or hint) from None
    except (AsbuiltError, Warning):
        raise  # ours, and warnings turned into errors by a filter
    except MemoryError:
        raise InputError(f"{path.name}: not enough memory to read the {what}") from None
    except Exception as exc:
        logger.debug("reading %s failed", path, exc_info=True)
        raise InputError(
            f"{path.name}: cannot read the {what} ({short(exc)})",
            hint=hint or "the file is corrupt, truncated or not in the format its extension says",
        ) from None


@contextmanager
def write_errors(path: Path, what: str) -> Iterator[None]:
    """Like :func:`engine_errors` for writers (the message says *write*)."""
    try:
        yield
    except (AsbuiltError, Warning):
        raise
    except OSError as exc:
        raise InputError(f"{path}: cannot write the {what} ({exc.strerror or short(exc)})") from None
    except Exception as exc:
        logger.debug("writing %s failed", path, exc_info=True)
        raise InputError(f"{path.name}: cannot write the {what} ({short(exc)})") from None
