"""Reading and writing triangle meshes: STL, OBJ, PLY, OFF, 3MF, glTF/GLB.

Reading goes through ``trimesh.load(..., force="mesh", process=False)``: vertices are neither merged
nor reordered, scenes (OBJ groups, 3MF build items, glTF nodes) are merged into one mesh with their
placements applied, polygons are split into triangles. STL is checked here first (its length and
``endsolid``), because trimesh returns an empty mesh for a truncated or foreign STL without saying why.

Units are declared, never guessed. STL, OBJ, PLY, OFF and glTF store no unit: their coordinates are
taken in ``units`` (millimetres when ``units`` is ``None``; note that the glTF specification says
metres, so pass ``units="m"`` for glTF from other tools). A 3MF file declares its unit in the file and
that unit is used; an explicit, different ``units`` overrides it with a warning.

Writing keeps float64 where the format can: OBJ and OFF are written with 17 decimals, ASCII STL with
Python's shortest round-trip repr, PLY (by ``plyfile``) as float64, 3MF with repr; binary STL and GLB
store float32 (a step of 7.6e-6 mm at 100 mm, 6.1e-5 mm at 1 m).
"""

from __future__ import annotations

import logging
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from asbuilt.errors import InputError, InvalidValueError, UnitsWarning
from asbuilt.geometry import Mesh
from asbuilt.io._files import PathLike, engine_errors, expect_kind, format_of, input_file, output_file, write_errors
from asbuilt.io._ply import CHUNK_ROWS, write_ply
from asbuilt.io.atomic import atomic_path, atomic_write_bytes
from asbuilt.units import check_extent_plausible, mm_per_unit

__all__ = ["MESH_READ_FORMATS", "MESH_WRITE_FORMATS", "read_mesh", "write_mesh"]

logger = logging.getLogger(__name__)

MESH_READ_FORMATS: tuple[str, ...] = ("stl", "obj", "ply", "off", "3mf", "glb", "gltf")
"""Extensions :func:`read_mesh` accepts (without the dot)."""

MESH_WRITE_FORMATS: tuple[str, ...] = ("stl", "obj", "ply", "off", "3mf", "glb")
"""Extensions :func:`write_mesh` writes."""

# 3MF's unit attribute values -> asbuilt's unit names (3MF core specification, "model" element).
_3MF_UNITS = {"micron": "um", "millimeter": "mm", "centimeter": "cm", "inch": "in", "meter": "m"}
_3MF_FOOT_MM = 304.8
_KIND = {
    "stl": ("STL file", ()),
    "obj": ("OBJ file", ()),
    "ply": ("PLY file", ("PLY file",)),
    "off": ("OFF file", ()),
    "3mf": ("3MF file", ("ZIP archive (3MF)",)),
    "glb": ("GLB file", ("GLB file",)),
    "gltf": ("glTF file", ()),
}
_READ_HINT = "the file is corrupt, truncated or not a mesh in the format its extension says; export it again"


def read_mesh(path: PathLike, *, units: str | None = None, format: str | None = None) -> Mesh:
    """Read a triangle mesh file into millimetres.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.stl`` (binary or ASCII), ``.obj``, ``.ply``, ``.off``, ``.3mf``, ``.glb`` or ``.gltf``.
    units : {"mm", "m", "in", "cm", "um"}, optional
        The unit of the file's coordinates. ``None``: millimetres, or for 3MF the unit the file
        declares. Given for a 3MF that declares another unit, it overrides the file (with a warning).
    format : str, optional
        Read as this format whatever the extension says.

    Returns
    -------
    Mesh
        ``vertices_mm (V, 3) float64`` in file order (STL repeats each corner: 3 vertices per
        triangle), ``faces (F, 3) int64``, vertex colours when the file has them.

    Raises
    ------
    InputError
        Missing, empty, truncated, corrupt or wrong-format file; a file with points but no faces (the
        message says to use ``read_point_cloud``); an unknown extension or unit.

    Warns
    -----
    UnitsWarning
        The mesh spans less than 0.5 mm or more than 50 m in mm (names ``--units``), or ``units``
        overrides the unit a 3MF file declares.
    """
    p = input_file(path, "mesh")
    fmt = format_of(p, format, MESH_READ_FORMATS, "mesh")
    expected, allowed = _KIND[fmt]
    with engine_errors(p, "mesh", hint=_READ_HINT):
        expect_kind(p, expected, allowed=allowed)
        if fmt == "stl":
            _check_stl(p)
        file_unit = _3mf_unit(p) if fmt == "3mf" else None
    declared, scale = _resolve_units(p, units, file_unit)
    if fmt == "stl" and _is_exact_binary_stl(p):
        mesh = _read_stl_binary(p, scale)
    else:
        mesh = _read_with_trimesh(p, fmt, expected, scale)
    low, high = mesh.bounds_mm()
    check_extent_plausible(float(np.linalg.norm(high - low)), source=p.name, declared=declared)
    return mesh


