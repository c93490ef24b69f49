"""Rotations (one SO(3) for the whole package): the paper's `⊗`, exp, log, angle, grids.

The paper's `⊗` operator (footnote 3) turns a 3-vector `n` into the antisymmetric matrix
`n⊗` with `n⊗ v = n × v`; `skew` implements it and `vee` inverts it. The SO(3)
exponential and logarithm are written so that values *and gradients* are finite everywhere,
including the two singular points of the usual formulas: the identity (angle 0, where
`sin θ / θ` is 0/0) and the half turn (angle π, where the axis cannot be read from the
antisymmetric part). The "double where" pattern keeps the unused branch of every `jnp.where` on a
safe input, so no NaN leaks into reverse-mode gradients.
"""

import jax
import jax.numpy as jnp
import numpy as np

from .safe_math import safe_norm
from .types import Array, ArrayLike, Float
from .validation import check_points, check_shape

__all__ = [
    "cos_sin",
    "materialize",
    "quat_to_matrix",
    "rotation_angle",
    "rotation_grid",
    "skew",
    "so3_exp",
    "so3_log",
    "super_fibonacci",
    "vee",
    "vee_rate",
]


def _tiny(dtype) -> float:
    # Threshold below which Taylor expansions take over; depends on the dtype (jaxlie style).
    return 1e-4 if jnp.finfo(dtype).bits <= 32 else 1e-7


def materialize(x):
    """`x` itself, but evaluated once per element and stored (a reduction over a zero slice).

    XLA:CPU fuses cheap elementwise producers such as `sin`/`cos` into every consumer, and a
    fused consumer with many outputs per state (a 3 × 3 rotation, a stacked Jacobian) then
    re-evaluates them for each output entry: under `vmap` the 3R finger's six sines and cosines
    were evaluated ten times per state. A reduction is never fused into its consumers, so the
    values it returns are computed once. (`lax.optimization_barrier` does not do this on the
    CPU.) Exact (`x + 0`; only `-0.0` becomes `+0.0`) and differentiable like `x`.
    """
    return jnp.sum(jnp.stack([x, jnp.zeros_like(x)]), axis=0)


@jax.custom_jvp
def cos_sin(x):
    """`(cos x, sin x)`, evaluated once per element (`materialize`), derivatives included.

    JAX's derivative of `cos` evaluates a new `sin` (and of `sin` a new `cos`); this rule
    reuses the stored values instead, so a chart differentiated twice (surface frames) evaluates
    each sine and cosine once, not once per derivative and output entry."""
    return tuple(materialize(jnp.stack([jnp.cos(x), jnp.sin(x)])))


@cos_sin.defjvp
def _cos_sin_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    c, s = cos_sin(x)
    return (c, s), (-s * dx, c * dx)


def skew(n: Float[ArrayLike, "*batch 3"]) -> Float[Array, "*batch 3 3"]:
    """The paper's `⊗` operator (footnote 3): the antisymmetric matrix of a 3-vector.

    **Arguments:**

    - `n`: vectors, shape `(..., 3)`, any units.

    **Returns:**

    `[[0, -n3, n2], [n3, 0, -n1], [-n2, n1, 0]]`, shape `(..., 3, 3)`, so that
    `skew(n) @ v == n × v`.

    **Raises:**

    `ValueError` if the last axis of `n` is not of length 3.
    """
    n = check_points("n", n, 3)
    z = jnp.zeros_like(n[..., 0])
    return jnp.stack(
        [
            jnp.stack([z, -n[..., 2], n[..., 1]], -1),
            jnp.stack([n[..., 2], z, -n[..., 0]], -1),
            jnp.stack([-n[..., 1], n[..., 0], z], -1),
        ],
        -2,
    )


def vee(m: Float[ArrayLike, "*batch 3 3"]) -> Float[Array, "*batch 3"]:
    """Inverse of `skew`: the vector of the antisymmetric part of `m`.

    **Arguments:**

    - `m`: matrices, shape `(..., 3, 3)`.

    **Returns:**

    Vectors, shape `(..., 3)`: `vee(skew(n)) == n`; for a matrix that is not antisymmetric, the
    vector of `(m - mᵀ)/2`.

    **Raises:**

    `ValueError` unless `m` has shape `(..., 3, 3)`.
    """
    m = jnp.asarray(m)
    if m.ndim < 2 or m.shape[-2:] != (3, 3):
        raise ValueError(f"`m` must have shape (..., 3, 3), got {m.shape}")
    return 0.5 * jnp.stack(
        [
            m[..., 2, 1] - m[..., 1, 2],
            m[..., 0, 2] - m[..., 2, 0],
            m[..., 1, 0] - m[..., 0, 1],
        ],
        -1,
    )


def vee_rate(dr, r):
    """`vee(Ṙ Rᵀ)`, the angular velocity of a rotation `r` (3, 3) moving at `dr` (3, 3, *k),
    written out entry by entry (a 3 × 3 matmul under `vmap` is a batched dot, dearer than these
    multiply-adds). Trailing axes of `dr` (several rates, e.g. one per joint) carry through."""

    def m(i, j):  # (Ṙ Rᵀ)[i, j]
        return dr[i, 0] * r[j, 0] + dr[i, 1] * r[j, 1] + dr[i, 2] * r[j, 2]

    return 0.5 * jnp.stack([m(2, 1) - m(1, 2), m(0, 2) - m(2, 0), m(1, 0) - m(0, 1)])


