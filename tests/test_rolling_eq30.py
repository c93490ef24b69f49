"""Eq. 30 (M θ̇′ = R V_b): assembly against the numpy reference, lstsq equivalence, minimum-norm
joint rates for a redundant finger, row scaling, jit/vmap/grad (issue 3, item 4)."""

import jax
import jax.numpy as jnp
import numpy as np
from rolling_numpy import dh_kinematics, ellipsoid, skew, sphere

import kerrjax as kj

TIP = kj.Sphere(0.3)
OBJ = kj.Ellipsoid(jnp.array([0.5, 0.4, 0.3]))
FK = kj.finger_3r((0.2, 1.0, 0.8))
TH = jnp.array([0.3, 0.6, 1.2])
UT, UB = jnp.array([0.2, 0.1]), jnp.array([2.5, -0.3])
TWIST = jnp.array([0.1, -0.2, 0.05, 0.3, -0.1, 0.2])


def _state(fk=FK, th=TH):
    pose = kj.place_object(fk, TIP, OBJ, th, UT, UB, spin=0.4)
    return jnp.concatenate([th, UT, UB]), pose


@jax.jit
def _eq30(y, pose, twist, length_scale):
    return kj.eq30(FK, TIP, OBJ, y, pose, twist, length_scale=length_scale)


def test_assembly_matches_hand_written_numpy():
    y, pose = _state()
    e = _eq30(y, pose, TWIST, 1.0)
    o_t, t_r, jp, jo = dh_kinematics([0, 1.0, 0.8], [np.pi / 2, 0, 0], [0.2, 0, 0], np.asarray(TH))
    ct, jct, nt, jnt = sphere(0.3, np.asarray(UT))
    cb, jcb, nb, jnb = ellipsoid([0.5, 0.4, 0.3], np.asarray(UB))
    nb, jnb = -nb, -jnb
    b_r = np.asarray(pose[1])
    z = np.zeros((3, 2))
    m = np.block(
        [
            [jp - skew(t_r @ ct) @ jo, z, z],
            [np.zeros((3, 3)), t_r @ jct, -b_r @ jcb],
            [-skew(t_r @ nt) @ jo, t_r @ jnt, -b_r @ jnb],
        ]
    )
    r = np.block(
        [
            [np.eye(3), -skew(b_r @ cb)],
            [np.zeros((3, 6))],
            [np.zeros((3, 3)), -skew(b_r @ nb)],
        ]
    )
    np.testing.assert_allclose(e.M, m, atol=1e-13)
    np.testing.assert_allclose(e.R, r, atol=1e-13)
    assert e.M.shape == (9, 7) and e.R.shape == (9, 6)
    assert np.linalg.matrix_rank(m) == 7
    # the QR block solve is the least-squares solution of the whole 9 x 7 system
    np.testing.assert_allclose(
        e.rates, np.linalg.lstsq(m, r @ np.asarray(TWIST), rcond=None)[0], atol=1e-12
    )
    assert float(e.residual) < 1e-13
    # eq. 22: the contact point has the same velocity on the finger and on the object
    thd = e.rates[:3]
    v_f = jp @ thd + np.cross(jo @ thd, t_r @ ct)
    v_o = TWIST[:3] + np.cross(TWIST[3:], b_r @ cb)
    np.testing.assert_allclose(v_f, v_o, atol=1e-13)


def test_row_scaling_changes_diagnostics_not_rates():
    y, pose = _state()
    a, b = _eq30(y, pose, TWIST, 1.0), _eq30(y, pose, TWIST, 0.1)
    np.testing.assert_allclose(a.rates, b.rates, atol=1e-14)
    np.testing.assert_allclose(b.M[6:], 0.1 * a.M[6:], atol=1e-15)
    assert not np.isclose(a.sigma_min, b.sigma_min)


