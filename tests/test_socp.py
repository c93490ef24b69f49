"""The SOCP solver against Clarabel (its own Python API), certificates, codes and derivatives."""

import clarabel
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.sparse as sp
from grasp_refs import SHAPE_ERRORS

import kerrjax as kj

R = kj.GraspResults
K = kj.Cones(linear=3, second_order=(3, 4))
N_VARS, N_EQ = 4, 1

# One compiled solver per shape, shared by every batched test.
_solve = jax.jit(jax.vmap(lambda c, G, h: kj.solve_socp(c, G, h, K)))
_solve_eq = jax.jit(jax.vmap(lambda c, G, h, A, b: kj.solve_socp(c, G, h, K, A, b)))


def _interior(rng, count=1):
    """Points strictly inside K, shape (count, m)."""
    out = np.empty((count, K.size))
    out[:, : K.linear] = rng.uniform(0.1, 1.0, (count, K.linear))
    start = K.linear
    for q in K.second_order:
        u = rng.normal(size=(count, q - 1))
        out[:, start] = np.linalg.norm(u, axis=1) + rng.uniform(0.1, 1.0, count)
        out[:, start + 1 : start + q] = u
        start += q
    return out


def _in_cone(v, tol):
    """v ∈ K up to tol (per block)."""
    ok = np.all(v[: K.linear] >= -tol)
    start = K.linear
    for q in K.second_order:
        ok &= v[start] >= np.linalg.norm(v[start + 1 : start + q]) - tol
        start += q
    return bool(ok)


def random_socps(seed, count, kind):
    """Random SOCPs of one kind: "bounded" (x0 strictly feasible, c from a strictly feasible
    dual), "infeasible" (a linear row and a cone that contradict), "unbounded" (an interior ray
    d with cᵀd < 0). Returns (c, G, h, A, b) stacked."""
    rng = np.random.default_rng(seed)
    cs, Gs, hs, As, bs = [], [], [], [], []
    for _ in range(count):
        G = rng.normal(size=(K.size, N_VARS))
        x0 = rng.normal(size=N_VARS)
        s0, z0 = _interior(rng, 2)
        A = rng.normal(size=(N_EQ, N_VARS))
        y0 = rng.normal(size=N_EQ)
        if kind == "unbounded":  # G d strictly inside K: bend each cone's t-row towards d
            d = rng.normal(size=N_VARS)
            Gd = G @ d
            target = _interior(rng)[0]
            G = G + np.outer(target - Gd, d) / (d @ d)
            c = -d + 0.1 * rng.normal(size=N_VARS)
            c = np.where(c @ d < 0, c, -d)
            A, y0 = np.zeros((N_EQ, N_VARS)), np.zeros(N_EQ)
        else:
            c = G.T @ z0 + A.T @ y0
        h = G @ x0 - s0
        if kind == "infeasible":  # row 0: x·g >= 1 + t; first cone's t-row: -x·g >= |u| - ...
            g = G[0]
            G[K.linear] = -g  # t = -g·x - h_t >= |u| >= 0 while g·x >= h_0 = 1
            h[0], h[K.linear] = 1.0, 0.0
        b = A @ x0
        cs.append(c), Gs.append(G), hs.append(h), As.append(A), bs.append(b)
    return tuple(jnp.asarray(np.array(v)) for v in (cs, Gs, hs, As, bs))


def clarabel_solve(c, G, h, A=None, b=None):
    """Clarabel's own API: min cᵀx s.t. -G x + s = -h, s ∈ K (and A x = b first)."""
    c, G, h = (np.asarray(v, float) for v in (c, G, h))
    rows, rhs, cones = [-G], [-h], []
    if A is not None:
        rows.insert(0, np.asarray(A, float))
        rhs.insert(0, np.asarray(b, float))
        cones.append(clarabel.ZeroConeT(len(b)))
    cones.append(clarabel.NonnegativeConeT(K.linear))
    cones += [clarabel.SecondOrderConeT(q) for q in K.second_order]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    n = len(c)
    solver = clarabel.DefaultSolver(
        sp.csc_matrix((n, n)), c, sp.csc_matrix(np.vstack(rows)), np.concatenate(rhs), cones,
        settings,
    )  # fmt: skip
    out = solver.solve()
    status = {
        clarabel.SolverStatus.Solved: "optimal",
        clarabel.SolverStatus.AlmostSolved: "optimal",
        clarabel.SolverStatus.PrimalInfeasible: "infeasible",
        clarabel.SolverStatus.DualInfeasible: "unbounded",
    }[out.status]
    return status, out.obj_val, np.asarray(out.x)


@pytest.fixture(scope="module")
def batches():
    return {
        kind: (data, _solve(*data[:3]), _solve_eq(*data))
        for kind, data in (
            ("bounded", random_socps(0, 60, "bounded")),
            ("infeasible", random_socps(1, 30, "infeasible")),
            ("unbounded", random_socps(2, 30, "unbounded")),
        )
    }