def so3_exp(w: Float[ArrayLike, "*batch 3"]) -> Float[Array, "*batch 3 3"]:
    """Rotation matrix `exp(w⊗)` of a rotation vector (Rodrigues' formula).

    **Arguments:**

    - `w`: rotation vectors, shape `(..., 3)`, radians (axis times angle).

    **Returns:**

    Rotation matrices, shape `(..., 3, 3)`. Finite in value and gradient for every `w`,
    `w = 0` included (a Taylor branch).
    """
    w = check_points("w", w, 3)
    t2 = jnp.sum(w * w, -1)[..., None, None]
    small = t2 < _tiny(w.dtype) ** 2 * 1e6
    t2s = jnp.where(small, 1.0, t2)
    t = jnp.sqrt(t2s)
    # one vector (the vmapped single-sample path of section 2): each sine and cosine once
    cos_t, sin_t = cos_sin(t) if w.ndim == 1 else (jnp.cos(t), jnp.sin(t))
    a = jnp.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, sin_t / t)
    b = jnp.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - cos_t) / t2s)
    k = skew(w)
    eye = jnp.eye(3, dtype=k.dtype)
    # (w⊗)² = w wᵀ - |w|² I, elementwise (a 3 x 3 matmul under vmap is a batched dot)
    kk = w[..., :, None] * w[..., None, :] - t2 * eye
    return eye + a * k + b * kk


def rotation_angle(r: Float[ArrayLike, "3 3"]) -> Float[Array, ""]:
    """Rotation angle in `[0, π]` of a rotation matrix, via `atan2` (accurate near 0 and π).

    Its gradient is finite everywhere; at angle 0 and π (kinks of the angle as a function of the
    matrix) it is a valid one-sided value (0 along the non-differentiable direction).
    """
    r = jnp.asarray(r)
    c = 0.5 * (jnp.trace(r) - 1.0)
    s = safe_norm(vee(r))
    return jnp.arctan2(s, c)


def so3_log(r: Float[ArrayLike, "3 3"]) -> Float[Array, "3"]:
    """Rotation vector `w` with `so3_exp(w) == r` and `|w| <= π`.

    Value and gradient are finite everywhere. Near the identity a Taylor branch of `θ / sin θ` is
    used; near π the axis comes from the symmetric part `(R + Rᵀ)/2 = cos θ I + (1 - cos θ) a aᵀ`
    (column of largest diagonal), with its sign from the antisymmetric part.

    **Arguments:**

    - `r`: a rotation matrix, shape `(3, 3)`.

    **Returns:**

    The rotation vector, shape `(3,)`, radians. At exactly π the axis sign is chosen so that its
    largest component is positive (the two choices are the same rotation).

    **Raises:**

    `ValueError` if `r` is not of shape `(3, 3)`.
    """
    r = check_shape("r", r, (3, 3))
    s = vee(r)  # sin(θ) a
    c = 0.5 * (jnp.trace(r) - 1.0)  # cos θ
    sn = safe_norm(s)
    theta = jnp.arctan2(sn, c)
    # Branch 1 (θ not near π): w = θ / sin θ · s.
    near_pi = c < -0.5
    small = theta < 1e-4
    sn_safe = jnp.where(small | near_pi, 1.0, sn)
    th_safe = jnp.where(small | near_pi, 1.0, theta)
    fac = jnp.where(small, 1.0 + theta * theta / 6.0, th_safe / sn_safe)
    w1 = fac * s
    # Branch 2 (θ near π): a aᵀ = (sym(R) - c I) / (1 - c).
    c2 = jnp.where(near_pi, c, -1.0)
    b = (0.5 * (r + r.T) - c2 * jnp.eye(3, dtype=r.dtype)) / (1.0 - c2)
    d = jnp.diagonal(b)
    k = jnp.argmax(d)
    col = b[:, k]
    dk = jnp.where(near_pi, jnp.maximum(d[k], 1e-30), 1.0)
    a = col / jnp.sqrt(dk)
    sgn = jnp.where(jnp.dot(a, s) < 0, -1.0, 1.0)
    w2 = sgn * theta * a
    return jnp.where(near_pi, w2, w1)


def quat_to_matrix(q):
    """Unit quaternions `(..., 4)`, ordered `(x, y, z, w)`, as rotation matrices `(..., 3, 3)`.

    NumPy in, NumPy out (float64); JAX in, JAX out."""
    xp = np if isinstance(q, np.ndarray) else jnp
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return xp.stack(
        [
            xp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            xp.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            xp.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def super_fibonacci(n: int) -> np.ndarray:
    """`n` nearly uniform unit quaternions `(n, 4)` (Alexa, "Super-Fibonacci spirals", CVPR
    2022), float64 NumPy."""
    phi = np.sqrt(2.0)
    psi = 1.533751168755204288118041
    s = np.arange(n) + 0.5
    r = np.sqrt(s / n)
    R = np.sqrt(1.0 - s / n)
    alpha = 2 * np.pi * s / phi
    beta = 2 * np.pi * s / psi
    return np.stack([r * np.sin(alpha), r * np.cos(alpha), R * np.sin(beta), R * np.cos(beta)], 1)


def rotation_grid(n: int) -> np.ndarray:
    """`n` nearly uniform rotation matrices `(n, 3, 3)`, float64 NumPy."""
    return np.asarray(quat_to_matrix(super_fibonacci(n)))
