"""From linear radiance to an 8-bit image: vignetting, optical blur, exposure, sensor noise, gamma, JPEG.

The order is the physical one: vignetting and blur act on the light (optics), then the sensor
collects it (Poisson shot noise + Gaussian read noise), then the camera encodes it (gamma,
quantisation to 8 bits, JPEG).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from asbuilt.errors import InvalidValueError
from asbuilt.synth.camera import PinholeCamera

__all__ = ["SensorNoise", "develop", "vignetting_factor"]


@dataclass(frozen=True, slots=True)
class SensorNoise:
    """Poisson–Gaussian sensor noise.

    A linear value ``v`` (1.0 = white) collects ``v * full_well_e`` photo-electrons on average; the
    recorded value is ``(Poisson(v * full_well_e) + Normal(0, read_noise_e)) / full_well_e``, so the
    noise standard deviation is ``sqrt(v / full_well_e + (read_noise_e / full_well_e)**2)``. Counts
    above 100 electrons draw shot and read noise together from their Gaussian approximation (same
    mean and variance).
    """

    full_well_e: float = 3000.0
    read_noise_e: float = 4.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.full_well_e) and self.full_well_e > 0 and self.read_noise_e >= 0):
            raise InvalidValueError(f"SensorNoise: need full_well_e > 0 and read_noise_e >= 0, got "
                                    f"{self.full_well_e}, {self.read_noise_e}")

    def sigma(self, value: np.ndarray) -> np.ndarray:
        """Standard deviation of the recorded value at linear value ``value``."""
        return np.sqrt(np.clip(value, 0.0, None) / self.full_well_e + (self.read_noise_e / self.full_well_e) ** 2)

    def apply(self, linear: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy copy (float64) of a linear image (any shape)."""
        electrons = np.clip(linear, 0.0, None) * self.full_well_e
        read_var = self.read_noise_e**2
        noisy = electrons + np.sqrt(electrons + read_var) * rng.standard_normal(electrons.shape)
        low = electrons < 100.0
        if low.any():
            count = int(low.sum())
            noisy[low] = rng.poisson(electrons[low]) + self.read_noise_e * rng.standard_normal(count)
        return noisy / self.full_well_e


def vignetting_factor(camera: PinholeCamera, strength: float) -> np.ndarray:
    """(H, W) float64 relative illumination ``1 - strength * (1 - cos^4 theta)``.

    ``theta`` is the angle between the optical axis and the line of sight of the pixel centre through
    ``K^-1`` (the lens distortion is ignored for this smooth effect); ``strength`` 1 is the natural
    cos^4 fall-off of a thin lens, 0 none.
    """
    if not 0.0 <= strength <= 1.0:
        raise InvalidValueError(f"vignetting: strength must lie in [0, 1], got {strength}")
    K = camera.intrinsics.K
    ys = (np.arange(camera.height) - K[1, 2]) / K[1, 1]
    xs_pix = np.arange(camera.width, dtype=np.float64)
    x = (xs_pix[None, :] - K[0, 2] - K[0, 1] * ys[:, None]) / K[0, 0]
    cos2 = 1.0 / (1.0 + x * x + (ys * ys)[:, None])
    return 1.0 - strength * (1.0 - cos2 * cos2)


def develop(
    linear: np.ndarray,
    camera: PinholeCamera,
    *,
    vignetting: float = 0.0,
    blur_sigma_px: float = 0.0,
    exposure: float = 1.0,
    noise: SensorNoise | None = None,
    gamma: float | None = None,
    jpeg_quality: int | None = None,
    reverse_channels: bool = True,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Turn a linear image into the recorded 8-bit image.

    Parameters
    ----------
    linear : (H, W, C) or (H, W) float
        Linear radiance (1.0 = white at exposure 1).
    camera : PinholeCamera
        For the vignetting's geometry.
    vignetting : float
        Strength in [0, 1] (see :func:`vignetting_factor`).
    blur_sigma_px : float
        Standard deviation of a Gaussian optical blur in pixels (0 = none).
    exposure : float
        Gain applied before the sensor.
    noise : SensorNoise, optional
    gamma : float, optional
        Encode ``v ** (1 / gamma)`` (None = linear response).
    jpeg_quality : int, optional
        Encode and decode as JPEG at this quality (1–100).
    reverse_channels : bool
        Return channels reversed (RGB in -> BGR out, OpenCV's order).

    Returns
    -------
    image : (H, W, C) or (H, W) uint8
    optics : same shape, float32
        The linear signal after vignetting, blur and exposure (before noise and encoding).
    """
    import cv2

    img: np.ndarray = np.asarray(linear, dtype=np.float32)
    if reverse_channels and img.ndim == 3:
        img = np.ascontiguousarray(img[..., ::-1])
    if vignetting > 0.0:
        factor = vignetting_factor(camera, vignetting).astype(np.float32)
        img = img * (factor[..., None] if img.ndim == 3 else factor)
    if blur_sigma_px < 0.0:
        raise InvalidValueError(f"blur_sigma_px: must be >= 0, got {blur_sigma_px}")
    if blur_sigma_px > 0.0:
        img = cv2.GaussianBlur(img, (0, 0), sigmaX=float(blur_sigma_px), sigmaY=float(blur_sigma_px),
                               borderType=cv2.BORDER_REFLECT)
    if exposure != 1.0:
        img = img * np.float32(exposure)
    optics = np.ascontiguousarray(img, dtype=np.float32)
    del img
    if gamma is not None and not gamma > 0:
        raise InvalidValueError(f"gamma: must be > 0, got {gamma}")
    image = np.empty(optics.shape, dtype=np.uint8)
    band = max(1, (1 << 20) // max(1, optics[0].size))  # rows per band: bounds the float64 temporaries
    for r0 in range(0, optics.shape[0], band):
        signal: np.ndarray = optics[r0:r0 + band].astype(np.float64)
        if noise is not None:
            signal = noise.apply(signal, rng)
        np.clip(signal, 0.0, 1.0, out=signal)
        if gamma is not None:
            signal **= 1.0 / gamma
        image[r0:r0 + band] = np.rint(signal * 255.0)
    if jpeg_quality is not None:
        if not 1 <= int(jpeg_quality) <= 100:
            raise InvalidValueError(f"jpeg_quality: must lie in 1..100, got {jpeg_quality}")
        ok, buffer = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:  # pragma: no cover - OpenCV always encodes a valid uint8 image
            raise InvalidValueError("JPEG encoding failed")
        flag = cv2.IMREAD_COLOR if image.ndim == 3 else cv2.IMREAD_GRAYSCALE
        decoded = cv2.imdecode(buffer, flag)
        if decoded is None:  # pragma: no cover - OpenCV decodes what it encoded
            raise InvalidValueError("JPEG decoding failed")
        image = np.asarray(decoded, dtype=np.uint8)
    return image, optics
