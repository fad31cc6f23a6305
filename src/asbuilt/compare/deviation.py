"""Signed deviations of scan points from the nominal surface (a mesh, or a CAD part's exact B-rep).

Sign convention (DESIGN §4): **positive = the point lies outside the nominal material** (excess),
negative = inside (missing material). Open3D's ``compute_signed_distance`` happens to agree;
trimesh's ``signed_distance`` is the opposite.

How a distance is computed (details in :mod:`asbuilt.compare._closest` and
:mod:`asbuilt.compare._exact`):

1. Open3D's ``RaycastingScene`` (float32, in a frame centred on the nominal's bounding box) names
   the closest triangle;
2. the closest point on that triangle is recomputed in float64, with the feature it lies on
   (inside, edge, vertex), and the sign is taken from that feature's angle-weighted pseudo-normal,
   so that signs stay right on open (non-watertight) meshes and near edges and corners;
3. for a :class:`~asbuilt.cad.CadPart` with ``exact=True``, the distance is measured again to the
   exact B-rep face of that triangle, so that the tessellation's chord error does not appear as
   deviation.

Point outputs keep the input's order and count: a NaN input row gives NaN (and ids of -1).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, cast

import numpy as np
import numpy.typing as npt

from asbuilt.compare._closest import z_order
from asbuilt.errors import InputError, InvalidValueError
from asbuilt.geometry._arrays import finite_rows, frozen_array
from asbuilt.geometry.mesh import Mesh
from asbuilt.geometry.pointcloud import PointCloud

if TYPE_CHECKING:
    from asbuilt.cad.part import CadPart
    from asbuilt.compare._closest import MeshQuery
    from asbuilt.compare._exact import ExactFaces

__all__ = ["DEFAULT_CHUNK", "DeviationResult", "NominalSurface", "signed_distances"]

DEFAULT_CHUNK = 262_144
"""Queries per batch: bounds the temporary memory at ~100 MB per thread whatever the scan's size."""
MIN_BLOCK = 20_000
"""Fewest queries worth a thread of their own: below it, starting threads costs more than it saves."""

Method = Literal["mesh", "exact"]


@dataclass(frozen=True, slots=True)
class DeviationResult:
    """Signed distances of scan points to the nominal surface, row-aligned with the input points.

    Attributes
    ----------
    distance_mm : (N,) float64
        Signed distance (mm), positive outside the nominal material; NaN for NaN input rows.
    closest_mm : (N, 3) float64
        Closest point on the nominal surface (mm); NaN rows for NaN input rows.
    triangle_id : (N,) int64
        Closest triangle of the nominal mesh; -1 for NaN input rows.
    face_id : (N,) int64
        B-rep face (index into ``CadPart.brep_faces``) of the closest triangle; -1 for meshes and NaN rows.
    feature : (N,) int8
        Where the mesh's closest point lies on its triangle: 0 inside, 1-3 on an edge, 4-6 on a
        vertex; -1 for NaN rows.
    refined : (N,) bool
        True where the value was measured on the exact B-rep (``method == "exact"``).
    method : {"mesh", "exact"}
        ``"exact"``: B-rep refinement was applied; ``"mesh"``: distances to the triangles.
    """

    distance_mm: np.ndarray
    closest_mm: np.ndarray
    triangle_id: np.ndarray
    face_id: np.ndarray
    feature: np.ndarray
    refined: np.ndarray
    method: Method

    def __post_init__(self) -> None:
        d = frozen_array(self.distance_mm, "distance_mm", (None,), allow_nan=True, owner="DeviationResult")
        n = d.shape[0]
        owner = "DeviationResult"
        object.__setattr__(self, "distance_mm", d)
        object.__setattr__(self, "closest_mm", frozen_array(self.closest_mm, "closest_mm", (n, 3), allow_nan=True,
                                                            owner=owner))
        for name, dtype in (("triangle_id", np.int64), ("face_id", np.int64), ("feature", np.int8),
                            ("refined", np.bool_)):
            object.__setattr__(self, name, frozen_array(getattr(self, name), name, (n,), dtype=dtype, owner=owner))
        if self.method not in ("mesh", "exact"):
            raise InvalidValueError(f"DeviationResult.method: expected 'mesh' or 'exact', got {self.method!r}")

    def excluding(self, mask: np.ndarray) -> DeviationResult:
        """A copy with the rows where ``mask`` (N,) bool is True turned into excluded rows (NaN, -1)."""
        drop = np.asarray(mask, dtype=bool)
        return DeviationResult(
            np.where(drop, np.nan, self.distance_mm), np.where(drop[:, None], np.nan, self.closest_mm),
            np.where(drop, -1, self.triangle_id), np.where(drop, -1, self.face_id),
            np.where(drop, -1, self.feature).astype(np.int8), self.refined & ~drop, self.method,
        )

    def __len__(self) -> int:
        return int(self.distance_mm.shape[0])

    @property
    def valid_mask(self) -> np.ndarray:
        """(N,) bool: True where a distance was measured (the input row was finite)."""
        return np.isfinite(self.distance_mm)


