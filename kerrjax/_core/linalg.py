"""Small dense linear algebra in plain jnp: an SPD solve, Householder QR, least squares and
singular values, written for matrices of a few rows so that they fuse under ``vmap``.

SPD solves laid out for batching:

``jnp.linalg.cholesky`` on a batch of tiny matrices runs one LAPACK call per matrix on the CPU.
For the few-variable LPs of eq. 14 we instead unroll the factorisation over the (static) matrix
size, so that every scalar operation becomes one elementwise operation over the whole ``vmap``
batch, which XLA fuses. Larger matrices fall back to LAPACK.
"""

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl

from .safe_math import normalize, safe_norm

__all__ = [
    "back_substitute",
    "forward_substitute_t",
    "householder",
    "lstsq",
    "sigma_min",
    "sigma_min_estimate",
    "singular_values",
    "spd_solver",
]

_UNROLL_MAX = 16


def spd_solver(H, shift=0.0, floor=None):
    """Factor a batch of symmetric positive definite matrices ``H + shift I``; return
    ``solve(rhs)``.

    Batch-last layout: ``H`` is an (n, n, B) array or a nested list ``H[i][j]`` of (B,) arrays
    (only ``i >= j`` is read); ``shift`` a scalar or (B,); ``rhs`` has shape (n, B) or (n, r, B).
    Without a batch axis (inside ``vmap``) ``H`` is (n, n) and ``rhs`` (n,). Pivots are clamped
    from below at ``floor`` (default: the dtype's smallest normal number), so a singular ``H``
    gives large finite solutions, not NaN. ``floor`` applies to the unrolled path only.
    """
    n = len(H)
    if n > _UNROLL_MAX:
        Hm = jnp.stack([jnp.stack(list(row)) for row in H]) if isinstance(H, list) else H
        Hm = Hm + shift * jnp.eye(n, dtype=Hm.dtype)[:, :, None]
        factor = jsl.cho_factor(jnp.moveaxis(Hm, -1, 0), lower=True)

        def solve_lapack(rhs):
            r = jnp.moveaxis(rhs, -1, 0)
            return jnp.moveaxis(jsl.cho_solve(factor, r), 0, -1)

        return solve_lapack
    # Unrolled Cholesky, H = L Lᵀ; L[i][j] are scalars (vectors under the batch axis). XLA fuses
    # cheap producers into each consumer, so H should come from a materialized op (a dot).
    L = [[None] * n for _ in range(n)]
    inv_diag = [None] * n
    for j in range(n):
        acc = H[j][j] + shift
        for k in range(j):
            acc = acc - L[j][k] * L[j][k]
        d = jnp.sqrt(jnp.maximum(acc, jnp.finfo(acc.dtype).tiny if floor is None else floor))
        L[j][j] = d
        inv_diag[j] = 1.0 / d
        for i in range(j + 1, n):
            acc = H[i][j]
            for k in range(j):
                acc = acc - L[i][k] * L[j][k]
            L[i][j] = acc * inv_diag[j]

    def solve(rhs):
        r = rhs
        y = [None] * n
        for i in range(n):
            acc = r[i]
            for k in range(i):
                acc = acc - L[i][k] * y[k]
            y[i] = acc * inv_diag[i]
        x = [None] * n
        for i in reversed(range(n)):
            acc = y[i]
            for k in range(i + 1, n):
                acc = acc - L[k][i] * x[k]
            x[i] = acc * inv_diag[i]
        return jnp.stack(x)

    return solve


# Small dense linear algebra in plain jnp (no LAPACK custom calls).
#
# jaxlib's batched LAPACK kernels on CPU split a vmapped batch over XLA's intra-op thread pool
# and block a pool thread until the pieces are done (`ParallelBatchMap`). When two independent
# batched calls (e.g. the QR of the solve and the SVD of the diagnostics) run at once on a pool
# with as many threads as there are calls in flight (2 on a 2-core machine), both wait for work
# that no free thread can run: the process deadlocks at 0 % CPU (seen with 1,024 trajectories).
# The matrices here are at most 9 × 7, so unrolled Householder QR, substitution and one-sided
# Jacobi are short elementwise programs that fuse under vmap, and nothing blocks.


def householder(a, b=None):
    """Householder QR of ``a`` (m × n, m ≥ n), applied to ``b`` (m, ...) if given.

    Returns ``(vs, betas, r, qtb)``: the reflectors ``H_k = I − β_k v_k v_kᵀ`` (``v_k`` zero above
    row ``k``), the upper-triangular ``R`` (n × n) with ``Qᵀa = [R; 0]``, and ``Qᵀb``.
    """
    m, n = a.shape
    vs, betas = [], []
    for k in range(n):
        x = a[k:, k]
        nx = safe_norm(x)
        alpha = -jnp.where(x[0] >= 0, 1.0, -1.0) * nx
        v = x.at[0].add(-alpha)
        vv = 2.0 * nx * (nx + jnp.abs(x[0]))  # = v·v
        beta = jnp.where(vv > 0, 2.0 / jnp.where(vv > 0, vv, 1.0), 0.0)
        v = jnp.concatenate([jnp.zeros(k, a.dtype), v])
        a = a - beta * jnp.outer(v, v @ a)
        if b is not None:
            b = b - beta * (jnp.outer(v, v @ b) if b.ndim == 2 else v * (v @ b))
        vs.append(v)
        betas.append(beta)
    return vs, betas, jnp.triu(a[:n]), None if b is None else b[:n]


