"""The shared core's small dense linear algebra against numpy's LAPACK."""

import jax
import jax.numpy as jnp
import numpy as np

from kerrjax._core.linalg import lu_solve


def test_lu_solve_matches_numpy_and_flags_singular_systems():
    """kerrjax._core.linalg.lu_solve (LAPACK-free partial pivoting) against numpy's LAPACK
    solve on random systems, under jit and vmap; an exactly singular system is not finite."""
    rng = np.random.default_rng(7)
    for n in (1, 2, 5, 9):
        a, b = rng.normal(size=(n, n)), rng.normal(size=n)
        x = jax.jit(lu_solve)(jnp.asarray(a), jnp.asarray(b))
        np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-10, atol=1e-12)
    a, b = rng.normal(size=(6, 4, 4)), rng.normal(size=(6, 4))
    np.testing.assert_allclose(
        jax.vmap(lu_solve)(jnp.asarray(a), jnp.asarray(b)),
        np.linalg.solve(a, b[..., None])[..., 0],
        rtol=1e-10,
        atol=1e-12,
    )
    # a pivot-order case: a zero leading entry needs the row swap
    a = jnp.array([[0.0, 1.0], [1.0, 0.0]])
    np.testing.assert_allclose(lu_solve(a, jnp.array([2.0, 3.0])), [3.0, 2.0])
    assert not np.all(np.isfinite(lu_solve(jnp.array([[1.0, 2.0], [2.0, 4.0]]), jnp.ones(2))))
