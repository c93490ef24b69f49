"""The LP solver against scipy's HiGHS, its certificates, result codes and derivatives."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from grasp_refs import SHAPE_ERRORS
from scipy.optimize import linprog

import kerrjax as kj

R = kj.GraspResults
N_VARS, N_ROWS, N_EQ = 5, 14, 2

# One compiled solver for every batched test of this shape.
_solve_batch = jax.jit(jax.vmap(lambda c, G, h: kj.solve_lp(c, G, h)))
_solve_batch_eq = jax.jit(jax.vmap(lambda c, G, h, A, b: kj.solve_lp(c, G, h, A, b)))


def random_lps(seed, count, kind, with_start=False):
    """Random LPs min cᵀx s.t. G x >= h (+ A x = b) of a given kind (and a start x0, strictly
    feasible for the bounded and unbounded kinds)."""
    rng = np.random.default_rng(seed)
    cs, Gs, hs, As, bs, x0s = [], [], [], [], [], []
    for _ in range(count):
        G = rng.normal(size=(N_ROWS, N_VARS))
        x0 = rng.normal(size=N_VARS)
        A = rng.normal(size=(N_EQ, N_VARS))
        b = A @ x0
        if kind == "bounded":  # c in the cone of the rows: bounded below; x0 strictly feasible
            h = G @ x0 - rng.uniform(0.1, 1.0, N_ROWS)
            c = G.T @ rng.uniform(0.0, 1.0, N_ROWS)
        elif kind == "unbounded":  # a ray d with G d >= 0 and cᵀd < 0
            d = rng.normal(size=N_VARS)
            G = G * np.sign(G @ d)[:, None]
            h = G @ x0 - rng.uniform(0.1, 1.0, N_ROWS)
            c = -d + 0.1 * rng.normal(size=N_VARS)
            c = np.where(c @ d < 0, c, -d)
            A = np.zeros((N_EQ, N_VARS))
            b = np.zeros(N_EQ)
        else:  # infeasible (dual feasible): contradictory rows g x >= 1 and -g x >= 0
            h = G @ x0 - rng.uniform(0.1, 1.0, N_ROWS)
            G[1] = -G[0]
            h[0], h[1] = G[0] @ x0 + 1.0, -(G[0] @ x0)
            c = G.T @ rng.uniform(0.0, 1.0, N_ROWS)
        cs.append(c), Gs.append(G), hs.append(h), As.append(A), bs.append(b), x0s.append(x0)
    out = tuple(jnp.asarray(np.array(v)) for v in (cs, Gs, hs, As, bs, x0s))
    return out if with_start else out[:5]


def highs(c, G, h, A=None, b=None):
    r = linprog(
        np.asarray(c),
        A_ub=-np.asarray(G),
        b_ub=-np.asarray(h),
        A_eq=None if A is None else np.asarray(A),
        b_eq=None if b is None else np.asarray(b),
        bounds=[(None, None)] * len(c),
        method="highs",
    )
    return r


def test_bounded_lps_match_highs():
    c, G, h, A, b = random_lps(0, 60, "bounded")
    sol = _solve_batch(c, G, h)
    sol_eq = _solve_batch_eq(c, G, h, A, b)
    assert np.all(np.asarray(sol.result._value) == R.successful._value)
    for i in range(60):
        r = highs(c[i], G[i], h[i])
        np.testing.assert_allclose(sol.value[i], r.fun, rtol=1e-9, atol=1e-9)
        # KKT: duals are a certificate of optimality on their own.
        z = np.asarray(sol.z[i])
        assert np.all(z >= -1e-12)
        np.testing.assert_allclose(np.asarray(G[i]).T @ z, c[i], atol=1e-8)
        np.testing.assert_allclose(np.asarray(h[i]) @ z, r.fun, rtol=1e-8, atol=1e-8)
        re = highs(c[i], G[i], h[i], A[i], b[i])
        if re.status == 0:
            np.testing.assert_allclose(sol_eq.value[i], re.fun, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(A[i] @ sol_eq.x[i], b[i], atol=1e-9)


def test_unbounded_and_infeasible_are_detected():
    c, G, h, _, _ = random_lps(1, 20, "unbounded")
    sol = _solve_batch(c, G, h)
    assert np.all(np.asarray(sol.result._value) == R.unbounded._value)
    assert np.all(np.isneginf(sol.value))
    for i in range(20):
        assert highs(c[i], G[i], h[i]).status == 3
        ray = np.asarray(sol.x[i])
        assert c[i] @ ray < 0 and np.all(np.asarray(G[i]) @ ray >= -1e-7)
    c, G, h, _, _ = random_lps(2, 20, "infeasible")
    sol = _solve_batch(c, G, h)
    assert np.all(np.asarray(sol.result._value) == R.infeasible._value)
    assert np.all(np.isposinf(sol.value))
    for i in range(20):
        assert highs(c[i], G[i], h[i]).status == 2
        z = np.asarray(sol.z[i])  # Farkas: z >= 0, Gᵀz = 0, hᵀz > 0
        assert np.all(z >= -1e-9) and h[i] @ z > 0
        np.testing.assert_allclose(np.asarray(G[i]).T @ z, 0, atol=1e-7)


_solve_as = jax.jit(jax.vmap(lambda c, G, h, x0: kj.solve_lp(c, G, h, x0=x0, method="active_set")))


def test_active_set_matches_highs_and_detects_unboundedness():
    c, G, h, _, _, x0 = random_lps(10, 60, "bounded", with_start=True)
    sol = _solve_as(c, G, h, x0)
    assert np.all(np.asarray(sol.result._value) == R.successful._value)
    # It really pivoted (a vertex needs at least n of them from an interior start).
    assert np.all(np.asarray(sol.stats["num_steps"]) >= N_VARS)
    for i in range(60):
        r = highs(c[i], G[i], h[i])
        np.testing.assert_allclose(sol.value[i], r.fun, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(sol.x[i], r.x, rtol=1e-7, atol=1e-8)  # unique vertex
        z = np.asarray(sol.z[i])
        assert np.all(z >= 0) and np.sum(z > 0) <= N_VARS  # a basic dual solution
        np.testing.assert_allclose(np.asarray(G[i]).T @ z, c[i], atol=1e-9)
    assert np.max(np.asarray(sol.stats["primal_residual"])) < 1e-12
    c, G, h, _, _, x0 = random_lps(11, 20, "unbounded", with_start=True)
    sol = _solve_as(c, G, h, x0)
    assert np.all(np.asarray(sol.result._value) == R.unbounded._value)
    for i in range(20):
        ray = np.asarray(sol.x[i])
        assert c[i] @ ray < 0 and np.all(np.asarray(G[i]) @ ray >= -1e-9)
        np.testing.assert_allclose(np.linalg.norm(ray), 1.0)


def test_active_set_falls_back_to_the_ipm():
    # Infeasible LPs have no feasible start; an infeasible x0 in a bounded batch; equality rows.
    cb, Gb, hb, Ab, bb, x0b = random_lps(12, 4, "bounded", with_start=True)
    ci, Gi, hi, _, _, x0i = random_lps(13, 4, "infeasible", with_start=True)
    c, G, h = (jnp.concatenate(v) for v in ((cb, ci), (Gb, Gi), (hb, hi)))
    x0 = jnp.concatenate([x0b.at[0].set(x0b[0] + 100.0), x0i])
    sol = _solve_as(c, G, h, x0)
    codes = np.asarray(sol.result._value)
    assert np.all(codes[:4] == R.successful._value) and np.all(codes[4:] == R.infeasible._value)
    for i in range(4):
        np.testing.assert_allclose(sol.value[i], highs(c[i], G[i], h[i]).fun, rtol=1e-9)
    eq = kj.solve_lp(cb[1], Gb[1], hb[1], Ab[1], bb[1], x0=x0b[1], method="active_set")
    ref = highs(cb[1], Gb[1], hb[1], Ab[1], bb[1])
    np.testing.assert_allclose(eq.value, ref.fun, rtol=1e-9)
    bad = kj.solve_lp(cb[0], Gb[0].at[0, 0].set(jnp.inf), hb[0], x0=x0b[0], method="active_set")
    assert bad.result == R.nonfinite
    with pytest.raises(SHAPE_ERRORS, match="method"):
        kj.solve_lp(cb[0], Gb[0], hb[0], method="simplex")


def test_active_set_gradients_match_finite_differences():
    c, G, h, _, _, x0 = (v[0] for v in random_lps(14, 1, "bounded", with_start=True))
    rng = np.random.default_rng(15)
    dirs = [jnp.asarray(rng.normal(size=v.shape)) for v in (c, G, h)]

    def f(c, G, h):
        sol = kj.solve_lp(c, G, h, x0=x0, method="active_set")
        return sol.value + jnp.sum(sol.x**2)

    grads = jax.grad(f, argnums=(0, 1, 2))(c, G, h)
    eps = 1e-6
    plus = f(*(v + eps * d for v, d in zip((c, G, h), dirs)))
    minus = f(*(v - eps * d for v, d in zip((c, G, h), dirs)))
    ad = sum(jnp.sum(g * d) for g, d in zip(grads, dirs))
    np.testing.assert_allclose(ad, (plus - minus) / (2 * eps), rtol=1e-6, atol=1e-8)


def test_mixed_batch_freezes_finished_elements_and_stays_finite():
    parts = [random_lps(s, 4, k) for s, k in ((3, "bounded"), (4, "unbounded"), (5, "infeasible"))]
    c, G, h = (jnp.concatenate([p[i] for p in parts]) for i in range(3))
    G = G.at[0, 0, 0].set(jnp.nan)  # one nonfinite element
    sol = _solve_batch(c, G, h)
    codes = np.asarray(sol.result._value)
    assert codes[0] == R.nonfinite._value
    assert np.all(codes[1:4] == R.successful._value)
    assert np.all(codes[4:8] == R.unbounded._value)
    assert np.all(codes[8:] == R.infeasible._value)
    for leaf in jax.tree.leaves((sol.x, sol.z, sol.y, sol.stats)):
        assert not np.any(np.isnan(np.asarray(leaf)))
    # The nonfinite element's derivatives are zero, not NaN.
    grads = jax.grad(lambda c, G, h: jnp.sum(kj.solve_lp(c, G, h).x), argnums=(0, 1, 2))(
        c[0], G[0], h[0]
    )
    for g in grads:
        assert np.all(np.asarray(g) == 0.0)
    # Each element's answer is what it gets alone: the batch does not disturb finished ones.
    single = kj.solve_lp(c[2], G[2], h[2])
    np.testing.assert_allclose(sol.x[2], single.x, rtol=1e-12, atol=1e-12)
    steps = np.asarray(sol.stats["num_steps"])
    assert steps.min() < steps.max()


def test_gradients_match_finite_differences():
    c, G, h, A, b = (v[0] for v in random_lps(6, 1, "bounded"))
    rng = np.random.default_rng(7)
    dirs = [jnp.asarray(rng.normal(size=v.shape)) for v in (c, G, h, A, b)]

    def value(c, G, h, A, b):
        return kj.solve_lp(c, G, h, A, b).value

    def xnorm(c, G, h, A, b):
        return jnp.sum(kj.solve_lp(c, G, h, A, b).x ** 2)

    for f in (value, xnorm):
        grads = jax.grad(f, argnums=(0, 1, 2, 3, 4))(c, G, h, A, b)
        eps = 1e-5  # (FD noise ~ solver tol / eps: 1e-6 is too small for a tol-1e-10 value)
        plus = f(*(v + eps * d for v, d in zip((c, G, h, A, b), dirs)))
        minus = f(*(v - eps * d for v, d in zip((c, G, h, A, b), dirs)))
        fd = (plus - minus) / (2 * eps)
        ad = sum(jnp.sum(g * d) for g, d in zip(grads, dirs))
        np.testing.assert_allclose(ad, fd, rtol=1e-5, atol=1e-8)
        _, tangent = jax.jvp(f, (c, G, h, A, b), tuple(dirs))
        np.testing.assert_allclose(tangent, fd, rtol=1e-5, atol=1e-8)
    # Envelope theorem: d value / d h = z.
    g_h = jax.grad(value, argnums=2)(c, G, h, A, b)
    np.testing.assert_allclose(g_h, kj.solve_lp(c, G, h, A, b).z, rtol=1e-7, atol=1e-9)
    # Under vmap too.
    cb, Gb, hb, _, _ = random_lps(8, 3, "bounded")
    gv = jax.vmap(jax.grad(lambda c, G, h: kj.solve_lp(c, G, h).value, argnums=2))(cb, Gb, hb)
    # (the IPM leaves ~1e-9 on inactive rows, the active-set gradient exact zeros)
    np.testing.assert_allclose(gv, _solve_batch(cb, Gb, hb).z, rtol=1e-7, atol=1e-8)


def test_degenerate_gradient_is_finite():
    # min x s.t. x >= 0 twice (duplicated active row) and y free between bounds: degenerate.
    c = jnp.array([1.0, 0.0])
    G = jnp.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    h = jnp.array([0.0, 0.0, -1.0, -1.0])
    sol = kj.solve_lp(c, G, h)
    assert sol.result == R.successful
    np.testing.assert_allclose(sol.value, 0.0, atol=1e-9)
    grads = jax.grad(lambda c, G, h: kj.solve_lp(c, G, h).value, argnums=(0, 1, 2))(c, G, h)
    assert all(np.all(np.isfinite(g)) for g in grads)
    np.testing.assert_allclose(grads[2][:2].sum(), 1.0, atol=1e-6)  # total dual on x >= 0


def _scaled(data, rng):
    """The same LPs with the rows of G and A scaled over 1e-9…1e9, the columns over 1e-4…1e4
    and the right-hand sides by 1e9: equivalent problems (x → x·1e9/s, the value × 1e9)."""
    c, G, h, A, b = (np.array(v) for v in data)
    B = len(c)
    r = 10.0 ** rng.uniform(-9, 9, (B, N_ROWS))
    q = 10.0 ** rng.uniform(-9, 9, (B, N_EQ))
    s = 10.0 ** rng.uniform(-4, 4, (B, N_VARS))
    f = 1e9
    G, h = G * r[:, :, None] * s[:, None, :], h * r * f
    A, b = A * q[:, :, None] * s[:, None, :], b * q * f
    return tuple(jnp.asarray(v) for v in (c * s, G, h, A, b)), f


def test_badly_scaled_lps_get_the_right_verdicts():
    # Equilibration (columns by Ruiz, rows to unit norm, right-hand sides and cost to order
    # one): HiGHS on the well-scaled originals is the reference (HiGHS itself, with absolute
    # tolerances, misreads rows scaled by 1e-9).
    rng = np.random.default_rng(21)
    for kind, seed in (("bounded", 22), ("infeasible", 23), ("unbounded", 24)):
        data = random_lps(seed, 30, kind)
        (c, G, h, A, b), f = _scaled(data, rng)
        sol = _solve_batch_eq(c, G, h, A, b)
        for i in range(30):
            ref = highs(*(v[i] for v in data))
            code = int(sol.result._value[i])
            if kind == "bounded":
                assert ref.status == 0 and code == R.successful._value, (kind, i, code)
                np.testing.assert_allclose(sol.value[i], f * ref.fun, rtol=1e-5)
            else:
                expect = R.infeasible if kind == "infeasible" else R.unbounded
                assert code == expect._value, (kind, i, code)
    # Redundant equality rows (A of rank 1) and an empty row and column.
    c, G, h, A, b, x0 = (np.array(v) for v in random_lps(25, 10, "bounded", with_start=True))
    A[:, 1] = 3.0 * A[:, 0]
    G[:, 3] = 0.0  # 0 x >= -1
    G[:, :, 4], A[:, :, 4] = 0.0, 0.0  # x_4 appears nowhere
    rng = np.random.default_rng(26)
    h = np.einsum("bij,bj->bi", G, x0) - rng.uniform(0.1, 1.0, h.shape)
    h[:, 3] = -1.0
    b = np.einsum("bij,bj->bi", A, x0)
    c = np.einsum("bij,bi->bj", G, rng.uniform(0.0, 1.0, h.shape))  # bounded below
    sol = _solve_batch_eq(*(jnp.asarray(v) for v in (c, G, h, A, b)))
    for i in range(10):
        ref = highs(c[i], G[i], h[i], A[i], b[i])
        assert ref.status == 0 and int(sol.result._value[i]) == R.successful._value, i
        np.testing.assert_allclose(sol.value[i], ref.fun, rtol=1e-8, atol=1e-8)


def test_nonfinite_input_and_throw():
    c, G, h, A, b = (v[0] for v in random_lps(9, 1, "bounded"))
    # a bound no point meets (G x >= +inf, A x = ±inf): infeasible; NaN: nonfinite
    for args in ((c, G, h.at[0].set(jnp.inf)), (c, G, h, A, b.at[0].set(-jnp.inf))):
        sol = kj.solve_lp(*args)
        assert sol.result == R.infeasible
        assert not np.any(np.isnan(np.asarray(sol.x))) and np.isposinf(sol.value)
    for args in ((c, G, h.at[0].set(jnp.nan)), (c.at[1].set(jnp.inf), G, h)):
        sol = kj.solve_lp(*args)
        assert sol.result == R.nonfinite and np.isposinf(sol.value)
    # G_i x >= -inf constrains nothing: the same optimum as without row i
    full = kj.solve_lp(c, G, h.at[0].set(-jnp.inf))
    ref = highs(c, G[1:], h[1:])
    np.testing.assert_allclose(full.value, ref.fun, rtol=1e-8)
    assert float(full.z[0]) == 0.0
    np.testing.assert_allclose(full.z[1:], -ref.ineqlin.marginals, atol=1e-8)
    cu, Gu, hu, _, _ = (v[0] for v in random_lps(10, 1, "unbounded"))
    with pytest.raises(Exception, match="unbounded"):
        jax.block_until_ready(kj.solve_lp(cu, Gu, hu, throw=True).x)
    assert "unbounded" in R[kj.solve_lp(cu, Gu, hu).result]


def test_shape_errors():
    with pytest.raises(SHAPE_ERRORS, match="G"):
        kj.solve_lp(jnp.zeros(3), jnp.zeros((4, 2)), jnp.zeros(4))
    with pytest.raises(SHAPE_ERRORS, match="h"):
        kj.solve_lp(jnp.zeros(3), jnp.zeros((4, 3)), jnp.zeros(5))
    with pytest.raises(ValueError, match="`A` and `b` must be given together"):
        kj.solve_lp(jnp.zeros(3), jnp.zeros((4, 3)), jnp.zeros(4), A=jnp.zeros((1, 3)))
    with pytest.raises(SHAPE_ERRORS, match="b"):
        kj.solve_lp(jnp.zeros(3), jnp.zeros((4, 3)), jnp.zeros(4), jnp.zeros((1, 3)), jnp.zeros(2))


def test_float32_works_with_looser_tolerance():
    c, G, h, _, _ = (v[:4] for v in random_lps(11, 4, "bounded"))
    sol = jax.vmap(lambda c, G, h: kj.solve_lp(c, G, h))(
        c.astype(jnp.float32), G.astype(jnp.float32), h.astype(jnp.float32)
    )
    assert sol.x.dtype == jnp.float32
    assert np.all(np.asarray(sol.result._value) == R.successful._value)
    for i in range(4):
        np.testing.assert_allclose(sol.value[i], highs(c[i], G[i], h[i]).fun, rtol=1e-4, atol=1e-4)
