"""Surface appearance and lighting at ray hits, and the adaptive supersampling shared by the renderers.

A sample is one ray through a (sub-)pixel position. :class:`Tracer` casts it, looks up the surface's
albedo (material texture in the object's frame, or the marker printed there) and shades it with
Lambert + ambient + Blinn–Phong, casting one shadow ray per light.

Anti-aliasing is a box filter over each pixel estimated with ``k x k`` stratified samples at offsets
``((i + 0.5) / k - 0.5)`` from the pixel centre, spent only where it matters: a first pass renders one
sample at each pixel centre, then every pixel whose 3x3 neighbourhood shows a discontinuity (object
id, marker, shadow state, depth jump, crease, or a jump in value) is rendered again with ``k x k``
samples. A straight edge crossing a pixel always leaves a neighbour's centre on its other side, so
every pixel an edge touches is re-rendered and the edge's position is unbiased.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from asbuilt.errors import InvalidValueError
from asbuilt.synth.camera import PinholeCamera, transform_points
from asbuilt.synth.raycast import TABLE_ID, RayHits, SceneRaycaster
from asbuilt.synth.scene import DirectionalLight, PointLight, Scene

if TYPE_CHECKING:
    from asbuilt.synth.markers import Marker

__all__ = ["SampleSet", "Tracer", "discontinuity_flags", "subpixel_offsets"]


def _marker_box(marker: Marker, scene: Scene) -> np.ndarray:
    """(2, 3) world bounding box (min, max) of a marker's printed area, padded by 1e-6 relative + 1e-6 mm."""
    world_from_marker = scene.world_from_parent(marker.parent_id) @ marker.parent_from_marker
    hx, hy = marker.half_extent_mm
    corners = world_from_marker.apply(np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]]))
    pad = 1e-6 + 1e-6 * float(np.abs(corners).max())
    return np.vstack([corners.min(axis=0) - pad, corners.max(axis=0) + pad])


def subpixel_offsets(k: int) -> np.ndarray:
    """(k*k, 2) stratified offsets ``((i + 0.5) / k - 0.5)`` in x and y from a pixel centre (px)."""
    if int(k) < 1:
        raise InvalidValueError(f"supersample: must be >= 1, got {k}")
    s = (np.arange(int(k)) + 0.5) / int(k) - 0.5
    yy, xx = np.meshgrid(s, s, indexing="ij")
    return np.column_stack([xx.ravel(), yy.ravel()])


@dataclass(slots=True)
class SampleSet:
    """Ray samples with their surface properties (N rays).

    Attributes
    ----------
    hits : RayHits
    directions : (N, 3) float64
        World ray directions (camera-frame z = 1: ``hits.t`` is the depth).
    albedo : (N, 3) float64
        Linear RGB albedo at the hit (0 where nothing is hit).
    specular, shininess : (N,) float64
        Blinn–Phong parameters at the hit (markers are matte).
    marker_index : (N,) int32
        Index in ``scene.markers`` of the marker printed at the hit, -1 for none.
    """

    hits: RayHits
    directions: np.ndarray
    albedo: np.ndarray
    specular: np.ndarray
    shininess: np.ndarray
    marker_index: np.ndarray


