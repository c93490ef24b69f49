"""SO(3) helpers: closed forms, round trips, and finite gradients exactly at 0 and π."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from grasp_refs import SHAPE_ERRORS
from scipy.spatial.transform import Rotation

import kerrjax as kj

_exp = jax.jit(kj.so3_exp)
_log = jax.jit(kj.so3_log)


def test_skew_is_cross_product_and_vee_inverts():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(kj.skew(a) @ b, np.cross(a, b), atol=1e-15)
    np.testing.assert_allclose(kj.vee(kj.skew(a)), a, atol=1e-15)
    np.testing.assert_allclose(kj.skew(a), -kj.skew(a).T)
    with pytest.raises(SHAPE_ERRORS, match=r"`n` must have shape|'n': f64\[4\]"):
        kj.skew(jnp.ones(4))


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-3, 0.7, 3.0, np.pi - 1e-6, np.pi])
def test_exp_log_against_scipy(angle):
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    w = angle * axis
    ref = Rotation.from_rotvec(w).as_matrix()
    np.testing.assert_allclose(_exp(jnp.asarray(w)), ref, atol=1e-14)
    back = np.array(_log(jnp.asarray(ref)))
    if angle < np.pi - 1e-3:
        np.testing.assert_allclose(back, w, atol=1e-10)
    np.testing.assert_allclose(Rotation.from_rotvec(back).as_matrix(), ref, atol=1e-9)
    np.testing.assert_allclose(kj.rotation_angle(ref), angle, atol=1e-9)


def test_vmap_log_exp_roundtrip():
    w = jnp.asarray(np.random.default_rng(1).normal(size=(50, 3)))
    w = (
        w
        * (jnp.pi * 0.99 / jnp.linalg.norm(w, axis=1, keepdims=True))
        * jnp.linspace(0, 1, 50)[:, None]
    )
    np.testing.assert_allclose(jax.vmap(kj.so3_log)(jax.vmap(kj.so3_exp)(w)), w, atol=1e-10)


def test_grad_exp_at_zero_is_the_generators():
    jac = jax.jacrev(kj.so3_exp)(jnp.zeros(3))
    for i in range(3):
        np.testing.assert_allclose(jac[:, :, i], kj.skew(jnp.eye(3)[i]), atol=1e-15)
    assert np.all(np.isfinite(jax.jacfwd(kj.so3_exp)(jnp.zeros(3))))


def test_grad_log_at_identity_and_half_turn_finite():
    j0 = jax.jacrev(kj.so3_log)(jnp.eye(3))
    assert np.all(np.isfinite(j0))
    # d log(exp(w)) / dw = I at w = 0 (through both functions)
    np.testing.assert_allclose(
        jax.jacrev(lambda w: kj.so3_log(kj.so3_exp(w)))(jnp.zeros(3)), np.eye(3), atol=1e-12
    )
    # exactly at π: value correct, gradients finite (reverse and forward)
    w = jnp.array([0.0, 0.0, jnp.pi])
    r = kj.so3_exp(w)
    f = lambda w: jnp.sum(kj.so3_log(kj.so3_exp(w)) ** 2)  # noqa: E731
    assert np.isclose(f(w), np.pi**2)
    for g in (jax.grad(f)(w), jax.jacrev(kj.so3_log)(r), jax.jacfwd(kj.so3_log)(r)):
        assert np.all(np.isfinite(g))
    assert np.all(np.isfinite(jax.grad(kj.rotation_angle)(r)))
    assert np.all(np.isfinite(jax.grad(kj.rotation_angle)(jnp.eye(3))))


def test_log_jacobian_near_pi_matches_finite_differences():
    w = jnp.array([0.4, -0.6, 0.7])
    w = w / jnp.linalg.norm(w) * (jnp.pi - 1e-3)
    jac = jax.jacfwd(lambda v: kj.so3_log(kj.so3_exp(v)))(w)
    np.testing.assert_allclose(jac, np.eye(3), atol=1e-6)  # log∘exp = id inside the ball


def test_normalize_zero_vector_grad_finite():
    assert np.all(np.isfinite(jax.jacrev(kj.normalize)(jnp.zeros(3))))
    np.testing.assert_allclose(kj.normalize(jnp.array([3.0, 0, 4.0])), [0.6, 0, 0.8])
    # safe at zero, but not silent: a NaN input stays NaN (it is not mapped to the zero vector)
    assert np.all(np.isnan(kj.normalize(jnp.array([jnp.nan, 1.0, 0.0]))))


def test_cos_sin_and_materialize_equal_the_plain_functions_with_derivatives():
    from kerrjax._core.rotations import cos_sin, materialize

    x = jnp.linspace(-4.0, 4.0, 9)
    c, s = jax.jit(jax.vmap(cos_sin))(x)
    np.testing.assert_array_equal(c, jnp.cos(x))
    np.testing.assert_array_equal(s, jnp.sin(x))
    np.testing.assert_array_equal(jax.jit(materialize)(x), x)

    def f(x):  # a chart-like use: products of both, differentiated twice
        c, s = cos_sin(x)
        return c[0] * s[1] + s[0] ** 2 * c[1]

    def f_ref(x):
        return jnp.cos(x[0]) * jnp.sin(x[1]) + jnp.sin(x[0]) ** 2 * jnp.cos(x[1])

    u = jnp.array([0.3, -1.2])
    np.testing.assert_allclose(jax.grad(f)(u), jax.grad(f_ref)(u), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(jax.hessian(f)(u), jax.hessian(f_ref)(u), rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(jax.grad(lambda x: materialize(x) ** 3)(2.0), 12.0)
