"""Optimal internal grasp forces: the max–min margin LP of eqs. 12–15, and a smoothed margin."""

import functools
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.batching import chunked_vmap
from .._core.results import raise_if, result_from_code
from .._core.sharding import per_shard
from .._core.types import Array, ArrayLike, Float
from .._core.validation import as_dtype, float_dtype, is_traced, require_shape
from .._core.validation import check_shape as _check_shape
from .cones import FrictionCones
from .grasp_matrix import _decompose, _default_rtol, _null_dim, _particular
from .implicit_diff import custom_root
from .lp import (
    LPSolution,
    _chunk_size,
    check_method,
    check_steps,
    check_tol,
    positive_or_one,
    solve_lp,
)
from .results import GraspResults
from .socp import Cones, SOCPSolution, solve_socp

__all__ = ["GraspForces", "SmoothedMargin", "internal_forces", "smoothed_margin"]


class GraspForces(eqx.Module):
    """The answer of `internal_forces` (eqs. 11–15).

    **Fields:**

    - `lam`: λ*, the optimal internal-force magnitudes of eq. 4, shape `(m,)`. For `unbounded`
      a unit direction (‖λ‖ = 1) in which every margin grows without limit.
    - `d`: d*, the max–min margin of eqs. 12–15, shape `()`. `+inf` if `unbounded`; negative
      (with `result = impossible`) if no internal force satisfies every constraint.
    - `C`: the contact components `C_p + N λ*` (eqs. 2, 4), shape `(n,)`; `C_p` if unbounded.
    - `C_p`: the particular solution `-W⁺F` (eq. 3), shape `(n,)`.
    - `N`: the orthonormal null-space basis used, shape `(n, m)` (zero columns past the true
      null dimension, see `kerrjax.null_space`).
    - `margins`: every constraint's margin d_i at λ* (eq. 12, or its Euclidean version),
      shape `(r,)`; with exact `cones`, the r linear rows' margins followed by each cone's.
    - `result`: a `kerrjax.GraspResults` code; `GraspResults[sol.result]` is its message.
    - `lp`: the `kerrjax.LPSolution` of eq. 14 (its `z` says which constraints bind); with exact
      `cones`, the `kerrjax.SOCPSolution` of the cone program.
    """

    lam: Float[Array, " m"]
    d: Float[Array, ""]
    C: Float[Array, " n"]
    C_p: Float[Array, " n"]
    N: Float[Array, "n m"]
    margins: Float[Array, " r"]
    result: GraspResults
    lp: LPSolution | SOCPSolution

    @property
    def feasible(self) -> Array:
        """True where a grasp satisfying every constraint exists (`d* >= 0`: `successful` or
        `unbounded`).
        """
        return (self.result == GraspResults.successful) | (self.result == GraspResults.unbounded)


def _check_distance(distance):
    if distance not in ("paper", "euclidean"):
        raise ValueError(f"`distance` must be 'paper' or 'euclidean', got {distance!r}")


def _check_inputs(W, F, A, P, allow_empty=False):
    """W, F, A, P in their common float dtype, shapes checked. JAX arrays already in that
    dtype are passed through and anything else is converted on the host, so that an eager call
    makes no device operation before its one compiled solve (issue 19, item 7)."""
    dt = float_dtype(W, F, A, P)
    W, F, A, P = (as_dtype(x, dt) for x in (W, F, A, P))
    require_shape("W", W, (6, None))
    require_shape("F", F, (6,))
    require_shape("A", A, (None, W.shape[1]))
    require_shape("P", P, (A.shape[0],))
    if A.shape[0] == 0 and not allow_empty:
        raise ValueError("`A` must have at least one constraint row (A C >= P), got 0 rows")
    return W, F, A, P


