"""Spatial three-finger workspaces (paper section 3, figs. 11-13) and the orientation workspace.

References: brute force over many random rotations polished by Nelder-Mead (scipy, independent
of kerrjax's ascent), closed-form shells S1-S3, the revolved coupler curves S4-S6, symmetry, and
Monte Carlo volume."""

import functools

import jax
import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

import kerrjax as kj

ANG = np.arange(3) * 2 * np.pi / 3
O = np.stack([1.5 * np.cos(ANG), 1.5 * np.sin(ANG), 0 * ANG], 1)
R = np.array([1.0, 1.0, 1.0])
C = np.stack([np.cos(ANG), np.sin(ANG), 0 * ANG], 1)
N_PTS = 48  # one batch size for the margin throughout (one compilation)


@functools.cache
def workspace(resolution=28):
    return kj.spatial_workspace(O, R, C, resolution=resolution, chunk=4096)


def points(seed, n=N_PTS, scale=(0.9, 0.9, 1.4)):
    return np.random.default_rng(seed).uniform(-1, 1, (n, 3)) * np.array(scale)


def reference_margin(p, centers=O, radii=R, contacts=C, n_random=20000, n_polish=4):
    """Brute force over random rotations, the best few polished by Nelder-Mead on the rotation
    vector (scipy only)."""
    u = contacts - contacts.mean(0)
    rots = Rotation.random(n_random, random_state=1)
    Ru = np.einsum("kab,ib->kia", rots.as_matrix(), u)
    f = (radii - np.linalg.norm(p - centers + Ru, axis=-1)).min(1)
    best = -np.inf
    for k in np.argsort(f)[-n_polish:]:
        base = rots[int(k)]

        def neg(w, base=base):
            Rm = (Rotation.from_rotvec(w) * base).as_matrix()
            return -(radii - np.linalg.norm(p - centers + u @ Rm.T, axis=-1)).min()

        res = minimize(neg, np.zeros(3), method="Nelder-Mead",
                       options=dict(xatol=1e-10, fatol=1e-13, maxiter=4000))
        best = max(best, -res.fun, f[k])
    return best


def test_margin_matches_polished_brute_force():
    pts = points(0, 12, scale=(0.7, 0.7, 1.2))
    pts = np.concatenate([pts, np.zeros((N_PTS - len(pts), 3))])
    m = np.asarray(kj.spatial_workspace_margin(pts, O, R, C))[:12]
    ref = np.array([reference_margin(p) for p in pts[:12]])
    assert (m >= 0).any() and (m < 0).any()
    # They agree closely (hand size ~2.5); with the default 25 iterations kerrjax can stop up
    # to ~2e-5 short of the optimum, and is sometimes better than the polished brute force.
    assert np.all(m >= ref - 5e-5)
    np.testing.assert_allclose(m, ref, atol=2e-4)
    assert np.median(np.abs(m - ref)) < 1e-6


def test_margin_value_is_certified_by_its_rotation():
    pts = points(1)
    m = np.asarray(kj.spatial_workspace_margin(pts, O, R, C))
    _, Rs, f = kj.spatial_boundary_labels(pts, O, R, C)
    np.testing.assert_allclose(f.min(1), m, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nab,nac->nbc", Rs, Rs), np.broadcast_to(np.eye(3),
                               Rs.shape), atol=1e-10)
    u = C - C.mean(0)
    direct = (R - np.linalg.norm(pts[:, None] - O + np.einsum("nab,ib->nia", Rs, u), axis=-1))
    np.testing.assert_allclose(direct.min(1), m, atol=1e-12)


def test_shells_contain_workspace_and_bound_margin():
    W = workspace()
    u = C - C.mean(0)
    d = np.linalg.norm(u, axis=1)
    g = np.stack(np.meshgrid(W.x, W.y, W.z, indexing="ij"), -1)[W.member]
    assert len(g) > 100
    for i in range(3):
        rad = np.linalg.norm(g - O[i], axis=1)
        assert np.all(rad <= d[i] + R[i] + 1e-12)
        assert np.all(rad >= d[i] - R[i] - 1e-12)
    pts = points(2)
    ub = np.asarray(kj.spatial_shell_bounds(pts, O, R, C))
    m = np.asarray(kj.spatial_workspace_margin(pts, O, R, C))
    assert np.all(m <= ub + 1e-12)