def _read_with_trimesh(p: Path, fmt: str, expected: str, scale: float) -> Mesh:
    """Any mesh format through ``trimesh.load(..., force="mesh", process=False)``, scaled to mm."""
    import trimesh

    with engine_errors(p, "mesh", hint=_READ_HINT):
        loaded = trimesh.load(str(p), file_type=fmt, force="mesh", process=False)
        vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
        faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
        if faces.shape[0] == 0:
            if vertices.shape[0] == 0:
                vertices = _points_only(p, fmt)
            if vertices.shape[0] > 0:
                raise InputError(
                    f"{p.name}: holds {vertices.shape[0]} points but no faces: it is a point cloud, not a mesh",
                    hint="read it with read_point_cloud (or pass it where a scan is expected)",
                )
            raise InputError(f"{p.name}: no triangles found (an empty or unreadable {expected})", hint=_READ_HINT)
        mesh = Mesh.from_trimesh(loaded)
    return Mesh(mesh.vertices_mm * scale, mesh.faces, mesh.vertex_colors) if scale != 1.0 else mesh


def _points_only(path: Path, fmt: str) -> np.ndarray:
    """The vertices of a file that has no faces (trimesh drops them when forced to a mesh)."""
    import trimesh

    loaded = trimesh.load(str(path), file_type=fmt, process=False)
    parts = list(loaded.geometry.values()) if isinstance(loaded, trimesh.Scene) else [loaded]
    arrays = [np.asarray(getattr(g, "vertices", np.zeros((0, 3))), dtype=np.float64) for g in parts]
    return np.vstack(arrays) if arrays else np.zeros((0, 3))


def _resolve_units(path: Path, units: str | None, file_unit: tuple[str, float] | None) -> tuple[str, float]:
    """(unit name used, mm per file unit) from the declared ``units`` and the unit a file declares."""
    if file_unit is None:
        name = units if units is not None else "mm"
        return name, mm_per_unit(name)
    if units is None:
        return file_unit
    scale = mm_per_unit(units)
    if abs(scale - file_unit[1]) > 1e-12 * file_unit[1]:
        warnings.warn(
            f"{path.name}: the file declares its unit as {file_unit[0]}, but --units {units} was given; "
            f"using --units {units} (drop --units to use the file's unit)",
            UnitsWarning,
            stacklevel=3,
        )
    return units, scale


def _3mf_unit(path: Path) -> tuple[str, float]:
    """The unit a 3MF file declares on its root model (the specification's default: millimeter)."""
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
        model = "3D/3dmodel.model"
        try:
            rels = archive.read("_rels/.rels").decode("utf-8", errors="replace")
            found = re.search(r'Target="/?([^"]+\.model)"', rels)
            if found:
                model = found.group(1)
        except KeyError:
            pass
        if model not in names:
            raise InputError(f"{path.name}: not a 3MF file (no 3D model part in the archive)", hint=_READ_HINT)
        with archive.open(model) as fh:
            head = fh.read(8192).decode("utf-8", errors="replace")
    found = re.search(r"<(?:\w+:)?model\b[^>]*?\bunit\s*=\s*\"(\w+)\"", head)
    unit = found.group(1).lower() if found else "millimeter"
    if unit == "foot":
        return "ft", _3MF_FOOT_MM
    if unit not in _3MF_UNITS:
        raise InputError(f"{path.name}: unknown 3MF unit {unit!r}", hint="3MF units: " + ", ".join(_3MF_UNITS))
    name = _3MF_UNITS[unit]
    return name, mm_per_unit(name)


