"""Surfaces: autodiff normals against closed forms, orientation, poles, transforms."""

import jax
import jax.numpy as jnp
import jaxtyping
import numpy as np
import pytest

import kerrjax as kj

U = jnp.array([0.7, -0.4])


@jax.jit
def _frame_ell(ax, u):
    return kj.surface_frame(kj.Ellipsoid(ax), u)


def test_ellipsoid_normal_matches_implicit_gradient_and_fd():
    ax = jnp.array([0.5, 0.3, 0.2])
    f = _frame_ell(ax, U)
    x = f.c
    ref = x / ax**2
    np.testing.assert_allclose(f.n, ref / np.linalg.norm(ref), atol=1e-14)
    # J_c, J_n against central differences of the point and of the closed-form normal
    h = 1e-6
    for i in range(2):
        e = jnp.eye(2)[i] * h
        fp, fm = _frame_ell(ax, U + e), _frame_ell(ax, U - e)
        np.testing.assert_allclose(f.J_c[:, i], (fp.c - fm.c) / (2 * h), atol=1e-9)
        np.testing.assert_allclose(f.J_n[:, i], (fp.n - fm.n) / (2 * h), atol=1e-8)


@pytest.mark.parametrize(
    "surface, inside",
    [
        (kj.Sphere(0.7), lambda c: jnp.zeros(3)),
        (kj.Ellipsoid(jnp.array([1.0, 2.0, 0.5])), lambda c: jnp.zeros(3)),
        (kj.Cylinder(0.4), lambda c: jnp.array([0.0, 0.0, c[2]])),
        (kj.Torus(2.0, 0.5), lambda c: 2.0 * jnp.array([c[0], c[1], 0.0]) / jnp.hypot(c[0], c[1])),
        (kj.Superellipsoid(jnp.array([1.0, 0.8, 0.6]), 0.5, 0.7), lambda c: jnp.zeros(3)),
        (kj.Plane(), lambda c: c - jnp.array([0.0, 0.0, 1.0])),
    ],
)
def test_builtin_normals_point_outward(surface, inside):
    for u in [jnp.array([0.3, 0.2]), jnp.array([2.0, -0.5]), jnp.array([-1.2, 0.9])]:
        f = kj.surface_frame(surface, u)
        assert np.isclose(np.linalg.norm(f.n), 1.0)
        assert jnp.dot(f.n, f.c - inside(f.c)) > 0
        np.testing.assert_allclose(f.n @ f.J_c, 0.0, atol=1e-12)  # normal ⟂ tangents


def test_sphere_normal_is_radial_and_flip_reverses():
    s = kj.Sphere(2.0)
    f = kj.surface_frame(s, U)
    np.testing.assert_allclose(f.n, f.c / 2.0, atol=1e-15)
    g = kj.surface_frame(kj.flipped(s), U[::-1])
    np.testing.assert_allclose(g.c, f.c)
    np.testing.assert_allclose(g.n, -f.n, atol=1e-15)
    np.testing.assert_allclose(kj.surface_normal(s)(U), f.n)


def test_superellipsoid_reduces_to_ellipsoid():
    ax = jnp.array([1.0, 0.8, 0.6])
    a = kj.surface_frame(kj.Superellipsoid(ax, 1.0, 1.0), U)
    b = kj.surface_frame(kj.Ellipsoid(ax), U)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_allclose(x, y, atol=1e-14)


def test_sphere_pole_is_finite_and_detected():
    pole = jnp.array([0.3, jnp.pi / 2])
    f = kj.surface_frame(kj.Sphere(1.0), pole)
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(f))
    assert kj.chart_quality(f.J_c) < 1e-20
    assert np.isclose(kj.chart_quality(kj.surface_frame(kj.Sphere(1.0), U).J_c), np.cos(U[1]) ** 2)
    g = jax.grad(lambda u: kj.chart_quality(kj.surface_frame(kj.Sphere(1.0), u).J_c))(pole)
    assert np.all(np.isfinite(g))


def test_jit_vmap_grad_over_geometry():
    us = jnp.stack([jnp.linspace(-1, 1, 7), jnp.linspace(-0.5, 0.5, 7)], axis=1)
    ax = jnp.array([0.5, 0.3, 0.2])
    batched = jax.vmap(_frame_ell, in_axes=(None, 0))(ax, us)
    assert batched.J_n.shape == (7, 3, 2)
    one = _frame_ell(ax, us[3])
    np.testing.assert_allclose(batched.n[3], one.n)
    # gradient of the normal's z component with respect to the semi-axes vs central differences
    f = lambda ax: _frame_ell(ax, U).n[2]  # noqa: E731
    g = jax.grad(f)(ax)
    h = 1e-6
    fd = [(f(ax + h * e) - f(ax - h * e)) / (2 * h) for e in jnp.eye(3)]
    np.testing.assert_allclose(g, fd, atol=1e-8)


def test_bad_surface_shapes_raise():
    with pytest.raises(ValueError, match="shape \\(3,\\)"):
        kj.surface_frame(lambda u: jnp.ones(4), U)
    # (beartype checks the annotated shape first, naming the parameter)
    with pytest.raises((ValueError, jaxtyping.TypeCheckError), match="shape \\(2,\\)|'u'"):
        kj.surface_frame(kj.Sphere(1.0), jnp.ones(3))
