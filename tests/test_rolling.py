"""kerrjax.roll: exact spinning-spheres solution, reversibility, scipy cross-check, drift,
events and result codes, shape errors, vmap and gradients (issue 3, items 5-10, 12-13).

All forward solves go through ONE jitted runner with a fixed pytree structure (3-joint
DHFinger, Sphere tip, Ellipsoid object, SmoothMotion with K = 2, 11 save times), so the whole
file compiles ``roll`` once forward and once batched; the gradient tests compile their own
(forward mode, and reverse mode with the default adjoint).
"""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import jaxtyping
import numpy as np
import optimistix as optx
import pytest
from rolling_numpy import SmoothMotionNP, make_rhs
from scipy.integrate import solve_ivp

import kerrjax as kj

T_SAVE = 11
K = 2


@eqx.filter_jit
def _run(fk, tip, obj, motion, y0, t1, tol, stabilize, pole_tol, start_tol, dtmax):
    ts = jnp.linspace(0.0, t1, T_SAVE)
    return kj.roll(
        fk,
        tip,
        obj,
        motion,
        y0,
        ts,
        steps=kj.RollSteps(rtol=tol, atol=tol * 1e-2, dtmax=dtmax, max_steps=8192),
        events=kj.RollEvents(pole_tol=pole_tol),
        constraints=kj.RollConstraints(stabilize=stabilize, start_tol=start_tol),
    )


def run(
    fk, tip, obj, motion, y0, t1, tol, stabilize=0.0, pole_tol=1e-4, start_tol=1e-8, dtmax=np.inf
):
    # scalars as arrays, so that new values never recompile (filter_jit makes floats static)
    sc = [jnp.asarray(x, dtype=float) for x in (t1, tol, stabilize, pole_tol, start_tol, dtmax)]
    return _run(fk, tip, obj, motion, y0, *sc)


def _f(x):
    return jnp.asarray(x, dtype=float)


def _motion(pose, *, v=(0, 0, 0), spin=(0, 0, 0), lin_amp=None, ang_amp=None):
    z = np.zeros((K, 3))
    return kj.SmoothMotion.through(
        pose,
        v=_f(v),
        spin=_f(spin),
        lin_amp=_f(z if lin_amp is None else lin_amp),
        lin_freq=_f([1.3, 2.1]),
        lin_phase=_f([0.2, 1.0]),
        ang_amp=_f(z if ang_amp is None else ang_amp),
        ang_freq=_f([1.7, 0.9]),
        ang_phase=_f([0.4, 2.0]),
    )


# --- the spinning-spheres case: tip center on joint 3's axis ---------------------------------
R_TIP, R_OBJ, OMEGA = 0.3, 0.5, 1.5
FK_AXIS = kj.finger_3r((0.2, 1.0, 0.0))
TH0 = jnp.array([0.3, 0.5, 1.0])


def _spin_setup(omega=OMEGA, pole_case=False):
    o_t, t_r = FK_AXIS(TH0)
    axis, d = t_r[:, 2], t_r[:, 0]  # joint-3 axis; contact direction (tip uv = (0, 0))
    if pole_case:  # object body x = spin axis, contact at body -e_y: spinning reaches body poles
        b_r = jnp.stack([axis, d, jnp.cross(axis, d)], axis=1)
        ub = jnp.array([-jnp.pi / 2, 0.0])
    else:
        b_r = jnp.stack([-d, -jnp.cross(axis, d), axis], axis=1)  # body -e_x -> d
        ub = jnp.array([0.0, 0.0])
    o_b = o_t + (R_TIP + R_OBJ) * d
    y0 = jnp.concatenate([TH0, jnp.zeros(2), ub])
    return y0, _motion((o_b, b_r), spin=omega * axis)


TIP = kj.Sphere(R_TIP)
OBJ_SPHERE = kj.Ellipsoid(jnp.array([R_OBJ, R_OBJ, R_OBJ]))


def test_spinning_object_sphere_counter_rotates_the_tip_joint():
    y0, motion = _spin_setup()
    sol = run(FK_AXIS, TIP, OBJ_SPHERE, motion, y0, 1.0, 1e-10)
    assert sol.result == kj.RollResults.successful
    expected = TH0[None, :] + sol.ts[:, None] * jnp.array([0.0, 0.0, -OMEGA * R_OBJ / R_TIP])
    np.testing.assert_allclose(sol.theta, expected, atol=1e-9)
    assert float(jnp.max(sol.contact_residual)) < 1e-9
    assert float(jnp.max(sol.eq30_residual)) < 1e-9


# --- a general case: 3R finger, spherical tip on an ellipsoid, random smooth motion ---------
FK = kj.finger_3r((0.2, 1.0, 0.8))
OBJ = kj.Ellipsoid(jnp.array([0.5, 0.4, 0.3]))
TH_G = jnp.array([0.3, 0.6, 1.2])
UT_G, UB_G = jnp.array([0.2, 0.1]), jnp.array([2.5, -0.3])


