"""A jittable, batchable, differentiable dense LP solver (for eqs. 14–15).

Problem: ``min cᵀx  subject to  G x >= h,  A x = b``, x free.

Method: a primal–dual interior-point method on the homogeneous self-dual embedding (Ye, Todd &
Mizuno 1994; the variant of CVXOPT/ECOS) with Mehrotra's predictor–corrector, inside a bounded
``lax.while_loop``. The embedding finds an optimum when one exists and otherwise a Farkas
certificate of infeasibility or an improving ray, so both are *detected*, not guessed. Each Newton
system is reduced to normal equations ``Gᵀ (Z/S) G`` (plus a Schur complement for equality rows),
factored by the unrolled Cholesky of :mod:`kerrjax._linalg` so that a ``vmap`` batch of small LPs
runs as elementwise operations over the batch.

Derivatives come from the implicit function theorem on the optimality (KKT) conditions, not from
the loop: see :func:`solve_lp`.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._linalg import spd_solver
from ._results import RESULTS, result_from_code
from ._types import Array, ArrayLike, Float

__all__ = ["LPSolution", "solve_lp"]

_OK = RESULTS.successful._value
_INFEAS = RESULTS.infeasible._value
_UNBND = RESULTS.unbounded._value
_MAXS = RESULTS.max_steps_reached._value
_NONF = RESULTS.nonfinite._value


class LPSolution(eqx.Module):
    """The answer of :func:`solve_lp`.

    - ``x`` (n,): the minimiser. For ``unbounded`` it is a unit improving ray (``cᵀx < 0``,
      ``G x >= 0``, ``A x = 0``); for ``infeasible`` and ``nonfinite`` it is zero.
    - ``z`` (m,): multipliers of ``G x >= h`` (``z >= 0``, ``c = Gᵀz + Aᵀy``); for
      ``infeasible`` a unit Farkas certificate (``Gᵀz + Aᵀy = 0``, ``hᵀz + bᵀy > 0``).
    - ``y`` (p,): multipliers of ``A x = b``.
    - ``value``: ``cᵀx`` at the optimum; ``-inf`` if unbounded, ``+inf`` if infeasible or
      nonfinite. Never NaN.
    - ``result``: a :class:`kerrjax.RESULTS` code.
    - ``stats``: ``num_steps``, relative duality ``gap``, relative ``primal_residual`` and
      ``dual_residual`` at the returned point.
    """

    x: Float[Array, " n"]
    z: Float[Array, " m"]
    y: Float[Array, " p"]
    value: Float[Array, ""]
    result: RESULTS
    stats: dict[str, Array]


def _default_tol(dtype) -> float:
    return 1e-10 if jnp.finfo(dtype).bits >= 64 else 2e-5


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


def _ipm(c, G, h, A, b, max_steps: int, tol: float):
    """The interior-point loop on row-equilibrated data. Returns raw (x, y, z, code, stats).

    Internally uses the CVXOPT sign convention ``Gc x + s = hc`` with ``Gc = -G``, ``hc = -h``.
    """
    n, m, p = c.shape[0], G.shape[0], A.shape[0]
    dt = c.dtype
    eps = jnp.finfo(dt).eps
    tol_inf = tol * 100.0
    Gc, hc = -G, -h
    nh, nb, nc = (1.0 + jnp.linalg.norm(v) for v in (hc, b, c))

    def residuals(x, y, z, s, tau, kappa):
        rx = A.T @ y + Gc.T @ z + c * tau
        ry = -(A @ x) + b * tau
        rz = -(Gc @ x) + hc * tau - s
        rt = -(c @ x) - b @ y - hc @ z - kappa
        return rx, ry, rz, rt

    def evaluate(st: _State):
        x, y, z, s, tau = st.x, st.y, st.z, st.s, st.tau
        xh, yh, zh, sh = x / tau, y / tau, z / tau, s / tau
        pres = jnp.maximum(
            jnp.linalg.norm(Gc @ xh + sh - hc) / nh, jnp.linalg.norm(A @ xh - b) / nb
        )
        dres = jnp.linalg.norm(A.T @ yh + Gc.T @ zh + c) / nc
        pcost = c @ xh
        dcost = -(hc @ zh + b @ yh)
        gap = jnp.abs(sh @ zh) / (1.0 + jnp.minimum(jnp.abs(pcost), jnp.abs(dcost)))
        gap = jnp.minimum(gap, jnp.abs(pcost - dcost) / (1.0 + jnp.abs(pcost)))
        optimal = (pres < tol) & (dres < tol) & (gap < tol)
        hz = hc @ z + b @ y
        pinf = (hz < 0) & (jnp.linalg.norm(A.T @ y + Gc.T @ z) / nc < -hz * tol_inf)
        cx = c @ x
        dinf = (cx < 0) & (
            jnp.maximum(jnp.linalg.norm(Gc @ x + s) / nh, jnp.linalg.norm(A @ x) / nb)
            < -cx * tol_inf
        )
        finite = jnp.isfinite(jnp.stack([pres, dres, gap, hz, cx, tau])).all()
        code = jnp.where(optimal, _OK, jnp.where(pinf, _INFEAS, jnp.where(dinf, _UNBND, -1)))
        code = jnp.where(finite, code, _NONF)
        return code, gap, pres, dres

    def direction(st: _State, solve_K, v_sol, den, rx, ry, rz, rt, sigma, xi_s, xi_k):
        s, z, tau, kappa = st.s, st.z, st.tau, st.kappa
        f = 1.0 - sigma
        dxq, dyq, dzq = solve_K(-f * rx, -f * ry, -f * rz + xi_s / z)
        q4 = -f * rt + xi_k / tau
        dxv, dyv, dzv = v_sol
        dtau = (q4 + c @ dxq + b @ dyq + hc @ dzq) / den
        dx, dy, dz = dxq - dtau * dxv, dyq - dtau * dyv, dzq - dtau * dzv
        ds = (xi_s - s * dz) / z
        dkappa = (xi_k - kappa * dtau) / tau
        return dx, dy, dz, ds, dtau, dkappa

    def max_step(st: _State, ds, dz, dtau, dkappa):
        v = jnp.concatenate([st.s, st.z, st.tau[None], st.kappa[None]])
        dv = jnp.concatenate([ds, dz, dtau[None], dkappa[None]])
        ratio = jnp.where(dv < 0, -v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
        return jnp.minimum(1.0, jnp.min(ratio))

    def body(st: _State) -> _State:
        x, y, z, s, tau, kappa = st.x, st.y, st.z, st.s, st.tau, st.kappa
        Dinv = z / s
        H = Gc.T @ (Dinv[:, None] * Gc)
        H = H + (eps * 10.0 * (1.0 + jnp.max(jnp.abs(jnp.diag(H))))) * jnp.eye(n, dtype=dt)
        H_solve = spd_solver(H)
        if p:
            HiAt = H_solve(A.T)
            S = A @ HiAt
            S = S + (eps * 10.0 * (1.0 + jnp.max(jnp.abs(jnp.diag(S))))) * jnp.eye(p, dtype=dt)
            S_solve = spd_solver(S)

        def solve_K(r1, r2, r3):
            g = r1 - Gc.T @ (Dinv * r3)
            if p:
                Hg = H_solve(g)
                dy = S_solve(A @ Hg + r2)
                dx = Hg - HiAt @ dy
            else:
                dy = jnp.zeros((0,), dt)
                dx = H_solve(g)
            dz = Dinv * (r3 + Gc @ dx)
            return dx, dy, dz

        v_sol = solve_K(c, b, hc)
        den = c @ v_sol[0] + b @ v_sol[1] + hc @ v_sol[2] + kappa / tau
        rx, ry, rz, rt = residuals(x, y, z, s, tau, kappa)
        mu = (s @ z + tau * kappa) / (m + 1)
        # Predictor (affine scaling).
        aff = direction(st, solve_K, v_sol, den, rx, ry, rz, rt, 0.0, -s * z, -tau * kappa)
        a_aff = max_step(st, aff[3], aff[2], aff[4], aff[5])
        sigma = (1.0 - a_aff) ** 3
        # Corrector (centring + second order).
        xi_s = -s * z + sigma * mu - aff[3] * aff[2]
        xi_k = -tau * kappa + sigma * mu - aff[4] * aff[5]
        dx, dy, dz, ds, dtau, dkappa = direction(
            st, solve_K, v_sol, den, rx, ry, rz, rt, sigma, xi_s, xi_k
        )
        alpha = 0.99 * max_step(st, ds, dz, dtau, dkappa)
        new = _State(
            x + alpha * dx,
            y + alpha * dy,
            z + alpha * dz,
            s + alpha * ds,
            tau + alpha * dtau,
            kappa + alpha * dkappa,
            st.step + 1,
            st.code,
            st.done,
            st.gap,
            st.pres,
            st.dres,
        )
        code, gap, pres, dres = evaluate(new)
        code = jnp.where((code == -1) & (new.step >= max_steps), _MAXS, code)
        return eqx.tree_at(
            lambda t: (t.code, t.done, t.gap, t.pres, t.dres),
            new,
            (code, code != -1, gap, pres, dres),
        )

    one = jnp.ones((), dt)
    st0 = _State(
        jnp.zeros((n,), dt),
        jnp.zeros((p,), dt),
        jnp.ones((m,), dt),
        jnp.ones((m,), dt),
        one,
        one,
        jnp.zeros((), jnp.int32),
        jnp.asarray(-1, jnp.int32),
        jnp.asarray(False),
        jnp.asarray(jnp.inf, dt),
        jnp.asarray(jnp.inf, dt),
        jnp.asarray(jnp.inf, dt),
    )
    st = jax.lax.while_loop(lambda st: ~st.done, body, st0)
    return st


def _solve_raw(c, G, h, A, b, max_steps, tol):
    """Equilibrate rows, run the IPM, map back to the caller's problem. No derivatives."""
    dt = c.dtype
    n, m, p = c.shape[0], G.shape[0], A.shape[0]
    finite = jnp.all(
        jnp.stack([jnp.isfinite(v).all() for v in (c, G, h, A, b) if v.size] or [jnp.asarray(True)])
    )
    clean = [jnp.where(finite, v, 0.0) for v in (c, G, h, A, b)]
    c0, G0, h0, A0, b0 = clean
    gnorm = jnp.linalg.norm(G0, axis=1)
    w = jnp.where(gnorm > 0, 1.0 / jnp.where(gnorm > 0, gnorm, 1.0), 1.0)
    st = _ipm(c0, G0 * w[:, None], h0 * w, A0, b0, max_steps, tol)
    code = jnp.where(finite, st.code, _NONF)
    tau = st.tau
    ok = code == _OK
    unb = code == _UNBND
    inf = code == _INFEAS

    def unit(v):
        nv = jnp.linalg.norm(v)
        return v / jnp.where(nv > 0, nv, 1.0)

    safe_tau = jnp.where(tau > 0, tau, 1.0)
    x_opt, z_opt, y_opt = st.x / safe_tau, w * st.z / safe_tau, -st.y / safe_tau
    zy_cert = unit(jnp.concatenate([w * st.z, -st.y]))
    x = jnp.where(ok | (code == _MAXS), x_opt, jnp.where(unb, unit(st.x), 0.0))
    z = jnp.where(ok | (code == _MAXS), z_opt, jnp.where(inf, zy_cert[:m], 0.0))
    y = jnp.where(ok | (code == _MAXS), y_opt, jnp.where(inf, zy_cert[m:], 0.0))
    x, z, y = (jnp.where(jnp.isfinite(v), v, 0.0) for v in (x, z, y))
    del n, p, dt
    stats = dict(num_steps=st.step, gap=st.gap, primal_residual=st.pres, dual_residual=st.dres)
    return x, z, y, code, stats


