"""Force closure: cases checked by hand, and a convex-hull test of the pyramid approximation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from grasp_refs import SHAPE_ERRORS, random_frame
from scipy.spatial import ConvexHull, QhullError

import kerrjax as kj

FACETS = 8


def frames_for(normals):
    return jax.vmap(kj.contact_frame)(jnp.asarray(normals, float))


def test_cases_checked_by_hand():
    p2 = np.array([[1.0, 0, 0], [-1, 0, 0]])
    # two antipodal point contacts on a sphere: no torque about their axis (rank 5)
    r = kj.force_closure(p2, frames_for(-p2), "point", 0.5)
    assert not r.closure and int(r.rank) == 5 and float(r.margin) <= 0
    # two antipodal soft contacts: yes; by hand the worst margin is torsion's μ_t c_n = 0.1/2
    r = kj.force_closure(p2, frames_for(-p2), "soft", 0.5, mu_t=0.1)
    assert r.closure and int(r.rank) == 6
    np.testing.assert_allclose(r.margin, 0.05, atol=1e-8)
    np.testing.assert_allclose(kj.grasp_matrix(p2, frames_for(-p2), "soft") @ r.C, 0, atol=1e-9)
    # three point contacts 120° apart on a great circle, μ = 0.5: yes; c_n = 1/3 each and the
    # cone margin μ c_n = 1/6 is the worst
    th = 2 * np.pi * np.arange(3) / 3
    p3 = np.stack([np.cos(th), np.sin(th), 0 * th], axis=1)
    r = kj.force_closure(p3, frames_for(-p3), "point", 0.5)
    assert r.closure and int(r.rank) == 6
    np.testing.assert_allclose(r.margin, 0.5 / 3, atol=1e-8)
    # ... and frictionless there: no
    assert not kj.force_closure(p3, frames_for(-p3), "frictionless", 0.0).closure
    # six frictionless contacts: no (W is 6 x 6; at best rank 6 and then no internal force)
    rng = np.random.default_rng(0)
    axes = np.array([1.0, 2.0, 3.0])  # an ellipsoid, so that the normals miss the centre
    q = rng.normal(size=(6, 3))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    p6 = q * axes
    r = kj.force_closure(p6, frames_for(-q / axes), "frictionless", 0.0)
    assert not r.closure and int(r.rank) == 6 and float(r.margin) == -np.inf
    assert r.result == kj.GraspResults.infeasible
    # on a sphere all six normals pass through the centre: rank 3
    r = kj.force_closure(q, frames_for(-q), "frictionless", 0.0)
    assert not r.closure and int(r.rank) == 3
    # critical friction: three contacts on a plane's circle with normals tilted out of the
    # plane by 45° resist nothing along -z unless μ >= 1 (here the cone test is exact)
    tilt = -p3 + np.array([0, 0, 1.0])
    assert not kj.force_closure(p3, frames_for(tilt), "point", 0.9).closure
    assert kj.force_closure(p3, frames_for(tilt), "point", 1.1).closure


def hull_closure(positions, frames, models, mu, mu_t, K):
    """Origin strictly inside the convex hull of the pyramids' edge wrenches (scipy Qhull)."""
    phi = 2 * np.pi * np.arange(K) / K + np.pi / K  # the inscribed pyramid's edges
    W = []
    for p, R, m, u, ut in zip(positions, frames, models, mu, mu_t):
        tx, ty, n = R[:, 0], R[:, 1], R[:, 2]
        if m == "frictionless":
            W.append(np.r_[n, np.cross(p, n)])
            continue
        for a in phi:
            f = n + u * (np.cos(a) * tx + np.sin(a) * ty)
            if m == "point":
                W.append(np.r_[f, np.cross(p, f)])
            else:
                for sign in (1, -1):
                    W.append(np.r_[f, np.cross(p, f) + sign * ut * n])
    W = np.array(W)
    try:
        hull = ConvexHull(W)
    except QhullError:  # the wrenches do not span R⁶
        return False, 0.0
    offsets = hull.equations[:, -1]  # normal·x + offset <= 0 inside
    return bool(np.all(offsets < 0)), float(-np.max(offsets))


