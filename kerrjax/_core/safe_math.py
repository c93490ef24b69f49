"""Elementwise maths made safe at its singular points ("double where": the unused branch of every
`jnp.where` sees a harmless input, so no NaN reaches values or reverse-mode gradients)."""

import jax.numpy as jnp

from .types import Array, ArrayLike, Float

__all__ = ["normalize", "safe_div", "safe_norm", "safe_sqrt"]


def safe_norm(v: Float[ArrayLike, "..."], axis: int = -1, keepdims: bool = False) -> Array:
    """Euclidean norm along `axis` whose gradient at `v = 0` is 0 rather than NaN."""
    v = jnp.asarray(v)
    sq = jnp.sum(v * v, axis=axis, keepdims=keepdims)
    zero = sq == 0  # (not `sq > 0`: a NaN input stays NaN)
    return jnp.where(zero, 0.0, jnp.sqrt(jnp.where(zero, 1.0, sq)))


def safe_sqrt(x: Float[ArrayLike, "..."]) -> Array:
    """`sqrt(max(x, 0))` with a finite gradient (0) at and below 0."""
    x = jnp.asarray(x)
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def safe_div(a: Float[ArrayLike, "..."], b: Float[ArrayLike, "..."]) -> Array:
    """`a / b`, and 0 where `b == 0`, with finite gradients."""
    a, b = jnp.asarray(a), jnp.asarray(b)
    ok = b != 0
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0)


def normalize(v: Float[ArrayLike, "*n"], axis: int = -1) -> Float[Array, "*n"]:
    """`v / |v|` along `axis`; 0 (with a finite gradient) for `v = 0`.

    **Arguments:**

    - `v`: vectors, any shape; `axis` is the vector axis.

    **Returns:**

    An array of the shape of `v`: unit vectors, or 0 where `v` is 0.
    """
    v = jnp.asarray(v)
    return safe_div(v, safe_norm(v, axis=axis, keepdims=True))