def test_symmetric_hand_gives_symmetric_workspace():
    pts = points(3)
    rz = Rotation.from_euler("z", 120, degrees=True).as_matrix()
    m = np.asarray(kj.spatial_workspace_margin(pts, O, R, C))
    m_rot = np.asarray(kj.spatial_workspace_margin(pts @ rz.T, O, R, C))
    m_flip = np.asarray(kj.spatial_workspace_margin(pts * np.array([1, 1, -1]), O, R, C))
    np.testing.assert_allclose(m_rot, m, atol=2e-4)
    np.testing.assert_allclose(m_flip, m, atol=2e-4)
    # The hand rotated as a whole: the workspace rotates with it (same margin at rotated points).
    rx = Rotation.from_euler("x", 37, degrees=True).as_matrix()
    m_hand = np.asarray(kj.spatial_workspace_margin(pts @ rx.T, O @ rx.T, R, C @ rx.T))
    np.testing.assert_allclose(m_hand, m, atol=2e-4)


def test_volume_converges_and_matches_monte_carlo():
    vols = [workspace(n).volume for n in (16, 22, 28)]
    assert abs(vols[2] - vols[1]) < abs(vols[1] - vols[0]) + 2e-3 * vols[2]
    assert abs(vols[2] - vols[1]) < 0.02 * vols[2]
    W = workspace()
    # Monte Carlo in the grid box, membership by the margin (independent of marching cubes).
    rng = np.random.default_rng(4)
    lo = np.array([W.x[0], W.y[0], W.z[0]])
    hi = np.array([W.x[-1], W.y[-1], W.z[-1]])
    n = N_PTS * 40
    p = lo + (hi - lo) * rng.uniform(size=(n, 3))
    inside = np.concatenate([np.asarray(kj.spatial_workspace_member(p[s : s + N_PTS], O, R, C))
                             for s in range(0, n, N_PTS)])
    frac = inside.mean()
    vmc = frac * np.prod(hi - lo)
    sigma = np.sqrt(frac * (1 - frac) / n) * np.prod(hi - lo)
    assert abs(W.volume - vmc) < 4 * sigma + 0.02 * vmc


def test_chunking_does_not_change_the_answer():
    a = kj.spatial_workspace(O, R, C, resolution=16, chunk=4096)
    b = kj.spatial_workspace(O, R, C, resolution=16, chunk=256)
    np.testing.assert_allclose(a.margin, b.margin, atol=1e-12)
    assert a.n_exact < a.margin.size  # far-outside points are skipped by the shell bound


def test_boundary_pieces_s1_to_s7():
    W = workspace()
    h = W.x[1] - W.x[0]
    labels, _, f = kj.spatial_boundary_labels(W.verts, O, R, C, tol=1e-4)
    counts = np.bincount(labels, minlength=8)
    assert counts[1:].sum() == len(labels)
    assert counts[7] > 0 and counts[4:7].min() > 0 and counts[1:4].min() > 0
    u = C - C.mean(0)
    d = np.linalg.norm(u, axis=1)
    for i in range(3):
        rad = np.linalg.norm(W.verts[labels == i + 1] - O[i], axis=1)
        dist = np.minimum(abs(rad - d[i] - R[i]), abs(rad - abs(d[i] - R[i])))
        assert np.quantile(dist, 0.9) < 0.05 * h
    from kerrjax._workspace._spatial import distance_to_pair_surface

    for pair, k in (((1, 2), 4), ((0, 2), 5), ((0, 1), 6)):
        dist = distance_to_pair_surface(W.verts[labels == k], O, R, C, pair=pair, n=800)
        assert np.quantile(dist, 0.8) < 0.1 * h
    # On S7 all three contacts are on their boundaries (margins equal at the optimum).
    f7 = f[labels == 7]
    assert np.all(f7.max(1) - f7.min(1) <= 1e-4 * 2.5)


def _fd(f, x, eps=1e-5):
    x = np.asarray(x, float)
    g = np.zeros_like(x)
    for i in np.ndindex(x.shape):
        e = np.zeros_like(x)
        e[i] = eps
        g[i] = (f(x + e) - f(x - e)) / (2 * eps)
    return g


_grad = jax.jit(jax.vmap(jax.grad(lambda p, c, r, k: kj.spatial_workspace_margin(p, c, r, k),
                                  argnums=(0, 1, 2, 3)), in_axes=(0, None, None, None)))


@pytest.mark.parametrize("p", [[0.1, 0.05, 0.2], [0.2, -0.1, 0.9], [1.2, 0.3, 0.1]])
def test_gradients_match_finite_differences(p):
    p = np.array(p)
    batch = np.broadcast_to(p, (N_PTS, 3))
    grads = [np.asarray(g[0]) for g in _grad(batch, O, R, C)]

    def mfun(p, c, r, k):
        return float(kj.spatial_workspace_margin(np.broadcast_to(p, (N_PTS, 3)), c, r, k)[0])

    args = [p, O, R, C]
    for i, g in enumerate(grads):
        def fi(x, i=i):
            a = list(args)
            a[i] = x
            return mfun(*a)

        np.testing.assert_allclose(g, _fd(fi, args[i]), atol=2e-5)


