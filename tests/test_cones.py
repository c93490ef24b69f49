"""Exact friction cones in the margin of eqs. 12–15, against cvxpy + Clarabel."""

import warnings

import cvxpy as cp
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from grasp_refs import COMPONENTS, SHAPE_ERRORS, random_frame

import kerrjax as kj

R = kj.GraspResults
K_FINGERS, JOINTS = 3, 2
PER_MODEL = 300
MODELS = ("point", "soft")


def random_geometry(rng, model):
    """Three fingertips on a unit sphere around the origin, frames near the inward normal, two
    revolute joints per finger, friction and torque limits; an external wrench in range(W)."""
    k = K_FINGERS
    p = rng.normal(size=(k, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    frames = np.stack([random_frame(rng, -p[i] + 0.3 * rng.normal(size=3)) for i in range(k)])
    o = p[:, None, :] * rng.uniform(1.5, 3.0, (k, JOINTS, 1)) + 0.4 * rng.normal(
        size=(k, JOINTS, 3)
    )
    a = rng.normal(size=(k, JOINTS, 3))
    a /= np.linalg.norm(a, axis=-1, keepdims=True)
    mu = rng.uniform(0.2, 0.9, k)
    tau = rng.uniform(0.5, 4.0, k * JOINTS)
    n = COMPONENTS[model] * k
    # (W is a function of p and frames; the wrench is drawn in its range as -W u)
    u = rng.normal(size=n) * rng.uniform(0.2, 2.0)
    return dict(p=p, frames=frames, o=o, a=a, mu=mu, tau=tau, u=u)


def grasp_rows(g, model, frames=None, facets=None):
    """(W, F, A, P, cones): the exact cones, with eq. 5, the torsion rows and the torque rows
    as linear rows; or, with `facets`, the K-facet pyramid instead of the cones."""
    # (the wrench is fixed in the object frame: drawn with the grasp's own frames)
    F = -kj.grasp_matrix(g["p"], g["frames"], model) @ g["u"]
    frames = g["frames"] if frames is None else frames
    W = kj.grasp_matrix(g["p"], frames, model)
    J = kj.hand_jacobian(g["p"], frames, model, g["o"], g["a"])
    A, P = kj.stack_constraints(
        kj.friction_constraints(
            model, g["mu"], 0.1, num_contacts=K_FINGERS, facets=facets, pyramid=facets is not None
        ),
        kj.torque_constraints(J, -g["tau"], g["tau"]),
    )
    return W, F, A, P, kj.friction_cones(model, g["mu"], num_contacts=K_FINGERS)


class CvxpyMargin:
    """max d s.t. W C + F = 0, A C - P >= d (rows scaled by 1/‖Nᵀa‖ for "euclidean"),
    μ c_n - ‖(c_x, c_y)‖ >= d κ⁻¹ per cone; one parametrized cvxpy problem per shape, solved by
    Clarabel."""

    def __init__(self, model, rows):
        n = COMPONENTS[model] * K_FINGERS
        self.W, self.F = cp.Parameter((6, n)), cp.Parameter(6)
        self.A, self.P = cp.Parameter((rows, n)), cp.Parameter(rows)
        self.mu, self.kappa = cp.Parameter(K_FINGERS, nonneg=True), cp.Parameter(K_FINGERS)
        C, self.d = cp.Variable(n), cp.Variable()
        idx = kj.friction_cones(model, 0.5, num_contacts=K_FINGERS).index
        cons = [self.W @ C + self.F == 0, self.A @ C - self.P >= self.d]
        for j, (ix, iy, i_n) in enumerate(idx):
            cons.append(
                cp.SOC(self.mu[j] * C[i_n] - self.kappa[j] * self.d, cp.hstack([C[ix], C[iy]]))
            )
        self.C = C
        self.problem = cp.Problem(cp.Maximize(self.d), cons)

    def __call__(self, W, F, A, P, mu, distance="paper"):
        W, F, A, P, mu = (np.asarray(v, float) for v in (W, F, A, P, mu))
        if distance == "euclidean":
            N = np.linalg.svd(W)[2][np.linalg.matrix_rank(W) :].T
            nrm = np.linalg.norm(A @ N, axis=1)
            A, P = A / nrm[:, None], P / nrm
        self.W.value, self.F.value, self.A.value, self.P.value = W, F, A, P
        self.mu.value = mu
        self.kappa.value = np.sqrt(1 + mu**2) if distance == "euclidean" else np.ones_like(mu)
        with warnings.catch_warnings():  # ("may be inaccurate": Clarabel's AlmostSolved)
            warnings.simplefilter("ignore", UserWarning)
            self.problem.solve(
                solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10
            )
        status = self.problem.status
        return (cp.OPTIMAL if status == cp.OPTIMAL_INACCURATE else status), self.d.value


_solve = jax.jit(jax.vmap(lambda W, F, A, P, c: kj.internal_forces(W, F, A, P, cones=c)))


@pytest.fixture(scope="module")
def batches():
    out = {}
    for seed, model in enumerate(MODELS):
        rng = np.random.default_rng(100 + seed)
        geoms = [random_geometry(rng, model) for _ in range(PER_MODEL)]
        data = [grasp_rows(g, model) for g in geoms]
        W, F, A, P = (jnp.stack([d[i] for d in data]) for i in range(4))
        cones = jax.tree.map(lambda *v: jnp.stack(v), *[d[4] for d in data])
        out[model] = (geoms, (W, F, A, P, cones), _solve(W, F, A, P, cones))
    return out


@pytest.mark.xdist_group("cone_batches")
def test_exact_cone_margin_matches_cvxpy_clarabel(batches):
    for model, (_, (W, F, A, P, cones), sol) in batches.items():
        ref = CvxpyMargin(model, A.shape[1])
        verdicts = set()
        for i in range(PER_MODEL):
            status, d_ref = ref(W[i], F[i], A[i], P[i], cones.mu[i])
            code = int(sol.result._value[i])
            if status == cp.UNBOUNDED:
                assert code == R.unbounded._value and float(sol.d[i]) == np.inf
                verdicts.add("unbounded")
                continue
            assert status == cp.OPTIMAL, (model, i, status)
            d = float(sol.d[i])
            assert abs(d - d_ref) <= 1e-7 * max(1.0, abs(d_ref)), (model, i, d, d_ref)
            if abs(d_ref) > 1e-7:
                expect = R.successful if d_ref > 0 else R.impossible
                assert code == expect._value, (model, i, code, d_ref)
                verdicts.add("successful" if d_ref > 0 else "impossible")
            C = np.asarray(sol.C[i])
            np.testing.assert_allclose(W[i] @ C, -F[i], atol=1e-9 * (1 + np.abs(F[i]).max()))
            # every margin (linear rows, then the cones) is at least d*
            assert np.all(A[i] @ C - P[i] >= d - 1e-7)
            idx = np.asarray(cones.index).reshape(-1, 3)
            exact = cones.mu[i] * C[idx[:, 2]] - np.linalg.norm(C[idx[:, :2]], axis=1)
            assert np.all(exact >= d - 1e-7)
            np.testing.assert_allclose(sol.margins[i][-K_FINGERS:], exact, atol=1e-12)
            assert abs(np.min(np.asarray(sol.margins[i])) - d) <= 1e-7 * max(1.0, abs(d))
        assert {"successful", "impossible"} <= verdicts, (model, verdicts)
        for leaf in jax.tree.leaves(sol):
            assert not np.any(np.isnan(np.asarray(leaf)))


@pytest.mark.xdist_group("cone_batches")
def test_rotating_frames_about_normals_leaves_exact_margin(batches):
    # The exact cone is round: turning (t_x, t_y) about n changes W, the friction and torque
    # rows, but not d*. (The paper's 4-plane pyramid changes by up to 40 %.)
    for model, (geoms, _, sol) in batches.items():
        rng = np.random.default_rng(7)
        sub = geoms[:60]
        rotated = []
        for g in sub:
            th = rng.uniform(0, 2 * np.pi, K_FINGERS)
            c, s = np.cos(th), np.sin(th)
            Rz = np.zeros((K_FINGERS, 3, 3))
            Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1
            rotated.append(grasp_rows(g, model, frames=g["frames"] @ Rz))
        W, F, A, P = (jnp.stack([d[i] for d in rotated]) for i in range(4))
        cones = jax.tree.map(lambda *v: jnp.stack(v), *[d[4] for d in rotated])
        # (one compiled function: pad to the fixture's batch size)
        pad = PER_MODEL - len(sub)
        W, F, A, P, cones = jax.tree.map(
            lambda v, pad=pad: jnp.concatenate([v, jnp.repeat(v[-1:], pad, 0)]), (W, F, A, P, cones)
        )
        turned = _solve(W, F, A, P, cones)
        d0, d1 = np.asarray(sol.d[: len(sub)]), np.asarray(turned.d[: len(sub)])
        finite = np.isfinite(d0)
        assert np.array_equal(finite, np.isfinite(d1))
        np.testing.assert_allclose(d1[finite], d0[finite], atol=1e-9, rtol=1e-9)


def test_inscribed_pyramids_rise_toward_the_exact_cone():
    rng = np.random.default_rng(5)
    model = "point"
    geoms = [random_geometry(rng, model) for _ in range(12)]
    exact = [grasp_rows(g, model) for g in geoms]
    stack = lambda rows: tuple(jnp.stack([r[i] for r in rows]) for i in range(4))  # noqa: E731
    W, F, A, P = stack(exact)
    cones = jax.tree.map(lambda *v: jnp.stack(v), *[r[4] for r in exact])
    d_exact = np.asarray(jax.vmap(lambda *a: kj.internal_forces(*a[:4], cones=a[4]).d)(
        W, F, A, P, cones))  # fmt: skip
    assert np.all(np.isfinite(d_exact))
    gaps = []
    for K in (4, 16, 64):
        pyr = [grasp_rows(g, model, facets=K) for g in geoms]
        d_K = np.asarray(jax.vmap(lambda *a: kj.internal_forces(*a).d)(*stack(pyr)))
        pos = d_exact > 0  # (an inscribed pyramid's margin is below the cone's where it is > 0)
        assert np.all(d_K[pos] <= d_exact[pos] + 1e-9)
        gaps.append(np.max(np.abs(d_K - d_exact)))
    assert all(b < a for a, b in zip(gaps, gaps[1:])), gaps
    assert gaps[-1] < 1e-2 * np.max(np.abs(d_exact))


def test_euclidean_distance_and_errors():
    rng = np.random.default_rng(9)
    model = "soft"
    g = random_geometry(rng, model)
    W, F, A, P, cones = grasp_rows(g, model)
    sol = kj.internal_forces(W, F, A, P, cones=cones, distance="euclidean")
    status, d_ref = CvxpyMargin(model, A.shape[0])(W, F, A, P, cones.mu, "euclidean")
    assert status == cp.OPTIMAL
    np.testing.assert_allclose(sol.d, d_ref, rtol=1e-7, atol=1e-7)
    # cones alone (no linear rows at all) are accepted
    free = kj.internal_forces(W, F, jnp.zeros((0, W.shape[1])), jnp.zeros(0), cones=cones)
    assert free.result in (R.successful, R.unbounded, R.impossible)
    with pytest.raises(ValueError, match="cones"):
        kj.internal_forces(W, F, A, P, cones=kj.friction_cones("soft", 0.5, num_contacts=2))
    with pytest.raises(SHAPE_ERRORS, match="cones"):
        kj.internal_forces(W, F, A, P, cones=(0.5, 0.5, 0.5))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="mu"):
        kj.friction_cones("point", [0.5, 0.5], num_contacts=3)
    assert kj.friction_cones(["frictionless", "point"], 0.3).num_cones == 1


def _margin_of(p, mu, tau):
    """d* with exact cones of a fixed three-soft-finger grasp (as a function of geometry)."""
    frames = jax.vmap(kj.contact_frame)(-p)
    W = kj.grasp_matrix(p, frames, "soft")
    o = (
        1.8 * p[:, None, :]
        + jnp.array([[0.3, -0.2, 0.1], [-0.1, 0.4, 0.2], [0.2, 0.1, -0.3]])[:, None, :]
        * jnp.arange(1, 3)[None, :, None]
    )
    a = jnp.broadcast_to(jnp.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]), (3, 2, 3))
    J = kj.hand_jacobian(p, frames, "soft", o, a)
    A, P = kj.stack_constraints(
        kj.friction_constraints("soft", mu, 0.15, num_contacts=3, pyramid=False),
        kj.torque_constraints(J, -tau, tau),
    )
    F = jnp.array([0.1, 0.3, -1.0, 0.05, 0.0, 0.02])
    cones = kj.friction_cones("soft", mu, num_contacts=3)
    return kj.internal_forces(W, F, A, P, cones=cones, null_dim=6).d


def test_gradients_against_finite_differences():
    p0 = jnp.array([[1.0, 0.1, 0.0], [-0.5, 0.85, 0.1], [-0.45, -0.9, 0.05]])
    args = (p0, jnp.asarray(0.3), jnp.asarray(3.0))  # (friction and torque limits both bind)
    f = jax.jit(_margin_of)
    d0 = f(*args)
    assert np.isfinite(d0) and d0 > 0
    grads = jax.jit(jax.grad(_margin_of, argnums=(0, 1, 2)))(*args)
    rng = np.random.default_rng(1)
    eps = 1e-5
    for k in range(3):
        d = jnp.asarray(rng.normal(size=np.shape(args[k])))
        plus, minus = list(args), list(args)
        plus[k], minus[k] = args[k] + eps * d, args[k] - eps * d
        fd = (f(*plus) - f(*minus)) / (2 * eps)
        np.testing.assert_allclose(jnp.sum(grads[k] * d), fd, rtol=1e-5, atol=1e-6)
    assert abs(float(grads[1])) > 0.1 and abs(float(grads[2])) > 0.1
