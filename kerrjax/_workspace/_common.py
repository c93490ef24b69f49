"""Shared pieces of the workspace modules: result codes, shape checks, safe maths."""

import equinox as eqx
import jax.numpy as jnp
import numpy as np


class RESULTS(eqx.Enumeration):
    """Outcome of a workspace computation."""

    successful = ""
    empty = "The workspace is empty: no object pose puts every contact inside its fingertip disk."
    degenerate = (
        "Degenerate hand (zero radii, coincident contacts or a zero-length link): the answer is "
        "computed but analytic boundary pieces that need the non-degenerate mechanism are omitted."
    )
    open_boundary = "A boundary contour did not close; enlarge the grid padding."


WORKSPACE_RESULTS = RESULTS


def check_shape(name: str, x, shape: tuple) -> jnp.ndarray:
    """Convert ``x`` to an array and raise ``ValueError`` unless its shape is ``shape``.

    ``None`` in ``shape`` matches any length.
    """
    x = jnp.asarray(x)
    ok = x.ndim == len(shape) and all(
        s is None or s == t for s, t in zip(shape, x.shape, strict=False)
    )
    if not ok:
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"`{name}` must have shape {want}, got {tuple(x.shape)}")
    return x


def check_points(name: str, x, dim: int) -> jnp.ndarray:
    x = jnp.asarray(x)
    if x.ndim < 1 or x.shape[-1] != dim:
        raise ValueError(f"`{name}` must have shape (..., {dim}), got {tuple(x.shape)}")
    return x


def safe_norm(v, axis=-1, keepdims=False):
    """Euclidean norm whose gradient is 0 (not NaN) at the zero vector."""
    sq = jnp.sum(v * v, axis=axis, keepdims=keepdims)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def safe_sqrt(x):
    """sqrt(max(x, 0)) with a finite gradient (0) at and below 0."""
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def shoelace(poly: np.ndarray) -> float:
    """Signed area of a closed polyline (first point may or may not be repeated)."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def polyline_length(poly: np.ndarray, closed: bool = True) -> float:
    p = np.concatenate([poly, poly[:1]]) if closed else poly
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def point_segment_distance(points: np.ndarray, polylines: list[np.ndarray]) -> np.ndarray:
    """Distance of each of ``points`` (n, d) to the union of the segments of ``polylines``.

    NaN rows in a polyline break it (no segment across them). Plain numpy, chunked.
    """
    segs_a, segs_b = [], []
    for pl in polylines:
        a, b = pl[:-1], pl[1:]
        ok = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
        segs_a.append(a[ok])
        segs_b.append(b[ok])
    a = np.concatenate(segs_a)
    b = np.concatenate(segs_b)
    ab = b - a
    ab2 = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
    out = np.empty(len(points))
    step = max(1, int(2e6 // max(len(a), 1)))
    for s in range(0, len(points), step):
        p = points[s : s + step, None, :]
        t = np.clip(np.sum((p - a) * ab, axis=-1) / ab2, 0.0, 1.0)
        proj = a + t[..., None] * ab
        out[s : s + step] = np.min(np.linalg.norm(p - proj, axis=-1), axis=1)
    return out
