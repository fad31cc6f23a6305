"""Exact CAD in and out: STEP and IGES read into a :class:`~asbuilt.cad.CadPart`, STEP written.

Engines: OCCT through OCP (``STEPControl_Reader``, ``IGESControl_Reader``, ``BRepMesh_IncrementalMesh``,
``STEPControl_Writer``). Reading and tessellating use OCP alone; the :class:`~asbuilt.cad.CadPart`
hands its shape out as build123d objects on request (``import build123d`` takes seconds). The
engines load only when a function here is called.

Units. STEP and IGES files declare their length unit, and OCCT converts their coordinates to
millimetres on reading: the file's unit is honoured by default (``units=None``) and recorded in
:attr:`CadPart.units`. Passing ``units`` declares that the numbers in the file are in that unit
whatever the file says (for files exported with a wrong unit): the shape is rescaled and a
:class:`~asbuilt.errors.UnitsWarning` says the file's own unit was overridden. ``write_step`` writes
the unit it is given into the file (``units="in"`` writes inch coordinates and says so).

Tessellation. Each B-rep face is meshed by OCCT with an absolute linear deflection equal to
``chordal_tolerance_mm`` (no triangle is farther than that from its face, measured by OCCT at its
sample points) and an angular deflection of ``angular_tolerance_deg``; any earlier triangulation
stored in the shape is discarded first, so the stated tolerance is the one used. Vertices are then
welded along face seams (positions equal within 1e-9 of the part's size), which makes the mesh of a
closed solid watertight while every triangle keeps the index of its face (``face_ids``). The result is
kept in a cache (:func:`tessellation_cache_dir`) and taken from there when the same file is read again
with the same settings.

OCCT prints its diagnostics to the console; they are silenced while it reads or writes, and its
failures become :class:`~asbuilt.errors.InputError` naming the file. Files are checked for a STEP or
IGES structure and for truncation before OCCT sees them (OCCT crashes the process when asked for
the roots of a file it failed to parse).
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import math
import os
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from asbuilt.cad.part import CadPart
from asbuilt.errors import AsbuiltWarning, InputError, InvalidValueError, UnitsWarning
from asbuilt.geometry import Mesh
from asbuilt.io._files import PathLike, engine_errors, expect_kind, format_of, input_file, output_file, write_errors
from asbuilt.io.atomic import atomic_path
from asbuilt.units import check_extent_plausible, mm_per_unit

__all__ = ["CAD_READ_FORMATS", "CAD_WRITE_FORMATS", "read_cad", "tessellate", "tessellation_cache_dir",
           "write_step"]

logger = logging.getLogger(__name__)

CAD_READ_FORMATS: tuple[str, ...] = ("step", "stp", "iges", "igs")
"""Extensions :func:`read_cad` accepts (without the dot)."""

CAD_WRITE_FORMATS: tuple[str, ...] = ("step", "stp")
"""Extensions :func:`write_step` writes."""

_CACHE_FORMAT = 1  # the layout of a tessellation cache file (its arrays and their names)
#: tessellations the cache keeps at most; the least recently used go first (a CAD file edited and read again,
#: or one written afresh with a new date in its header, as the demo does, is a new entry each time)
CACHE_ENTRIES = 32

# Length unit names as OCCT reports them from STEP files (lower case) and IGES unit names.
_UNIT_NAMES: dict[str, tuple[str, float]] = {
    "millimetre": ("mm", 1.0), "millimeter": ("mm", 1.0), "mm": ("mm", 1.0),
    "metre": ("m", 1000.0), "meter": ("m", 1000.0), "m": ("m", 1000.0),
    "inch": ("in", 25.4), "in": ("in", 25.4),
    "centimetre": ("cm", 10.0), "centimeter": ("cm", 10.0), "cm": ("cm", 10.0),
    "micrometre": ("um", 1e-3), "micrometer": ("um", 1e-3), "micron": ("um", 1e-3), "um": ("um", 1e-3),
    "foot": ("ft", 304.8), "feet": ("ft", 304.8), "ft": ("ft", 304.8),
}  # fmt: skip
# asbuilt unit -> OCCT's "write.step.unit" value
_STEP_WRITE_UNITS = {"mm": "MM", "m": "M", "in": "INCH", "cm": "CM", "um": "UM"}
_READ_HINT = "the file is corrupt, truncated or not a STEP/IGES model; export it again from the CAD system"


@contextmanager
def _occt_quiet() -> Iterator[None]:
    """Detach OCCT's console printers for the block (its messages would reach the user's terminal)."""
    from OCP.Message import Message

    messenger = Message.DefaultMessenger_s()
    printers = list(messenger.Printers())
    for printer in printers:
        messenger.RemovePrinter(printer)
    try:
        yield
    finally:
        for printer in printers:
            messenger.AddPrinter(printer)


def _check_step_text(path: Path) -> None:
    """A STEP file starts with ``ISO-10303-21;`` and ends with ``END-ISO-10303-21;``."""
    size = path.stat().st_size
    with path.open("rb") as fh:
        head = fh.read(256)
        fh.seek(max(0, size - 4096))
        tail = fh.read()
    if not head.lstrip(b"\xef\xbb\xbf \t\r\n").upper().startswith(b"ISO-10303-21"):
        raise InputError(f"{path.name}: not a STEP file (it does not start with ISO-10303-21)", hint=_READ_HINT)
    if b"END-ISO-10303-21" not in tail.upper():
        raise InputError(
            f"{path.name}: the STEP file is truncated (no END-ISO-10303-21 at its end)",
            hint="copy or export the file again",
        )


def _check_iges_text(path: Path) -> None:
    """IGES: 80-column records, section letter in column 73, a Start record first and a Terminate last."""
    size = path.stat().st_size
    with path.open("rb") as fh:
        first = fh.readline(200).rstrip(b"\r\n")
        fh.seek(max(0, size - 1024))
        lines = [ln.rstrip(b"\r\n") for ln in fh.read().splitlines() if ln.strip()]
    if len(first) < 73 or first[72:73] not in (b"S", b"C", b"G"):
        raise InputError(f"{path.name}: not an IGES file (no Start record in column 73)", hint=_READ_HINT)
    if not lines or len(lines[-1]) < 73 or lines[-1][72:73] != b"T":
        raise InputError(
            f"{path.name}: the IGES file is truncated (its last record is not the Terminate record)",
            hint="copy or export the file again",
        )


def _unit_of(names: list[str]) -> tuple[str, float | None]:
    """(asbuilt unit name, mm per unit) of the length units a file declares; None when unknown/mixed."""
    known = {_UNIT_NAMES.get(n.strip().lower(), (n.strip(), None)) for n in names if n.strip()}
    if not known:
        return "mm", 1.0  # no unit declared: OCCT reads the numbers as millimetres
    if len(known) > 1:
        return "/".join(sorted(name for name, _ in known)), None
    return next(iter(known))


def _read_step(path: Path) -> tuple[Any, tuple[str, float | None]]:
    from OCP.collections import Sequence_TCollection_AsciiString
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.STEPControl import STEPControl_Reader

    reader = STEPControl_Reader()
    with _occt_quiet():
        status = reader.ReadFile(str(path))
    if status != IFSelect_ReturnStatus.IFSelect_RetDone:
        raise InputError(f"{path.name}: OCCT cannot parse this STEP file ({status.name})", hint=_READ_HINT)
    lengths = Sequence_TCollection_AsciiString()
    reader.FileUnits(lengths, Sequence_TCollection_AsciiString(), Sequence_TCollection_AsciiString())
    unit = _unit_of([lengths.Value(i).ToCString() for i in range(1, lengths.Length() + 1)])
    if reader.NbRootsForTransfer() == 0:
        raise InputError(f"{path.name}: the STEP file holds no shape (no transferable roots)", hint=_READ_HINT)
    with _occt_quiet():
        reader.TransferRoots()
        shape = reader.OneShape()
    return shape, unit


def _read_iges(path: Path) -> tuple[Any, tuple[str, float | None]]:
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.IGESControl import IGESControl_Reader

    reader = IGESControl_Reader()
    with _occt_quiet():
        status = reader.ReadFile(str(path))
    if status != IFSelect_ReturnStatus.IFSelect_RetDone:
        raise InputError(f"{path.name}: OCCT cannot parse this IGES file ({status.name})", hint=_READ_HINT)
    section = reader.IGESModel().GlobalSection()
    name = section.UnitName().ToCString() if section.UnitName() is not None else ""
    unit_name, _ = _UNIT_NAMES.get(name.strip().lower(), (name.strip() or "mm", None))
    unit = (unit_name, float(section.UnitValue()))
    if reader.NbRootsForTransfer() == 0:
        raise InputError(f"{path.name}: the IGES file holds no shape", hint=_READ_HINT)
    with _occt_quiet():
        reader.TransferRoots()
        shape = reader.OneShape()
    return shape, unit


def read_cad(
    path: PathLike,
    *,
    units: str | None = None,
    chordal_tolerance_mm: float = 0.01,
    angular_tolerance_deg: float = 5.0,
) -> CadPart:
    """Read a STEP or IGES file: the exact shape and its tessellation, in millimetres.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.step``/``.stp`` or ``.iges``/``.igs`` file.
    units : {"mm", "m", "in", "cm", "um"}, optional
        ``None`` (default): use the length unit the file declares. Given: the file's numbers are in
        this unit whatever the file says (the shape is rescaled; a ``UnitsWarning`` says so when it
        differs from the file's unit).
    chordal_tolerance_mm : float
        Largest distance between a triangle and its face (mm, absolute).
    angular_tolerance_deg : float
        Largest angle between neighbouring triangles' normals on a curved face (degrees).

    Returns
    -------
    CadPart
        ``brep`` (OCP; ``shape`` gives it as build123d), ``mesh`` (welded, outward triangles),
        ``face_ids (F,) int64`` into ``brep_faces`` (build123d's ``shape.faces()`` order), the
        tolerances, ``source`` (file name), ``units`` used.

    Raises
    ------
    InputError
        Missing, empty, truncated, corrupt or wrong-format file; a file without surfaces (wireframe
        or PMI only); unknown extension or unit.

    Warns
    -----
    UnitsWarning
        ``units`` overrides the file's own unit, or the part spans less than 0.5 mm or more than
        50 m (the message names ``--units``).
    """
    _check_tolerances(chordal_tolerance_mm, angular_tolerance_deg)
    p = input_file(path, "CAD")
    fmt = format_of(p, None, CAD_READ_FORMATS, "CAD")
    is_step = fmt in ("step", "stp")
    kind = "STEP file" if is_step else "IGES file"
    with engine_errors(p, "CAD model", hint=_READ_HINT):
        expect_kind(p, kind, allowed=(kind,))
        if is_step:
            _check_step_text(p)
            topods, (file_unit, file_scale) = _read_step(p)
        else:
            _check_iges_text(p)
            topods, (file_unit, file_scale) = _read_iges(p)
        if topods is None or topods.IsNull():
            raise InputError(f"{p.name}: the {kind} holds no shape", hint=_READ_HINT)
    declared = file_unit
    factor = 1.0
    if units is not None:
        target = mm_per_unit(units)
        if file_scale is None:
            raise InputError(
                f"{p.name}: the file declares length unit(s) {file_unit!r} that asbuilt cannot convert from",
                hint="drop --units to use the file's own units",
            )
        if abs(target - file_scale) > 1e-12 * file_scale:
            factor = target / file_scale
            warnings.warn(
                f"{p.name}: the file declares its unit as {file_unit}, but --units {units} was given; "
                f"its coordinates are scaled by {factor:g} (drop --units to use the file's unit)",
                UnitsWarning,
                stacklevel=2,
            )
        declared = units

    with engine_errors(p, "CAD model", hint=_READ_HINT):
        if factor != 1.0:
            topods = _scaled(topods, factor)
        faces = _faces_of(topods)
        if not faces:
            raise InputError(
                f"{p.name}: the {kind} holds no surfaces (only curves, points or annotations)",
                hint="export the solid or surface model, not a wireframe or drawing",
            )
        diagonal = _box_diagonal(topods)
    check_extent_plausible(diagonal, source=p.name, declared=declared)
    cache = _tessellation_cache(p, factor, chordal_tolerance_mm, angular_tolerance_deg)
    cached = _load_tessellation(cache, len(faces)) if cache is not None else None
    if cached is not None:
        mesh, face_ids = cached
    else:
        with engine_errors(p, "CAD model", hint=_READ_HINT), warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", AsbuiltWarning)
            mesh, face_ids = _tessellate(topods, faces, chordal_tolerance_mm, angular_tolerance_deg, p.name)
        for w in caught:
            warnings.warn(w.message, w.category, stacklevel=2)
        said = [str(w.message) for w in caught if issubclass(w.category, AsbuiltWarning)]
        if cache is not None:
            _save_tessellation(cache, mesh, face_ids, len(faces), said)
    return CadPart(
        brep=topods,
        mesh=mesh,
        face_ids=face_ids,
        brep_faces=faces,
        chordal_tolerance_mm=chordal_tolerance_mm,
        angular_tolerance_deg=angular_tolerance_deg,
        source=p.name,
        units=declared,
    )


def tessellation_cache_dir() -> Path | None:
    """Where :func:`read_cad` keeps the tessellations it made, or None when it keeps none.

    ``$ASBUILT_CACHE_DIR`` (``off`` or empty: no cache), else ``$XDG_CACHE_HOME/asbuilt/tessellations``
    (``~/.cache/asbuilt/tessellations``). A run against a CAD file read before (the same bytes, unit
    scaling, tolerances, OCCT and this module's code) then skips OCCT's meshing, the copy of its
    triangulations and the welding: ~1.5 s for a 114k-triangle part here, ~3 s while a second process
    competes for the cores. The exact B-rep is still read from the file. A cached mesh is the same
    arrays, bit for bit, as a fresh one.
    """
    value = os.environ.get("ASBUILT_CACHE_DIR")
    if value is not None:
        return None if value.strip().lower() in ("", "off", "0", "none", "false") else Path(value)
    base = os.environ.get("XDG_CACHE_HOME")
    if not base:
        try:
            base = str(Path.home() / ".cache")
        except RuntimeError:  # no home directory to be found: no cache
            return None
    return Path(base) / "asbuilt" / "tessellations"


def _tessellation_cache(path: Path, factor: float, chordal_tolerance_mm: float,
                        angular_tolerance_deg: float) -> Path | None:
    """The cache file for this file and these settings (None: no cache); its name hashes all they depend on."""
    import OCP

    folder = tessellation_cache_dir()
    if folder is None:
        return None
    digest = hashlib.sha256()
    try:
        digest.update(path.read_bytes())
        digest.update(Path(__file__).read_bytes())  # the meshing and welding code
    except OSError:
        return None
    digest.update(repr((factor, chordal_tolerance_mm, angular_tolerance_deg, getattr(OCP, "__version__", ""),
                        _CACHE_FORMAT)).encode())
    return folder / f"{digest.hexdigest()[:40]}.npz"



def _load_tessellation(cache: Path, n_faces: int) -> tuple[Mesh, np.ndarray] | None:
    """The mesh and face ids kept in ``cache``, or None when it is missing, unreadable or for another shape."""
    try:
        with np.load(cache, allow_pickle=False) as data:
            vertices, triangles, face_ids = data["vertices"], data["faces"], data["face_ids"]
            stored_faces, said = int(data["n_faces"]), [str(t) for t in data["warnings"]]
        mesh = Mesh(vertices, triangles)
    except (OSError, KeyError, ValueError, InvalidValueError):
        return None
    if stored_faces != n_faces or len(face_ids) != len(triangles) or (len(face_ids) and face_ids.max() >= n_faces):
        return None
    for text in said:  # what the meshing said when the file was first read
        warnings.warn(text, AsbuiltWarning, stacklevel=3)
    with contextlib.suppress(OSError):
        os.utime(cache)  # used now: the last to be pruned
    return mesh, face_ids


def _save_tessellation(cache: Path, mesh: Mesh, face_ids: np.ndarray, n_faces: int, said: list[str]) -> None:
    """Keep a tessellation and its warnings in ``cache`` (atomically); an unwritable folder means no cache."""
    try:
        cache.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(cache) as tmp, tmp.open("wb") as handle:
            np.savez(handle, vertices=mesh.vertices_mm, faces=mesh.faces, face_ids=face_ids,
                     n_faces=np.int64(n_faces), warnings=np.array(said, dtype=str))
        entries = sorted(cache.parent.glob("*.npz"), key=lambda f: f.stat().st_mtime, reverse=True)
        for old in entries[CACHE_ENTRIES:]:
            old.unlink(missing_ok=True)
    except OSError as exc:
        logger.debug("tessellation not cached at %s: %s", cache, exc)


def _check_tolerances(chordal_tolerance_mm: float, angular_tolerance_deg: float) -> None:
    if not (math.isfinite(chordal_tolerance_mm) and chordal_tolerance_mm > 0.0):
        raise InvalidValueError(f"chordal_tolerance_mm must be a positive number, got {chordal_tolerance_mm}")
    if not (math.isfinite(angular_tolerance_deg) and 0.0 < angular_tolerance_deg < 180.0):
        raise InvalidValueError(f"angular_tolerance_deg must lie in (0, 180), got {angular_tolerance_deg}")


def _scaled(topods: Any, factor: float) -> Any:
    """The shape scaled by ``factor`` about the origin (OCCT ``BRepBuilderAPI_Transform``)."""
    from OCP.BRepBuilderAPI import BRepBuilderAPI_Transform
    from OCP.gp import gp_Pnt, gp_Trsf

    trsf = gp_Trsf()
    trsf.SetScale(gp_Pnt(0.0, 0.0, 0.0), factor)
    return BRepBuilderAPI_Transform(topods, trsf, True).Shape()


def _faces_of(topods: Any) -> tuple[Any, ...]:
    """The shape's faces, each once, in the order build123d's ``Shape.faces()`` lists them.

    That is the order of a ``TopExp_Explorer`` walk, a face met again (the same face reached through
    another shell) keeping its first place; build123d does the same, so face ids agree between the two.
    """
    from OCP.TopAbs import TopAbs_ShapeEnum
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    unique: dict[int, Any] = {}
    explorer = TopExp_Explorer(topods, TopAbs_ShapeEnum.TopAbs_FACE)
    while explorer.More():
        unique[hash(explorer.Current())] = explorer.Current()
        explorer.Next()
    return tuple(TopoDS.Face(face) for face in unique.values())


def _box_diagonal(topods: Any) -> float:
    """Diagonal of the shape's axis-aligned bounding box (mm)."""
    from OCP.Bnd import Bnd_Box
    from OCP.BRepBndLib import BRepBndLib

    box = Bnd_Box()
    BRepBndLib.Add_s(topods, box, False)
    return math.sqrt(box.SquareExtent())


def _as_shape(shape: Any) -> Any:
    """A build123d Shape from a build123d Shape, an OCP ``TopoDS_Shape`` or a :class:`CadPart`."""
    from build123d import Shape

    if isinstance(shape, CadPart):
        shape = shape.shape
    if isinstance(shape, Shape):
        if shape.wrapped is None or shape.wrapped.IsNull():
            raise InvalidValueError("the shape is empty (null)")
        return shape
    from OCP.TopoDS import TopoDS_Shape

    if isinstance(shape, TopoDS_Shape):
        if shape.IsNull():
            raise InvalidValueError("the shape is empty (null)")
        return Shape.cast(shape)
    raise InvalidValueError(f"expected a build123d Shape or an OCP TopoDS_Shape, got {type(shape).__name__}")


def tessellate(
    shape: Any, *, chordal_tolerance_mm: float = 0.01, angular_tolerance_deg: float = 5.0
) -> tuple[Mesh, np.ndarray]:
    """Triangulate a B-rep shape with a stated chordal tolerance, tagging triangles with their face.

    Parameters
    ----------
    shape : build123d Shape or OCP TopoDS_Shape
        Coordinates in mm. Its stored triangulation (if any) is replaced.
    chordal_tolerance_mm : float
        Largest distance between a triangle and its face (mm, absolute).
    angular_tolerance_deg : float
        Largest angle between neighbouring triangles' normals on a curved face (degrees).

    Returns
    -------
    mesh : Mesh
        Welded along face seams (watertight for a closed solid), triangles facing outwards.
    face_ids : (F,) int64
        For each triangle, the index of its face in ``shape.faces()`` (build123d's order).

    Raises
    ------
    InvalidValueError
        Not a shape, an empty shape, a shape without faces, or a non-positive tolerance.
    """
    _check_tolerances(chordal_tolerance_mm, angular_tolerance_deg)
    topods = _as_shape(shape).wrapped
    faces = _faces_of(topods)
    if not faces:
        raise InvalidValueError("tessellate: the shape has no faces")
    return _tessellate(topods, faces, chordal_tolerance_mm, angular_tolerance_deg, "shape")


def _tessellate(
    topods: Any, faces: tuple[Any, ...], chordal_tolerance_mm: float, angular_tolerance_deg: float, source: str
) -> tuple[Mesh, np.ndarray]:
    """Mesh ``topods`` (OCP shape) with OCCT; triangles tagged with their index in ``faces``."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepMesh import BRepMesh_IncrementalMesh
    from OCP.BRepTools import BRepTools
    from OCP.TopAbs import TopAbs_Orientation
    from OCP.TopLoc import TopLoc_Location

    BRepTools.Clean_s(topods)
    with _occt_quiet():
        BRepMesh_IncrementalMesh(topods, chordal_tolerance_mm, False, math.radians(angular_tolerance_deg), True)
    points: list[np.ndarray] = []
    triangles: list[np.ndarray] = []
    ids: list[np.ndarray] = []
    offset = 0
    missing = 0
    for index, face in enumerate(faces):
        location = TopLoc_Location()
        tri = BRep_Tool.Triangulation_s(face, location)
        if tri is None or tri.NbTriangles() == 0:
            missing += 1
            continue
        trsf = location.Transformation()
        matrix = np.array([[trsf.Value(r, c) for c in range(1, 5)] for r in range(1, 4)])
        nodes = np.array([tri.Node(i).Coord() for i in range(1, tri.NbNodes() + 1)], dtype=np.float64)
        corners = np.array([tri.Triangle(i).Get() for i in range(1, tri.NbTriangles() + 1)], dtype=np.int64) - 1
        if face.Orientation() == TopAbs_Orientation.TopAbs_REVERSED:
            corners = corners[:, [0, 2, 1]]
        points.append(nodes @ matrix[:, :3].T + matrix[:, 3])
        triangles.append(corners + offset)
        ids.append(np.full(corners.shape[0], index, dtype=np.int64))
        offset += nodes.shape[0]
    if missing:
        warnings.warn(
            f"{source}: {missing} of {len(faces)} faces could not be tessellated; the mesh has holes there",
            AsbuiltWarning,
            stacklevel=3,
        )
    if not triangles:
        raise InputError(f"{source}: OCCT produced no triangles for this shape", hint=_READ_HINT)
    vertices, faces_idx, keep = _weld(np.vstack(points), np.vstack(triangles))
    return Mesh(vertices, faces_idx), np.concatenate(ids)[keep]


def _weld(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge vertices closer than 1e-9 of the size; drop triangles that collapse. Returns the kept mask."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    size = float(np.ptp(vertices, axis=0).max()) if vertices.shape[0] else 0.0
    tolerance = 1e-9 * max(size, 1.0)
    pairs = cKDTree(vertices).query_pairs(tolerance, output_type="ndarray")
    n = vertices.shape[0]
    graph = coo_matrix((np.ones(pairs.shape[0]), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    # Labels number the groups in order of their first vertex: the welded order follows the input.
    _, first = np.unique(labels, return_index=True)
    welded = labels[triangles]
    keep = (welded[:, 0] != welded[:, 1]) & (welded[:, 1] != welded[:, 2]) & (welded[:, 0] != welded[:, 2])
    return vertices[first], welded[keep], keep


def write_step(path: PathLike, shape: Any, *, units: str = "mm") -> None:
    """Write a shape to a STEP file (AP214), atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Target ``.step`` or ``.stp`` file.
    shape : build123d Shape, OCP TopoDS_Shape or CadPart
        Coordinates in mm.
    units : {"mm", "m", "in", "cm", "um"}
        Length unit written into the file; coordinates are converted to it. Readers that honour
        STEP units (OCCT, every CAD system) get the same part back.

    Raises
    ------
    InvalidValueError
        Not a shape, or an empty one.
    InputError
        Unsupported extension or unit, missing folder, or the write failed (target untouched).
    """
    p = output_file(path)
    format_of(p, None, CAD_WRITE_FORMATS, "STEP")
    mm_per_unit(units)
    if units not in _STEP_WRITE_UNITS:
        raise InputError(f"write_step: unit {units!r} not supported", hint="use " + ", ".join(_STEP_WRITE_UNITS))
    b3d = _as_shape(shape)

    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.Interface import Interface_Static
    from OCP.STEPControl import STEPControl_Controller, STEPControl_StepModelType, STEPControl_Writer

    with write_errors(p, "STEP file"), atomic_path(p) as tmp, _occt_quiet():
        STEPControl_Controller.Init_s()
        writer = STEPControl_Writer()
        previous = Interface_Static.CVal_s("write.step.unit")
        Interface_Static.SetCVal_s("write.step.unit", _STEP_WRITE_UNITS[units])
        try:
            status = writer.Transfer(b3d.wrapped, STEPControl_StepModelType.STEPControl_AsIs)
        finally:
            Interface_Static.SetCVal_s("write.step.unit", previous or "MM")
        if status != IFSelect_ReturnStatus.IFSelect_RetDone:
            raise InputError(f"{p.name}: OCCT could not convert the shape to STEP ({status.name})")
        if writer.Write(str(tmp)) != IFSelect_ReturnStatus.IFSelect_RetDone:
            raise InputError(f"{p.name}: OCCT could not write the STEP file")
