"""Spatial three-finger workspaces (paper section 3, figs. 11-13) and the orientation workspace.

References: brute force over many random rotations polished by SLSQP (scipy, independent
of kerrjax's ascent), closed-form shells S1-S3, the revolved coupler curves S4-S6, symmetry, and
Monte Carlo volume."""

import functools

import jax
import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

import kerrjax as kj
from kerrjax._workspace.spatial import _fvals, _fvals_hess

ANG = np.arange(3) * 2 * np.pi / 3
O = np.stack([1.5 * np.cos(ANG), 1.5 * np.sin(ANG), 0 * ANG], 1)
R = np.array([1.0, 1.0, 1.0])
C = np.stack([np.cos(ANG), np.sin(ANG), 0 * ANG], 1)
N_PTS = 48  # one batch size for the margin throughout (one compilation)


def SH(centers, radii, contacts, q=None):
    return kj.SpatialHand(centers, radii, contacts, q)


@functools.cache
def workspace(resolution=28):
    return kj.spatial_workspace(SH(O, R, C), resolution=resolution, chunk=4096)


def points(seed, n=N_PTS, scale=(0.9, 0.9, 1.4)):
    return np.random.default_rng(seed).uniform(-1, 1, (n, 3)) * np.array(scale)


# An asymmetric hand (no maximizer is duplicated by a symmetry, so the margin is differentiable
# at almost every grid point).
O2 = np.array([[1.5, 0.1, -0.1], [-0.7, 1.3, 0.2], [-0.8, -1.2, 0.1]])
R2 = np.array([1.0, 1.1, 0.9])
C2 = np.array([[0.9, 0.1, 0.1], [-0.5, 0.8, -0.1], [-0.4, -0.8, 0.2]])


def reference_margin(p, centers=O, radii=R, contacts=C, n_random=20000, n_polish=6):
    """Brute force over random rotations, the best few polished by SLSQP on the epigraph form
    max t s.t. f_i(exp(w) R_k) >= t (scipy only, independent of kerrjax's ascent)."""
    u = contacts - contacts.mean(0)
    rots = Rotation.random(n_random, random_state=1).as_matrix()
    Ru = np.einsum("kab,ib->kia", rots, u)
    f = (radii - np.linalg.norm(p - centers + Ru, axis=-1)).min(1)
    best = -np.inf
    for k in np.argsort(f)[-n_polish:]:
        base = rots[int(k)]

        def fv(x, base=base):
            Rm = Rotation.from_rotvec(x[:3]).as_matrix() @ base
            return radii - np.linalg.norm(p - centers + u @ Rm.T, axis=-1)

        res = minimize(
            lambda x: -x[3],
            np.r_[np.zeros(3), f[k]],
            jac=lambda x: -np.eye(4)[3],
            constraints=[{"type": "ineq", "fun": lambda x, fv=fv: fv(x) - x[3]}],
            method="SLSQP",
            options=dict(ftol=1e-15, maxiter=500),
        )
        best = max(best, fv(res.x).min(), f[k])
    return best


@pytest.mark.parametrize("hand", ["symmetric", "asymmetric"])
def test_margin_matches_polished_brute_force(hand):
    c, r, k = (O, R, C) if hand == "symmetric" else (O2, R2, C2)
    pts = points(0, 16, scale=(0.7, 0.7, 1.2))
    pts = np.concatenate([pts, np.zeros((N_PTS - len(pts), 3))])
    m = np.asarray(kj.spatial_workspace_margin(pts, SH(c, r, k)))[:16]
    ref = np.array([reference_margin(p, c, r, k) for p in pts[:16]])
    assert (m >= 0).any() and (m < 0).any()
    # Never above the optimum (the value is attained), and equal to it to ~1e-8 (measured: 1e-15
    # on 400 random points and on ~4700 grid points near the boundaries of both hands; the
    # ascent alone, n_newton=0, was up to 8e-5 short).
    assert np.all(m <= ref + 1e-12)
    np.testing.assert_allclose(m, ref, atol=1e-8)


def test_margin_value_is_certified_by_its_rotation():
    pts = points(1)
    m = np.asarray(kj.spatial_workspace_margin(pts, SH(O, R, C)))
    _, Rs, f = kj.spatial_boundary_labels(pts, SH(O, R, C))
    np.testing.assert_allclose(f.min(1), m, atol=1e-12)
    np.testing.assert_allclose(
        np.einsum("nab,nac->nbc", Rs, Rs), np.broadcast_to(np.eye(3), Rs.shape), atol=1e-10
    )
    u = C - C.mean(0)
    direct = R - np.linalg.norm(pts[:, None] - O + np.einsum("nab,ib->nia", Rs, u), axis=-1)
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
    ub = np.asarray(kj.spatial_shell_bounds(pts, SH(O, R, C)))
    m = np.asarray(kj.spatial_workspace_margin(pts, SH(O, R, C)))
    assert np.all(m <= ub + 1e-12)