def _check_certificates(c, G, h, A, b, sol, code, eq):
    x, z, y = (np.asarray(v) for v in (sol.x, sol.z, sol.y))
    if code == R.infeasible._value:  # Gᵀz + Aᵀy = 0, hᵀz + bᵀy > 0, z ∈ K
        res = G.T @ z + (A.T @ y if eq else 0.0)
        assert np.linalg.norm(res) <= 1e-7 * np.linalg.norm(G) and _in_cone(z, 1e-9)
        assert h @ z + (b @ y if eq else 0.0) > 0
    elif code == R.unbounded._value:  # G x ∈ K, A x = 0, cᵀx < 0
        assert c @ x < 0 and _in_cone(G @ x, 1e-9)
        if eq:
            assert np.linalg.norm(A @ x) <= 1e-9


@pytest.mark.xdist_group("socp_batches")
def test_matches_clarabel_with_certificates(batches):
    steps = []
    for kind, (data, sol, sol_eq) in batches.items():
        for eq, s in ((False, sol), (True, sol_eq)):
            for i in range(len(data[0])):
                c, G, h, A, b = (np.asarray(v[i]) for v in data)
                status, value, _ = clarabel_solve(c, G, h, *((A, b) if eq else ()))
                code = int(s.result._value[i])
                expect = {"optimal": R.successful, "infeasible": R.infeasible,
                          "unbounded": R.unbounded}[status]  # fmt: skip
                assert code == expect._value, (kind, eq, i, code, status)
                _check_certificates(c, G, h, A, b, jax.tree.map(lambda v, i=i: v[i], s), code, eq)
                if status == "optimal":
                    assert abs(float(s.value[i]) - value) <= 1e-7 * max(1.0, abs(value))
                    x = np.asarray(s.x[i])
                    assert _in_cone(G @ x - h, 1e-8 * (1 + np.abs(h).max()))
                    if eq:
                        np.testing.assert_allclose(A @ x, b, atol=1e-9)
                    # the dual: c = Gᵀz + Aᵀy, z ∈ K, zero gap
                    z, y = np.asarray(s.z[i]), np.asarray(s.y[i])
                    np.testing.assert_allclose(G.T @ z + (A.T @ y if eq else 0), c, atol=1e-7)
                    assert _in_cone(z, 1e-8 * (1 + np.abs(c).max()))
                    steps.append(int(s.stats["num_steps"][i]))
                else:
                    inf = np.inf if status == "infeasible" else -np.inf
                    assert float(s.value[i]) == inf
            for leaf in jax.tree.leaves(s):
                assert not np.any(np.isnan(np.asarray(leaf)))
    assert max(steps) < 40


def test_linear_only_matches_solve_lp():
    # With only linear rows, the SOCP is solve_lp's problem.
    rng = np.random.default_rng(3)
    G = jnp.asarray(rng.normal(size=(8, 3)))
    x0 = rng.normal(size=3)
    h = G @ x0 - rng.uniform(0.1, 1, 8)
    c = G.T @ rng.uniform(0, 1, 8)
    sol = kj.solve_socp(c, G, h, kj.Cones(linear=8))
    ref = kj.solve_lp(c, G, h)
    assert sol.result == R.successful and ref.result == R.successful
    np.testing.assert_allclose(sol.value, ref.value, rtol=1e-9)
    np.testing.assert_allclose(sol.x, ref.x, atol=1e-7)


def _well_posed(seed):
    """An SOCP with a known unique, strictly complementary optimum (x*, z*): the first linear
    row and one boundary ray of each cone active, with opposite z rays. Returns (c, G, h, A, b)
    and (x*, z*, y*)."""
    rng = np.random.default_rng(seed)
    G, A = rng.normal(size=(K.size, N_VARS)), rng.normal(size=(N_EQ, N_VARS))
    x, y = rng.normal(size=N_VARS), rng.normal(size=N_EQ)
    s, z = np.zeros(K.size), np.zeros(K.size)
    s[1 : K.linear] = rng.uniform(0.5, 1.0, K.linear - 1)
    z[0] = rng.uniform(0.5, 1.0)
    for start, q in K.blocks():
        u = rng.normal(size=q - 1)
        u /= np.linalg.norm(u)
        a, b = rng.uniform(0.5, 1.5, 2)
        s[start : start + q], z[start : start + q] = a * np.r_[1, u], b * np.r_[1, -u]
    data = tuple(jnp.asarray(v) for v in (G.T @ z + A.T @ y, G, G @ x - s, A, A @ x))
    return data, (x, z, y)