def _eq14_start(h, m: int):
    """A strictly feasible start `(λ, d)` of eq. 14 `[G | -1] (λ, d) >= h`: λ = 0 and d below
    every row's margin there by the margins' own scale (one unit if they are all zero), so the
    start is as far inside at every force scale."""
    gap = positive_or_one(jnp.max(jnp.abs(h), initial=0.0))
    return jnp.zeros((m + 1,), h.dtype).at[m].set(jnp.min(-h, initial=0.0) - gap)


def _check_cones(cones, n: int) -> None:
    if not isinstance(cones, FrictionCones):
        raise ValueError(
            f"`cones` must be a kerrjax.FrictionCones (kerrjax.friction_cones), got "
            f"{type(cones).__name__}"
        )
    if cones.num_components != n:
        raise ValueError(
            f"`cones` must be built for the {n} contact components of W, got cones for "
            f"{cones.num_components}"
        )


def _static_null_dim(W, null_dim):
    """The static null-space width: as given, else from W's rank when W is concrete (the default
    width when W is traced or not finite -- the latter is then reported as `nonfinite`)."""
    if null_dim is None and not is_traced(W) and not np.isfinite(W).all():
        null_dim = W.shape[1] - min(6, W.shape[1])
    return _null_dim(W, null_dim, _default_rtol(W), "null_dim")


def _sanitize(W, F, A, P, *extra):
    """Whether the data (and any `extra` arrays) are all finite, and the data with non-finite
    input replaced by a harmless problem (zeros, W = the first columns of I), so that the discarded
    computation stays NaN-free in value and gradient."""
    finite = jnp.all(jnp.stack([jnp.isfinite(x).all() for x in (W, F, A, P, *extra)]))
    W, F, A, P = (jnp.where(finite, x, 0.0) for x in (W, F, A, P))
    W = jnp.where(finite, W, jnp.eye(6, W.shape[1], dtype=W.dtype))
    return finite, W, F, A, P


def _polygon(W, F, A, P, null_dim, distance, N=None):
    """Eq. 11 (λ-space rows) plus the row scaling of the chosen distance, from one factorization
    of W.

    Returns `(N, C_p, balance, AN, b, scale, rank)`."""
    rtol = _default_rtol(W)
    N_own, Wp, rank = _decompose(W, _null_dim(W, null_dim, rtol), rtol)
    N = N_own if N is None else N
    C_p, balance = _particular(Wp, W, F)
    AN = A @ N
    b = P - A @ C_p
    if distance == "euclidean":
        nrm = jnp.linalg.norm(AN, axis=1)
        tiny = _default_rtol(W) * (1.0 + jnp.max(nrm))
        scale = jnp.where(nrm > tiny, 1.0 / jnp.where(nrm > tiny, nrm, 1.0), 1.0)
    else:
        scale = jnp.ones_like(b)
    return N, C_p, balance, AN, b, scale, rank


