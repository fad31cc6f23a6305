"""PLY: vertex elements with every scalar property, written as float64.

Shared by point clouds and meshes. trimesh's PLY writer stores coordinates as float32 (7.6e-6 mm
steps at 100 mm) and Open3D's drops unknown vertex properties, so PLY is read, and written as
text, with ``plyfile``, which keeps float64 and any number of named scalar properties. Binary
files are written here, byte for byte the file ``plyfile`` writes (tested): it writes a face list
one Python call per face (~6 s for the 3.6 M triangles of a 2 MP structured-light scan), where
numpy writes the records in bulk.
"""

from __future__ import annotations

import keyword
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from asbuilt.errors import InputError

# Names PointCloud keeps for coordinates, normals and colours: a lone foreign property of one of
# these names (a "red" without "green") becomes a field named "red_2".
RESERVED = frozenset({"x", "y", "z", "nx", "ny", "nz", "red", "green", "blue"})
_NORMAL_NAMES = (("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"))
_COLOR_NAMES = (("red", "green", "blue"), ("diffuse_red", "diffuse_green", "diffuse_blue"), ("r", "g", "b"))


@dataclass(frozen=True, slots=True)
class PlyVertices:
    """What a PLY file's vertex element holds, coordinates in the file's own units."""

    points: np.ndarray
    normals: np.ndarray | None
    colors: np.ndarray | None
    fields: dict[str, np.ndarray]


def field_name(raw: str, taken: set[str]) -> str:
    """A Python identifier for a foreign property name (``scalar_Intensity`` stays, ``1st`` -> ``f_1st``)."""
    name = re.sub(r"\W", "_", raw) or "field"
    if name[0].isdigit() or keyword.iskeyword(name):
        name = "f_" + name
    base, i = name, 2
    while name in taken:
        name = f"{base}_{i}"
        i += 1
    return name


def colors_to_uint8(rgb: np.ndarray, source: str) -> np.ndarray:
    """(N, 3) colours of any stored type -> (N, 3) uint8.

    uint8 as is; wider integers scaled from their type's range (uint16 0..65535 -> 0..255); floats
    taken as fractions in [0, 1] when no value exceeds 1, else as 0..255 values.
    """
    if rgb.dtype == np.uint8:
        return rgb
    if np.issubdtype(rgb.dtype, np.integer):
        top = float(np.iinfo(rgb.dtype).max) if rgb.dtype.itemsize > 1 else 255.0
        if top > 255.0 and rgb.size and rgb.max() <= 255:
            top = 255.0  # integers stored wide but holding 0..255 values
        return np.round(np.clip(rgb.astype(np.float64), 0.0, top) * (255.0 / top)).astype(np.uint8)
    values = np.nan_to_num(rgb.astype(np.float64))
    if values.size and values.max() <= 1.0:
        values = values * 255.0
    if values.size and (values.min() < 0.0 or values.max() > 255.0):
        raise InputError(f"{source}: colour values outside 0..255 ({values.min():.4g}..{values.max():.4g})")
    return np.round(values).astype(np.uint8)


def _first_triplet(names: set[str], options: tuple[tuple[str, str, str], ...]) -> tuple[str, str, str] | None:
    for triplet in options:
        if all(n in names for n in triplet):
            return triplet
    return None


def _check_no_trailing_data(path: Path, ply: Any) -> None:
    """Raise when a binary PLY of fixed-size rows holds more bytes than its header declares.

    plyfile reads the declared number of rows and stops: a header whose vertex count is too small (a
    writer that wrote the count before the data was complete, two files joined) would lose the rest of
    the points without a word. Files with list properties (faces) have no fixed size and are not checked.
    """
    from plyfile import PlyListProperty

    if ply.text or any(isinstance(prop, PlyListProperty) for el in ply.elements for prop in el.properties):
        return
    with open(path, "rb") as handle:
        head = handle.read(1 << 16)
    end = re.search(rb"(?m)^end_header[ \t]*\r?\n", head)
    if end is None:
        return
    rows = [np.dtype(el.dtype(ply.byte_order)).itemsize for el in ply.elements]
    expected = end.end() + sum(el.count * row for el, row in zip(ply.elements, rows, strict=True))
    size = path.stat().st_size
    if size - expected >= min(rows, default=1):  # a stray newline after the data loses nothing
        counts = ", ".join(f"{el.count} {el.name}" for el in ply.elements)
        raise InputError(
            f"{path.name}: {size - expected} bytes follow the {counts} rows its header declares: the header's "
            "count is wrong, or files were joined",
            hint="export the file again (the points beyond the declared count would be lost)",
        )


