"""Trace-time input checks: shapes are static, so a bad one raises `ValueError` naming the
argument, in one style: `` `name` must have shape (3, 3), got (3,) ``."""

from typing import TypeVar

import jax
import jax.numpy as jnp
import numpy as np
from jax.core import Tracer

from .types import Array

_T = TypeVar("_T")

__all__ = [
    "as_dtype",
    "as_float",
    "check_box",
    "check_count",
    "check_finite",
    "check_increasing",
    "check_integer",
    "check_nonnegative",
    "check_points",
    "check_positive",
    "check_range",
    "check_rotation",
    "check_rotations",
    "check_shape",
    "concrete",
    "float_dtype",
    "is_traced",
    "require_shape",
]


def is_traced(x) -> bool:
    """Whether `x` is a tracer (its values unknown at trace time, under `jit`, `vmap`, `grad`):
    the test for checks that need concrete values."""
    return isinstance(x, Tracer)


def concrete(x) -> np.ndarray | None:
    """`x` as a float NumPy array when its values are known (not a tracer), else `None`: the
    value checks below skip traced values (under `jit`, `vmap`, `grad` they are taken as given,
    or reported by a result code where the function returns one)."""
    if x is None or is_traced(x):
        return None
    return np.asarray(x, dtype=float)


def _show(a: np.ndarray):
    return a.item() if a.ndim == 0 else a.tolist() if a.size <= 12 else f"array{a.shape}"


def check_finite(name: str, x: _T) -> _T:
    """`x` unchanged; `ValueError` naming `name` unless every entry is finite (concrete `x`
    only)."""
    a = concrete(x)
    if a is not None and not np.isfinite(a).all():
        raise ValueError(f"`{name}` must be finite, got {_show(a)}")
    return x


def check_nonnegative(name: str, x: _T) -> _T:
    """`x` unchanged; `ValueError` naming `name` unless every entry is finite and `>= 0`
    (concrete `x` only)."""
    a = concrete(x)
    if a is not None and not (np.isfinite(a).all() and (a >= 0).all()):
        raise ValueError(f"`{name}` must be finite and >= 0, got {_show(a)}")
    return x


def check_positive(name: str, x: _T) -> _T:
    """`x` unchanged; `ValueError` naming `name` unless every entry is finite and `> 0`
    (concrete `x` only)."""
    a = concrete(x)
    if a is not None and not (np.isfinite(a).all() and (a > 0).all()):
        raise ValueError(f"`{name}` must be finite and > 0, got {_show(a)}")
    return x


def check_range(name: str, x: _T, lo: float, hi: float, *, hi_open: bool = False) -> _T:
    """`x` unchanged; `ValueError` naming `name` unless every entry is in `[lo, hi]` (`[lo, hi)`
    with `hi_open`; NaN never is; concrete `x` only)."""
    a = concrete(x)
    if a is None:
        return x
    ok = (a >= lo) & ((a < hi) if hi_open else (a <= hi))
    if not ok.all():
        interval = f"[{lo:g}, {hi:g}{')' if hi_open else ']'}"
        raise ValueError(f"`{name}` must be in {interval}, got {_show(a)}")
    return x


def check_box(name_lo: str, lo, name_hi: str, hi, *, strict: bool = True) -> None:
    """`ValueError` naming both unless `lo < hi` entrywise (`lo <= hi` unless `strict`), NaN
    failing (concrete values only): a box or an interval given high-to-low, or empty."""
    a, b = concrete(lo), concrete(hi)
    if a is None or b is None:
        return
    ok = (a < b) if strict else (a <= b)
    if not np.all(ok):
        op = "<" if strict else "<="
        raise ValueError(
            f"`{name_lo}` must be {op} `{name_hi}` entrywise, got {name_lo} = {_show(a)}, "
            f"{name_hi} = {_show(b)}"
        )


def check_increasing(name: str, x) -> None:
    """`ValueError` naming `name` unless the 1-D `x` has at least 2 entries, all finite and
    strictly increasing (a grid axis; concrete `x` only; the length is checked always)."""
    if np.shape(x)[0] < 2:
        raise ValueError(f"`{name}` must have at least 2 points, got {np.shape(x)[0]}")
    a = concrete(x)
    if a is not None and not (np.isfinite(a).all() and (np.diff(a) > 0).all()):
        raise ValueError(f"`{name}` must be finite and strictly increasing, got {_show(a)}")


def check_integer(name: str, x, minimum: int) -> int:
    """`x` as a Python `int`; `ValueError` naming `name` unless it is an integer (Python or
    NumPy, not a bool) `>= minimum`."""
    if not (isinstance(x, int | np.integer) and not isinstance(x, bool | np.bool_)) or x < minimum:
        raise ValueError(f"`{name}` must be an integer >= {minimum}, got {x!r}")
    return int(x)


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
    require_shape(name, x, shape)
    return x


def require_shape(name: str, x, shape: tuple) -> None:
    """`check_shape` without converting `x` (no device operation: for eager fast paths)."""
    got = np.shape(x)
    if len(got) != len(shape) or any(s is not None and s != t for s, t in zip(shape, got)):
        raise ValueError(f"`{name}` must have shape {_fmt(shape)}, got {tuple(got)}")


def float_dtype(*xs):
    """The common float dtype of `xs` (non-float ones counted as the default float), as
    `as_float` and `jnp.result_type` would give, without converting anything to a JAX array."""
    dtypes = [x.dtype if hasattr(x, "dtype") else np.asarray(x).dtype for x in xs]
    if all(d == dtypes[0] for d in dtypes) and np.issubdtype(dtypes[0], np.floating):
        return jax.dtypes.canonicalize_dtype(dtypes[0])  # (the usual case, without the lattice)
    default = jnp.result_type(float)
    return jnp.result_type(*(d if jnp.issubdtype(d, jnp.floating) else default for d in dtypes))


def as_dtype(x, dtype):
    """`x` in `dtype`: a JAX array (or tracer) as it is if its dtype is already `dtype` (no
    device operation), anything else on the host as a NumPy array (a jit argument transfers
    it)."""
    if isinstance(x, jax.Array):
        return x if x.dtype == dtype else x.astype(dtype)
    return np.asarray(x, dtype=dtype)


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


def check_rotations(name: str, R, tol: float = 1e-6, *, proper: bool = False) -> None:
    """`ValueError` naming `name` unless every `(3, 3)` matrix of the stack `R` `(..., 3, 3)` is
    orthonormal, `|RᵀR - I| <= tol` entrywise (and, with `proper`, `det R > 0`), checked all
    at once. NaN or inf entries fail. Concrete `R` only; the shape is the caller's to check."""
    r = concrete(R)
    if r is None or r.size == 0:
        return
    with np.errstate(invalid="ignore", over="ignore"):
        gram = np.einsum("...ji,...jk->...ik", r, r)
        err = np.abs(gram - np.eye(3)).max(axis=(-2, -1))
    err = np.where(np.isfinite(r).all(axis=(-2, -1)), err, np.inf)
    det = np.linalg.det(np.where(np.isfinite(r), r, 0.0))
    bad = ~(err <= tol) | (proper & ~(det > 0))
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(np.atleast_1d(bad))[0]) if bad.ndim else ()
        need = (
            f"a rotation (orthonormal to {tol:g}, det +1)"
            if proper
            else f"orthonormal (to {tol:g})"
        )
        where = f"[{', '.join(map(str, idx))}]" if idx else ""
        raise ValueError(
            f"`{name}` must be {need}, got {name}{where} with |RᵀR - I| = {err[idx]:.3g}, "
            f"det = {det[idx]:.3g}"
        )
