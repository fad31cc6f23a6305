"""Reading and writing point clouds: PLY, PCD, XYZ/CSV/TXT and E57.

Units are declared, never guessed: coordinates are multiplied by ``mm_per_unit(units)`` on reading
and divided by it on writing (no point format here stores its length unit; the E57 standard says
metres, so pass ``units="m"`` for E57 files from scanners and for E57 files meant for other tools).
A cloud whose size looks about 1000x off for its declared units gets a
:class:`~asbuilt.errors.UnitsWarning` naming ``--units``.

Points keep their order and count: a row whose coordinates are not finite (NaN, or infinity from a
broken exporter) becomes a NaN row. A file with no finite point at all is an error.

Engines and precision (round trip of coordinates):

====== ================================================ ===========================================
format engine                                           precision kept
====== ================================================ ===========================================
PLY    ``plyfile`` (every vertex scalar property kept)   float64: exact
PCD    Open3D tensor I/O (``open3d.t.io``) for reading   float64: exact; ASCII PCD is written here
       and binary writing                               with 17 digits (Open3D's ASCII writer keeps 10)
XYZ    numpy                                            17 significant digits: exact
E57    ``pye57`` (all scans merged, poses applied)      pye57 writes float32: ~8e-6 mm at 100 mm
====== ================================================ ===========================================
"""

from __future__ import annotations

import json
import logging
import struct
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from asbuilt.errors import AsbuiltWarning, InputError, InvalidValueError
from asbuilt.geometry import PointCloud
from asbuilt.geometry._arrays import finite_rows
from asbuilt.io._files import PathLike, engine_errors, expect_kind, format_of, input_file, output_file, write_errors
from asbuilt.io._ply import RESERVED, colors_to_uint8, field_name, read_ply, write_ply
from asbuilt.io._text import format_text_points, read_text_points
from asbuilt.io.atomic import atomic_path, atomic_write_bytes, atomic_write_text
from asbuilt.units import check_extent_plausible, mm_per_unit

__all__ = ["POINT_CLOUD_READ_FORMATS", "POINT_CLOUD_WRITE_FORMATS", "read_point_cloud", "write_point_cloud"]

logger = logging.getLogger(__name__)

POINT_CLOUD_READ_FORMATS: tuple[str, ...] = ("ply", "pcd", "xyz", "csv", "txt", "e57")
"""Extensions :func:`read_point_cloud` accepts (without the dot)."""

POINT_CLOUD_WRITE_FORMATS: tuple[str, ...] = ("ply", "pcd", "xyz", "csv", "txt", "e57", "glb")
"""Extensions :func:`write_point_cloud` writes."""

_TEXT_FORMATS = ("xyz", "csv", "txt")
_READ_HINT = "the file is corrupt, truncated or not a point cloud; export it again"
_OPEN3D_NAMES = frozenset({"positions", "normals", "colors"})


# ------------------------------------------------------------------------------------------------ read