def test_known_optimum_and_derivatives_against_finite_differences():
    (c, G, h, A, b), (x_star, z_star, y_star) = _well_posed(0)
    tol = 1e-12  # (z converges as the square root of the gap on boundary-boundary cones)

    def value(c, G, h, A, b):
        return kj.solve_socp(c, G, h, K, A, b, tol=tol).value

    sol = kj.solve_socp(c, G, h, K, A, b, tol=tol)
    assert sol.result == R.successful
    np.testing.assert_allclose(sol.x, x_star, atol=1e-9)
    np.testing.assert_allclose(sol.z, z_star, atol=1e-5)
    grads = jax.jit(jax.grad(value, argnums=(0, 1, 2, 3, 4)))(c, G, h, A, b)
    # closed forms, from the Lagrangian cᵀx - zᵀ(G x - h) - yᵀ(A x - b) at the optimum
    np.testing.assert_allclose(grads[0], x_star, atol=1e-6)
    np.testing.assert_allclose(grads[1], -np.outer(z_star, x_star), atol=1e-5)
    np.testing.assert_allclose(grads[2], z_star, atol=1e-5)
    np.testing.assert_allclose(grads[3], -np.outer(y_star, x_star), atol=1e-5)
    np.testing.assert_allclose(grads[4], y_star, atol=1e-5)
    f = jax.jit(value)
    rng = np.random.default_rng(0)
    eps = 1e-5
    args = [c, G, h, A, b]
    for k in range(5):
        d = jnp.asarray(rng.normal(size=args[k].shape))
        plus, minus = list(args), list(args)
        plus[k], minus[k] = args[k] + eps * d, args[k] - eps * d
        fd = (f(*plus) - f(*minus)) / (2 * eps)
        np.testing.assert_allclose(jnp.sum(grads[k] * d), fd, rtol=1e-5, atol=1e-5)
    # jvp of the minimizer itself (exact here: x* is a vertex, fixed by its active rows)
    dh = jnp.asarray(rng.normal(size=h.shape))
    xs = jax.jit(lambda h: kj.solve_socp(c, G, h, K, A, b, tol=tol).x)
    _, dx = jax.jvp(xs, (h,), (dh,))
    np.testing.assert_allclose(dx, (xs(h + eps * dh) - xs(h - eps * dh)) / (2 * eps), atol=1e-6)


def test_codes_errors_and_throw():
    c, G, h, A, b = (v[0] for v in random_socps(5, 1, "bounded"))
    bad = kj.solve_socp(c, G.at[0, 0].set(jnp.nan), h, K)
    assert bad.result == R.nonfinite and not np.any(np.isnan(np.asarray(bad.x)))
    assert float(bad.value) == np.inf
    short = kj.solve_socp(c, G, h, K, max_steps=2)
    assert short.result == R.max_steps_reached
    with pytest.raises(Exception, match="maximum number of steps"):
        kj.solve_socp(c, G, h, K, max_steps=2, throw=True).x.block_until_ready()
    with pytest.raises(SHAPE_ERRORS, match="G"):
        kj.solve_socp(c, G[:-1], h, K)
    with pytest.raises(SHAPE_ERRORS, match="h"):
        kj.solve_socp(c, G, h[:-1], K)
    with pytest.raises(ValueError, match="together"):
        kj.solve_socp(c, G, h, K, A)
    with pytest.raises(SHAPE_ERRORS, match="Cones"):
        kj.solve_socp(c, G, h, (3, 3, 4))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="linear"):
        kj.Cones(linear=-1)
    with pytest.raises(ValueError, match="second_order"):
        kj.Cones(second_order=(1,))
    assert kj.Cones(2, (3, 3)).size == 8


def test_badly_scaled_programs_get_the_right_verdicts():
    # Linear rows scaled over 1e-9…1e9, each cone by one factor over 1e-6…1e6, columns over
    # 1e-4…1e4, right-hand sides by 1e9: Clarabel on the originals is the reference.
    rng = np.random.default_rng(31)
    for kind, seed in (("bounded", 32), ("infeasible", 33), ("unbounded", 34)):
        data = random_socps(seed, 30, kind)
        c, G, h = (np.array(v) for v in data[:3])
        r = np.ones((30, K.size))
        r[:, : K.linear] = 10.0 ** rng.uniform(-9, 9, (30, K.linear))
        for start, q in K.blocks():
            r[:, start : start + q] = 10.0 ** rng.uniform(-6, 6, (30, 1))
        sc = 10.0 ** rng.uniform(-4, 4, (30, N_VARS))
        Gs, hs, cs = G * r[:, :, None] * sc[:, None, :], h * r * 1e9, c * sc
        sol = _solve(jnp.asarray(cs), jnp.asarray(Gs), jnp.asarray(hs))
        for i in range(30):
            status, value, _ = clarabel_solve(c[i], G[i], h[i])
            expect = {"optimal": R.successful, "infeasible": R.infeasible,
                      "unbounded": R.unbounded}[status]  # fmt: skip
            assert int(sol.result._value[i]) == expect._value, (kind, i, status)
            if status == "optimal":
                np.testing.assert_allclose(sol.value[i], 1e9 * value, rtol=1e-6)