def _general(seed=0, fk=FK, tip=TIP, obj=OBJ, scale=1.0):
    pose = kj.place_object(fk, tip, obj, TH_G, UT_G, UB_G, spin=0.3)
    rng = np.random.default_rng(seed)
    lin, ang = 0.08 * rng.normal(size=(K, 3)), 0.25 * rng.normal(size=(K, 3))
    motion = _motion(pose, lin_amp=scale * lin, ang_amp=scale * ang)
    return jnp.concatenate([TH_G, UT_G, UB_G]), motion


@pytest.fixture(scope="module")
def forward():
    y0, motion = _general()
    return y0, motion, run(FK, TIP, OBJ, motion, y0, 1.0, 1e-10)


@pytest.mark.xdist_group("rolling_forward")  # one worker computes the shared fixture
def test_matches_independent_numpy_solve_ivp(forward):
    y0, motion, sol = forward
    assert sol.result == kj.RollResults.successful
    rhs = make_rhs(
        ([0, 1.0, 0.8], [np.pi / 2, 0, 0], [0.2, 0, 0]),
        R_TIP,
        [0.5, 0.4, 0.3],
        SmoothMotionNP(motion),
    )
    ref = solve_ivp(
        rhs,
        (0, 1),
        np.asarray(y0),
        method="DOP853",
        rtol=1e-13,
        atol=1e-13,
        t_eval=np.asarray(sol.ts),
    )
    ys = np.concatenate([sol.theta, sol.tip_uv, sol.obj_uv], axis=1)
    np.testing.assert_allclose(ys, ref.y.T, atol=1e-8)
    assert np.max(np.abs(ys[-1] - ys[0])) > 0.05  # it did move


def test_first_step_is_the_hairer_wanner_estimate():
    """dt0=None: roll's first step is the Hairer-Norsett-Wanner estimate (diffrax 0.7 itself
    starts every solve at 0.01), against scipy's implementation of the same algorithm applied
    to eq. 30's rates (order 7, as scipy's own DOP853 uses: exponent 1/8, Dopri8's error
    order). (The estimate's second evaluation is off the contact manifold, where least-squares
    rates depend on how the inconsistent system is solved, so the NumPy field of the other
    tests would not match.)"""
    from scipy.integrate._ivp.common import select_initial_step

    from kerrjax._rolling.eq30 import pose_twist

    y0, motion = _general()
    sol = kj.roll(
        FK,
        TIP,
        OBJ,
        motion,
        y0,
        jnp.linspace(0.0, 1.0, 3),
        steps=kj.RollSteps(rtol=1e-8, atol=1e-10, max_steps=1),
        compaction=None,
    )
    assert int(sol.stats["num_accepted_steps"]) == 1

    def rhs(t, y):
        o_b, b_r, do_b, w_b = pose_twist(motion, t)
        return np.asarray(
            kj.eq30(FK, TIP, OBJ, jnp.asarray(y), (o_b, b_r), jnp.concatenate([do_b, w_b])).rates
        )

    y = np.asarray(y0)
    h = select_initial_step(rhs, 0.0, y, 1.0, np.inf, rhs(0.0, y), 1, 7, 1e-8, 1e-10)
    assert abs(h - 0.01) > 1e-3
    np.testing.assert_allclose(float(sol.t_final), h, rtol=1e-6)


@pytest.mark.xdist_group("rolling_forward")  # one worker computes the shared fixture
def test_residual_target_without_stabilization(forward):
    _, _, sol = forward
    assert float(jnp.max(sol.contact_residual)) <= 1e-9
    assert float(jnp.max(sol.normal_residual)) <= 1e-9
    assert float(jnp.max(sol.eq30_residual)) <= 1e-9
    assert int(sol.stats["num_steps"]) > 0


@pytest.mark.xdist_group("rolling_forward")  # one worker computes the shared fixture
def test_forward_then_reversed_motion_returns_to_start(forward):
    y0, motion, sol = forward
    back = run(FK, TIP, OBJ, motion.reversed(1.0), sol.y_final, 1.0, 1e-10)
    assert back.result == kj.RollResults.successful
    np.testing.assert_allclose(back.y_final, y0, atol=1e-8)


def test_stabilization_and_projection_bound_drift_over_100_s():
    # loose tolerance so the drift is visible; the README tabulates tighter ones
    y0, motion = _general(seed=5, scale=0.3)
    plain = run(FK, TIP, OBJ, motion, y0, 100.0, 1e-4)
    stab = run(FK, TIP, OBJ, motion, y0, 100.0, 1e-4, stabilize=5.0)
    assert plain.result == kj.RollResults.successful
    assert stab.result == kj.RollResults.successful
    drift = float(jnp.mean((plain.contact_residual + plain.normal_residual)[-5:]))
    kept = float(jnp.mean((stab.contact_residual + stab.normal_residual)[-5:]))
    print(f"t in [60, 100] s at rtol 1e-4: residual without {drift:.1e}, with k = 5/s {kept:.1e}")
    assert kept < drift / 3
    # Projection onto the contact manifold after every step (and at the saved times).
    proj = _run_projected(FK, TIP, OBJ, motion, y0, _f(100.0), _f(1e-4))
    assert proj.result == kj.RollResults.successful
    res = lambda s: np.maximum(np.asarray(s.contact_residual), np.asarray(s.normal_residual))  # noqa: E731
    print(f"max residual over 100 s: plain {res(plain).max():.1e}, projected {res(proj).max():.1e}")
    assert res(plain).max() > 1e-7  # the drift is there without projection
    assert res(proj).max() < 1e-11  # and gone with it, at every saved time
    # Projection moves the state onto the manifold, not along the motion: the trajectory is at
    # least as accurate as the unprojected one (against a tight reference, same compilation).
    ref = run(FK, TIP, OBJ, motion, y0, 100.0, 1e-9)
    err = lambda s: np.abs(np.asarray(s.theta) - np.asarray(ref.theta)).max()  # noqa: E731
    print(f"max |theta - reference|: plain {err(plain):.1e}, projected {err(proj):.1e}")
    assert err(proj) <= 2.0 * err(plain) + 1e-8