class NominalSurface:
    """A nominal surface prepared once for many deviation queries (scene, pseudo-normals, B-rep faces).

    Parameters
    ----------
    surface : Mesh or CadPart
        The nominal, in mm, in the frame the scan points are given in.
    exact : bool
        For a :class:`~asbuilt.cad.CadPart`: refine distances on the exact B-rep faces (default).
        Ignored for a :class:`~asbuilt.geometry.Mesh`.

    Raises
    ------
    InputError
        A mesh without triangles or of zero area.

    Notes
    -----
    A closed mesh whose triangles all face inwards (negative volume: a nominal exported inside out)
    would flip the sign of every deviation; it is turned around, with a warning, and ``mesh`` and
    ``surface`` are then the turned mesh.
    """

    def __init__(self, surface: Mesh | CadPart, *, exact: bool = True) -> None:
        from asbuilt.compare._closest import MeshQuery

        mesh = surface if isinstance(surface, Mesh) else getattr(surface, "mesh", None)
        if not isinstance(mesh, Mesh):
            raise InvalidValueError(
                f"signed_distances: surface must be a Mesh or a CadPart, got {type(surface).__name__}"
            )
        self.is_cad = not isinstance(surface, Mesh)
        self.query: MeshQuery = MeshQuery(mesh)
        if not self.is_cad:
            mesh, self.query = _facing_outwards(mesh, self.query)
            surface = mesh
        self.surface = surface
        self.mesh = mesh
        self.face_ids: np.ndarray | None = None
        self.exact_faces: ExactFaces | None = None
        if self.is_cad:
            cad = cast("CadPart", surface)
            self.face_ids = np.asarray(cad.face_ids, dtype=np.int64)
            if exact:
                from asbuilt.compare._exact import ExactFaces

                self.exact_faces = ExactFaces(cad.brep_faces, self.face_ids, self.query,
                                              float(cad.chordal_tolerance_mm))

    @property
    def method(self) -> Method:
        """``"exact"`` when distances are refined on the B-rep, else ``"mesh"``."""
        return "exact" if self.exact_faces is not None else "mesh"

    @property
    def face_kinds(self) -> list[str] | None:
        """Surface kind of every B-rep face (``"plane"``, ``"cylinder"``, ...), None for a mesh or mesh-only."""
        return None if self.exact_faces is None else list(self.exact_faces.kinds)


def _facing_outwards(mesh: Mesh, query: MeshQuery) -> tuple[Mesh, MeshQuery]:
    """``mesh`` and its ``query``, or, when the mesh is closed (every welded edge between two triangles),
    its triangles are oriented alike and it encloses a negative volume, the mesh with every triangle
    turned around and its query (warned).

    The sign of a deviation is that of the triangles' orientation (their pseudo-normals point out of
    the material). An open mesh has no volume to tell in from out, and is taken as it is.
    """
    import warnings

    from asbuilt.compare._closest import MeshQuery
    from asbuilt.errors import AsbuiltWarning

    if query.edge_face_count.size == 0 or not np.all(query.edge_face_count == 2):
        return mesh, query
    # oriented alike: every edge run one way by one of its triangles and the other way by the other (else
    # the volume depends on the origin and tells nothing)
    tri = query.tri
    directed = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    keys = np.sort(directed[:, 0] * np.int64(query.vertices_c.shape[0]) + directed[:, 1])
    if (keys[1:] == keys[:-1]).any():  # a sort and a look at neighbours: np.unique took 5x as long (0.18 s)
        return mesh, query
    corners = query.vertices_c[tri]
    volume = float(np.einsum("ij,ij->", corners[:, 0], np.cross(corners[:, 1], corners[:, 2]))) / 6.0
    if volume >= 0.0:
        return mesh, query
    warnings.warn(f"the nominal mesh is inside out (its triangles face into the material, volume {volume:.6g} "
                  "mm³): they were turned around, so that positive deviations are excess material",
                  AsbuiltWarning, stacklevel=3)
    turned = Mesh(mesh.vertices_mm, mesh.faces[:, ::-1])
    return turned, MeshQuery(turned)


