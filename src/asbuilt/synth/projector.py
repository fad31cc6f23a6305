"""Structured-light captures: a projector (a pinhole "inverse camera") lights the scene with pattern images.

A surface point seen by the camera is lit by the projector when it lies in front of the projector,
projects inside the pattern image, faces the projector, and the segment from the point (offset by
``epsilon`` along its normal) to the projector's centre is free. Its radiance is::

    albedo * (ambient + gain * pattern(x_p, y_p) * max(0, cos(normal, direction to the projector)))

with the pattern sampled bilinearly at the point's exact projector pixel ``(x_p, y_p)`` (pixel
centres at integers). The scene's own lights are off (a dark room); ``ambient`` stands for stray light.

Rays are cast once by :func:`prepare_capture`; :meth:`ProjectorSetup.render` then turns any pattern
into an image with a gather and a weighted sum (a few tens of ms per megapixel), so a sequence of
patterns (Gray code, phase shift) costs little more than one. Pixels across discontinuities (ids,
depth, creases, projector shadows, albedo jumps) keep ``k x k`` sub-pixel samples, as in photos.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from asbuilt.errors import InvalidValueError
from asbuilt.synth.camera import PinholeCamera
from asbuilt.synth.photo import frame_truth
from asbuilt.synth.scene import Scene
from asbuilt.synth.sensor import SensorNoise, develop
from asbuilt.synth.shading import Tracer, discontinuity_flags, render_pixels, subpixel_offsets
from asbuilt.synth.truth import FrameTruth

__all__ = ["ProjectorCapture", "ProjectorSetup", "prepare_capture", "render_projector_capture"]

_LUMA = np.array([0.299, 0.587, 0.114])


def _projector_samples(tracer: Tracer, camera: PinholeCamera, projector: PinholeCamera,
                       pixels: np.ndarray) -> dict[str, np.ndarray]:
    """Per sample: the centre-truth fields plus projector coordinates, lit flag and cosine."""
    s = tracer.trace(camera, pixels)
    hits = s.hits
    n = len(hits)
    proj_xy = np.full((n, 2), np.nan)
    cos = np.zeros(n)
    lit = np.zeros(n, dtype=bool)
    in_frustum = np.zeros(n, dtype=bool)
    sel = np.flatnonzero(hits.hit)
    if sel.size:
        points = hits.points_world_mm[sel]
        xy = projector.project(points)
        w, h = projector.width, projector.height
        inside = ((xy[:, 0] >= -0.5) & (xy[:, 0] <= w - 0.5) & (xy[:, 1] >= -0.5) & (xy[:, 1] <= h - 0.5))
        inside &= np.isfinite(xy).all(axis=1)
        normal = hits.normals_world[sel]
        view = -s.directions[sel]
        flip = np.einsum("ij,ij->i", normal, view) < 0.0
        normal = np.where(flip[:, None], -normal, normal)
        to_projector = projector.center_world_mm[None, :] - points
        c = np.einsum("ij,ij->i", normal, to_projector) / np.linalg.norm(to_projector, axis=1)
        candidate = np.flatnonzero(inside & (c > 0.0))
        visible = np.zeros(sel.size, dtype=bool)
        if candidate.size:
            visible[candidate] = tracer.raycaster.visible_from(points[candidate], normal[candidate],
                                                               projector.center_world_mm)
        in_frustum[sel] = inside
        lit[sel] = visible
        cos[sel] = np.where(visible, c, 0.0)
        proj_xy[sel[visible]] = xy[visible]
    return {"depth_mm": np.where(hits.hit, hits.t, np.nan), "points_world_mm": hits.points_world_mm,
            "normals_world": hits.normals_world, "object_id": hits.object_id, "marker_index": s.marker_index,
            "lit_by": lit.astype(np.uint16), "in_frustum": in_frustum, "projector_xy": proj_xy, "cos": cos,
            "albedo": s.albedo}


def _bilinear(pattern: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Sample an (H, W, C) float64 image bilinearly at (N, 2) pixel positions (edge pixels replicated)."""
    h, w = pattern.shape[:2]
    x = np.clip(xy[:, 0], 0.0, w - 1.0)
    y = np.clip(xy[:, 1], 0.0, h - 1.0)
    x0 = np.minimum(np.floor(x).astype(np.int64), w - 2) if w > 1 else np.zeros(len(x), np.int64)
    y0 = np.minimum(np.floor(y).astype(np.int64), h - 2) if h > 1 else np.zeros(len(y), np.int64)
    fx = (x - x0)[:, None]
    fy = (y - y0)[:, None]
    x1 = np.minimum(x0 + 1, w - 1)
    y1 = np.minimum(y0 + 1, h - 1)
    flat = pattern.reshape(h * w, -1)
    top = flat[y0 * w + x0] * (1.0 - fx) + flat[y0 * w + x1] * fx
    bottom = flat[y1 * w + x0] * (1.0 - fx) + flat[y1 * w + x1] * fx
    return top * (1.0 - fy) + bottom * fy


