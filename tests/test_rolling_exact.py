"""The contact core (eqs. 27, 29) against exact rolling results (issue 3, item 11).

Both bodies' motions are prescribed in closed form; the surface parameters are integrated from
``kerrjax.contact_rates`` with scipy's DOP853 and compared with the closed-form contact points.
Final rotations are *reconstructed from the integrated contact paths* (contact normal and path
tangent on the body versus in space) and compared with the exact rolling results.
"""

import jax
import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

import kerrjax as kj

SPH = kj.Sphere(0.5)
PLANE = kj.Plane()


@jax.jit
def _rates_plane(ut, ub, t_r, w_t):
    return kj.contact_rates(SPH, PLANE, ut, ub, t_r, w_t, jnp.eye(3), jnp.zeros(3))


@jax.jit
def _rates_sphere(big, ut, ub, t_r, w_t):
    return kj.contact_rates(SPH, kj.Sphere(big), ut, ub, t_r, w_t, jnp.eye(3), jnp.zeros(3))


def _uv_of(point):
    """(longitude, latitude) of a point on a sphere centered at the origin."""
    x, y, z = point
    return np.array([np.arctan2(y, x), np.arcsin(z / np.linalg.norm(point))])


def _expm(w):
    return Rotation.from_rotvec(np.asarray(w)).as_matrix()


def _integrate(rates, rot, omega, y0, t1=1.0, n=21):
    def rhs(t, y):
        a, b = rates(jnp.asarray(y[:2]), jnp.asarray(y[2:]), jnp.asarray(rot(t)), omega(t))
        return np.concatenate([a, b])

    ts = np.linspace(0.0, t1, n)
    sol = solve_ivp(rhs, (0, t1), y0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=ts)
    assert sol.success
    return ts, sol.y.T


def _reconstruct(q_body, tau_body, n_space, tau_space):
    """Rotation mapping the body's contact normal and path tangent onto their spatial images."""

    def frame(n, t):
        n = n / np.linalg.norm(n)
        t = t - np.dot(t, n) * n
        t = t / np.linalg.norm(t)
        return np.stack([n, t, np.cross(n, t)], axis=1)

    return frame(n_space, tau_space) @ frame(q_body, tau_body).T


def _tip_tangent(ut, rates_ut):
    return np.asarray(kj.surface_frame(SPH, jnp.asarray(ut)).J_c) @ np.asarray(rates_ut)


def test_sphere_rolls_straight_on_plane():
    r, big_l = 0.5, 1.3
    d = np.array([np.cos(0.4), np.sin(0.4), 0.0])
    a = np.cross([0, 0, 1.0], d)
    r0 = _expm([0.3, 0.0, 0.0]) @ Rotation.align_vectors([a], [[0, 0, 1.0]])[0].as_matrix()

    def rot(t):
        return _expm(t * big_l / r * a) @ r0

    omega = lambda t: jnp.asarray(big_l / r * a)  # noqa: E731
    y0 = np.concatenate([_uv_of(r0.T @ [0, 0, -r]), [0.2, -0.1]])
    ts, ys = _integrate(_rates_plane, rot, omega, y0)
    for t, y in zip(ts, ys, strict=True):
        np.testing.assert_allclose(SPH(jnp.asarray(y[:2])), rot(t).T @ [0, 0, -r], atol=1e-9)
        np.testing.assert_allclose(y[2:], [0.2, -0.1] + big_l * t * d[:2], atol=1e-9)
    # contact point on the sphere: L along a great circle (angle L/r between the end points)
    p0, p1 = SPH(jnp.asarray(ys[0, :2])), SPH(jnp.asarray(ys[-1, :2]))
    ang = np.arccos(np.clip(np.dot(p0, p1) / r**2, -1, 1))
    np.testing.assert_allclose(ang, big_l / r, atol=1e-9)
    axis_body = r0.T @ a
    on_circle = [np.dot(SPH(jnp.asarray(y[:2])), axis_body) for y in ys]
    np.testing.assert_allclose(on_circle, 0, atol=1e-9)
    # the rotation reconstructed from the final contact: L/r about e_z × d
    ut_dot, _ = _rates_plane(jnp.asarray(ys[-1, :2]), jnp.asarray(ys[-1, 2:]), rot(1.0), omega(1.0))
    rec = _reconstruct(np.asarray(p1), _tip_tangent(ys[-1, :2], ut_dot), [0, 0, -1.0], d)
    turned = Rotation.from_matrix(rec @ r0.T).as_rotvec()
    np.testing.assert_allclose(turned, big_l / r * a, atol=1e-8)


