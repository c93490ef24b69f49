"""Every small public function of sections 2 (geometry, surfaces, fingers, contact helpers)
under ``jit``, ``vmap`` and ``jvp``, the tangent against central finite differences (float64).

Each case maps one array argument to a pytree of arrays; the other arguments are fixed.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import kerrjax as kj

RNG = np.random.default_rng(7)
FK3 = kj.finger_3r((0.2, 1.0, 0.8))
TIP, OBJ = kj.Sphere(0.3), kj.Ellipsoid(jnp.array([0.5, 0.4, 0.3]))
Y0 = jnp.array([0.2, 0.6, 1.3, 0.1, -0.2, 0.5, 0.3])
POSE0 = kj.place_object(FK3, TIP, OBJ, Y0[:3], Y0[3:5], Y0[5:])
POE = kj.PoEFinger(
    [[0.0, 0, 1], [0, 1, 0], [0, 1, 0]],
    [[0.0, 0, 0], [0, 0, 0.2], [1.0, 0, 0.2]],
    [1.8, 0, 0.2],
)


def _frame(surface):
    return lambda u: kj.surface_frame(surface, u)


CASES = {
    # name: (function of one array, a point, the spread of the random batch around it)
    "skew": (kj.skew, jnp.array([0.3, -1.2, 0.5]), 1.0),
    "vee": (kj.vee, kj.skew(jnp.array([0.3, -1.2, 0.5])) + 0.1 * jnp.eye(3), 1.0),
    "normalize": (kj.normalize, jnp.array([0.3, -1.2, 0.5]), 0.3),
    "rotation_angle": (kj.rotation_angle, kj.so3_exp(jnp.array([0.3, -0.9, 0.5])), 0.0),
    "chart_quality": (kj.chart_quality, jnp.array([[1.0, 0.2], [0.1, 0.7], [0.3, -0.4]]), 0.3),
    "surface_normal": (kj.surface_normal(OBJ), jnp.array([0.4, 0.3]), 0.3),
    "flipped": (_frame(kj.flipped(kj.Torus(2.0, 0.5))), jnp.array([0.4, 0.3]), 0.3),
    "Plane": (_frame(kj.Plane()), jnp.array([0.4, -0.3]), 0.5),
    "Cylinder": (_frame(kj.Cylinder(0.7)), jnp.array([0.4, 0.3]), 0.3),
    "Torus": (_frame(kj.Torus(2.0, 0.5)), jnp.array([0.4, 0.3]), 0.3),
    "Superellipsoid": (
        _frame(kj.Superellipsoid(jnp.array([0.5, 0.4, 0.3]), 0.8, 0.9)),
        jnp.array([0.4, 0.3]),
        0.2,
    ),
    "Sphere radius": (
        lambda r: kj.surface_frame(kj.Sphere(r), jnp.array([0.4, 0.3])),
        jnp.array(0.7),
        0.2,
    ),
    "PoEFinger": (POE, jnp.array([0.3, -0.4, 0.8]), 0.3),
    "planar_finger": (
        kj.planar_finger(jnp.array([1.0, 0.7, 0.4])),
        jnp.array([0.3, -0.4, 0.8]),
        0.3,
    ),
    "finger_jacobians": (lambda th: kj.finger_jacobians(FK3, th), jnp.array([0.3, 0.6, 1.2]), 0.3),
    "contact_residuals": (lambda y: kj.contact_residuals(FK3, TIP, OBJ, y, POSE0), Y0, 0.05),
    "place_object": (lambda y: kj.place_object(FK3, TIP, OBJ, y[:3], y[3:5], y[5:], 0.3), Y0, 0.05),
    "contact_rates": (
        lambda w: kj.contact_rates(
            TIP, OBJ, Y0[3:5], Y0[5:], FK3(Y0[:3])[1], w, POSE0[1], jnp.zeros(3)
        ),
        jnp.array([0.3, -0.2, 0.5]),
        0.3,
    ),
    "so3_exp": (kj.so3_exp, jnp.array([0.3, -0.9, 0.5]), 0.3),
    "so3_log": (kj.so3_log, kj.so3_exp(jnp.array([0.3, -0.9, 0.5])), 0.0),
}


def _close(a, b, **kw):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), **kw)


@pytest.mark.parametrize("name", sorted(CASES))
def test_jit_vmap_jvp(name):
    f, x, spread = CASES[name]
    # a batch of nearby points (rotations: the same point) and a random direction (for a
    # rotation, along the group)
    xs = x + spread * jnp.asarray(RNG.normal(size=(3, *x.shape)))
    v = jnp.asarray(RNG.normal(size=x.shape))
    if name in ("rotation_angle", "so3_log"):
        v = kj.skew(jnp.asarray(RNG.normal(size=3))) @ x
    h = 1e-6

    @jax.jit  # one compilation per case: vmap, jvp and the references all inside
    def everything(x, xs, v):
        batched = jax.vmap(f)(xs)
        single = f(xs[1])
        _, tan = jax.jvp(f, (x,), (v,))
        fd = jax.tree.map(lambda a, b: (a - b) / (2 * h), f(x + h * v), f(x - h * v))
        return batched, single, tan, fd

    batched, single, tan, fd = everything(x, xs, v)
    _close(jax.tree.map(lambda a: a[1], batched), single, rtol=1e-12, atol=1e-13)
    _close(tan, fd, rtol=1e-6, atol=1e-8)
    assert all(np.all(np.isfinite(np.asarray(t))) for t in jax.tree.leaves(tan))
