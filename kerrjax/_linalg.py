"""Small dense SPD solves laid out for batching.

``jnp.linalg.cholesky`` on a batch of tiny matrices runs one LAPACK call per matrix on the CPU.
For the few-variable LPs of eq. 14 we instead unroll the factorisation over the (static) matrix
size, so that every scalar operation becomes one elementwise operation over the whole ``vmap``
batch, which XLA fuses. Larger matrices fall back to LAPACK.
"""

import jax.numpy as jnp
import jax.scipy.linalg as jsl

_UNROLL_MAX = 16


def spd_solver(H, shift=0.0):
    """Factor a batch of symmetric positive definite matrices ``H + shift I``; return
    ``solve(rhs)``.

    Batch-last layout: ``H`` is an (n, n, B) array or a nested list ``H[i][j]`` of (B,) arrays
    (only ``i >= j`` is read); ``shift`` a scalar or (B,); ``rhs`` has shape (n, B) or (n, r, B).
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
    # cheap producers into each consumer, so H should come from a materialised op (a dot).
    L = [[None] * n for _ in range(n)]
    inv_diag = [None] * n
    for j in range(n):
        acc = H[j][j] + shift
        for k in range(j):
            acc = acc - L[j][k] * L[j][k]
        d = jnp.sqrt(jnp.maximum(acc, jnp.finfo(acc.dtype).tiny))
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