def _circle_case(rho, r=0.5):
    er0 = np.array([1.0, 0, 0])
    b = -(rho / r) * er0 - np.array([0, 0, 1.0])
    r0 = Rotation.align_vectors([b / np.linalg.norm(b)], [[1.0, 0, 0]])[0].as_matrix()

    def rot(t):
        phi = 2 * np.pi * t
        return _expm([0, 0, phi]) @ _expm(phi * b) @ r0

    def omega(t):
        phi = 2 * np.pi * t
        return jnp.asarray(-(rho * 2 * np.pi / r) * np.array([np.cos(phi), np.sin(phi), 0.0]))

    y0 = np.concatenate([_uv_of(r0.T @ [0, 0, -r]), [rho, 0.0]])
    ts, ys = _integrate(_rates_plane, rot, omega, y0, n=41)
    for t, y in zip(ts, ys, strict=True):
        np.testing.assert_allclose(SPH(jnp.asarray(y[:2])), rot(t).T @ [0, 0, -r], atol=1e-9)
        phi = 2 * np.pi * t
        np.testing.assert_allclose(y[2:], rho * np.array([np.cos(phi), np.sin(phi)]), atol=1e-9)
    ut_dot, _ = _rates_plane(jnp.asarray(ys[-1, :2]), jnp.asarray(ys[-1, 2:]), rot(1.0), omega(1.0))
    q = np.asarray(SPH(jnp.asarray(ys[-1, :2])))
    rec = _reconstruct(q, _tip_tangent(ys[-1, :2], ut_dot), [0, 0, -1.0], [0, 1.0, 0])
    return ys, rec, r0


def test_sphere_rolls_round_a_circle_without_spin():
    rho, r = 0.65, 0.5
    ys, rec, r0 = _circle_case(rho, r)
    a_hat = -(rho * np.array([1.0, 0, 0]) + r * np.array([0, 0, 1.0])) / np.hypot(rho, r)
    expected = _expm(2 * np.pi * np.sqrt(1 + rho**2 / r**2) * a_hat)
    np.testing.assert_allclose(rec @ r0.T, expected, atol=1e-8)


def test_sphere_circle_with_rho_sqrt_n2_minus_1_returns_to_identity():
    r = 0.5
    ys, rec, r0 = _circle_case(np.sqrt(3.0) * r, r)  # n = 2
    np.testing.assert_allclose(rec @ r0.T, np.eye(3), atol=1e-8)
    np.testing.assert_allclose(SPH(jnp.asarray(ys[-1, :2])), SPH(jnp.asarray(ys[0, :2])), atol=1e-9)


def test_sphere_rolls_round_great_circle_of_sphere():
    r, big = 0.5, 1.2
    k = (big + r) / r
    r0 = _expm([0.4, 0.0, 0.0])

    def rot(t):
        return _expm([0, 0, k * 2 * np.pi * t]) @ r0

    omega = lambda t: jnp.asarray([0.0, 0.0, k * 2 * np.pi])  # noqa: E731
    rates = lambda ut, ub, tr, w: _rates_sphere(big, ut, ub, tr, w)  # noqa: E731
    y0 = np.concatenate([_uv_of(r0.T @ [-r, 0, 0]), [0.0, 0.0]])
    ts, ys = _integrate(rates, rot, omega, y0, n=41)
    for t, y in zip(ts, ys, strict=True):
        phi = 2 * np.pi * t
        er = np.array([np.cos(phi), np.sin(phi), 0.0])
        np.testing.assert_allclose(y[2:], [phi, 0.0], atol=1e-9)  # a great circle of the object
        np.testing.assert_allclose(SPH(jnp.asarray(y[:2])), rot(t).T @ (-r * er), atol=1e-9)
    ut_dot, _ = rates(jnp.asarray(ys[-1, :2]), jnp.asarray(ys[-1, 2:]), rot(1.0), omega(1.0))
    q = np.asarray(SPH(jnp.asarray(ys[-1, :2])))
    rec = _reconstruct(q, _tip_tangent(ys[-1, :2], ut_dot), [-1.0, 0, 0], [0, 1.0, 0])
    np.testing.assert_allclose(rec @ r0.T, _expm([0, 0, 2 * np.pi * k]), atol=1e-8)