@pytest.mark.parametrize(
    "seed, models",
    [(0, ("point",) * 3), (1, ("soft",) * 2), (2, ("point", "soft", "frictionless"))],
)
def test_pyramid_closure_matches_convex_hull(seed, models):
    rng = np.random.default_rng(seed)
    k, count = len(models), 60
    P, R, MU, MUT = [], [], [], []
    for _ in range(count):
        p = rng.normal(size=(k, 3))
        p /= np.linalg.norm(p, axis=1, keepdims=True)
        R.append(np.stack([random_frame(rng, -p[i] + 0.6 * rng.normal(size=3)) for i in range(k)]))
        P.append(p)
        MU.append(rng.uniform(0.1, 0.9, k))
        MUT.append(rng.uniform(0.0, 0.2, k))
    P, R, MU, MUT = (jnp.asarray(np.array(v)) for v in (P, R, MU, MUT))

    def both(p, R, mu, mu_t):
        pyr = kj.force_closure(p, R, models, mu, mu_t=mu_t, facets=FACETS)
        return pyr, kj.force_closure(p, R, models, mu, mu_t=mu_t)

    pyr, exact = jax.jit(jax.vmap(both))(P, R, MU, MUT)
    seen = set()
    for i in range(count):
        args = (np.asarray(P[i]), np.asarray(R[i]), models, np.asarray(MU[i]), np.asarray(MUT[i]))
        ref, depth = hull_closure(*args, FACETS)
        if abs(depth) < 1e-7 or abs(float(pyr.margin[i])) < 1e-7:
            continue  # (on the boundary of closure: either answer is right)
        assert bool(pyr.closure[i]) == ref, (models, i, float(pyr.margin[i]), depth)
        # the inscribed pyramid is inside the cone: its closure implies the exact one
        if ref:
            assert bool(exact.closure[i]) and float(exact.margin[i]) >= float(pyr.margin[i]) - 1e-9
        seen.add(ref)
    assert seen == {True, False}, seen


def test_gradient_of_margin_and_errors():
    rng = np.random.default_rng(3)
    th = 2 * np.pi * np.arange(3) / 3 + rng.uniform(-0.3, 0.3, 3)
    p3 = jnp.asarray(np.stack([np.cos(th), np.sin(th), 0.2 * rng.normal(size=3)], axis=1))

    def margin(p, mu):
        return kj.force_closure(p, frames_for(-p + jnp.array([0, 0, 0.3])), "point", mu).margin

    f = jax.jit(margin)
    mu = jnp.asarray(0.4)
    assert f(p3, mu) > 0
    gp, gmu = jax.jit(jax.grad(margin, argnums=(0, 1)))(p3, mu)
    eps = 1e-5
    dp = jnp.asarray(rng.normal(size=p3.shape))
    fd = (f(p3 + eps * dp, mu) - f(p3 - eps * dp, mu)) / (2 * eps)
    np.testing.assert_allclose(jnp.sum(gp * dp), fd, rtol=1e-5, atol=1e-7)
    fd = (f(p3, mu + eps) - f(p3, mu - eps)) / (2 * eps)
    np.testing.assert_allclose(gmu, fd, rtol=1e-5, atol=1e-7)
    with pytest.raises(ValueError, match="mu_t"):
        kj.force_closure(p3, frames_for(-p3), "soft", 0.5)
    with pytest.raises(SHAPE_ERRORS, match="frames"):
        kj.force_closure(p3, frames_for(-p3)[:2], "point", 0.5)
    with pytest.raises(ValueError, match="facets"):
        kj.force_closure(p3, frames_for(-p3), "point", 0.5, facets=2)
