"""Depth rendering with an RGB-D sensor noise model (stereo-like), plus the colour image at the same camera.

The model of an active-stereo depth camera (RealSense-like):

- noise: Gaussian with ``sigma_z = k * z**2`` (stereo: a constant disparity error), ``k`` in 1/mm
  (``k = 1e-6`` is 1 mm at 1 m);
- invalid pixels (0 in the ``uint16`` image, NaN in mm) where nothing is hit, outside the working
  range, at depth edges (a 4-neighbour's depth differs by more than ``edge_jump_mm + edge_jump_rel * z``,
  or the neighbour has no depth; ``edge_width_px`` pixels wide), at grazing angles (the angle between
  the line of sight and the surface normal above ``grazing_deg``) and a random ``dropout`` fraction;
- quantisation: optionally of the disparity ``d = f * baseline / z`` to steps of ``disparity_step_px``,
  then of the depth to ``uint16`` units of ``depth_scale_mm`` (1.0 = 1 mm per unit, 0.1 = 0.1 mm).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from asbuilt.errors import InvalidValueError
from asbuilt.synth.camera import PinholeCamera
from asbuilt.synth.photo import PhotoRender, frame_truth, render_photo, render_truth_maps
from asbuilt.synth.scene import Scene
from asbuilt.synth.shading import Tracer
from asbuilt.synth.truth import FrameTruth

__all__ = ["DepthNoise", "DepthRender", "apply_depth_noise", "render_depth"]


@dataclass(frozen=True, slots=True)
class DepthNoise:
    """Parameters of the RGB-D noise model (see the module notes)."""

    sigma_coeff_per_mm: float = 1e-6
    edge_jump_mm: float = 2.0
    edge_jump_rel: float = 0.02
    edge_width_px: int = 1
    grazing_deg: float = 78.0
    range_mm: tuple[float, float] = (100.0, 10000.0)
    depth_scale_mm: float = 1.0
    disparity_step_px: float | None = None
    baseline_mm: float = 55.0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if not (self.sigma_coeff_per_mm >= 0 and self.edge_jump_mm >= 0 and self.edge_jump_rel >= 0):
            raise InvalidValueError("DepthNoise: sigma_coeff_per_mm, edge_jump_mm, edge_jump_rel must be >= 0")
        if not 0.0 < self.grazing_deg <= 90.0:
            raise InvalidValueError(f"DepthNoise.grazing_deg: must lie in (0, 90], got {self.grazing_deg}")
        if not (self.depth_scale_mm > 0 and math.isfinite(self.depth_scale_mm)):
            raise InvalidValueError(f"DepthNoise.depth_scale_mm: must be > 0, got {self.depth_scale_mm}")
        if self.disparity_step_px is not None and not (self.disparity_step_px > 0 and self.baseline_mm > 0):
            raise InvalidValueError("DepthNoise: disparity_step_px and baseline_mm must be > 0")
        if not 0.0 <= self.dropout < 1.0 or self.edge_width_px < 0:
            raise InvalidValueError("DepthNoise: dropout must lie in [0, 1) and edge_width_px be >= 0")

    def sigma_mm(self, depth_mm: np.ndarray) -> np.ndarray:
        """Noise standard deviation ``k * z**2`` (mm) at depth ``depth_mm``."""
        return self.sigma_coeff_per_mm * np.asarray(depth_mm, dtype=np.float64) ** 2

    def to_dict(self) -> dict[str, Any]:
        return {"model": "sigma_z = k z^2", "sigma_coeff_per_mm": self.sigma_coeff_per_mm,
                "edge_jump_mm": self.edge_jump_mm, "edge_jump_rel": self.edge_jump_rel,
                "edge_width_px": self.edge_width_px, "grazing_deg": self.grazing_deg, "range_mm": list(self.range_mm),
                "depth_scale_mm": self.depth_scale_mm, "disparity_step_px": self.disparity_step_px,
                "baseline_mm": self.baseline_mm, "dropout": self.dropout}


@dataclass(frozen=True, slots=True)
class DepthRender:
    """A depth frame as an RGB-D camera records it, with its truth.

    Attributes
    ----------
    depth_mm : (H, W) float64
        Measured depth (camera z) in mm after noise and quantisation, NaN where invalid.
    depth_raw : (H, W) uint16
        The same in sensor units of ``depth_scale_mm`` (0 = invalid), as a depth PNG stores it.
    depth_scale_mm : float
        Millimetres per ``depth_raw`` unit.
    valid : (H, W) bool
    edge_mask, grazing_mask : (H, W) bool
        Pixels invalidated at depth edges / at grazing angles.
    color : PhotoRender or None
        The colour image at the same camera.
    truth : FrameTruth
        Exact depth (``truth.depth_mm``), points, normals, ids at the pixel centres.
    noise : DepthNoise or None
    """

    depth_mm: np.ndarray
    depth_raw: np.ndarray
    depth_scale_mm: float
    valid: np.ndarray
    edge_mask: np.ndarray
    grazing_mask: np.ndarray
    color: PhotoRender | None
    truth: FrameTruth
    noise: DepthNoise | None


def _depth_edges(depth: np.ndarray, noise: DepthNoise) -> np.ndarray:
    import cv2

    h, w = depth.shape
    edges = np.zeros((h, w), dtype=bool)
    for a, b in (((slice(None), slice(0, w - 1)), (slice(None), slice(1, w))),
                 ((slice(0, h - 1), slice(None)), (slice(1, h), slice(None)))):
        za, zb = depth[a], depth[b]
        with np.errstate(invalid="ignore"):
            jump = np.abs(za - zb) > noise.edge_jump_mm + noise.edge_jump_rel * np.fmin(za, zb)
        jump |= np.isnan(za) != np.isnan(zb)
        edges[a] |= jump
        edges[b] |= jump
    edges &= ~np.isnan(depth)
    if noise.edge_width_px > 1:
        edges = cv2.dilate(edges.astype(np.uint8), np.ones((3, 3), np.uint8),
                           iterations=noise.edge_width_px - 1).astype(bool) & ~np.isnan(depth)
    elif noise.edge_width_px == 0:
        edges[:] = False
    return edges


def apply_depth_noise(truth: FrameTruth, noise: DepthNoise | None, rng: np.random.Generator
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(depth_mm, depth_raw, valid, edge_mask, grazing_mask)`` of the true depth under ``noise``.

    With ``noise=None`` the depth is exact (only quantised to float64 and invalid where nothing is hit);
    ``depth_raw`` then uses 1 mm units.
    """
    z = np.asarray(truth.depth_mm, dtype=np.float64)
    h, w = z.shape
    if noise is None:
        valid = np.isfinite(z)
        raw = np.where(valid, np.clip(np.rint(np.nan_to_num(z)), 0, 65535), 0).astype(np.uint16)
        none = np.zeros((h, w), dtype=bool)
        return z.copy(), raw, valid, none, none
    camera = truth.camera
    # line of sight of each pixel centre (world), against the surface normal
    origin = camera.center_world_mm
    sight = np.asarray(truth.points_world_mm) - origin
    with np.errstate(invalid="ignore"):
        cos = np.abs(np.einsum("ijk,ijk->ij", sight, np.asarray(truth.normals_world))) / np.linalg.norm(sight, axis=2)
    grazing = np.isfinite(z) & ~(cos >= math.cos(math.radians(noise.grazing_deg)))
    edges = _depth_edges(z, noise)
    gaussian = rng.standard_normal((h, w))
    drop = rng.random((h, w)) < noise.dropout if noise.dropout > 0 else np.zeros((h, w), dtype=bool)
    measured = z + noise.sigma_mm(z) * gaussian
    if noise.disparity_step_px is not None:
        fb = camera.intrinsics.K[0, 0] * noise.baseline_mm
        with np.errstate(divide="ignore", invalid="ignore"):
            disparity = np.rint(fb / measured / noise.disparity_step_px) * noise.disparity_step_px
            measured = fb / disparity
    with np.errstate(invalid="ignore"):
        units = np.rint(measured / noise.depth_scale_mm)
        in_range = (measured >= noise.range_mm[0]) & (measured <= noise.range_mm[1]) & (units >= 1) & (units <= 65535)
    valid = np.isfinite(z) & in_range & ~edges & ~grazing & ~drop
    raw = np.where(valid, np.nan_to_num(units), 0).astype(np.uint16)
    depth = np.where(valid, raw * noise.depth_scale_mm, np.nan)
    return depth, raw, valid, edges, grazing


