"""RGB-D sensor noise model: range-dependent depth noise, pixel noise and dropouts (seeded)."""

import numpy as np

from drake_dock.scenario import NoiseConfig


def add_depth_noise(
    depth_m: np.ndarray, config: NoiseConfig, rng: np.random.Generator
) -> np.ndarray:
    """Noisy copy of a depth image [m]: sigma_z = depth_sigma_at_1m * z^2, plus dropouts.

    Pixels with no return (inf, 0 or NaN) stay as they are; dropped pixels become +inf (no return),
    the convention of Drake's depth images beyond the far plane.
    """
    depth = np.array(depth_m, dtype=np.float32, copy=True)
    finite = np.isfinite(depth) & (depth > 0)
    if config.depth_sigma_at_1m > 0:
        z = depth[finite]
        depth[finite] = z + rng.standard_normal(z.shape).astype(np.float32) * (
            config.depth_sigma_at_1m * z * z
        )
    if config.dropout > 0:
        drop = rng.random(depth.shape) < config.dropout
        depth[drop] = np.inf
    return depth


def add_color_noise(rgba: np.ndarray, config: NoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """Noisy copy of an RGB(A) uint8 image: additive Gaussian noise of pixel_sigma levels on RGB."""
    out = np.array(rgba, copy=True)
    if config.pixel_sigma > 0:
        rgb = out[..., :3].astype(np.float32)
        rgb += rng.standard_normal(rgb.shape).astype(np.float32) * config.pixel_sigma
        out[..., :3] = np.clip(rgb, 0, 255).astype(np.uint8)
    return out
