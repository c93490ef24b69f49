"""Small dense linear algebra in plain jnp: an SPD solve, Householder QR, least squares and
singular values, for matrices of a few rows, written so that they fuse under `vmap`.

The same kernels serve one matrix (the single-sample code that `vmap` batches) and batch-last
stacks (the batching rules of section 1), with the batch on trailing axes; why is in the design
notes on the LP kernels (docs/design/lp-kernels.md).
"""

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp

from .safe_math import normalize, safe_norm
from .types import Array, ArrayLike

__all__ = [
    "back_substitute",
    "forward_substitute_t",
    "apply_q",
    "householder",
    "lstsq",
    "max_diagonal",
    "lu_solve",
    "sigma_min",
    "sigma_min_estimate",
    "singular_values",
    "spd_solver",
]

# (the crossover measured by experiments/benchmarks/lp_sizes.py and docs/design/lp-kernels.md)
_UNROLL_MAX = 8


def spd_solver(
    H: Array | Sequence[Sequence[Array]], shift: ArrayLike = 0.0, floor: ArrayLike | None = None
) -> Callable[[Array], Array]:
    """Factor symmetric positive definite matrices `H + shift I` (Cholesky); return `solve(rhs)`.

    Up to 8 × 8 the factorization is unrolled over the (static) matrix size, so that every
    scalar operation is one elementwise operation over the batch. Larger matrices are factored
    by a `lax.fori_loop` over the columns (one rank-one update of the whole batch per column),
    so the program, and its compile time, does not grow with n; no LAPACK call is made, which
    keeps clear of jaxlib's batched-LAPACK thread-pool deadlock (see below).

    **Arguments:**

    - `H`: shape `(n, n, *batch)`, or a nested list `H[i][j]` of arrays of shape `batch` (only
      `i >= j` is read). Without a batch axis (inside `vmap`) `H` is `(n, n)`.
    - `shift`: a scalar or shape `batch`, added to the diagonal.
    - `floor`: pivots are clamped from below at `floor` (default: the dtype's smallest normal
      number), so a singular `H` gives large finite solutions, not NaN.

    **Returns:**

    `solve`, taking `rhs` of shape `(n, *batch)` or `(n, r, *batch)` to `(H + shift I)⁻¹ rhs`.
    """
    n = len(H)
    if n > _UNROLL_MAX:
        Hm = H if isinstance(H, Array) else jnp.stack([jnp.stack(list(row)) for row in H])
        return _looped_spd_solver(Hm, shift, floor)
    if isinstance(H, Array):
        H = [[H[i, j] for j in range(n)] for i in range(n)]
    # Unrolled Cholesky, H = L Lᵀ; L[i, j] are scalars (vectors under the batch axis). XLA fuses
    # cheap producers into each consumer, so H should come from a materialized op (a dot).
    L: dict[tuple[int, int], Array] = {}
    inv_diag: list[Array] = []
    for j in range(n):
        acc = H[j][j] + shift
        for k in range(j):
            acc = acc - L[j, k] * L[j, k]
        d = jnp.sqrt(jnp.maximum(acc, jnp.finfo(acc.dtype).tiny if floor is None else floor))
        L[j, j] = d
        inv_diag.append(1.0 / d)
        for i in range(j + 1, n):
            acc = H[i][j]
            for k in range(j):
                acc = acc - L[i, k] * L[j, k]
            L[i, j] = acc * inv_diag[j]

    def solve(rhs):
        y: list[Array] = []
        for i in range(n):
            acc = rhs[i]
            for k in range(i):
                acc = acc - L[i, k] * y[k]
            y.append(acc * inv_diag[i])
        x: dict[int, Array] = {}
        for i in reversed(range(n)):
            acc = y[i]
            for k in range(i + 1, n):
                acc = acc - L[k, i] * x[k]
            x[i] = acc * inv_diag[i]
        return jnp.stack([x[i] for i in range(n)])

    return solve


