"""Grasp design (issue 15): contacts on a surface, the task-based quality, and `design_grasp`.

References are independent: the surface charts and their frames in NumPy (closed-form tangents),
W and the friction rows from `grasp_refs`, and every eq.-14 LP solved by scipy's HiGHS.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from grasp_refs import SHAPE_ERRORS, friction_rows_ref, grasp_matrix_ref, margin_lp_highs

import kerrjax as kj

MU, MU_T, F_MAX = 0.5, 0.1, 2.0
MODELS = ("soft",) * 3
# z-symmetric tasks: gravity along -z, twists of either sign about z (any rotation about z
# maps the set onto itself)
TASKS = np.array([[0, 0, -1.0, 0, 0, 0], [0, 0, 0, 0, 0, 0.1], [0, 0, 0, 0, 0, -0.1]])
AXES = (1.0, 0.8, 0.6)
SEP = 0.3


# ------------------------------------------------------------------------------------------
# independent references


def ellipsoid_contacts_ref(axes, uv):
    """Points and frames of an ellipsoid chart, tangents in closed form (NumPy)."""
    a, b, c = axes
    P, R = [], []
    for u, v in np.asarray(uv, float):
        p = np.array([a * np.cos(u) * np.cos(v), b * np.sin(u) * np.cos(v), c * np.sin(v)])
        du = np.array([-a * np.sin(u) * np.cos(v), b * np.cos(u) * np.cos(v), 0.0])
        dv = np.array([-a * np.cos(u) * np.sin(v), -b * np.sin(u) * np.sin(v), c * np.cos(v)])
        n = -np.cross(du, dv)
        n /= np.linalg.norm(n)
        tx = du / np.linalg.norm(du)
        P.append(p)
        R.append(np.stack([tx, np.cross(n, tx), n], axis=1))
    return np.array(P), np.array(R)


def quality_ref(uv, axes=AXES, tasks=TASKS):
    """min over tasks of HiGHS' d* (paper pyramid, normal bounds, Euclidean distance)."""
    P, R = ellipsoid_contacts_ref(axes, uv)
    W = grasp_matrix_ref(P, R, MODELS)
    A_f = friction_rows_ref(MODELS, [MU] * 3, [MU_T] * 3)
    A_n = np.zeros((3, W.shape[1]))
    A_n[np.arange(3), [2, 6, 10]] = -1.0
    A = np.vstack([A_f, A_n])
    Pv = np.r_[np.zeros(len(A_f)), -F_MAX * np.ones(3)]
    d = [margin_lp_highs(W, F, A, Pv, distance="euclidean")[0] for F in tasks]
    return min(d), np.array(d)


def separation_ok(uv, axes=AXES, sep=SEP):
    P, _ = ellipsoid_contacts_ref(axes, uv)
    i, j = np.triu_indices(len(P), 1)
    return bool(np.all(np.linalg.norm(P[i] - P[j], axis=1) >= sep))


# ------------------------------------------------------------------------------------------
# surface_contacts


def test_surface_contacts_match_the_chart_and_are_rotations():
    uv = np.array([[0.3, 0.2], [2.0, -0.5], [-2.5, 1.2]])
    P, R = kj.surface_contacts(kj.Ellipsoid(AXES), uv)
    P_ref, R_ref = ellipsoid_contacts_ref(AXES, uv)
    np.testing.assert_allclose(P, P_ref, atol=1e-14)
    np.testing.assert_allclose(R, R_ref, atol=1e-14)
    for r in np.asarray(R):
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-14)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-14)
    # on a sphere the inward normal is -p / r
    P, R = kj.surface_contacts(kj.Sphere(2.0), uv)
    np.testing.assert_allclose(R[:, :, 2], -np.asarray(P) / 2.0, atol=1e-14)