def test_symmetric_hand_gives_symmetric_workspace():
    pts = points(3)
    rz = Rotation.from_euler("z", 120, degrees=True).as_matrix()
    m = np.asarray(kj.spatial_workspace_margin(pts, SH(O, R, C)))
    m_rot = np.asarray(kj.spatial_workspace_margin(pts @ rz.T, SH(O, R, C)))
    m_flip = np.asarray(kj.spatial_workspace_margin(pts * np.array([1, 1, -1]), SH(O, R, C)))
    # Exact up to rounding now that the optimum is polished (was 2e-4 with the ascent alone).
    np.testing.assert_allclose(m_rot, m, atol=1e-12)
    np.testing.assert_allclose(m_flip, m, atol=1e-12)
    # The hand rotated as a whole: the workspace rotates with it (same margin at rotated points).
    rx = Rotation.from_euler("x", 37, degrees=True).as_matrix()
    m_hand = np.asarray(kj.spatial_workspace_margin(pts @ rx.T, SH(O @ rx.T, R, C @ rx.T)))
    np.testing.assert_allclose(m_hand, m, atol=1e-12)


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
    inside = np.concatenate(
        [
            np.asarray(kj.spatial_workspace_member(p[s : s + N_PTS], SH(O, R, C)))
            for s in range(0, n, N_PTS)
        ]
    )
    frac = inside.mean()
    vmc = frac * np.prod(hi - lo)
    sigma = np.sqrt(frac * (1 - frac) / n) * np.prod(hi - lo)
    assert abs(W.volume - vmc) < 4 * sigma + 0.02 * vmc


def test_chunking_does_not_change_the_answer():
    a = kj.spatial_workspace(SH(O, R, C), resolution=16, chunk=4096)
    b = kj.spatial_workspace(SH(O, R, C), resolution=16, chunk=256)
    np.testing.assert_allclose(a.margin, b.margin, atol=1e-12)
    assert a.n_exact < a.margin.size  # far-outside points are skipped by the shell bound


def test_boundary_pieces_s1_to_s7():
    W = workspace()
    h = W.x[1] - W.x[0]
    labels, _, f = kj.spatial_boundary_labels(W.verts, SH(O, R, C), tol=1e-4)
    counts = np.bincount(labels, minlength=8)
    assert counts[1:].sum() == len(labels)
    assert counts[7] > 0 and counts[4:7].min() > 0 and counts[1:4].min() > 0
    u = C - C.mean(0)
    d = np.linalg.norm(u, axis=1)
    for i in range(3):
        rad = np.linalg.norm(W.verts[labels == i + 1] - O[i], axis=1)
        dist = np.minimum(abs(rad - d[i] - R[i]), abs(rad - abs(d[i] - R[i])))
        assert np.quantile(dist, 0.9) < 0.05 * h
    from kerrjax._workspace.spatial import distance_to_pair_surface

    for pair, k in (((1, 2), 4), ((0, 2), 5), ((0, 1), 6)):
        dist = distance_to_pair_surface(W.verts[labels == k], SH(O, R, C), pair=pair, n=800)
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


_grad = jax.jit(
    jax.vmap(
        jax.grad(
            lambda p, c, r, k: kj.spatial_workspace_margin(p, SH(c, r, k)), argnums=(0, 1, 2, 3)
        ),
        in_axes=(0, None, None, None),
    )
)


@pytest.mark.parametrize("p", [[0.1, 0.05, 0.2], [0.2, -0.1, 0.9], [1.2, 0.3, 0.1]])
def test_gradients_match_finite_differences(p):
    p = np.array(p)
    batch = np.broadcast_to(p, (N_PTS, 3))
    grads = [np.asarray(g[0]) for g in _grad(batch, O, R, C)]

    def mfun(p, c, r, k):
        return float(kj.spatial_workspace_margin(np.broadcast_to(p, (N_PTS, 3)), SH(c, r, k))[0])

    args = [p, O, R, C]
    for i, g in enumerate(grads):

        def fi(x, i=i):
            a = list(args)
            a[i] = x
            return mfun(*a)

        # Measured within 1e-9 (was 2e-5 before the Newton polish).
        np.testing.assert_allclose(g, _fd(fi, args[i]), atol=1e-8)