def internal_forces(
    W: Float[ArrayLike, "6 n"],
    F: Float[ArrayLike, "6"],
    A: Float[ArrayLike, "r n"],
    P: Float[ArrayLike, " r"],
    *,
    distance: Literal["paper", "euclidean"] = "paper",
    null_dim: int | None = None,
    N: Float[ArrayLike, "n m"] | None = None,
    cones: FrictionCones | None = None,
    max_steps: int = 100,
    tol: float | None = None,
    method: Literal["active_set", "ipm"] = "active_set",
    throw: bool = False,
) -> GraspForces:
    """The internal grasp forces with the largest worst-case margin (eqs. 11–15).

    Solves eq. 14, `max d  s.t.  (A N)_i λ - (P - A C_p)_i >= d` for every row i, with
    `C = C_p + N λ` (eqs. 2–4) and `A C >= P` the stacked friction, torque and user rows
    (eq. 10).

    **Arguments:**

    - `W`: the grasp matrix of eq. 1, shape `(6, n)` (`kerrjax.grasp_matrix`).
    - `F`: the external wrench on the object (force; moment), shape `(6,)`, with `-F = W C`
      (eq. 1).
    - `A`, `P`: the constraint rows `A C >= P`, shapes `(r, n)` and `(r,)`
      (`kerrjax.stack_constraints`); at least one row.
    - `distance`: `"paper"` (default) is eq. 12's margin `d_i = (AN)_i λ - (P - A C_p)_i`, in
      the units of each row (not scaled by the row norm). `"euclidean"` divides each row by
      `|(AN)_i|`, so that d* is the radius of the largest ball in the polygon and λ* its
      Chebyshev center (rows independent of λ keep their unscaled constant margin).
    - `null_dim`: the static width of N, see `kerrjax.null_space`. Under `jit`/`vmap` the
      default is `n - min(6, n)`; if W turns out to have a larger null space the result is
      `rank_deficient` (pass a larger `null_dim`; surplus columns are harmless).
    - `N`: optionally, your own orthonormal basis of null(W), shape `(n, m)`, to express λ* in
      (e.g. the paper's). d* and C* do not depend on the choice; λ* does. It is used as given
      (not differentiated as a function of W).
    - `cones`: optional exact friction cones (`kerrjax.friction_cones`). Each cone adds the
      margin `μ c_n - ‖(c_x, c_y)‖ >= d` beside the linear rows' (with `distance="euclidean"`
      that margin divided by `√(1 + μ²)`, the distance of the contact force to the cone's
      surface), and the problem is solved as a second-order cone program
      (`kerrjax.solve_socp`; `method` is then not used). Leave the pyramid rows out of `A, P`
      (`friction_constraints(..., pyramid=False)` keeps eq. 5 and the torsion rows). `A` may
      then have no rows.
    - `max_steps`, `tol`, `throw`: as in `kerrjax.solve_lp`.
    - `method`: as in `kerrjax.solve_lp`. The default `"active_set"` starts the primal simplex at
      the strictly feasible point λ = 0, d = min_i d_i(0) - max_i |d_i(0)| (eq. 14 always has
      one), with the interior-point method as its fallback; `"ipm"` uses the interior-point
      method alone. Both give the same d* and C*.

    **Returns:**

    A `GraspForces`. Its `result` is one of `kerrjax.GraspResults`:

    - `successful`: d* >= 0.
    - `impossible`: d* < 0, reported: it is how far the best grasp violates its worst
      constraint.
    - `unbounded`: d = +inf: the polygon is open in a direction that raises every margin (e.g.
      friction rows only).
    - `unbalanced`: F is not in the range of W.
    - `rank_deficient`: W has a larger null space than `null_dim`.
    - `invalid_null_space`: a given `N` is not an orthonormal basis inside null(W).
    - `nonfinite`: NaN or inf in the inputs (`N` included), or a particular solution
      `C_p = -W⁺F` that overflows (`|W⁺F|` beyond the float range).
    - `max_steps_reached`: d is then the minimum margin that λ attains.
    - `ill_conditioned`: the LP solver reported eq. 14 infeasible, which it cannot be: data
      too badly scaled even for its equilibration (a Jacobian entry of 1e9 beside ones, which
      the interior-point method once failed on, is now solved); d = -inf.

    For `unbalanced`, `invalid_null_space` and `nonfinite` no least-squares answer is returned:
    λ, C, C_p and the margins are zero or -inf and d = -inf. Nothing is NaN.

    **Raises:**

    `ValueError` at trace time for a wrong shape, no constraint rows, an unknown `distance` or
    `method`, a `null_dim` outside `[0, n]`, a `max_steps` that is not an integer >= 0 or a `tol`
    outside (0, 1e-2]. With `throw=True`, an error (after the solve, via
    `equinox.error_if`) for any result other than `successful` and `impossible`; under `vmap` one
    failing element raises for the whole batch.

    **Derivatives:**

    `jax.grad`/`jax.jvp` of `d`, `C`, `lam` with respect to W, F, A, P (and so to contact
    positions, normals, μ, μ_t, torque limits) by implicit differentiation of the LP's KKT
    conditions (`kerrjax.solve_lp`), of the null space (`dN = -W⁺ dW N`) and of the
    pseudo-inverse. At non-degenerate optima they equal finite differences. At degenerate optima,
    where several constraints tie for the minimum in more ways than λ has dimensions, d* is a kink
    of a piecewise-linear concave function: the gradient returned is finite and is the
    minimum-norm solution of the linearized KKT system (an element of the superdifferential when
    the active constraints are linearly independent). Use `smoothed_margin` for design by
    gradient ascent.

    **Batching:**

    Under `jax.vmap` the whole solve (factorization, polygon, LP, margins) runs in chunks of
    about 32 grasps, one after another; the answers are those of single calls. Inside
    `jax.grad`/`jax.jvp` the batch is processed whole (the chunked rule has no reverse mode),
    which is correct but slower.
    """
    _check_distance(distance)
    W, F, A, P = _check_inputs(W, F, A, P, allow_empty=cones is not None)
    cone_mu, cone_index = None, None
    if cones is not None:
        _check_cones(cones, W.shape[1])
        cone_mu, cone_index = jnp.asarray(cones.mu, W.dtype), cones.index
    if N is not None:
        N = jnp.asarray(N, W.dtype)
        _check_shape("N", N, (W.shape[1], None))
        null_dim = _null_dim(W, N.shape[1], _default_rtol(W), "null_dim")
    else:
        null_dim = _static_null_dim(W, null_dim)
    tol = check_tol(tol, W.dtype)
    max_steps = check_steps(max_steps)
    check_method(method)
    return _internal_forces(
        W, F, A, P, N, cone_mu, distance, null_dim, int(max_steps), tol, method, bool(throw),
        cone_index,
    )  # fmt: skip