def _pattern_rgb(pattern: np.ndarray, projector: PinholeCamera) -> np.ndarray:
    """(Hp, Wp, 3) RGB or (Hp, Wp, 1) grey float64 pattern in [0, 1]."""
    p = np.asarray(pattern)
    if p.shape[:2] != (projector.height, projector.width) or p.ndim not in (2, 3):
        raise InvalidValueError(f"pattern: expected shape ({projector.height}, {projector.width}[, 3]) to match "
                                f"the projector, got {p.shape}")
    if p.dtype == np.uint8:
        v = p.astype(np.float64) / 255.0
    elif p.dtype == np.uint16:
        v = p.astype(np.float64) / 65535.0
    elif np.issubdtype(p.dtype, np.floating) or p.dtype == np.bool_:
        v = p.astype(np.float64)
    else:
        raise InvalidValueError(f"pattern: expected uint8, uint16, bool or float values, got {p.dtype}")
    if v.ndim == 2:
        return v[..., None]
    if v.shape[2] != 3:
        raise InvalidValueError(f"pattern: expected 1 or 3 channels, got {v.shape[2]}")
    return np.ascontiguousarray(v[..., ::-1])  # BGR image -> RGB


@dataclass(frozen=True, slots=True)
class ProjectorCapture:
    """A rendered capture sequence.

    Attributes
    ----------
    images : tuple of (H, W, 3) uint8 BGR or (H, W) uint8 arrays
        One per pattern.
    truth : FrameTruth
        The camera's truth; ``lit_by`` bit 0 = lit by the projector.
    projector : PinholeCamera
        The projector (intrinsics of the pattern image and ``projector_from_world`` as ``cam_from_world``).
    projector_xy : (H, W, 2) float64
        Projector pixel (x, y) of the surface point at each camera pixel centre, NaN where not lit.
    lit_mask : (H, W) bool
        Camera pixels whose surface point the projector lights.
    shadow_mask : (H, W) bool
        Surface points inside the projector's frustum that it cannot light (occluded or facing away).
    """

    images: tuple[np.ndarray, ...]
    truth: FrameTruth
    projector: PinholeCamera
    projector_xy: np.ndarray
    lit_mask: np.ndarray
    shadow_mask: np.ndarray


