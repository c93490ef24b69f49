"""Ferrari–Canny ε: a case worked by hand, the jittable search against Qhull, gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from grasp_refs import SHAPE_ERRORS, random_frame

import kerrjax as kj

FR = kj.FerrariCannyResults


def twelve_frictionless(c):
    """Twelve frictionless contacts whose wrenches (ρ = 1) are (±e_i; ±c e_σ(i)) in the three
    orthogonal planes (f_x, m_y), (f_y, m_z), (f_z, m_x): e.g. normal +e_x at (-1, 0, ±c) has
    moment (-1, 0, ±c) × e_x = (0, ±c, 0)."""
    p, n = [], []
    for i in range(3):
        l = (i + 2) % 3  # force along e_i, offset along e_l: moment along e_(i+1)
        for s in (1.0, -1.0):
            for t in (1.0, -1.0):
                e = np.zeros(3)
                e[i] = s
                p.append(-jnp.asarray(e) + t * c * s * jnp.eye(3)[l])  # (q × e)_(i+1) = t c
                n.append(e)
    return jnp.stack(p), jnp.asarray(np.array(n))


def test_worked_by_hand():
    # The wrench space is the free sum of three rectangles with vertices (±1, ±c) in orthogonal
    # planes; its polar is the product of their polars, so 1/ε² = Σ 1/ε_i² with ε_i = min(1, c):
    # ε = min(1, c)/√3.
    def eps(c):
        p, n = twelve_frictionless(c)
        frames = jax.vmap(kj.contact_frame)(n)
        return kj.ferrari_canny(p, frames, "frictionless", 0.0, torque_scale=1.0)

    for c in (0.5, 2.0):
        sol = eps(jnp.asarray(c))
        assert sol.result == FR.successful
        np.testing.assert_allclose(sol.epsilon, min(1.0, c) / np.sqrt(3), rtol=1e-12)
        p, n = twelve_frictionless(c)
        exact, _ = kj.ferrari_canny_exact(
            p, jax.vmap(kj.contact_frame)(n), "frictionless", 0.0, torque_scale=1.0
        )
        np.testing.assert_allclose(exact, min(1.0, c) / np.sqrt(3), rtol=1e-12)
    # dε/dc = 1/√3 below c = 1 (through the positions), 0 above
    g = jax.grad(lambda c: eps(c).epsilon)
    np.testing.assert_allclose(g(jnp.asarray(0.5)), 1 / np.sqrt(3), rtol=1e-10)
    np.testing.assert_allclose(g(jnp.asarray(2.0)), 0.0, atol=1e-12)


def random_grasps(seed, models, count, noise=0.25):
    rng = np.random.default_rng(seed)
    k = len(models)
    P, R, MU = [], [], []
    for _ in range(count):
        p = rng.normal(size=(k, 3)) * np.array([1.0, 0.8, 0.6])
        R.append(
            np.stack([random_frame(rng, -p[i] + noise * rng.normal(size=3)) for i in range(k)])
        )
        P.append(p)
        MU.append(rng.uniform(0.3, 1.0, k))
    return tuple(jnp.asarray(np.array(v)) for v in (P, R, MU))


CASES = [  # (models, norm, seed, count): Qhull on Linf's 512 Minkowski points is the slow part
    (("point",) * 4, "L1", 0, 60),
    (("soft", "soft", "point"), "L1", 1, 60),
    (("point",) * 3, "Linf", 2, 30),
]


@pytest.mark.parametrize("models, norm, seed, count", CASES)
def test_jittable_search_matches_qhull(models, norm, seed, count):
    P, R, MU = random_grasps(seed, models, count)
    fn = jax.jit(jax.vmap(lambda p, r, m: kj.ferrari_canny(p, r, models, m, mu_t=0.1, norm=norm)))
    sol = fn(P, R, MU)
    inside = 0
    for i in range(count):
        ref, u_ref = kj.ferrari_canny_exact(
            np.asarray(P[i]), np.asarray(R[i]), models, np.asarray(MU[i]), mu_t=0.1, norm=norm
        )
        eps, code = float(sol.epsilon[i]), int(sol.result._value[i])
        assert abs(eps - ref) <= 1e-9 * max(1.0, ref), (models, norm, i, eps, ref)
        if ref > 1e-9:
            inside += 1
            assert code in (FR.successful._value, FR.max_steps_reached._value)
            np.testing.assert_allclose(sol.direction[i], u_ref, atol=1e-6)
        else:
            assert code == FR.not_inside._value
    assert 3 <= inside <= count - 3, inside  # both verdicts exercised
    assert not np.any(np.isnan(np.asarray(sol.epsilon)))


def test_gradients_against_finite_differences_and_errors():
    models = ("point",) * 4
    P, R, MU = random_grasps(0, models, 60)
    eps_all = jax.vmap(lambda p, r, m: kj.ferrari_canny(p, r, models, m).epsilon)(P, R, MU)
    i = int(np.argmax(np.asarray(eps_all)))  # a grasp well inside
    p, frames, mu = P[i], R[i], MU[i]

    def eps(p, mu, rho):
        return kj.ferrari_canny(p, frames, models, mu, torque_scale=rho).epsilon

    f = jax.jit(eps)
    rho = jnp.asarray(1.3)
    assert f(p, mu, rho) > 0
    grads = jax.jit(jax.grad(eps, argnums=(0, 1, 2)))(p, mu, rho)
    rng = np.random.default_rng(4)
    h = 1e-6
    args = [p, mu, rho]
    for k in range(3):
        d = jnp.asarray(rng.normal(size=np.shape(args[k])))
        plus, minus = list(args), list(args)
        plus[k], minus[k] = args[k] + h * d, args[k] - h * d
        fd = (f(*plus) - f(*minus)) / (2 * h)
        np.testing.assert_allclose(jnp.sum(grads[k] * d), fd, rtol=1e-6, atol=1e-9)
    # non-finite input: a code, ε = 0, finite gradients
    bad = kj.ferrari_canny(p.at[0, 0].set(jnp.nan), frames, models, mu)
    assert bad.result == FR.nonfinite and float(bad.epsilon) == 0
    g = jax.grad(lambda p: kj.ferrari_canny(p.at[0, 0].set(jnp.nan), frames, models, mu).epsilon)(p)
    assert np.all(np.isfinite(np.asarray(g)))
    # a traced negative μ: a code (a concrete one raises, below)
    neg = jax.jit(lambda m: kj.ferrari_canny(p, frames, models, m))(-mu)
    assert neg.result == FR.invalid_value and float(neg.epsilon) == 0
    with pytest.raises(ValueError, match="facets"):
        kj.ferrari_canny(p, frames, models, mu, facets=2)
    with pytest.raises(ValueError, match="norm"):
        kj.ferrari_canny(p, frames, models, mu, norm="L2")
    with pytest.raises(ValueError, match="mu_t"):
        kj.ferrari_canny(p, frames, "soft", mu)
    with pytest.raises(ValueError, match="mu"):
        kj.ferrari_canny(p, frames, models, -mu)
    with pytest.raises(ValueError, match="Minkowski"):
        kj.ferrari_canny(p, frames, models, mu, norm="Linf", facets=16)
    with pytest.raises(SHAPE_ERRORS, match="frames"):
        kj.ferrari_canny(p, frames[:3], models, mu)
    with pytest.raises(TypeError, match="concrete"):
        jax.jit(lambda p: kj.ferrari_canny_exact(p, frames, models, mu)[0])(p)
