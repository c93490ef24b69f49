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


def test_spd_solver_unrolled_and_looped_match_numpy():
    """spd_solver's unrolled (n <= 8) and looped (n > 8) Cholesky against numpy's solve, with
    and without a trailing batch axis, for one and several right-hand sides, with a shift; a
    singular matrix gives finite (large) answers, not NaN."""
    from kerrjax._core.linalg import spd_solver

    rng = np.random.default_rng(11)
    for n in (3, 8, 9, 17, 40):
        B, r = 5, 2
        M = rng.normal(size=(B, n, n))
        H = M @ np.swapaxes(M, 1, 2) + 0.1 * np.eye(n)
        rhs = rng.normal(size=(B, n, r))
        want = np.linalg.solve(H + 0.5 * np.eye(n), rhs)
        # batch-last: H (n, n, B), rhs (n, B) and (n, r, B)
        solve = jax.jit(lambda H, v: spd_solver(H, 0.5)(v))
        Hb = jnp.asarray(np.moveaxis(H, 0, -1))
        got = solve(Hb, jnp.asarray(np.moveaxis(rhs, 0, -1)))
        np.testing.assert_allclose(np.moveaxis(got, -1, 0), want, rtol=1e-8, atol=1e-10)
        got1 = solve(Hb, jnp.asarray(np.moveaxis(rhs[:, :, 0], 0, -1)))
        np.testing.assert_allclose(np.moveaxis(got1, -1, 0), want[:, :, 0], rtol=1e-8, atol=1e-10)
        # one matrix (as inside vmap), and vmapped
        got2 = jax.vmap(lambda H, v: spd_solver(H, 0.5)(v))(jnp.asarray(H), jnp.asarray(rhs))
        np.testing.assert_allclose(got2, want, rtol=1e-8, atol=1e-10)
    for n in (4, 12):
        singular = np.ones((n, n))
        x = spd_solver(jnp.asarray(singular))(jnp.ones(n))
        assert np.all(np.isfinite(np.asarray(x)))
