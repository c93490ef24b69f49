"""Grasp matrix, null space, particular solution and constraint rows (paper eqs. 1–11).

Conventions: the contact vector C stacks each contact's components in the paper's order
(`c_x, c_y, c_normal[, c_torsion]`, see `kerrjax._grasp.contacts`); rows of W are
(force, moment) about the object's reference point, so that `-F = W C` (eq. 1). Constraint rows
are always returned as a pair `(A, P)` meaning `A C >= P` (eq. 10).
"""

import functools
import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .._core.linalg import apply_q, back_substitute, householder
from .._core.safe_math import pow2_scale, scaled_norm
from .._core.sharding import per_shard
from .._core.types import Array, ArrayLike, Float
from .._core.validation import as_float as _as_float
from .._core.validation import check_box as _check_box
from .._core.validation import check_nonnegative as _check_nonnegative
from .._core.validation import check_range as _check_range
from .._core.validation import check_rotations as _check_rotations
from .._core.validation import check_shape as _check_shape
from .._core.validation import is_traced
from .contacts import FORCE_AXES, contact_models, contact_slices, normal_index, num_components

#: A value per contact: a scalar (the same for every contact), or one per contact.
PerContact = Float[ArrayLike, ""] | Float[ArrayLike, " k"] | Sequence[float]
#: A value per joint: a scalar (the same for every joint), or one per joint.
PerJoint = Float[ArrayLike, ""] | Float[ArrayLike, " j"] | Sequence[float]

#: The tolerance of the orthonormality check of concrete contact frames, `|RᵀR - I| <= 1e-6`.
FRAME_TOL = 1e-6
#: The largest friction coefficient μ accepted. The friction rows carry μ as a coefficient, so
#: d* loses about μ·eps of relative accuracy: measured on the paper example, 3e-10 at μ = 1e12
#: and 4e-8 at 1e15 (where `distance="euclidean"` gave d* 24 % low), and the exact-cone solver
#: stops at `max_steps_reached` from μ = 1e9 on (`distance="euclidean"`). Below 1e6 every path
#: agrees to 1e-9; a physical μ is below about 10, and μ -> ∞ is a cone of half-angle π/2.
MU_MAX = 1e6

__all__ = [
    "constraint_polygon",
    "friction_constraints",
    "grasp_matrix",
    "hand_jacobian",
    "normal_force_limits",
    "null_space",
    "particular_solution",
    "stack_constraints",
    "torque_constraints",
]


def grasp_matrix(
    positions: Float[ArrayLike, "k 3"],
    frames: Float[ArrayLike, "k 3 3"],
    model: str | Sequence[str] = "soft",
) -> Float[Array, "6 n"]:
    """The grasp matrix W of eq. 1, `-F = W C`.

    **Arguments:**

    - `positions`: the contact points in the object frame, relative to the reference point about
      which moments are taken, shape `(k, 3)` (length units).
    - `frames`: the contact frames, shape `(k, 3, 3)`, whose columns are `(t_x, t_y, n)`, `n` the
      inward surface normal: orthonormal (to `1e-6`, checked when concrete). Right-handedness is
      not required but is conventional: a left-handed frame only flips `t_y`, and every friction
      model here (the pyramid of eq. 7, the K-facet pyramids, the exact cone) is symmetric under
      `c_y -> -c_y`, so it gives the same d* and contact forces (with `c_y` negated).
    - `model`: a contact model name for every contact, or a sequence of k names
      (`"frictionless"`, `"point"`, `"soft"`); static.

    **Returns:**

    W, shape `(6, n)`, n the total number of contact components. Column j is the object wrench
    (force; moment) produced by a unit value of component j: a force along `u` at `p` gives
    `(u, p × u)`; a soft finger's torsion gives `(0, n)`.

    **Raises:**

    `ValueError` for a wrong shape, no contacts, an unknown contact model, or concrete `frames`
    that are not orthonormal, `|RᵀR - I| > 1e-6` for some frame (NaN or inf included; a
    non-orthonormal frame would give a different W and d*), naming the first bad frame. Traced
    frames (under `jit`, `vmap`, `grad`) are taken as given.
    """
    p = _as_float(positions)
    R = _as_float(frames)
    _check_shape("positions", p, (None, 3))
    k = p.shape[0]
    if k == 0:
        raise ValueError("`positions` must hold at least one contact, got shape (0, 3)")
    _check_shape("frames", R, (k, 3, 3))
    models = contact_models(model, k)
    _check_rotations("frames", R, FRAME_TOL)
    cols = []
    for i, name in enumerate(models):
        for a in FORCE_AXES[name]:
            u = R[i, :, a]
            cols.append(jnp.concatenate([u, jnp.cross(p[i], u)]))
        if name == "soft":
            cols.append(jnp.concatenate([jnp.zeros_like(p[i]), R[i, :, 2]]))
    return jnp.stack(cols, axis=1)


