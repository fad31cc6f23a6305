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

import numpy as np

from asbuilt.errors import ReconstructionError
from asbuilt.geometry.mesh import Mesh

__all__ = ["grid_mesh", "poisson_mesh"]


def grid_mesh(points_mm: np.ndarray, valid: np.ndarray | None = None, *, focal_px: float | None = None,
              max_edge_factor: float = 6.0, max_edge_mm: float | None = None,
              colors: np.ndarray | None = None) -> tuple[Mesh, np.ndarray]:
    """Triangulate an organised point grid.

    Parameters
    ----------
    points_mm : (H, W, 3) float64
        Points on a pixel grid (camera frame, z forward), NaN where none.
    valid : (H, W) bool, optional
        Pixels to use (default: finite points).
    focal_px : float, optional
        Focal length; with it an edge may be at most ``max_edge_factor * z / focal_px`` long.
    max_edge_mm : float, optional
        A fixed edge-length limit (used when ``focal_px`` is not given; both may be combined).
    colors : (H, W, 3) uint8, optional
        RGB per pixel, becomes the vertex colours.

    Returns
    -------
    mesh : Mesh
        One vertex per valid pixel, in row-major pixel order.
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
    index = np.full((h, w), -1, dtype=np.int64)
    flat = np.flatnonzero(ok.ravel())
    index.ravel()[flat] = np.arange(flat.size)
    vertices = P.reshape(-1, 3)[flat]
    if h < 2 or w < 2 or flat.size < 3:
        raise ReconstructionError("grid_mesh: fewer than three neighbouring points, nothing to mesh")
    # per 2 x 2 block: corners a (top-left), b (top-right), c (bottom-left), d (bottom-right); squared
    # edge lengths come from slices of the grid (no gathers), NaN where a corner is missing
    Q = np.where(ok[..., None], P, np.nan)
    A, B, C, D = Q[:-1, :-1], Q[:-1, 1:], Q[1:, :-1], Q[1:, 1:]

    def sq(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        e = u - v
        return np.einsum("ijk,ijk->ij", e, e)

    ab, cd, ac, bd, ad, bc = sq(A, B), sq(C, D), sq(A, C), sq(B, D), sq(A, D), sq(B, C)
    va, vb, vc, vd = ok[:-1, :-1], ok[:-1, 1:], ok[1:, :-1], ok[1:, 1:]
    ad_shorter = ad <= bc
    if focal_px is not None or max_edge_mm is not None:
        limit = np.full(ab.shape, np.inf)
        if focal_px is not None:
            z = np.fmax(np.fmax(A[..., 2], B[..., 2]), np.fmax(C[..., 2], D[..., 2]))
            limit = np.minimum(limit, (max_edge_factor * np.abs(z) / float(focal_px)) ** 2)
        if max_edge_mm is not None:
            limit = np.minimum(limit, float(max_edge_mm) ** 2)
    else:
        limit = None

    def short(*edges: np.ndarray) -> np.ndarray:
        if limit is None:
            return np.ones(ab.shape, dtype=bool)
        return np.maximum(np.maximum(edges[0], edges[1]), edges[2]) <= limit

    ia, ib = index[:-1, :-1], index[:-1, 1:]
    ic, id_ = index[1:, :-1], index[1:, 1:]
    # counter-clockwise seen from the camera (loop a -> c -> d -> b); a block with four corners is split
    # along its shorter diagonal, a block with three corners keeps the one triangle they make
    kinds = (
        (va & vc & vd & (~vb | ad_shorter) & short(ac, cd, ad), (ia, ic, id_)),
        (va & vd & vb & (~vc | ad_shorter) & short(ad, bd, ab), (ia, id_, ib)),
        (va & vc & vb & (~vd | ~ad_shorter) & short(ac, bc, ab), (ia, ic, ib)),
        (vb & vc & vd & (~va | ~ad_shorter) & short(bc, cd, bd), (ib, ic, id_)),
    )
    tris = []
    for mask, (i, j, k) in kinds:
        sel = np.flatnonzero(mask.ravel())
        tris.append(np.column_stack([i.ravel()[sel], j.ravel()[sel], k.ravel()[sel]]))
    faces = np.concatenate(tris).astype(np.int64, copy=False)
    vertex_colors = None
    if colors is not None:
        vertex_colors = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)[flat]
    return Mesh(vertices, faces.reshape(-1, 3), vertex_colors), index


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
    mesh, raw_density = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pcd, depth=int(depth))
    density = np.asarray(raw_density, dtype=np.float64)
    if density.size and density_quantile > 0:
        cut = float(np.quantile(density, float(density_quantile)))
        mesh.remove_vertices_by_mask(density < cut)  # type: ignore[arg-type]
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.triangles, dtype=np.int64)
    if len(faces) == 0:
        raise ReconstructionError("Poisson meshing produced no triangles")
    return Mesh(vertices, faces)