def test_degenerate_spatial_hands():
    pts = points(5)
    cases = [
        (O, np.array([0.0, 1.0, 1.0]), C),  # a zero radius
        (O, R, np.array([C[0], C[0], C[1]])),  # coincident contacts
        (O, R, np.zeros((3, 3))),  # all contacts at q: orientation irrelevant
    ]
    for c, r, k in cases:
        m = np.asarray(kj.spatial_workspace_margin(pts, SH(c, r, k)))
        assert np.all(np.isfinite(m))
        g = _grad(pts, c, r, k)
        assert all(np.all(np.isfinite(np.asarray(x))) for x in g)
    # All contacts at q: the workspace is the intersection of the balls (closed form).
    m = np.asarray(kj.spatial_workspace_margin(pts, SH(O, R, np.zeros((3, 3)))))
    np.testing.assert_allclose(
        m, (R - np.linalg.norm(pts[:, None] - O, axis=-1)).min(1), atol=1e-12
    )
    far = kj.spatial_workspace(SH(O * 20, R, C), resolution=12)
    assert far.volume == 0.0 and far.result == kj.WorkspaceResults.empty
    with pytest.raises(ValueError, match="radii"):
        kj.spatial_workspace_margin(pts, SH(O, np.ones(2), C))


def test_margin_optimizer_is_validated_and_hashes_by_value():
    opt = kj.MarginOptimizer()
    assert (opt.n_seeds, opt.n_starts, opt.n_iter, opt.n_newton) == (128, 2, 20, 10)
    # Equal options are one cache key (one compilation), different ones are not.
    assert hash(kj.MarginOptimizer(n_starts=4)) == hash(kj.MarginOptimizer(n_starts=4))
    assert kj.MarginOptimizer(n_starts=4) == kj.MarginOptimizer(n_starts=4)
    assert kj.MarginOptimizer(n_starts=4) != opt
    msg = "`MarginOptimizer.n_starts` must be an integer >= 1, got 0"
    with pytest.raises(ValueError, match=msg):
        kj.MarginOptimizer(n_starts=0)
    with pytest.raises(ValueError, match=r"`MarginOptimizer.n_seeds` must be an integer >= 1"):
        kj.MarginOptimizer(n_seeds=0)
    with pytest.raises(ValueError, match=r"`MarginOptimizer.n_newton` must be an integer >= 0"):
        kj.MarginOptimizer(n_newton=-1)
    with pytest.raises(ValueError, match=r"`MarginOptimizer.n_starts` must be at most `n_seeds`"):
        kj.MarginOptimizer(n_seeds=8, n_starts=9)
    assert kj.MarginOptimizer(n_iter=0, n_newton=0).n_iter == 0


def test_orientation_workspace():
    pts = points(6, n=16, scale=(0.5, 0.5, 1.0))
    frac, mrng, m = (np.asarray(a) for a in kj.spatial_orientation_range(pts, SH(O, R, C)))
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
    frac0, rng0, m0 = (
        np.asarray(a) for a in kj.spatial_orientation_range(pts, SH(O, R, np.zeros((3, 3))))
    )
    np.testing.assert_array_equal(frac0[m0 >= 0], 1.0)
    np.testing.assert_allclose(rng0[m0 >= 0], 2 * np.pi)
    # The smallest range about the axes, by brute force along each axis through R*.
    from kerrjax._workspace.orientation import _axes

    p = np.array([0.05, 0.0, 0.1])
    _, Rs, _ = kj.spatial_boundary_labels(p[None], SH(O, R, C))
    t = np.linspace(-np.pi, np.pi, 4001)
    ranges = []
    for ax in _axes(48):
        Rt = Rotation.from_rotvec(t[:, None] * ax).as_matrix() @ Rs[0]
        ok = np.all(R - np.linalg.norm(p - O + np.einsum("kab,ib->kia", Rt, u), axis=-1) >= 0, -1)
        zero = 2000
        if ok.all():
            ranges.append(2 * np.pi)
            continue
        lo = zero - np.argmin(ok[zero::-1])
        hi = zero + np.argmin(ok[zero:])
        ranges.append(t[hi] - t[lo])
    _, rng_p, _ = kj.spatial_orientation_range(p[None], SH(O, R, C))
    np.testing.assert_allclose(float(rng_p[0]), min(ranges), atol=2 * np.pi / 90)