def _points_array(points_mm: npt.ArrayLike | PointCloud) -> np.ndarray:
    raw = points_mm.points_mm if isinstance(points_mm, PointCloud) else points_mm
    try:
        points = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidValueError(f"signed_distances: points_mm cannot be read as float64 ({exc})") from None
    if points.ndim != 2 or points.shape[1] != 3:
        raise InvalidValueError(f"signed_distances: points_mm: expected shape (N, 3), got {tuple(points.shape)}")
    if np.isinf(points).any():
        raise InvalidValueError(
            f"signed_distances: points_mm: {int(np.isinf(points).any(axis=1).sum())} row(s) with infinite "
            "coordinates", hint="mark missing points with NaN, not infinity"
        )
    if points.shape[0] == 0:
        raise InputError("signed_distances: the scan has no points", hint="check that the scan file was read")
    return points


def signed_distances(
    points_mm: npt.ArrayLike | PointCloud,
    surface: Mesh | CadPart | NominalSurface,
    *,
    exact: bool = True,
    chunk: int = DEFAULT_CHUNK,
    workers: int | None = None,
) -> DeviationResult:
    """Signed shortest distance of every scan point to the nominal surface.

    Parameters
    ----------
    points_mm : (N, 3) float64 array_like or PointCloud
        Scan points in the nominal's frame (mm). NaN rows are points without a value: they stay NaN.
    surface : Mesh, CadPart or NominalSurface
        The nominal. A :class:`~asbuilt.cad.CadPart` is measured on its exact B-rep faces when
        ``exact`` is true (see the module notes); pass a :class:`NominalSurface` to reuse the
        preparation (scene, pseudo-normals) across calls.
    exact : bool
        Refine on the exact B-rep (CadPart only; ignored when ``surface`` is a NominalSurface, which
        was prepared with its own choice).
    chunk : int
        Queries per batch (memory bound), > 0.
    workers : int, optional
        Threads measuring batches side by side (default: one per CPU core, one per ``MIN_BLOCK`` points at
        most; 1 measures in this thread). Each thread holds one batch's temporary memory. The values do
        not depend on it.

    Returns
    -------
    DeviationResult
        Row-aligned with ``points_mm``.

    Raises
    ------
    InputError
        No points, or no finite point (every row NaN).
    InvalidValueError
        Wrong shape, infinite coordinates, a non-positive ``chunk``, or a surface of the wrong type.
    """
    if not isinstance(chunk, int | np.integer) or chunk <= 0:
        raise InvalidValueError(f"signed_distances: chunk must be a positive integer, got {chunk!r}")
    if workers is not None and (not isinstance(workers, int | np.integer) or workers <= 0):
        raise InvalidValueError(f"signed_distances: workers must be a positive integer, got {workers!r}")
    points = _points_array(points_mm)
    valid = finite_rows(points)
    if not valid.any():
        raise InputError(
            f"signed_distances: all {points.shape[0]} scan points are NaN (no measured point)",
            hint="the scan is empty after clean-up; check the crop box, the outlier filter or the scan file",
        )
    nominal = surface if isinstance(surface, NominalSurface) else NominalSurface(surface, exact=exact)
    n = points.shape[0]
    distance = np.full(n, np.nan)
    closest = np.full((n, 3), np.nan)
    triangle = np.full(n, -1, dtype=np.int64)
    face = np.full(n, -1, dtype=np.int64)
    feature = np.full(n, -1, dtype=np.int8)
    refined = np.zeros(n, dtype=bool)
    rows = np.flatnonzero(valid)
    # queries in Z-order: Open3D's BVH search, the gathers of triangle data and the per-face groups of
    # the refinement all run faster on neighbouring points (~25 % for the search on a shuffled
    # scan); every point's answer is its own, so the order changes no value
    rows = rows[np.argsort(z_order(points[rows]))]

    def measure(idx: np.ndarray) -> None:
        block = points[idx]
        hits = nominal.query.closest(block)
        triangle[idx] = hits.triangle_id
        feature[idx] = hits.feature
        if nominal.face_ids is not None:
            face[idx] = nominal.face_ids[hits.triangle_id]
        if nominal.exact_faces is not None:
            d, foot, ref = nominal.exact_faces.refine(block, hits)
            distance[idx], closest[idx], refined[idx] = d, foot, ref
        else:
            distance[idx], closest[idx] = hits.distance_mm, hits.foot_mm

    # the blocks go to one thread per core: NumPy's array work releases the GIL, so two threads measure
    # 1M points ~1.4x faster than one (3.4 -> 2.4 s on this 2-core machine); each block writes its own rows
    threads = int(workers) if workers is not None else min(os.cpu_count() or 1, -(-rows.shape[0] // MIN_BLOCK))
    step = min(int(chunk), -(-rows.shape[0] // threads))
    blocks = [rows[start:start + step] for start in range(0, rows.shape[0], step)]
    if threads == 1:
        for idx in blocks:
            measure(idx)
    else:
        with ThreadPoolExecutor(max_workers=threads) as pool:
            list(pool.map(measure, blocks))  # list(): re-raises a block's error here
    return DeviationResult(distance, closest, triangle, face, feature, refined, nominal.method)
