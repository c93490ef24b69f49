"""A jittable, batchable, differentiable second-order cone program solver (exact friction cones).

Problem: `min cᵀx  subject to  G x - h ∈ K,  A x = b`, x free, with K a product of nonnegative
rows and second-order cones (`kerrjax.Cones`). Dual: `max hᵀz + bᵀy  s.t.  Gᵀz + Aᵀy = c,
z ∈ K` (K is self-dual).

The method is that of ECOS and Clarabel: a primal–dual interior-point method on the homogeneous
self-dual embedding (Ye, Todd & Mizuno 1994), with Nesterov–Todd scaling of the cone
(`kerrjax._grasp.cone_algebra`) and Mehrotra's predictor–corrector, inside a bounded
`lax.while_loop`. It finds an optimum when one exists and otherwise a certificate of primal
infeasibility (a z ∈ K with `Gᵀz + Aᵀy = 0`, `hᵀz + bᵀy > 0`) or of unboundedness (an x with
`G x ∈ K`, `A x = 0`, `cᵀx < 0`). It is the LP solver's interior-point method
(`kerrjax._grasp.lp`) with each diagonal `z/s` replaced by the block `W⁻²` of the cone's scaling:
the Newton systems reduce to normal equations `Gᵀ W⁻² G` (plus a Schur complement for equality
rows), factored by the unrolled Cholesky of `kerrjax._core.linalg`, batch-last under `vmap`.

Derivatives come from the implicit function theorem on the optimality conditions at the
returned point (see `solve_socp`).
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp

from .._core.linalg import max_diagonal, spd_solver
from .._core.results import raise_if, result_from_code
from .._core.sharding import per_shard
from .._core.types import Array, ArrayLike, Float
from .._core.validation import is_traced
from . import cone_algebra as ca
from .cone_algebra import Cones
from .lp import (
    _S_SHIFT,
    _dot,
    _mtv,
    _mv,
    _norm,
    check_program,
    check_steps,
    check_tol,
    equilibrate,
    hsde_code,
    hsde_evaluate,
    map_back,
    map_batch_last,
    optimal_value,
    reduced_kkt_solve,
    zero_tangents,
)
from .results import GraspResults

__all__ = ["Cones", "SOCPSolution", "solve_socp"]

_OK = GraspResults.successful._value
_INFEAS = GraspResults.infeasible._value
_UNBND = GraspResults.unbounded._value
_MAXS = GraspResults.max_steps_reached._value
_NONF = GraspResults.nonfinite._value

# A step shorter than this (as a fraction of the way to the cone boundary) ends the iteration,
# and the point is accepted at tolerances this many times looser (ECOS's "inaccurate" optimum).
_MIN_STEP = 1e-8
_LOOSE = 1e3

# Target LP-data entries per chunk of a vmapped batch (as the LP's interior-point method).
_CHUNK_ENTRIES = 2**16


class SOCPSolution(eqx.Module):
    """The answer of `solve_socp`.

    **Fields:**

    - `x`: the minimizer, shape `(n,)`. For `unbounded` a unit improving ray (`cᵀx < 0`,
      `G x ∈ K`, `A x = 0`); for `infeasible` and `nonfinite` zero.
    - `s`: the slack `G x - h ∈ K` at the returned point, shape `(m,)` (strictly inside K,
      as the interior-point method leaves it; zero unless `successful`/`max_steps_reached`).
    - `z`: the cone multipliers, shape `(m,)` (`z ∈ K`, `c = Gᵀz + Aᵀy`); for `infeasible`
      a unit certificate (`Gᵀz + Aᵀy = 0`, `hᵀz + bᵀy > 0`).
    - `y`: the multipliers of `A x = b`, shape `(p,)`.
    - `value`: `cᵀx` at the optimum, shape `()`; `-inf` if unbounded, `+inf` if infeasible or
      nonfinite. Never NaN.
    - `result`: a `kerrjax.GraspResults` code.
    - `stats`: `num_steps`, the relative duality `gap`, the relative `primal_residual` and
      `dual_residual` at the returned point.
    """

    x: Float[Array, " n"]
    s: Float[Array, " m"]
    z: Float[Array, " m"]
    y: Float[Array, " p"]
    value: Float[Array, ""]
    result: GraspResults
    stats: dict[str, Array]


class _State(eqx.Module):
    x: Array
    y: Array
    z: Array
    s: Array
    tau: Array
    kappa: Array
    step: Array
    code: Array
    done: Array
    gap: Array
    pres: Array
    dres: Array


def _ipm(K: Cones, c, G, h, A, b, max_steps: int, tol: float) -> _State:
    """The interior-point loop on block-equilibrated, batch-last data.

    Shapes: c (n, B), G (m, n, B), h (m, B), A (p, n, B), b (p, B). Internally the CVXOPT sign
    convention `Gc x + s = hc`, `Gc = -G`, `hc = -h`. Each iteration evaluates the current point
    from its residuals, then steps; elements that have finished are frozen.
    """
    n, p, B = c.shape[0], A.shape[0], c.shape[-1]
    dt = c.dtype
    eps = jnp.finfo(dt).eps
    Gc, hc = -G, -h
    nh, nb, nc = (1.0 + _norm(v) for v in (hc, b, c))
    e = ca.identity(K, B, dt)

    def body(st: _State) -> _State:
        x, y, z, s, tau, kappa = st.x, st.y, st.z, st.s, st.tau, st.kappa
        ev = hsde_evaluate((c, Gc, hc, A, b), (x, y, z, s, tau, kappa), (nh, nb, nc))
        rx, ry, rz, rt, sz, pres, dres, gap = (
            ev.rx, ev.ry, ev.rz, ev.rt, ev.sz, ev.pres, ev.dres, ev.gap
        )  # fmt: skip
        code = hsde_code(ev, tol)
        code = jnp.where((code == -1) & (st.step >= max_steps), _MAXS, code)
        # (the same tests with tolerances 1000 times looser, for a point the method cannot
        # improve any more: see `stalled` below)
        late = hsde_code(ev, _LOOSE * tol)
        late = jnp.where(late == -1, _MAXS, late)

        # Nesterov–Todd scaling: W z = W⁻¹ s = λ. Normal equations H = (W⁻¹Gc)ᵀ(W⁻¹Gc).
        scaling = ca.nt_scaling(K, s, z)
        lam = ca.scale(K, scaling, z)
        # (Gt = W⁻¹Gc carries the scaling: near the optimum W⁻² is badly conditioned on cones
        # where s and z both approach the boundary; H is factored with a small diagonal shift.)
        Gt = ca.unscale(K, scaling, Gc)  # (m, n, B)
        H = jnp.einsum("rib,rjb->ijb", Gt, Gt)
        shift = eps * 10.0 * (1.0 + max_diagonal(H))
        H_solve = spd_solver(H, shift)

        if p:
            HiAt = H_solve(jnp.swapaxes(A, 0, 1))  # (n, p, B)
            S = jnp.einsum("pnb,nqb->pqb", A, HiAt)
            sshift = _S_SHIFT(eps) * (1.0 + max_diagonal(S))
            S_solve = spd_solver(S, sshift)

            def solve_xy(g, r2):
                Hg = H_solve(g)
                dy = S_solve(_mv(A, Hg) + r2)
                return Hg - _mv(HiAt, dy), dy

        else:

            def solve_xy(g, r2):
                return H_solve(g), jnp.zeros((0, B), dt)

        # The Newton systems [0 Aᵀ Gcᵀ; A 0 0; Gc 0 -W²] (dx, dy, dz) = (r1, -r2, -r3), solved in
        # the scaled variable dz̃ = W dz (with r̃3 = W⁻¹ r3), so that W and W⁻¹ are never applied
        # one after the other (their product loses accuracy on a nearly degenerate cone):
        # H dx = r1 - Aᵀdy - Gtᵀ r̃3, dz̃ = Gt dx + r̃3; one step of iterative refinement.
        def solve_once(r1, r2, r3t):
            dx, dy = solve_xy(r1 - _mtv(Gt, r3t), r2)
            return dx, dy, _mv(Gt, dx) + r3t

        def solve_K(r1, r2, r3t):
            dx, dy, dzt = solve_once(r1, r2, r3t)
            e1 = r1 - _mtv(A, dy) - _mtv(Gt, dzt)
            e2 = -r2 - _mv(A, dx)
            e3 = -r3t - _mv(Gt, dx) + dzt
            cx, cy, cz = solve_once(e1, -e2, -e3)
            return dx + cx, dy + cy, dzt + cz

        hct = ca.unscale(K, scaling, hc)
        rzt = ca.unscale(K, scaling, rz)
        dxv, dyv, dztv = solve_K(c, b, hct)
        den = _dot(c, dxv) + _dot(b, dyv) + _dot(hct, dztv) + kappa / tau
        mu = (sz + tau * kappa) / (K.degree + 1)

        def direction(sigma, xi, xi_k):
            # Linearized complementarity in the scaled space: λ ∘ (W⁻¹ds + W dz) = xi.
            f = 1.0 - sigma
            u = ca.jordan_divide(K, lam, xi)  # W⁻¹ds + W dz
            dxq, dyq, dztq = solve_K(-f * rx, -f * ry, -f * rzt + u)
            q4 = -f * rt + xi_k / tau
            dtau = (q4 + _dot(c, dxq) + _dot(b, dyq) + _dot(hct, dztq)) / den
            dx, dy, dzt = dxq - dtau * dxv, dyq - dtau * dyv, dztq - dtau * dztv
            dz = ca.unscale(K, scaling, dzt)
            # ds from the linearized primal equation -Gc dx + hc dτ - ds = -f rz, which keeps
            # the primal residual exact (W(u - dz̃) equals it in exact arithmetic only)
            ds = f * rz - _mv(Gc, dx) + hc * dtau
            dkappa = (xi_k - kappa * dtau) / tau
            return dx, dy, dz, ds, dtau, dkappa, dzt

        def step_length(ds, dzt, dtau, dkappa):
            # In the scaled space, from λ (= W⁻¹s = W z, well inside the cone) along W⁻¹ds and
            # W dz: the same α in exact arithmetic as from s and z, but accurate where s or z
            # is close to a cone's boundary (there the quadratic's coefficients cancel).
            dst = ca.unscale(K, scaling, ds)
            a = jnp.minimum(ca.max_step(K, lam, dst), ca.max_step(K, lam, dzt))
            tk = jnp.stack([tau, kappa])
            dtk = jnp.stack([dtau, dkappa])
            ratio = jnp.where(dtk < 0, -tk / jnp.where(dtk < 0, dtk, -1.0), jnp.inf)
            return jnp.minimum(a, jnp.min(ratio, axis=0))

        # Predictor (affine scaling), then corrector (centering + second-order term).
        lam_sq = ca.jordan_product(K, lam, lam)
        _, _, _, ds_a, dtau_a, dkappa_a, za = direction(0.0, -lam_sq, -tau * kappa)
        sigma = (1.0 - step_length(ds_a, za, dtau_a, dkappa_a)) ** 3
        sa = ca.unscale(K, scaling, ds_a)
        xi = -lam_sq + sigma * mu * e - ca.jordan_product(K, sa, za)
        xi_k = -tau * kappa + sigma * mu - dtau_a * dkappa_a
        dx, dy, dz, ds, dtau, dkappa, dzt = direction(sigma, xi, xi_k)
        alpha_max = step_length(ds, dzt, dtau, dkappa)
        alpha = 0.99 * alpha_max
        stepped = _State(
            x + alpha * dx,
            y + alpha * dy,
            z + alpha * dz,
            s + alpha * ds,
            tau + alpha * dtau,
            kappa + alpha * dkappa,
            st.step + 1,
            code,
            st.done,
            gap,
            pres,
            dres,
        )
        # A step that left the finite numbers (a breakdown of the Newton solve) is not taken:
        # the current point is returned as not converged.
        broke = ~functools.reduce(
            jnp.logical_and,
            [jnp.isfinite(v).all(0) for v in (stepped.x, stepped.y, stepped.z, stepped.s)],
        ) | ~jnp.isfinite(stepped.tau * stepped.kappa)
        # So is a step of (almost) zero length: rounding has put an iterate on a cone's boundary
        # (s and z both within ~1e-10 of it on a cone whose multiplier and slack are both
        # nonzero), where the method can make no more progress. The point is then accepted at
        # the looser tolerances, as ECOS and Clarabel do ("reduced accuracy"), else reported
        # as not converged.
        stalled = broke | ~(alpha_max > _MIN_STEP)
        code = jnp.where((code == -1) & stalled, late, code)
        stop = st.done | (code != -1)
        held = _State(x, y, z, s, tau, kappa, st.step, code, stop, gap, pres, dres)
        held = jax.tree.map(lambda a, b: jnp.where(st.done, a, b), st, held)
        return jax.tree.map(lambda a, b: jnp.where(stop, a, b), held, stepped)

    ones = jnp.ones((B,), dt)
    st0 = _State(
        jnp.zeros((n, B), dt),
        jnp.zeros((p, B), dt),
        e,
        e,
        ones,
        ones,
        jnp.zeros((B,), jnp.int32),
        jnp.full((B,), -1, jnp.int32),
        jnp.zeros((B,), bool),
        jnp.full((B,), jnp.inf, dt),
        jnp.full((B,), jnp.inf, dt),
        jnp.full((B,), jnp.inf, dt),
    )
    return jax.lax.while_loop(lambda st: ~jnp.all(st.done), body, st0)


def _block_rows(K: Cones):
    """For `equilibrate`'s `row_groups`: each second-order cone's rows get one factor (the
    smallest of theirs), so that scaling maps the cone onto itself; linear rows keep theirs."""

    def group(r):  # (m, B) -> (m, B)
        parts = [r[: K.linear]]
        for start, q in K.blocks():
            parts.append(jnp.broadcast_to(jnp.min(r[start : start + q], axis=0), (q, r.shape[-1])))
        return jnp.concatenate(parts, axis=0)

    return group


def _solve_batch(K: Cones, data, max_steps, tol):
    """Equilibrate (as `solve_lp`, one factor per cone), run the interior-point method, map
    back (batch-last); `data = (c, G, h, A, b)`. Returns `(x, s, z, y, code, stats)`."""
    c, G, h, A, b = data
    finite = jnp.ones(c.shape[-1:], bool)
    for v in (c, G, h, A, b):
        if v.size:
            finite &= jnp.isfinite(v).reshape(-1, v.shape[-1]).all(0)
    c0, G0, h0, A0, b0 = (jnp.where(finite, v, 0.0) for v in (c, G, h, A, b))
    (cs, Gs, hs, As, bs), (d, r_G, r_A, sb, sc) = equilibrate(
        c0, G0, h0, A0, b0, row_groups=_block_rows(K)
    )
    st = _ipm(K, cs, Gs, hs, As, bs, max_steps, tol)
    code = jnp.where(finite, st.code, _NONF)
    ok = (code == _OK) | (code == _MAXS)
    # (τ only for a point: a certificate or a ray keeps its scale, τ may be ~0 there)
    safe_tau = jnp.where(ok & (st.tau > 0), st.tau, 1.0)
    x, z, y = map_back(
        (d, r_G, r_A, sb, sc), code, st.x / safe_tau, st.z / safe_tau, -st.y / safe_tau
    )
    s = jnp.where(ok, sb * st.s / r_G / safe_tau, 0.0)
    s = jnp.where(jnp.isfinite(s), s, 0.0)
    stats = dict(num_steps=st.step, gap=st.gap, primal_residual=st.pres, dual_residual=st.dres)
    return x, s, z, y, code, stats


@functools.cache
def _raw_solver(K: Cones, max_steps: int, tol: float):
    """The un-differentiated solve of one SOCP, with a batching rule into the batch-last
    kernel (chunked, per device for a sharded batch, as the LP's)."""

    @jax.custom_batching.custom_vmap
    def solve(c, G, h, A, b):
        args = tuple(v[..., None] for v in (c, G, h, A, b))
        out = _solve_batch(K, args, max_steps, tol)
        return jax.tree.map(lambda v: v[..., 0], out)

    def solve_vmap(axis_size, in_batched, c, G, h, A, b):
        chunk = max(32, min(axis_size, _CHUNK_ENTRIES // max(G.shape[-2] * G.shape[-1], 1)))
        out = map_batch_last(
            lambda data: _solve_batch(K, data, max_steps, tol),
            (c, G, h, A, b),
            in_batched,
            axis_size,
            chunk,
        )
        return out, jax.tree.map(lambda _: True, out)

    solve.def_vmap(functools.partial(per_shard, solve_vmap))
    return solve


@functools.partial(jax.custom_jvp, nondiff_argnums=(5, 6, 7))
def _solve(c, G, h, A, b, K, max_steps, tol):
    return _raw_solver(K, max_steps, tol)(c, G, h, A, b)


@_solve.defjvp
def _solve_jvp(K, max_steps, tol, primals, tangents):
    c, G, h, A, b = primals
    dc, dG, dh, dA, db = tangents
    x, s, z, y, code, stats = _solve(c, G, h, A, b, K, max_steps, tol)
    c, G, h, A, b = (jnp.where(jnp.isfinite(v), v, 0.0) for v in (c, G, h, A, b))
    m = G.shape[0]
    dt = c.dtype
    ok = code == _OK
    # Linearized optimality conditions (c = Gᵀz + Aᵀy, s = G x - h ∈ K, A x = b, s ∘ z = 0),
    # with the complementarity linearized as on the central path's limit, W⁻¹ds + W dz = 0
    # (W the Nesterov–Todd scaling of the returned s, z; for a linear row W⁻² = z/s as in the
    # LP's derivative): dz = -W⁻²(G dx + dG x - dh). What remains are normal equations in dx
    # with H = Gᵀ W⁻² G, the structure of the interior-point steps.
    e = ca.identity(K, 1, dt)[:, 0]
    s_safe = jnp.where(ok, s, e)
    z_safe = jnp.where(ok, z, e)
    scaling = ca.nt_scaling(K, s_safe[:, None], z_safe[:, None])

    def w2inv(v):  # v (m, ...) -> W⁻² v
        v1 = v.reshape(m, -1, 1)
        out = ca.unscale(K, scaling, ca.unscale(K, scaling, v1))
        return out.reshape(v.shape)

    r2 = dG @ x - dh
    dxs, dnu = reduced_kkt_solve(G, w2inv(G), A, dc - dG.T @ z - dA.T @ y, r2, db - dA @ x)
    dss = G @ dxs + r2
    dx = jnp.where(ok, dxs, 0.0)
    ds = jnp.where(ok, dss, 0.0)
    dz = jnp.where(ok, -w2inv(dss), 0.0)
    dy = jnp.where(ok, dnu, 0.0)
    dcode, zero_stats = zero_tangents(code, stats)
    return (x, s, z, y, code, stats), (dx, ds, dz, dy, dcode, zero_stats)


def solve_socp(
    c: Float[ArrayLike, " n"],
    G: Float[ArrayLike, "m n"],
    h: Float[ArrayLike, " m"],
    cones: Cones,
    A: Float[ArrayLike, "p n"] | None = None,
    b: Float[ArrayLike, " p"] | None = None,
    *,
    max_steps: int = 100,
    tol: float | None = None,
    throw: bool = False,
) -> SOCPSolution:
    """Solve the second-order cone program `min cᵀx  s.t.  G x - h ∈ K,  A x = b` (x free).

    K is `cones`: `cones.linear` rows with `(G x - h)_i >= 0`, then one second-order cone
    `‖u‖ <= t` per entry of `cones.second_order`, over the next rows `(t, u)`. With only linear
    rows this is `kerrjax.solve_lp`'s problem. The solver of the exact-cone margin
    (`internal_forces(..., cones=...)`), usable on its own.

    **Arguments:**

    - `c`: the objective, shape `(n,)`.
    - `G`, `h`: the cone rows, shapes `(m, n)` and `(m,)`, `m = cones.size`.
    - `cones`: a `kerrjax.Cones` (static).
    - `A`, `b`: optional equality rows, shapes `(p, n)` and `(p,)`; both or neither.
    - `max_steps`: the iteration bound of the `lax.while_loop` (static).
    - `tol`: the relative tolerance on primal and dual residuals and the duality gap (default
      1e-10 in float64, 2e-5 in float32; certificates use `100 * tol`).
    - `throw`: raise (after the solve, via `equinox.error_if`) if the result is not
      `successful`. Default `False`: read `result` instead.

    **Returns:**

    An `SOCPSolution`. Its `result`: `successful`, `infeasible` (with a certificate in z, y),
    `unbounded` (with an improving ray in x), `nonfinite` (NaN or inf in the data) or
    `max_steps_reached`.

    **Raises:**

    `ValueError` at trace time for a wrong shape (G must have `cones.size` rows), `A` without
    `b` (or `b` without `A`), `cones` that is not a `kerrjax.Cones`, a `max_steps` that is not
    an integer >= 0 or a `tol` outside (0, 1e-2].

    **Batching:**

    Write for one problem and `jax.vmap`: the batch runs through the batch-last kernel in chunks
    (per device for a batch sharded over devices); each element stops when it converges.

    **Derivatives:**

    `jax.jvp`/`jax.grad` with respect to c, G, h, A, b come from the implicit function theorem on
    the optimality conditions at the returned point (complementarity linearized in the
    Nesterov–Todd scaling of the final iterate, which becomes exact as the gap closes), not from
    the loop. They are exact at a non-degenerate optimum (unique primal and dual solutions,
    strict complementarity, every cone's s or z nonzero); finite elsewhere. For results other
    than `successful` the tangents are zero.
    """
    if not isinstance(cones, Cones):
        raise ValueError(f"`cones` must be a kerrjax.Cones, got {type(cones).__name__}")
    c, G, h, A, b = check_program(c, G, h, A, b, rows=cones.size)
    tol = check_tol(tol, c.dtype)
    max_steps = check_steps(max_steps)
    traced = any(is_traced(v) for v in (c, G, h, A, b))
    solve = _solve_socp if traced else _solve_socp_jit
    return solve(c, G, h, A, b, cones, int(max_steps), tol, bool(throw))


def _solve_socp(c, G, h, A, b, cones, max_steps, tol, throw) -> SOCPSolution:
    x, s, z, y, code, stats = _solve(c, G, h, A, b, cones, max_steps, tol)
    value = optimal_value(c, x, code)
    result = result_from_code(code, GraspResults)
    sol = SOCPSolution(x=x, s=s, z=z, y=y, value=value, result=result, stats=stats)
    if throw:
        sol = raise_if(result, sol, result != GraspResults.successful)
    return sol


# The whole solve compiled once per shape for eager calls; under a trace `_solve_socp` is
# called as it is (see `kerrjax._grasp.lp._solve_lp_jit`).
_solve_socp_jit = jax.jit(_solve_socp, static_argnums=(5, 6, 7, 8))