def _looped_spd_solver(H, shift, floor):
    """`spd_solver` for large n: right-looking Cholesky and the two triangular solves as
    `lax.fori_loop`s over the columns, each step one vectorized update of the whole batch."""
    n, batch = H.shape[0], H.shape[2:]
    dt = H.dtype
    nb = len(batch)
    eye = jnp.eye(n, dtype=dt).reshape((n, n) + (1,) * nb)
    floor = jnp.finfo(dt).tiny if floor is None else floor
    idx = jnp.arange(n).reshape((n,) + (1,) * nb)

    def factor_step(j, carry):
        A, L = carry
        col = A[:, j]  # (n, *batch): column j of the remaining (Schur complement) matrix
        d = jnp.sqrt(jnp.maximum(col[j], floor))
        lj = jnp.where(idx > j, col / d, jnp.where(idx == j, d, 0.0))
        L = L.at[:, j].set(lj)
        return A - lj[:, None] * lj[None, :], L

    A0 = H + jnp.asarray(shift, dt) * eye
    _, L = jax.lax.fori_loop(0, n, factor_step, (A0, jnp.zeros_like(A0)))
    inv_diag = 1.0 / jnp.diagonal(L, axis1=0, axis2=1)  # (*batch, n)
    inv_diag = jnp.moveaxis(inv_diag, -1, 0)  # (n, *batch)

    def solve(rhs):
        extra = (1,) * (rhs.ndim - 1 - nb)  # the right-hand sides' own axis, if any

        def lift(v):  # (n, *batch) -> (n, [1], *batch)
            return v.reshape((n,) + extra + batch)

        ridx = idx.reshape((n,) + extra + (1,) * nb)

        def forward(j, r):  # L y = rhs, column by column
            yj = r[j] * inv_diag[j].reshape(extra + batch)
            r = r - jnp.where(ridx > j, lift(L[:, j]) * yj[None], 0.0)
            return r.at[j].set(yj)

        def backward(k, r):  # Lᵀ x = y, from the last row up
            j = n - 1 - k
            xj = r[j] * inv_diag[j].reshape(extra + batch)
            r = r - jnp.where(ridx < j, lift(L[j]) * xj[None], 0.0)
            return r.at[j].set(xj)

        y = jax.lax.fori_loop(0, n, forward, rhs)
        return jax.lax.fori_loop(0, n, backward, y)

    return solve


def max_diagonal(H: Array) -> Array:
    """The largest diagonal entry of `H`, shape `(n, n, *batch)` -> `batch`."""
    return jnp.max(jnp.diagonal(H, axis1=0, axis2=1), axis=-1)


# Small dense linear algebra in plain jnp (no LAPACK custom calls).
#
# jaxlib's batched LAPACK kernels on CPU split a vmapped batch over XLA's intra-op thread pool
# and block a pool thread until the pieces are done (`ParallelBatchMap`). When two independent
# batched calls (e.g. the QR of the solve and the SVD of the diagnostics) run at once on a pool
# with as many threads as there are calls in flight (2 on a 2-core machine), both wait for work
# that no free thread can run: the process deadlocks at 0 % CPU (seen with 1,024 trajectories).
# The matrices here are at most 9 × 7, so unrolled Householder QR, substitution and one-sided
# Jacobi are short elementwise programs that fuse under vmap, and nothing blocks.


def _reflect(v, beta, x):
    """`H x = x - β v (vᵀx)` for one reflector: `v` of shape `(m, *batch)`, `β` of shape
    `batch`, `x` of shape `(m, *cols, *batch)` (any number of column axes)."""
    extra = (1,) * (x.ndim - v.ndim)
    vx = v.reshape(v.shape[:1] + extra + v.shape[1:])
    return x - vx * (beta.reshape(extra + beta.shape) * jnp.sum(vx * x, axis=0))[None]


def householder(a, b=None):
    """Householder QR, `Qᵀ a = [R; 0]`, applied to `b` if given.

    One kernel for a single matrix and for a batch-last stack: every step is an elementwise
    operation over the trailing batch axes, so under `vmap` (or with an explicit batch axis) it
    fuses instead of calling LAPACK per matrix.

    **Arguments:**

    - `a`: shape `(m, n, *batch)` with `m >= n`.
    - `b`: optional, shape `(m, *cols, *batch)`.

    **Returns:**

    `(vs, betas, r, qtb)`: the `n` reflectors `H_k = I - β_k v_k v_kᵀ` (`v_k` of shape
    `(m, *batch)`, zero above row `k`; `β_k` of shape `batch`), the upper-triangular `R` of shape
    `(n, n, *batch)`, and the first `n` rows of `Qᵀ b` (`None` without `b`). A zero column
    gives `β_k = 0` (no reflection), with finite values and gradients.
    """
    m, n = a.shape[:2]
    batch = a.shape[2:]
    rows = jnp.arange(m).reshape((m,) + (1,) * len(batch))
    vs, betas = [], []
    for k in range(n):
        x = jnp.where(rows >= k, a[:, k], 0.0)  # (m, *batch)
        nx = safe_norm(x, axis=0)
        alpha = -jnp.where(a[k, k] >= 0, 1.0, -1.0) * nx
        v = x.at[k].add(-alpha)
        vv = jnp.sum(v * v, axis=0)  # (the closed form 2 |x| (|x| + |x_k|) fused worse)
        beta = jnp.where(vv > 0, 2.0 / jnp.where(vv > 0, vv, 1.0), 0.0)
        a = _reflect(v, beta, a)
        if b is not None:
            b = _reflect(v, beta, b)
        vs.append(v)
        betas.append(beta)
    upper = (jnp.arange(n)[:, None] <= jnp.arange(n)[None, :]).reshape((n, n) + (1,) * len(batch))
    return vs, betas, jnp.where(upper, a[:n], 0.0), None if b is None else b[:n]