def test_surface_contacts_pose_and_transformations():
    surf = kj.Ellipsoid(AXES)
    uv = jnp.array([[0.3, 0.2], [2.0, -0.5]])
    Rp = np.asarray(kj.so3_exp(jnp.array([0.3, -0.2, 0.5])))
    p = np.array([0.1, 0.2, -0.3])
    P0, R0 = kj.surface_contacts(surf, uv)
    P1, R1 = jax.jit(kj.surface_contacts)(surf, uv, (Rp, p))
    np.testing.assert_allclose(P1, np.asarray(P0) @ Rp.T + p, atol=1e-14)
    np.testing.assert_allclose(R1, np.einsum("ij,kjl->kil", Rp, R0), atol=1e-14)
    Pb, _ = jax.vmap(lambda u: kj.surface_contacts(surf, u))(jnp.stack([uv, uv + 0.1]))
    np.testing.assert_allclose(Pb[1], ellipsoid_contacts_ref(AXES, uv + 0.1)[0], atol=1e-14)

    def f(u):  # a scalar of the frames
        _, R = kj.surface_contacts(surf, u)
        return jnp.sum(R * jnp.arange(18.0).reshape(2, 3, 3))

    g = jax.grad(f)(uv)
    h = 1e-6
    fd = np.zeros((2, 2))
    for i in range(2):
        for j in range(2):
            e = np.zeros((2, 2))
            e[i, j] = h
            up = ellipsoid_contacts_ref(AXES, uv + e)[1]
            dn = ellipsoid_contacts_ref(AXES, uv - e)[1]
            fd[i, j] = np.sum((up - dn) * np.arange(18.0).reshape(2, 3, 3)) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-7, atol=1e-8)


@pytest.mark.parametrize(
    "surface",
    [
        kj.Sphere(1.3),
        kj.Ellipsoid((1.0, 0.8, 0.6)),
        kj.Superellipsoid((1.0, 0.8, 0.6), 0.7, 0.8),
        kj.Torus(2.0, 0.5),
        kj.Cylinder(0.7),
        kj.Plane(),
        kj.flipped(kj.Sphere(1.3)),
        lambda u: jnp.stack([u[0], u[1], u[0] ** 2 + 0.5 * u[1] ** 2]),  # a user's paraboloid
    ],
    ids=["sphere", "ellipsoid", "superellipsoid", "torus", "cylinder", "plane", "flipped", "user"],
)
def test_surface_contacts_on_every_surface(surface):
    uv = np.array([[0.3, 0.2], [1.1, -0.4], [-0.6, 0.5]])  # inside every chart's regular part
    P, R = kj.surface_contacts(surface, uv)
    h = 1e-6
    for i, u in enumerate(uv):
        c = np.asarray(surface(jnp.asarray(u)))
        np.testing.assert_allclose(P[i], c, atol=1e-14)
        du = (
            np.asarray(surface(jnp.asarray(u + [h, 0])))
            - np.asarray(surface(jnp.asarray(u - [h, 0])))
        ) / (2 * h)
        dv = (
            np.asarray(surface(jnp.asarray(u + [0, h])))
            - np.asarray(surface(jnp.asarray(u - [0, h])))
        ) / (2 * h)
        n_out = np.cross(du, dv) / np.linalg.norm(np.cross(du, dv))
        r = np.asarray(R[i])
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(r[:, 2], -n_out, atol=1e-7)  # inward: against ∂₁c × ∂₂c
        np.testing.assert_allclose(r[:, 0], du / np.linalg.norm(du), atol=1e-7)


def test_surface_frames_are_smooth_where_contact_frame_switches():
    # along the equator the normal's |n_x| crosses 0.9, where contact_frame switches its
    # reference axis; the chart's frame moves by O(step)
    uv = jnp.stack([jnp.linspace(-0.6, 0.6, 241), jnp.zeros(241)], axis=1)
    _, R = kj.surface_contacts(kj.Sphere(1.0), uv)
    jumps = np.max(np.abs(np.diff(np.asarray(R), axis=0)), axis=(1, 2))
    assert jumps.max() < 0.01
    old = jax.vmap(kj.contact_frame)(R[:, :, 2])
    assert np.max(np.abs(np.diff(np.asarray(old), axis=0))) > 0.5


def test_surface_contacts_bad_input():
    with pytest.raises(SHAPE_ERRORS, match="uv"):
        kj.surface_contacts(kj.Sphere(1.0), jnp.zeros((3,)))
    with pytest.raises(ValueError, match="uv"):
        kj.surface_contacts(kj.Sphere(1.0), jnp.zeros((0, 2)))
    with pytest.raises(ValueError, match="shape \\(3,\\)"):
        kj.surface_contacts(lambda u: u, jnp.zeros((1, 2)))
    with pytest.raises(ValueError, match="rotation"):
        kj.surface_contacts(kj.Sphere(1.0), jnp.zeros((1, 2)), (2 * np.eye(3), np.zeros(3)))


# ------------------------------------------------------------------------------------------
# grasp_quality