@functools.partial(jax.jit, static_argnums=(6, 7, 8, 9, 10, 11, 12))
def _internal_forces(
    W, F, A, P, N, cone_mu, distance, null_dim, max_steps, tol, method, throw, cone_index
):
    fn = _forces_fn(distance, null_dim, max_steps, tol, method, cone_index)
    sol = fn(W, F, A, P, N, cone_mu)
    if throw:
        result = sol.result
        sol = raise_if(
            result, sol, (result != GraspResults.successful) & (result != GraspResults.impossible)
        )
    return sol


@functools.cache
def _forces_fn(distance, null_dim, max_steps, tol, method, cone_index=None):
    """`(W, F, A, P, N) -> GraspForces` for one grasp, whose `vmap` runs the whole pipeline
    (null space, polygon, LP, margins) chunk by chunk (`kerrjax._core.batching.chunked_vmap`), so
    that a large batch never makes a whole-batch pass over A or AN.

    The chunked batching rule is a `custom_vmap`, which JAX cannot differentiate in reverse
    mode; it is wrapped in a `custom_jvp` whose rule differentiates the plain function (whose
    own pieces, the factorization and the LP, have their implicit derivatives). So `vmap`
    alone takes the chunked path, and `grad`/`jvp` (under `vmap` or not) the plain one.
    """

    def impl(W, F, A, P, N, cone_mu):
        return _forces_impl(
            W, F, A, P, N, cone_mu, distance, null_dim, max_steps, tol, method, cone_index
        )

    @jax.custom_batching.custom_vmap
    def batched(W, F, A, P, N, cone_mu):
        return impl(W, F, A, P, N, cone_mu)

    def rule(axis_size, in_batched, W, F, A, P, N, cone_mu):
        def full(v, b):
            return v if b else jnp.broadcast_to(v, (axis_size, *v.shape))

        args = jax.tree.map(full, (W, F, A, P, N, cone_mu), tuple(in_batched))
        m = null_dim if N is None else N.shape[-1]
        rows = A.shape[-2] + 3 * len(cone_index or ())
        chunk = _chunk_size(axis_size, rows * (m + 1), "ipm" if cone_index else method)
        out = chunked_vmap(impl, args, axis_size, chunk)
        return out, jax.tree.map(lambda _: True, out)

    # (a batch sharded over devices runs the chunk loop on each device's own shard)
    batched.def_vmap(functools.partial(per_shard, rule))

    @jax.custom_jvp
    def forces(W, F, A, P, N, cone_mu):
        return batched(W, F, A, P, N, cone_mu)

    @forces.defjvp
    def forces_jvp(primals, tangents):
        return jax.jvp(impl, primals, tangents)

    return forces


