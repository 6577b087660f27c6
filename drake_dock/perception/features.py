"""Image-point features: the interaction matrix (2.9)-(2.10) in normalised and pixel units."""

from __future__ import annotations

import numpy as np


def interaction_matrix_normalized(xy: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """Stacked interaction matrix (2.9)-(2.10) of N normalised points.

    ``xy`` (N, 2) normalised image coordinates x = X/Z, y = Y/Z; ``Z`` (N,) depths [m]. Returns
    (2N, 6) mapping the optical-frame camera twist [v; w] to [x1', y1', x2', ...].
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    Z = np.asarray(Z, dtype=float).reshape(-1)
    x, y = xy[:, 0], xy[:, 1]
    inv_z = 1.0 / Z
    zero = np.zeros_like(x)
    L = np.empty((xy.shape[0], 2, 6))
    L[:, 0, :] = np.stack([-inv_z, zero, x * inv_z, x * y, -(1 + x * x), y], axis=1)
    L[:, 1, :] = np.stack([zero, -inv_z, y * inv_z, 1 + y * y, -x * y, -x], axis=1)
    return L.reshape(-1, 6)


def interaction_matrix(s: np.ndarray, Z: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Stacked point-feature interaction matrix (2.9)-(2.10) in pixel units.

    ``s`` (N, 2) pixel coordinates (u, v); ``Z`` (N,) depths [m]; ``K`` the 3x3 intrinsics (2.4).
    Returns (2N, 6), rows u1, v1, u2, v2, ..., mapping the optical-frame camera twist [v; w] to
    the pixel velocities: u' = fx x', v' = fy y' with x = (u - cx)/fx, y = (v - cy)/fy.
    """
    s = np.asarray(s, dtype=float).reshape(-1, 2)
    K = np.asarray(K, dtype=float)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    xy = np.column_stack([(s[:, 0] - cx) / fx, (s[:, 1] - cy) / fy])
    L = interaction_matrix_normalized(xy, Z)
    L[0::2] *= fx
    L[1::2] *= fy
    return L
