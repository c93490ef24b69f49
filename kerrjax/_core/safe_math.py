"""Elementwise maths made safe at its singular points ("double where": the unused branch of every
`jnp.where` sees a harmless input, so no NaN reaches values or reverse-mode gradients), and at
extreme scales (`pow2_scale`, `scaled_norm`: divide by a power of two near the largest magnitude
before squaring, so that nothing overflows or underflows; see docs/design/working-range.md)."""

import jax
import jax.numpy as jnp

from .types import Array, ArrayLike, Float

__all__ = ["normalize", "pow2_scale", "safe_div", "safe_norm", "safe_sqrt", "scaled_norm"]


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


def pow2_scale(
    x: Float[ArrayLike, "..."], axis: int | tuple[int, ...] | None = None, keepdims: bool = False
) -> Array:
    """A power of two `s` with `max|x| / s` in `[1, 2)`, the scale by which to divide `x` before
    squaring it (`x / s` and `s · y` are exact in binary floating point, so a computation done in
    units of `s` and scaled back gives the same bits as the unscaled one wherever the latter
    neither overflows nor underflows).

    **Arguments:**

    - `x`: any floating array; `axis`, `keepdims` as in `jnp.max` (default: over all of `x`).

    **Returns:**

    `s`, of the shape of `jnp.max(x, axis, keepdims=keepdims)`, with no gradient (it is
    piecewise constant). `s` is clamped to `[2^-1021, 2^1021]` in float64 (`[2^-125, 2^125]` in
    float32) so that `s` and `1 / s` are normal numbers (then `max|x| / s` is up to 8 at the top
    of the range, and below 1 at the bottom); it is 1 where `x` is all zero, and `2^1021` where
    `x` holds NaN or inf (which pass through a scaled computation as through the unscaled one).
    A few integer operations on the exponent bits (no `frexp`/`ldexp`), cheap enough to sit in
    an elementwise loop.
    """
    m = jax.lax.stop_gradient(jnp.max(jnp.abs(jnp.asarray(x)), axis=axis, keepdims=keepdims))
    fi = jnp.finfo(m.dtype)
    uint = jnp.dtype(f"uint{fi.bits}")
    bias, top = fi.maxexp - 1, fi.maxexp - 3  # exponent fields: 2^0 at `bias`; clamp to ±`top`
    field = jax.lax.bitcast_convert_type(m, uint) >> fi.nmant  # the biased exponent (m >= 0)
    field = jnp.where(m == 0, bias, jnp.clip(field, bias - top, bias + top)).astype(uint)
    return jax.lax.bitcast_convert_type(field << fi.nmant, m.dtype)


def scaled_norm(v: Float[ArrayLike, "..."], axis: int = -1, keepdims: bool = False) -> Array:
    """Euclidean norm along `axis` that neither overflows nor underflows: `s · |v / s|` with `s`
    the power of two of `pow2_scale` (the largest `|v_i| / s` is in `[1, 2)`).

    It equals `safe_norm(v)` to the last bit wherever `safe_norm` neither overflows (|v| above
    ~1e154) nor underflows (|v| below ~1e-154), and is correct for every finite `v` whose norm is
    a normal float64 (up to 1.8e308; down to 2.2e-308, below which XLA flushes to zero). Like
    `safe_norm`, its gradient at `v = 0` is 0 rather than NaN; elsewhere it is `v / |v|`, also at
    extreme scales. NaN in `v` gives NaN, inf gives inf. Jittable and vmappable: a max-abs
    reduction and a division by a power of two more than `safe_norm`.

    **Arguments:**

    - `v`: vectors, any shape; `axis` is the vector axis, `keepdims` as in `jnp.sum`.

    **Returns:**

    The norms, of the shape of `v` without `axis` (or with it of size 1 if `keepdims`).
    """
    v = jnp.asarray(v)
    s = pow2_scale(v, axis=axis, keepdims=True)
    n = safe_norm(v / s, axis=axis, keepdims=True) * s
    return n if keepdims else jnp.squeeze(n, axis=axis)