def _forces_impl(W, F, A, P, N, cone_mu, distance, null_dim, max_steps, tol, method, cone_index):
    dt = W.dtype
    extra = () if cone_mu is None else (cone_mu,)
    finite, W, F, A, P = _sanitize(W, F, A, P, *extra)
    user_N_ok = jnp.ones((), bool)
    if N is not None:
        N_finite = jnp.isfinite(N).all()
        finite &= N_finite
        N = jnp.where(N_finite, N, 0.0)
        # A user basis must be orthonormal and span (part of) null(W), or C does not balance F.
        tol_N = 1e3 * _default_rtol(W)
        eye = jnp.eye(N.shape[1], dtype=dt)
        user_N_ok = (
            jnp.max(jnp.abs(W @ N), initial=0.0) <= tol_N * (1.0 + jnp.max(jnp.abs(W)))
        ) & (jnp.max(jnp.abs(N.T @ N - eye), initial=0.0) <= tol_N)
    N, C_p, balance, AN, b, scale, rank = _polygon(W, F, A, P, null_dim, distance, N)
    # finite data whose C_p = -W⁺F overflows (|W⁺F| beyond the float range) is not `unbalanced`
    finite &= jnp.all(jnp.isfinite(C_p))
    m = N.shape[1]
    if cone_index is None:
        # Eq. 14: variables λ_d = (λ, d); min -d  s.t.  [scale·AN | -1] λ_d >= scale·b.
        G = jnp.concatenate([scale[:, None] * AN, -jnp.ones((AN.shape[0], 1), dt)], axis=1)
        c = jnp.zeros((m + 1,), dt).at[m].set(-1.0)
        x0 = _eq14_start(scale * b, m)
        lp = solve_lp(
            c, G, scale * b, x0=jax.lax.stop_gradient(x0), max_steps=max_steps, tol=tol,
            method=method,
        )  # fmt: skip
    else:
        cone_mu = jnp.where(finite, cone_mu, 0.0)
        lp = _cone_program(AN, b, scale, N, C_p, cone_mu, cone_index, distance, max_steps, tol)
    lam = lp.x[:m]
    code = lp.result._value
    unbounded = code == GraspResults.unbounded._value
    has_point = (code == GraspResults.successful._value) | (
        code == GraspResults.max_steps_reached._value
    )
    margins = scale * (AN @ lam - b)
    if cone_index is not None:
        cones = FrictionCones(cone_mu, cone_index, W.shape[1])
        cone_m = cones.margins(C_p + N @ lam, euclidean=distance == "euclidean")
        margins = jnp.concatenate([margins, cone_m])
    margins = jnp.where(unbounded, jnp.inf, margins)
    # At max_steps the LP's d variable may lag its rows: report the margin λ attains (eq. 13).
    d_point = jnp.where(
        code == GraspResults.max_steps_reached._value, jnp.min(margins, initial=jnp.inf), lp.x[m]
    )
    d = jnp.where(has_point, d_point, jnp.where(unbounded, jnp.inf, -jnp.inf))
    # For unbounded, lp.x is a unit ray in (λ, d); report its λ part as a unit direction.
    lam_norm = jnp.sqrt(jnp.sum(lam * lam))
    lam = jnp.where(unbounded, lam / jnp.where(lam_norm > 0, lam_norm, 1.0), lam)
    C = jnp.where(unbounded, C_p, C_p + N @ lam)
    # Result codes, most fundamental first.
    bal_tol = max(100.0 * tol, float(_default_rtol(W)) * 100.0)
    code = jnp.where(
        (code == GraspResults.successful._value) & (d < 0), GraspResults.impossible._value, code
    )
    # eq. 14 always has a feasible point: an `infeasible` LP is a numerical breakdown
    code = jnp.where(
        code == GraspResults.infeasible._value, GraspResults.ill_conditioned._value, code
    )
    if m < W.shape[1]:  # is the true null space larger than the static width?
        extra = rank < W.shape[1] - m
        code = jnp.where(extra, GraspResults.rank_deficient._value, code)
    code = jnp.where(user_N_ok, code, GraspResults.invalid_null_space._value)
    code = jnp.where(balance > bal_tol, GraspResults.unbalanced._value, code)
    code = jnp.where(finite, code, GraspResults.nonfinite._value)
    # No least-squares answer where F cannot be balanced or N is not a null-space basis.
    bad = ~finite | (balance > bal_tol) | ~user_N_ok
    zero = lambda x: jnp.where(bad, 0.0, x)  # noqa: E731
    result = result_from_code(code, GraspResults)
    sol = GraspForces(
        lam=zero(lam),
        d=jnp.where(bad, -jnp.inf, d),
        C=zero(C),
        C_p=zero(C_p),
        N=jnp.where(finite, N, 0.0),
        margins=jnp.where(bad, -jnp.inf, margins),
        result=result,
        lp=lp,
    )
    return sol


