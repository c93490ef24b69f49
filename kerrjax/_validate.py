"""Trace-time input checks shared by section 1 (shapes are static: errors name the argument)."""

import jax.numpy as jnp


def as_float(x):
    """``x`` as a JAX array, promoted to the default float dtype if it is not floating."""
    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.floating) else x.astype(jnp.result_type(float))


def check_shape(name: str, x, shape: tuple) -> None:
    """Raise ``ValueError`` naming ``name`` unless ``x.shape`` matches ``shape`` (None = any)."""
    if x.ndim != len(shape) or any(s is not None and s != t for s, t in zip(shape, x.shape)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {tuple(x.shape)}")