class ProjectorSetup:
    """A camera–projector pair looking at a scene, ray cast once (build it with :func:`prepare_capture`).

    Attributes
    ----------
    truth, projector_xy, lit_mask, shadow_mask
        As in :class:`ProjectorCapture`.
    """

    def __init__(self, scene: Scene, camera: PinholeCamera, projector: PinholeCamera, *, supersample: int = 4,
                 adaptive: bool = True, chunk_pixels: int = 1 << 18) -> None:
        k = int(supersample)
        if k < 1:
            raise InvalidValueError(f"supersample: must be >= 1, got {supersample}")
        self.camera = camera
        self.projector = projector
        tracer = Tracer(scene)

        def sample(pixels: np.ndarray) -> dict[str, np.ndarray]:
            return _projector_samples(tracer, camera, projector, pixels)

        maps = render_pixels(camera, sample, chunk_pixels=chunk_pixels)
        h, w = camera.height, camera.width
        self.truth = frame_truth(scene, camera, maps)
        self.projector_xy = maps["projector_xy"]
        self.lit_mask = maps["lit_by"] > 0
        self.shadow_mask = self.truth.hit_mask & maps["in_frustum"] & ~self.lit_mask
        for a in (self.projector_xy, self.lit_mask, self.shadow_mask):
            a.setflags(write=False)
        if k > 1:
            values = (maps["albedo"] * maps["cos"][..., None]).astype(np.float32)
            flags = (discontinuity_flags(object_id=maps["object_id"], marker_index=maps["marker_index"],
                                         lit=maps["lit_by"], depth_mm=maps["depth_mm"],
                                         normals=maps["normals_world"], values=values)
                     if adaptive else np.ones((h, w), dtype=bool))
        else:
            flags = np.zeros((h, w), dtype=bool)
        keep = np.flatnonzero(~flags.ravel())
        pixel = [keep]
        weight = [np.ones(keep.size)]
        xy = [maps["projector_xy"].reshape(-1, 2)[keep]]
        cos = [maps["cos"].ravel()[keep]]
        albedo = [maps["albedo"].reshape(-1, 3)[keep]]
        del maps
        edge = np.flatnonzero(flags.ravel())
        offsets = subpixel_offsets(k)
        per_chunk = max(1, int(chunk_pixels) // (k * k))
        for start in range(0, edge.size, per_chunk):
            sel = edge[start:start + per_chunk]
            centres = np.column_stack([sel % w, sel // w]).astype(np.float64)
            sub = sample((centres[:, None, :] + offsets[None, :, :]).reshape(-1, 2))
            pixel.append(np.repeat(sel, k * k))
            weight.append(np.full(sel.size * k * k, 1.0 / (k * k)))
            xy.append(sub["projector_xy"])
            cos.append(sub["cos"])
            albedo.append(sub["albedo"])
        self.supersampled_pixels = int(edge.size)
        all_pixel = np.concatenate(pixel)
        all_weight = np.concatenate(weight)
        all_cos = np.concatenate(cos)
        all_albedo = np.concatenate(albedo)
        self._samples = int(all_pixel.size)
        # what every pattern needs: the ambient image, and per lit sample its pixel, projector xy and gain
        self._ambient_image = np.column_stack([np.bincount(all_pixel, weights=all_weight * all_albedo[:, c],
                                                           minlength=h * w) for c in range(3)]).reshape(h, w, 3)
        lit = np.flatnonzero(all_cos > 0)
        self._lit_pixel = all_pixel[lit]
        self._lit_xy = np.concatenate(xy)[lit]
        self._lit_gain = (all_weight * all_cos)[lit, None] * all_albedo[lit]

    @property
    def samples(self) -> int:
        """Number of ray samples kept (one per plain pixel, ``k * k`` per supersampled pixel)."""
        return self._samples

    def linear(self, pattern: np.ndarray, *, ambient: float = 0.05, gain: float = 0.9) -> np.ndarray:
        """(H, W, 3) float64 linear RGB radiance of the scene under ``pattern``.

        ``pattern`` is a (Hp, Wp) or (Hp, Wp, 3) BGR image of the projector's size: uint8 (0–255),
        uint16, bool or float in [0, 1].
        """
        rgb = _pattern_rgb(pattern, self.projector)
        h, w = self.camera.height, self.camera.width
        out = self._ambient_image * float(ambient)
        if self._lit_pixel.size:
            value = _bilinear(rgb, self._lit_xy)
            lit = np.empty((h * w, 3))
            for c in range(3):
                weights = self._lit_gain[:, c] * value[:, c if value.shape[1] == 3 else 0]
                lit[:, c] = np.bincount(self._lit_pixel, weights=weights, minlength=h * w)
            out += float(gain) * lit.reshape(h, w, 3)
        return out

    def render(self, pattern: np.ndarray, *, ambient: float = 0.05, gain: float = 0.9, blur_sigma_px: float = 0.0,
               noise: SensorNoise | None = None, gamma: float | None = None, exposure: float = 1.0,
               grayscale: bool = False, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """The camera image under one pattern: (H, W, 3) uint8 BGR, or (H, W) uint8 when ``grayscale``."""
        gen = np.random.default_rng(rng)
        radiance = self.linear(pattern, ambient=ambient, gain=gain)
        if grayscale:
            radiance = radiance @ _LUMA
        image, _ = develop(radiance, self.camera, blur_sigma_px=blur_sigma_px, exposure=exposure, noise=noise,
                           gamma=gamma, rng=gen)
        return image

    def capture(self, patterns: Sequence[np.ndarray], *, ambient: float = 0.05, gain: float = 0.9,
                blur_sigma_px: float = 0.0, noise: SensorNoise | None = None, gamma: float | None = None,
                exposure: float = 1.0, grayscale: bool = False, rng: np.random.Generator | int | None = None,
                progress: Callable[[int, int], None] | None = None) -> ProjectorCapture:
        """Render one image per pattern (same options for each) into a :class:`ProjectorCapture`."""
        gen = np.random.default_rng(rng)
        images = []
        for i, p in enumerate(patterns):
            images.append(self.render(p, ambient=ambient, gain=gain, blur_sigma_px=blur_sigma_px, noise=noise,
                                      gamma=gamma, exposure=exposure, grayscale=grayscale, rng=gen))
            if progress is not None:
                progress(i + 1, len(patterns))
        return ProjectorCapture(tuple(images), self.truth, self.projector, self.projector_xy, self.lit_mask,
                                self.shadow_mask)


def prepare_capture(scene: Scene, camera: PinholeCamera, projector: PinholeCamera, *, supersample: int = 4,
                    adaptive: bool = True, chunk_pixels: int = 1 << 18) -> ProjectorSetup:
    """Cast the camera's rays once and find where the projector lights the scene (see :class:`ProjectorSetup`).

    ``projector`` is a :class:`PinholeCamera` whose intrinsics describe the pattern image and whose
    ``cam_from_world`` is ``projector_from_world``.
    """
    return ProjectorSetup(scene, camera, projector, supersample=supersample, adaptive=adaptive,
                          chunk_pixels=chunk_pixels)


def render_projector_capture(
    scene: Scene,
    camera: PinholeCamera,
    projector: PinholeCamera,
    patterns: Sequence[np.ndarray],
    *,
    ambient: float = 0.05,
    gain: float = 0.9,
    blur_sigma_px: float = 0.0,
    noise: SensorNoise | None = None,
    gamma: float | None = None,
    exposure: float = 1.0,
    grayscale: bool = False,
    supersample: int = 4,
    adaptive: bool = True,
    rng: np.random.Generator | int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ProjectorCapture:
    """Render what ``camera`` sees while ``projector`` shows each of ``patterns`` in turn.

    Parameters
    ----------
    scene : Scene
        Its lights are ignored (a dark room); markers and textures change the albedo.
    camera, projector : PinholeCamera
        The projector's intrinsics have the patterns' size.
    patterns : sequence of (Hp, Wp) or (Hp, Wp, 3) arrays
        BGR images (uint8, uint16, bool or float in [0, 1]).
    ambient, gain : float
        Radiance = albedo * (ambient + gain * pattern * cos).
    blur_sigma_px, noise, gamma, exposure
        Camera optics and sensor, as in :func:`~asbuilt.synth.photo.render_photo`.
    grayscale : bool
        Return (H, W) uint8 images (luma) instead of BGR.
    supersample, adaptive
        Anti-aliasing of the camera image.
    rng : numpy Generator, int or None
        Sensor noise randomness.
    """
    setup = prepare_capture(scene, camera, projector, supersample=supersample, adaptive=adaptive)
    return setup.capture(patterns, ambient=ambient, gain=gain, blur_sigma_px=blur_sigma_px, noise=noise,
                         gamma=gamma, exposure=exposure, grayscale=grayscale, rng=rng, progress=progress)