def _cone_program(AN, b, scale, N, C_p, mu, cone_index, distance, max_steps, tol):
    """Eq. 14 with exact cones, as a second-order cone program in `x = (λ, d)`: the linear rows
    `scale·(AN λ - b) - d >= 0`, then per cone `(μ c_n - d/κ, c_x, c_y) ∈ Q³` with
    `c = C_p + N λ` and κ = 1 (paper) or `1/√(1 + μ²)` (Euclidean)."""
    dt = AN.dtype
    m, r = N.shape[1], AN.shape[0]
    cones = FrictionCones(mu, cone_index, N.shape[0])
    inv_kappa = jnp.sqrt(1.0 + mu**2) if distance == "euclidean" else jnp.ones_like(mu)
    G_cone, h_cone = cones.program_rows(N, C_p, -inv_kappa)
    G_lin = jnp.concatenate([scale[:, None] * AN, -jnp.ones((r, 1), dt)], axis=1)
    G = jnp.concatenate([G_lin, G_cone])
    h = jnp.concatenate([scale * b, h_cone])
    c = jnp.zeros((m + 1,), dt).at[m].set(-1.0)
    K = Cones(r, (3,) * cones.num_cones)
    return solve_socp(c, G, h, K, max_steps=max_steps, tol=tol)


class SmoothedMargin(eqx.Module):
    """The answer of `smoothed_margin`; it unpacks as `d_T, lam_T = smoothed_margin(...)`.

    **Fields:**

    - `d`: d_T, the maximized soft minimum of the margins, shape `()`. `+inf` if `unbounded`;
      `-inf` (with zero gradients) for `nonfinite`, `unbalanced` and `invalid_temperature`.
    - `lam`: its maximizer λ_T, shape `(m,)` (0 where `d` is not finite).
    - `result`: a `kerrjax.GraspResults` code: `successful`, `unbounded`, `nonfinite` (NaN or
      inf in W, F, A, P or T), `unbalanced` (F not in the range of W), `invalid_temperature`
      (T <= 0, traced) or `max_steps_reached` (the Newton iterations did not reach a stationary
      point; d is then a lower bound of d_T).
    """

    d: Float[Array, ""]
    lam: Float[Array, " m"]
    result: GraspResults

    def __iter__(self):
        return iter((self.d, self.lam))

    def __getitem__(self, i):
        return (self.d, self.lam)[i]