@functools.partial(jax.custom_jvp, nondiff_argnums=(5, 6))
def _solve(c, G, h, A, b, max_steps, tol):
    return _solve_raw(c, G, h, A, b, max_steps, tol)


@_solve.defjvp
def _solve_jvp(max_steps, tol, primals, tangents):
    c, G, h, A, b = primals
    dc, dG, dh, dA, db = tangents
    x, z, y, code, stats = _solve(c, G, h, A, b, max_steps, tol)
    n, m, p = c.shape[0], G.shape[0], A.shape[0]
    # Linearised KKT conditions (c = Gᵀz + Aᵀy, G x - s = h, A x = b, z∘s = 0):
    #   Gᵀ dz + Aᵀ dy             = dc - dGᵀ z - dAᵀ y
    #   z∘(G dx) + s∘dz           = -z∘(dG x - dh)            (row i scaled by 1/(z_i + s_i))
    #   A dx                      = db - dA x
    # Solved in the least-squares sense: at a non-degenerate optimum the system is square and
    # nonsingular and this is the exact derivative; at a degenerate one (ties, kinks) it is the
    # minimum-norm solution, finite, and one of the one-sided derivatives' average-like values.
    s = jnp.maximum(G @ x - h, 0.0)
    wz = z / (z + s + jnp.finfo(c.dtype).tiny)
    ws = s / (z + s + jnp.finfo(c.dtype).tiny)
    top = jnp.concatenate([jnp.zeros((n, n), c.dtype), G.T, A.T], axis=1)
    mid = jnp.concatenate([wz[:, None] * G, jnp.diag(ws), jnp.zeros((m, p), c.dtype)], axis=1)
    bot = jnp.concatenate([A, jnp.zeros((p, m + p), c.dtype)], axis=1)
    M = jnp.concatenate([top, mid, bot], axis=0)
    rhs = jnp.concatenate([dc - dG.T @ z - dA.T @ y, -wz * (dG @ x - dh), db - dA @ x])
    sol = jnp.linalg.lstsq(M, rhs)[0]
    ok = code == _OK
    dx = jnp.where(ok, sol[:n], 0.0)
    dz = jnp.where(ok, sol[n : n + m], 0.0)
    dy = jnp.where(ok, sol[n + m :], 0.0)
    zero_stats = {
        k: np.zeros(np.shape(v), jax.dtypes.float0)
        if jnp.issubdtype(v.dtype, jnp.integer)
        else jnp.zeros_like(v)
        for k, v in stats.items()
    }
    dcode = np.zeros(np.shape(code), jax.dtypes.float0)
    return (x, z, y, code, stats), (dx, dz, dy, dcode, zero_stats)