def read_point_cloud(path: PathLike, *, units: str = "mm", format: str | None = None) -> PointCloud:
    """Read a point cloud file into millimetres.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.ply``, ``.pcd``, ``.xyz``, ``.csv``, ``.txt`` or ``.e57`` file. A mesh PLY is read as
        its vertices.
    units : {"mm", "m", "in", "cm", "um"}
        The length unit the file's coordinates are in (declared by the user, never guessed).
    format : str, optional
        Read as this format (``"ply"``...) whatever the extension says.

    Returns
    -------
    PointCloud
        ``points_mm (N, 3) float64`` in mm, in file order, NaN rows where the file had non-finite
        coordinates; normals and colours when the file has them; every other per-point scalar (PLY
        vertex properties, PCD fields, named text columns, E57 intensity) in ``fields``.

    Raises
    ------
    InputError
        Missing, empty, truncated, corrupt or wrong-format file; unknown extension; unknown unit;
        no finite point.

    Warns
    -----
    UnitsWarning
        The cloud spans less than 0.5 mm or more than 50 m after conversion: the declared ``units``
        are probably wrong (the message names ``--units``).
    """
    scale = mm_per_unit(units)
    p = input_file(path, "point cloud")
    fmt = format_of(p, format, POINT_CLOUD_READ_FORMATS, "point cloud")
    with engine_errors(p, "point cloud", hint=_READ_HINT):
        if fmt == "ply":
            expect_kind(p, "PLY file", allowed=("PLY file",))
            ply = read_ply(p)
            points, normals, colors, fields = ply.points, ply.normals, ply.colors, ply.fields
        elif fmt == "pcd":
            expect_kind(p, "PCD file", allowed=("PCD file",))
            points, normals, colors, fields = _read_pcd(p)
        elif fmt == "e57":
            expect_kind(p, "E57 file", allowed=("E57 file",))
            points, normals, colors, fields = _read_e57(p)
        else:
            expect_kind(p, f"{fmt.upper()} point table", allowed=())
            table = read_text_points(p)
            points, normals, colors, fields = table.points, table.normals, table.colors, table.fields
        cloud = _to_cloud(p, points * scale, normals, colors, fields)
    low, high = cloud.bounds_mm()
    check_extent_plausible(float(np.linalg.norm(high - low)), source=p.name, declared=units)
    return cloud


def _to_cloud(
    path: Path,
    points_mm: np.ndarray,
    normals: np.ndarray | None,
    colors: np.ndarray | None,
    fields: dict[str, np.ndarray],
) -> PointCloud:
    """Build the cloud: non-finite rows become NaN rows; no finite point is an error."""
    points_mm = np.array(points_mm, dtype=np.float64)
    bad = ~finite_rows(points_mm)
    points_mm[bad] = np.nan
    if bad.all():
        raise InputError(
            f"{path.name}: no valid points (all {points_mm.shape[0]} have NaN or infinite coordinates)"
            if points_mm.shape[0]
            else f"{path.name}: no valid points (the file holds no points)",
            hint="export the cloud again; check that the scan was not empty",
        )
    if normals is not None:
        normals = np.where(np.isinf(normals), np.nan, normals)
    fields = {k: np.where(np.isinf(v), np.nan, v) for k, v in fields.items()}
    if bad.any():
        logger.info(
            "%s: %d of %d points have no finite coordinates (kept as NaN rows)", path.name, int(bad.sum()), bad.size
        )
    return PointCloud(points_mm, normals, colors, fields)


def _pcd_header(path: Path) -> dict[str, Any]:
    """Parse a PCD header for diagnostics (Open3D reports failure only as an empty cloud).

    Returns the header's keys (upper case) with their words, plus ``_end`` (byte offset of the data).
    """
    with path.open("rb") as fh:
        head = fh.read(65536)
    info: dict[str, Any] = {}
    offset = 0
    for raw in head.splitlines(keepends=True):
        offset += len(raw)
        line = raw.decode("ascii", errors="replace").strip()
        if not line or line.startswith("#"):
            continue
        key, _, rest = line.partition(" ")
        info[key.upper()] = rest.split()
        if key.upper() == "DATA":
            info["_end"] = offset
            return info
    raise InputError(
        f"{path.name}: not a PCD file, or its header is incomplete (no DATA line)",
        hint="a PCD file starts with VERSION, FIELDS, SIZE, TYPE, COUNT, WIDTH, HEIGHT, POINTS and DATA lines",
    )