@eqx.filter_jit
def _run_projected(fk, tip, obj, motion, y0, t1, tol):
    ts = jnp.linspace(0.0, t1, T_SAVE)
    return kj.roll(
        fk,
        tip,
        obj,
        motion,
        y0,
        ts,
        steps=kj.RollSteps(rtol=tol, atol=tol * 1e-2, max_steps=8192),
        constraints=kj.RollConstraints(project=1),
    )


# --- result codes --------------------------------------------------------------------------


def test_elbow_singularity_stops_with_code():
    y0, _ = _general()
    pose = kj.place_object(FK, TIP, OBJ, TH_G, UT_G, UB_G, spin=0.3)
    o_t, t_r = FK(TH_G)
    away = o_t / jnp.linalg.norm(o_t)  # pull the object away from the palm: the finger stretches
    motion = _motion(pose, v=1.5 * away)
    sol = run(FK, TIP, OBJ, motion, y0, 2.0, 1e-8)
    assert sol.result == kj.RollResults.singular
    assert 0.0 < float(sol.t_final) < 2.0
    assert np.all(np.isfinite(sol.y_final))
    assert np.all(np.isinf(sol.theta[-1]))  # saved times after the event are inf

    # independent check with numpy's SVD of eq. 30's M: σ_min crossed singular_tol (1e-3) on the
    # last step, and was above it at the last saved time before the event
    def sigma(t, y):
        m = kj.eq30(FK, TIP, OBJ, y, motion(t), jnp.zeros(6)).M
        return np.linalg.svd(np.asarray(m), compute_uv=False)[-1]

    assert sigma(sol.t_final, sol.y_final) < 1e-3
    i = int(np.sum(np.isfinite(sol.sigma_min))) - 1
    ys = np.concatenate([sol.theta, sol.tip_uv, sol.obj_uv], axis=1)
    assert sigma(sol.ts[i], ys[i]) > 1e-3
    np.testing.assert_allclose(sol.sigma_min[i], sigma(sol.ts[i], ys[i]), rtol=1e-10)


def test_chart_pole_stops_with_code():
    y0, motion = _spin_setup(omega=3.0, pole_case=True)
    sol = run(FK_AXIS, TIP, OBJ_SPHERE, motion, y0, 1.0, 1e-8, pole_tol=1e-3, dtmax=0.05)
    assert sol.result == kj.RollResults.chart_pole
    # the object's contact latitude is 3 t: cos²(lat) = 1e-3 at t_tol, the pole at π/6. The exact
    # solution is linear in t, so steps grow to dtmax; without a root finder the solve stops at
    # the end of the step on which the (signed) margin crossed, at most dtmax after t_tol
    t_tol = np.arccos(np.sqrt(1e-3)) / 3.0
    assert t_tol <= float(sol.t_final) <= t_tol + 0.05 + 1e-12


def test_joint_limit_and_domain_stop_with_codes():
    y0, motion = _general()
    limited = eqx.tree_at(lambda f: (f.lower, f.upper), FK, (TH_G - 0.02, TH_G + 0.02))
    sol = run(limited, TIP, OBJ, motion, y0, 1.0, 1e-8)
    assert sol.result == kj.RollResults.joint_limit
    theta = sol.y_final[:3]
    assert float(jnp.min(jnp.minimum(theta - limited.lower, limited.upper - theta))) < 1e-2
    cap = kj.Sphere(R_TIP, lower=UT_G - 0.01, upper=UT_G + 0.01)
    sol = run(FK, cap, OBJ, motion, y0, 1.0, 1e-8)
    assert sol.result == kj.RollResults.left_domain


def test_inconsistent_and_nonfinite_starts():
    y0, motion = _general()
    sol = run(FK, TIP, OBJ, motion, y0.at[0].add(1e-3), 1.0, 1e-8)
    assert sol.result == kj.RollResults.inconsistent_start
    assert float(sol.start_residual) > 1e-4
    bad = eqx.tree_at(lambda m: m.lin_amp, motion, motion.lin_amp.at[0, 0].set(jnp.nan))
    sol = run(FK, TIP, OBJ, bad, y0, 1.0, 1e-8)
    assert sol.result == kj.RollResults.nonfinite