def _nonzero(d):
    # a zero pivot (exactly singular block) gives huge finite rates rather than inf/NaN; the
    # singularity event stops the solve before that matters
    return jnp.where(d == 0, jnp.finfo(d.dtype).tiny, d)


def back_substitute(r, c):
    """Solve ``R x = c`` for upper-triangular ``R`` (n × n), unrolled."""
    n = r.shape[0]
    x = [None] * n
    for i in reversed(range(n)):
        acc = c[i]
        for j in range(i + 1, n):
            acc = acc - r[i, j] * x[j]
        x[i] = acc / _nonzero(r[i, i])
    return jnp.stack(x)


def forward_substitute_t(r, c):
    """Solve ``Rᵀ z = c`` for upper-triangular ``R`` (n × n), unrolled."""
    n = r.shape[0]
    z = [None] * n
    for i in range(n):
        acc = c[i]
        for j in range(i):
            acc = acc - r[j, i] * z[j]
        z[i] = acc / _nonzero(r[i, i])
    return jnp.stack(z)


def lstsq(a, b):
    """Least-squares (m ≥ n) or minimum-norm (m < n) solution of ``a x = b`` by Householder QR.

    ``a`` is a small (m × n) matrix, ``b`` shape ``(m,)``. Never forms the normal equations.
    """
    m, n = a.shape
    if m >= n:
        _, _, r, qtb = householder(a, b)
        return back_substitute(r, qtb)
    # aᵀ = Q [R; 0]: the minimum-norm solution is x = Q [R⁻ᵀ b; 0]
    vs, betas, r, _ = householder(a.T)
    x = jnp.concatenate([forward_substitute_t(r, b), jnp.zeros(n - m, a.dtype)])
    for v, beta in zip(reversed(vs), reversed(betas), strict=True):
        x = x - beta * v * (v @ x)
    return x


def sigma_min(a, sweeps=8):
    """Smallest singular value of a small ``a`` (m × n, m ≥ n) by one-sided (Hestenes) Jacobi.

    Plane rotations ``V`` orthogonalise the columns of ``a V``; the singular values are then the
    column norms. For any number of sweeps ``min_i ‖a V e_i‖ ≥ σ_min`` (an upper bound that
    converges quadratically); 8 sweeps reach rounding level for 9 × 7. No gradient (stopped).
    """
    return jnp.min(singular_values(a, sweeps))


def singular_values(a, sweeps=8):
    """The column norms of ``a V`` after one-sided Jacobi: the singular values of ``a`` (with
    zeros for the surplus columns when ``a`` has more columns than rows), unsorted."""
    a = jax.lax.stop_gradient(a)
    n = a.shape[1]
    pairs = [(p, q) for p in range(n - 1) for q in range(p + 1, n)]

    def sweep(_, cols):
        cols = list(cols)
        for p, q in pairs:
            cp, cq = cols[p], cols[q]
            alpha, beta, gamma = cp @ cp, cq @ cq, cp @ cq
            ok = gamma != 0
            zeta = (beta - alpha) / (2.0 * jnp.where(ok, gamma, 1.0))
            t = jnp.where(zeta >= 0, 1.0, -1.0) / (jnp.abs(zeta) + jnp.sqrt(1.0 + zeta * zeta))
            t = jnp.where(ok, t, 0.0)
            c = 1.0 / jnp.sqrt(1.0 + t * t)
            s = c * t
            cols[p], cols[q] = c * cp - s * cq, s * cp + c * cq
        return tuple(cols)

    cols = jax.lax.fori_loop(0, sweeps, sweep, tuple(a[:, i] for i in range(n)))
    return jnp.sqrt(jnp.stack([c @ c for c in cols]))


def sigma_min_estimate(a, iterations=4):
    """Cheap upper bound on ``σ_min(a)`` (m × n, m ≥ n) that is sharp near a singularity.

    Inverse iteration on the Gram matrix ``aᵀa`` (unrolled Cholesky and triangular solves) gives
    an approximate smallest right singular vector ``x``; returns ``‖a x‖ ≥ σ_min`` (never below the
    true value, so the singularity event cannot fire early). Each iteration shrinks the angle to
    the singular vector by ``(σ_min/σ_2)²``, so four are plenty when ``σ_min`` is small, which is
    when it matters. Evaluated at every step end by :func:`roll`'s event. No gradient.
    """
    a = jax.lax.stop_gradient(a)
    n = a.shape[1]
    g = a.T @ a
    floor = jnp.finfo(a.dtype).eps * jnp.trace(g) + jnp.finfo(a.dtype).tiny
    solve = spd_solver(g, floor=floor)
    x = jnp.ones(n, a.dtype)
    for _ in range(iterations):
        w = solve(x)
        x = normalize(w)
    return safe_norm(a @ x)
