"""Small private SO(3) helpers for the spatial workspace (kept here so section 3 is standalone)."""

import jax.numpy as jnp
import numpy as np


def hat(w):
    z = jnp.zeros_like(w[..., 0])
    return jnp.stack(
        [
            jnp.stack([z, -w[..., 2], w[..., 1]], -1),
            jnp.stack([w[..., 2], z, -w[..., 0]], -1),
            jnp.stack([-w[..., 1], w[..., 0], z], -1),
        ],
        -2,
    )


def exp(w):
    """Rodrigues' formula, NaN-free (and with exact derivatives) at w = 0."""
    t2 = jnp.sum(w * w, -1)[..., None, None]
    small = t2 < 1e-8
    t2s = jnp.where(small, 1.0, t2)
    t = jnp.sqrt(t2s)
    a = jnp.where(small, 1 - t2 / 6 + t2 * t2 / 120, jnp.sin(t) / t)
    b = jnp.where(small, 0.5 - t2 / 24 + t2 * t2 / 720, (1 - jnp.cos(t)) / t2s)
    K = hat(w)
    eye = jnp.eye(3, dtype=w.dtype)
    return eye + a * K + b * (K @ K)


def quat_to_matrix(qt):
    """Unit quaternions (..., 4) as (x, y, z, w) to rotation matrices (..., 3, 3)."""
    x, y, z, w = qt[..., 0], qt[..., 1], qt[..., 2], qt[..., 3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            jnp.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            jnp.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def super_fibonacci(n: int) -> np.ndarray:
    """n nearly uniform unit quaternions (Alexa, "Super-Fibonacci spirals", CVPR 2022), (n, 4)."""
    phi = np.sqrt(2.0)
    psi = 1.533751168755204288118041
    s = np.arange(n) + 0.5
    r = np.sqrt(s / n)
    R = np.sqrt(1.0 - s / n)
    alpha = 2 * np.pi * s / phi
    beta = 2 * np.pi * s / psi
    return np.stack([r * np.sin(alpha), r * np.cos(alpha), R * np.sin(beta), R * np.cos(beta)], 1)


def rotation_grid(n: int) -> np.ndarray:
    """n nearly uniform rotation matrices (n, 3, 3) as float64 numpy."""
    q = super_fibonacci(n)
    x, y, z, w = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )
