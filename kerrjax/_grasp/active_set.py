"""A batch-last primal active-set (revised simplex) kernel for `min cᵀx  s.t.  G x >= h`.

For the small LPs of eq. 14 (a handful of variables, a few dozen rows) a vertex method does far
less work per LP than an interior-point method: each iteration is one ratio test over the rows
and a rank-one update of an n x n basis inverse, against a gram matrix and a Cholesky
factorization per interior-point iteration. It needs a feasible start, which eq. 14 always has
(λ = 0 with d below every margin), so no phase 1 is needed.

Method (a primal simplex for inequality-form LPs with free variables). The *basis* is an n x n
matrix M whose row k is either an active constraint row `g_i` (slot k holds row i) or, while
slot k is still *free*, the unit row `e_k` (the pseudo-constraint "x_k stays put"). Its inverse
is kept explicitly, so column k of `M⁻¹` is the edge direction that moves slot k alone. The
multipliers `y = M⁻ᵀ c` price the edges: a free slot can move either way (gain `|y_k|`), a
constraint slot can only leave its row (gain `-y_k`). The edge of steepest descent (gain per
unit length, cheap here because n is small) is followed until the first blocking row (a
two-pass Harris ratio test, which prefers large pivots among near-ties), which then enters the
basis in that slot (Sherman–Morrison update of `M⁻¹`). At the end one step of iterative
refinement makes the active rows hold to rounding, and the result is verified (primal
feasibility and dual signs); anything unverified is reported so the caller can fall back to the
interior-point method.

Layout: every array carries a trailing batch axis of size B (see `kerrjax._grasp.lp`).
"""

import functools

import jax
import jax.numpy as jnp

__all__ = ["active_set_kernel"]

# Codes returned by the kernel (the caller maps them to kerrjax.RESULTS).
OPTIMAL, UNBOUNDED, FAILED = 0, 1, 2


# Matrix-vector products over the batch-last layout.
#
# G·p (rows × columns × B, summed over the middle axis) as a reduce op is handed by XLA:CPU to
# a YNNPACK fusion that costs more than the rest of a pivot together (profiled: about 40 % of
# the loop); as an unrolled sum of c multiply-adds it is a plain vectorized loop over B (XLA
# keeps it as one fusion of its own here; an optimization_barrier around it, tried, changed
# nothing: on the CPU barriers are expanded before fusion).
#
# Above 64 columns the unrolled sum's program (and compile time) grows with the size for no gain:
# an einsum.
def _mv(M, v):  # (r, c, B), (c, B) -> (r, B)
    if M.shape[1] > 64:
        return jnp.einsum("rcb,cb->rb", M, v)
    return sum(M[:, j] * v[j] for j in range(M.shape[1]))


# Mᵀv for the small n × n basis inverse: a reduce over the leading axis (cheap, and its
# unrolled form made the fused basis update slower).
def _mtv(M, v):  # (r, c, B), (r, B) -> (c, B)
    return jnp.sum(M * v[:, None], axis=0)


# Gᵀz for the m × n data (the dual residual): unrolled, for the same reason as _mv.
def _mtv_unrolled(M, v):  # (r, c, B), (r, B) -> (c, B)
    if M.shape[0] > 64:
        return jnp.einsum("rcb,rb->cb", M, v)
    return sum(M[i] * v[i] for i in range(M.shape[0]))


def _at(v, i):  # v (k, B), i (B,) -> v[i[b], b] (B,): a gather, not a masked reduction
    return jnp.take_along_axis(v, i[None], axis=0)[0]


# The first index of the max over the leading axis, as two plain reductions: jnp.argmax is a
# variadic (value, index) reduce that XLA:CPU runs several times slower on (k, B) data.
def _argmax(v, idx):  # v (k, B), idx (k, 1) -> (B,)
    best = jnp.max(v, axis=0)
    return jnp.min(jnp.where(v == best, idx, v.shape[0]), axis=0).astype(jnp.int32)


def _norm(v):
    return jnp.sqrt(jnp.sum(v * v, axis=0))


def active_set_kernel(c, G, h, x0, max_steps: int, tol: float):
    """Solve a batch of `min cᵀx  s.t.  G x >= h` from feasible starts `x0`.

    Shapes (batch-last): c (n, B), G (m, n, B) with rows of unit norm, h (m, B), x0 (n, B)
    with `G x0 >= h` (an element without one is returned FAILED at once). Returns
    `(x, z, slots, code, steps, (gap, primal_residual, dual_residual))`: the vertex (or, for
    `UNBOUNDED`, a unit improving ray), the multipliers z (m, B) (`c = Gᵀz`, `z >= 0`),
    the row index held by each basis slot (n, B; -1 for a slot left free, which happens when
    the optimum is not a vertex), a code (OPTIMAL, UNBOUNDED or FAILED: not verified, or
    `max_steps` reached), and the number of pivots.
    """
    n, m, B = c.shape[0], G.shape[0], c.shape[-1]
    dt = c.dtype
    rows = jnp.arange(m, dtype=jnp.int32)[:, None]
    cols = jnp.arange(n, dtype=jnp.int32)[:, None]
    tol_d = tol * (1.0 + jnp.max(jnp.abs(c), axis=0))  # pricing tolerance (per LP)
    tol_p = 1e3 * jnp.finfo(dt).eps  # a pivot |g_i·p| below this does not block
    harris = tol  # primal slack allowed by the Harris pass (rows have unit norm)

    def body(carry):
        x, r, Binv, slot, inb, step, code, done = carry
        y = _mtv(Binv, c)  # (n, B): y_k = c · M⁻¹[:, k]
        colnorm = jnp.sqrt(_mtv(Binv * Binv, jnp.ones((n, B), dt)))
        free = slot < 0
        gain = jnp.where(free, jnp.abs(y), -y) / colnorm
        k = jnp.argmax(gain, axis=0).astype(jnp.int32)  # (B,)
        eligible = _at(gain, k) > tol_d
        onek = cols == k  # (n, B)
        y_k = _at(y, k)
        old = _at(slot, k)  # the row slot k holds (-1: free)
        free_k = old < 0
        sgn = jnp.where(free_k & (y_k > 0), -1.0, 1.0)
        b_k = jnp.take_along_axis(Binv, k[None, None, :], axis=1)[:, 0]  # column k of M⁻¹
        p = sgn * b_k
        gp = _mv(G, p)  # (m, B): rate of change of each row's slack along p
        block = (gp < -tol_p) & ~inb
        neg = jnp.where(block, -gp, 1.0)
        rpos = jnp.maximum(r, 0.0)
        t_h = jnp.min(jnp.where(block, (rpos + harris) / neg, jnp.inf), axis=0)
        ratio = jnp.where(block, rpos / neg, jnp.inf)
        cand = block & (ratio <= t_h)
        q = _argmax(jnp.where(cand, -gp, -jnp.inf), rows)
        oneq = rows == q  # (m, B)
        t = _at(ratio, q)
        bounded = t_h < jnp.inf
        move = eligible & bounded & ~done
        # Step to the blocking row, which takes over slot k.
        t = jnp.where(move, t, 0.0)
        x_new = x + t * p
        r_new = jnp.where(oneq, 0.0, r + t * gp)
        g_q = jnp.take_along_axis(G, q[None, None, :], axis=0)[0]  # row q: (n, B)
        alpha = sgn * _at(gp, q)  # g_q · b_k
        w = _mtv(Binv, g_q)  # g_q M⁻¹
        coef = (w - onek.astype(dt)) / jnp.where(move, alpha, 1.0)
        Binv_new = Binv - b_k[:, None] * coef[None, :]
        inb_new = (inb & (rows != old)) | oneq
        slot_new = jnp.where(onek, q, slot)
        # Bookkeeping: finished (optimal / unbounded ray) elements are frozen.
        code_new = jnp.where(eligible, jnp.where(bounded, -1, UNBOUNDED), OPTIMAL)
        code_new = jnp.where((code_new == -1) & (step + 1 >= max_steps), FAILED, code_new)
        code_new = jnp.where(done, code, code_new)
        x_out = jnp.where(move, x_new, jnp.where(~done & eligible & ~bounded, p, x))
        return (
            x_out,
            jnp.where(move, r_new, r),
            jnp.where(move, Binv_new, Binv),
            jnp.where(move, slot_new, slot),
            jnp.where(move, inb_new, inb),
            step + move.astype(step.dtype),
            code_new,
            done | (code_new != -1),
        )

    r0 = _mv(G, x0) - h
    # Without a feasible start the element is done at once (FAILED: the caller falls back).
    start_ok = jnp.min(r0, axis=0) >= -10.0 * tol * (1.0 + jnp.max(jnp.abs(h), axis=0))
    carry = (
        x0,
        r0,
        jnp.broadcast_to(jnp.eye(n, dtype=dt)[:, :, None], (n, n, B)),
        jnp.full((n, B), -1, jnp.int32),
        jnp.zeros((m, B), bool),
        jnp.zeros((B,), jnp.int32),
        jnp.where(start_ok, -1, FAILED).astype(jnp.int32),
        ~start_ok,
    )
    x, _, Binv, slot, _, step, code, _ = jax.lax.while_loop(
        lambda carry: ~jnp.all(carry[-1]), body, carry
    )
    opt = code == OPTIMAL
    used = slot >= 0
    slot0 = jnp.where(used, slot, 0)
    # One step of iterative refinement: make the active rows hold to rounding.
    r = _mv(G, x) - h
    resid = jnp.where(used, jnp.take_along_axis(r, slot0, axis=0), 0.0)  # slack of slot rows
    x = jnp.where(opt, x - _mv(Binv, resid), x)
    y = _mtv(Binv, c)
    z = functools.reduce(jnp.add, [jnp.where(rows == slot[k], y[k], 0.0) for k in range(n)])
    # Verify: primal feasible, dual signs right, free slots unpriced, c = Gᵀz.
    slack = _mv(G, x) - h
    dual = c - _mtv_unrolled(G, z)
    pres = jnp.maximum(-jnp.min(slack, axis=0), 0.0) / (1.0 + _norm(h))
    dres = _norm(dual) / (1.0 + _norm(c))
    cx, hz = jnp.sum(c * x, axis=0), jnp.sum(h * z, axis=0)
    gap = jnp.abs(cx - hz) / (1.0 + jnp.abs(cx))
    pfeas = jnp.min(slack, axis=0) >= -10.0 * tol * (1.0 + jnp.max(jnp.abs(h), axis=0))
    dfeas = jnp.all(jnp.where(used, -y, jnp.abs(y)) <= 10.0 * tol_d, axis=0)
    dfeas &= jnp.max(jnp.abs(dual), axis=0) <= 10.0 * tol_d
    code = jnp.where(opt & ~(pfeas & dfeas), FAILED, code)
    z = jnp.maximum(z, 0.0)
    unb = code == UNBOUNDED
    x = jnp.where(unb, x / jnp.sqrt(jnp.sum(x * x, axis=0)), x)
    zero = jnp.zeros_like(gap)
    stats = (jnp.where(unb, zero, gap), jnp.where(unb, zero, pres), jnp.where(unb, zero, dres))
    return x, z, slot, code, step, stats