def smoothed_margin(
    W: Float[ArrayLike, "6 n"],
    F: Float[ArrayLike, "6"],
    A: Float[ArrayLike, "r n"],
    P: Float[ArrayLike, " r"],
    temperature: Float[ArrayLike, ""],
    *,
    distance: Literal["paper", "euclidean"] = "paper",
    null_dim: int | None = None,
    max_steps: int = 50,
    throw: bool = False,
) -> SmoothedMargin:
    """A smooth surrogate of d* (eqs. 12–15) for gradient-based grasp design.

    `d_T = max_λ  -T log Σ_i exp(-d_i(λ) / T)`, the soft minimum of the margins of eq. 12
    maximized over λ. It is smooth in W, F, A, P and λ, satisfies `d* - T log r <= d_T <= d*`
    (r rows), and so converges to d* as `T -> 0`. The inner maximization is a smooth concave
    problem solved by damped Newton steps started at the LP's λ*; its derivative comes from
    implicit differentiation of the stationarity condition (`jaxopt.implicit_diff.custom_root`),
    not from the iterations.

    **Arguments:**

    - `W`, `F`, `A`, `P`, `distance`, `null_dim`: as in `internal_forces`.
    - `temperature`: T > 0, shape `()`, in the units of the margins.
    - `max_steps`: the number of Newton iterations.
    - `throw`: raise (after the solve) for any result other than `successful` and `unbounded`,
      as in `internal_forces`.

    **Returns:**

    A `SmoothedMargin` `(d, lam, result)`; it unpacks as `(d_T, λ_T)`. Its `result`:
    `successful`; `unbounded` (the LP is unbounded, the soft minimum has no maximizer: `d` is
    `+inf`); `max_steps_reached` (the Newton iteration is not stationary after `max_steps`,
    e.g. `max_steps=0`: `d` is the soft minimum at the LP's λ*); `rank_deficient` (W has a
    larger null space than `null_dim`: `d` is over the narrower λ-space); `unbalanced`,
    `invalid_temperature` and `nonfinite` (`d = -inf`, λ = 0).

    **Raises:**

    `ValueError` at trace time for a wrong shape, a `max_steps` that is not an integer >= 0, or a
    concrete temperature that is not positive and finite (a traced one gives
    `invalid_temperature`).
    """
    _check_distance(distance)
    W, F, A, P = _check_inputs(W, F, A, P)
    T = as_dtype(temperature, W.dtype)
    require_shape("temperature", T, ())
    if not is_traced(T) and not (np.isfinite(T) and float(T) > 0):
        raise ValueError(f"`temperature` must be a positive finite number, got {float(T)}")
    null_dim = _static_null_dim(W, null_dim)
    max_steps = check_steps(max_steps)
    return _smoothed_margin(W, F, A, P, T, distance, null_dim, max_steps, bool(throw))