class _CutMotion(eqx.Module):
    """A motion that turns non-finite past ``t_cut`` (mid-run; before it, if not ``after``)."""

    motion: kj.SmoothMotion
    t_cut: jax.Array
    after: bool = eqx.field(static=True, default=True)

    def __call__(self, t):
        o, r = self.motion(t)
        past = t > self.t_cut if self.after else t < self.t_cut
        return jnp.where(past, jnp.nan, o), r


def test_motion_turning_nonfinite_mid_run_stops_with_nonfinite():
    # The controller rejects every step into the NaN region; the solve must stop there with
    # `nonfinite` (it used to spin to max_steps and report max_steps_reached).
    y0, motion = _general()
    sol = run(FK, TIP, OBJ, _CutMotion(motion, jnp.asarray(0.5)), y0, 1.0, 1e-8)
    assert sol.result == kj.RollResults.nonfinite
    assert 0.4 < float(sol.t_final) <= 0.5
    assert int(sol.stats["num_steps"]) < 200
    assert np.all(np.isfinite(np.asarray(sol.y_final)))
    # backward in time: the probe past t_final looks at earlier times
    sol = run(FK, TIP, OBJ, _CutMotion(motion, jnp.asarray(-0.5), after=False), y0, -1.0, 1e-8)
    assert sol.result == kj.RollResults.nonfinite
    assert -0.5 <= float(sol.t_final) < -0.4


def test_consistent_start_helpers():
    y0, motion = _general()
    pose = motion(0.0)
    e_c, e_n = kj.contact_residuals(FK, TIP, OBJ, y0, pose)
    assert float(jnp.linalg.norm(e_c) + jnp.linalg.norm(e_n)) < 1e-14
    guess = y0 + jnp.array([0.02, -0.03, 0.01, 0.05, -0.02, 0.03, 0.01])
    y, res = eqx.filter_jit(kj.solve_contact)(FK, TIP, OBJ, pose, guess)
    assert float(res) < 1e-12
    e_c, e_n = kj.contact_residuals(FK, TIP, OBJ, y, pose)
    assert float(jnp.linalg.norm(e_c) + jnp.linalg.norm(e_n)) < 1e-12


def test_bad_shapes_raise():
    y0, motion = _general()
    ts = jnp.linspace(0, 1, 3)
    with pytest.raises(ValueError, match="n_joints \\+ 4"):
        kj.roll(FK, TIP, OBJ, motion, y0[:6], ts)
    with pytest.raises(ValueError, match="shape \\(3,\\)"):
        kj.roll(FK, lambda u: jnp.ones(2), OBJ, motion, y0, ts)
    with pytest.raises(ValueError, match="motion"):
        kj.roll(FK, TIP, OBJ, lambda t: (jnp.zeros(3), jnp.eye(4)), y0, ts)
    with pytest.raises(ValueError, match="ts"):
        kj.roll(FK, TIP, OBJ, motion, y0, jnp.array([0.0]))
    with pytest.raises(ValueError, match="strictly monotonic"):
        kj.roll(FK, TIP, OBJ, motion, y0, jnp.array([0.0, 0.6, 0.4, 1.0]))
    with pytest.raises(ValueError, match="strictly monotonic"):
        kj.roll(FK, TIP, OBJ, motion, y0, jnp.array([0.0, jnp.nan]))
    # the pose and twist of the contact helpers are checked and named
    bad_pose = (jnp.zeros(2), jnp.eye(3))
    with pytest.raises(ValueError, match="pose"):
        kj.contact_residuals(FK, TIP, OBJ, y0, bad_pose)
    with pytest.raises(ValueError, match="pose"):
        kj.solve_contact(FK, TIP, OBJ, (jnp.zeros(3),), y0)
    with pytest.raises(ValueError, match="pose"):
        kj.eq30(FK, TIP, OBJ, y0, bad_pose, jnp.zeros(6))
    with pytest.raises((ValueError, jaxtyping.TypeCheckError), match="obj_omega"):
        kj.contact_rates(
            TIP, OBJ, y0[3:5], y0[5:], jnp.eye(3), jnp.zeros(3), jnp.eye(3), jnp.zeros(2)
        )


# --- batching and gradients -----------------------------------------------------------------


