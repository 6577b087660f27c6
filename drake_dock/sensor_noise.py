"""RGB-D sensor noise model: range-dependent depth noise, pixel noise and dropouts (seeded).

Gaussian and uniform fields come from OpenCV's ``randn`` / ``randu`` (about 3x faster than
numpy's generator on a 640x480 frame), seeded from the caller's numpy Generator, so a seed still
fixes every frame. The depth noise is applied in one numba pass (1.8 ms instead of 3.5 ms).
"""

import cv2
import numba
import numpy as np

from drake_dock.scenario import NoiseConfig


def _gaussian_field(shape, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """float32 N(0, sigma^2) samples of ``shape``, seeded from ``rng``."""
    cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
    # One channel of shape (rows, everything else): randn's scalar sigma applies to channel 0 only.
    field = np.empty((shape[0], int(np.prod(shape[1:]))), np.float32)
    cv2.randn(field, 0.0, float(sigma))
    return field.reshape(shape)


@numba.njit(cache=True)
def _noisy_depth(depth, unit, uniform, sigma_at_1m, dropout):
    """depth + unit * sigma_at_1m * depth^2 where the depth is a return (finite, > 0), +inf where
    uniform < dropout; one pass over the (flattened) images."""
    out = np.empty_like(depth)
    for i in range(depth.size):
        z = depth[i]
        if uniform[i] < dropout:
            out[i] = np.inf
        elif np.isfinite(z) and z > 0:
            out[i] = z + unit[i] * (sigma_at_1m * z * z)
        else:
            out[i] = z
    return out


def add_depth_noise(
    depth_m: np.ndarray, config: NoiseConfig, rng: np.random.Generator
) -> np.ndarray:
    """Noisy copy of a depth image [m]: sigma_z = depth_sigma_at_1m * z^2, plus dropouts.

    Pixels with no return (inf, 0 or NaN) stay as they are; dropped pixels become +inf (no return),
    the convention of Drake's depth images beyond the far plane.
    """
    depth = np.ascontiguousarray(depth_m, dtype=np.float32)
    flat = depth.reshape(-1)
    if config.depth_sigma_at_1m > 0:
        unit = _gaussian_field(flat.shape, 1.0, rng).reshape(-1)
    else:
        unit = np.zeros(flat.size, np.float32)
    if config.dropout > 0:
        cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
        uniform = np.empty((1, flat.size), np.float32)
        cv2.randu(uniform, 0.0, 1.0)
        uniform = uniform.reshape(-1)
    else:
        uniform = np.ones(flat.size, np.float32)
    noisy = _noisy_depth(
        flat, unit, uniform, np.float32(config.depth_sigma_at_1m), np.float32(config.dropout)
    )
    return noisy.reshape(depth.shape)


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