def _read_pcd(path: Path) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, dict[str, np.ndarray]]:
    info = _pcd_header(path)
    try:
        n_points = int(info.get("POINTS", [None])[0] or int(info["WIDTH"][0]) * int(info["HEIGHT"][0]))
    except (KeyError, ValueError, IndexError):
        raise InputError(f"{path.name}: the PCD header has no valid POINTS (or WIDTH and HEIGHT) line") from None
    if n_points == 0:
        raise InputError(f"{path.name}: the PCD file holds 0 points", hint="export the cloud again")
    data_kind = (info["DATA"] or ["?"])[0].lower()
    counts = info.get("COUNT", ["1"] * len(info.get("FIELDS", [])))
    try:
        row = sum(int(s) * int(c) for s, c in zip(info["SIZE"], counts, strict=True))
        columns = sum(int(c) for c in counts)
    except (KeyError, ValueError):
        raise InputError(f"{path.name}: the PCD header's SIZE and COUNT lines are missing or malformed") from None
    if data_kind == "binary":
        expected = info["_end"] + row * n_points
        actual = path.stat().st_size
        if actual < expected:
            raise InputError(
                f"{path.name}: the PCD file is truncated ({actual} bytes, its header promises {expected})",
                hint="copy or export the file again",
            )
    elif data_kind == "ascii":
        # Open3D reads a cut-off ASCII PCD without complaint, filling missing values with garbage.
        with path.open("rb") as fh:
            fh.seek(info["_end"])
            rows = [line for line in fh.read().splitlines() if line.strip()]
        if len(rows) < n_points or len(rows[-1].split()) != columns:
            raise InputError(
                f"{path.name}: the PCD file is truncated ({len(rows)} rows, the last with "
                f"{len(rows[-1].split()) if rows else 0} values; its header promises {n_points} rows of {columns})",
                hint="copy or export the file again",
            )

    import open3d as o3d

    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        pcd = o3d.t.io.read_point_cloud(path, format="pcd", remove_nan_points=False, remove_infinite_points=False)
    attributes = {name: pcd.point[name].numpy() for name in pcd.point}
    if "positions" not in attributes or attributes["positions"].shape[0] == 0:
        raise InputError(
            f"{path.name}: Open3D could not read the PCD data (DATA {data_kind}, {n_points} points declared)",
            hint=_READ_HINT,
        )
    points = attributes.pop("positions").astype(np.float64)
    normals = attributes.pop("normals").astype(np.float64) if "normals" in attributes else None
    colors = colors_to_uint8(attributes.pop("colors"), path.name) if "colors" in attributes else None
    fields: dict[str, np.ndarray] = {}
    for name, values in attributes.items():
        columns = values.reshape(values.shape[0], -1)
        for j in range(columns.shape[1]):
            label = name if columns.shape[1] == 1 else f"{name}_{j}"
            fields[field_name(label, set(fields) | RESERVED)] = columns[:, j].astype(np.float64)
    return points, normals, colors, fields


def _check_e57_header(path: Path) -> None:
    """E57's fixed 48-byte header: signature and physical length (pye57's errors are cryptic)."""
    size = path.stat().st_size
    with path.open("rb") as fh:
        head = fh.read(48)
    if len(head) < 48 or not head.startswith(b"ASTM-E57"):
        raise InputError(f"{path.name}: not an E57 file (no ASTM-E57 signature)", hint=_READ_HINT)
    physical_length = struct.unpack_from("<Q", head, 16)[0]
    if physical_length != size:
        raise InputError(
            f"{path.name}: the E57 file is truncated or padded ({size} bytes, its header says {physical_length})",
            hint="copy or export the file again",
        )


def _read_e57(path: Path) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, dict[str, np.ndarray]]:
    """All scans merged in the file's common frame; invalid points kept as NaN rows."""
    _check_e57_header(path)
    import pye57

    e57 = pye57.E57(str(path), mode="r")
    try:
        if e57.scan_count == 0:
            raise InputError(f"{path.name}: the E57 file holds no scans")
        parts: list[tuple[np.ndarray, np.ndarray | None, np.ndarray]] = []
        for index in range(e57.scan_count):
            header = e57.get_header(index)
            raw = e57.read_scan_raw(index, ignore_unsupported_fields=True)
            parts.append(_e57_scan(path, raw, header))
    finally:
        e57.close()
    points = np.vstack([pt for pt, _, _ in parts])
    colors = None
    if all(c is not None for _, c, _ in parts):
        colors = np.vstack([c for _, c, _ in parts if c is not None])
    elif any(c is not None for _, c, _ in parts):
        logger.warning("%s: only some scans have colours; colours dropped", path.name)
    fields: dict[str, np.ndarray] = {}
    if any(np.isfinite(i).any() for _, _, i in parts):
        fields["intensity"] = np.concatenate([i for _, _, i in parts])
    return points, None, colors, fields