def _check(name, x, shape):
    if x.ndim != len(shape) or any(s is not None and s != t for s, t in zip(shape, x.shape)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {tuple(x.shape)}")


def solve_lp(
    c: Float[ArrayLike, " n"],
    G: Float[ArrayLike, "m n"],
    h: Float[ArrayLike, " m"],
    A: Float[ArrayLike, "p n"] | None = None,
    b: Float[ArrayLike, " p"] | None = None,
    *,
    max_steps: int = 100,
    tol: float | None = None,
    throw: bool = False,
) -> LPSolution:
    """Solve ``min cᵀx  s.t.  G x >= h,  A x = b`` (x free) by a homogeneous self-dual
    interior-point method.

    **Arguments:**

    - ``c`` (n,), ``G`` (m, n), ``h`` (m,): objective and inequality rows.
    - ``A`` (p, n), ``b`` (p,): optional equality rows.
    - ``max_steps``: iteration bound of the ``lax.while_loop`` (static).
    - ``tol``: relative tolerance on primal and dual residuals and on the duality gap
      (default 1e-10 in float64, 2e-5 in float32; infeasibility certificates use ``100 * tol``).
    - ``throw``: raise (after the solve, via ``eqx.error_if``) if the result is not
      ``successful``. Under ``vmap`` one failing element raises for the whole batch. Default
      ``False``: read ``result`` instead.

    **Returns:** an :class:`LPSolution`.

    **Batching:** write for one LP and ``jax.vmap``; each element stops when it converges
    (finished elements are frozen and stay finite while the others iterate).

    **Derivatives** (``jax.jvp``/``jax.grad`` w.r.t. c, G, h, A, b) come from the implicit
    function theorem on the KKT conditions at the returned point, not from the loop. At a
    non-degenerate optimum (unique primal and dual solutions, strict complementarity) they are the
    exact derivatives of x, z, y and so of ``value``. At degenerate optima (ties between active
    sets, where the solution map has a kink) the derivative does not exist; the returned tangent
    is the minimum-norm least-squares solution of the linearised KKT system, finite.
    For results other than ``successful`` the tangents are zero.
    """
    c = jnp.asarray(c)
    dt = jnp.result_type(c, G, h, float) if A is None else jnp.result_type(c, G, h, A, b, float)
    c = c.astype(dt)
    G = jnp.asarray(G, dt)
    h = jnp.asarray(h, dt)
    _check("c", c, (None,))
    n = c.shape[0]
    _check("G", G, (None, n))
    _check("h", h, (G.shape[0],))
    if (A is None) != (b is None):
        raise ValueError("A, b: give both equality arguments or neither")
    if A is None:
        A = jnp.zeros((0, n), dt)
        b = jnp.zeros((0,), dt)
    A = jnp.asarray(A, dt)
    b = jnp.asarray(b, dt)
    _check("A", A, (None, n))
    _check("b", b, (A.shape[0],))
    tol = _default_tol(dt) if tol is None else float(tol)
    x, z, y, code, stats = _solve(c, G, h, A, b, int(max_steps), tol)
    value = jnp.where(
        code == _OK,
        c @ x,
        jnp.where(code == _UNBND, -jnp.inf, jnp.where(code == _MAXS, c @ x, jnp.inf)),
    )
    result = result_from_code(code)
    sol = LPSolution(x=x, z=z, y=y, value=value, result=result, stats=stats)
    if throw:
        sol = result.error_if(sol, result != RESULTS.successful)
    return sol