# Jitted so that eager (notebook) calls reuse one compilation per shape; under an outer
# jit/vmap/grad it inlines.
@functools.partial(jax.jit, static_argnums=(5, 6, 7, 8))
def _smoothed_margin(W, F, A, P, T, distance, null_dim, max_steps, throw):
    finite, W, F, A, P = _sanitize(W, F, A, P, T)
    T_ok = T > 0
    T = jnp.where(finite & T_ok, T, 1.0)
    N, C_p, balance, AN, b, scale, rank = _polygon(W, F, A, P, null_dim, distance)
    G, h = scale[:, None] * AN, scale * b
    m = N.shape[1]
    # Start at the LP's λ* (eq. 14 in this very basis N), solved from the same polygon: a
    # second factorization of W (as internal_forces would do) is not only wasted work, two
    # independent batched LAPACK calls can deadlock jaxlib's CPU thread pool on small machines.
    G_lp = jax.lax.stop_gradient(jnp.concatenate([G, -jnp.ones((G.shape[0], 1), G.dtype)], 1))
    h_lp = jax.lax.stop_gradient(h)
    c_lp = jnp.zeros((m + 1,), G.dtype).at[m].set(-1.0)
    x0 = _eq14_start(h_lp, m)
    start = solve_lp(c_lp, G_lp, h_lp, x0=x0, method="active_set")
    unbounded = start.result == GraspResults.unbounded
    lam0 = jnp.where(unbounded, 0.0, start.x[:m])

    def softmin(lam, G, h, T):
        return -T * jax.nn.logsumexp(-(G @ lam - h) / T)

    grad_fn = jax.grad(softmin)  # its root in λ is the optimality condition

    @custom_root(grad_fn, solve=lambda matvec, rhs: _dense_solve(matvec, rhs, m))
    def argmax(lam_init, G, h, T):
        def step(_, lam):
            g = grad_fn(lam, G, h, T)
            H = jax.hessian(softmin)(lam, G, h, T)
            reg = 1e-12 + 1e-9 * jnp.max(jnp.abs(jnp.diag(H)), initial=0.0)
            H = H - reg * jnp.eye(m, dtype=H.dtype)
            delta = -jnp.linalg.solve(H, g) if m else g
            f0 = softmin(lam, G, h, T)
            # Backtracking on the concave objective, in a fixed number of halvings.
            ts = 0.5 ** jnp.arange(12, dtype=lam.dtype)
            vals = jax.vmap(lambda t: softmin(lam + t * delta, G, h, T))(ts)
            best = jnp.argmax(vals)
            return jnp.where(vals[best] > f0, lam + ts[best] * delta, lam)

        return jax.lax.fori_loop(0, max_steps, step, lam_init)

    lam_T = argmax(lam0, G, h, T)
    d_T = softmin(lam_T, G, h, T)
    # Stationary? The gradient of the soft minimum is a convex combination of the rows of G.
    g_norm = jnp.max(jnp.abs(jax.lax.stop_gradient(grad_fn(lam_T, G, h, T))), initial=0.0)
    g_tol = 1e3 * jnp.finfo(G.dtype).eps ** 0.5 * (1.0 + jnp.max(jnp.abs(G), initial=0.0))
    code = jnp.where(
        g_norm <= g_tol, GraspResults.successful._value, GraspResults.max_steps_reached._value
    )
    code = jnp.where(unbounded, GraspResults.unbounded._value, code)
    if m < W.shape[1]:  # is the true null space larger than the static width?
        code = jnp.where(rank < W.shape[1] - m, GraspResults.rank_deficient._value, code)
    bal_tol = float(_default_rtol(W)) * 100.0
    code = jnp.where(balance > bal_tol, GraspResults.unbalanced._value, code)
    code = jnp.where(T_ok, code, GraspResults.invalid_temperature._value)
    code = jnp.where(finite, code, GraspResults.nonfinite._value)
    bad = ~finite | ~T_ok | (balance > bal_tol)
    d = jnp.where(bad, -jnp.inf, jnp.where(unbounded, jnp.inf, d_T))
    result = result_from_code(code, GraspResults)
    sol = SmoothedMargin(d=d, lam=jnp.where(bad | unbounded, 0.0, lam_T), result=result)
    if throw:
        sol = raise_if(
            result, sol, (result != GraspResults.successful) & (result != GraspResults.unbounded)
        )
    return sol


def _dense_solve(matvec, rhs, m):
    """Solve `matvec(x) = rhs` by materializing the (m, m) matrix (m is small)."""
    if m == 0:
        return rhs
    M = jax.vmap(matvec, in_axes=1, out_axes=1)(jnp.eye(m, dtype=rhs.dtype))
    return jnp.linalg.solve(M, rhs)