def _e57_scan(path: Path, raw: dict[str, np.ndarray], header: Any) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    if all(f"cartesian{c}" in raw for c in "XYZ"):
        local = np.column_stack([raw[f"cartesian{c}"] for c in "XYZ"]).astype(np.float64)
        invalid = raw.get("cartesianInvalidState")
    elif all(k in raw for k in ("sphericalRange", "sphericalAzimuth", "sphericalElevation")):
        r = raw["sphericalRange"].astype(np.float64)
        az = raw["sphericalAzimuth"].astype(np.float64)
        el = raw["sphericalElevation"].astype(np.float64)
        local = np.column_stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)])
        invalid = raw.get("sphericalInvalidState")
    else:
        raise InputError(f"{path.name}: an E57 scan has neither cartesian nor spherical coordinates")
    rotation = np.asarray(header.rotation_matrix, dtype=np.float64)
    translation = np.asarray(header.translation, dtype=np.float64)
    points = local @ rotation.T + translation
    if invalid is not None:
        points[np.asarray(invalid) != 0] = np.nan
    colors = None
    if all(f"color{c}" in raw for c in ("Red", "Green", "Blue")):
        colors = colors_to_uint8(np.column_stack([raw[f"color{c}"] for c in ("Red", "Green", "Blue")]), path.name)
    intensity = np.full(points.shape[0], np.nan)
    if "intensity" in raw:
        intensity = raw["intensity"].astype(np.float64)
        if "isIntensityInvalid" in raw:
            intensity[np.asarray(raw["isIntensityInvalid"]) != 0] = np.nan
    return points, colors, intensity


# ----------------------------------------------------------------------------------------------- write


def write_point_cloud(path: PathLike, cloud: PointCloud, *, binary: bool = True, units: str = "mm") -> None:
    """Write a point cloud, atomically, in the format its extension names.

    Parameters
    ----------
    path : str or os.PathLike
        Target ``.ply``, ``.pcd``, ``.xyz``, ``.csv``, ``.txt``, ``.e57`` or ``.glb`` file (GLB: for
        viewers; a glTF point primitive with float32 positions and RGBA8 vertex colours; NaN rows,
        normals and fields are not written).
    cloud : PointCloud
        The points (NaN rows are written as NaN, or as invalid points in E57).
    binary : bool
        Binary PLY / PCD (default) or ASCII. Text tables are always text, E57 always binary.
    units : {"mm", "m", "in", "cm", "um"}
        Unit of the written coordinates (the file records none; PLY gets a comment line).

    Notes
    -----
    Every format keeps x, y, z in float64 except E57 (float32, by pye57). PLY, PCD and text tables
    keep normals, colours and every field (float64). E57 keeps colours and the ``intensity`` field
    only; dropping anything else is warned about (:class:`~asbuilt.errors.AsbuiltWarning`).

    Raises
    ------
    InvalidValueError
        The cloud has no finite point, or a field name the format cannot hold.
    InputError
        Unsupported extension, missing folder, or the write failed (the target is then untouched).
    """
    if not isinstance(cloud, PointCloud):
        raise InvalidValueError(f"write_point_cloud: expected a PointCloud, got {type(cloud).__name__}")
    p = output_file(path)
    fmt = format_of(p, None, POINT_CLOUD_WRITE_FORMATS, "point cloud")
    scale = mm_per_unit(units)
    if not cloud.valid_mask.any():
        raise InvalidValueError(
            f"write_point_cloud: {p.name}: the cloud has no finite points, nothing a reader could use"
        )
    points = cloud.points_mm / scale
    fields = dict(cloud.fields)
    if fmt == "e57":
        dropped = (["normals"] if cloud.normals is not None else []) + [f for f in fields if f != "intensity"]
        if dropped:
            warnings.warn(
                f"{p.name}: E57 (through pye57) keeps colours and intensity only; not written: {', '.join(dropped)}",
                AsbuiltWarning,
                stacklevel=2,
            )
    with write_errors(p, "point cloud"):
        if fmt == "ply":
            with atomic_path(p) as tmp:
                write_ply(
                    tmp,
                    points,
                    normals=cloud.normals,
                    colors=cloud.colors,
                    fields=fields,
                    binary=binary,
                    comments=(f"asbuilt: coordinates in {units}",),
                )
        elif fmt == "pcd":
            _write_pcd(p, points, cloud.normals, cloud.colors, fields, binary=binary)
        elif fmt == "e57":
            _write_e57(p, points, cloud, units)
        elif fmt == "glb":
            _write_glb(p, points, cloud)
        else:
            delimiter = "," if fmt == "csv" else " "
            extra = cloud.normals is not None or cloud.colors is not None or bool(fields)
            text = format_text_points(
                points,
                normals=cloud.normals,
                colors=cloud.colors,
                fields=fields,
                delimiter=delimiter,
                header=fmt != "xyz" or extra,
            )
            atomic_write_text(p, text)