def test_vmap_over_starts_motions_and_geometry():
    """``jax.vmap(roll)`` over starts, motions and fingertip radii, through roll's compacting
    batching rule (here forced on for 3 trajectories: ``roll_batch`` steps all 3 until at most
    2 are unfinished, then those on 2 lanes), against one ``roll`` per trajectory: the same
    steps, the same states to rounding (one compilation for the batch: the suite's time is
    mostly compilation)."""
    radii = jnp.array([0.28, 0.3, 0.33])
    cases = [_general(seed=s, tip=kj.Sphere(r)) for s, r in zip(range(3), radii, strict=True)]
    y0s = jnp.stack([c[0] for c in cases])
    motions = jax.tree.map(lambda *x: jnp.stack(x), *[c[1] for c in cases])
    ts = jnp.linspace(0.0, 1.0, T_SAVE)
    compact = kj.Compaction(fractions=(0.5,), min_width=1, min_batch=3)
    # (the tip's radius is batched, its domain bounds are not: the rule broadcasts them)
    batched = jax.jit(
        jax.vmap(
            lambda r, m, y: kj.roll(
                FK,
                kj.Sphere(r),
                OBJ,
                m,
                y,
                ts,
                steps=kj.RollSteps(rtol=1e-9, atol=1e-11, max_steps=8192),
                compaction=compact,
            )
        )
    )
    # the rule took the compacting path: roll_batch sorts the unfinished into the narrower
    # lanes (lockstep has no sort)
    assert " sort[" in str(jax.make_jaxpr(batched)(radii, motions, y0s))
    batched = batched(radii, motions, y0s)
    assert batched.theta.shape == (3, T_SAVE, 3) and batched.tip_uv.shape == (3, T_SAVE, 2)
    assert batched.ts.shape == (3, T_SAVE)
    steps = np.asarray(batched.stats["num_steps"])
    assert len(set(steps.tolist())) > 1  # (so the narrower level ran)
    for i in range(3):
        one = run(FK, kj.Sphere(radii[i]), OBJ, cases[i][1], y0s[i], 1.0, 1e-9)
        assert batched.result._value[i] == one.result._value == kj.RollResults.successful._value
        for k in ("num_steps", "num_accepted_steps", "num_rejected_steps"):
            assert int(batched.stats[k][i]) == int(one.stats[k])
        for k in ("theta", "tip_uv", "obj_uv", "y_final"):
            np.testing.assert_allclose(getattr(batched, k)[i], getattr(one, k), atol=1e-12)
        for k in ("contact_residual", "normal_residual", "eq30_residual"):
            assert float(jnp.max(getattr(batched, k)[i])) < 1e-8
        np.testing.assert_allclose(batched.sigma_min[i], one.sigma_min, rtol=1e-10)
        np.testing.assert_allclose(batched.start_residual[i], one.start_residual, atol=1e-15)
        assert float(batched.t_final[i]) == 1.0


def test_closures_are_batched_and_differentiated():
    """A motion that captures its parameter in a Python closure (not a pytree leaf): roll's
    batching rule sees the captured value batched (and runs lockstep), and jax.grad through
    roll's custom rules differentiates it (against central differences from the batch)."""
    y0, motion = _general()
    ts = jnp.linspace(0.0, 0.4, 3)
    w = jnp.asarray(np.random.default_rng(3).normal(size=7))

    def loss(s):
        def moving(t):  # the object drifts along x at speed s (same pose at t = 0)
            o, r = motion(t)
            return o + s * t * jnp.array([1.0, 0.0, 0.0]), r

        sol = kj.roll(
            FK,
            TIP,
            OBJ,
            moving,
            y0,
            ts,
            steps=kj.RollSteps(rtol=1e-11, atol=1e-13),
            compaction=kj.Compaction(min_batch=1),
        )
        return jnp.dot(w, sol.y_final), sol.result._value

    h, s0 = 1e-4, 0.1
    values, codes = jax.jit(jax.vmap(loss))(jnp.array([s0 - h, s0, s0 + h]))
    assert np.all(np.asarray(codes) == kj.RollResults.successful._value)
    (value, _), grad = jax.jit(jax.value_and_grad(loss, has_aux=True))(s0)
    np.testing.assert_allclose(value, values[1], rtol=1e-12)
    fd = (values[2] - values[0]) / (2 * h)
    assert abs(float(fd)) > 1e-3
    np.testing.assert_allclose(grad, fd, rtol=1e-6)


def test_roll_batch_equals_lockstep_with_events_codes_and_reversed_time():
    """roll_batch against the lockstep ``vmap(roll, compaction=None)`` on a batch that runs
    backward in time (ts from 0 to -0.6) and ends in every way: two successful, a joint limit
    (per-trajectory limits: fk batched), an inconsistent start, a motion that is NaN. Same
    codes, step counts, event times, and states to rounding; levels of 3 and then 1 lanes."""
    cases = [_general(seed=s) for s in range(5)]
    y0s = jnp.stack([c[0] for c in cases]).at[2, 0].add(1e-3)  # inconsistent start
    motions = jax.tree.map(lambda *x: jnp.stack(x), *[c[1] for c in cases])
    motions = eqx.tree_at(lambda m: m.lin_amp, motions, motions.lin_amp.at[3, 0, 0].set(jnp.nan))
    inf = jnp.full(3, jnp.inf)
    lower = jnp.stack([-inf, TH_G - 0.02, -inf, -inf, -inf])
    upper = jnp.stack([inf, TH_G + 0.02, inf, inf, inf])
    fks = eqx.tree_at(
        lambda f: (f.lower, f.upper),
        jax.vmap(lambda _: FK)(jnp.arange(5)),
        (lower, upper),
        is_leaf=lambda x: x is None,
    )
    ts = jnp.linspace(0.0, -0.6, 4)
    opts = dict(steps=kj.RollSteps(rtol=1e-9, atol=1e-11))
    lock = jax.jit(
        jax.vmap(lambda f, m, y: kj.roll(f, TIP, OBJ, m, y, ts, compaction=None, **opts))
    )(fks, motions, y0s)
    got = jax.jit(
        lambda f, m, y: kj.roll_batch(
            f,
            TIP,
            OBJ,
            m,
            y,
            ts,
            in_axes=(0, None, None, 0),
            compaction=kj.Compaction(fractions=(0.6, 0.2), min_width=1, min_batch=1),
            **opts,
        )
    )(fks, motions, y0s)
    R = kj.RollResults
    expect = [R.successful, R.joint_limit, R.inconsistent_start, R.nonfinite, R.successful]
    assert [int(c) for c in np.asarray(got.result._value)] == [int(e._value) for e in expect]
    np.testing.assert_array_equal(got.result._value, lock.result._value)
    for k in ("num_steps", "num_accepted_steps", "num_rejected_steps"):
        np.testing.assert_array_equal(got.stats[k], lock.stats[k])
    assert -0.6 < float(got.t_final[1]) < 0.0  # stopped by the event, at lockstep's time
    for k in (
        "theta",
        "tip_uv",
        "obj_uv",
        "y_final",
        "t_final",
        "contact_residual",
        "normal_residual",
        "eq30_residual",
        "sigma_min",
        "start_residual",
    ):
        a, b = np.asarray(getattr(got, k)), np.asarray(getattr(lock, k))
        np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b), err_msg=k)
        np.testing.assert_allclose(
            a[np.isfinite(a)], b[np.isfinite(b)], rtol=1e-10, atol=1e-13, err_msg=k
        )


