"""Photo rendering: shaded, shadowed, anti-aliased images with their per-pixel truth.

Shading is Lambert + ambient + Blinn–Phong with a shadow ray per light; markers and textures are
looked up at each hit. Anti-aliasing is a box filter per pixel estimated by adaptive stratified
supersampling (:mod:`asbuilt.synth.shading`), so edges are unbiased; the truth maps (depth, points,
normals, ids) are taken at the pixel centres. The image is rendered in chunks of rows, so memory
grows with the image's maps only (a 5 MP photo stays well under 2 GB).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from asbuilt.errors import InvalidValueError
from asbuilt.synth.camera import PinholeCamera
from asbuilt.synth.scene import Scene
from asbuilt.synth.sensor import SensorNoise, develop
from asbuilt.synth.shading import Tracer, discontinuity_flags, render_pixels, subpixel_offsets
from asbuilt.synth.truth import FrameTruth

__all__ = ["PhotoRender", "render_photo"]


@dataclass(frozen=True, slots=True)
class PhotoRender:
    """A rendered photo and its truth.

    Attributes
    ----------
    image : (H, W, 3) uint8
        BGR (OpenCV's order), after noise, gamma and JPEG coding as requested.
    linear : (H, W, 3) float32
        BGR linear signal after vignetting, blur and exposure, before noise and encoding
        (1.0 = white): what an ideal linear sensor would record.
    truth : FrameTruth
        Camera, per-pixel depth, points, normals, object ids, markers, light masks, poses, dimensions.
    supersampled_pixels : int
        How many pixels were rendered with ``k x k`` samples.
    """

    image: np.ndarray
    linear: np.ndarray
    truth: FrameTruth
    supersampled_pixels: int


def _centre_sampler(tracer: Tracer, camera: PinholeCamera) -> Callable[[np.ndarray], dict[str, np.ndarray]]:
    def sample(pixels: np.ndarray) -> dict[str, np.ndarray]:
        s = tracer.trace(camera, pixels)
        radiance, lit_by = tracer.shade(s)
        hit = s.hits.hit
        return {"radiance": radiance, "depth_mm": np.where(hit, s.hits.t, np.nan),
                "points_world_mm": s.hits.points_world_mm, "normals_world": s.hits.normals_world,
                "object_id": s.hits.object_id, "marker_index": s.marker_index, "lit_by": lit_by}

    return sample


def render_truth_maps(tracer: Tracer, camera: PinholeCamera, *, chunk_pixels: int = 1 << 18,
                      progress: Callable[[int, int], None] | None = None) -> dict[str, np.ndarray]:
    """One sample per pixel centre: ``{"radiance", "depth_mm", "points_world_mm", "normals_world",
    "object_id", "marker_index", "lit_by"}`` maps of shape (H, W, ...)."""
    return render_pixels(camera, _centre_sampler(tracer, camera), chunk_pixels=chunk_pixels, progress=progress)


def frame_truth(scene: Scene, camera: PinholeCamera, maps: dict[str, np.ndarray]) -> FrameTruth:
    """The :class:`FrameTruth` of centre maps from :func:`render_truth_maps`."""
    return FrameTruth(camera, maps["depth_mm"], maps["points_world_mm"], maps["normals_world"], maps["object_id"],
                      maps["marker_index"], maps["lit_by"], scene.object_poses(), scene.to_dict())


def supersample_pixels(camera: PinholeCamera, flags: np.ndarray, k: int, chunk_pixels: int,
                       evaluate: Callable[[np.ndarray], np.ndarray], out: np.ndarray) -> int:
    """Replace ``out`` (H, W, C) at flagged pixels by the mean of ``evaluate`` over ``k x k`` sub-pixel samples.

    ``evaluate(pixels (M, 2)) -> (M, C)``. Returns the number of pixels re-rendered.
    """
    index = np.flatnonzero(flags.ravel())
    if index.size == 0 or k <= 1:
        return 0
    offsets = subpixel_offsets(k)
    per_chunk = max(1, int(chunk_pixels) // (k * k))
    flat = out.reshape(-1, out.shape[-1])
    w = camera.width
    for start in range(0, index.size, per_chunk):
        sel = index[start:start + per_chunk]
        centres = np.column_stack([sel % w, sel // w]).astype(np.float64)
        pixels = (centres[:, None, :] + offsets[None, :, :]).reshape(-1, 2)
        values = evaluate(pixels)
        flat[sel] = values.reshape(sel.size, k * k, -1).mean(axis=1)
    return int(index.size)


def render_photo(
    scene: Scene,
    camera: PinholeCamera,
    *,
    supersample: int = 4,
    adaptive: bool = True,
    blur_sigma_px: float = 0.0,
    noise: SensorNoise | None = None,
    vignetting: float = 0.0,
    exposure: float = 1.0,
    gamma: float | None = None,
    jpeg_quality: int | None = None,
    chunk_pixels: int = 1 << 18,
    progress: Callable[[int, int], None] | None = None,
    rng: np.random.Generator | int | None = None,
) -> PhotoRender:
    """Render a photo of ``scene`` taken by ``camera``.

    Parameters
    ----------
    scene : Scene
    camera : PinholeCamera
        Brown–Conrady distortion is exact (rays through the undistorted coordinates of each sample).
    supersample : int
        ``k``: pixels across discontinuities are rendered with ``k x k`` stratified samples (1 = none).
    adaptive : bool
        Supersample only pixels near discontinuities (default) or every pixel.
    blur_sigma_px : float
        Gaussian optical blur (px).
    noise : SensorNoise, optional
        Poisson–Gaussian sensor noise (None = noise-free).
    vignetting : float
        Strength of the cos^4 fall-off in [0, 1].
    exposure : float
        Gain from radiance to sensor value (1.0 = white surface facing a unit light reads ~1).
    gamma : float, optional
        Output encoding ``v ** (1 / gamma)``; None keeps a linear response.
    jpeg_quality : int, optional
        JPEG-code the image at this quality.
    chunk_pixels : int
        Rays cast at once (bounds the working memory).
    progress : callable(done, total), optional
        Called after each chunk of rows.
    rng : numpy Generator, int or None
        Randomness of the sensor noise.

    Returns
    -------
    PhotoRender
    """
    gen = np.random.default_rng(rng)
    k = int(supersample)
    if k < 1:
        raise InvalidValueError(f"render_photo: supersample must be >= 1, got {supersample}")
    tracer = Tracer(scene)
    h = camera.height
    total = h + 1

    def rows_done(done: int, _total: int) -> None:
        if progress is not None:
            progress(done, total)

    maps = render_truth_maps(tracer, camera, chunk_pixels=chunk_pixels, progress=rows_done)
    radiance = maps.pop("radiance")
    count = 0
    if k > 1:
        if adaptive:
            flags = discontinuity_flags(object_id=maps["object_id"], marker_index=maps["marker_index"],
                                        lit=maps["lit_by"], depth_mm=maps["depth_mm"], normals=maps["normals_world"],
                                        values=radiance.astype(np.float32))
        else:
            flags = np.ones((h, camera.width), dtype=bool)

        def evaluate(pixels: np.ndarray) -> np.ndarray:
            return tracer.shade(tracer.trace(camera, pixels))[0]

        count = supersample_pixels(camera, flags, k, chunk_pixels, evaluate, radiance)
    image, optics = develop(radiance, camera, vignetting=vignetting, blur_sigma_px=blur_sigma_px, exposure=exposure,
                            noise=noise, gamma=gamma, jpeg_quality=jpeg_quality, rng=gen)
    del radiance
    if progress is not None:
        progress(total, total)
    return PhotoRender(image, optics, frame_truth(scene, camera, maps), count)
