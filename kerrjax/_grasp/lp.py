"""A jittable, batchable, differentiable dense LP solver (for eqs. 14–15).

Problem: `min cᵀx  subject to  G x >= h,  A x = b`, x free.

Two methods. The active-set method (the default) is a batch-last primal simplex started from a
feasible `x0` (`kerrjax._grasp.active_set`). The interior-point method is a primal–dual method on
the homogeneous self-dual embedding (Ye, Todd & Mizuno 1994; the variant of CVXOPT/ECOS) with
Mehrotra's predictor–corrector, inside a bounded `lax.while_loop`: it finds an optimum when one
exists and otherwise a Farkas certificate of infeasibility or an improving ray, so both are
detected, not guessed. Each Newton system is reduced to normal equations `Gᵀ (Z/S) G` (plus a
Schur complement for equality rows), factored by the unrolled Cholesky of `kerrjax._core.linalg`.

Derivatives come from the implicit function theorem on the optimality (KKT) conditions, not from
the loop: see `solve_lp`.
"""

import functools
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.linalg import max_diagonal, spd_solver
from .._core.results import raise_if, result_from_code
from .._core.sharding import per_shard
from .._core.types import Array, ArrayLike, Float
from .._core.validation import as_dtype, float_dtype, is_traced, require_shape
from .active_set import FAILED as _AS_FAILED
from .active_set import OPTIMAL as _AS_OPTIMAL
from .active_set import active_set_kernel
from .results import GraspResults

__all__ = ["LPSolution", "solve_lp"]

_OK = GraspResults.successful._value
_INFEAS = GraspResults.infeasible._value
_UNBND = GraspResults.unbounded._value
_MAXS = GraspResults.max_steps_reached._value
_NONF = GraspResults.nonfinite._value


class LPSolution(eqx.Module):
    """The answer of `solve_lp`.

    **Fields:**

    - `x`: the minimizer, shape `(n,)`. For `unbounded` a unit improving ray (`cᵀx < 0`,
      `G x >= 0`, `A x = 0`); for `infeasible` and `nonfinite` zero.
    - `z`: the multipliers of `G x >= h`, shape `(m,)` (`z >= 0`, `c = Gᵀz + Aᵀy`); for
      `infeasible` a unit Farkas certificate (`Gᵀz + Aᵀy = 0`, `hᵀz + bᵀy > 0`).
    - `y`: the multipliers of `A x = b`, shape `(p,)`.
    - `value`: `cᵀx` at the optimum, shape `()`; `-inf` if unbounded, `+inf` if infeasible or
      nonfinite. Never NaN.
    - `result`: a `kerrjax.GraspResults` code.
    - `stats`: `num_steps`, the relative duality `gap`, the relative `primal_residual` and
      `dual_residual` at the returned point.
    """

    x: Float[Array, " n"]
    z: Float[Array, " m"]
    y: Float[Array, " p"]
    value: Float[Array, ""]
    result: GraspResults
    stats: dict[str, Array]


def check_method(method) -> None:
    """`ValueError` unless `method` names one of the two LP methods."""
    if method not in ("active_set", "ipm"):
        raise ValueError(f"`method` must be 'active_set' or 'ipm', got {method!r}")


def _default_tol(dtype) -> float:
    return 1e-10 if jnp.finfo(dtype).bits >= 64 else 2e-5


def check_steps(max_steps, name: str = "max_steps") -> int:
    """`max_steps` as a Python int; `ValueError` unless it is an integer >= 0."""
    ok = isinstance(max_steps, (int, np.integer)) and not isinstance(max_steps, (bool, np.bool_))
    if not ok or int(max_steps) < 0:
        raise ValueError(f"`{name}` must be an integer >= 0, got {max_steps!r}")
    return int(max_steps)


def check_tol(tol, dtype, name: str = "tol") -> float:
    """The solver tolerance: the dtype's default for `None`, else `tol` as a float, with a
    `ValueError` unless `0 < tol <= 1e-2` (a relative tolerance; a larger one would let the
    solvers report a wrong optimum as successful)."""
    if tol is None:
        return _default_tol(dtype)
    t = float(tol)
    if not (np.isfinite(t) and 0.0 < t <= 1e-2):
        raise ValueError(f"`{name}` must be a number in (0, 1e-2], got {tol!r}")
    return t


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


# Batch-last linear algebra: every array carries a trailing batch axis of size B, so that each
# scalar operation of the small dense algebra is one contiguous vector operation over the batch.
# XLA:CPU reduces over a non-minor axis slowly, so small contractions are unrolled into sums of
# elementwise products (which XLA fuses); large ones use einsum.
_UNROLL = 64


def _mv(M, v):  # (r, c, B), (c, B) -> (r, B)
    if M.shape[1] > _UNROLL or M.shape[1] == 0:
        return jnp.einsum("rcb,cb->rb", M, v)
    return functools.reduce(jnp.add, [M[:, j] * v[j] for j in range(M.shape[1])])


