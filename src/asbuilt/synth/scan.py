"""Synthetic 3D scans of a CAD part with known defects: the ground truth of scan-vs-CAD inspection.

The part (its nominal mesh, CAD frame, mm) rests on a table; virtual range scanners on a ring above
it cast one ray per "pixel" (Open3D ray casting through :class:`~asbuilt.synth.SceneRaycaster`, so
the table hides the part's bottom and the part hides parts of itself and of the table). Each hit on
the part is then moved by the *as-built* displacement field ``v(p)``:

- ``Bump(center_mm, radius_mm, height_mm)``: ``h · exp(-(|p - c| / r)²)`` along the surface normal
  (a dent has ``h < 0``);
- ``shrinkage``: ``-s · (p - centroid)``, the part scaled by ``1 - s`` about its centroid;
- ``warp_mm``: ``(0, 0, w · ((x - cx)² + (y - cy)²) / R²)``, the part's top bowing up by ``w`` at a
  distance ``R`` (half the footprint diagonal) from its centre.

The true signed deviation of each part point is ``n · v(p)`` (positive = outside the material,
DESIGN §4). That is exact for displacement along the normal and for any displacement on planar and
cylindrical faces, as long as the closest nominal point stays on the face the point was cast on: it
may not within about ``|v|`` of a sharp CAD edge, so such points are flagged ``near_edge`` and a
benchmark leaves them out of the error statistics. Range noise (Gaussian, along the ray) is added
after, and is not part of the truth.

Clutter (a small box elsewhere on the table) and outliers (uniform in the scanned volume: over the
table, up to above the part) are
added with their own labels, and everything is finally expressed in a random *scanner* frame, so
the truth pose ``cad_from_scan`` is what an alignment must find.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from asbuilt.errors import InvalidValueError
from asbuilt.frames import Rigid3
from asbuilt.geometry.camera import CameraIntrinsics
from asbuilt.geometry.mesh import Mesh
from asbuilt.geometry.pointcloud import PointCloud
from asbuilt.synth.camera import PinholeCamera, pixel_grid
from asbuilt.synth.paths import orbit
from asbuilt.synth.raycast import SceneRaycaster
from asbuilt.synth.scene import Scene, SceneObject, Table

__all__ = ["LABEL_CLUTTER", "LABEL_OUTLIER", "LABEL_PART", "LABEL_TABLE", "Bump", "SyntheticScan", "scan_cad"]

LABEL_OUTLIER = -1
LABEL_TABLE = 0
LABEL_PART = 1
LABEL_CLUTTER = 2
_CLUTTER_ID = 2
_SHARP_EDGE_RAD = math.radians(20.0)


@dataclass(frozen=True, slots=True)
class Bump:
    """A smooth local defect: a Gaussian of height ``height_mm`` (< 0: a dent) and 1/e radius ``radius_mm``
    around ``center_mm`` (CAD frame), along the surface normal."""

    center_mm: tuple[float, float, float]
    radius_mm: float
    height_mm: float

    def to_dict(self) -> dict[str, Any]:
        return {"center_mm": list(map(float, self.center_mm)), "radius_mm": float(self.radius_mm),
                "height_mm": float(self.height_mm)}


@dataclass(frozen=True, slots=True)
class SyntheticScan:
    """A synthetic scan and its truth. All per-point arrays are row-aligned with ``points_mm``.

    Attributes
    ----------
    points_mm : (N, 3) float64
        The scan, in the scanner frame (mm).
    label : (N,) int8
        ``LABEL_PART`` (1), ``LABEL_TABLE`` (0), ``LABEL_CLUTTER`` (2) or ``LABEL_OUTLIER`` (-1).
    true_deviation_mm : (N,) float64
        Signed deviation of the as-built surface at each part point, without the noise; NaN elsewhere.
    near_edge : (N,) bool
        Part points whose nominal foot lies within the displacement's reach of a sharp CAD edge, where
        ``true_deviation_mm`` may not be the distance to the nominal (see the module notes).
    true_normal : (N, 3) float64
        Outward unit normal of the nominal surface at each part point's foot (CAD frame); NaN elsewhere.
    cad_from_scan : Rigid3
        The true pose of the scan in the CAD frame.
    options : dict
        The parameters, JSON-ready.
    """

    points_mm: np.ndarray
    label: np.ndarray
    true_deviation_mm: np.ndarray
    near_edge: np.ndarray
    true_normal: np.ndarray
    cad_from_scan: Rigid3
    options: dict[str, Any]

    def cloud(self) -> PointCloud:
        """The scan as a :class:`PointCloud` (scanner frame) with its truth as named scalar fields."""
        return PointCloud(self.points_mm, fields={"label": self.label.astype(np.float64),
                                                   "true_deviation": self.true_deviation_mm})

    def truth(self) -> dict[str, Any]:
        """JSON-ready truth: the pose, the counts and the parameters."""
        counts = {name: int(np.sum(self.label == value)) for name, value in
                  (("part", LABEL_PART), ("table", LABEL_TABLE), ("clutter", LABEL_CLUTTER),
                   ("outliers", LABEL_OUTLIER))}
        part = self.label == LABEL_PART
        return {"cad_from_scan": self.cad_from_scan.as_matrix().tolist(), "counts": counts,
                "true_deviation_mm": {"min": float(np.nanmin(self.true_deviation_mm[part])),
                                      "max": float(np.nanmax(self.true_deviation_mm[part]))},
                "options": self.options}


def _displacement(points: np.ndarray, normals: np.ndarray, bumps: Sequence[Bump], shrinkage: float,
                  warp_mm: float, centroid: np.ndarray, footprint_radius: float) -> np.ndarray:
    """(N, 3) as-built displacement ``v(p)`` of nominal surface points (CAD frame, mm)."""
    v = np.zeros_like(points)
    for bump in bumps:
        r = np.linalg.norm(points - np.asarray(bump.center_mm, dtype=np.float64), axis=1)
        v += (bump.height_mm * np.exp(-((r / bump.radius_mm) ** 2)))[:, None] * normals
    if shrinkage:
        v -= shrinkage * (points - centroid)
    if warp_mm:
        rho2 = ((points[:, :2] - centroid[:2]) ** 2).sum(axis=1) / footprint_radius**2
        v[:, 2] += warp_mm * rho2
    return v


def _near_sharp_edge(cad: Mesh, points: np.ndarray, reach_mm: np.ndarray) -> np.ndarray:
    """(N,) bool: points within their ``reach_mm`` (N,) of an edge whose faces meet at more than 20 degrees."""
    import trimesh
    from scipy.spatial import cKDTree

    mesh = trimesh.Trimesh(cad.vertices_mm, cad.faces, process=False)
    sharp = mesh.face_adjacency_edges[mesh.face_adjacency_angles > _SHARP_EDGE_RAD]
    largest = float(reach_mm.max(initial=0.0))
    if sharp.size == 0 or largest <= 0:
        return np.zeros(len(points), dtype=bool)
    a, b = mesh.vertices[sharp[:, 0]], mesh.vertices[sharp[:, 1]]
    step = max(largest / 4.0, 1e-3 * float(np.ptp(mesh.vertices, axis=0).max()))
    counts = np.maximum(2, np.ceil(np.linalg.norm(b - a, axis=1) / step).astype(np.int64) + 1)
    t = np.concatenate([np.linspace(0.0, 1.0, c) for c in counts])
    owner = np.repeat(np.arange(len(a)), counts)
    samples = a[owner] + t[:, None] * (b - a)[owner]
    distance, _ = cKDTree(samples).query(points, distance_upper_bound=largest + step)
    return np.asarray(distance <= reach_mm + step)


def scan_cad(
    cad: Mesh,
    *,
    bumps: Sequence[Bump] = (),
    shrinkage: float = 0.0,
    warp_mm: float = 0.0,
    noise_mm: float = 0.0,
    spacing_mm: float | None = None,
    views: int = 4,
    elevation_deg: float = 50.0,
    outlier_fraction: float = 0.0,
    table: bool = True,
    clutter: bool = False,
    scan_from_cad: Rigid3 | None = None,
    rng: np.random.Generator | int | None = None,
) -> SyntheticScan:
    """Scan ``cad`` (as built with the given defects) from ``views`` directions above the table.

    Parameters
    ----------
    cad : Mesh
        The nominal part (CAD frame, mm, outward normals); it rests on the table with its lowest point.
    bumps, shrinkage, warp_mm
        The as-built defects (see the module notes). ``shrinkage`` is a ratio (0.002 = 0.2 %).
    noise_mm : float
        Standard deviation of the range noise along each ray (mm).
    spacing_mm : float, optional
        Point spacing on the part (mm); default ``bounding diagonal / 250``.
    views : int
        Scanner positions on a ring around the part (plus none below: the table hides the bottom).
    elevation_deg : float
        Elevation of the ring above the table (degrees).
    outlier_fraction : float
        Outliers added, as a share of the final point count (0 to 0.9).
    table, clutter : bool
        Keep the table's points; put a small box on the table beside the part.
    scan_from_cad : Rigid3, optional
        The scanner frame; default a random pose.
    rng : numpy.random.Generator or int or None

    Returns
    -------
    SyntheticScan
    """
    gen = np.random.default_rng(rng)
    if not (0.0 <= outlier_fraction < 0.9 and noise_mm >= 0 and views >= 1 and -0.5 < shrinkage < 0.5):
        raise InvalidValueError("scan_cad: need 0 <= outlier_fraction < 0.9, noise_mm >= 0, views >= 1, "
                                f"|shrinkage| < 0.5; got {outlier_fraction}, {noise_mm}, {views}, {shrinkage}")
    vertices = np.asarray(cad.vertices_mm)
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    extent = high - low
    diagonal = float(np.linalg.norm(extent))
    spacing = float(spacing_mm) if spacing_mm is not None else diagonal / 250.0
    centre = (low + high) / 2.0
    # world = table frame: the part's footprint centred at the origin, its lowest point on z = 0
    world_from_cad = Rigid3(np.eye(3), np.array([-centre[0], -centre[1], -low[2]]))
    objects = [SceneObject(cad, world_from_cad, object_id=1, name="part")]
    if clutter:
        size = 0.3 * max(extent[0], extent[1])
        block = _box_mesh(size, 0.6 * size, 0.5 * size)
        objects.append(SceneObject(block, Rigid3.from_rotvec([0.0, 0.0, 0.5], [0.5 * extent[0] + size, 0.0, 0.0]),
                                   object_id=_CLUTTER_ID, name="clutter"))
    half_table = 0.7 * max(extent[0], extent[1]) + (0.5 * max(extent[0], extent[1]) if clutter else 0.0)
    scene = Scene(tuple(objects), table=Table(half_size_mm=np.array([half_table, half_table])))
    caster = SceneRaycaster(scene)

    distance = 3.0 * diagonal
    fov_mm = 2.2 * half_table
    focal = distance / spacing  # pixels per mm at the part's distance = 1 / spacing
    side = math.ceil(fov_mm / spacing)
    intrinsics = CameraIntrinsics(np.array([[focal, 0.0, (side - 1) / 2.0], [0.0, focal, (side - 1) / 2.0],
                                            [0.0, 0.0, 1.0]]), np.zeros(0), side, side)
    target = np.array([0.0, 0.0, 0.4 * extent[2]])
    chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    for cam_from_world in orbit(target, distance, elevation_deg, views, start_azimuth_deg=gen.uniform(0, 360)):
        camera = PinholeCamera(intrinsics, cam_from_world)
        pixels = pixel_grid(side, side) + gen.uniform(-0.5, 0.5, 2)  # a random sub-pixel phase per view
        origin, directions = camera.rays_world(pixels)
        hits = caster.cast(origin, directions)
        keep = hits.hit & ((hits.object_id != 0) | table)
        d = directions[keep] / np.linalg.norm(directions[keep], axis=1, keepdims=True)
        chunks.append((hits.points_world_mm[keep], hits.normals_world[keep], hits.object_id[keep], d,
                       hits.triangle_id[keep]))
    points_w = np.vstack([c[0] for c in chunks])
    normals_w = np.vstack([c[1] for c in chunks])
    object_id = np.concatenate([c[2] for c in chunks])
    ray = np.vstack([c[3] for c in chunks])

    part = object_id == 1
    cad_from_world = world_from_cad.inverse()
    p_cad = cad_from_world.apply(points_w[part])
    n_cad = normals_w[part]  # world_from_cad is a pure translation
    footprint = 0.5 * float(np.linalg.norm(extent[:2]))
    v = _displacement(p_cad, n_cad, bumps, shrinkage, warp_mm, vertices.mean(axis=0), footprint)
    deviation = np.full(len(points_w), np.nan)
    deviation[part] = np.einsum("ij,ij->i", n_cad, v)
    true_normal = np.full((len(points_w), 3), np.nan)
    true_normal[part] = n_cad
    near = np.zeros(len(points_w), dtype=bool)
    near[part] = _near_sharp_edge(cad, p_cad, 2.0 * np.linalg.norm(v, axis=1) + 3.0 * noise_mm)
    points_w[part] += v  # world and CAD axes coincide
    if noise_mm:
        points_w += gen.normal(0.0, noise_mm, len(points_w))[:, None] * ray

    label = np.where(object_id == 1, LABEL_PART, np.where(object_id == 0, LABEL_TABLE, LABEL_CLUTTER)).astype(np.int8)
    n_out = round(outlier_fraction / (1.0 - outlier_fraction) * len(points_w))
    if n_out:
        # spread over the scanned volume: the table's extent, up to above the part
        box_low = np.array([-half_table, -half_table, 0.0])
        box_high = np.array([half_table, half_table, max(1.5 * extent[2], 0.5 * max(extent[0], extent[1]))])
        points_w = np.vstack([points_w, gen.uniform(box_low, box_high, (n_out, 3))])
        label = np.concatenate([label, np.full(n_out, LABEL_OUTLIER, np.int8)])
        deviation = np.concatenate([deviation, np.full(n_out, np.nan)])
        near = np.concatenate([near, np.zeros(n_out, dtype=bool)])
        true_normal = np.vstack([true_normal, np.full((n_out, 3), np.nan)])
    order = gen.permutation(len(points_w))  # scanners do not list points by kind

    scan_from = scan_from_cad if scan_from_cad is not None else Rigid3.random(gen, max_translation_mm=diagonal)
    scan_from_world = scan_from @ cad_from_world
    options = {"bumps": [b.to_dict() for b in bumps], "shrinkage": shrinkage, "warp_mm": warp_mm,
               "noise_mm": noise_mm, "spacing_mm": spacing, "views": views, "elevation_deg": elevation_deg,
               "outlier_fraction": outlier_fraction, "table": table, "clutter": clutter}
    return SyntheticScan(scan_from_world.apply(points_w[order]), label[order], deviation[order], near[order],
                         true_normal[order], scan_from.inverse(), options)


def _box_mesh(x: float, y: float, z: float) -> Mesh:
    """A box ``x × y × z`` mm standing on z = 0, centred on the z axis, outward normals."""
    corners = np.array([[sx * x / 2, sy * y / 2, sz * z] for sz in (0, 1) for sy in (-1, 1) for sx in (-1, 1)])
    faces = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                      [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]])
    return Mesh(corners, faces)