TIP = kj.Ellipsoid(jnp.array([0.3, 0.2, 0.25]))


def _config(torus_r, ut, ub, w_t, w_b):
    """A touching pose of an ellipsoid (tip) on a torus (object) and the core's rates."""
    obj = kj.Torus(1.0, torus_r)
    t_r = kj.so3_exp(jnp.array([0.3, -0.2, 0.5]))
    ft, fb = kj.surface_frame(TIP, ut), kj.surface_frame(obj, ub)
    from kerrjax._rolling.contact import align

    b_r = align(-fb.n, t_r @ ft.n)
    rates = kj.contact_rates(TIP, obj, ut, ub, t_r, w_t, b_r, w_b)
    return obj, t_r, b_r, ft, fb, rates


_config_jit = jax.jit(_config)


def test_same_arc_length_rate_on_any_two_surfaces_and_constraints_preserved():
    rng = np.random.default_rng(3)
    for _ in range(3):
        ut, ub = jnp.asarray(rng.uniform(-1, 1, 2)), jnp.asarray(rng.uniform(-1, 1, 2))
        w_t, w_b = jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=3))
        obj, t_r, b_r, ft, fb, (dut, dub) = _config_jit(0.4, ut, ub, w_t, w_b)
        vt, vb = t_r @ ft.J_c @ dut, b_r @ fb.J_c @ dub
        np.testing.assert_allclose(np.linalg.norm(vt), np.linalg.norm(vb), rtol=1e-12)
        np.testing.assert_allclose(vt, vb, atol=1e-12)
        # advancing both bodies and the parameters keeps eqs. 23-24 to second order in h
        o_t = jnp.zeros(3)
        o_b = o_t + t_r @ ft.c - b_r @ fb.c
        c = t_r @ ft.c
        v_b = jnp.cross(w_t, c - o_t) - jnp.cross(w_b, c - o_b)  # no slip at the contact

        for h in (1e-4, -1e-4):
            tr = kj.so3_exp(h * w_t) @ t_r
            br = kj.so3_exp(h * w_b) @ b_r
            ft2 = kj.surface_frame(TIP, ut + h * dut)
            fb2 = kj.surface_frame(obj, ub + h * dub)
            e_c = o_t + tr @ ft2.c - (o_b + h * v_b) - br @ fb2.c
            e_n = tr @ ft2.n + br @ fb2.n
            err = np.linalg.norm(np.concatenate([e_c, e_n]))
            assert err < 1e-6, err  # O(h²); wrong rates would give O(h) ≈ 1e-4


def test_contact_rates_vmap_and_grad_vs_fd():
    rng = np.random.default_rng(4)
    ut = jnp.asarray(rng.uniform(-1, 1, (4, 2)))
    ub = jnp.asarray(rng.uniform(-1, 1, (4, 2)))
    w = jnp.asarray(rng.normal(size=(4, 3)))
    batched = jax.vmap(_config_jit, in_axes=(None, 0, 0, 0, None))(0.4, ut, ub, w, jnp.zeros(3))
    assert batched[-1][0].shape == (4, 2)
    one = _config_jit(0.4, ut[1], ub[1], w[1], jnp.zeros(3))
    np.testing.assert_allclose(batched[-1][0][1], one[-1][0], atol=1e-13)

    def f(rad):
        return _config(rad, ut[0], ub[0], w[0], jnp.zeros(3))[-1][1][0]

    h = 1e-6
    f = jax.jit(f)  # eager, every primitive would compile on its own (that costs more here)
    np.testing.assert_allclose(
        jax.jit(jax.grad(f))(0.4), (f(0.4 + h) - f(0.4 - h)) / (2 * h), rtol=1e-6
    )