def _is_exact_binary_stl(path: Path) -> bool:
    """Is ``path`` a binary STL of exactly 84 + 50 n bytes, n being the count in its header?"""
    with path.open("rb") as fh:
        head = fh.read(84)
    return len(head) == 84 and path.stat().st_size == 84 + 50 * int.from_bytes(head[80:84], "little")


def _read_stl_binary(path: Path, scale: float) -> Mesh:
    """A binary STL as trimesh reads it (``process=False``): 3 vertices per triangle, in file order.

    Read here with numpy because importing trimesh takes longer than the reading: ~1.2 s on this
    machine beyond SciPy (which asbuilt imports anyway), paid by every inspection against an STL
    nominal. The result equals trimesh's (tested); the stored normals and attribute bytes are dropped,
    as trimesh's mesh drops them too. ``path`` must pass :func:`_is_exact_binary_stl`.
    """
    records = np.fromfile(path, dtype=_STL_FACE, offset=84)
    vertices = records["vertices"].reshape(-1, 3).astype(np.float64)
    if not np.isfinite(vertices).all():
        raise InputError(f"{path.name}: the STL has non-finite (NaN or infinite) coordinates", hint=_READ_HINT)
    return Mesh(vertices * scale, np.arange(len(vertices), dtype=np.int64).reshape(-1, 3))


def _check_stl(path: Path) -> None:
    """Binary STL: 84 + 50 n bytes; ASCII STL: ``solid`` ... ``endsolid``. Raise if neither fits."""
    size = path.stat().st_size
    with path.open("rb") as fh:
        head = fh.read(84)
        count = int.from_bytes(head[80:84], "little") if len(head) == 84 else -1
        expected = 84 + 50 * count
        if count >= 0 and size == expected:
            if count == 0:
                raise InputError(f"{path.name}: the binary STL holds 0 triangles", hint="export the mesh again")
            return
        if head.lstrip().lower().startswith(b"solid"):
            fh.seek(max(0, size - 4096))
            tail = fh.read()
            if b"\x00" in head[:80] and count >= 0 and size > expected:
                return  # binary with a header starting "solid" and trailing bytes
            if b"endsolid" not in tail.lower():
                raise InputError(
                    f"{path.name}: the ASCII STL is truncated (no 'endsolid' at its end)",
                    hint="copy or export the file again",
                )
            return
    if count > 0 and size > expected:
        logger.debug("%s: %d bytes after the last STL triangle ignored", path.name, size - expected)
        return
    if count > 0 and size < expected:
        raise InputError(
            f"{path.name}: truncated, or not an STL file ({size} bytes; a binary STL with the {count} "
            f"triangles its header declares has {expected})",
            hint="copy or export the file again",
        )
    raise InputError(f"{path.name}: not an STL file (neither binary nor ASCII STL)", hint=_READ_HINT)


