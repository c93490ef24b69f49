"""Sampling the configurations of a spatial hand (paper section 3, Figs. 11-13), as
`planar_workspace_sample` does for planar hands.

A configuration of a spatial hand is an object rotation `R` and a palm position `p` of the object
point `q` such that every contact ``p + R u_i`` (``u_i = c_i - q``) lies in its fingertip ball
(center `O_i`, radius `r_i`): the feasible set F in SO(3) x R^3, whose projection on `p` is the
total workspace W. An attempt builds a configuration finger by finger, as the planar sampler
does: contact `a` uniformly in its ball; the unit direction `t` from contact `a` to contact `b`
(at the fixed distance ``L = |u_b - u_a|``) uniformly on the spherical cap of directions that put
contact `b` in its ball (exact: ``cos angle(t, O_b - x_a) >= (L^2 + rho^2 - r_b^2) / (2 L rho)``);
the rotation angle `psi` of the object about `t` uniformly on the arc that puts contact `c` in its
ball (exact: a sinusoid in `psi`). `R` follows from `t` and `psi`, and `p` from `R` and contact
`a`. The other fingers (four or more) are checked, and every finger is checked directly, so an
empty cap or arc or a finger out of its ball makes the attempt infeasible.

The parametrization `(x_a, t, psi) -> (p, R)` carries volume x area x angle to volume x Haar
measure (up to a constant: `t = R e` is uniform on the sphere for a uniform `R`, and `psi` is
uniform on the rotations about it), so one attempt's density on F, with respect to volume x the
Haar probability measure, is proportional to ``1 / (A(x_a) Psi(x_a, t))``: A the area of the
cap (at most 4 pi), Psi the length of the arc (at most 2 pi; 2 pi for two fingers).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.safe_math import safe_norm, safe_sqrt
from .._core.types import Array, Bool, Float, PRNGKeyArray
from .._core.validation import check_integer
from .hand import SpatialHand
from .planar import _in_unit, safe_arccos

__all__ = ["SpatialSamples", "spatial_workspace_sample"]


class SpatialSamples(eqx.Module):
    """Sampled configurations of a spatial hand, built by `spatial_workspace_sample`.

    **Fields:**

    - `q`: the palm positions of the object point `q`, shape `(n, 3)` [length].
    - `R`: the object rotations (object frame to palm frame), shape `(n, 3, 3)`.
    - `contacts`: the contact points in the palm frame, ``q + R (c_i - q_obj)``, shape
        `(n, k, 3)` for a hand of `k` fingers [length]; contact `i` lies in fingertip ball `i`.
    - `valid`: shape `(n,)`, whether the row holds a configuration (no attempt of the row was
        feasible otherwise). Invalid rows hold `q = 0`, `R = I` and `contacts = 0`.
    """

    q: Float[Array, "n 3"]
    R: Float[Array, "n 3 3"]
    contacts: Float[Array, "n k 3"]
    valid: Bool[Array, " n"]


def _check_key(key) -> None:
    dtype = getattr(key, "dtype", None)
    shape = tuple(np.shape(key)) if dtype is not None else None
    if dtype is not None and jnp.issubdtype(dtype, jax.dtypes.prng_key):
        if shape == ():
            return
    elif dtype == jnp.uint32 and shape == (2,):
        return
    got = f"an array of dtype {dtype} and shape {shape}" if dtype is not None else repr(key)
    raise ValueError(
        "`key` must be one JAX PRNG key (`jax.random.key(seed)`, or `jax.random.PRNGKey(seed)`: "
        f"uint32 of shape (2,)), got {got}"
    )


def _unit_or(v, fallback):
    """v / |v| along the last axis, `fallback` where v = 0."""
    v2 = jnp.sum(v * v, -1, keepdims=True)
    pos = v2 > 0
    return jnp.where(pos, v / jnp.sqrt(jnp.where(pos, v2, 1.0)), fallback)


def _frame(v):
    """Two unit vectors (a, b) completing the unit vector(s) v (..., 3) to a right-handed
    orthonormal frame (v, a, b)."""
    ex = jnp.array([1.0, 0.0, 0.0], v.dtype)
    ey = jnp.array([0.0, 1.0, 0.0], v.dtype)
    helper = jnp.where(jnp.abs(v[..., :1]) < 0.9, ex, ey)
    a = _unit_or(helper - jnp.sum(helper * v, -1, keepdims=True) * v, ey)
    return a, jnp.cross(v, a)


def _fingers(radii, u):
    """The fingers of the construction: `a` (smallest ball; its contact is drawn in it), `b`
    (contact farthest from contact a: the direction a -> b is drawn on a cap) and `c` (contact
    farthest from the line a-b: the rotation about it is drawn on an arc; `None` for two
    fingers), as (traced) indices, and the body direction e of a -> b with its frame."""
    k = radii.shape[0]
    idx = jnp.arange(k)
    a = jnp.argmin(radii)
    w = u - u[a]
    dist = jnp.sum(w * w, -1)
    b = jnp.argmax(jnp.where(idx == a, -1.0, dist))
    e = _unit_or(w[b], jnp.array([1.0, 0.0, 0.0], u.dtype))
    e1, e2 = _frame(e)
    if k == 2:
        return a, b, None, (e, e1, e2)
    off = w - (w @ e)[:, None] * e
    c = jnp.argmax(jnp.where((idx == a) | (idx == b), -1.0, jnp.sum(off * off, -1)))
    return a, b, c, (e, e1, e2)


def _cos_bound(num, den):
    """num / den clipped to [-1, 1]; for den = 0: -1 if num <= 0 (every angle), else 1."""
    pos = den > 0
    return jnp.clip(
        jnp.where(pos, num / jnp.where(pos, den, 1.0), jnp.where(num <= 0, -1.0, 1.0)), -1.0, 1.0
    )


def _attempt(key, n, centers, radii, u):
    """One attempt per row (see `spatial_workspace_sample`): contact a uniform in its ball, the
    direction t from contact a to contact b uniform on the cap of directions that puts contact
    b in its ball, the rotation angle psi about t uniform on the arc that puts contact c in its
    ball. Returns (p, R, contacts, feasible); infeasible rows (an empty cap or arc, or another
    finger out of its ball) are found by checking every finger but a directly."""
    dtype = radii.dtype
    k = radii.shape[0]
    a, b, c, (e, e1, e2) = _fingers(radii, u)
    keys = jax.random.split(key, 6)
    uni = [jax.random.uniform(kk, (n,), dtype) for kk in keys[:4]]
    # contact a: uniform in its ball
    g = _unit_or(jax.random.normal(keys[4], (n, 3), dtype), jnp.array([1.0, 0.0, 0.0], dtype))
    x_a = centers[a] + (radii[a] * jnp.cbrt(uni[0]))[:, None] * g
    # t: uniform on the cap {t : |x_a + L t - O_b| <= r_b} (cos of the angle to O_b - x_a is
    # uniform in [kappa, 1], Archimedes)
    w = u - u[a]
    length = safe_norm(w[b])
    to_b = centers[b] - x_a
    rho = safe_norm(to_b)
    kappa = _cos_bound(length**2 + rho**2 - radii[b] ** 2, 2 * length * rho)
    axis = _unit_or(to_b, jnp.array([1.0, 0.0, 0.0], dtype))
    ax1, ax2 = _frame(axis)
    cos_t = kappa + (1 - kappa) * uni[1]
    sin_t = safe_sqrt(1 - cos_t * cos_t)
    phi = 2 * jnp.pi * uni[2]
    t = cos_t[:, None] * axis + sin_t[:, None] * (
        jnp.cos(phi)[:, None] * ax1 + jnp.sin(phi)[:, None] * ax2
    )
    t1, t2 = _frame(t)
    # psi: uniform on the arc {psi : |x_a + R(psi) w_c - O_c| <= r_c}, where
    # R(psi) w_c = alpha t + cos(psi) P + sin(psi) Q
    if c is None:
        psi = 2 * jnp.pi * uni[3]
    else:
        al, be, ga = w[c] @ e, w[c] @ e1, w[c] @ e2
        P = be * t1 + ga * t2
        Q = -ga * t1 + be * t2
        wc = x_a + al * t - centers[c]
        A = 2 * jnp.sum(wc * P, -1)
        B = 2 * jnp.sum(wc * Q, -1)
        C = radii[c] ** 2 - jnp.sum(wc * wc, -1) - (be * be + ga * ga)
        # Z cos(psi - phi0) <= C: an arc about phi0 + pi of half-width pi - arccos(C / Z)
        kap3 = _cos_bound(-C, safe_sqrt(A * A + B * B))  # cos of the half-width about phi0 + pi
        half = safe_arccos(kap3)
        nz = (A != 0) | (B != 0)
        phi0 = jnp.where(nz, jnp.arctan2(B, jnp.where(nz, A, 1.0)), 0.0)
        psi = phi0 + jnp.pi + half * (2 * uni[3] - 1)
    cp, sp = jnp.cos(psi)[:, None], jnp.sin(psi)[:, None]
    cols = jnp.stack([t, cp * t1 + sp * t2, -sp * t1 + cp * t2], -1)  # (n, 3, 3): R E = cols
    body = jnp.stack([e, e1, e2], -1)
    R = cols @ body.T
    Ru = jnp.einsum("nab,kb->nka", R, u)  # rows R u_i
    p = x_a - Ru[:, a]
    contacts = p[:, None, :] + Ru
    d2 = jnp.sum((contacts - centers) ** 2, -1)
    # ball a holds by construction (its test could fail by rounding, or always for r_a = 0)
    inside = (d2 <= radii**2) | (jnp.arange(k) == a)
    return p, R, contacts, jnp.all(inside, -1) & jnp.all(jnp.isfinite(contacts), (-2, -1))


def spatial_workspace_sample(
    key: PRNGKeyArray, n: int, hand: SpatialHand, *, tries: int = 64
) -> SpatialSamples:
    """Sample feasible configurations of a spatial hand and map them to palm positions of `q`.

    Paper section 3, spatial hands (Figs. 11-13), as `planar_workspace_sample` for planar
    hands. Each row makes up to `tries` independent attempts and keeps the first feasible one.
    An attempt builds the configuration finger by finger (see the module
    `kerrjax._workspace.sampling`): contact `a` (the finger of the smallest ball) uniformly in
    its ball; the direction from contact `a` to contact `b` (the contact farthest from `a`, in
    the object) uniformly on the exact cap of directions that put contact `b` in its ball; the
    object's rotation about that direction uniformly on the exact arc of angles that puts
    contact `c` (the contact farthest from the line `ab`) in its ball. `R` and the position of
    `q` follow; further fingers (four or more) are accepted by rejection.

    **Distribution:** the valid rows are independent, each distributed as one attempt given
    that it is feasible. On the feasible configurations ``F = {(R, p): |p + R u_i - O_i| <= r_i
    for all i}`` (`p` the palm position of `q`, ``u_i = c_i - q``) its density with respect to
    volume x the Haar measure of SO(3) is proportional to ``1 / (A Psi)``: `A` the area of the
    cap of directions (at most `4 pi`, from contact `a`'s position) and `Psi` the length of the
    arc of angles (at most `2 pi`; `2 pi` for two fingers). It is therefore bounded below by a
    positive constant on all of F, so the samples of `p` cover the whole workspace W, but `p` is
    **not uniform in W**: its density is proportional to the integral of ``1 / (A Psi)`` over
    the rotations feasible at `p` (largest deep inside W, going to zero at its boundary, where
    few rotations are feasible). For uniform points of W, draw uniform points of the box
    (`spatial_workspace` bounds it) and keep those with `spatial_workspace_margin >= 0`. A row
    is invalid with probability ``(1 - a)^tries``, `a` the probability that one attempt is
    feasible (0.2-0.3 for the three-finger hands of Figs. 11-12: the default `tries` leaves
    ~1e-8 of the rows invalid; for four or more fingers it can be much smaller); `mean(valid)`
    estimates ``1 - (1 - a)^tries``. Every valid `p` is in W, every valid contact in its ball
    (to rounding).

    Jittable (`n` and `tries` static), vmappable over keys and over hands, and differentiable in
    the hand's fields (the draws are reparametrized: for fixed random numbers `p`, `R` and the
    contacts are smooth in the hand; which attempt is kept is piecewise constant). Computed in
    the hand's own length unit (as `spatial_workspace_margin`).

    **Arguments:**

    - `key`: a JAX PRNG key (`jax.random.key(seed)` or `jax.random.PRNGKey(seed)`).
    - `n`: the number of samples (static), an integer `>= 1`.
    - `hand`: a `SpatialHand` of any number of fingers `k >= 2`.
    - `tries`: attempts per sample (static), an integer `>= 1`.

    **Returns:**

    A `SpatialSamples`: `q`, shape `(n, 3)` [length]; `R`, shape `(n, 3, 3)`; `contacts` in
    the palm frame, shape `(n, k, 3)` [length]; `valid`, shape `(n,)` (invalid rows hold
    `q = 0`, `R = I`, `contacts = 0`).

    **Raises:**

    `ValueError` if `key` is not one PRNG key (a typed key of shape `()` or a `uint32` array of
    shape `(2,)`), or `n` or `tries` is not an integer `>= 1`.
    """
    _check_key(key)
    n = check_integer("n", n, 1)
    tries = check_integer("tries", tries, 1)
    dtype = hand.radii.dtype
    scale, _, centers, radii, u = _in_unit(
        jnp.zeros((0, 3), dtype), hand.centers, hand.radii, hand.offsets
    )
    k = radii.shape[0]

    def body(t, state):
        p, R, contacts, valid = state
        p_t, R_t, c_t, ok_t = _attempt(jax.random.fold_in(key, t), n, centers, radii, u)
        take = ok_t & ~valid
        p = jnp.where(take[:, None], p_t, p)
        R = jnp.where(take[:, None, None], R_t, R)
        contacts = jnp.where(take[:, None, None], c_t, contacts)
        return p, R, contacts, valid | take

    init = (
        jnp.zeros((n, 3), dtype),
        jnp.broadcast_to(jnp.eye(3, dtype=dtype), (n, 3, 3)),
        jnp.zeros((n, k, 3), dtype),
        jnp.zeros((n,), bool),
    )
    p, R, contacts, valid = jax.lax.fori_loop(0, tries, body, init)
    return SpatialSamples(q=p * scale, R=R, contacts=contacts * scale, valid=valid)