def _quality(uv, axes=AXES, tasks=TASKS, **kw):
    P, R = kj.surface_contacts(kj.Ellipsoid(axes), uv)
    opts = dict(mu=MU, mu_t=MU_T, f_max=F_MAX, facets=None) | kw
    return kj.grasp_quality(P, R, "soft", tasks, **opts)


_quality_batch = jax.jit(jax.vmap(lambda uv: _quality(uv)))
_quality_grad = jax.jit(jax.grad(lambda uv: _quality(uv).quality))


def _random_uv(rng, n):
    return np.stack([rng.uniform(-np.pi, np.pi, (n, 3)), rng.uniform(-1.4, 1.4, (n, 3))], axis=-1)


def test_grasp_quality_equals_highs_on_random_designs():
    rng = np.random.default_rng(0)
    uv = _random_uv(rng, 24)
    g = _quality_batch(jnp.asarray(uv))
    held = 0
    for i in range(len(uv)):
        q_ref, d_ref = quality_ref(uv[i])
        np.testing.assert_allclose(g.d[i], d_ref, atol=1e-8)
        assert float(g.quality[i]) == pytest.approx(q_ref, abs=1e-8)
        assert int(g.worst[i]) == int(np.argmin(d_ref)) or np.isclose(
            d_ref[int(g.worst[i])], q_ref, atol=1e-8
        )
        codes = np.asarray(g.result._value[i])
        assert np.all((codes == kj.GraspResults.impossible._value) == (d_ref < -1e-9))
        held += q_ref >= 0
    assert 0 < held < len(uv)  # both verdicts occur
    assert np.all(np.isfinite(g.quality))


def test_grasp_quality_gradient_matches_highs_differences():
    rng = np.random.default_rng(1)
    checked = 0
    for uv in _random_uv(rng, 12):
        h = 1e-5
        fd, fd2 = np.zeros((3, 2)), np.zeros((3, 2))
        for i in range(3):
            for j in range(2):
                e = np.zeros((3, 2))
                e[i, j] = h
                fd[i, j] = (quality_ref(uv + e)[0] - quality_ref(uv - e)[0]) / (2 * h)
                fd2[i, j] = (quality_ref(uv + e / 2)[0] - quality_ref(uv - e / 2)[0]) / h
        if not np.allclose(fd, fd2, rtol=1e-5, atol=1e-7):
            continue  # the active set changes within h: no derivative to compare
        g = _quality_grad(jnp.asarray(uv))
        np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6)
        checked += 1
        if checked == 4:
            break
    assert checked >= 3


def test_grasp_quality_force_closure_form_and_a_task_that_cannot_be_held():
    uv = jnp.array([[0.0, 0.0], [2.1, 0.0], [-2.1, 0.0]])
    g = _quality(uv, tasks=None)
    assert g.d.shape == (1,)
    q_ref, _ = quality_ref(np.asarray(uv), tasks=np.zeros((1, 6)))
    assert float(g.quality) == pytest.approx(q_ref, abs=1e-8)
    heavy = np.array([[0, 0, -100.0, 0, 0, 0]])  # beyond 3 × f_max × (1 + μ)
    g = _quality(uv, tasks=heavy)
    assert float(g.quality) < 0 and np.isfinite(float(g.quality))
    assert int(g.result._value[0]) == kj.GraspResults.impossible._value


def test_grasp_quality_exact_cones_against_cvxpy():
    cp = pytest.importorskip("cvxpy")
    uv = np.array([[0.2, 0.1], [2.2, -0.2], [-2.0, 0.3]])
    g = _quality(jnp.asarray(uv), cone="exact", distance="paper")
    P, R = ellipsoid_contacts_ref(AXES, uv)
    W = grasp_matrix_ref(P, R, MODELS)
    ds = []
    for F in TASKS:
        C, d = cp.Variable(12), cp.Variable()
        cons = [W @ C + F == 0]
        for i in range(3):
            x, y, n, t = (C[4 * i + j] for j in range(4))
            cons += [n - d >= 0, F_MAX - n >= d, MU_T * n + t >= d, MU_T * n - t >= d]
            cons += [MU * n - cp.norm(cp.hstack([x, y])) >= d]
        cp.Problem(cp.Maximize(d), cons).solve(solver="CLARABEL", tol_gap_abs=1e-10)
        ds.append(d.value)
    np.testing.assert_allclose(g.d, ds, atol=1e-6)