def test_backward_solves_see_the_true_time():
    """diffrax steps and calls event conditions in its normalized time (``-t`` for a backward
    solve): roll's margin condition and its projecting solver map it back. A backward solve
    with ``project=1`` stays on the contact manifold at the true times (projecting at ``-t``
    would not), and the margin condition is the margin at the true time."""
    from kerrjax._rolling.solve import SolveConfig, _Solve

    y0, motion = _general()
    ts = jnp.linspace(0.0, -0.3, 3)
    sol = jax.jit(
        lambda y: kj.roll(FK, TIP, OBJ, motion, y, ts, constraints=kj.RollConstraints(project=1))
    )(y0)
    assert sol.result == kj.RollResults.successful
    # (the saved rows are projected again at the end, at the true times; y_final is not)
    e_c, e_n = kj.contact_residuals(FK, TIP, OBJ, sol.y_final, motion(ts[-1]))
    assert max(float(jnp.max(jnp.abs(e_c))), float(jnp.max(jnp.abs(e_n)))) < 1e-12
    config = SolveConfig(
        solver=None,
        steps=kj.RollSteps(rtol=1e-8, atol=1e-10),
        events=kj.RollEvents(singular_tol=1e-3, pole_tol=1e-4),
        constraints=kj.RollConstraints(project=0, length_scale=1.0, linear_solve="qr"),
        n_joints=None,
    )
    p = _Solve(FK, TIP, OBJ, y0, ts, config)
    args = (FK, TIP, OBJ, motion)
    cond = p.event().cond_fn["margin"]
    want = float(jnp.min(p.margins(-0.2, y0, args)))
    assert float(cond(t=0.2, y=y0, args=args)) == want
    assert want != float(jnp.min(p.margins(0.2, y0, args)))  # (the test can tell them apart)


def test_roll_batch_rejects_bad_input_and_differentiation():
    y0, motion = _general()
    ys = jnp.stack([y0, y0])
    ms = jax.tree.map(lambda x: jnp.stack([x, x]), motion)
    ts = jnp.linspace(0.0, 0.2, 3)
    with pytest.raises((ValueError, jaxtyping.TypeCheckError), match="y0"):
        kj.roll_batch(FK, TIP, OBJ, ms, y0, ts)
    with pytest.raises(ValueError, match="in_axes"):
        kj.roll_batch(FK, TIP, OBJ, ms, ys, ts, in_axes=(None, None, 1, 0))
    with pytest.raises(ValueError, match="motion"):
        kj.roll_batch(FK, TIP, OBJ, motion, ys, ts)  # unbatched motion marked batched
    with pytest.raises(ValueError, match="fractions"):
        kj.roll_batch(FK, TIP, OBJ, ms, ys, ts, compaction=kj.Compaction(fractions=(0.5, 1.5)))
    # the option roll_batch has not (None: the same as absent) is accepted as None
    jax.eval_shape(
        lambda y: kj.roll_batch(FK, TIP, OBJ, ms, y, ts, events=kj.RollEvents(root_finder=None)),
        ys,
    )
    with pytest.raises(ValueError, match="strictly monotonic"):
        kj.roll_batch(FK, TIP, OBJ, ms, ys, jnp.array([0.0, 0.2, 0.2]))
    with pytest.raises(TypeError, match="adjoint"):  # (no such parameter)
        kj.roll_batch(FK, TIP, OBJ, ms, ys, ts, adjoint=diffrax.ForwardMode())  # pyright: ignore
    with pytest.raises(ValueError, match="root_finder"):
        kj.roll_batch(
            FK, TIP, OBJ, ms, ys, ts, events=kj.RollEvents(root_finder=optx.Newton(1e-9, 1e-9))
        )
    with pytest.raises(TypeError, match="not differentiable"):
        jax.grad(lambda y: kj.roll_batch(FK, TIP, OBJ, ms, y, ts).y_final.sum())(ys)