def test_degenerate_spatial_hands():
    pts = points(5)
    cases = [
        (O, np.array([0.0, 1.0, 1.0]), C),  # a zero radius
        (O, R, np.array([C[0], C[0], C[1]])),  # coincident contacts
        (O, R, np.zeros((3, 3))),  # all contacts at q: orientation irrelevant
    ]
    for c, r, k in cases:
        m = np.asarray(kj.spatial_workspace_margin(pts, c, r, k))
        assert np.all(np.isfinite(m))
        g = _grad(pts, c, r, k)
        assert all(np.all(np.isfinite(np.asarray(x))) for x in g)
    # All contacts at q: the workspace is the intersection of the balls (closed form).
    m = np.asarray(kj.spatial_workspace_margin(pts, O, R, np.zeros((3, 3))))
    np.testing.assert_allclose(m, (R - np.linalg.norm(pts[:, None] - O, axis=-1)).min(1),
                               atol=1e-12)
    far = kj.spatial_workspace(O * 20, R, C, resolution=12)
    assert far.volume == 0.0 and far.result == kj.WORKSPACE_RESULTS.empty
    with pytest.raises(ValueError, match="radii"):
        kj.spatial_workspace_margin(pts, O, np.ones(2), C)


def test_orientation_workspace():
    pts = points(6, n=16, scale=(0.5, 0.5, 1.0))
    frac, mrng, m = (np.asarray(a) for a in kj.spatial_orientation_range(pts, O, R, C))
    assert np.all((frac >= 0) & (frac <= 1))
    assert np.all(mrng[m < 0] == 0) and np.all(mrng[m > 0.05] > 0)
    # Feasible fraction against plain Monte Carlo over random rotations.
    u = C - C.mean(0)
    rots = Rotation.random(20000, random_state=7).as_matrix()
    Ru = np.einsum("kab,ib->kia", rots, u)
    for p, fr in zip(pts, frac, strict=True):
        ok = np.all(R - np.linalg.norm(p - O + Ru, axis=-1) >= 0, -1).mean()
        assert abs(ok - fr) < 0.01 + 4 * np.sqrt(ok * (1 - ok) / 20000)
    # With all contacts at q every orientation is feasible wherever the balls overlap.
    frac0, rng0, m0 = (np.asarray(a) for a in kj.spatial_orientation_range(
        pts, O, R, np.zeros((3, 3))))
    np.testing.assert_array_equal(frac0[m0 >= 0], 1.0)
    np.testing.assert_allclose(rng0[m0 >= 0], 2 * np.pi)
    # The smallest range about the axes, by brute force along each axis through R*.
    from kerrjax._workspace._orientation import _axes

    p = np.array([0.05, 0.0, 0.1])
    _, Rs, _ = kj.spatial_boundary_labels(p[None], O, R, C)
    t = np.linspace(-np.pi, np.pi, 4001)
    ranges = []
    for ax in _axes(48):
        Rt = Rotation.from_rotvec(t[:, None] * ax).as_matrix() @ Rs[0]
        ok = np.all(R - np.linalg.norm(p - O + np.einsum("kab,ib->kia", Rt, u), axis=-1) >= 0,
                    -1)
        zero = 2000
        if ok.all():
            ranges.append(2 * np.pi)
            continue
        lo = zero - np.argmin(ok[zero::-1])
        hi = zero + np.argmin(ok[zero:])
        ranges.append(t[hi] - t[lo])
    _, rng_p, _ = kj.spatial_orientation_range(p[None], O, R, C)
    np.testing.assert_allclose(float(rng_p[0]), min(ranges), atol=2 * np.pi / 90)


def test_spatial_dexterous_workspace():
    # chunk=16 and the default rotation sets share compilations with test_orientation_workspace.
    D0 = kj.spatial_dexterous_workspace(O, R, C, required=0.0, resolution=12, chunk=16)
    assert D0.result == kj.WORKSPACE_RESULTS.successful
    np.testing.assert_allclose(D0.dexterous_volume, D0.volume)
    D = kj.spatial_dexterous_workspace(O, R, C, required=np.radians(30), resolution=12,
                                       chunk=16)
    assert 0 < D.dexterous_volume < D.volume
    assert np.all(D.min_range[~D.member] == 0) and np.all(D.fraction <= 1)
    # The grids agree with the pointwise function.
    i = np.argwhere(D.member)[len(np.argwhere(D.member)) // 2]
    p = np.array([D.x[i[0]], D.y[i[1]], D.z[i[2]]])
    f, rr, _ = kj.spatial_orientation_range(p[None], O, R, C)
    np.testing.assert_allclose([float(f[0]), float(rr[0])],
                               [D.fraction[tuple(i)], D.min_range[tuple(i)]], atol=1e-12)
