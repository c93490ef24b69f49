"""Section 1, eqs. 12–15: optimal internal forces against HiGHS, codes, invariances, gradients."""

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from grasp_refs import COMPONENTS, SHAPE_ERRORS, margin_lp_highs, random_frame

import kerrjax as kj

R = kj.GraspResults

# (models, joints per finger or 0 for friction rows only, null_dim for jit)
CONFIGS = [
    (("soft", "soft"), 2, 2),
    (("point", "point"), 2, 1),  # rank-deficient W (rank 5)
    (("soft", "point", "frictionless"), 3, 2),
    (("point", "soft", "soft", "frictionless"), 3, 6),
    (("soft", "soft", "soft"), 0, 6),  # friction rows only: often unbounded
]
PER_CONFIG = 45  # 225 grasps in all


def random_grasp(rng, models, joints):
    k = len(models)
    p = rng.normal(size=(k, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    frames = np.stack([random_frame(rng, -p[i] + 0.3 * rng.normal(size=3)) for i in range(k)])
    W = kj.grasp_matrix(p, frames, models)
    mu = rng.uniform(0.2, 0.9, k)
    mu_t = rng.uniform(0.05, 0.3, k)
    rows = [kj.friction_constraints(models, mu, mu_t)]
    if joints:
        o = p[:, None, :] * rng.uniform(1.5, 3.0, (k, joints, 1)) + 0.4 * rng.normal(
            size=(k, joints, 3)
        )
        a = rng.normal(size=(k, joints, 3))
        a /= np.linalg.norm(a, axis=-1, keepdims=True)
        J = kj.hand_jacobian(p, frames, models, o, a)
        tau = rng.uniform(1.0, 8.0, k * joints)
        rows.append(kj.torque_constraints(J, -tau, tau))
    A, P = kj.stack_constraints(*rows)
    n = sum(COMPONENTS[m] for m in models)
    F = -np.asarray(W) @ (rng.normal(size=n) * rng.uniform(0.2, 2.0))  # in the range of W
    return np.asarray(W), F, np.asarray(A), np.asarray(P)


@pytest.fixture(scope="module")
def batches():
    rng = np.random.default_rng(2024)
    out = []
    for models, joints, null_dim in CONFIGS:
        inst = [random_grasp(rng, models, joints) for _ in range(PER_CONFIG)]
        W, F, A, P = (np.stack(v) for v in zip(*inst))
        solve = jax.jit(
            jax.vmap(lambda W, F, A, P, nd=null_dim: kj.internal_forces(W, F, A, P, null_dim=nd))
        )
        out.append((models, (W, F, A, P), solve(W, F, A, P)))
    return out


def _check_d_against_highs(models, i, data, sol, distance="paper", rtol=1e-9):
    """Grasp ``i``: d* and the result code against HiGHS on eq. 14 (`rtol` relative); returns
    "unbounded", "negative" or "positive"."""
    d_ref, _, _, _, status = margin_lp_highs(*(x[i] for x in data), distance=distance)
    d, code = float(sol.d[i]), int(sol.result._value[i])
    if status == "unbounded":
        assert code == R.unbounded._value and d == np.inf, (models, i)
        return "unbounded"
    assert abs(d - d_ref) <= rtol * max(1.0, abs(d_ref)), (models, i, d, d_ref)
    expect = R.successful if d_ref >= 0 else R.impossible
    assert code == expect._value or abs(d_ref) < 1e-9
    return "negative" if d_ref < 0 else "positive"


@pytest.mark.xdist_group("forces_batches")  # one worker computes the shared fixture
def test_internal_forces_match_highs_on_random_grasps(batches):
    seen = set()
    for models, (W, F, A, P), sol in batches:
        for i in range(len(W)):
            kind = _check_d_against_highs(models, i, (W, F, A, P), sol)
            seen.add(kind)
            if kind == "unbounded":
                continue
            d = float(sol.d[i])
            C = np.asarray(sol.C[i])
            np.testing.assert_allclose(W[i] @ C, -F[i], atol=1e-9 * (1 + np.abs(F[i]).max()))
            assert np.all(A[i] @ C - P[i] >= d - 1e-8 * max(1.0, abs(d)))  # every margin >= d*
        for leaf in (sol.d, sol.lam, sol.C, sol.margins):
            assert not np.any(np.isnan(np.asarray(leaf)))
    assert seen == {"unbounded", "negative", "positive"}
    assert "point" in batches[1][0]  # the rank-deficient configuration was exercised


@pytest.mark.xdist_group("forces_batches")  # one worker computes the shared fixture
@pytest.mark.parametrize("cfg", [1, 3])
def test_ipm_and_euclidean_distance_match_highs(batches, cfg):
    # the other solver and the other distance, on the rank-deficient and the 4-contact mixed
    # configurations (15 grasps each; unbounded ones occur in both)
    models, (W, F, A, P), _ = batches[cfg]
    W, F, A, P = (x[:15] for x in (W, F, A, P))
    nd = CONFIGS[cfg][2]
    sol = jax.jit(
        jax.vmap(
            lambda W, F, A, P: kj.internal_forces(
                W, F, A, P, null_dim=nd, method="ipm", distance="euclidean"
            )
        )
    )(W, F, A, P)
    for i in range(len(W)):  # (the IPM's tolerance is 1e-10 relative to the equilibrated LP)
        _check_d_against_highs(models, i, (W, F, A, P), sol, distance="euclidean", rtol=3e-9)
    assert not np.any(np.isnan(np.asarray(sol.d)))


@pytest.mark.xdist_group("forces_batches")  # one worker computes the shared fixture
def test_chunked_batching_rule_matches_under_nesting_and_per_element(batches):
    # The 45 grasps of the 4-contact configuration exceed one 32-grasp chunk, so the fixture's
    # solve ran internal_forces' chunked rule (with the last chunk shifted back over the one
    # before); HiGHS checks it above. Here: a nested vmap (3 x 15, each inner batch below one
    # chunk) and single unbatched calls give the same answers.
    _, (W, F, A, P), sol = batches[3]
    nd = CONFIGS[3][2]
    shape = lambda x: x.reshape(3, 15, *x.shape[1:])  # noqa: E731
    nested = jax.jit(
        jax.vmap(jax.vmap(lambda W, F, A, P: kj.internal_forces(W, F, A, P, null_dim=nd)))
    )(*(shape(x) for x in (W, F, A, P)))
    np.testing.assert_array_equal(nested.result._value.reshape(-1), sol.result._value)
    np.testing.assert_allclose(nested.d.reshape(-1), sol.d, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(nested.C.reshape(-1, W.shape[-1]), sol.C, atol=1e-9)
    for i in (0, 31, 32, 44):  # first chunk, the overlap, the shifted last chunk
        one = kj.internal_forces(W[i], F[i], A[i], P[i], null_dim=nd)
        assert int(one.result._value) == int(sol.result._value[i])
        np.testing.assert_allclose(one.d, sol.d[i], rtol=1e-12, atol=1e-12)


@pytest.mark.xdist_group("forces_batches")  # one worker computes the shared fixture
def test_basis_invariance_of_d_and_C(batches):
    _, (W, F, A, P), sol = batches[3]
    rng = np.random.default_rng(1)
    for i in range(5):
        N = np.asarray(sol.N[i])
        Q, _ = np.linalg.qr(rng.normal(size=(N.shape[1], N.shape[1])))
        other = kj.internal_forces(W[i], F[i], A[i], P[i], N=N @ Q)
        np.testing.assert_allclose(other.d, sol.d[i], rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(other.C, sol.C[i], rtol=1e-6, atol=1e-6)


def test_paper_example_end_to_end():
    ex = kj.paper_example()
    sol = kj.internal_forces(ex.W, ex.F, ex.A, ex.P, N=ex.N)
    d_ref, _, _, _, _ = margin_lp_highs(ex.W, ex.F, ex.A, ex.P)
    assert sol.result == R.successful
    np.testing.assert_allclose(sol.d, d_ref, rtol=1e-9)
    np.testing.assert_allclose(sol.d, 0.3, rtol=1e-9)  # by hand: see README, section 1
    np.testing.assert_allclose(sol.C_p, [-0.5, 0, -0.5, 0, 0, -0.5, 0.5, 0], atol=1e-12)
    # Binding rows: c1x >= -mu c1n (friction) and tau21 <= tau_max.
    binding = {ex.labels[i] for i in np.flatnonzero(np.asarray(sol.margins) < 0.3 + 1e-7)}
    assert binding == {"c1x >= -mu c1n (7)", "tau21 <= tau_max (9)"}
    # By hand from the two binding rows (README): with s = λ1/√2, c1x + μ c1n = -0.625 + s/4
    # and τ_max - τ21 = 4 - s are equal at s = 3.7, so λ1 = 3.7√2 and d* = 0.3.
    np.testing.assert_allclose(sol.lam[0], 3.7 * np.sqrt(2.0), rtol=1e-9)
    euc = kj.internal_forces(ex.W, ex.F, ex.A, ex.P, N=ex.N, distance="euclidean")
    d_euc, _, _, _, _ = margin_lp_highs(ex.W, ex.F, ex.A, ex.P, distance="euclidean")
    np.testing.assert_allclose(euc.d, d_euc, rtol=1e-9)
    # Chebyshev center: the ball of radius d* around λ* lies in the polygon.
    AN, b = np.asarray(ex.A @ ex.N), np.asarray(ex.P - ex.A @ sol.C_p)
    nrm = np.linalg.norm(AN, axis=1)
    assert np.all(AN @ np.asarray(euc.lam) - nrm * float(euc.d) >= b - 1e-9)


def test_result_codes_and_no_nan():
    ex = kj.paper_example()
    # Friction rows only: squeezing raises every margin without limit.
    Af, Pf = kj.friction_constraints(ex.model, ex.mu, ex.mu_t)
    sol = kj.internal_forces(ex.W, ex.F, Af, Pf)
    assert sol.result == R.unbounded and sol.d == np.inf
    assert np.isfinite(np.asarray(sol.lam)).all()
    np.testing.assert_allclose(np.linalg.norm(sol.lam), 1.0, rtol=1e-12)  # a unit direction
    # ... along which every margin grows: (A N) λ > 0 on every row that depends on λ.
    AN = np.asarray(Af @ sol.N)
    live = np.linalg.norm(AN, axis=1) > 1e-12
    assert np.all(AN[live] @ np.asarray(sol.lam) > 0)
    # Impossible grasp: torque limits too small to hold the object.
    Jrows = kj.torque_constraints(ex.J, -0.1, 0.1)
    A, P = kj.stack_constraints((Af, Pf), Jrows)
    sol = kj.internal_forces(ex.W, ex.F, A, P)
    assert sol.result == R.impossible and float(sol.d) < 0
    assert not sol.feasible
    # Unbalanced: one frictionless contact cannot resist a sideways force.
    W1 = kj.grasp_matrix(np.zeros((1, 3)), np.eye(3)[None], "frictionless")
    A1, P1 = kj.friction_constraints("frictionless", 0.5, num_contacts=1)
    sol = kj.internal_forces(W1, jnp.array([1.0, 0, 0, 0, 0, 0]), A1, P1)
    assert sol.result == R.unbalanced
    # ... and no least-squares answer comes with it.
    assert sol.d == -np.inf and not np.any(np.asarray(sol.C)) and not np.any(np.asarray(sol.C_p))
    # A user N that is not an orthonormal basis of null(W): a code, not a wrong answer.
    Q = np.linalg.qr(np.random.default_rng(0).normal(size=(8, 2)))[0]
    sol = kj.internal_forces(ex.W, ex.F, ex.A, ex.P, N=Q)
    assert sol.result == R.invalid_null_space and sol.d == -np.inf
    sol = kj.internal_forces(ex.W, ex.F, ex.A, ex.P, N=2.0 * np.asarray(ex.N))
    assert sol.result == R.invalid_null_space
    sol = kj.internal_forces(ex.W, ex.F, ex.A, ex.P, N=np.asarray(ex.N).copy() * np.nan)
    assert sol.result == R.nonfinite
    # max_steps: d is the margin the returned λ attains, finite.
    sol = kj.internal_forces(ex.W, ex.F, ex.A, ex.P, method="ipm", max_steps=1)
    assert sol.result == R.max_steps_reached
    np.testing.assert_allclose(sol.d, np.min(np.asarray(sol.margins)), rtol=1e-12)
    assert np.isfinite(np.asarray(sol.lam)).all()
    # Nonfinite input.
    for bad in (ex.P.at[3].set(jnp.nan), ex.P.at[0].set(jnp.inf)):
        sol = kj.internal_forces(ex.W, ex.F, ex.A, bad)
        assert sol.result == R.nonfinite
        for leaf in jax.tree.leaves(sol):
            assert not np.any(np.isnan(np.asarray(leaf)))
    sol = jax.jit(kj.internal_forces)(ex.W.at[0, 0].set(jnp.nan), ex.F, ex.A, ex.P)
    assert sol.result == R.nonfinite
    # Badly scaled data (one Jacobian entry 1e9): both methods solve it, the interior-point
    # method on the equilibrated LP (d* ~ -2.5e8; HiGHS agrees to 1e-8 relative).
    Js = ex.J.at[0, 0].set(1e9)
    As, Ps = kj.stack_constraints((Af, Pf), kj.torque_constraints(Js, -5.0, 5.0))
    for method in ("ipm", "active_set"):
        sol = kj.internal_forces(ex.W, ex.F, As, Ps, method=method)
        assert sol.result == R.impossible, method
        np.testing.assert_allclose(sol.d, margin_lp_highs(ex.W, ex.F, As, Ps)[0], rtol=1e-7)
    # Rank deficiency under jit: the default static width is too small for two point contacts.
    rng = np.random.default_rng(3)
    W, F, A, P = random_grasp(rng, ("point", "point"), 2)
    sol = jax.jit(kj.internal_forces)(W, F, A, P)
    assert sol.result == R.rank_deficient
    ok = jax.jit(lambda *a: kj.internal_forces(*a, null_dim=1))(W, F, A, P)
    np.testing.assert_allclose(ok.d, margin_lp_highs(W, F, A, P)[0], rtol=1e-9, atol=1e-10)
    # throw=True raises for failures, not for a reported impossible grasp.
    with pytest.raises(Exception, match="range of W"):
        jax.block_until_ready(
            kj.internal_forces(W1, jnp.array([1.0, 0, 0, 0, 0, 0]), A1, P1, throw=True).d
        )
    # ... and under vmap its message is that of the failing element (equinox reports the
    # largest code in the batch; `impossible`'s is larger than `nonfinite`'s).
    Ai, Pi = kj.stack_constraints((Af, Pf), kj.torque_constraints(ex.J, -0.1, 0.1))
    Pb = jnp.stack([Pi, Pi.at[0].set(jnp.nan)])
    throwing = jax.jit(jax.vmap(lambda P: kj.internal_forces(ex.W, ex.F, Ai, P, throw=True).d))
    with pytest.raises(Exception, match="NaN or inf"):
        jax.block_until_ready(throwing(Pb))


def test_shape_errors():
    ex = kj.paper_example()
    with pytest.raises(SHAPE_ERRORS, match="W"):
        kj.internal_forces(ex.W[:5], ex.F, ex.A, ex.P)
    with pytest.raises(SHAPE_ERRORS, match="F"):
        kj.internal_forces(ex.W, ex.F[:5], ex.A, ex.P)
    with pytest.raises(SHAPE_ERRORS, match="A"):
        kj.internal_forces(ex.W, ex.F, ex.A[:, :7], ex.P)
    with pytest.raises(SHAPE_ERRORS, match="P"):
        kj.internal_forces(ex.W, ex.F, ex.A, ex.P[:-1])
    with pytest.raises(SHAPE_ERRORS, match="N"):
        kj.internal_forces(ex.W, ex.F, ex.A, ex.P, N=np.zeros((7, 2)))
    with pytest.raises(SHAPE_ERRORS, match="distance"):
        kj.internal_forces(ex.W, ex.F, ex.A, ex.P, distance="manhattan")
    with pytest.raises(ValueError, match="`A` must have at least one"):
        kj.internal_forces(ex.W, ex.F, ex.A[:0], ex.P[:0])
    with pytest.raises(ValueError, match="null_dim"):
        kj.internal_forces(ex.W, ex.F, ex.A, ex.P, null_dim=10)
    with pytest.raises(ValueError, match="`positions` must hold at least one"):
        kj.grasp_matrix(np.zeros((0, 3)), np.zeros((0, 3, 3)), "soft")
    with pytest.raises(SHAPE_ERRORS, match="model"):
        kj.grasp_matrix(ex.positions, ex.frames, 5)
    with pytest.raises(ValueError, match="`W` must have finite entries"):
        kj.null_space(np.asarray(ex.W).copy() * np.nan)
    # every builder names the argument whose shape is wrong
    with pytest.raises(SHAPE_ERRORS, match="P"):
        kj.constraint_polygon(ex.W, ex.F, ex.A, ex.P[:-1])
    with pytest.raises(SHAPE_ERRORS, match="F"):
        kj.constraint_polygon(ex.W, ex.F[:5], ex.A, ex.P)
    with pytest.raises(ValueError, match="c_max"):
        kj.normal_force_limits("soft", [1.0, 2.0, 3.0], num_contacts=2)
    with pytest.raises(SHAPE_ERRORS, match="tau_max"):
        kj.torque_constraints(ex.J, -5.0, jnp.ones(ex.J.shape[1] + 1))
    with pytest.raises(SHAPE_ERRORS, match="normal"):
        kj.contact_frame(jnp.ones(2))
    a = jnp.broadcast_to(jnp.array([[0.0, 0.0, 1.0]]), (2, 1, 3))
    with pytest.raises(SHAPE_ERRORS, match="frames"):
        kj.hand_jacobian(ex.positions, ex.frames[:1], "soft", a, a)
    with pytest.raises(SHAPE_ERRORS, match="joint_axes"):
        kj.hand_jacobian(ex.positions, ex.frames, "soft", a, a[:, :, :2])
    with pytest.raises(SHAPE_ERRORS, match="x0"):
        kj.solve_lp(jnp.ones(2), jnp.eye(2), jnp.zeros(2), x0=jnp.zeros(3))


def _grasp_from_geometry(p, normals, mu, tau):
    frames = jax.vmap(kj.contact_frame)(normals)
    W = kj.grasp_matrix(p, frames, "soft")
    o = (
        1.8 * p[:, None, :]
        + jnp.array([[0.3, -0.2, 0.1], [-0.1, 0.4, 0.2], [0.2, 0.1, -0.3]])[:, None, :]
        * jnp.arange(1, 3)[None, :, None]
    )
    a = jnp.broadcast_to(jnp.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]), (3, 2, 3))
    J = kj.hand_jacobian(p, frames, "soft", o, a)
    A, P = kj.stack_constraints(
        kj.friction_constraints("soft", mu, 0.15, num_contacts=3),
        kj.torque_constraints(J, -tau, tau),
    )
    return W, A, P


P0 = jnp.array([[1.0, 0.1, 0.0], [-0.5, 0.85, 0.1], [-0.45, -0.9, 0.05]])
F0 = jnp.array([0.1, 0.3, -1.0, 0.05, 0.0, 0.02])


def _margin(p, mu, tau, F):
    W, A, P = _grasp_from_geometry(p, -p, mu, tau)
    return kj.internal_forces(W, F, A, P, null_dim=6)


def test_gradients_against_finite_differences():
    # Three compilations in all (they dominate the time): the solve, vmap(grad), and the jvp.
    # (Strongly typed scalars: a weakly typed 0.5 plus a float64 step would compile again.)
    args = (P0, jnp.asarray(0.5, dtype=float), jnp.asarray(3.0, dtype=float), F0)
    full = jax.jit(_margin)
    sol = full(*args)
    assert sol.result == R.successful
    # Non-degenerate: exactly m + 1 = 7 rows bind.
    assert int(np.sum(np.asarray(sol.lp.z) > 1e-8)) == 7
    # vmap of grad over three torque limits; the middle one is `args`.
    taus = jnp.array([2.5, 3.0, 3.5])
    gv = jax.jit(
        jax.vmap(jax.grad(lambda *a: _margin(*a).d, argnums=(0, 1, 2, 3)), (None, None, 0, None))
    )(P0, args[1], taus, F0)
    assert all(np.all(np.isfinite(np.asarray(g))) for g in gv)
    grads = [g[1] for g in gv]
    rng = np.random.default_rng(0)
    eps = 1e-6
    for k in range(4):
        for _ in range(2):
            d = jnp.asarray(rng.normal(size=np.shape(args[k])))
            plus = list(args)
            minus = list(args)
            plus[k] = args[k] + eps * d
            minus[k] = args[k] - eps * d
            fd = (full(*plus).d - full(*minus).d) / (2 * eps)
            np.testing.assert_allclose(jnp.sum(grads[k] * d), fd, rtol=1e-5, atol=1e-8)
    # The other torque limits: their own finite differences.
    for j in (0, 2):
        fd = full(P0, args[1], taus[j] + eps, F0).d - full(P0, args[1], taus[j] - eps, F0).d
        np.testing.assert_allclose(gv[2][j], fd / (2 * eps), rtol=1e-5, atol=1e-8)
    # jvp of the contact vector C* (it moves with the geometry).
    dp = jnp.asarray(rng.normal(size=P0.shape))
    _, dsol = jax.jvp(lambda p: full(p, *args[1:]), (P0,), (dp,))
    fdC = (full(P0 + eps * dp, *args[1:]).C - full(P0 - eps * dp, *args[1:]).C) / (2 * eps)
    np.testing.assert_allclose(dsol.C, fdC, rtol=1e-4, atol=1e-6)
    assert abs(float(grads[2])) > 1e-3  # the torque limit binds


def test_degenerate_gradient_is_finite():
    ex = kj.paper_example()  # λ2 has a plateau: λ* is not unique
    g = jax.grad(lambda A, P, W: kj.internal_forces(W, ex.F, A, P).d, argnums=(0, 1, 2))(
        ex.A, ex.P, ex.W
    )
    for leaf in g:
        assert np.all(np.isfinite(np.asarray(leaf)))
    np.testing.assert_allclose(
        np.asarray(g[1]).sum(), -1.0, atol=1e-9
    )  # shifting every row by t lowers d* by t


# One jitted smoothed margin for both tests below (T traced, so every temperature shares it), its
# gradient in P, and their vmaps: the compilations dominate these tests' time.
_SM = jax.jit(kj.smoothed_margin, static_argnames=("distance", "max_steps"))
_SM_GRAD = jax.jit(jax.grad(lambda W, F, A, P, T: _SM(W, F, A, P, T).d, argnums=3))
_SM_VMAP = jax.jit(jax.vmap(_SM, in_axes=(None, None, None, 0, 0)))
_SM_VMAP_GRAD = jax.jit(jax.vmap(_SM_GRAD, in_axes=(None, None, None, 0, 0)))


def test_smoothed_margin_converges_and_differentiates():
    ex = kj.paper_example()
    d_star = float(kj.internal_forces(ex.W, ex.F, ex.A, ex.P).d)
    r = ex.A.shape[0]
    prev = -np.inf
    for T in (1e-1, 1e-2, 1e-3, 1e-4):
        d_T = _SM(ex.W, ex.F, ex.A, ex.P, T).d
        assert d_star - T * np.log(r) - 1e-9 <= float(d_T) <= d_star + 1e-9
        assert float(d_T) >= prev
        prev = float(d_T)
    assert d_star - prev < 1e-3
    g = _SM_GRAD(ex.W, ex.F, ex.A, ex.P, 0.05)
    dP = jnp.asarray(np.random.default_rng(0).normal(size=ex.P.shape))
    fd = (
        _SM(ex.W, ex.F, ex.A, ex.P + 1e-6 * dP, 0.05).d
        - _SM(ex.W, ex.F, ex.A, ex.P - 1e-6 * dP, 0.05).d
    ) / 2e-6
    np.testing.assert_allclose(jnp.sum(g * dP), fd, rtol=1e-6)
    # vmap over temperature and constraint offsets gives what single calls give.
    Ts = jnp.array([0.1, 0.05])
    Ps = jnp.stack([ex.P, ex.P + 0.1 * dP])
    dv = _SM_VMAP(ex.W, ex.F, ex.A, Ps, Ts).d
    for P, T, d in zip(Ps, Ts, dv):
        np.testing.assert_allclose(d, _SM(ex.W, ex.F, ex.A, P, float(T)).d, rtol=1e-10, atol=1e-12)
    # Unbounded polygons give +inf, not NaN.
    Af, Pf = kj.friction_constraints(ex.model, ex.mu, ex.mu_t)
    assert _SM(ex.W, ex.F, Af, Pf, 0.1).d == np.inf


def test_smoothed_margin_result_codes_and_euclidean():
    ex = kj.paper_example()
    sol = _SM(ex.W, ex.F, ex.A, ex.P, 0.01)
    assert sol.result == R.successful
    d_T, lam_T = sol  # unpacks as (d_T, λ_T)
    assert d_T is sol.d and lam_T is sol.lam
    # Euclidean distance: the same bounds against its own d* (row-normalized margins).
    d_e = float(kj.internal_forces(ex.W, ex.F, ex.A, ex.P, distance="euclidean").d)
    r = ex.A.shape[0]
    for T in (1e-2, 1e-4):
        s = _SM(ex.W, ex.F, ex.A, ex.P, T, distance="euclidean")
        assert s.result == R.successful
        assert d_e - T * np.log(r) - 1e-9 <= float(s.d) <= d_e + 1e-9
    # Non-finite data or temperature: -inf with a code, and zero (not NaN) gradients; one
    # batched call, per-element codes.
    Ps = jnp.stack([ex.P, ex.P.at[2].set(jnp.nan), ex.P, ex.P, ex.P])
    Ts = jnp.array([0.1, 0.1, jnp.nan, 0.0, -1.0])
    sols = _SM_VMAP(ex.W, ex.F, ex.A, Ps, Ts)
    expect = [R.successful, R.nonfinite, R.nonfinite, R.invalid_temperature, R.invalid_temperature]
    assert list(np.asarray(sols.result._value)) == [c._value for c in expect]
    assert np.isfinite(float(sols.d[0])) and np.all(np.asarray(sols.d[1:]) == -np.inf)
    assert not np.any(np.isnan(np.asarray(sols.lam)))
    g = _SM_VMAP_GRAD(ex.W, ex.F, ex.A, Ps, Ts)
    assert np.all(np.asarray(g[1:]) == 0.0) and np.all(np.isfinite(np.asarray(g[0])))
    # A concrete bad temperature is a ValueError at call time.
    for T in (0.0, -1.0, np.inf):
        with pytest.raises(ValueError, match="temperature"):
            kj.smoothed_margin(ex.W, ex.F, ex.A, ex.P, T)
    with pytest.raises(SHAPE_ERRORS, match="temperature"):
        kj.smoothed_margin(ex.W, ex.F, ex.A, ex.P, jnp.ones(2))
    # Unbalanced: one frictionless contact cannot resist a sideways force.
    W1 = kj.grasp_matrix(np.zeros((1, 3)), np.eye(3)[None], "frictionless")
    A1, P1 = kj.friction_constraints("frictionless", 0.5, num_contacts=1)
    s = _SM(W1, jnp.array([1.0, 0, 0, 0, 0, 0]), A1, P1, 0.1)
    assert s.result == R.unbalanced and s.d == -np.inf


def test_import_changes_no_global_config_and_prints_nothing():
    code = (
        "import warnings; warnings.simplefilter('error');"
        "import jax; before = jax.config.jax_enable_x64;"
        "import kerrjax; assert jax.config.jax_enable_x64 == before == False;"
        "import kerrjax as kj; ex = kj.paper_example();"
        "s = kj.internal_forces(ex.W, ex.F, ex.A, ex.P);"
        "assert s.d.dtype == jax.numpy.float32 and abs(float(s.d) - 0.3) < 1e-4, s.d"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout == "" and out.stderr == ""
