"""RGB-D sensor noise model: range-dependent depth noise, pixel noise and dropouts (seeded).

Every draw is seeded from the caller's numpy Generator, so a seed still fixes every frame. Depth
noise: Gaussian and uniform fields from OpenCV's ``randn`` / ``randu`` (faster than numpy's
generator on a whole frame), applied in one numba pass. Colour noise: SplitMix64 uniforms through
a table of the rounded Gaussian, in one numba pass.
"""

import functools
import math

import cv2
import numba
import numpy as np

from drake_dock.config.scenario import NoiseConfig


def gaussian_field(shape, sigma: float, rng: np.random.Generator) -> np.ndarray:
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
        unit = gaussian_field(flat.shape, 1.0, rng).reshape(-1)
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


# Resolution of the colour noise's inverse-CDF table: 16-bit uniforms.
_LEVELS = 1 << 16


@functools.lru_cache(maxsize=8)
def rounded_gaussian_table(sigma: float) -> np.ndarray:
    """int16 table T of 2^16 entries with T[u] distributed as round(N(0, sigma^2)) for uniform u:
    the inverse CDF of the rounded Gaussian at (u + 0.5) / 2^16.

    Adding round(n) to an integer level is what rounding (level + n) gives, so an 8-bit image
    gets the same noise as from a float field, up to probabilities below 2^-16 (|n| > ~4.3 sigma
    is cut there)."""
    reach = int(math.ceil(8.0 * sigma)) + 1
    levels = np.arange(-reach, reach + 1)
    cdf = np.array([0.5 * (1.0 + math.erf((j + 0.5) / (sigma * math.sqrt(2.0)))) for j in levels])
    quantiles = (np.arange(_LEVELS) + 0.5) / _LEVELS
    return levels[np.searchsorted(cdf, quantiles)].astype(np.int16)


@numba.njit(cache=True)
def _add_table_noise(image, x0, y0, x1, y1, table, seed, channels):
    """Copy of the (H, W, C) uint8 ``image`` with table[u] added to channels < ``channels`` of
    the pixels in columns x0..x1-1 and rows y0..y1-1, saturated to 0..255 (the other pixels and
    channels copied). The uniforms u of pixel i = row * W + column are SplitMix64's (i + 1)-th
    draw from ``seed`` (16 bits per channel): counter-based, so a pixel's noise is the same
    whatever window it is drawn in."""
    out = image.copy()
    width = image.shape[1]
    golden = np.uint64(0x9E3779B97F4A7C15)
    mix1, mix2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
    mask = np.uint64(0xFFFF)
    for row in range(y0, y1):
        for col in range(x0, x1):
            z = np.uint64(seed) + np.uint64(row * width + col + 1) * golden
            z = (z ^ (z >> np.uint64(30))) * mix1
            z = (z ^ (z >> np.uint64(27))) * mix2
            z = z ^ (z >> np.uint64(31))
            for ch in range(channels):
                v = np.int32(image[row, col, ch]) + table[(z >> np.uint64(16 * ch)) & mask]
                out[row, col, ch] = 0 if v < 0 else (255 if v > 255 else v)
    return out


def add_color_noise(
    rgba: np.ndarray, config: NoiseConfig, rng: np.random.Generator, window=None
) -> np.ndarray:
    """Noisy copy of an RGB(A) uint8 image: additive Gaussian noise of pixel_sigma levels on RGB,
    rounded and saturated (:func:`rounded_gaussian_table`: cheaper than a float Gaussian field).

    ``window`` (x0, y0, x1, y1) [px]: only the pixels in it get noise, the same noise they get
    in the whole image from the same ``rng`` (the rest is copied as it is)."""
    if config.pixel_sigma <= 0:
        return np.array(rgba, copy=True)
    image = np.ascontiguousarray(rgba)
    table = rounded_gaussian_table(float(config.pixel_sigma))
    seed = int(rng.integers(0, 2**63 - 1))
    height, width = image.shape[:2]
    x0, y0, x1, y1 = (0, 0, width, height) if window is None else (int(v) for v in window)
    return _add_table_noise(image, x0, y0, x1, y1, table, seed, 3)
