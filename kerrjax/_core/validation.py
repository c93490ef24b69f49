"""Trace-time input checks: shapes are static, so a bad one raises `ValueError` naming the
argument, in one style: `` `name` must have shape (3, 3), got (3,) ``."""

import jax.numpy as jnp
import numpy as np
from jax.core import Tracer

from .types import Array

__all__ = [
    "as_float",
    "check_count",
    "check_points",
    "check_rotation",
    "check_shape",
    "is_traced",
]


def is_traced(x) -> bool:
    """Whether `x` is a tracer (its values unknown at trace time, under `jit`, `vmap`, `grad`):
    the test for checks that need concrete values."""
    return isinstance(x, Tracer)


def as_float(x) -> Array:
    """`x` as a JAX array, promoted to the default float dtype if it is not floating."""
    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.floating) else x.astype(jnp.result_type(float))


def _fmt(shape) -> str:
    return (
        "("
        + ", ".join("*" if s is None else str(s) for s in shape)
        + ("," if len(shape) == 1 else "")
        + ")"
    )


def check_shape(name: str, x, shape: tuple) -> Array:
    """`x` as a JAX array; raise `ValueError` naming `name` unless its shape is `shape`
    (`None` in `shape` matches any length)."""
    x = jnp.asarray(x)
    if x.ndim != len(shape) or any(s is not None and s != t for s, t in zip(shape, x.shape)):
        raise ValueError(f"`{name}` must have shape {_fmt(shape)}, got {tuple(x.shape)}")
    return x


def check_points(name: str, x, dim: int) -> Array:
    """`x` as a JAX array of points `(..., dim)`; `ValueError` naming `name` if not."""
    x = jnp.asarray(x)
    if x.ndim < 1 or x.shape[-1] != dim:
        raise ValueError(f"`{name}` must have shape (..., {dim}), got {tuple(x.shape)}")
    return x


def check_count(owner: str, name: str, x, minimum: int) -> None:
    """Raise ``ValueError`` naming ``owner.name`` unless ``x`` is a Python ``int >= minimum`` (a
    static option of an options Module: a step budget, a number of seeds; a NumPy integer would
    be a static array to equinox)."""
    if not (isinstance(x, int) and not isinstance(x, bool) and x >= minimum):
        raise ValueError(f"`{owner}.{name}` must be an integer >= {minimum}, got {x!r}")


def check_rotation(name: str, R, tol: float = 1e-6) -> Array:
    """`R` as a float JAX array of shape `(3, 3)`; `ValueError` naming `name` for another shape
    or, when `R` is concrete, unless `|RᵀR - I| <= tol` entrywise and `det R > 0` (a proper
    rotation; a traced `R` is taken as given)."""
    R = check_shape(name, as_float(R), (3, 3))
    if not is_traced(R):
        r = np.asarray(R, dtype=float)
        err = float(np.max(np.abs(r.T @ r - np.eye(3)))) if np.isfinite(r).all() else np.inf
        if not (err <= tol and np.linalg.det(r) > 0):
            raise ValueError(
                f"`{name}` must be a rotation (orthonormal to {tol:g}, det +1), got |RᵀR - I| = "
                f"{err:.3g}, det = {np.linalg.det(r) if np.isfinite(r).all() else np.nan:.3g}"
            )
    return R