def test_grasp_quality_other_metrics():
    uv = jnp.array([[0.0, 0.0], [2.1, 0.3], [-2.1, -0.3]])
    P, R = kj.surface_contacts(kj.Ellipsoid(AXES), uv)
    fc = kj.grasp_quality(
        P, R, "soft", mu=MU, mu_t=MU_T, f_max=F_MAX, metric="ferrari_canny", facets=8
    )
    eps = kj.ferrari_canny(P, R, "soft", MU, mu_t=MU_T, facets=8).epsilon
    assert float(fc.quality) == pytest.approx(float(eps), abs=1e-12) and float(eps) > 0
    mf = kj.grasp_quality(P, R, "soft", TASKS, mu=MU, mu_t=MU_T, f_max=F_MAX, metric="min_force")
    W = kj.grasp_matrix(P, R, "soft")
    t = [kj.min_contact_force(W, F, "soft", MU, mu_t=MU_T).force for F in TASKS]
    assert float(mf.quality) == pytest.approx(F_MAX - max(map(float, t)), abs=1e-6)


def test_grasp_quality_ball_hand_reachability():
    uv = jnp.array([[0.0, 0.0], [2.1, 0.0], [-2.1, 0.0]])
    P, R = kj.surface_contacts(kj.Ellipsoid(AXES), uv)
    centers = np.asarray(P) * 1.5
    radii = np.array([0.6, 0.2, 1.0])
    hand = kj.SpatialHand(centers, radii, np.zeros((3, 3)))
    pose = (np.eye(3), np.array([0.05, 0.0, 0.0]))
    g = kj.grasp_quality(P, R, "soft", TASKS, mu=MU, mu_t=MU_T, f_max=F_MAX, hand=hand,
                         object_pose=pose)  # fmt: skip
    dist = np.linalg.norm(np.asarray(P) + pose[1] - centers, axis=1)
    np.testing.assert_allclose(g.reach_violation, np.maximum(dist - radii, 0), atol=1e-14)
    np.testing.assert_array_equal(g.reachable, dist - radii <= 1e-6)
    assert not bool(np.all(g.reachable)) and bool(np.any(g.reachable))
    with pytest.raises(ValueError, match="tau_max"):
        kj.grasp_quality(P, R, "soft", TASKS, mu=MU, mu_t=MU_T, f_max=F_MAX, hand=hand,
                         tau_max=1.0)  # fmt: skip


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(mu=-0.1), "mu"),
        (dict(f_max=0.0), "f_max"),
        (dict(mu_t=None), "mu_t"),
        (dict(mu_t=float("nan")), "mu_t"),
        (dict(cone="round"), "cone"),
        (dict(metric="volume"), "metric"),
    ],
)
def test_grasp_quality_bad_values(kw, match):
    P, R = kj.surface_contacts(kj.Sphere(1.0), jnp.array([[0.0, 0.0], [3.0, 0.0]]))
    opts = dict(mu=MU, mu_t=MU_T, f_max=F_MAX) | kw
    with pytest.raises(SHAPE_ERRORS, match=match):  # an unknown Literal: the type checker's
        kj.grasp_quality(P, R, "soft", TASKS, **opts)
    with pytest.raises(SHAPE_ERRORS, match="task_wrenches"):
        kj.grasp_quality(P, R, "soft", TASKS[:, :5], mu=MU, mu_t=MU_T, f_max=F_MAX)


# ------------------------------------------------------------------------------------------
# design_grasp: one compiled program (same shapes and options) for every run below

STARTS, STEPS = 16, 300


def _design(axes, uv_init):
    return kj.design_grasp(
        kj.Ellipsoid(axes), "soft", TASKS, n_contacts=3, mu=MU, mu_t=MU_T, f_max=F_MAX,
        key=jax.random.key(0), uv_init=uv_init, steps=STEPS, min_separation=SEP, facets=None,
        return_all=True,
    )  # fmt: skip


@functools.cache
def _starts():
    rng = np.random.default_rng(7)
    return np.stack(
        [rng.uniform(-np.pi, np.pi, (STARTS, 3)), rng.uniform(-1.5, 1.5, (STARTS, 3))], axis=-1
    )


@functools.cache
def _ellipsoid_design():
    return _design(AXES, _starts())