def _default_rtol(W) -> float:
    return float(max(W.shape) * jnp.finfo(W.dtype).eps * 10.0)


def _rtol(W, rtol) -> float:
    """The rank tolerance: the default for `None`, else `rtol` checked to lie in `[0, 1)`."""
    if rtol is None:
        return _default_rtol(W)
    _check_range("rtol", rtol, 0.0, 1.0, hi_open=True)
    return float(rtol)


def _svd_decompose(W, dim: int, rtol: float):
    """`(N, W⁺, rank)` from one SVD of W, with the rank tolerance `rtol · σ_max`."""
    r, n = W.shape
    U, sv, Vt = jnp.linalg.svd(W, full_matrices=True)
    sv = jnp.concatenate([sv, jnp.zeros((max(n - sv.shape[0], 0),), W.dtype)])[:n]
    tol = rtol * jnp.maximum(sv[0], jnp.finfo(W.dtype).tiny)
    keep = sv > tol
    inv = jnp.where(keep, 1.0 / jnp.where(keep, sv, 1.0), 0.0)[: min(r, n)]
    pinv = (Vt[: min(r, n)].T * inv) @ U[:, : min(r, n)].T
    cols = Vt[n - dim :].T  # the `dim` right singular vectors of the smallest singular values
    N = jnp.where(keep[n - dim :][None, :], 0.0, cols)
    return N, pinv, jnp.sum(keep).astype(W.dtype)


def _qr_null_space(W, rtol: float):
    """The null space and pseudo-inverse of a batch-last stack W of shape (r, n, B), r <= n, from
    the Householder QR of Wᵀ (`kerrjax._core.linalg.householder`).

    With `Wᵀ = Q R` (Q: n × n orthogonal, R: r × r upper triangular), `W = Rᵀ Q₁ᵀ`: the last
    n - r columns of Q are an orthonormal basis of null(W) and `W⁺ = Q₁ R⁻ᵀ` when R is
    invertible. Every step is an elementwise operation over the batch, where a batched LAPACK SVD
    would be one call per matrix.

    Returns `(N, W⁺, certified)`: `certified` is True where W provably has full row rank at the
    rank tolerance (`1/‖R⁻¹‖_F`, a lower bound of σ_min, exceeds `rtol` times `‖R‖_F`, an upper
    bound of σ_max); elsewhere the caller uses the SVD.
    """
    r, n, B = W.shape
    vs, betas, R, _ = householder(jnp.swapaxes(W, 0, 1))  # Wᵀ = Q [R; 0], R (r, r, B)
    Q = apply_q(vs, betas, jnp.broadcast_to(jnp.eye(n, dtype=W.dtype)[:, :, None], (n, n, B)))
    # R⁻¹ by back substitution, one row of X = R⁻¹ at a time, each an operation over (r, B)
    Rinv = back_substitute(R, jnp.broadcast_to(jnp.eye(r, dtype=W.dtype)[:, :, None], (r, r, B)))
    diag = jnp.stack([R[i, i] for i in range(r)])  # (r, B)
    pinv = jnp.sum(Q[:, :r, None, :] * Rinv[None, :, :, :].swapaxes(1, 2), axis=1)  # Q₁ R⁻ᵀ
    lo = 1.0 / jnp.sqrt(jnp.sum(Rinv * Rinv, (0, 1)))
    hi = jnp.sqrt(jnp.sum(R * R, (0, 1)))
    nonsingular = jnp.all(diag != 0, axis=0)
    certified = nonsingular & jnp.isfinite(lo) & jnp.isfinite(hi) & (lo > rtol * hi)
    return Q[:, r:], pinv, certified


# W matrices per chunk of a vmapped QR: small enough that a chunk's working set (Q is n × n per
# element) stays in L1/L2.
_QR_CHUNK = 64