def render_depth(
    scene: Scene,
    camera: PinholeCamera,
    *,
    noise: DepthNoise | None = None,
    color: bool = True,
    photo_options: Mapping[str, Any] | None = None,
    chunk_pixels: int = 1 << 18,
    rng: np.random.Generator | int | None = None,
) -> DepthRender:
    """Render an RGB-D frame: the depth an RGB-D camera at ``camera`` records, and optionally its colour image.

    Parameters
    ----------
    scene : Scene
    camera : PinholeCamera
        The depth camera (the colour image is rendered with the same camera).
    noise : DepthNoise, optional
        The sensor model; None gives the exact depth.
    color : bool
        Also render the colour image with :func:`render_photo` (``photo_options`` are passed to it).
    rng : numpy Generator, int or None
        Randomness of the depth noise and of the photo's sensor noise.
    """
    gen = np.random.default_rng(rng)
    photo: PhotoRender | None = None
    if color:
        options = dict(photo_options or {})
        options.setdefault("chunk_pixels", chunk_pixels)
        photo = render_photo(scene, camera, rng=gen, **options)
        truth = photo.truth
    else:
        maps = render_truth_maps(Tracer(scene), camera, chunk_pixels=chunk_pixels)
        truth = frame_truth(scene, camera, maps)
    depth, raw, valid, edges, grazing = apply_depth_noise(truth, noise, gen)
    scale = noise.depth_scale_mm if noise is not None else 1.0
    return DepthRender(depth, raw, scale, valid, edges, grazing, photo, truth, noise)
