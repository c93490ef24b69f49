"""`reach`: a hand of 3R fingers placed on a grasp's contacts (eqs. 23-24) and its hand Jacobian
(eq. 9), against a ground truth built by NumPy forward kinematics, `kerrjax.hand_jacobian`,
and finite differences of re-solved configurations."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from grasp_refs import SHAPE_ERRORS
from rolling_numpy import expm_so3

import kerrjax as kj
from kerrjax._rolling import Hand, reach

LENGTHS = (0.3, 1.0, 0.8)  # finger_3r: d₁, a₂, a₃
ALPHA = (np.pi / 2, 0.0, 0.0)
R_TIP = 0.1
BASE_RADIUS = 1.5
PHIS = 2 * np.pi * np.arange(3) / 3
THETA_TRUE = [np.array([0.1 * (i - 1), 1.2 + 0.05 * i, -1.6 + 0.1 * i]) for i in range(3)]


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _base(phi):
    """Finger bases on a circle about the palm z axis, each finger's x axis pointing inward."""
    return BASE_RADIUS * np.array([np.cos(phi), np.sin(phi), 0.0]), _rz(phi + np.pi)


def dh_np(base_p, base_R, theta):
    """NumPy DH forward kinematics of a finger_3r: the frames (o_i, R_i), i = 0..3. Joint i
    turns about the z axis of frame i - 1, through its origin."""
    a, d = (0.0, LENGTHS[1], LENGTHS[2]), (LENGTHS[0], 0.0, 0.0)
    o, r = np.asarray(base_p, float), np.asarray(base_R, float)
    frames = [(o, r)]
    for i in range(3):
        rz = _rz(theta[i])
        o = o + r @ rz @ np.array([a[i], 0.0, d[i]])
        r = r @ rz @ _rx(ALPHA[i])
        frames.append((o, r))
    return frames


def _sph(uv):
    (c0, cl), (s0, sl) = np.cos(uv), np.sin(uv)
    return np.array([c0 * cl, s0 * cl, sl])


def _finger(i, lower=None, upper=None):
    bp, br = _base(PHIS[i])
    fk = kj.finger_3r(LENGTHS, lower=lower, upper=upper)
    return eqx.tree_at(lambda f: (f.base_p, f.base_R), fk, (jnp.asarray(bp), jnp.asarray(br)))


def _scene():
    """Three fingertip spheres around a sphere object: the truth (θ, u), the object pose and the
    contacts (object frame, grasp_matrix's convention)."""
    centers, rots = [], []
    for i in range(3):
        o, r = dh_np(*_base(PHIS[i]), THETA_TRUE[i])[-1]
        centers.append(o)
        rots.append(r)
    c = np.array(centers)
    # the sphere through the three tip centers (radius R_obj + R_TIP), centre a bit off-plane
    a, b = c[1] - c[0], c[2] - c[0]
    nrm = np.cross(a, b)
    circ = c[0] + (np.dot(a, a) * np.cross(b, nrm) + np.dot(b, b) * np.cross(nrm, a)) / (
        2 * np.dot(nrm, nrm)
    )
    center = circ + 0.05 * nrm / np.linalg.norm(nrm)
    d = (c - center) / np.linalg.norm(c - center, axis=1, keepdims=True)
    r_obj = np.linalg.norm(c[0] - center) - R_TIP
    q = center + r_obj * d  # contact points, palm frame
    uv = []
    for i in range(3):
        n_t = rots[i].T @ -d[i]  # fingertip outward normal = object inward normal (-d)
        uv.append([np.arctan2(n_t[1], n_t[0]), np.arcsin(n_t[2])])
    p0 = center + np.array([0.02, -0.01, 0.03])
    r0 = expm_so3(np.array([0.2, -0.3, 0.4]))
    pos = (q - p0) @ r0  # rows R0ᵀ (q - p0)
    frames = []
    for i in range(3):
        n = r0.T @ -d[i]
        tx = np.cross(n, [0.0, 0.0, 1.0])
        tx /= np.linalg.norm(tx)
        frames.append(np.stack([tx, np.cross(n, tx), n], axis=1))
    return np.array(uv), q, -d, p0, r0, pos, np.array(frames)


UV_TRUE, Q, N_IN, P0, R0, POS, FRAMES = _scene()
WIDE = dict(lower=-3.0 * jnp.ones(3), upper=3.0 * jnp.ones(3))
HAND = Hand(
    [_finger(i, **WIDE) for i in range(3)],
    [kj.Sphere(R_TIP)] * 3,
    [jnp.asarray(th + np.array([0.1, -0.1, 0.15])) for th in THETA_TRUE],
    jnp.asarray(UV_TRUE + 0.1),
)
MIXED = ("frictionless", "point", "soft")


