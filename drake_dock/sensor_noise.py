"""RGB-D sensor noise model: range-dependent depth noise, pixel noise and dropouts (seeded).

Gaussian fields come from OpenCV's ``randn`` (about 3x faster than numpy's generator on a
640x480 frame), seeded from the caller's numpy Generator, so a seed still fixes every frame.
"""

import cv2
import numpy as np

from drake_dock.scenario import NoiseConfig


def _gaussian_field(shape, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """float32 N(0, sigma^2) samples of ``shape``, seeded from ``rng``."""
    cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
    # One channel of shape (rows, everything else): randn's scalar sigma applies to channel 0 only.
    field = np.empty((shape[0], int(np.prod(shape[1:]))), np.float32)
    cv2.randn(field, 0.0, float(sigma))
    return field.reshape(shape)


def add_depth_noise(
    depth_m: np.ndarray, config: NoiseConfig, rng: np.random.Generator
) -> np.ndarray:
    """Noisy copy of a depth image [m]: sigma_z = depth_sigma_at_1m * z^2, plus dropouts.

    Pixels with no return (inf, 0 or NaN) stay as they are; dropped pixels become +inf (no return),
    the convention of Drake's depth images beyond the far plane.
    """
    depth = np.array(depth_m, dtype=np.float32, copy=True)
    if config.depth_sigma_at_1m > 0:
        finite = np.isfinite(depth) & (depth > 0)
        unit = _gaussian_field(depth.shape, 1.0, rng)
        z = depth[finite]
        depth[finite] = z + unit[finite] * (config.depth_sigma_at_1m * z * z)
    if config.dropout > 0:
        drop = rng.random(depth.shape, dtype=np.float32) < config.dropout
        depth[drop] = np.inf
    return depth


def add_color_noise(rgba: np.ndarray, config: NoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """Noisy copy of an RGB(A) uint8 image: additive Gaussian noise of pixel_sigma levels on RGB."""
    if config.pixel_sigma <= 0:
        return np.array(rgba, copy=True)
    if rgba.shape[-1] == 3:
        noise = _gaussian_field(rgba.shape, config.pixel_sigma, rng)
        return cv2.add(np.ascontiguousarray(rgba), noise, dtype=cv2.CV_8U)
    # On a contiguous RGB copy: cv2.add on the strided RGB view of RGBA is 3x slower.
    rgb = cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB)
    noise = _gaussian_field(rgb.shape, config.pixel_sigma, rng)
    out = cv2.cvtColor(cv2.add(rgb, noise, dtype=cv2.CV_8U), cv2.COLOR_RGB2RGBA)
    out[..., 3] = rgba[..., 3]
    return out