def _mtv(M, v):  # (r, c, B), (r, B) -> (c, B)
    if M.shape[0] > _UNROLL or M.shape[0] == 0:
        return jnp.einsum("rcb,rb->cb", M, v)
    return functools.reduce(jnp.add, [M[i] * v[i] for i in range(M.shape[0])])


# Per-LP scalars (shape (B,)) come from real reduce ops, not unrolled sums: XLA does not fuse (and
# so recompute) a reduce into its consumers, whereas an unrolled sum would be recomputed once per
# row of every (m, B) consumer.
def _dot(u, v):  # (k, B), (k, B) -> (B,)
    return jnp.sum(u * v, axis=0)


def _norm(v):
    return jnp.sqrt(jnp.sum(v * v, axis=0))


def _gram(M, d):
    """`Mᵀ diag(d) M` for M (r, c, B), d (r, B), shape (c, c, B).

    An einsum (a dot, whose result XLA materializes): the unrolled factorization reads each entry
    many times, and an elementwise-fused gram would be recomputed inside every reader.
    """
    return jnp.einsum("rib,rjb->ijb", M, d[:, None] * M)


class HSDEPoint(eqx.Module):
    """The residuals and termination measures of a point of the homogeneous self-dual embedding
    (batch-last, `(…, B)`), shared by the LP's and the SOCP's interior-point methods."""

    rx: Array
    ry: Array
    rz: Array
    rt: Array
    sz: Array
    pres: Array
    dres: Array
    gap: Array
    hzby: Array
    cx: Array
    pinf_res: Array
    dinf_res: Array


def hsde_evaluate(data, point, norms) -> HSDEPoint:
    """Residuals of the embedding at `point = (x, y, z, s, tau, kappa)` for
    `data = (c, Gc, hc, A, b)` in the CVXOPT convention `Gc x + s = hc`, with `norms =
    (1 + ‖hc‖, 1 + ‖b‖, 1 + ‖c‖)`: the Newton step's right-hand sides and the relative primal
    and dual residuals, the duality gap and the certificates' residuals."""
    c, Gc, hc, A, b = data
    x, y, z, s, tau, kappa = point
    nh, nb, nc = norms
    Aty, Gtz = _mtv(A, y), _mtv(Gc, z)
    Ax, Gx = _mv(A, x), _mv(Gc, x)
    cx, by, hz_ = _dot(c, x), _dot(b, y), _dot(hc, z)
    rz = -Gx + hc * tau - s
    ry = -Ax + b * tau
    rx = Aty + Gtz + c * tau
    sz = _dot(s, z)
    pcost, dcost = cx / tau, -(hz_ + by) / tau
    return HSDEPoint(
        rx=rx,
        ry=ry,
        rz=rz,
        rt=-cx - by - hz_ - kappa,
        sz=sz,
        pres=jnp.maximum(_norm(rz) / nh, _norm(ry) / nb) / tau,
        dres=_norm(rx) / nc / tau,
        gap=jnp.minimum(
            jnp.abs(sz) / tau**2 / (1.0 + jnp.minimum(jnp.abs(pcost), jnp.abs(dcost))),
            jnp.abs(pcost - dcost) / (1.0 + jnp.abs(pcost)),
        ),
        hzby=hz_ + by,
        cx=cx,
        pinf_res=_norm(Aty + Gtz) / nc,
        dinf_res=jnp.maximum(_norm(Gx + s) / nh, _norm(Ax) / nb),
    )


def hsde_code(ev: HSDEPoint, tol):
    """The termination code of an evaluated point at tolerance `tol`: optimal, a certificate of
    infeasibility or unboundedness (at `100 tol`), nonfinite, or -1 (go on)."""
    feas_tol = 10.0 * tol
    tol_inf = 100.0 * tol
    # Converged; or (degenerate problems, where the normal equations limit the attainable dual
    # residual) the gap is far below tol, the primal residual within 10 tol and the dual
    # residual within 1000 tol: more steps would not help.
    optimal = ((ev.pres < tol) & (ev.dres < tol) & (ev.gap < tol)) | (
        (ev.pres < feas_tol) & (ev.dres < 100 * feas_tol) & (ev.gap < 1e-2 * tol)
    )
    pinf = (ev.hzby < 0) & (ev.pinf_res < -ev.hzby * tol_inf)
    dinf = (ev.cx < 0) & (ev.dinf_res < -ev.cx * tol_inf)
    finite = (
        jnp.isfinite(ev.pres) & jnp.isfinite(ev.dres) & jnp.isfinite(ev.gap) & jnp.isfinite(ev.sz)
    )
    code = jnp.where(optimal, _OK, jnp.where(pinf, _INFEAS, jnp.where(dinf, _UNBND, -1)))
    return jnp.where(finite, code, _NONF)