class Tracer:
    """Casts camera rays into a scene and shades the hits."""

    def __init__(self, scene: Scene, raycaster: SceneRaycaster | None = None) -> None:
        self.scene = scene
        self.raycaster = raycaster or SceneRaycaster(scene)
        self._object_from_world = {o.object_id: o.world_from_object.inverse() for o in scene.objects}
        self._materials = {o.object_id: o.material for o in scene.objects}
        if scene.table is not None:
            self._materials[TABLE_ID] = scene.table.material
        self._marker_from_world = [(scene.world_from_parent(m.parent_id) @ m.parent_from_marker).inverse()
                                   for m in scene.markers]
        self._marker_boxes = [_marker_box(m, scene) for m in scene.markers]

    def trace(self, camera: PinholeCamera, pixels: np.ndarray) -> SampleSet:
        """Cast rays through ``pixels`` (N, 2) and look up the surfaces hit."""
        origin, directions = camera.rays_world(pixels)
        hits = self.raycaster.cast(origin, directions)
        return self.surface(hits, directions)

    def surface(self, hits: RayHits, directions: np.ndarray) -> SampleSet:
        """Albedo, specular parameters and marker index at the hits."""
        n = len(hits)
        albedo = np.zeros((n, 3))
        specular = np.zeros(n)
        shininess = np.ones(n)
        marker_index = np.full(n, -1, dtype=np.int32)
        ids = hits.object_id
        on_parent: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for k, (marker, marker_from_world, box) in enumerate(zip(self.scene.markers, self._marker_from_world,
                                                                 self._marker_boxes, strict=True)):
            if marker.parent_id not in on_parent:
                parent_sel = np.flatnonzero(ids == marker.parent_id)
                on_parent[marker.parent_id] = (parent_sel, hits.points_world_mm[parent_sel])
            sel, p = on_parent[marker.parent_id]
            if sel.size == 0:
                continue
            x, y, z = p[:, 0], p[:, 1], p[:, 2]
            near = (x >= box[0, 0]) & (x <= box[1, 0]) & (y >= box[0, 1]) & (y <= box[1, 1])
            if marker.parent_id != TABLE_ID:  # table points lie at z = 0, inside every table marker's box
                near &= (z >= box[0, 2]) & (z <= box[1, 2])
            sel, p = sel[near], p[near]
            if sel.size == 0:
                continue
            local = transform_points(marker_from_world, p)
            scale = np.maximum(np.maximum(np.abs(p[:, 0]), np.abs(p[:, 1])), np.abs(p[:, 2]))
            on_plane = np.abs(local[:, 2]) <= 1e-6 * np.maximum(1.0, scale / 1000.0)
            sel, local = sel[on_plane], local[on_plane]
            if sel.size == 0:
                continue
            inside, rgb = marker.sample(local[:, :2])
            chosen = sel[inside]
            albedo[chosen] = rgb[inside]
            specular[chosen] = 0.0
            marker_index[chosen] = k
        for object_id, material in self._materials.items():
            sel = np.flatnonzero((ids == object_id) & (marker_index < 0))
            if sel.size == 0:
                continue
            points = hits.points_world_mm[sel]
            if object_id != TABLE_ID:
                points = transform_points(self._object_from_world[object_id], points)
            albedo[sel] = material.albedo(points)
            specular[sel] = material.specular
            shininess[sel] = material.shininess
        return SampleSet(hits, directions, albedo, specular, shininess, marker_index)

    def shade(self, samples: SampleSet) -> tuple[np.ndarray, np.ndarray]:
        """``(radiance (N, 3) float64 linear RGB, lit_by (N,) uint16 bit mask of the lights reaching the hit)``."""
        hits = samples.hits
        n = len(hits)
        radiance = np.zeros((n, 3))
        lit_by = np.zeros(n, dtype=np.uint16)
        radiance[~hits.hit] = self.scene.background_rgb
        sel = np.flatnonzero(hits.hit)
        if sel.size == 0:
            return radiance, lit_by
        points = hits.points_world_mm[sel]
        view = -samples.directions[sel]
        view /= np.linalg.norm(view, axis=1, keepdims=True)
        normal = hits.normals_world[sel].copy()
        flip = np.einsum("ij,ij->i", normal, view) < 0.0
        normal[flip] *= -1.0
        diffuse = np.full(sel.size, float(self.scene.ambient))
        highlight = np.zeros(sel.size)
        for bit, light in enumerate(self.scene.lights):
            if isinstance(light, PointLight):
                to_light = light.position_mm[None, :] - points
                distance = np.linalg.norm(to_light, axis=1)
                unit = to_light / distance[:, None]
                power = np.full(sel.size, light.intensity)
                if light.reference_distance_mm is not None:
                    power *= (light.reference_distance_mm / distance) ** 2
            elif isinstance(light, DirectionalLight):
                unit = np.broadcast_to(light.towards_light, points.shape)
                power = np.full(sel.size, light.intensity)
            else:  # pragma: no cover - Scene validates its lights' types through the union
                raise InvalidValueError(f"unknown light {light!r}")
            cos = np.einsum("ij,ij->i", normal, unit)
            facing = np.flatnonzero(cos > 0.0)
            if facing.size == 0:
                continue
            start = points[facing] + self.raycaster.epsilon_mm * normal[facing]
            if isinstance(light, PointLight):
                blocked = self.raycaster.occluded(start, light.position_mm[None, :] - start, t_max=1.0)
            else:
                blocked = self.raycaster.occluded(start, unit[facing])
            lit = facing[~blocked]
            lit_by[sel[lit]] |= np.uint16(1 << bit)
            diffuse[lit] += power[lit] * cos[lit]
            shiny = lit[samples.specular[sel[lit]] > 0.0]
            if shiny.size:
                half = unit[shiny] + view[shiny]
                half /= np.linalg.norm(half, axis=1, keepdims=True)
                cos_h = np.clip(np.einsum("ij,ij->i", normal[shiny], half), 0.0, 1.0)
                highlight[shiny] += (power[shiny] * samples.specular[sel[shiny]]
                                     * cos_h ** samples.shininess[sel[shiny]])
        radiance[sel] = samples.albedo[sel] * diffuse[:, None] + highlight[:, None]
        return radiance, lit_by