def read_ply(path: Path) -> PlyVertices:
    """Read the vertex element of a PLY file (a mesh's faces are ignored).

    Raises
    ------
    InputError
        No vertex element, no x/y/z properties, zero vertices; plyfile's own errors propagate to the
        caller's :func:`~asbuilt.io._files.engine_errors`.
    """
    from plyfile import PlyData, PlyListProperty

    ply = PlyData.read(str(path))
    _check_no_trailing_data(path, ply)
    elements = {el.name: el for el in ply.elements}
    if "vertex" not in elements:
        raise InputError(
            f"{path.name}: the PLY file has no 'vertex' element (it has: {', '.join(elements) or 'none'})",
            hint="export the points as vertices",
        )
    vertex = elements["vertex"]
    data = vertex.data
    scalar = [p.name for p in vertex.properties if not isinstance(p, PlyListProperty)]
    names = set(scalar)
    if not {"x", "y", "z"} <= names:
        raise InputError(f"{path.name}: the PLY vertex element has no x, y, z properties (has {sorted(names)})")
    if len(data) == 0:
        raise InputError(
            f"{path.name}: the PLY file holds 0 vertices (a header without data)",
            hint="the file was written empty; export the points again",
        )
    points = np.column_stack([np.asarray(data[c], dtype=np.float64) for c in ("x", "y", "z")])
    used = {"x", "y", "z"}
    normals = None
    triplet = _first_triplet(names, _NORMAL_NAMES)
    if triplet is not None:
        normals = np.column_stack([np.asarray(data[c], dtype=np.float64) for c in triplet])
        used |= set(triplet)
    colors = None
    triplet = _first_triplet(names, _COLOR_NAMES)
    if triplet is not None:
        colors = colors_to_uint8(np.column_stack([np.asarray(data[c]) for c in triplet]), path.name)
        used |= set(triplet)
    fields: dict[str, np.ndarray] = {}
    for raw in scalar:
        if raw in used:
            continue
        fields[field_name(raw, set(fields) | RESERVED)] = np.asarray(data[raw], dtype=np.float64)
    return PlyVertices(points, normals, colors, fields)


_PLY_FACE = np.dtype([("count", "u1"), ("vertex_indices", "<i4", (3,))])
_PLY_TYPES = {"<f8": "double", "u1": "uchar"}
#: rows converted and written at a time (at most ~26 MB of records)
CHUNK_ROWS = 1 << 19


def write_ply(
    path: Path,
    points: np.ndarray,
    *,
    normals: np.ndarray | None = None,
    colors: np.ndarray | None = None,
    fields: dict[str, np.ndarray] | None = None,
    faces: np.ndarray | None = None,
    binary: bool = True,
    comments: tuple[str, ...] = (),
) -> None:
    """Write vertices (float64 x, y, z, normals and fields; uint8 colours) and optional triangles.

    ``path`` is written directly: callers pass the temporary path of an atomic write. Binary files
    are little-endian, faces an int32 ``vertex_indices`` list with a uchar count.
    """
    columns: list[tuple[str, str]] = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    values: list[np.ndarray] = [points[:, 0], points[:, 1], points[:, 2]]
    if normals is not None:
        columns += [("nx", "<f8"), ("ny", "<f8"), ("nz", "<f8")]
        values += [normals[:, 0], normals[:, 1], normals[:, 2]]
    if colors is not None:
        columns += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        values += [colors[:, 0], colors[:, 1], colors[:, 2]]
    for name, field in (fields or {}).items():
        columns.append((name, "<f8"))
        values.append(field)
    if not binary:
        _write_ply_text(path, points.shape[0], columns, values, faces, comments)
        return
    header = ["ply", "format binary_little_endian 1.0", *(f"comment {c}" for c in comments),
              f"element vertex {points.shape[0]}", *(f"property {_PLY_TYPES[t]} {n}" for n, t in columns)]
    if faces is not None:
        header += [f"element face {faces.shape[0]}", "property list uchar int vertex_indices"]
    with path.open("wb") as handle:
        handle.write(("\n".join([*header, "end_header"]) + "\n").encode("ascii"))
        for start in range(0, points.shape[0], CHUNK_ROWS):
            rows = slice(start, start + CHUNK_ROWS)
            vertex = np.empty(len(points[rows]), dtype=columns)
            for (name, _), column in zip(columns, values, strict=True):
                vertex[name] = column[rows]
            vertex.tofile(handle)
        for start in range(0, 0 if faces is None else faces.shape[0], CHUNK_ROWS):
            assert faces is not None
            chunk = faces[start:start + CHUNK_ROWS]
            face = np.empty(len(chunk), dtype=_PLY_FACE)
            face["count"] = 3
            face["vertex_indices"] = chunk
            face.tofile(handle)


def _write_ply_text(path: Path, n: int, columns: list[tuple[str, str]], values: list[np.ndarray],
                    faces: np.ndarray | None, comments: tuple[str, ...]) -> None:
    """ASCII PLY through plyfile."""
    from plyfile import PlyData, PlyElement

    vertex = np.empty(n, dtype=columns)
    for (name, _), column in zip(columns, values, strict=True):
        vertex[name] = column
    elements = [PlyElement.describe(vertex, "vertex")]
    if faces is not None:
        face = np.empty(faces.shape[0], dtype=[("vertex_indices", "i4", (3,))])
        face["vertex_indices"] = faces
        elements.append(PlyElement.describe(face, "face", len_types={"vertex_indices": "u1"}))
    PlyData(elements, text=True, byte_order="<", comments=list(comments)).write(str(path))