def _perturbed(hand, pos, frames, p, R, x, model="soft"):
    """`reach` with contacts and object pose moved by x = (δpositions (3, 3), frame rotations
    (3, 3), δp (3,), object rotation (3,)), flattened to 24."""
    dpos, wf = x[:9].reshape(3, 3), x[9:18].reshape(3, 3)
    fr = jax.vmap(lambda w, f: kj.so3_exp(w) @ f)(wf, frames)
    pose = (p + x[18:21], kj.so3_exp(x[21:]) @ R)
    return reach(hand, pos + dpos, fr, model, object_pose=pose)


_solve = eqx.filter_jit(_perturbed)
_solve_mixed = eqx.filter_jit(lambda *a: _perturbed(*a, model=MIXED))
WEIGHTS = jnp.asarray(np.random.default_rng(1).normal(size=(12, 9)))


def _features(out):
    return jnp.concatenate([*out.theta, out.tip_uv.ravel(), jnp.sum(out.J * WEIGHTS, axis=0)])


def _scalar(hand, pos, frames, p, R, x):
    out = _perturbed(hand, pos, frames, p, R, x)
    return jnp.sum(_features(out)) + jnp.sum(out.residual) + jnp.sum(out.joint_margin)


_jvp = eqx.filter_jit(
    lambda hand, pos, fr, p, R, x, v: jax.jvp(
        lambda xx: _features(_perturbed(hand, pos, fr, p, R, xx)), (x,), (v,)
    )
)
_grad = eqx.filter_jit(jax.grad(_scalar, argnums=5))
X0 = jnp.zeros(24)
ARGS = (HAND, jnp.asarray(POS), jnp.asarray(FRAMES), jnp.asarray(P0), jnp.asarray(R0))


def test_reach_recovers_known_configuration():
    out = _solve(*ARGS, X0)
    assert out.J.shape == (12, 9) and out.tip_uv.shape == (3, 2)
    assert np.all(np.asarray(out.residual) < 1e-9) and np.all(out.reachable)
    for i in range(3):
        th, uv = np.asarray(out.theta[i]), np.asarray(out.tip_uv[i])
        np.testing.assert_allclose(th, THETA_TRUE[i], atol=1e-8)
        # independent forward kinematics: the fingertip point and normal meet the contact
        o, r = dh_np(*_base(PHIS[i]), th)[-1]
        np.testing.assert_allclose(o + r @ (R_TIP * _sph(uv)), Q[i], atol=1e-10)
        np.testing.assert_allclose(r @ _sph(uv), N_IN[i], atol=1e-10)
        np.testing.assert_allclose(R0 @ FRAMES[i][:, 2], N_IN[i], atol=1e-12)
    # margins of the ±3 rad limits
    margin = [min(np.min(th + 3), np.min(3 - th)) for th in THETA_TRUE]
    np.testing.assert_allclose(out.joint_margin, margin, atol=1e-8)


def test_derivatives_match_finite_differences():
    v = jnp.asarray(np.random.default_rng(0).normal(size=24))
    f0, df = _jvp(*ARGS, X0, v)
    h = 1e-6

    def fd(direction):
        plus = _features(_solve(*ARGS, X0 + h * direction))
        minus = _features(_solve(*ARGS, X0 - h * direction))
        return (plus - minus) / (2 * h)

    np.testing.assert_allclose(f0, _features(_solve(*ARGS, X0)), atol=1e-12)
    np.testing.assert_allclose(df, fd(v), rtol=1e-5, atol=1e-7)
    # reverse mode, component by component of a few coordinates (contact 0, frame 1, pose)
    g = _grad(*ARGS, X0)

    def scalar(x):
        out = _solve(*ARGS, x)
        return jnp.sum(_features(out)) + jnp.sum(out.residual) + jnp.sum(out.joint_margin)

    for j in (0, 4, 12, 19, 22):
        e = jnp.zeros(24).at[j].set(1.0)
        fd_j = (scalar(X0 + h * e) - scalar(X0 - h * e)) / (2 * h)
        np.testing.assert_allclose(g[j], fd_j, rtol=1e-5, atol=1e-6)


def test_hand_jacobian_matches_grasp_section():
    """𝒥 against kerrjax.hand_jacobian with the DH joint axes mapped to the object frame."""
    points, axes = np.zeros((3, 3, 3)), np.zeros((3, 3, 3))
    for i in range(3):
        frames = dh_np(*_base(PHIS[i]), THETA_TRUE[i])
        for j in range(3):
            o, r = frames[j]  # joint j + 1 turns about z_j of frame j
            points[i, j] = R0.T @ (o - P0)
            axes[i, j] = R0.T @ r[:, 2]
    for model, solve in (("soft", _solve), (MIXED, _solve_mixed)):
        out = solve(*ARGS, X0)
        ref = kj.hand_jacobian(POS, FRAMES, model, points, axes)
        assert out.J.shape == ref.shape
        np.testing.assert_allclose(out.J, ref, atol=1e-9)