def _neighbour_pairs(h: int, w: int) -> Iterator[tuple[tuple[slice, slice], tuple[slice, slice]]]:
    """Index pairs (a, b) of every pair of 8-neighbours, as slices of an (h, w) array."""
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        ya, yb = slice(0, h - dy), slice(dy, h)
        xa, xb = (slice(0, w - dx), slice(dx, w)) if dx >= 0 else (slice(-dx, w), slice(0, w + dx))
        yield (ya, xa), (yb, xb)


def discontinuity_flags(
    *,
    object_id: np.ndarray,
    marker_index: np.ndarray,
    lit: np.ndarray,
    depth_mm: np.ndarray,
    normals: np.ndarray,
    values: np.ndarray,
    value_tol: float = 0.08,
    depth_rel_tol: float = 0.02,
    crease_cos: float = float(np.cos(np.radians(10.0))),
    band_rows: int = 256,
) -> np.ndarray:
    """(H, W) bool: pixels with an 8-neighbour across a discontinuity (they get supersampled).

    Parameters
    ----------
    object_id, marker_index, lit : (H, W) int arrays
        A change in any of them is a discontinuity (``lit`` is the light / projector bit mask).
    depth_mm : (H, W) float64
        A relative jump above ``depth_rel_tol`` is a discontinuity.
    normals : (H, W, 3) float64
        An angle above ``acos(crease_cos)`` between neighbours' normals is a crease.
    values : (H, W, C) float
        Shaded values (radiance or albedo); a change above ``value_tol`` in any channel counts.
    """
    h, w = object_id.shape
    flags = np.zeros((h, w), dtype=bool)
    for r0 in range(0, h, band_rows):
        r1 = min(h, r0 + band_rows + 1)
        band = slice(r0, r1)
        oid, mk, lt = object_id[band], marker_index[band], lit[band]
        z, nrm, val = depth_mm[band], normals[band], values[band]
        out = flags[band]
        for a, b in _neighbour_pairs(r1 - r0, w):
            differ = (oid[a] != oid[b]) | (mk[a] != mk[b]) | (lt[a] != lt[b])
            jump = np.abs(val[a] - val[b])
            if jump.ndim == 3:
                jump = np.maximum.reduce([jump[..., c] for c in range(jump.shape[-1])])
            differ |= jump > value_tol
            with np.errstate(invalid="ignore"):
                differ |= np.abs(z[a] - z[b]) > depth_rel_tol * np.fmin(z[a], z[b])
                differ |= np.einsum("ijk,ijk->ij", nrm[a], nrm[b]) < crease_cos
            out[a] |= differ
            out[b] |= differ
    return flags


def render_pixels(
    camera: PinholeCamera,
    sample: Callable[[np.ndarray], dict[str, np.ndarray]],
    *,
    chunk_pixels: int,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, np.ndarray]:
    """Evaluate ``sample(pixels (N, 2)) -> {name: (N, ...) array}`` at every pixel centre, in row chunks.

    Returns ``{name: (H, W, ...) array}``.
    """
    from asbuilt.synth.camera import pixel_grid

    h, w = camera.height, camera.width
    rows = max(1, int(chunk_pixels) // w)
    out: dict[str, np.ndarray] = {}
    for r0 in range(0, h, rows):
        r1 = min(h, r0 + rows)
        values = sample(pixel_grid(w, h, slice(r0, r1)))
        for name, v in values.items():
            if name not in out:
                out[name] = np.empty((h, w, *v.shape[1:]), dtype=v.dtype)
            out[name][r0:r1] = v.reshape(r1 - r0, w, *v.shape[1:])
        if progress is not None:
            progress(r1, h)
    return out