def test_spatial_dexterous_workspace():
    # chunk=16 and the default rotation sets share compilations with test_orientation_workspace.
    D0 = kj.spatial_dexterous_workspace(SH(O, R, C), required=0.0, resolution=12, chunk=16)
    assert D0.result == kj.WorkspaceResults.successful
    np.testing.assert_allclose(D0.dexterous_volume, D0.volume)
    D = kj.spatial_dexterous_workspace(
        SH(O, R, C), required=np.radians(30), resolution=12, chunk=16
    )
    assert 0 < D.dexterous_volume < D.volume
    assert np.all(D.min_range[~D.member] == 0) and np.all(D.fraction <= 1)
    # The grids agree with the pointwise function.
    i = np.argwhere(D.member)[len(np.argwhere(D.member)) // 2]
    p = np.array([D.x[i[0]], D.y[i[1]], D.z[i[2]]])
    f, rr, _ = kj.spatial_orientation_range(p[None], SH(O, R, C))
    np.testing.assert_allclose(
        [float(f[0]), float(rr[0])], [D.fraction[tuple(i)], D.min_range[tuple(i)]], atol=1e-12
    )


def test_newton_hessians_match_autodiff():
    from kerrjax._core.rotations import rotation_grid
    from kerrjax._core.rotations import so3_exp as exp

    u = C2 - C2.mean(0)
    R0 = rotation_grid(7)[3]
    p = np.array([0.1, 0.2, 0.3])
    f, g, H = _fvals_hess(R0, p, O2, R2, u)

    def phi(w):
        return _fvals(exp(w) @ R0, p, O2, R2, u)[0]

    w0 = np.zeros(3)
    np.testing.assert_allclose(g, jax.jit(jax.jacobian(phi))(w0), atol=1e-14)
    np.testing.assert_allclose(H, jax.jit(jax.hessian(phi))(w0), atol=1e-13)


@functools.cache
def _smooth_fns():
    """Jitted smoothed volume of the asymmetric hand on its 16-cell grid, and its gradient (one
    grid shape for every smoothed-volume test: each shape compiles the optimizer)."""
    W = kj.spatial_workspace(SH(O2, R2, C2), resolution=16, chunk=4096)

    def vol(c, r, k, q, tau):
        return kj.spatial_workspace_volume_smooth(
            SH(c, r, k, q), x=W.x, y=W.y, z=W.z, temperature=tau
        )

    return W, jax.jit(vol), jax.jit(jax.grad(vol, argnums=(0, 1, 2, 3)))


def test_smoothed_volume_converges_to_the_voxel_volume():
    W, vol, _ = _smooth_fns()
    h = W.x[1] - W.x[0]
    q = C2.mean(0)
    vals = np.array([float(vol(O2, R2, C2, q, h / k)) for k in (4, 64, 4096)])
    # tau -> 0 on a fixed grid: the voxel volume h^3 #{M >= 0}, monotonically (tau must get
    # below the distance of the nearest grid points to the boundary). Against the grid, the
    # benchmark measures tau = h / 4 at 7.1 %, 3.1 %, 0.7 % from the 128^3 mesh volume at 16,
    # 32 and 48 cells (symmetric hand).
    voxels = W.member.sum() * h**3
    gaps = np.abs(vals - voxels)
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] < 1e-6 * voxels
    assert abs(vals[0] - W.volume) < 0.15 * W.volume


def test_smoothed_volume_gradient_matches_finite_differences():
    W, vol, grad = _smooth_fns()
    h = W.x[1] - W.x[0]
    q = C2.mean(0) + np.array([0.05, -0.03, 0.02])
    args = [O2, R2, C2, q]
    grads = grad(*args, h / 4)
    assert np.all(np.asarray(grads[1]) > 0)  # bigger fingertip balls, bigger workspace
    rng = np.random.default_rng(0)
    eps = 1e-5
    for i, a in enumerate(args):
        d = rng.normal(size=np.shape(a))
        plus, minus = list(args), list(args)
        plus[i], minus[i] = a + eps * d, a - eps * d
        fd = (float(vol(*plus, h / 4)) - float(vol(*minus, h / 4))) / (2 * eps)
        # Measured agreement ~1e-9 relative (float64, central differences).
        np.testing.assert_allclose(np.sum(np.asarray(grads[i]) * d), fd, rtol=1e-6)