def write_mesh(path: PathLike, mesh: Mesh, *, units: str = "mm", binary: bool = True) -> None:
    """Write a triangle mesh, atomically, in the format its extension names.

    Parameters
    ----------
    path : str or os.PathLike
        Target ``.stl``, ``.obj``, ``.ply``, ``.off``, ``.3mf`` or ``.glb``.
    mesh : Mesh
        The mesh (vertex order and count are kept, except STL which stores 3 corners per triangle).
    units : {"mm", "m", "in", "cm", "um"}
        Unit of the written coordinates. 3MF is always written in millimetres and says so in the file.
    binary : bool
        Binary STL (float32, default) or ASCII STL (exact); binary or ASCII PLY (both float64).

    Raises
    ------
    InvalidValueError
        A mesh without triangles (except to PLY: its vertices), or ``units`` other than mm for 3MF.
    InputError
        Unsupported extension, missing folder, or the write failed (the target is then untouched).
    """
    if not isinstance(mesh, Mesh):
        raise InvalidValueError(f"write_mesh: expected a Mesh, got {type(mesh).__name__}")
    p = output_file(path)
    fmt = format_of(p, None, MESH_WRITE_FORMATS, "mesh")
    scale = mm_per_unit(units)
    if mesh.faces.shape[0] == 0 and fmt != "ply":
        raise InvalidValueError(f"write_mesh: {p.name}: the mesh has no triangles (only PLY can hold its vertices)")
    if fmt == "3mf" and scale != 1.0:
        raise InvalidValueError(
            "write_mesh: 3MF is written in millimetres (the file records its unit); drop units="
            f"{units!r}: readers convert"
        )
    vertices = mesh.vertices_mm / scale
    with write_errors(p, "mesh"):
        if fmt == "stl" and binary:
            with atomic_path(p) as tmp:
                _write_stl_binary(tmp, vertices, mesh.faces)
            return
        if fmt == "ply":
            with atomic_path(p) as tmp:
                write_ply(
                    tmp,
                    vertices,
                    colors=mesh.vertex_colors,
                    faces=mesh.faces,
                    binary=binary,
                    comments=(f"asbuilt: coordinates in {units}",),
                )
            return
        tm = Mesh(vertices, mesh.faces, mesh.vertex_colors).to_trimesh()
        atomic_write_bytes(p, _export(tm, fmt, binary=binary))


_STL_FACE = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attributes", "<u2")])


def _write_stl_binary(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Binary STL: float32 corners, unit normals from the float64 corners (zero for degenerate triangles).

    Written here, byte for byte the file trimesh exports (tested), because trimesh took ~2.5 s for
    the 3.6 M triangles of a 2 MP structured-light scan; numpy writes the 50-byte records in chunks.
    ``path`` is written directly (callers pass the temporary path of an atomic write).
    """
    x, y, z = (np.ascontiguousarray(vertices[:, k]) for k in range(3))
    with path.open("wb") as handle:
        handle.write(bytes(80) + np.uint32(len(faces)).tobytes())
        for start in range(0, len(faces), CHUNK_ROWS):
            chunk = faces[start:start + CHUNK_ROWS]
            record = np.empty(len(chunk), dtype=_STL_FACE)  # not zeros: calloc maps fresh pages each chunk
            record["attributes"] = 0
            (ax, ay, az), (bx, by, bz), (cx, cy, cz) = ((x[i], y[i], z[i]) for i in chunk.T)
            corners = np.empty((len(chunk), 3, 3), np.float32)
            for k, corner in enumerate(((ax, ay, az), (bx, by, bz), (cx, cy, cz))):
                for axis in range(3):
                    corners[:, k, axis] = corner[axis]
            record["vertices"] = corners
            # normal = (b - a) x (c - a), in float64
            ux, uy, uz = bx - ax, by - ay, bz - az
            wx, wy, wz = cx - ax, cy - ay, cz - az
            normal = (uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx)
            length = np.sqrt(normal[0] ** 2 + normal[1] ** 2 + normal[2] ** 2)
            unit = np.empty((len(chunk), 3), np.float32)
            for axis, n in enumerate(normal):
                unit[:, axis] = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
            record["normal"] = unit
            record.tofile(handle)


def _export(tm: Any, fmt: str, *, binary: bool) -> bytes:
    """trimesh's exporter for ``fmt``, with the options that keep precision."""
    if fmt == "stl":
        data = tm.export(file_type="stl" if binary else "stl_ascii")
    elif fmt == "obj":
        data = tm.export(file_type="obj", digits=17, include_normals=False, include_texture=False)
    elif fmt == "off":
        data = tm.export(file_type="off", digits=17)
    else:  # 3mf, glb
        data = tm.export(file_type=fmt)
    return data.encode("utf-8") if isinstance(data, str) else bytes(data)