def test_compaction_option_is_checked():
    for bad in (
        {"min_width": 0},
        {"fractions": (0.5, 0.0)},
        {"fractions": [0.5]},
        {"min_batch": 2.5},
    ):
        with pytest.raises((ValueError, jaxtyping.TypeCheckError), match="Compaction"):
            kj.Compaction(**bad)
    y0, motion = _general()
    with pytest.raises(TypeError, match="compaction"):
        kj.roll(FK, TIP, OBJ, motion, y0, jnp.linspace(0.0, 0.2, 3), compaction=64)


def test_roll_options_are_checked():
    bad = [
        (kj.RollSteps, {"rtol": -1.0}, "RollSteps.rtol"),
        (kj.RollSteps, {"dt0": 0.0}, "RollSteps.dt0"),
        (kj.RollSteps, {"dtmax": 0.0}, "RollSteps.dtmax"),
        (kj.RollSteps, {"max_steps": 0}, "RollSteps.max_steps"),
        (kj.RollEvents, {"singular_tol": -1e-3}, "RollEvents.singular_tol"),
        (kj.RollEvents, {"enabled": "no"}, "RollEvents.enabled"),
        (kj.RollConstraints, {"project": -1}, "RollConstraints.project"),
    ]
    for cls, kwargs, name in bad:
        with pytest.raises((ValueError, jaxtyping.TypeCheckError), match=name.split(".")[1]):
            cls(**kwargs)
    assert kj.RollSteps(dt0=-0.1).dt0 == -0.1  # a magnitude: its sign follows `ts`
    y0, motion = _general()
    with pytest.raises((TypeError, jaxtyping.TypeCheckError), match="compaction"):
        kj.roll_batch(FK, TIP, OBJ, motion, y0[None], jnp.linspace(0.0, 0.2, 3), compaction=None)


def _loss_parts(y0, radius, amp, motion):
    m = eqx.tree_at(lambda m: m.lin_amp, motion, amp)
    return kj.Ellipsoid(jnp.stack([radius, 0.4, 0.3])), m


W_LOSS = jnp.asarray(np.random.default_rng(7).normal(size=7))
TS_GRAD = jnp.linspace(0.0, 0.5, 3)


@pytest.fixture(scope="module")
def forward_jacobian():
    """d(w · final state)/d(initial state, object radius, motion amplitudes) through diffrax's
    ForwardMode adjoint (one compilation, shared by the two gradient tests)."""
    y0, motion = _general()

    @jax.jit
    def jac(y0, radius, amp):
        def loss(y0, radius, amp):
            obj, m = _loss_parts(y0, radius, amp, motion)
            sol = kj.roll(
                FK,
                TIP,
                obj,
                m,
                y0,
                TS_GRAD,
                steps=kj.RollSteps(rtol=1e-12, atol=1e-14),
                events=kj.RollEvents(enabled=False),
                constraints=kj.RollConstraints(start_tol=1.0),
                adjoint=diffrax.ForwardMode(),
            )
            return jnp.dot(W_LOSS, sol.y_final)

        return jax.jacfwd(loss, argnums=(0, 1, 2))(y0, radius, amp)

    args = (y0, jnp.asarray(0.5), motion.lin_amp)
    return motion, args, jac(*args)


@pytest.mark.xdist_group("rolling_jacobian")  # one worker computes the shared fixture
def test_gradients_match_central_differences(forward_jacobian):
    """The ForwardMode Jacobian against central differences of the forward solve (rtol 1e-12)."""
    motion, args, grads = forward_jacobian

    def loss_fd(y0, radius, amp):
        obj, m = _loss_parts(y0, radius, amp, motion)
        return jnp.dot(W_LOSS, run(FK, TIP, obj, m, y0, 0.5, 1e-12, start_tol=1.0).y_final)

    h = 1e-5
    rng = np.random.default_rng(8)
    dirs = [
        (jnp.asarray(rng.normal(size=7)), 0.0, 0.0 * motion.lin_amp),
        (0.0 * args[0], 1.0, 0.0 * motion.lin_amp),
        (0.0 * args[0], 0.0, jnp.asarray(rng.normal(size=(K, 3)))),
    ]
    for dy, dr, da in dirs:
        plus = loss_fd(args[0] + h * dy, args[1] + h * dr, args[2] + h * da)
        minus = loss_fd(args[0] - h * dy, args[1] - h * dr, args[2] - h * da)
        fd = (plus - minus) / (2 * h)
        ad = jnp.dot(grads[0], dy) + grads[1] * dr + jnp.sum(grads[2] * da)
        assert abs(fd) > 1e-3
        np.testing.assert_allclose(ad, fd, rtol=1e-6, atol=1e-8)


@pytest.mark.xdist_group("rolling_jacobian")  # one worker computes the shared fixture
def test_reverse_mode_default_adjoint_matches_forward_mode(forward_jacobian):
    """jax.grad through roll's defaults (RecursiveCheckpointAdjoint, events on) equals the
    ForwardMode Jacobian of the same solve."""
    motion, (y0, radius, _), fwd = forward_jacobian

    def loss(y0, radius):
        obj = kj.Ellipsoid(jnp.stack([radius, 0.4, 0.3]))
        sol = kj.roll(FK, TIP, obj, motion, y0, TS_GRAD, steps=kj.RollSteps(rtol=1e-12, atol=1e-14))
        return jnp.dot(W_LOSS, sol.y_final)

    rev = jax.jit(jax.grad(loss, argnums=(0, 1)))(y0, radius)
    assert float(jnp.linalg.norm(rev[0])) > 1e-2 and abs(float(rev[1])) > 1e-3
    for a, b in zip(rev, fwd[:2]):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-11)


