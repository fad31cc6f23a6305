"""Meshes from structured-light points: the pixel-grid mesh of the source, and a watertight Poisson surface.

**Grid mesh** (the source's rule, ``001_*``): every 2 x 2 block of neighbouring pixels with four
points becomes two triangles split along the *shorter* diagonal; a block with three points becomes
one triangle. A triangle with an edge longer than ``max_edge_factor`` times the pixel footprint at
its depth (``z / f``) spans a depth discontinuity and is dropped, which keeps the mesh from
bridging the gap between a part and the table behind it. Triangles are wound counter-clockwise seen
from the camera, so normals point towards the camera (outwards of the scanned surface). Open3D has
no organised-grid meshing, hence this is written here; it is linear in the number of pixels.

**Poisson** (Open3D ``create_from_point_cloud_poisson``): normals estimated from neighbours and
turned towards the camera, then low-density vertices (the surface Poisson invents far from any
point) are cut at a density quantile.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from asbuilt.errors import ReconstructionError
from asbuilt.geometry.mesh import Mesh

__all__ = ["grid_mesh", "poisson_mesh"]

_BAND_ROWS = 32  # rows of 2 x 2 blocks meshed at a time


def grid_mesh(points_mm: np.ndarray, valid: np.ndarray | None = None, *, focal_px: float | None = None,
              max_edge_factor: float = 6.0, max_edge_mm: float | None = None,
              colors: np.ndarray | None = None, workers: int | None = None) -> tuple[Mesh, np.ndarray]:
    """Triangulate an organised point grid.

    Parameters
    ----------
    points_mm : (H, W, 3) float64
        Points on a pixel grid (camera frame, z forward), NaN where none.
    valid : (H, W) bool, optional
        Pixels to use (default: finite points).
    focal_px : float, optional
        Focal length; with it an edge may be at most ``max_edge_factor * z / focal_px`` long, ``z``
        being the largest depth of the 2 x 2 block.
    max_edge_mm : float, optional
        A fixed edge-length limit (used when ``focal_px`` is not given; both may be combined).
    colors : (H, W, 3) uint8, optional
        RGB per pixel, becomes the vertex colours.
    workers : int, optional
        Threads meshing bands of rows (default: one per CPU).

    Returns
    -------
    mesh : Mesh
        One vertex per valid pixel, in row-major pixel order; the triangles of each of the four
        kinds below in row-major block order, one kind after the other.
    vertex_index : (H, W) int64
        The vertex of each pixel, -1 for none.
    """
    P = np.asarray(points_mm, dtype=np.float64)
    if P.ndim != 3 or P.shape[2] != 3:
        raise ReconstructionError(f"grid_mesh: expected (H, W, 3) points, got {P.shape}")
    ok = np.asarray(np.isfinite(P).all(axis=2), dtype=bool)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool)
    h, w = ok.shape
    # the vertex of each pixel (-1 for none), int32 while the faces are assembled (half the memory)
    vertex_of = np.cumsum(ok, axis=None, dtype=np.int32).reshape(h, w) - 1
    vertex_of[~ok] = -1
    if h < 2 or w < 2 or vertex_of.max(initial=-1) < 2:
        raise ReconstructionError("grid_mesh: fewer than three neighbouring points, nothing to mesh")
    limit_factor = None if focal_px is None else max_edge_factor / float(focal_px)

    def band(top: int) -> list[np.ndarray]:
        rows = slice(top, min(top + _BAND_ROWS, h - 1) + 1)
        faces = _band_faces(P[rows], ok[rows], limit_factor=limit_factor, max_edge_mm=max_edge_mm)
        return [vertex_of[rows].ravel()[f] for f in faces]

    # bands of rows whose temporaries fit in the CPU cache (on one thread a quarter to a third less
    # CPU time than whole-image arrays at 2 MP), meshed in parallel: numpy releases the GIL
    with ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        bands = list(pool.map(band, range(0, h - 1, _BAND_ROWS)))
    faces = np.concatenate([b[kind] for kind in range(4) for b in bands])
    vertex_colors = None if colors is None else np.asarray(colors, dtype=np.uint8)[ok]
    return Mesh(P[ok], faces, vertex_colors), vertex_of.astype(np.int64)


def _band_faces(P: np.ndarray, ok: np.ndarray, *, limit_factor: float | None,
                max_edge_mm: float | None) -> list[np.ndarray]:
    """Triangles of the 2 x 2 blocks of a band of rows ``P`` (h, w, 3) mm with points where ``ok`` (h, w):
    per kind of triangle, an (n, 3) int64 array of flat pixel indices into the band."""
    w = ok.shape[1]
    # one contiguous (h, w) plane per coordinate, NaN where there is no point: the squared edge lengths
    # of every block (corners a top-left, b top-right, c bottom-left, d bottom-right) are differences of
    # shifted slices, NaN where a corner is missing; a-b and c-d are the same horizontal edges one row
    # apart, a-c and b-d the same vertical edges one column apart
    planes = [np.where(ok, P[..., k], np.nan) for k in range(3)]
    horizontal = _squared_lengths(planes, (slice(None), slice(0, -1)), (slice(None), slice(1, None)))
    vertical = _squared_lengths(planes, (slice(0, -1), slice(None)), (slice(1, None), slice(None)))
    ad = _squared_lengths(planes, (slice(0, -1), slice(0, -1)), (slice(1, None), slice(1, None)))
    bc = _squared_lengths(planes, (slice(0, -1), slice(1, None)), (slice(1, None), slice(0, -1)))
    ab, cd, ac, bd = horizontal[:-1], horizontal[1:], vertical[:, :-1], vertical[:, 1:]
    va, vb, vc, vd = ok[:-1, :-1], ok[:-1, 1:], ok[1:, :-1], ok[1:, 1:]
    ad_shorter = ad <= bc
    limit: np.ndarray | None = None
    if limit_factor is not None or max_edge_mm is not None:
        limit = np.full(ad.shape, np.inf)
        if limit_factor is not None:
            z = planes[2]
            zmax = np.fmax(np.fmax(z[:-1, :-1], z[:-1, 1:]), np.fmax(z[1:, :-1], z[1:, 1:]))
            limit = np.minimum(limit, (limit_factor * np.abs(zmax)) ** 2)
        if max_edge_mm is not None:
            limit = np.minimum(limit, float(max_edge_mm) ** 2)

    def short(e1: np.ndarray, e2: np.ndarray, e3: np.ndarray) -> np.ndarray | bool:
        if limit is None:
            return True
        return np.maximum(np.maximum(e1, e2), e3) <= limit

    # counter-clockwise seen from the camera (loop a -> c -> d -> b); a block with four corners is split
    # along its shorter diagonal, a block with three corners keeps the one triangle they make. Corners
    # as offsets of the block's top-left pixel in the flattened band: a 0, b 1, c w, d w + 1
    kinds = (
        (va & vc & vd & (~vb | ad_shorter) & short(ac, cd, ad), (0, w, w + 1)),
        (va & vd & vb & (~vc | ad_shorter) & short(ad, bd, ab), (0, w + 1, 1)),
        (va & vc & vb & (~vd | ~ad_shorter) & short(ac, bc, ab), (0, w, 1)),
        (vb & vc & vd & (~va | ~ad_shorter) & short(bc, cd, bd), (1, w, w + 1)),
    )
    out = []
    for mask, corners in kinds:
        rows, cols = np.nonzero(mask)
        top_left = rows * w + cols
        out.append(np.column_stack([top_left + offset for offset in corners]))
    return out


def _squared_lengths(planes: list[np.ndarray], a: tuple[slice, slice], b: tuple[slice, slice]) -> np.ndarray:
    """Squared distances (mm^2) between the points of the slices ``a`` and ``b`` of the coordinate planes."""
    out = np.zeros(planes[0][a].shape)
    for plane in planes:
        d = plane[a] - plane[b]
        d *= d
        out += d
    return out


def poisson_mesh(points_mm: np.ndarray, *, normals: np.ndarray | None = None,
                 viewpoint_mm: np.ndarray | None = None, depth: int = 9, density_quantile: float = 0.02,
                 neighbors: int = 30) -> Mesh:
    """Screened Poisson surface (Open3D) of a point cloud ``(N, 3)`` mm.

    Normals are estimated from ``neighbors`` nearest points unless given, and turned towards
    ``viewpoint_mm`` (default the origin: the camera of a camera-frame scan). Vertices whose
    Poisson density lies below ``density_quantile`` are removed.
    """
    import open3d as o3d

    pts = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < 10:
        raise ReconstructionError(f"Poisson meshing needs at least 10 points, got {len(pts)}")
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    if normals is None:
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=int(neighbors)))
        view = np.zeros(3) if viewpoint_mm is None else np.asarray(viewpoint_mm, dtype=np.float64)
        pcd.orient_normals_towards_camera_location(view)
    else:
        pcd.normals = o3d.utility.Vector3dVector(np.asarray(normals, dtype=np.float64).reshape(-1, 3))
    # one thread: Open3D's multi-threaded Poisson crashes the process now and then (isl-org/Open3D#6828, a
    # segfault seen once in this project's test suite); n_threads=1 is the known cure
    mesh, raw_density = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pcd, depth=int(depth), n_threads=1)
    density = np.asarray(raw_density, dtype=np.float64)
    if density.size and density_quantile > 0:
        cut = float(np.quantile(density, float(density_quantile)))
        mesh.remove_vertices_by_mask(density < cut)  # type: ignore[arg-type]
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.triangles, dtype=np.int64)
    if len(faces) == 0:
        raise ReconstructionError("Poisson meshing produced no triangles")
    return Mesh(vertices, faces)