def test_unreachable_contact_is_flagged_with_finite_gradients():
    far = ARGS[1].at[0].add(jnp.array([10.0, 0.0, 0.0]))
    args = (ARGS[0], far, *ARGS[2:])
    out = _solve(*args, X0)
    assert not bool(out.reachable[0]) and float(out.residual[0]) > 1.0
    assert np.all(out.reachable[1:]) and np.all(np.asarray(out.residual[1:]) < 1e-9)
    assert all(np.all(np.isfinite(t)) for t in out.theta) and np.all(np.isfinite(out.J))
    g = _grad(*args, X0)
    assert np.all(np.isfinite(g))
    _, df = _jvp(*args, X0, jnp.ones(24))
    assert np.all(np.isfinite(df))


def test_joint_limits_give_negative_margin():
    th1 = THETA_TRUE[1]
    tight = _finger(1, lower=th1 - 0.5, upper=th1.copy() - np.array([0.0, 0.1, 0.0]))
    hand = eqx.tree_at(lambda h: h.fingers, HAND, (HAND.fingers[0], tight, HAND.fingers[2]))
    out = _solve(hand, *ARGS[1:], X0)
    np.testing.assert_allclose(out.joint_margin[1], -0.1, atol=1e-8)
    assert float(out.residual[1]) < 1e-9
    np.testing.assert_array_equal(out.reachable, [True, False, True])
    # a plain callable has no limits: +inf, with a finite gradient
    plain = Hand(
        [lambda th, f=f: f(th) for f in HAND.fingers], HAND.tips, HAND.theta0, HAND.tip_uv0
    )
    margin = jax.jit(
        lambda p: reach(plain, ARGS[1].at[0].add(p), ARGS[2], "frictionless").joint_margin
    )
    assert np.all(np.isposinf(margin(jnp.zeros(3))))
    assert np.all(np.isfinite(jax.jit(jax.grad(lambda p: margin(p)[0]))(jnp.zeros(3))))


def test_jit_and_vmap_over_object_poses():
    rng = np.random.default_rng(2)
    dp = jnp.asarray(0.02 * rng.normal(size=(4, 3)))
    rs = jnp.stack([kj.so3_exp(jnp.asarray(w)) @ ARGS[4] for w in 0.05 * rng.normal(size=(4, 3))])

    @jax.jit
    def batch(dp, rs):
        return jax.vmap(lambda d, r: reach(HAND, ARGS[1], ARGS[2], object_pose=(ARGS[3] + d, r)))(
            dp, rs
        )

    out = batch(dp, rs)
    assert [t.shape for t in out.theta] == [(4, 3)] * 3
    assert out.J.shape == (4, 12, 9) and out.residual.shape == (4, 3)
    assert np.all(out.reachable)
    x = jnp.zeros(24).at[18:21].set(dp[2]).at[21:].set(kj.so3_log(rs[2] @ ARGS[4].T))
    one = _solve(*ARGS, x)
    np.testing.assert_allclose(out.J[2], one.J, atol=1e-10)
    np.testing.assert_allclose(out.theta[1][2], one.theta[1], atol=1e-10)


def test_bad_inputs_raise():
    pos, fr = ARGS[1], ARGS[2]
    with pytest.raises(SHAPE_ERRORS, match="positions"):
        reach(HAND, pos[:2], fr[:2])
    with pytest.raises(SHAPE_ERRORS, match="frames"):
        reach(HAND, pos, fr[:, :2])
    with pytest.raises(ValueError, match="object_pose"):
        reach(HAND, pos, fr, object_pose=(jnp.zeros(3),))
    with pytest.raises(ValueError, match="object_pose"):
        reach(HAND, pos, fr, object_pose=(jnp.zeros(2), jnp.eye(3)))
    with pytest.raises(ValueError, match="model"):
        reach(HAND, pos, fr, ("soft", "point"))
    with pytest.raises(ValueError, match="model"):
        reach(HAND, pos, fr, "sticky")
    fingers, tips = HAND.fingers, HAND.tips
    with pytest.raises(ValueError, match="tips"):
        Hand(fingers, tips[:2], HAND.theta0, HAND.tip_uv0)
    with pytest.raises(ValueError, match="theta0"):
        Hand(fingers, tips, HAND.theta0[:2], HAND.tip_uv0)
    with pytest.raises(ValueError, match=r"theta0\[1\]"):
        Hand(fingers, tips, (HAND.theta0[0], jnp.zeros(2), HAND.theta0[2]), HAND.tip_uv0)
    with pytest.raises(SHAPE_ERRORS, match="tip_uv0"):
        Hand(fingers, tips, HAND.theta0, jnp.zeros((3, 3)))
    bad = eqx.tree_at(lambda h: h.fingers[0].lower, HAND, jnp.zeros(2))
    with pytest.raises(ValueError, match=r"fingers\[0\]\.lower"):
        reach(bad, pos, fr)
    with pytest.raises(ValueError, match="iterations"):
        Hand(fingers, tips, HAND.theta0, HAND.tip_uv0, iterations=0)