def test_spatial_functions_under_jit_vmap_grad():
    pts = points(7)
    m = np.asarray(kj.spatial_workspace_margin(pts, SH(O, R, C)))
    # jit and vmap over hands (the radii) in one compilation, against eager calls.
    radii = np.array([[1.0, 1.0, 1.0], [0.9, 1.1, 1.0]])

    def both(rr):
        return (
            kj.spatial_workspace_margin(pts, SH(O, rr, C)),
            kj.spatial_workspace_member(pts, SH(O, rr, C)),
            kj.spatial_shell_bounds(pts, SH(O, rr, C)),
        )

    mv, memv, sv = jax.jit(jax.vmap(both))(radii)
    np.testing.assert_allclose(mv[0], m, atol=1e-14)
    np.testing.assert_array_equal(memv[0], m >= 0)
    np.testing.assert_allclose(
        mv[1], kj.spatial_workspace_margin(pts, SH(O, radii[1], C)), atol=1e-14
    )
    np.testing.assert_allclose(sv[1], kj.spatial_shell_bounds(pts, SH(O, radii[1], C)))
    # Shell bound: grad against finite differences.
    p0 = np.array([0.2, -0.1, 0.4])
    gs = jax.grad(lambda p: kj.spatial_shell_bounds(p, SH(O, R, C)))(p0)
    np.testing.assert_allclose(
        gs, _fd(lambda p: float(kj.spatial_shell_bounds(p, SH(O, R, C))), p0), atol=1e-8
    )
    # Orientation range: its core is already a jitted vmap over points; check that the public
    # function traces under jit, vmap over hands and grad (of its margin output) with the
    # expected shapes, without compiling it three more times (~5-13 s each).
    few = points(6, n=16, scale=(0.5, 0.5, 1.0))

    def orient_margin(rr):
        return kj.spatial_orientation_range(few, SH(O, rr, C))[2].sum()

    hands = jax.vmap(lambda rr: SH(O, rr, C))(radii)  # a stacked hand
    shapes = jax.eval_shape(
        jax.jit(jax.vmap(kj.spatial_orientation_range, in_axes=(None, 0))), few, hands
    )
    assert [a.shape for a in shapes] == [(2, 16)] * 3
    assert jax.eval_shape(jax.jit(jax.vmap(jax.grad(orient_margin))), radii).shape == (2, 3)
    # And one compiled jit(vmap) over hands, against one call per hand.
    fv = jax.jit(jax.vmap(kj.spatial_orientation_range, in_axes=(None, 0)))(few, hands)
    for i in range(2):
        single = kj.spatial_orientation_range(few, SH(O, radii[i], C))
        for a, b in zip(fv, single):
            np.testing.assert_allclose(a[i], b, atol=1e-12)


def test_degenerate_spatial_workspaces():
    # Zero radii everywhere: empty, no NaN; coincident contacts: a finite, nonempty workspace.
    Z = kj.spatial_workspace(SH(O, np.zeros(3), C), resolution=12, chunk=4096)
    assert Z.volume == 0.0 and Z.result == kj.WorkspaceResults.empty
    assert np.all(np.isfinite(Z.margin))
    # Coincident contacts 1 and 2 (their balls are 2.6 apart, radius 1: cannot both hold the
    # same point): empty. Contacts 1 and 2 coincident with balls 1 and 2 overlapping: nonempty.
    K = kj.spatial_workspace(SH(O, R, np.array([C[0], C[0], C[1]])), resolution=12, chunk=4096)
    assert K.volume == 0.0 and K.result == kj.WorkspaceResults.empty
    assert np.all(np.isfinite(K.margin))
    O_close = np.array([O[0], O[0] + [0.0, 0.5, 0.0], O[2]])
    K2 = kj.spatial_workspace(
        SH(O_close, R, np.array([C[0], C[0], C[2]])), resolution=12, chunk=4096
    )
    assert K2.volume > 0 and K2.result == kj.WorkspaceResults.successful
    assert np.all(np.isfinite(K2.margin)) and np.all(np.isfinite(K2.verts))
    # Boundary labels of no points, and an empty dexterous workspace.
    labels, Rs, f = kj.spatial_boundary_labels(np.zeros((0, 3)), SH(O, R, C))
    assert labels.shape == (0,) and Rs.shape == (0, 3, 3) and f.shape == (0, 3)
    D = kj.spatial_dexterous_workspace(SH(O * 20, R, C), resolution=8, chunk=16)
    assert D.volume == 0.0 and D.result == kj.WorkspaceResults.empty
    # Smoothed volume of degenerate and empty hands: finite values and gradients (tiny grid),
    # under jit(value_and_grad); and vmap over hands equals those values.
    ax = np.linspace(-0.8, 0.8, 4)

    def vol(c, r, k):
        return kj.spatial_workspace_volume_smooth(SH(c, r, k), x=ax, y=ax, z=ax, chunk=64)

    vg = jax.jit(jax.value_and_grad(vol, argnums=(0, 1, 2)))
    cases = [
        (O, R, C),
        (O, np.zeros(3), C),
        (O, R, np.array([C[0], C[0], C[1]])),
        (O, R, np.zeros((3, 3))),
        (O * 20, R, C),
    ]
    vals = []
    for c, r, k in cases:
        val, grads = vg(c, r, k)
        assert np.isfinite(float(val)) and all(np.all(np.isfinite(g)) for g in grads)
        vals.append(float(val))
    assert vals[0] > 0.1 and vals[-1] < 1e-12  # the unreachable hand: empty
    vv = jax.vmap(lambda r: vol(O, r, C))(np.stack([R, np.zeros(3)]))
    np.testing.assert_allclose(vv, vals[:2], atol=1e-14)
    with pytest.raises(ValueError, match="x"):
        kj.spatial_workspace_volume_smooth(SH(O, R, C), x=ax[:1], y=ax, z=ax)