def apply_q(vs, betas, x):
    """`Q x = H_0 H_1 … H_{n-1} x` for the reflectors of `householder`; `x` has shape
    `(m, *cols, *batch)` (`x = I` gives Q itself)."""
    for v, beta in zip(reversed(vs), reversed(betas), strict=True):
        x = _reflect(v, beta, x)
    return x


def _nonzero(d):
    # a zero pivot (exactly singular block) gives huge finite rates rather than inf/NaN; the
    # singularity event stops the solve before that matters
    return jnp.where(d == 0, jnp.finfo(d.dtype).tiny, d)


def back_substitute(r, c):
    """Solve `R x = c` for upper-triangular `R` (n × n), unrolled."""
    n = r.shape[0]
    x = [None] * n
    for i in reversed(range(n)):
        acc = c[i]
        for j in range(i + 1, n):
            acc = acc - r[i, j] * x[j]
        x[i] = acc / _nonzero(r[i, i])
    return jnp.stack(x)


def forward_substitute_t(r, c):
    """Solve `Rᵀ z = c` for upper-triangular `R` (n × n), unrolled."""
    n = r.shape[0]
    z = [None] * n
    for i in range(n):
        acc = c[i]
        for j in range(i):
            acc = acc - r[j, i] * z[j]
        z[i] = acc / _nonzero(r[i, i])
    return jnp.stack(z)


def lu_solve(a, b):
    """Solve the square system `a x = b` by Gaussian elimination with partial pivoting, as
    LAPACK's `getrf`/`getrs` do, in plain XLA operations (unrolled; `a` is small, n × n).

    For code that runs on several CPU devices at once, where a batched LAPACK call can deadlock
    XLA's CPU runtime (docs/design/sharding.md). As LAPACK's, the answer of an exactly singular
    system is not finite (a zero pivot divides), which callers test for.
    """
    n = a.shape[0]
    m = jnp.concatenate([a, b[:, None]], 1)
    rows = jnp.arange(n)
    for k in range(n - 1):
        p = k + jnp.argmax(jnp.abs(m[k:, k]))
        swap = jnp.where(rows == k, p, jnp.where(rows == p, k, rows))
        m = m[swap]
        f = m[k + 1 :, k] / m[k, k]
        m = m.at[k + 1 :].add(-f[:, None] * m[k])
    x = [None] * n
    for i in reversed(range(n)):
        acc = m[i, n]
        for j in range(i + 1, n):
            acc = acc - m[i, j] * x[j]
        x[i] = acc / m[i, i]
    return jnp.stack(x)


def lstsq(a, b):
    """Least-squares (m ≥ n) or minimum-norm (m < n) solution of `a x = b` by Householder QR.

    `a` is a small (m × n) matrix, `b` shape `(m,)`. Never forms the normal equations.
    """
    m, n = a.shape
    if m >= n:
        _, _, r, qtb = householder(a, b)
        return back_substitute(r, qtb)
    # aᵀ = Q [R; 0]: the minimum-norm solution is x = Q [R⁻ᵀ b; 0]
    vs, betas, r, _ = householder(a.T)
    return apply_q(
        vs, betas, jnp.concatenate([forward_substitute_t(r, b), jnp.zeros(n - m, a.dtype)])
    )


def sigma_min(a, sweeps=8):
    """Smallest singular value of a small `a` (m × n, m ≥ n) by one-sided (Hestenes) Jacobi.

    Plane rotations `V` orthogonalize the columns of `a V`; the singular values are then the
    column norms. For any number of sweeps `min_i ‖a V e_i‖ ≥ σ_min` (an upper bound that
    converges quadratically); 8 sweeps reach rounding level for 9 × 7. No gradient (stopped).
    """
    return jnp.min(singular_values(a, sweeps))


def singular_values(a, sweeps=8):
    """The column norms of `a V` after one-sided Jacobi: the singular values of `a` (with
    zeros for the surplus columns when `a` has more columns than rows), unsorted."""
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
    """Cheap upper bound on `σ_min(a)` (m × n, m ≥ n) that is sharp near a singularity.

    Inverse iteration on the Gram matrix `aᵀa` (unrolled Cholesky and triangular solves) gives
    an approximate smallest right singular vector `x`; returns `‖a x‖ ≥ σ_min` (never below the
    true value, so the singularity event cannot fire early). Each iteration shrinks the angle to
    the singular vector by `(σ_min/σ_2)²`, so four are plenty when `σ_min` is small, which is
    when it matters. Evaluated at every step end by `roll`'s event. No gradient.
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