def _write_glb(path: Path, points: np.ndarray, cloud: PointCloud) -> None:
    """A binary glTF 2.0 file with one point primitive: float32 positions and RGBA8 vertex colours.

    Written by hand: the layout is fixed (a 12-byte header, a JSON chunk and a binary chunk, glTF 2.0
    section 4.4) and trimesh's exporter, used first, spent ~1.2 s on a million points (its import,
    and ``tolist`` conversions) where writing the two arrays takes ~0.05 s.
    """
    valid = cloud.valid_mask
    xyz = np.ascontiguousarray(points[valid], dtype="<f4")
    n = xyz.shape[0]
    attributes = {"POSITION": 0}
    views = [{"buffer": 0, "byteOffset": 0, "byteLength": xyz.nbytes, "target": 34962}]
    # column by column: numpy's axis-0 min/max over (N, 3) rows is ~8x slower (same values)
    accessors: list[dict[str, object]] = [{
        "bufferView": 0, "componentType": 5126, "count": n, "type": "VEC3",
        "min": [float(xyz[:, k].min()) for k in range(3)], "max": [float(xyz[:, k].max()) for k in range(3)],
    }]  # fmt: skip
    blobs = [xyz.tobytes()]
    if cloud.colors is not None:
        rgba = np.empty((n, 4), dtype=np.uint8)
        rgba[:, :3] = cloud.colors[valid]
        rgba[:, 3] = 255
        attributes["COLOR_0"] = 1
        views.append({"buffer": 0, "byteOffset": xyz.nbytes, "byteLength": rgba.nbytes, "target": 34962})
        accessors.append({"bufferView": 1, "componentType": 5121, "normalized": True, "count": n, "type": "VEC4"})
        blobs.append(rgba.tobytes())
    binary = b"".join(blobs)  # float32 triples and RGBA quads: every element 4-byte aligned
    document = {
        "asset": {"version": "2.0", "generator": "asbuilt"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": attributes, "mode": 0}]}],  # mode 0: POINTS
        "buffers": [{"byteLength": len(binary)}], "bufferViews": views, "accessors": accessors,
    }  # fmt: skip
    text = json.dumps(document, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    data = b"".join([
        struct.pack("<4sII", b"glTF", 2, total),
        struct.pack("<I4s", len(text), b"JSON"), text,
        struct.pack("<I4s", len(binary), b"BIN\0"), binary,
    ])  # fmt: skip
    atomic_write_bytes(path, data)


def _write_pcd(
    path: Path,
    points: np.ndarray,
    normals: np.ndarray | None,
    colors: np.ndarray | None,
    fields: dict[str, np.ndarray],
    *,
    binary: bool,
) -> None:
    clash = _OPEN3D_NAMES & fields.keys()
    if clash:
        raise InvalidValueError(f"write_point_cloud: PCD cannot hold fields named {sorted(clash)}; rename them")
    if not binary:
        # Open3D's ASCII PCD writer keeps 10 significant digits (5e-9 mm at 100 mm): written here
        # with 17, which round-trips float64 exactly. Field layout as Open3D writes it.
        atomic_write_text(path, _pcd_ascii(points, normals, colors, fields))
        return
    import open3d as o3d

    tensor = o3d.core.Tensor.from_numpy
    cloud = o3d.t.geometry.PointCloud(tensor(np.array(points, dtype=np.float64, order="C")))
    if normals is not None:
        cloud.point["normals"] = tensor(np.array(normals, dtype=np.float64, order="C"))
    if colors is not None:
        cloud.point["colors"] = tensor(np.array(colors, dtype=np.uint8, order="C"))
    for name, values in fields.items():
        cloud.point[name] = tensor(np.array(values, dtype=np.float64).reshape(-1, 1))
    with atomic_path(path) as tmp, o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        if not o3d.t.io.write_point_cloud(tmp, cloud, write_ascii=False, compressed=False):
            raise InputError(f"{path.name}: Open3D failed to write the PCD file")


def _pcd_ascii(
    points: np.ndarray, normals: np.ndarray | None, colors: np.ndarray | None, fields: dict[str, np.ndarray]
) -> str:
    names = ["x", "y", "z"]
    blocks = [points]
    sizes, types, formats = ["8"] * 3, ["F"] * 3, ["%.17g"] * 3
    if normals is not None:
        names += ["normal_x", "normal_y", "normal_z"]
        blocks.append(normals)
        sizes, types, formats = sizes + ["8"] * 3, types + ["F"] * 3, formats + ["%.17g"] * 3
    if colors is not None:
        rgb = (colors[:, 0].astype(np.uint32) << 16) | (colors[:, 1].astype(np.uint32) << 8) | colors[:, 2]
        names.append("rgb")
        blocks.append(rgb[:, None].astype(np.float64))
        sizes, types, formats = sizes + ["4"], types + ["U"], formats + ["%d"]
    for name, values in fields.items():
        names.append(name)
        blocks.append(values[:, None])
        sizes, types, formats = sizes + ["8"], types + ["F"], formats + ["%.17g"]
    n = points.shape[0]
    header = "\n".join([
        "# .PCD v0.7 - Point Cloud Data file format",
        "VERSION 0.7",
        "FIELDS " + " ".join(names),
        "SIZE " + " ".join(sizes),
        "TYPE " + " ".join(types),
        "COUNT " + " ".join("1" for _ in names),
        f"WIDTH {n}",
        "HEIGHT 1",
        "VIEWPOINT 0 0 0 1 0 0 0",
        f"POINTS {n}",
        "DATA ascii",
    ])  # fmt: skip
    import io

    body = io.StringIO()
    np.savetxt(body, np.hstack(blocks), fmt=formats, delimiter=" ")
    return header + "\n" + body.getvalue()


def _write_e57(path: Path, points: np.ndarray, cloud: PointCloud, units: str) -> None:
    valid = np.isfinite(points).all(axis=1)
    xyz = np.where(valid[:, None], points, 0.0)
    data: dict[str, np.ndarray] = {
        "cartesianX": xyz[:, 0].copy(),
        "cartesianY": xyz[:, 1].copy(),
        "cartesianZ": xyz[:, 2].copy(),
    }
    if not valid.all():
        data["cartesianInvalidState"] = np.where(valid, 0, 2).astype(np.int8)
    if "intensity" in cloud.fields:
        data["intensity"] = np.nan_to_num(np.asarray(cloud.fields["intensity"], dtype=np.float64))
    if cloud.colors is not None:
        for i, c in enumerate(("Red", "Green", "Blue")):
            data[f"color{c}"] = cloud.colors[:, i].copy()
    import pye57

    with atomic_path(path) as tmp:
        e57 = pye57.E57(str(tmp), mode="w")
        try:
            e57.write_scan_raw(data, name=f"asbuilt ({units})")
        finally:
            e57.close()