class _Turned(eqx.Module):
    """``surface`` turned by the rotation ``r`` in its body frame (outward normal kept)."""

    surface: kj.Sphere
    r: jax.Array

    def __call__(self, u):
        return self.r @ self.surface(u)


def test_fingertip_chart_pole_located_by_root_finder():
    # The spinning-spheres case with the tip sphere turned so that its pole axis (body z) lies
    # along the palm-frame direction in which the contact moves over the tip: the contact
    # latitude on the tip is ωR/r · t, and chart quality cos²(lat) reaches pole_tol at t_tol.
    # (dtmax: with steps that carry the contact across the pole in one go, Newton from the step
    # end can fail -- `solver_failed` -- see the `root_finder` docstring)
    y0, motion = _spin_setup()
    turned = _Turned(TIP, jnp.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]))  # z -> y, x fixed
    sol = jax.jit(
        lambda y0: kj.roll(
            FK_AXIS,
            turned,
            OBJ_SPHERE,
            motion,
            y0,
            jnp.linspace(0.0, 1.0, 3),
            steps=kj.RollSteps(rtol=1e-10, atol=1e-12, dtmax=0.01),
            events=kj.RollEvents(pole_tol=1e-3, root_finder=optx.Newton(rtol=1e-10, atol=1e-10)),
        )
    )(y0)
    assert sol.result == kj.RollResults.chart_pole
    t_tol = np.arccos(np.sqrt(1e-3)) / (OMEGA * R_OBJ / R_TIP)
    np.testing.assert_allclose(float(sol.t_final), t_tol, rtol=1e-7)
    assert np.isinf(np.asarray(sol.contact_residual)[-1])  # saved times past the event


def _count_loops(jaxpr) -> int:
    n = 0
    for e in jaxpr.eqns:
        n += e.primitive.name == "while"
        for p in e.params.values():
            for q in p if isinstance(p, tuple | list) else (p,):
                if hasattr(q, "jaxpr"):
                    n += _count_loops(getattr(q.jaxpr, "jaxpr", q.jaxpr))
    return n


def test_roll_batch_below_min_batch_is_one_level():
    """A batch smaller than `Compaction.min_batch` runs lockstep on one level of the loop (a
    smaller program, the same steps); `min_batch=1` compacts it (here into levels of 3 and 2
    lanes: more copies of the step loop)."""
    cases = [_general(seed=s) for s in range(4)]
    y0s = jnp.stack([c[0] for c in cases])
    motions = jax.tree.map(lambda *x: jnp.stack(x), *[c[1] for c in cases])
    ts = jnp.linspace(0.0, 0.3, 3)
    compact = kj.Compaction(fractions=(0.6, 0.3), min_width=1, min_batch=1)

    def loops(compaction):
        f = lambda m, y: kj.roll_batch(FK, TIP, OBJ, m, y, ts, compaction=compaction)  # noqa: E731
        return _count_loops(jax.make_jaxpr(f)(motions, y0s).jaxpr)

    one_level = loops(kj.Compaction(fractions=()))
    assert loops(kj.Compaction()) == one_level < loops(compact)


def test_roll_batch_progress_reports_pieces_with_the_same_answers(monkeypatch):
    """With progress on, an eager roll_batch runs in host-side pieces of one compiled size (here
    pieces of 3 for 5 trajectories, the last padded), each reported as it ends; the answers
    are the whole batch's (every trajectory takes the same steps). Under jit nothing is
    reported."""
    import sys

    rb = sys.modules["kerrjax._rolling.roll_batch"]
    monkeypatch.setattr(rb, "_PIECES_MIN", 4)
    monkeypatch.setattr(rb, "_PIECES", 2)
    cases = [_general(seed=s) for s in range(5)]
    y0s = jnp.stack([c[0] for c in cases])
    motions = jax.tree.map(lambda *x: jnp.stack(x), *[c[1] for c in cases])
    ts = jnp.linspace(0.0, 0.3, 3)
    calls = []
    got = kj.roll_batch(FK, TIP, OBJ, motions, y0s, ts, progress=lambda d, t: calls.append((d, t)))
    assert calls == [(3, 5), (5, 5)]
    whole = jax.jit(
        lambda m, y: kj.roll_batch(FK, TIP, OBJ, m, y, ts, progress=lambda d, t: calls.append(d))
    )(motions, y0s)
    assert calls == [(3, 5), (5, 5)]  # (nothing from the traced call)
    assert got.theta.shape == whole.theta.shape == (5, 3, 3)
    assert [int(r) for r in got.result._value] == [0] * 5
    for k in ("num_steps", "num_accepted_steps", "num_rejected_steps", "max_steps"):
        np.testing.assert_array_equal(got.stats[k], whole.stats[k])
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(whole), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-14)
