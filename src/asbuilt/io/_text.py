"""Points as text: ``.xyz``, ``.csv`` and ``.txt`` tables, one point per row.

Columns are separated by commas, semicolons or white space (found from the first data row). An
optional header row names them; it may start with ``#`` or ``//`` (CloudCompare writes ``//X,Y,Z``).
Named columns: ``x y z`` (any case), normals ``nx ny nz``, colours ``red green blue`` (or ``r g b``);
any other named column becomes a scalar field of that name. Without a header the first three columns
are x, y, z and further columns are kept as fields ``column_4``, ``column_5``... (1-based): their
meaning is never guessed. Semicolon-separated files may use decimal commas (``1,5;2,25;3``).
Lines starting with ``#`` or ``//`` that are not the header are comments.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from asbuilt.errors import InputError
from asbuilt.io._ply import RESERVED, colors_to_uint8, field_name

_NUMBER = re.compile(r"^[+-]?(\d+([.,]\d*)?|[.,]\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf|infinity)$", re.IGNORECASE)
_ALIASES = {
    "x": "x", "y": "y", "z": "z",
    "nx": "nx", "ny": "ny", "nz": "nz",
    "normal_x": "nx", "normal_y": "ny", "normal_z": "nz",
    "red": "red", "green": "green", "blue": "blue",
    "r": "red", "g": "green", "b": "blue",
}  # fmt: skip
_HEAD_LINES = 200


@dataclass(frozen=True, slots=True)
class TextTable:
    """Columns of a point table, coordinates in the file's own units."""

    points: np.ndarray
    normals: np.ndarray | None
    colors: np.ndarray | None
    fields: dict[str, np.ndarray]


def _tokens(line: str, delimiter: str | None) -> list[str]:
    return [t.strip() for t in (line.split(delimiter) if delimiter else line.split()) if t.strip() != ""]


def _delimiter(line: str) -> str | None:
    if ";" in line:
        return ";"
    if "," in line:
        return ","
    return None


def _is_number(token: str) -> bool:
    return bool(_NUMBER.match(token))


def read_text_points(path: Path) -> TextTable:
    """Parse a point table (see the module docstring).

    Raises
    ------
    InputError
        Not text, no data rows, fewer than 3 columns, a header that does not name x, y, z, or rows of
        unequal length (the usual sign of a truncated file).
    """
    try:
        with path.open("r", encoding="utf-8-sig", newline=None) as fh:
            head = [fh.readline() for _ in range(_HEAD_LINES)]
    except UnicodeDecodeError:
        raise InputError(
            f"{path.name}: not a text file (binary content)",
            hint="a .xyz/.csv/.txt point file must be text with one point per row",
        ) from None
    header: list[str] | None = None
    skip = 0
    first_data: str | None = None
    for line in head:
        if line == "":
            break
        stripped = line.strip()
        if not stripped:
            skip += 1
            continue
        commented = stripped.startswith(("#", "//"))
        body = stripped.lstrip("#/").strip()
        words = re.split(r"[,;\s]+", body)
        is_names = bool(body) and not any(_is_number(w) for w in words)
        if commented or is_names:
            skip += 1
            if is_names and header is None and {"x", "y", "z"} <= {_ALIASES.get(w.lower(), "") for w in words}:
                header = words
            elif not commented and header is None:
                raise InputError(
                    f"{path.name}: row {skip} is neither numbers nor a header naming x, y, z: {stripped[:60]!r}",
                    hint="the first row may name the columns (x y z ...); every other row holds numbers",
                )
            continue
        first_data = stripped
        break
    if first_data is None:
        raise InputError(f"{path.name}: no rows of numbers found", hint="the file holds no points")
    delimiter = _delimiter(first_data)
    decimal_comma = delimiter == ";" and "," in first_data
    n_cols = len(_tokens(first_data, delimiter))
    if n_cols < 3:
        raise InputError(f"{path.name}: rows have {n_cols} column(s); at least x, y, z are needed")
    if header is not None and len(header) != n_cols:
        raise InputError(
            f"{path.name}: the header names {len(header)} columns but the rows have {n_cols}",
            hint="make the header row match the data",
        )
    try:
        source: io.StringIO | Path = path
        if decimal_comma:
            source = io.StringIO(path.read_text(encoding="utf-8-sig").replace(",", "."))
        table = np.loadtxt(
            source,
            dtype=np.float64,
            delimiter=delimiter,
            comments=("#", "//"),
            skiprows=skip,
            ndmin=2,
            encoding="utf-8-sig",
        )
    except ValueError as exc:
        detail = re.sub(r";? *use `usecols`.*", "", str(exc).splitlines()[0] if str(exc) else "").strip()
        raise InputError(
            f"{path.name}: malformed row ({detail})",
            hint="every row needs the same number of numeric columns; a short last row means a truncated file",
        ) from None
    if table.shape[0] == 0:
        raise InputError(f"{path.name}: no rows of numbers found")
    names = header if header is not None else ["x", "y", "z"] + [f"column_{i + 1}" for i in range(3, n_cols)]
    roles = [_ALIASES.get(n.lower(), "") if header is not None else n for n in names]
    col = {role: i for i, role in enumerate(roles) if role}
    points = table[:, [col["x"], col["y"], col["z"]]]
    normals = table[:, [col["nx"], col["ny"], col["nz"]]] if {"nx", "ny", "nz"} <= col.keys() else None
    colors = None
    used = {"x", "y", "z"} | ({"nx", "ny", "nz"} if normals is not None else set())
    if {"red", "green", "blue"} <= col.keys():
        colors = colors_to_uint8(table[:, [col["red"], col["green"], col["blue"]]], path.name)
        used |= {"red", "green", "blue"}
    fields: dict[str, np.ndarray] = {}
    for i, (name, role) in enumerate(zip(names, roles, strict=True)):
        if role in used and col.get(role) == i:
            continue
        fields[field_name(name, set(fields) | RESERVED)] = table[:, i]
    return TextTable(points, normals, colors, fields)


def format_text_points(
    points: np.ndarray,
    *,
    normals: np.ndarray | None,
    colors: np.ndarray | None,
    fields: dict[str, np.ndarray],
    delimiter: str,
    header: bool,
) -> str:
    """The text of a point table: floats with 17 significant digits (exact float64 round trip)."""
    names = ["x", "y", "z"]
    blocks = [points]
    formats = ["%.17g"] * 3
    if normals is not None:
        names += ["nx", "ny", "nz"]
        blocks.append(normals)
        formats += ["%.17g"] * 3
    if colors is not None:
        names += ["red", "green", "blue"]
        blocks.append(colors.astype(np.float64))
        formats += ["%d"] * 3
    for name, values in fields.items():
        names.append(name)
        blocks.append(values[:, None])
        formats.append("%.17g")
    out = io.StringIO()
    np.savetxt(
        out,
        np.hstack(blocks),
        fmt=formats,
        delimiter=delimiter,
        header=delimiter.join(names) if header else "",
        comments="",
    )
    return out.getvalue()
