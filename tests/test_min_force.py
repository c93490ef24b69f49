"""The minimum contact force (Boyd & Wegbreit 2007) against cvxpy + Clarabel and by hand."""

import warnings

import cvxpy as cp
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from grasp_refs import SHAPE_ERRORS
from test_cones import K_FINGERS, random_geometry

import kerrjax as kj

R = kj.GraspResults
COUNT = 100


def rows(g, model):
    W = kj.grasp_matrix(g["p"], g["frames"], model)
    J = kj.hand_jacobian(g["p"], g["frames"], model, g["o"], g["a"])
    A, P = kj.torque_constraints(J, -4.0 * g["tau"], 4.0 * g["tau"])
    return W, -W @ g["u"], A, P, jnp.asarray(g["mu"])


def cvxpy_min_force(W, F, A, P, mu, model):
    W, F, A, P, mu = (np.asarray(v, float) for v in (W, F, A, P, mu))
    n = W.shape[1]
    C, t = cp.Variable(n), cp.Variable()
    A_f = np.asarray(
        kj.friction_constraints(model, mu, 0.1, num_contacts=K_FINGERS, pyramid=False)[0]
    )
    cons = [W @ C + F == 0, A_f @ C >= 0, A @ C >= P]
    for j, (ix, iy, i_n) in enumerate(kj.friction_cones(model, mu, num_contacts=K_FINGERS).index):
        cons += [cp.SOC(mu[j] * C[i_n], cp.hstack([C[ix], C[iy]])), C[i_n] <= t]
    problem = cp.Problem(cp.Minimize(t), cons)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    status = cp.OPTIMAL if problem.status == cp.OPTIMAL_INACCURATE else problem.status
    return status, problem.value


@pytest.mark.parametrize("model", ["point", "soft"])
def test_matches_cvxpy_clarabel(model):
    rng = np.random.default_rng(11 if model == "point" else 12)
    data = [rows(random_geometry(rng, model), model) for _ in range(COUNT)]
    W, F, A, P, mu = (jnp.stack([d[i] for d in data]) for i in range(5))
    sol = jax.jit(
        jax.vmap(lambda W, F, A, P, mu: kj.min_contact_force(W, F, model, mu, mu_t=0.1, A=A, P=P))
    )(W, F, A, P, mu)
    verdicts = set()
    idx = np.asarray(kj.friction_cones(model, 0.5, num_contacts=K_FINGERS).index)
    for i in range(COUNT):
        status, t_ref = cvxpy_min_force(W[i], F[i], A[i], P[i], mu[i], model)
        code = int(sol.result._value[i])
        if status == cp.INFEASIBLE:
            assert code == R.infeasible._value and float(sol.force[i]) == np.inf, (i, code)
            verdicts.add("infeasible")
            continue
        assert status == cp.OPTIMAL and code == R.successful._value, (i, status, code)
        verdicts.add("optimal")
        t = float(sol.force[i])
        assert abs(t - t_ref) <= 1e-7 * max(1.0, abs(t_ref)), (i, t, t_ref)
        C = np.asarray(sol.C[i])
        np.testing.assert_allclose(W[i] @ C, -F[i], atol=1e-9 * (1 + np.abs(F[i]).max()))
        assert np.all(A[i] @ C >= P[i] - 1e-7)
        c_n = C[idx[:, 2]]
        np.testing.assert_allclose(np.max(c_n), t, rtol=1e-7, atol=1e-9)
        assert np.all(mu[i] * c_n - np.linalg.norm(C[idx[:, :2]], axis=1) >= -1e-7)
    assert verdicts == {"optimal", "infeasible"}, verdicts


def test_by_hand_and_derivatives():
    # Two antipodal point contacts hold a unit weight against gravity by friction alone: each
    # carries 1/2 tangentially, so c_n = 1/(2μ) at the least, and t* = 1/(2μ).
    p = jnp.array([[1.0, 0, 0], [-1.0, 0, 0]])
    frames = jax.vmap(kj.contact_frame)(-p)
    W = kj.grasp_matrix(p, frames, "point")
    F = jnp.array([0, 0, -1.0, 0, 0, 0])

    def force(W, F, mu):
        return kj.min_contact_force(W, F, "point", mu, null_dim=1).force

    f = jax.jit(force)
    for mu in (0.25, 0.5, 2.0):
        np.testing.assert_allclose(f(W, F, jnp.asarray(mu)), 1 / (2 * mu), rtol=1e-8)
    # dt*/dμ = -1/(2μ²); dt*/dF against central differences
    g_mu = jax.grad(force, argnums=2)(W, F, jnp.asarray(0.5))
    np.testing.assert_allclose(g_mu, -2.0, rtol=1e-6)
    # dt*/dF against central differences, on a random (non-degenerate) three-finger grasp:
    # the symmetric grasp above has more active constraints than variables
    g = random_geometry(np.random.default_rng(11), "point")
    W3, F3, A3, P3, mu3 = rows(g, "point")

    def force3(F):
        return kj.min_contact_force(W3, F, "point", mu3, A=A3, P=P3).force

    assert np.isfinite(force3(F3))
    g_F = jax.grad(force3)(F3)
    eps = 1e-5
    dF = jnp.asarray(np.random.default_rng(6).normal(size=6))
    fd = (force3(F3 + eps * dF) - force3(F3 - eps * dF)) / (2 * eps)
    np.testing.assert_allclose(jnp.sum(g_F * dF), fd, rtol=1e-5, atol=1e-8)
    # a moment about the contacts' axis cannot be balanced (W has rank 5)
    bad = kj.min_contact_force(W, F.at[3].set(1.0), "point", 0.5)
    assert bad.result == R.unbalanced and float(bad.force) == np.inf
    nan = kj.min_contact_force(W, F.at[0].set(jnp.nan), "point", 0.5)
    assert nan.result == R.nonfinite
    with pytest.raises(ValueError, match="mu_t"):
        kj.min_contact_force(kj.grasp_matrix(p, frames, "soft"), F, "soft", 0.5)
    with pytest.raises(ValueError, match="together"):
        kj.min_contact_force(W, F, "point", 0.5, A=jnp.zeros((1, 6)))
    with pytest.raises(SHAPE_ERRORS, match="F"):
        kj.min_contact_force(W, F[:5], "point", 0.5)
