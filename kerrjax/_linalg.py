"""Small dense SPD solves laid out for batching.

``jnp.linalg.cholesky`` on a batch of tiny matrices runs one LAPACK call per matrix on the CPU.
For the few-variable LPs of eq. 14 we instead unroll the factorisation over the (static) matrix
size, so that every scalar operation becomes one elementwise operation over the whole ``vmap``
batch, which XLA fuses. Larger matrices fall back to LAPACK.
"""

import jax.numpy as jnp
import jax.scipy.linalg as jsl

_UNROLL_MAX = 16


def spd_solver(H):
    """Factor the symmetric positive definite (n, n) matrix ``H``; return ``solve(rhs)``.

    ``rhs`` has shape (n,) or (n, r). The caller adds any regularisation.
    """
    n = H.shape[-1]
    if n > _UNROLL_MAX:
        factor = jsl.cho_factor(H, lower=True)
        return lambda rhs: jsl.cho_solve(factor, rhs)
    # Unrolled Cholesky, H = L Lᵀ; L[i][j] are scalars (vectors under vmap).
    L = [[None] * n for _ in range(n)]
    inv_diag = [None] * n
    for j in range(n):
        acc = H[j, j]
        for k in range(j):
            acc = acc - L[j][k] * L[j][k]
        d = jnp.sqrt(jnp.maximum(acc, jnp.finfo(H.dtype).tiny))
        L[j][j] = d
        inv_diag[j] = 1.0 / d
        for i in range(j + 1, n):
            acc = H[i, j]
            for k in range(j):
                acc = acc - L[i][k] * L[j][k]
            L[i][j] = acc * inv_diag[j]

    def solve(rhs):
        vec = rhs.ndim == 1
        r = rhs[:, None] if vec else rhs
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
        out = jnp.stack(x)
        return out[:, 0] if vec else out

    return solve