def test_design_beats_random_designs_evaluated_by_highs():
    des = _ellipsoid_design()
    assert bool(des.feasible)
    q_ref, d_ref = quality_ref(np.asarray(des.uv))
    assert float(des.quality) == pytest.approx(q_ref, abs=1e-8)
    np.testing.assert_allclose(des.d, d_ref, atol=1e-8)
    assert separation_ok(np.asarray(des.uv))
    rng = np.random.default_rng(11)
    best = -np.inf
    for uv in _random_uv(rng, 2000):
        if separation_ok(uv):
            best = max(best, quality_ref(uv)[0])
    assert q_ref > best, (q_ref, best)
    # the history is the best start's quality along its path, ending near the answer
    assert des.history.shape == (STEPS,)
    assert float(des.history[-1]) == pytest.approx(float(des.quality), abs=1e-3)
    assert des.all_quality.shape == (STARTS,)
    assert float(des.quality) == pytest.approx(float(jnp.max(des.all_quality)), abs=1e-12)


def test_design_is_a_local_maximum():
    des = _ellipsoid_design()
    uv = np.asarray(des.uv)
    q0 = quality_ref(uv)[0]
    rng = np.random.default_rng(3)
    tried = 0
    for _ in range(200):
        uv_p = uv + rng.uniform(-1e-2, 1e-2, uv.shape)
        if not separation_ok(uv_p):
            continue
        assert quality_ref(uv_p)[0] <= q0 + 1e-4
        tried += 1
    assert tried >= 150


def test_design_on_a_sphere_does_not_depend_on_rotating_the_starts():
    # the tasks are symmetric about z; turning every start about z (a shift in longitude)
    # turns the whole optimization, so the best quality is the same
    a = _design((1.0, 1.0, 1.0), _starts())
    b = _design((1.0, 1.0, 1.0), _starts() + np.array([0.7, 0.0]))
    assert float(a.quality) == pytest.approx(float(b.quality), abs=1e-6)
    assert float(a.quality) > 0


def test_design_bad_input():
    common = dict(n_contacts=3, mu=MU, mu_t=MU_T, f_max=F_MAX, key=jax.random.key(0))
    surf = kj.Ellipsoid(AXES)
    with pytest.raises(ValueError, match="n_contacts"):
        kj.design_grasp(surf, "soft", TASKS, **(common | dict(n_contacts=0)))
    with pytest.raises(ValueError, match="steps"):
        kj.design_grasp(surf, "soft", TASKS, steps=0, **common)
    with pytest.raises(ValueError, match="bounds"):
        kj.design_grasp(surf, "soft", TASKS, bounds=([0.0, 1.0], [0.0, 2.0]), **common)
    with pytest.raises(SHAPE_ERRORS, match="uv_init"):
        kj.design_grasp(surf, "soft", TASKS, uv_init=np.zeros((4, 2, 2)), **common)
    with pytest.raises(ValueError, match="f_max"):
        kj.design_grasp(surf, "soft", TASKS, **(common | dict(f_max=-1.0)))


# ------------------------------------------------------------------------------------------
# design with a hand of fingers: reachability by inverse kinematics, eq. 9's torque rows


def test_design_with_a_hand_of_fingers_is_reachable_and_raises_the_quality():
    from grasp_refs import hand_jacobian_ref
    from test_hand import HAND, N_IN, PHIS, R0, R_TIP, Q, _base, _sph, dh_np

    # the scene's contacts lie on a sphere: put the object frame at its centre
    d = -N_IN
    r_obj = np.linalg.norm(Q[0] - Q[1]) / np.linalg.norm(d[0] - d[1])
    center = Q[0] - r_obj * d[0]
    d_obj = d @ R0
    uv0 = np.stack([np.arctan2(d_obj[:, 1], d_obj[:, 0]), np.arcsin(d_obj[:, 2])], axis=1)
    tasks, tau_max = 0.2 * TASKS, 2.0

    def quality_with_hand_ref(uv, R, p):
        """HiGHS on the eq.-14 LP with torque rows from an independent 𝒥: the configuration
        that kerrjax.reach finds is checked by NumPy forward kinematics, and its joint axes
        come from that NumPy chain."""
        P, Fr = (np.asarray(a) for a in kj.surface_contacts(kj.Sphere(r_obj), uv))
        out = kj.reach(HAND, P, Fr, "soft", object_pose=(p, R))
        points, axes = np.zeros((3, 3, 3)), np.zeros((3, 3, 3))
        for i in range(3):
            chain = dh_np(*_base(PHIS[i]), np.asarray(out.theta[i]))
            tip_c = chain[-1][0] + chain[-1][1] @ (R_TIP * np.r_[_sph(out.tip_uv[i])])
            np.testing.assert_allclose(tip_c, R @ P[i] + p, atol=1e-8)  # eq. 23
            for j in range(3):
                o, r = chain[j]
                points[i, j], axes[i, j] = R.T @ (o - p), R.T @ r[:, 2]
        J = hand_jacobian_ref(P, Fr, MODELS, points, axes)
        W = grasp_matrix_ref(P, Fr, MODELS)
        A_f = friction_rows_ref(MODELS, [MU] * 3, [MU_T] * 3)
        A_n = np.zeros((3, 12))
        A_n[np.arange(3), [2, 6, 10]] = -1.0
        A = np.vstack([A_f, A_n, J.T, -J.T])
        Pv = np.r_[np.zeros(len(A_f)), -F_MAX * np.ones(3), -tau_max * np.ones(18)]
        return min(margin_lp_highs(W, F, A, Pv, distance="euclidean")[0] for F in tasks)

    des = kj.design_grasp(
        kj.Sphere(r_obj), "soft", tasks, n_contacts=3, mu=MU, mu_t=MU_T, f_max=F_MAX,
        key=jax.random.key(0), uv_init=np.stack([uv0, uv0 + 0.02]), steps=60,
        learning_rate=0.02, min_separation=0.1, facets=None, hand=HAND,
        object_pose=(R0, center), tau_max=tau_max,
    )  # fmt: skip
    assert bool(des.feasible)
    R, p = (np.asarray(a) for a in des.object_pose)
    q_ref = quality_with_hand_ref(np.asarray(des.uv), R, p)
    assert float(des.quality) == pytest.approx(q_ref, abs=1e-7)
    q_start = quality_with_hand_ref(uv0, R0, center)
    assert q_ref > q_start + 0.02, (q_ref, q_start)