def test_redundant_finger_gets_minimum_norm_joint_rates():
    fk4 = kj.DHFinger(a=[0.0, 0.8, 0.6, 0.4], alpha=[np.pi / 2, 0, 0, 0], d=[0.2, 0, 0, 0])
    th4 = jnp.array([0.3, 0.5, 0.7, 0.6])
    y, pose = jax.jit(lambda th: _state(fk4, th))(th4)
    e = jax.jit(lambda y, pose: kj.eq30(fk4, TIP, OBJ, y, pose, TWIST))(y, pose)
    assert e.M.shape == (9, 8)
    assert float(e.residual) < 1e-12
    o_t, t_r, jp, jo = dh_kinematics(
        [0.0, 0.8, 0.6, 0.4], [np.pi / 2, 0, 0, 0], [0.2, 0, 0, 0], np.asarray(th4)
    )
    ct = t_r @ sphere(0.3, np.asarray(UT))[0]
    cb = np.asarray(pose[1]) @ ellipsoid([0.5, 0.4, 0.3], np.asarray(UB))[0]
    a22 = jp - skew(ct) @ jo
    ref = np.linalg.pinv(a22) @ (np.asarray(TWIST[:3]) - np.cross(cb, np.asarray(TWIST[3:])))
    np.testing.assert_allclose(e.rates[:4], ref, atol=1e-12)
    # The self-motion is not a singularity: sigma_min is M's 7th singular value, not its 8th (0).
    sv = np.linalg.svd(np.asarray(e.M), compute_uv=False)
    assert sv[7] < 1e-12 < 0.05 < sv[6]
    np.testing.assert_allclose(e.sigma_min, sv[6], rtol=1e-10)
    # ... so roll integrates a redundant finger to the end (it used to stop as `singular`).
    motion = kj.SmoothMotion.through(
        pose, v=jnp.array([0.05, -0.03, 0.02]), spin=jnp.array([0.0, 0.2, 0.1])
    )
    ts = jnp.array([0.0, 0.5])
    events = kj.RollEvents(singular_tol=0.01)
    sol = jax.jit(lambda y: kj.roll(fk4, TIP, OBJ, motion, y, ts, events=events))(y)
    assert sol.result == kj.RollResults.successful and float(sol.t_final) == 0.5
    assert float(sol.contact_residual[-1]) < 1e-8 and float(sol.normal_residual[-1]) < 1e-8
    np.testing.assert_allclose(sol.sigma_min[0], sv[6], rtol=1e-10)


def test_vmap_and_grad():
    y, pose = _state()
    twists = jnp.asarray(np.random.default_rng(0).normal(size=(5, 6)))
    batched = jax.vmap(_eq30, in_axes=(None, None, 0, None))(y, pose, twists, 1.0)
    assert batched.rates.shape == (5, 7)
    # the rates are linear in the twist: d rates / d twist = M⁺ R
    jac = jax.jacrev(lambda v: _eq30(y, pose, v, 1.0).rates)(TWIST)
    e = _eq30(y, pose, TWIST, 1.0)
    np.testing.assert_allclose(jac, np.linalg.pinv(np.asarray(e.M)) @ np.asarray(e.R), atol=1e-11)
    np.testing.assert_allclose(batched.rates, twists @ jac.T, atol=1e-12)
    # gradient with respect to the state against central differences
    f = lambda y: _eq30(y, pose, TWIST, 1.0).rates[0]  # noqa: E731
    g = jax.grad(f)(y)
    h = 1e-6
    fd = [(f(y + h * e) - f(y - h * e)) / (2 * h) for e in jnp.eye(7)]
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8)


def test_direct_solve_equals_qr_on_consistent_states():
    y, pose = _state()
    for twist in (TWIST, jnp.asarray(np.random.default_rng(2).normal(size=6))):
        qr = kj.eq30(FK, TIP, OBJ, y, pose, twist)
        direct = kj.eq30(FK, TIP, OBJ, y, pose, twist, linear_solve="direct")
        np.testing.assert_allclose(direct.rates, qr.rates, atol=1e-12)


def test_small_kernels_match_numpy():
    """The plain-jnp kernels (no LAPACK: see kerrjax/_rolling.py) against numpy: Householder
    least squares and minimum norm, Jacobi σ_min, and the per-step σ_min bound of the event."""
    from kerrjax._core.linalg import lstsq as _lstsq
    from kerrjax._core.linalg import sigma_min as _sigma_min
    from kerrjax._core.linalg import sigma_min_estimate as _sigma_min_estimate

    rng = np.random.default_rng(3)
    for shape in [(3, 3), (6, 4), (9, 7), (3, 5)]:
        a, b = rng.normal(size=shape), rng.normal(size=shape[0])
        np.testing.assert_allclose(
            _lstsq(jnp.asarray(a), jnp.asarray(b)), np.linalg.lstsq(a, b, rcond=None)[0], atol=1e-12
        )
    u, _ = np.linalg.qr(rng.normal(size=(9, 7)))
    v, _ = np.linalg.qr(rng.normal(size=(7, 7)))
    for s_min in (0.5, 1e-2, 1e-6):
        a = u @ np.diag([3.0, 2.0, 1.5, 1.2, 1.0, 0.8, s_min]) @ v.T
        true = np.linalg.svd(a, compute_uv=False)[-1]
        np.testing.assert_allclose(_sigma_min(jnp.asarray(a)), true, rtol=1e-9)
        est = float(_sigma_min_estimate(jnp.asarray(a)))
        assert true * (1 - 1e-9) <= est <= true * (1 + 1e-3)  # an upper bound, sharp here
    y, pose = _state()
    e = _eq30(y, pose, TWIST, 1.0)
    np.testing.assert_allclose(
        e.sigma_min, np.linalg.svd(np.asarray(e.M), compute_uv=False)[-1], rtol=1e-12
    )