def test_s7_from_the_fig13_mechanism():
    """S7 from the mechanism of Fig. 13 (three spherical-jointed links O_i C_i of length r_i
    carrying the object), independent of the margin optimizer: the loop is closed, the mechanism
    is singular, every S7 point is in W, and the points with margin 0 (S7 touching the
    boundary) lie on the extracted mesh where it is labeled S7, with all link multipliers of
    one sign and the mechanism's normal along the margin's gradient."""
    S = kj.s7_surface(SH(O, R, C), n_rotations=2048)
    pts = S["points"]
    assert len(pts) > 100
    u = C - C.mean(0)
    s = pts[:, None] + np.einsum("nab,ib->nia", S["R"], u) - O
    np.testing.assert_allclose(
        np.linalg.norm(s, axis=-1), np.broadcast_to(R, (len(pts), 3)), atol=1e-12
    )
    assert np.abs(S["D"]).max() < 1e-10
    pad = np.concatenate([pts, np.zeros((-len(pts) % N_PTS, 3))])
    m = np.concatenate(
        [
            np.asarray(kj.spatial_workspace_margin(pad[i : i + N_PTS], SH(O, R, C)))
            for i in range(0, len(pad), N_PTS)
        ]
    )[: len(pts)]
    assert m.min() > -1e-12  # S7 is inside W
    on = np.abs(m) < 1e-9  # ... and touches its boundary here
    assert on.sum() >= 10 and (~on).sum() > on.sum()
    assert np.all(S["mu"][on] > -1e-9)
    g = np.array(jax.vmap(jax.grad(lambda p: kj.spatial_workspace_margin(p, SH(O, R, C))))(pts[on]))
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    np.testing.assert_allclose(np.sum(g * S["normal"][on], 1), 1.0, atol=1e-8)
    # Against the marching-cubes mesh: within a cell of a vertex, and mostly where the
    # active-set labels say S7 (measured: 0.62 h at most, 28 of 31 nearest vertices label 7).
    from scipy.spatial import cKDTree

    W = workspace()
    h = W.x[1] - W.x[0]
    labels, _, _ = kj.spatial_boundary_labels(W.verts, SH(O, R, C), tol=1e-4)
    d, idx = cKDTree(W.verts).query(pts[on])
    assert d.max() < h
    assert np.mean(labels[idx] == 7) > 0.7


def test_labels_of_any_number_of_points_share_one_program():
    """`spatial_boundary_labels` runs its optimizer in batches of a few fixed sizes: meshes of
    3 and 5 vertices (as of any size below 1,024) compile nothing new after the first, and the
    answers do not depend on the padding."""
    from compile_count import compilations

    hand = SH(O, R, C)
    pts = np.random.default_rng(3).uniform(-1, 1, (5, 3))
    l3, R3, f3 = kj.spatial_boundary_labels(pts[:3], hand)
    with compilations() as seen:
        l5, R5, f5 = kj.spatial_boundary_labels(pts, hand)
    assert seen == [], seen
    assert l5.shape == (5,) and R5.shape == (5, 3, 3) and f5.shape == (5, 3)
    np.testing.assert_array_equal(l5[:3], l3)
    np.testing.assert_allclose(f5[:3], f3, rtol=0, atol=1e-12)