# ------------------------------------------------------------------------------------------
# the paper's Fig. 2 grasp as a design case (experiments/designs/paper_fig2.py)


def test_paper_fig2_design_case_raises_the_margin_under_the_paper_constraints():
    import importlib.util
    import pathlib

    from grasp_refs import hand_jacobian_ref

    path = pathlib.Path(__file__).parents[1] / "experiments" / "designs" / "paper_fig2.py"
    spec = importlib.util.spec_from_file_location("paper_fig2", path)
    case = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(case)
    ex = kj.paper_example()

    def d_ref(uv):
        """HiGHS on the paper's rows (eqs. 5, 7, 8, 9) at contacts on the unit circle x = 0,
        𝒥 from the reconstructed joints (NumPy), the paper's margin."""
        P, R = [], []
        for a in np.asarray(uv)[:, 0]:
            p = np.array([0.0, np.sin(a), np.cos(a)])  # the chart's equator, by hand
            n, tx = -p, np.array([0.0, np.cos(a), -np.sin(a)])
            P.append(p)
            R.append(np.stack([tx, np.cross(n, tx), n], axis=1))
        P, R = np.array(P), np.array(R)
        models = ("soft", "soft")
        J = hand_jacobian_ref(P, R, models, np.asarray(ex.joint_points), np.asarray(ex.joint_axes))
        A = np.vstack([friction_rows_ref(models, [ex.mu] * 2, [ex.mu_t] * 2), J.T, -J.T])
        Pv = np.r_[np.zeros(14), -ex.tau_max * np.ones(8)]
        A_n = np.zeros((2, 8))
        A_n[[0, 1], [2, 6]] = -1.0
        A, Pv = np.vstack([A, A_n]), np.r_[Pv, -1e3, -1e3]
        return margin_lp_highs(grasp_matrix_ref(P, R, models), np.asarray(ex.F), A, Pv)[0]

    # the paper's own LP (its W, A, P) and the charted grasp agree: d* = 0.3
    assert margin_lp_highs(ex.W, ex.F, ex.A, ex.P)[0] == pytest.approx(0.3, abs=1e-9)
    assert d_ref(case.UV_PAPER) == pytest.approx(0.3, abs=1e-9)
    des = kj.design_grasp(
        case.plane_sphere, "soft", ex.F[None], n_contacts=2, key=jax.random.key(0),
        uv_init=case.starts(8), steps=300, min_separation=0.5, bounds=case.BOUNDS,
        **case.constraints(ex),
    )  # fmt: skip
    assert bool(des.feasible)
    np.testing.assert_allclose(np.asarray(des.positions)[:, 0], 0.0, atol=1e-8)  # in the plane
    assert float(des.quality) == pytest.approx(d_ref(np.asarray(des.uv)), abs=1e-8)
    assert float(des.quality) > 0.7  # from 0.3