def _ipm(c, G, h, A, b, x0, max_steps: int, tol: float, warm: bool) -> _State:
    """The interior-point loop on equilibrated, batch-last data.

    Shapes: c (n, B), G (m, n, B), h (m, B), A (p, n, B), b (p, B). Internally uses the CVXOPT
    sign convention `Gc x + s = hc` with `Gc = -G`, `hc = -h`. Each iteration first
    evaluates the current point from its residuals (which the Newton step needs anyway), then
    steps; elements that have finished are frozen while the others iterate.
    """
    m, p, B = G.shape[0], A.shape[0], c.shape[-1]
    dt = c.dtype
    eps = jnp.finfo(dt).eps
    Gc, hc = -G, -h
    nh, nb, nc = (1.0 + _norm(v) for v in (hc, b, c))

    def body(st: _State) -> _State:
        x, y, z, s, tau, kappa = st.x, st.y, st.z, st.s, st.tau, st.kappa
        ev = hsde_evaluate((c, Gc, hc, A, b), (x, y, z, s, tau, kappa), (nh, nb, nc))
        rx, ry, rz, rt, sz, pres, dres, gap = (
            ev.rx, ev.ry, ev.rz, ev.rt, ev.sz, ev.pres, ev.dres, ev.gap
        )  # fmt: skip
        code = hsde_code(ev, tol)
        code = jnp.where((code == -1) & (st.step >= max_steps), _MAXS, code)

        # Newton system, reduced to normal equations H = Gcᵀ diag(z/s) Gc (+ tiny shift).
        Dinv = z / s
        H = _gram(Gc, Dinv)
        shift = eps * 10.0 * (1.0 + max_diagonal(H))
        H_solve = spd_solver(H, shift)
        if p:
            HiAt = H_solve(jnp.swapaxes(A, 0, 1))  # (n, p, B)
            S = jnp.einsum("pnb,nqb->pqb", A, HiAt)  # (p, p, B)
            # (a shift of 1e-12 relative, not eps: with redundant equality rows S is singular)
            sshift = _S_SHIFT(eps) * (1.0 + max_diagonal(S))
            S_solve = spd_solver(S, sshift)

            def solve_xy(g, r2):  # the Schur complement of the equality rows
                Hg = H_solve(g)
                dy = S_solve(_mv(A, Hg) + r2)
                return Hg - _mv(HiAt, dy), dy

        else:

            def solve_xy(g, r2):
                return H_solve(g), jnp.zeros((0, B), dt)

        def solve_K(r1, r2, r3):
            dx, dy = solve_xy(r1 - _mtv(Gc, Dinv * r3), r2)
            dz = Dinv * (r3 + _mv(Gc, dx))
            return dx, dy, dz

        dxv, dyv, dzv = solve_K(c, b, hc)
        den = _dot(c, dxv) + _dot(b, dyv) + _dot(hc, dzv) + kappa / tau
        mu = (sz + tau * kappa) / (m + 1)

        def direction(sigma, xi_s, xi_k):
            f = 1.0 - sigma
            dxq, dyq, dzq = solve_K(-f * rx, -f * ry, -f * rz + xi_s / z)
            q4 = -f * rt + xi_k / tau
            dtau = (q4 + _dot(c, dxq) + _dot(b, dyq) + _dot(hc, dzq)) / den
            dx, dy, dz = dxq - dtau * dxv, dyq - dtau * dyv, dzq - dtau * dzv
            ds = (xi_s - s * dz) / z
            dkappa = (xi_k - kappa * dtau) / tau
            return dx, dy, dz, ds, dtau, dkappa

        def max_step(ds, dz, dtau, dkappa):
            v = jnp.concatenate([s, z, tau[None], kappa[None]])
            dv = jnp.concatenate([ds, dz, dtau[None], dkappa[None]])
            ratio = jnp.where(dv < 0, -v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
            return jnp.minimum(1.0, jnp.min(ratio, axis=0))

        # Predictor (affine scaling), then corrector (centering + second-order term).
        _, _, dz_a, ds_a, dtau_a, dkappa_a = direction(0.0, -s * z, -tau * kappa)
        sigma = (1.0 - max_step(ds_a, dz_a, dtau_a, dkappa_a)) ** 3
        xi_s = -s * z + sigma * mu - ds_a * dz_a
        xi_k = -tau * kappa + sigma * mu - dtau_a * dkappa_a
        dx, dy, dz, ds, dtau, dkappa = direction(sigma, xi_s, xi_k)
        alpha = 0.99 * max_step(ds, dz, dtau, dkappa)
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
        # A point that passed a test (or an element already done) is kept, not stepped.
        stop = st.done | (code != -1)
        held = _State(x, y, z, s, tau, kappa, st.step, code, stop, gap, pres, dres)
        held = jax.tree.map(lambda a, b: jnp.where(st.done, a, b), st, held)
        return jax.tree.map(lambda a, b: jnp.where(stop, a, b), held, stepped)

    ones = jnp.ones((B,), dt)
    # Cold start: x = 0, s = 1. Warm start: x0 with its slacks where they are positive, else 1.
    if warm:
        s0 = _mv(G, x0) - h
        s0 = jnp.where(s0 > 1e-3, s0, 1.0)
    else:
        s0 = jnp.ones((m, B), dt)
    st0 = _State(
        x0,
        jnp.zeros((p, B), dt),
        jnp.ones((m, B), dt),
        s0,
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


def _S_SHIFT(eps):
    """The relative diagonal shift of the equality rows' Schur complement: enough to factor it
    when the rows are linearly dependent (redundant equalities), small against the tolerance."""
    return max(10.0 * float(eps), 1e-12)


# Ruiz passes (alternating row and column infinity-norm scaling) of the equilibration.
_RUIZ_PASSES = 1


def equilibrate(c, G, h, A, b, row_groups=None):
    """Scale a batch-last problem `min cᵀx s.t. G x >= h, A x = b` (or `G x - h ∈ K`) so that
    its rows, columns and right-hand sides are all of order one; returns the scaled data and
    the scaling `(d, r_G, r_A, σ_b, σ_c)`, with `x = σ_b d ∘ x̃`, `z = σ_c r_G ∘ z̃`,
    `y = σ_c r_A ∘ ỹ`.

    Column factors d come from `_RUIZ_PASSES` passes of Ruiz's equilibration on `[G; A]`; then
    every row of G and A is scaled to unit norm (`row_groups`: a function that replaces each
    row factor of G by one shared by its group, e.g. a second-order cone's rows, so that the
    cone is unchanged); then the right-hand sides by `σ_b = max(|h̃|∞, |b̃|∞)` and the cost by
    `σ_c = |c̃|∞`. All factors are 1 for a zero row, column, right-hand side or cost."""

    def inv_sqrt(v):
        return jnp.where(v > 0, 1.0 / jnp.sqrt(jnp.where(v > 0, v, 1.0)), 1.0)

    def inv(v):
        return jnp.where(v > 0, 1.0 / jnp.where(v > 0, v, 1.0), 1.0)

    group = (lambda r: r) if row_groups is None else row_groups
    M = jnp.concatenate([G, A], axis=0)  # (m + p, n, B)
    m = G.shape[0]
    d = jnp.ones(c.shape, c.dtype)
    for _ in range(_RUIZ_PASSES):
        Md = M * d[None]
        rows = jnp.max(jnp.abs(Md), axis=1, initial=0.0)  # (m + p, B)
        r = inv_sqrt(rows)
        r = jnp.concatenate([group(r[:m]), r[m:]], axis=0)
        cols = jnp.max(jnp.abs(Md * r[:, None]), axis=0, initial=0.0)  # (n, B)
        d = d * inv_sqrt(cols)
    Md = M * d[None]
    r = inv(jnp.sqrt(jnp.sum(Md * Md, axis=1)))
    r_G, r_A = group(r[:m]), r[m:]
    Gs, As = Md[:m] * r_G[:, None], Md[m:] * r_A[:, None]
    hs, bs = h * r_G, b * r_A
    # (scaling h, b or c by a positive number scales the answer and keeps the verdict, so both
    # are brought to order one from above and from below: the solver's tolerances, relative to
    # 1 + ‖·‖, would otherwise be absolute ones for tiny data; 1 where they are zero)
    sigma_b = positive_or_one(
        jnp.maximum(
            jnp.max(jnp.abs(hs), axis=0, initial=0.0), jnp.max(jnp.abs(bs), axis=0, initial=0.0)
        )
    )
    cs = c * d
    sigma_c = positive_or_one(jnp.max(jnp.abs(cs), axis=0, initial=0.0))
    return (cs / sigma_c, Gs, hs / sigma_b, As, bs / sigma_b), (d, r_G, r_A, sigma_b, sigma_c)


def positive_or_one(v):
    """`v` where it is positive and finite, else 1 (a scale that is zero or not finite)."""
    return jnp.where((v > 0) & jnp.isfinite(v), v, 1.0)


def classify_bounds(c, G, h, A, b):
    """Non-finite data, batch-last: `(nonfinite, infinite_bound, free_row, c, G, h, A, b)`, the data
    made harmless. NaN anywhere, or an infinite entry of c, G or A, is `nonfinite`; a bound no
    point meets (`h_i = +inf` in `G x >= h`, `b_i = ±inf`) is `infinite_bound` (infeasible); a
    row with `h_i = -inf` constrains nothing and is replaced by `0 x >= -1` (`free_row`, whose
    multiplier is then set to 0)."""

    def all_finite(v):
        return jnp.isfinite(v).reshape(-1, v.shape[-1]).all(0) if v.size else True

    nan = jnp.zeros(c.shape[-1:], bool)
    for v in (h, b):
        if v.size:
            nan |= jnp.isnan(v).any(0)
    bad = ~(all_finite(c) & all_finite(G) & all_finite(A)) | nan
    inf_bound = jnp.zeros(c.shape[-1:], bool)
    if h.size:
        inf_bound |= (h == jnp.inf).any(0)
    if b.size:
        inf_bound |= jnp.isinf(b).any(0)
    inf_bound &= ~bad
    free_row = h == -jnp.inf  # (m, B)
    G = jnp.where(free_row[:, None], 0.0, G)
    h = jnp.where(free_row, -1.0, h)
    ok = ~bad & ~inf_bound
    c, G, h, A, b = (jnp.where(ok, v, 0.0) for v in (c, G, h, A, b))
    return bad, inf_bound, free_row, c, G, h, A, b


def _unit(v):
    nv = _norm(v)
    return v / jnp.where(nv > 0, nv, 1.0)


def _solve_batch(data, max_steps, tol, warm, method):
    """Classify non-finite data, equilibrate, run the solver, map back to the caller's problem
    (batch-last); `data = (c, G, h, A, b, x0)`."""
    c, G, h, A, b, x0 = data
    bad, inf_bound, free_row, c0, G0, h0, A0, b0 = classify_bounds(c, G, h, A, b)
    (cs, Gs, hs, As, bs), (d, r_G, r_A, sb, sc) = equilibrate(c0, G0, h0, A0, b0)
    x0 = jnp.where(jnp.isfinite(x0).all(0), x0, 0.0) / (sb * d)
    if method == "active_set" and A.shape[0] == 0:
        x, z, y, code, stats = _active_set_batch(cs, Gs, hs, As, bs, x0, max_steps, tol)
    else:
        x, z, y, code, stats = _ipm_batch(cs, Gs, hs, As, bs, x0, max_steps, tol, warm)
    code = jnp.where(bad, _NONF, jnp.where(inf_bound, _INFEAS, code))
    x, z, y = map_back((d, r_G, r_A, sb, sc), code, x, z, y, certified=~inf_bound)
    return x, jnp.where(free_row, 0.0, z), y, code, stats


def map_back(scaling, code, x, z, y, certified: Array | bool = True):
    """An answer of the equilibrated problem (`equilibrate`) as one of the caller's: the
    optimum scaled back; an unbounded ray and an infeasibility certificate (where `certified`)
    scaled back and normalized to unit length; zeros for the other results, and never NaN."""
    d, r_G, r_A, sb, sc = scaling
    ok = (code == _OK) | (code == _MAXS)
    unb, inf = code == _UNBND, (code == _INFEAS) & certified
    m = z.shape[0]
    cert = _unit(jnp.concatenate([r_G * z, r_A * y]))
    x = jnp.where(ok, sb * d * x, jnp.where(unb, _unit(d * x), 0.0))
    z = jnp.where(ok, sc * r_G * z, jnp.where(inf, cert[:m], 0.0))
    y = jnp.where(ok, sc * r_A * y, jnp.where(inf, cert[m:], 0.0))
    return tuple(jnp.where(jnp.isfinite(v), v, 0.0) for v in (x, z, y))


def _ipm_batch(c, G, h, A, b, x0, max_steps, tol, warm):
    """The interior-point method on equilibrated data; `(x, z, y, code, stats)` of the scaled
    problem: the optimum, or the unnormalized ray (unbounded) or certificate (infeasible)."""
    st = _ipm(c, G, h, A, b, x0, max_steps, tol, warm)
    ok = (st.code == _OK) | (st.code == _MAXS)
    safe_tau = jnp.where(ok & (st.tau > 0), st.tau, 1.0)
    stats = dict(num_steps=st.step, gap=st.gap, primal_residual=st.pres, dual_residual=st.dres)
    return st.x / safe_tau, st.z / safe_tau, -st.y / safe_tau, st.code, stats


def _active_set_batch(c, G, h, A, b, x0, max_steps, tol):
    """The active-set kernel from a feasible `x0`; the IPM for any element it does not verify
    (infeasible start, max steps, failed checks), run only if the chunk has one."""
    B = c.shape[-1]
    dt = c.dtype
    x, z, _, kcode, steps, (gap, pres, dres) = active_set_kernel(c, G, h, x0, 4 * max_steps, tol)
    use_ipm = kcode == _AS_FAILED
    code = jnp.where(kcode == _AS_OPTIMAL, _OK, _UNBND)
    stats = dict(num_steps=steps, gap=gap, primal_residual=pres, dual_residual=dres)
    out = (x, z, jnp.zeros((0, B), dt), code, stats)
    ipm = jax.lax.cond(
        jnp.any(use_ipm),
        lambda: _ipm_batch(c, G, h, A, b, x0, max_steps, tol, True),
        lambda: out,
    )
    return jax.tree.map(lambda a, b: jnp.where(use_ipm, a, b), ipm, out)


# Target number of LP-data entries (G is m x n per LP) per chunk of a vmapped batch, so that a
# chunk's data stays in cache and each chunk iterates only until its own slowest element is done
# (docs/design/lp-kernels.md). The active-set kernel is lighter per iteration and prefers
# smaller chunks.
_CHUNK_ENTRIES = 2**16
_CHUNK_ENTRIES_AS = 2**13


def _chunk_size(batch: int, entries_per_lp: int, method: str = "ipm") -> int:
    target = _CHUNK_ENTRIES_AS if method == "active_set" else _CHUNK_ENTRIES
    return max(32, min(batch, target // max(entries_per_lp, 1)))


def map_batch_last(solve_batch, args, in_batched, axis_size: int, chunk: int):
    """A batching rule's body for a batch-last kernel `solve_batch(args) -> outputs`: broadcast
    the unbatched arguments, then run the batch in chunks of `chunk` (sequentially, by `lax.map`)
    so that each chunk's data stays in cache and each chunk iterates only until its own slowest
    element has converged; each chunk is transposed to batch-last on its own (in cache), not the
    whole batch at once. Returns the outputs with the batch axis first."""
    args = [
        v if batched else jnp.broadcast_to(v, (axis_size, *v.shape))
        for v, batched in zip(args, in_batched)
    ]

    def run(chunk_args):
        data = tuple(jnp.moveaxis(v, 0, -1) for v in chunk_args)
        out = solve_batch(data)
        return jax.tree.map(lambda v: jnp.moveaxis(v, -1, 0), out)

    if chunk >= axis_size:
        return run(args)
    k = -(-axis_size // chunk)
    pad = k * chunk - axis_size
    # Padding repeats the last element (a valid problem), then is dropped.
    args = [jnp.concatenate([v, jnp.repeat(v[-1:], pad, 0)], 0) for v in args]
    args = [v.reshape(k, chunk, *v.shape[1:]) for v in args]
    out = jax.lax.map(run, args)
    return jax.tree.map(lambda v: v.reshape(k * chunk, *v.shape[2:])[:axis_size], out)


@functools.cache
def _raw_solver(max_steps: int, tol: float, warm: bool, method: str):
    """The un-differentiated solve for one LP, with a batching rule into the batch-last kernel."""

    @jax.custom_batching.custom_vmap
    def solve(c, G, h, A, b, x0):
        args = (v[..., None] for v in (c, G, h, A, b, x0))
        out = _solve_batch(tuple(args), max_steps, tol, warm, method)
        return jax.tree.map(lambda v: v[..., 0], out)

    def solve_vmap(axis_size, in_batched, c, G, h, A, b, x0):
        chunk = _chunk_size(axis_size, G.shape[-2] * G.shape[-1], method)
        out = map_batch_last(
            lambda data: _solve_batch(data, max_steps, tol, warm, method),
            (c, G, h, A, b, x0),
            in_batched,
            axis_size,
            chunk,
        )
        return out, jax.tree.map(lambda _: True, out)

    # (a batch sharded over devices runs the chunks on each device's own shard)
    solve.def_vmap(functools.partial(per_shard, solve_vmap))
    return solve


@functools.partial(jax.custom_jvp, nondiff_argnums=(6, 7, 8, 9))
def _solve(c, G, h, A, b, x0, max_steps, tol, warm, method):
    return _raw_solver(max_steps, tol, warm, method)(c, G, h, A, b, x0)


def reduced_kkt_solve(G, Gs, A, r1, r2, r3):
    """The implicit derivative's linear system, reduced as the interior-point steps are:
    `dz = -(Gs dx + M r2)` for the complementarity block M (`Gs = M G`), leaving
    `H dx = -r1 - Gsᵀ r2 - Aᵀ dy`, `A dx = r3` with `H = Gᵀ Gs` (a tiny diagonal shift) and a
    Schur complement for the equality rows. Returns `(dx, dy)`."""
    n, p = G.shape[1], A.shape[0]
    dt = G.dtype
    eps = jnp.finfo(dt).eps
    H = G.T @ Gs
    H = H + eps * 10.0 * (1.0 + jnp.max(jnp.abs(jnp.diag(H)))) * jnp.eye(n, dtype=dt)
    factor = jax.scipy.linalg.cho_factor(H, lower=True)
    g = -r1 - Gs.T @ r2
    if not p:
        return jax.scipy.linalg.cho_solve(factor, g), jnp.zeros((0,), dt)
    HiAt = jax.scipy.linalg.cho_solve(factor, A.T)
    S = A @ HiAt
    S = S + eps * 10.0 * (1.0 + jnp.max(jnp.abs(jnp.diag(S)))) * jnp.eye(p, dtype=dt)
    Hg = jax.scipy.linalg.cho_solve(factor, g)
    dy = jnp.linalg.solve(S, r3 - A @ Hg)
    return Hg + HiAt @ dy, dy


def zero_tangents(code, stats):
    """Tangents of the result code and the stats: float0 zeros for the integers, zeros else."""
    zero_stats = {
        k: np.zeros(np.shape(v), jax.dtypes.float0)
        if jnp.issubdtype(v.dtype, jnp.integer)
        else jnp.zeros_like(v)
        for k, v in stats.items()
    }
    return np.zeros(np.shape(code), jax.dtypes.float0), zero_stats


@_solve.defjvp
def _solve_jvp(max_steps, tol, warm, method, primals, tangents):
    c, G, h, A, b, x0 = primals
    dc, dG, dh, dA, db, _ = tangents  # the starting point does not change the answer
    x, z, y, code, stats = _solve(c, G, h, A, b, x0, max_steps, tol, warm, method)
    # Non-finite data (result nonfinite, zero tangents) must not leak NaN into the masked solve.
    c, G, h, A, b = (jnp.where(jnp.isfinite(v), v, 0.0) for v in (c, G, h, A, b))
    # Linearized KKT conditions (c = Gᵀz + Aᵀy, G x - s = h, A x = b, z∘s = 0):
    #   Gᵀ dz + Aᵀ dy             = dc - dGᵀ z - dAᵀ y
    #   z∘(G dx) + s∘dz           = -z∘(dG x - dh)
    #   A dx                      = db - dA x
    # Eliminating dz = -D (G dx + dG x - dh), D = z/s, leaves normal equations in dx (the same
    # structure as the interior-point steps): exact dx at a non-degenerate optimum, where D is
    # huge on the active rows and negligible on the others; finite at degenerate ones (the
    # shift regularizes directions no active row pins). dz is then accurate to about
    # eps·max(D), which is why only x (and what is computed from x) should be differentiated
    # to high accuracy.
    eps = jnp.finfo(c.dtype).eps
    s = jnp.maximum(G @ x - h, eps * (1.0 + jnp.abs(h)))
    D = z / s
    r2 = dG @ x - dh
    dxs, dnu = reduced_kkt_solve(G, D[:, None] * G, A, dc - dG.T @ z - dA.T @ y, r2, db - dA @ x)
    ok = code == _OK
    dx = jnp.where(ok, dxs, 0.0)
    dz = jnp.where(ok, -D * (G @ dxs + r2), 0.0)
    dy = jnp.where(ok, dnu, 0.0)
    dcode, zero_stats = zero_tangents(code, stats)
    return (x, z, y, code, stats), (dx, dz, dy, dcode, zero_stats)


def check_program(c, G, h, A, b, rows=None):
    """The data of `min cᵀx s.t. G x (>= or - ∈ K) h, A x = b` in one float dtype, shapes
    checked (G with `rows` rows when given), `A, b` empty when both are None. Without device
    operations: JAX arrays already in the dtype pass through, anything else is converted on the
    host, so an eager call runs nothing before its one compiled solve (issue 19, item 7)."""
    if (A is None) != (b is None):
        raise ValueError("`A` and `b` must be given together or not at all, got only one of them")
    dt = float_dtype(c, G, h) if A is None else float_dtype(c, G, h, A, b)
    c, G, h = (as_dtype(v, dt) for v in (c, G, h))
    require_shape("c", c, (None,))
    n = c.shape[0]
    require_shape("G", G, (rows, n))
    require_shape("h", h, (G.shape[0],))
    if A is None:
        A, b = np.zeros((0, n), dt), np.zeros((0,), dt)
    A, b = as_dtype(A, dt), as_dtype(b, dt)
    require_shape("A", A, (None, n))
    require_shape("b", b, (A.shape[0],))
    return c, G, h, A, b


def optimal_value(c, x, code):
    """`cᵀx` where the solver returned a point, `-inf` if unbounded, `+inf` otherwise."""
    has_point = (code == _OK) | (code == _MAXS)
    return jnp.where(has_point, c @ x, jnp.where(code == _UNBND, -jnp.inf, jnp.inf))


def solve_lp(
    c: Float[ArrayLike, " n"],
    G: Float[ArrayLike, "m n"],
    h: Float[ArrayLike, " m"],
    A: Float[ArrayLike, "p n"] | None = None,
    b: Float[ArrayLike, " p"] | None = None,
    *,
    x0: Float[ArrayLike, " n"] | None = None,
    max_steps: int = 100,
    tol: float | None = None,
    method: Literal["active_set", "ipm"] = "active_set",
    throw: bool = False,
) -> LPSolution:
    """Solve the linear program `min cᵀx  s.t.  G x >= h,  A x = b` (x free).

    The solver of eq. 14 (`internal_forces`), usable on its own.

    **Arguments:**

    - `c`: the objective, shape `(n,)`.
    - `G`, `h`: the inequality rows, shapes `(m, n)` and `(m,)`.
    - `A`, `b`: optional equality rows, shapes `(p, n)` and `(p,)`; both or neither.
    - `x0`: optional starting point, shape `(n,)`. It does not change the answer and gets no
      derivative.
    - `max_steps`: the iteration bound of the `lax.while_loop` (static).
    - `tol`: the relative tolerance on primal and dual residuals and on the duality gap (default
      1e-10 in float64, 2e-5 in float32; infeasibility certificates use `100 * tol`).
    - `method`: `"active_set"` (default) or `"ipm"`. The active-set method is a primal simplex
      (revised, with free variables and an explicit basis inverse) started from `x0`, which must
      then be feasible (`G x0 >= h`); for a few variables it needs far less work per LP than the
      interior-point method (one ratio test and a rank-one update per vertex). Any problem it
      cannot start or finish and verify (no `x0`, an infeasible `x0`, equality rows, `4 max_steps`
      pivots) is solved by the homogeneous self-dual interior-point method instead (under `vmap`,
      the interior-point method runs only for chunks that contain such an element); without `x0`
      that is what solves. `"ipm"` uses the interior-point method alone. Both give the same
      optimal value, result codes and derivatives; where the optimum is not unique the active-set
      method returns a vertex and the interior-point method a point inside the optimal face.
    - `throw`: raise (after the solve, via `equinox.error_if`) if the result is not
      `successful`. Under `vmap` one failing element raises for the whole batch. Default `False`:
      read `result` instead.

    **Returns:**

    An `LPSolution`. Its `result`: `successful`, `infeasible` (also where a bound cannot be
    met: some `h_i = +inf` or `b_i = ±inf`; then without a certificate, z = 0), `unbounded`,
    `nonfinite` (NaN anywhere, or inf in c, G or A) or `max_steps_reached`. A row with
    `h_i = -inf` constrains nothing and is ignored (its `z_i` is 0).

    **Scaling:**

    Both methods solve an equilibrated copy of the problem (one Ruiz pass over the columns of
    `[G; A]`, every row scaled to unit norm, the right-hand sides and the cost to order one),
    and map the answer back, so badly scaled problems (rows over 1e-9…1e9, right-hand sides of
    1e9, columns over 1e-4…1e4, as tested against HiGHS on the unscaled problems) get the right
    verdict; `tol` applies to the equilibrated problem.

    **Sizes:**

    Any size. Up to 8 variables the normal equations are factored by an unrolled Cholesky
    (the few-variable LPs of eq. 14, batched); above, by a Cholesky looped over the columns, so
    compile time does not grow with the size: about 2–4 s at every size measured (a dense LP of
    500 variables and 1,000 rows solves in about 6 s, compilation included; see
    `experiments/benchmarks/lp_sizes.py`). The active-set method needs at least one pivot per
    variable, so for more than `4 max_steps` variables the interior-point method solves alone.

    **Raises:**

    `ValueError` at trace time for a wrong shape, `A` without `b` (or `b` without `A`), an
    unknown `method`, a `max_steps` that is not an integer >= 0 or a `tol` outside (0, 1e-2].

    **Batching:**

    Write for one LP and `jax.vmap`; each element stops when it converges (finished elements are
    frozen and stay finite while the others iterate).

    **Derivatives:**

    `jax.jvp`/`jax.grad` with respect to c, G, h, A, b come from the implicit function theorem on
    the KKT conditions at the returned point, not from the loop. At a non-degenerate optimum
    (unique primal and dual solutions, strict complementarity) they are the exact derivatives of
    x, z, y and so of `value`. At degenerate optima (ties between active sets, where the solution
    map has a kink) the derivative does not exist; the returned tangent is the minimum-norm
    least-squares solution of the linearized KKT system, finite. For results other than
    `successful` the tangents are zero.
    """
    c, G, h, A, b = check_program(c, G, h, A, b)
    dt, n = c.dtype, c.shape[0]
    tol = check_tol(tol, dt)
    max_steps = check_steps(max_steps)
    warm = x0 is not None
    x0 = as_dtype(x0, dt) if warm else np.zeros((n,), dt)
    require_shape("x0", x0, (n,))
    check_method(method)
    if not warm or n > 4 * max_steps:
        # the active-set method starts from x0 and fills one basis slot per pivot (4 max_steps
        # of them): without a start, or with more variables than pivots, the IPM solves
        method = "ipm"
    traced = any(is_traced(v) for v in (c, G, h, A, b, x0))
    solve = _solve_lp if traced else _solve_lp_jit
    return solve(c, G, h, A, b, x0, int(max_steps), tol, warm, method, bool(throw))


def _solve_lp(c, G, h, A, b, x0, max_steps, tol, warm, method, throw) -> LPSolution:
    x, z, y, code, stats = _solve(c, G, h, A, b, x0, max_steps, tol, warm, method)
    value = optimal_value(c, x, code)
    result = result_from_code(code, GraspResults)
    sol = LPSolution(x=x, z=z, y=y, value=value, result=result, stats=stats)
    if throw:
        sol = raise_if(result, sol, result != GraspResults.successful)
    return sol


# The whole solve in one compiled function (static options), so that eager (notebook) calls
# reuse one compilation per shape and run nothing else. Under a trace `_solve_lp` is called as
# it is: a nested jit of the post-processing inside `vmap` over a batch sharded on an explicit
# mesh axis fails to resolve the axis (tests/sharding_checks.py).
_solve_lp_jit = jax.jit(_solve_lp, static_argnums=(6, 7, 8, 9, 10))