@functools.cache
def _qr_decomposer(dim: int, rtol: float):
    """`W -> (N, W⁺, rank)` by the QR of Wᵀ where W certifiably has full row rank, else by the
    SVD; with a batching rule that runs the QR in batch-last chunks and the SVD only for the
    (rare) uncertified elements of a chunk."""

    def qr(Wb):  # (r, n, B) -> batch-last (N, W⁺, certified)
        return _qr_null_space(Wb, rtol)

    @jax.custom_batching.custom_vmap
    def decompose(W):
        N, pinv, ok = (v[..., 0] for v in qr(W[..., None]))
        rank = jnp.asarray(W.shape[0], W.dtype)
        return jax.lax.cond(ok, lambda: (N, pinv, rank), lambda: _svd_decompose(W, dim, rtol))

    def decompose_vmap(axis_size, in_batched, W):
        (batched,) = in_batched
        if not batched:
            out = decompose(W)
            return out, jax.tree.map(lambda _: False, out)

        def run(Wc):
            N, pinv, ok = qr(jnp.moveaxis(Wc, 0, -1))
            N, pinv = jnp.moveaxis(N, -1, 0), jnp.moveaxis(pinv, -1, 0)
            rank = jnp.full(ok.shape, W.shape[1], W.dtype)
            fast = (N, pinv, rank)

            def fallback():
                slow = jax.vmap(lambda w: _svd_decompose(w, dim, rtol))(Wc)
                return jax.tree.map(
                    lambda a, b: jnp.where(ok.reshape(-1, *[1] * (a.ndim - 1)), a, b), fast, slow
                )

            return jax.lax.cond(jnp.all(ok), lambda: fast, fallback)

        chunk = min(axis_size, _QR_CHUNK)
        k = -(-axis_size // chunk)
        pad = k * chunk - axis_size
        Wp = jnp.concatenate([W, jnp.repeat(W[-1:], pad, 0)], 0) if pad else W
        out = jax.lax.map(run, Wp.reshape(k, chunk, *W.shape[1:]))
        out = jax.tree.map(lambda v: v.reshape(k * chunk, *v.shape[2:])[:axis_size], out)
        return out, (True, True, True)

    # (a batch sharded over devices runs the chunks on each device's own shard)
    decompose.def_vmap(functools.partial(per_shard, decompose_vmap))
    return decompose


# W's force rows (0-2) hold unit directions and its moment rows (3-5) lengths (p × u) or units
# (torsion): in a length unit where the contacts lie at 1e14 from the reference point,
# σ_min/σ_max falls below the rank tolerance and the force block is taken for zero (a silent
# wrong null space and C_p). Where the moment block is more than 2^_EQUILIBRATE_BEYOND times
# larger, the moment rows are scaled down by a power of two to match the force rows first
# (null(DW) = null(W), and (DW)⁺D = W⁺ for a W of full row rank); below, D = I, so ordinary
# grasps are unchanged. A moment block much *smaller* than the force block is left alone: W
# alone cannot tell contacts 1e-14 from the reference point from the rounding noise (~1e-16) of
# moments that vanish (normals through the reference point), which must count as zero.
_EQUILIBRATE_BEYOND = 10


def _moment_unit(W):
    """The power of two d by which to divide W's moment rows: 1 unless their largest entry
    exceeds the force rows' by more than 2^_EQUILIBRATE_BEYOND (and 1 for a W that is not 6 × n,
    or with a zero or non-finite block); no gradient. `_moment_unit_np` is its NumPy twin."""
    if W.shape[0] != 6:
        return jnp.ones((), W.dtype)
    sg = jax.lax.stop_gradient
    f = sg(jnp.max(jnp.abs(W[:3]), initial=0.0))
    m = sg(jnp.max(jnp.abs(W[3:]), initial=0.0))
    e = jnp.frexp(m)[1] - jnp.frexp(f)[1]
    ok = (f > 0) & jnp.isfinite(f) & jnp.isfinite(m) & (e > _EQUILIBRATE_BEYOND)
    return jnp.ldexp(jnp.ones((), W.dtype), jnp.minimum(jnp.where(ok, e, 0), 1000))


def _moment_unit_np(W: np.ndarray) -> float:
    """`_moment_unit` of a concrete W, in NumPy (no JAX operation: `_rank` runs at trace time)."""
    if W.shape[0] != 6 or W.size == 0:
        return 1.0
    a = np.abs(W)
    f, m = float(a[:3].max()), float(a[3:].max())
    if not (f > 0 and math.isfinite(f) and math.isfinite(m)):
        return 1.0
    e = math.frexp(m)[1] - math.frexp(f)[1]
    return math.ldexp(1.0, min(e, 1000)) if e > _EQUILIBRATE_BEYOND else 1.0


def _row_scale(W, d):
    """`D W` with `D = diag(1, 1, 1, 1/d, 1/d, 1/d)` (or W itself when W is not 6 × n)."""
    if W.shape[0] != 6:
        return W
    return jnp.concatenate([W[:3], W[3:] / d])


def _decompose(W, dim: int, rtol: float):
    """`(N, W⁺, rank)` of `_decompose_rows` for the row-equilibrated `D W` (`_moment_unit`): the
    same null space, and `W⁺ = (D W)⁺ D` (exact for a W of full row rank; for a rank-deficient
    W a generalized inverse that gives the same minimum-norm C_p for every balanceable F). The
    rank is that of D W at `rtol · σ_max(D W)`. With D = I (every ordinary grasp) this is
    `_decompose_rows(W, dim, rtol)` to the bit."""
    d = _moment_unit(W)
    N, Wp, rank = _decompose_rows(_row_scale(W, d), dim, rtol)
    if W.shape[0] == 6:
        Wp = jnp.concatenate([Wp[:, :3], Wp[:, 3:] / d], axis=1)
    return N, Wp, rank


@functools.partial(jax.custom_jvp, nondiff_argnums=(1, 2))
def _decompose_rows(W, dim: int, rtol: float):
    """`(N, W⁺, rank)`: a `dim`-column orthonormal null-space basis (columns past the true
    null dimension are zero), the pseudo-inverse and the numerical rank at tolerance
    `rtol · σ_max`.

    Where W (r × n, r <= n) has full row rank and `dim = n - r` (the common case: a grasp that
    can resist every wrench), N and W⁺ come from a Householder QR of Wᵀ, certified full rank by
    a lower bound of σ_min; otherwise from one SVD. Both are exact bases of the same null space;
    d* and C* do not depend on which (λ* is expressed in it)."""
    r, n = W.shape
    if r <= n and dim == n - r and r > 0:
        return _qr_decomposer(dim, rtol)(W)
    return _svd_decompose(W, dim, rtol)


@_decompose_rows.defjvp
def _decompose_jvp(dim, rtol, primals, tangents):
    # Not the factorization's own derivative (undefined for the repeated zero singular values):
    # any smooth orthonormal basis of null(W) gives the same d* and C*, and dN = -W⁺ dW N keeps
    # W N = 0 and NᵀN = I to first order. The pseudo-inverse has the classical derivative
    # (Golub & Pereyra); the rank is piecewise constant and gets no tangent.
    (W,), (dW,) = primals, tangents
    N, Wp, rank = _decompose_rows(W, dim, rtol)
    dN = -Wp @ (dW @ N)
    eye_r, eye_n = jnp.eye(W.shape[0], dtype=W.dtype), jnp.eye(W.shape[1], dtype=W.dtype)
    dWp = -Wp @ dW @ Wp + Wp @ Wp.T @ dW.T @ (eye_r - W @ Wp) + (eye_n - Wp @ W) @ dW.T @ Wp.T @ Wp
    return (N, Wp, rank), (dN, dWp, jnp.zeros_like(rank))


def _null_dim(W, dim: int | None, rtol: float, name: str = "dim") -> int:
    n: int = W.shape[1]
    if dim is None:
        dim = n - min(6, n) if is_traced(W) else n - _rank(np.asarray(W), rtol)
    dim = int(dim)
    if not 0 <= dim <= n:
        raise ValueError(f"`{name}` must be between 0 and n = {n}, got {dim}")
    return dim


def _rank(W: np.ndarray, rtol: float) -> int:
    """The numerical rank of a concrete W, at the tolerance `rtol · σ_max`, after the row
    equilibration of `_decompose` (so the rank is that of the W the factorization sees)."""
    if not np.isfinite(W).all():
        raise ValueError(
            "`W` must have finite entries for its rank to be found (or pass `dim`), got NaN/inf"
        )
    if W.shape[0] == 6:
        W = np.concatenate([W[:3], W[3:] / _moment_unit_np(W)])
    sv = np.linalg.svd(W, compute_uv=False)
    return int(np.sum(sv > rtol * max(sv[0], np.finfo(sv.dtype).tiny))) if sv.size else 0


def null_space(
    W: Float[ArrayLike, "6 n"], *, dim: int | None = None, rtol: float | None = None
) -> Float[Array, "n dim"]:
    """An orthonormal basis N of null(W) (eq. 4), with a rank tolerance.

    The numerical rank is decided at the tolerance below as by an SVD. Where W provably has full
    row rank at that tolerance (a lower bound of σ_min from the triangular factor exceeds `rtol`
    times an upper bound of σ_max) and `dim = n - 6`, the basis comes from a Householder QR of Wᵀ,
    several times cheaper under `vmap` on the CPU; otherwise (rank deficient or nearly so, or a
    `dim` other than `n - 6`) from the SVD. `vmap` gives the same basis as a loop.

    **Working range:**

    W's force rows hold unit directions and its moment rows lengths. Where the largest moment
    entry is more than about 2^10 (1e3) times the largest force entry (contacts 1e3 length
    units or more from the reference point), the moment rows are first divided by a power of
    two to match. That leaves null(W) unchanged and decides the rank on the equilibrated W, so
    point and frictionless grasps give the same null space up to 1e300 length units (without
    it, from about 1e14 on the force rows fell below the rank tolerance, silently). Below that
    ratio nothing is scaled, so ordinary grasps give the same bits as before. Moment rows much
    *smaller* than the force rows are left alone, because W cannot tell contacts 1e-14 from the
    reference point from the rounding noise of moments that vanish. So contacts must be at
    least about 1e-12 length units from it (below about 1e-13 the rank is silently wrong).
    Soft fingers are not made scale-free by this: their torsion columns put units into the
    moment rows. Where the torsion is needed for full rank (two soft fingers), the rank is right
    for contacts between about 1e-12 and 1e12 length units and silently wrong beyond about
    1e±13. Keep contacts within about 1e±6 of the unit of length (see
    docs/design/working-range.md).

    **Arguments:**

    - `W`: the grasp matrix, shape `(6, n)`.
    - `dim`: the static number of columns. `None` means the exact null dimension when W is a
      concrete array (computed from the singular values), or `n - min(6, n)` when W is traced
      (under `jit`/`vmap` shapes must be static). If `dim` exceeds the true null dimension, the
      surplus columns are exactly zero, which leaves every downstream answer (d*, C*) unchanged:
      pass an upper bound when W may be rank deficient (two point contacts: rank 5).
    - `rtol`: singular values at most `rtol * σ_max` count as zero (default
      `10 · max(6, n) · eps`).

    **Returns:**

    N, shape `(n, dim)`, with `W N = 0`; its nonzero columns are orthonormal.

    **Raises:**

    `ValueError` for a wrong shape, a `dim` outside `[0, n]`, (with `dim=None`) a concrete W
    with NaN or inf entries, or an `rtol` outside `[0, 1)` (NaN included: a negative or NaN
    tolerance would count every singular value as nonzero, one of 1 or more every one as zero).

    **Derivatives:**

    `dN = -W⁺ dW N`, the derivative of a smooth basis of the moving null space (the SVD's own
    basis is not differentiable there). Where W loses rank under the perturbation the null space
    jumps and no derivative exists; the formula then differentiates the basis of the current null
    space.
    """
    W = _as_float(W)
    _check_shape("W", W, (6, None))
    rtol = _rtol(W, rtol)
    return _decompose(W, _null_dim(W, dim, rtol), rtol)[0]


def particular_solution(
    W: Float[ArrayLike, "6 n"], F: Float[ArrayLike, "6"], *, rtol: float | None = None
) -> tuple[Float[Array, " n"], Float[Array, ""]]:
    """The particular solution `C_p = -W⁺ F` of eq. 3, and its balance residual.

    **Arguments:**

    - `W`: the grasp matrix, shape `(6, n)`.
    - `F`: the external wrench (force; moment), shape `(6,)`.
    - `rtol`: the rank tolerance of the pseudo-inverse, as in `null_space`.

    **Returns:**

    `(C_p, residual)`: C_p of shape `(n,)`, and `residual = |W C_p + F| / max(1, |F|)`, shape
    `()`. A residual above the solver's tolerance means F is not in the range of W: the grasp
    cannot balance it (`internal_forces` reports `GraspResults.unbalanced` rather than a
    least-squares answer). Where W's moment rows are more than about 2^10 (1e3) times larger
    than its force rows (contacts 1e3 length units or more from the reference point), W's moment
    rows and F's moments are first divided by a power of two to match (see `null_space`), and
    the residual is that of the equilibrated balance.

    **Working range:**

    F is divided by a power of two near its largest component before `W⁺` is applied and the
    norms are taken (exact, so ordinary F give the same bits as without it), so C_p and the
    residual are finite and correct for every finite F up to the float64 maximum (`|F_i|` up to
    1.8e308) for which C_p itself is representable (`|W⁺F|` below 1.8e308). Beyond, where
    C_p overflows, or for NaN or inf in W or F, `residual` is `+inf`: never NaN, and never a
    small residual beside a non-finite C_p (`internal_forces` then reports `unbalanced`). See
    docs/design/working-range.md for the scales of W itself.

    **Raises:**

    `ValueError` for a wrong shape, or an `rtol` outside `[0, 1)` (as in `null_space`).
    """
    W = _as_float(W)
    F = _as_float(F)
    _check_shape("W", W, (6, None))
    _check_shape("F", F, (6,))
    rtol = _rtol(W, rtol)
    # W⁺ does not depend on the null-space width; n - min(6, n) takes the QR path when it can.
    return _particular(_decompose(W, W.shape[1] - min(6, W.shape[1]), rtol)[1], W, F)


def _particular(Wp, W, F):
    """`(C_p, residual)` of `particular_solution` from W⁺. Computed in units of the power of two
    `s` of F's largest component (exact: the same bits as unscaled wherever that neither
    overflows nor underflows): `c = -W⁺ (F/s)`, `C_p = s c` and the residual
    `|D (W c + F/s)| / max(1/s, |D F/s|)`, finite even where |F|² or C_p would overflow, with
    D the row equilibration of `_decompose` (I for every ordinary grasp); `+inf` where C_p or
    the residual is not finite."""
    s = pow2_scale(F)
    f = F / s
    c = -Wp @ f
    C_p = c * s
    d = _moment_unit(W)
    res = scaled_norm(_row_scale(W @ c + f, d)) / jnp.maximum(
        1.0 / s, scaled_norm(_row_scale(f, d))
    )
    ok = jnp.all(jnp.isfinite(C_p)) & jnp.isfinite(res)
    return C_p, jnp.where(ok, res, jnp.inf)


def _models(model, num_contacts) -> tuple[str, ...]:
    if isinstance(model, str):
        if num_contacts is None:
            raise ValueError("`num_contacts` must be given when `model` is a single name, got None")
        return contact_models(model, int(num_contacts))
    return contact_models(model, len(model))


def _per_contact(name: str, value, k: int):
    v = _as_float(value)
    if v.ndim == 0:
        return jnp.broadcast_to(v, (k,))
    if v.shape != (k,):
        raise ValueError(f"`{name}` must be a scalar or have shape ({k},), got {tuple(v.shape)}")
    return v


def _friction_mu(mu):
    """`mu` checked to lie in `[0, MU_MAX]` when concrete."""
    return _check_range("mu", mu, 0.0, MU_MAX)


def friction_constraints(
    model: str | Sequence[str],
    mu: PerContact,
    mu_t: PerContact = 0.0,
    *,
    num_contacts: int | None = None,
    facets: int | None = None,
    pyramid: bool = True,
) -> tuple[Float[Array, "rows n"], Float[Array, " rows"]]:
    """The friction rows `A C >= P` of eqs. 5, 7 and 8.

    **Arguments:**

    - `model`: the contact model(s), one name or a sequence of k names (static).
    - `mu`: the Coulomb friction coefficient, a scalar or shape `(k,)`, in `[0, 1e6]`
      (`MU_MAX`: beyond it d* loses accuracy, see the module's `MU_MAX`).
    - `mu_t`: the torsional friction coefficient of soft fingers (eq. 8), a scalar or shape
      `(k,)`, finite and `>= 0` (length units: it bounds a moment by a force).
    - `num_contacts`: k, needed only when `model` is a single name.
    - `facets`: `None` (default) gives the paper's four planes of eq. 7, `±c_x + μ c_n >= 0`,
      `±c_y + μ c_n >= 0`, which are tangent to the cone (they admit slightly more than the
      exact cone; the paper suggests lowering μ). An integer `K >= 3` gives instead the K-facet
      pyramid inscribed in the exact cone (conservative): rows
      `μ cos(π/K) c_n - cos(2πj/K) c_x - sin(2πj/K) c_y >= 0`.
    - `pyramid`: `False` leaves the pyramid rows out (eqs. 5 and 8 only), for use beside the
      exact cones of `kerrjax.friction_cones`.

    **Returns:**

    `(A, P)`, P all zeros. Per contact, in order: eq. 5 (`c_n >= 0`), then for `point`/`soft`
    contacts the pyramid rows, then for `soft` contacts the two torsion rows
    `±c_t + μ_t c_n >= 0`.

    **Raises:**

    `ValueError` for an unknown model, a missing `num_contacts`, a `mu` or `mu_t` of the wrong
    length, `facets` not an integer `>= 3`, or, when concrete, a `mu` outside `[0, 1e6]` or a
    `mu_t` not finite and `>= 0` (NaN included; traced values are taken as given).
    """
    models = _models(model, num_contacts)
    k = len(models)
    mu = _friction_mu(_per_contact("mu", mu, k))
    mu_t = _check_nonnegative("mu_t", _per_contact("mu_t", mu_t, k))
    if facets is not None and (
        not isinstance(facets, int | np.integer) or isinstance(facets, bool) or facets < 3
    ):
        raise ValueError(f"`facets` must be an integer >= 3 or None, got {facets!r}")
    n = num_components(models)
    rows = []
    for i, (name, (start, _)) in enumerate(zip(models, contact_slices(models))):
        inormal = normal_index(name, start)

        def row(entries, i=i):
            r = jnp.zeros((n,), mu.dtype)
            for col, val in entries:
                r = r.at[col].add(val)
            return r

        rows.append(row([(inormal, 1.0)]))  # eq. 5
        if name in ("point", "soft") and pyramid:
            if facets is None:  # eq. 7
                for col in (start, start + 1):
                    for sign in (1.0, -1.0):
                        rows.append(row([(col, sign), (inormal, mu[i])]))
            else:
                K = int(facets)
                for j in range(K):
                    phi = 2 * np.pi * j / K
                    rows.append(
                        row(
                            [
                                (start, -np.cos(phi)),
                                (start + 1, -np.sin(phi)),
                                (inormal, mu[i] * np.cos(np.pi / K)),
                            ]
                        )
                    )
        if name == "soft":  # eq. 8
            for sign in (1.0, -1.0):
                rows.append(row([(start + 3, sign), (inormal, mu_t[i])]))
    A = jnp.stack(rows)
    return A, jnp.zeros((A.shape[0],), A.dtype)


def torque_constraints(
    J: Float[ArrayLike, "n j"], tau_min: PerJoint, tau_max: PerJoint
) -> tuple[Float[Array, "2*j n"], Float[Array, " 2*j"]]:
    """The joint-torque rows of eq. 9, `τ_min <= 𝒥ᵀ C <= τ_max`.

    **Arguments:**

    - `J`: the hand Jacobian 𝒥, shape `(n, j)` for j joints, so that the joint torques are
      `τ = 𝒥ᵀ C` (torque units per contact-component unit).
    - `tau_min`, `tau_max`: the torque limits, scalars or shape `(j,)`.

    **Returns:**

    `(A, P)` with `A = [𝒥ᵀ; -𝒥ᵀ]`, shape `(2 j, n)`, and `P = [τ_min; -τ_max]`, shape `(2 j,)`.

    **Raises:**

    `ValueError` for a wrong shape, or, when concrete, a `tau_min` above `tau_max` for some joint
    (NaN included; infinite limits are allowed; traced limits are taken as given).
    """
    J = _as_float(J)
    _check_shape("J", J, (None, None))
    nj = J.shape[1]
    lo = _per_contact("tau_min", tau_min, nj)
    hi = _per_contact("tau_max", tau_max, nj)
    _check_box("tau_min", lo, "tau_max", hi, strict=False)
    return jnp.concatenate([J.T, -J.T]), jnp.concatenate([lo, -hi])


def normal_force_limits(
    model: str | Sequence[str], c_max: PerContact, *, num_contacts: int | None = None
) -> tuple[Float[Array, "k n"], Float[Array, " k"]]:
    """Upper bounds on the normal forces, `c_normal <= c_max` (crushing, sensor range).

    **Arguments:**

    - `model`: the contact model(s), one name or a sequence of k names (static).
    - `c_max`: the bound, a scalar or shape `(k,)` (force units).
    - `num_contacts`: k, needed only when `model` is a single name.

    **Returns:**

    `(A, P)` with one row `-c_normal >= -c_max` per contact: shapes `(k, n)` and `(k,)`.

    **Raises:**

    `ValueError` for an unknown model, a missing `num_contacts`, a `c_max` of the wrong length,
    or a concrete `c_max` that is not finite and `>= 0`.
    """
    models = _models(model, num_contacts)
    k = len(models)
    c_max = _check_nonnegative("c_max", _per_contact("c_max", c_max, k))
    n = num_components(models)
    A = np.zeros((k, n))
    for i, (name, (start, _)) in enumerate(zip(models, contact_slices(models))):
        A[i, normal_index(name, start)] = -1.0
    return jnp.asarray(A, c_max.dtype), -c_max


def stack_constraints(
    *pairs: tuple[Float[ArrayLike, "_r n"], Float[ArrayLike, " _r"]],
) -> tuple[Float[Array, "rows n"], Float[Array, " rows"]]:
    """The single inequality `A C >= P` of eq. 10, stacked from several `(A, P)` pairs.

    **Arguments:**

    - `pairs`: friction, torque, normal-limit or any user rows, each `(A, P)` of shapes
      `(r_i, n)` and `(r_i,)`, with the same n.

    **Returns:**

    `(A, P)`, the rows of every pair in order: shapes `(Σ r_i, n)` and `(Σ r_i,)`.

    **Raises:**

    `ValueError` for no pairs or mismatched shapes (naming the pair).
    """
    if not pairs:
        raise ValueError("`pairs` must hold at least one (A, P) pair, got none")
    As, Ps = [], []
    n = None
    for i, (A, P) in enumerate(pairs):
        A, P = _as_float(A), _as_float(P)
        _check_shape(f"pairs[{i}][0] (A)", A, (None, None if n is None else n))
        _check_shape(f"pairs[{i}][1] (P)", P, (A.shape[0],))
        n = A.shape[1]
        As.append(A)
        Ps.append(P)
    return jnp.concatenate(As), jnp.concatenate(Ps)


def constraint_polygon(
    W: Float[ArrayLike, "6 n"],
    F: Float[ArrayLike, "6"],
    A: Float[ArrayLike, "r n"],
    P: Float[ArrayLike, " r"],
    *,
    null_dim: int | None = None,
) -> tuple[Float[Array, "r m"], Float[Array, " r"]]:
    """The λ-space constraint polygon of eq. 11, `(A N) λ >= P - A C_p`.

    **Arguments:**

    - `W`, `F`: the grasp matrix, shape `(6, n)`, and the external wrench, shape `(6,)`.
    - `A`, `P`: the constraint rows `A C >= P`, shapes `(r, n)` and `(r,)`.
    - `null_dim`: the width of N, as `dim` in `null_space`.

    **Returns:**

    `(AN, b)` with `b = P - A C_p`, shapes `(r, m)` and `(r,)`; N from `null_space` and C_p from
    `particular_solution`, both from one factorization of W.

    **Raises:**

    `ValueError` for a wrong shape or `null_dim`.
    """
    W, F, A, P = map(_as_float, (W, F, A, P))
    _check_shape("W", W, (6, None))
    _check_shape("F", F, (6,))
    _check_shape("A", A, (None, W.shape[1]))
    _check_shape("P", P, (A.shape[0],))
    # One factorization gives both N and W⁺ (null_space and particular_solution would each
    # factorise W).
    rtol = _default_rtol(W)
    N, Wp, _ = _decompose(W, _null_dim(W, null_dim, rtol, "null_dim"), rtol)
    C_p, _ = _particular(Wp, W, F)
    return A @ N, P - A @ C_p


def hand_jacobian(
    positions: Float[ArrayLike, "k 3"],
    frames: Float[ArrayLike, "k 3 3"],
    model: str | Sequence[str],
    joint_points: Float[ArrayLike, "k j 3"],
    joint_axes: Float[ArrayLike, "k j 3"],
) -> Float[Array, "n kj"]:
    """The hand Jacobian 𝒥 of eq. 9 for fingers of revolute joints, `τ = 𝒥ᵀ C`.

    Finger i touches the object at contact i; its joint j is a revolute joint through
    `joint_points[i, j]` with unit axis `joint_axes[i, j]` (object frame, the configuration of the
    grasp). The torque joint j must exert so that its fingertip applies contact components C_i to
    the object is `a · ((p_i - o_j) × f_i + m_i)`, with f_i the contact force and m_i the
    soft-finger torsion moment in the object frame.

    **Arguments:**

    - `positions`, `frames`, `model`: the contacts, as in `grasp_matrix`.
    - `joint_points`: a point on each joint axis, shape `(k, j, 3)` (length units).
    - `joint_axes`: the unit joint axes, shape `(k, j, 3)`.

    **Returns:**

    𝒥, shape `(n, k · j)`: column `i * j + jj` belongs to joint jj of finger i, and is zero
    outside finger i's components.

    **Raises:**

    `ValueError` for a wrong shape, an unknown contact model, or concrete `frames` that are not
    orthonormal (as in `grasp_matrix`; traced frames are taken as given). `joint_axes` are not
    checked: 𝒥 is linear in them, so a non-unit axis scales its joint's torques.
    """
    p = _as_float(positions)
    R = _as_float(frames)
    _check_shape("positions", p, (None, 3))
    k = p.shape[0]
    _check_shape("frames", R, (k, 3, 3))
    o = _as_float(joint_points)
    _check_shape("joint_points", o, (k, None, 3))
    nj = o.shape[1]
    a = _as_float(joint_axes)
    _check_shape("joint_axes", a, (k, nj, 3))
    models = contact_models(model, k)
    _check_rotations("frames", R, FRAME_TOL)
    n = num_components(models)
    J = jnp.zeros((n, k * nj), jnp.result_type(p, R, o, a))
    for i, (name, (start, _)) in enumerate(zip(models, contact_slices(models))):
        lever = p[i][None, :] - o[i]  # (nj, 3)
        for r, col in enumerate(FORCE_AXES[name]):
            u = R[i, :, col]
            J = J.at[start + r, i * nj : (i + 1) * nj].set(jnp.sum(a[i] * jnp.cross(lever, u), -1))
        if name == "soft":
            J = J.at[start + 3, i * nj : (i + 1) * nj].set(a[i] @ R[i, :, 2])
    return J
