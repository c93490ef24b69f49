"""Programs past the small grasps the unrolled kernels were built for (issue 19, item 3): many
soft contacts in `internal_forces` and dense LPs in `solve_lp`, against scipy HiGHS, under
jit, vmap and grad. (Compile and solve times are in experiments/benchmarks/lp_sizes.py.)"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
from grasp_refs import margin_lp_highs
from scipy.optimize import linprog

import kerrjax as kj

R = kj.GraspResults


def _soft_grasp(k, seed):
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(k, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    frames = np.stack([np.asarray(kj.contact_frame(-v)) for v in u])
    W = np.asarray(kj.grasp_matrix(u, frames, "soft"))
    mu = rng.uniform(0.3, 0.8, k)
    A, P = kj.stack_constraints(
        kj.friction_constraints("soft", mu, 0.2, num_contacts=k),
        kj.normal_force_limits("soft", 10.0, num_contacts=k),
    )
    return W, rng.normal(size=6), np.asarray(A), np.asarray(P)


def test_many_soft_contacts_against_highs_under_jit_vmap_and_grad():
    """20 soft contacts (80 unknowns, 74-dimensional null space, 160 rows): d* and C* against
    HiGHS for three grasps under vmap, both methods; the gradient of d* in F against central
    differences of HiGHS's d*."""
    k = 20
    grasps = [_soft_grasp(k, seed) for seed in range(3)]
    W, F, A, P = (jnp.asarray(np.stack(v)) for v in zip(*grasps))
    for method in ("active_set", "ipm"):
        solve = jax.jit(jax.vmap(functools.partial(kj.internal_forces, method=method)))
        sol = solve(W, F, A, P)
        for i, (Wi, Fi, Ai, Pi) in enumerate(grasps):
            d_ref = margin_lp_highs(Wi, Fi, Ai, Pi)[0]
            assert int(sol.result._value[i]) == R.successful._value
            np.testing.assert_allclose(sol.d[i], d_ref, rtol=1e-7, atol=1e-9)
            assert np.min(Ai @ np.asarray(sol.C[i]) - Pi) >= d_ref - 1e-7
            np.testing.assert_allclose(Wi @ np.asarray(sol.C[i]), -Fi, atol=1e-9)
    Wi, Fi, Ai, Pi = grasps[0]
    g = jax.jit(jax.grad(lambda F: kj.internal_forces(Wi, F, Ai, Pi).d))(jnp.asarray(Fi))
    eps = 1e-6
    d_of = lambda F: margin_lp_highs(Wi, F, Ai, Pi)[0]  # noqa: E731
    fd = [(d_of(Fi + eps * e) - d_of(Fi - eps * e)) / (2 * eps) for e in np.eye(6)]
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6)


def test_fifty_soft_contacts_against_highs():
    """50 soft contacts (200 unknowns, 400 rows), the issue's upper size: d* against HiGHS."""
    W, F, A, P = _soft_grasp(50, 7)
    sol = kj.internal_forces(W, F, A, P, distance="euclidean")
    d_ref = margin_lp_highs(W, F, A, P, distance="euclidean")[0]
    assert sol.result == R.successful
    np.testing.assert_allclose(sol.d, d_ref, rtol=1e-7, atol=1e-9)


def _highs(c, G, h):
    return linprog(c, A_ub=-G, b_ub=-h, bounds=[(None, None)] * len(c), method="highs")


def test_dense_lps_against_highs_all_verdicts():
    """Dense LPs of 120 variables and 240 rows (past every unrolled kernel: the looped
    factorization and einsum products) against HiGHS: bounded ones (value, both methods),
    an infeasible one (a Farkas certificate) and an unbounded one (an improving ray)."""
    rng = np.random.default_rng(5)
    n, m = 120, 240
    G = rng.normal(size=(m, n))
    x = rng.normal(size=n)
    h = G @ x - rng.random(m)
    c = G.T @ rng.random(m)
    ref = _highs(c, G, h)
    assert ref.status == 0
    for method, x0 in (("ipm", None), ("active_set", x)):
        sol = kj.solve_lp(c, G, h, x0=x0, method=method)
        assert sol.result == R.successful
        np.testing.assert_allclose(sol.value, ref.fun, rtol=1e-8)
        assert np.min(G @ np.asarray(sol.x) - h) >= -1e-8
    # infeasible: two opposite copies of one row with incompatible bounds
    Gi = np.vstack([G, G[:1], -G[:1]])
    hi = np.concatenate([h, [1.0 + G[0] @ x], [1.0 - G[0] @ x]])
    assert _highs(c, Gi, hi).status == 2
    sol = kj.solve_lp(c, Gi, hi, method="ipm")
    assert sol.result == R.infeasible
    z = np.asarray(sol.z)
    assert np.all(z >= -1e-9) and z @ hi > 0
    np.testing.assert_allclose(Gi.T @ z, 0.0, atol=1e-7)
    # unbounded: rows that all allow a ray d with cᵀd < 0
    d = rng.normal(size=n)
    Gu = G * np.sign(G @ d)[:, None]
    hu = Gu @ x - rng.random(m)
    assert _highs(-d, Gu, hu).status == 3
    sol = kj.solve_lp(-d, Gu, hu, method="ipm")
    assert sol.result == R.unbounded
    ray = np.asarray(sol.x)
    assert -d @ ray < 0 and np.min(Gu @ ray) >= -1e-9
