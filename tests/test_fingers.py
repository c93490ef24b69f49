"""Fingers: autodiff Jacobians against the textbook geometric Jacobian; DH vs PoE."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from rolling_numpy import dh_kinematics

import kerrjax as kj

FK = kj.finger_3r((0.3, 1.0, 0.8))
_jac = jax.jit(kj.finger_jacobians)


def test_3r_jacobians_match_geometric_jacobian():
    for th in [np.array([0.3, 0.6, 1.2]), np.array([-1.0, 2.0, -0.4])]:
        o, r, jp, jo = _jac(FK, jnp.asarray(th))
        o2, r2, jp2, jo2 = dh_kinematics([0.0, 1.0, 0.8], [np.pi / 2, 0, 0], [0.3, 0, 0], th)
        for a, b in [(o, o2), (r, r2), (jp, jp2), (jo, jo2)]:
            np.testing.assert_allclose(a, b, atol=1e-13)
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-14)


def test_poe_equals_dh_for_planar_finger():
    lengths = jnp.array([1.0, 0.7, 0.4])
    dh = kj.planar_finger(lengths)
    pts = jnp.array([[0.0, 0, 0], [1.0, 0, 0], [1.7, 0, 0]])
    poe = kj.PoEFinger(jnp.tile(jnp.array([0.0, 0, 1]), (3, 1)), pts, jnp.array([2.1, 0, 0]))
    th = jnp.array([0.2, -0.5, 0.9])
    for a, b in zip(kj.finger_jacobians(dh, th), kj.finger_jacobians(poe, th), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-14)
    # planar: tip in the plane, angular velocity about z only
    o, r, jp, jo = kj.finger_jacobians(dh, th)
    assert abs(o[2]) < 1e-15 and np.allclose(jo[:2], 0)


def test_vmap_and_grad_over_link_length():
    ths = jnp.asarray(np.random.default_rng(0).normal(size=(5, 3)))
    out = jax.vmap(_jac, in_axes=(None, 0))(FK, ths)
    assert out[2].shape == (5, 3, 3)

    def tip_x(l2):
        return kj.finger_3r((0.3, l2, 0.8))(ths[0])[0][0]

    h = 1e-6
    np.testing.assert_allclose(
        jax.grad(tip_x)(1.0), (tip_x(1.0 + h) - tip_x(1.0 - h)) / (2 * h), atol=1e-9
    )


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="theta"):
        FK(jnp.zeros(4))
    with pytest.raises(ValueError, match="fk"):
        kj.finger_jacobians(lambda th: jnp.zeros(3), jnp.zeros(3))
    with pytest.raises(ValueError, match="alpha"):
        kj.DHFinger(a=[1.0, 1.0], alpha=[0.0], d=[0.0, 0.0])
    axes, pts = jnp.tile(jnp.array([0.0, 0, 1]), (2, 1)), jnp.zeros((2, 3))
    with pytest.raises(ValueError, match="non-zero"):
        kj.PoEFinger(axes.at[1].set(0.0), pts, jnp.ones(3))
    with pytest.raises(ValueError, match="home_R"):
        kj.PoEFinger(axes, pts, jnp.ones(3), jnp.eye(2))
    with pytest.raises(ValueError, match="lower"):
        kj.PoEFinger(axes, pts, jnp.ones(3), lower=jnp.zeros(3))
    with pytest.raises(ValueError, match="points"):
        kj.PoEFinger(axes, pts[:1], jnp.ones(3))
