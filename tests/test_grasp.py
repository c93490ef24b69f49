"""Section 1, eqs. 1–11: grasp matrix, null space, particular solution, constraint rows."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from grasp_refs import (
    SHAPE_ERRORS,
    friction_rows_ref,
    grasp_matrix_ref,
    hand_jacobian_ref,
    random_frame,
)

import kerrjax as kj

MODELS = ["frictionless", "point", "soft"]


@pytest.mark.parametrize(
    "models",
    [
        ("frictionless",) * 3,
        ("point",) * 3,
        ("soft",) * 3,
        ("soft", "frictionless", "point", "soft"),
    ],
)
def test_grasp_matrix_against_hand_built(models):
    rng = np.random.default_rng(len(models))
    k = len(models)
    p = rng.normal(size=(k, 3))
    R = np.stack([random_frame(rng) for _ in range(k)])
    W = kj.grasp_matrix(p, R, models)
    np.testing.assert_allclose(W, grasp_matrix_ref(p, R, models), atol=1e-14)


def test_paper_W_and_C_p():
    ex = kj.paper_example()
    W_paper = np.array(
        [
            [0, 1, 0, 0, 1, 0, 0, 0],
            [0, 0, 1, 0, 0, 0, -1, 0],
            [1, 0, 0, 0, 0, 1, 0, 0],
            [-1, 0, 0, 0, 0, 1, 0, 0],
            [0, 0, 0, 1, 0, 0, 0, -1],
            [0, 1, 0, 0, -1, 0, 0, 0],
        ],
        float,
    )
    np.testing.assert_array_equal(np.asarray(ex.W), W_paper)
    C_p, res = kj.particular_solution(ex.W, ex.F)
    np.testing.assert_allclose(C_p, [-0.5, 0, -0.5, 0, 0, -0.5, 0.5, 0], atol=1e-14)
    assert float(res) < 1e-14
    # The paper's N spans the null space of its W.
    N = kj.null_space(ex.W)
    assert N.shape == (8, 2)
    np.testing.assert_allclose(N @ N.T, ex.N @ ex.N.T, atol=1e-12)


def test_null_space_properties_and_rank_deficiency():
    rng = np.random.default_rng(3)
    p = rng.normal(size=(2, 3))
    R = np.stack([random_frame(rng) for _ in range(2)])
    W = kj.grasp_matrix(p, R, "point")  # two point contacts: 6 columns, rank 5
    N = kj.null_space(W)
    assert N.shape == (6, 1)
    np.testing.assert_allclose(W @ N, 0, atol=1e-13)
    # The null direction is the squeeze along the line joining the contacts.
    f1 = R[0] @ np.asarray(N[:3, 0])
    f2 = R[1] @ np.asarray(N[3:, 0])
    line = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    np.testing.assert_allclose(np.abs(f1 @ line), np.linalg.norm(f1), rtol=1e-10)
    np.testing.assert_allclose(f1, -f2, atol=1e-12)
    # Under jit the width is static; surplus columns are exactly zero.
    N3 = jax.jit(lambda W: kj.null_space(W, dim=3))(W)
    assert N3.shape == (6, 3)
    nonzero = np.linalg.norm(N3, axis=0) > 0
    assert nonzero.sum() == 1
    np.testing.assert_allclose(np.asarray(N3[:, nonzero] @ N3[:, nonzero].T), N @ N.T, atol=1e-12)
    # Generic soft-finger grasp: orthonormal basis of a 6-dimensional null space.
    p = rng.normal(size=(3, 3))
    R = np.stack([random_frame(rng) for _ in range(3)])
    W = kj.grasp_matrix(p, R, "soft")
    N = kj.null_space(W)
    np.testing.assert_allclose(N.T @ N, np.eye(6), atol=1e-12)
    np.testing.assert_allclose(W @ N, 0, atol=1e-12)


def test_null_space_qr_and_svd_paths_under_vmap():
    # Full-rank W take the Householder-QR path, rank-deficient (and nearly so) ones the SVD; a
    # vmapped batch of 70 (two chunks of the QR's batching rule) mixes both in one chunk and
    # must give, element for element, what a loop of single calls gives, and a correct basis.
    rng = np.random.default_rng(11)
    Ws = []
    for i in range(70):
        p = rng.normal(size=(3, 3))
        R = np.stack([random_frame(rng) for _ in range(3)])
        W = np.array(kj.grasp_matrix(p, R, "soft"))
        if i in (5, 40):  # exactly rank 5: two equal rows
            W[5] = W[4]
        if i == 41:  # rank 5 up to rounding: below the rank tolerance
            W[5] = W[4] * (1.0 + 1e-16) + 1e-17
        Ws.append(W)
    Ws = jnp.asarray(np.stack(Ws))
    Wp_ref = np.linalg.pinv(np.asarray(Ws), rcond=1e-12)
    N_b = jax.jit(jax.vmap(lambda W: kj.null_space(W, dim=6)))(Ws)
    C_b = jax.jit(jax.vmap(lambda W: kj.particular_solution(W, jnp.ones(6))[0]))(Ws)
    one = jax.jit(lambda W: kj.null_space(W, dim=6))
    for i in range(70):
        N = np.asarray(N_b[i])
        np.testing.assert_allclose(N, one(Ws[i]), atol=1e-12)
        np.testing.assert_allclose(np.asarray(Ws[i]) @ N, 0, atol=1e-12)
        cols = np.linalg.norm(N, axis=0) > 0.5
        assert cols.all()  # dim 6 <= the true null dimension (6 or 7): no zero columns
        np.testing.assert_allclose(N.T @ N, np.eye(6), atol=1e-12)
        if i not in (5, 40, 41):
            np.testing.assert_allclose(C_b[i], -Wp_ref[i] @ np.ones(6), atol=1e-10)
    # The rank-deficient ones are reported by internal_forces, the others are not.
    A, P = kj.friction_constraints("soft", 0.5, 0.2, num_contacts=3)
    res = jax.jit(jax.vmap(lambda W: kj.internal_forces(W, jnp.zeros(6), A, P).result._value))(Ws)
    deficient = np.flatnonzero(np.asarray(res) == kj.GraspResults.rank_deficient._value)
    np.testing.assert_array_equal(deficient, [5, 40, 41])


def test_null_space_derivative_keeps_null_and_orthonormal():
    rng = np.random.default_rng(4)
    p = rng.normal(size=(3, 3))
    R = np.stack([random_frame(rng) for _ in range(3)])
    W = kj.grasp_matrix(p, R, "soft")
    dW = jnp.asarray(rng.normal(size=W.shape))
    N, dN = jax.jvp(lambda W: kj.null_space(W, dim=6), (W,), (dW,))
    np.testing.assert_allclose(W @ dN + dW @ N, 0, atol=1e-12)  # d(W N) = 0
    np.testing.assert_allclose(N.T @ dN + dN.T @ N, 0, atol=1e-12)  # d(NᵀN) = 0
    # The projector onto null(W) has a unique derivative: compare with finite differences.
    proj = lambda W: kj.null_space(W, dim=6) @ kj.null_space(W, dim=6).T  # noqa: E731
    eps = 1e-6
    fd = (proj(W + eps * dW) - proj(W - eps * dW)) / (2 * eps)
    np.testing.assert_allclose(jax.jvp(proj, (W,), (dW,))[1], fd, atol=1e-7)


def test_particular_solution_unbalanced_and_grad():
    # A single frictionless contact cannot balance a sideways force.
    W = kj.grasp_matrix(np.zeros((1, 3)), np.eye(3)[None], "frictionless")
    _, res = kj.particular_solution(W, jnp.array([1.0, 0, 0, 0, 0, 0]))
    assert float(res) > 0.5
    rng = np.random.default_rng(5)
    p = rng.normal(size=(3, 3))
    R = np.stack([random_frame(rng) for _ in range(3)])
    F = jnp.asarray(rng.normal(size=6))
    f = jax.jit(lambda p: jnp.sum(kj.particular_solution(kj.grasp_matrix(p, R, "soft"), F)[0] ** 2))
    g = jax.jit(jax.grad(f))(jnp.asarray(p))
    dp = rng.normal(size=p.shape)
    eps = 1e-6
    fd = (f(p + eps * dp) - f(p - eps * dp)) / (2 * eps)
    np.testing.assert_allclose(np.sum(g * dp), fd, rtol=1e-6)


def test_friction_rows_paper_and_inscribed():
    models = ("soft", "point", "frictionless")
    mu, mu_t = np.array([0.3, 0.5, 0.7]), np.array([0.2, 0.0, 0.0])
    A, P = kj.friction_constraints(models, mu, mu_t)
    np.testing.assert_allclose(A, friction_rows_ref(models, mu, mu_t), atol=0)
    np.testing.assert_array_equal(P, 0)
    # Inscribed K-pyramid: every contact force it admits lies in the exact cone, and its edges
    # lie on the cone (it is the largest such pyramid).
    rng = np.random.default_rng(6)
    for K in (3, 4, 8):
        A, _ = kj.friction_constraints("point", 0.5, num_contacts=1, facets=K)
        c = rng.normal(size=(20000, 3)) * np.array([1, 1, 0.5]) + np.array([0, 0, 1.0])
        inside = np.all(c @ np.asarray(A).T >= 0, axis=1)
        assert inside.any()
        assert np.all(np.hypot(c[inside, 0], c[inside, 1]) <= 0.5 * c[inside, 2] + 1e-12)
        phi = 2 * np.pi * (np.arange(K) + 0.5) / K
        edges = np.stack([0.5 * np.cos(phi), 0.5 * np.sin(phi), np.ones(K)], 1)
        assert np.all(edges @ np.asarray(A).T >= -1e-12)
    with pytest.raises(ValueError, match="facets"):
        kj.friction_constraints("point", 0.5, num_contacts=1, facets=2)


def test_torque_rows_and_hand_jacobian():
    rng = np.random.default_rng(7)
    models = ("soft", "point")
    p = rng.normal(size=(2, 3))
    R = np.stack([random_frame(rng) for _ in range(2)])
    o = rng.normal(size=(2, 3, 3))
    a = rng.normal(size=(2, 3, 3))
    a /= np.linalg.norm(a, axis=-1, keepdims=True)
    J = kj.hand_jacobian(p, R, models, o, a)
    np.testing.assert_allclose(J, hand_jacobian_ref(p, R, models, o, a), atol=1e-13)
    lo, hi = -rng.uniform(1, 2, 6), rng.uniform(1, 2, 6)
    A, P = kj.torque_constraints(J, lo, hi)
    C = rng.normal(size=(1000, 7))
    tau = C @ np.asarray(J)
    ok_ref = np.all((tau >= lo) & (tau <= hi), axis=1)
    ok = np.all(C @ np.asarray(A).T >= np.asarray(P), axis=1)
    np.testing.assert_array_equal(ok, ok_ref)
    # Normal-force limits and stacking.
    An, Pn = kj.normal_force_limits(models, [3.0, 4.0])
    AA, PP = kj.stack_constraints((A, P), (An, Pn))
    assert AA.shape == (14, 7) and PP.shape == (14,)
    Cn = np.zeros(7)
    Cn[2], Cn[6] = 3.5, 3.5
    assert np.asarray(An @ Cn - Pn).tolist() == [-0.5, 0.5]


def test_contact_frame_and_gradients_at_switch():
    for n in ([0, 0, 1.0], [1.0, 0, 0], [0.9, 0.1, 0.0], [-0.3, 2.0, 0.5]):
        R = kj.contact_frame(jnp.asarray(n))
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
        np.testing.assert_allclose(R[:, 2], np.asarray(n) / np.linalg.norm(n), atol=1e-15)
    g = jax.jacfwd(kj.contact_frame)(jnp.array([0.9, 0.0, 0.1]))
    assert np.all(np.isfinite(g))
    g0 = jax.jacfwd(kj.contact_frame)(jnp.zeros(3))
    assert np.all(np.isfinite(g0))
    np.testing.assert_array_equal(kj.contact_frame(jnp.zeros(3)), np.eye(3))


def test_shape_errors_name_the_argument():
    with pytest.raises(SHAPE_ERRORS, match="positions"):
        kj.grasp_matrix(np.zeros((2, 2)), np.zeros((2, 3, 3)))
    with pytest.raises(SHAPE_ERRORS, match="frames"):
        kj.grasp_matrix(np.zeros((2, 3)), np.zeros((3, 3, 3)))
    with pytest.raises(ValueError, match="model"):
        kj.grasp_matrix(np.zeros((2, 3)), np.zeros((2, 3, 3)), ("soft",))
    with pytest.raises(ValueError, match="model"):
        kj.grasp_matrix(np.zeros((1, 3)), np.zeros((1, 3, 3)), "sticky")
    with pytest.raises(ValueError, match="mu"):
        kj.friction_constraints(("soft", "soft"), [0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="num_contacts"):
        kj.friction_constraints("soft", 0.1)
    with pytest.raises(ValueError, match="tau_max"):
        kj.torque_constraints(np.zeros((4, 2)), -1.0, [1.0, 2.0, 3.0])
    with pytest.raises(SHAPE_ERRORS, match="W"):
        kj.null_space(np.zeros((5, 8)))
    with pytest.raises(SHAPE_ERRORS, match="F"):
        kj.particular_solution(np.zeros((6, 8)), np.zeros(5))
    with pytest.raises(SHAPE_ERRORS, match=r"pairs\[1\]|parameter 'pairs'"):
        kj.stack_constraints((np.zeros((2, 4)), np.zeros(2)), (np.zeros((2, 5)), np.zeros(2)))


def test_transforms_of_geometry_functions():
    rng = np.random.default_rng(8)
    p = jnp.asarray(rng.normal(size=(5, 3, 3)))
    R = jnp.asarray(np.stack([[random_frame(rng) for _ in range(3)] for _ in range(5)]))
    Wv = jax.jit(jax.vmap(lambda p, R: kj.grasp_matrix(p, R, "soft")))(p, R)
    assert Wv.shape == (5, 6, 12)
    np.testing.assert_allclose(
        Wv[2], grasp_matrix_ref(np.asarray(p[2]), np.asarray(R[2]), ["soft"] * 3), atol=1e-14
    )
    Av, _ = jax.vmap(lambda mu: kj.friction_constraints("soft", mu, 0.1, num_contacts=3))(
        jnp.linspace(0.1, 0.5, 4)
    )
    assert Av.shape == (4, 21, 12)
    g = jax.grad(lambda mu: kj.friction_constraints("soft", mu, 0.1, num_contacts=3)[0].sum())(0.3)
    np.testing.assert_allclose(g, 3 * 4, rtol=1e-14)  # μ enters 4 rows per contact, coefficient 1


def test_transforms_of_constraint_builders():
    """jit, vmap and grad of the remaining public builders, against finite differences."""
    rng = np.random.default_rng(9)
    p = jnp.asarray(rng.normal(size=(2, 3)))
    R = jnp.asarray(np.stack([random_frame(rng) for _ in range(2)]))
    o = jnp.asarray(rng.normal(size=(2, 2, 3)))
    a = jnp.asarray(rng.normal(size=(2, 2, 3)))
    C = jnp.asarray(rng.normal(size=8))
    F = jnp.asarray(rng.normal(size=6))

    def scalar(p, tau, cmax):
        J = kj.hand_jacobian(p, R, "soft", o, a)
        A, P = kj.stack_constraints(
            kj.torque_constraints(J, -tau, tau),
            kj.normal_force_limits("soft", cmax, num_contacts=2),
        )
        W = kj.grasp_matrix(p, R, "soft")
        AN, b = kj.constraint_polygon(W, F, A, P, null_dim=2)
        # Basis-invariant functions of the polygon (λ coordinates depend on the basis of N).
        return jnp.sum((A @ C - P) ** 2) + jnp.sum(AN @ AN.T) + jnp.sum(b**2)

    # Strongly typed scalars (a weakly typed 2.0 plus a float64 step would compile f again);
    # grad and vmap jitted: eager, every primitive compiles on its own, which costs more here.
    args = (p, jnp.asarray(2.0, dtype=float), jnp.asarray(3.0, dtype=float))
    f = jax.jit(scalar)
    np.testing.assert_allclose(f(*args), scalar(*args), rtol=1e-12)  # jit equals eager
    g = jax.jit(jax.grad(scalar, argnums=(0, 1, 2)))(*args)
    eps = 1e-6
    for k in range(3):
        d = jnp.asarray(rng.normal(size=np.shape(args[k])))
        plus, minus = list(args), list(args)
        plus[k], minus[k] = args[k] + eps * d, args[k] - eps * d
        fd = (f(*plus) - f(*minus)) / (2 * eps)
        np.testing.assert_allclose(jnp.sum(g[k] * d), fd, rtol=1e-6)
    vals = jax.jit(jax.vmap(scalar, in_axes=(None, 0, None)))(p, jnp.array([1.0, 2.0, 3.0]), 3.0)
    np.testing.assert_allclose(vals[1], f(*args), rtol=1e-12)
    Ns = jax.jit(jax.vmap(lambda p: kj.null_space(kj.grasp_matrix(p, R, "soft"), dim=2)))(
        jnp.stack([p, 2 * p])
    )
    assert Ns.shape == (2, 8, 2)
