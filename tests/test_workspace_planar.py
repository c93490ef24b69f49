"""Planar hand workspaces (paper section 3, figs. 7-10): exact membership, margin, sampling,
boundary extraction, Grashof classes, the analytic boundary S1/S2/S3, orientation range, and
non-circular fingertip workspaces. References are independent: brute force over object angles,
closed forms, and an exact row-integration area."""

import functools

import jax
import jax.numpy as jnp
import jaxtyping
import numpy as np
import pytest

import kerrjax as kj
from kerrjax._workspace.planar import reference_area
from kerrjax._workspace.polylines import point_segment_distance

# One geometry per Grashof class (and the parallelogram), all with nonempty workspaces.
# (centers, radii, contacts, q)
HANDS = {
    "change_point": ([[-1.0, 0], [1, 0]], [1.0, 1.0], [[-1.0, 0], [1, 0]], None),
    "double_rocker": ([[0.0, 0], [3, 0]], [2.0, 2.2], [[0.0, 0], [1, 0]], None),
    "crank_rocker": ([[0.0, 0], [3, 0]], [1.0, 2.2], [[0.0, 0], [2.5, 0]], None),
    "rocker_crank": ([[0.0, 0], [3, 0]], [2.2, 1.0], [[0.0, 0], [2.5, 0]], None),
    "double_crank": ([[0.0, 0], [1, 0]], [2.0, 2.2], [[0.0, 0], [2.5, 0]], None),
    "triple_rocker": ([[0.0, 0], [3, 0]], [1.2, 1.4], [[0.0, 0], [2.5, 0]], None),
    "inner_hole": ([[-0.4, 0], [0.4, 0]], [1.0, 1.0], [[-0.5, 0], [0.5, 0]], [0.0, 1.5]),
}
EXPECTED_CLASS = {
    "change_point": (1, None),
    "double_rocker": (0, 2),
    "crank_rocker": (0, 1),
    "rocker_crank": (0, 3),
    "double_crank": (0, 0),
    "triple_rocker": (2, None),
    "inner_hole": (0, 0),
}


def hand(name):
    c, r, k, q = HANDS[name]
    return (np.array(c), np.array(r), np.array(k), None if q is None else np.array(q))


def H(c, r, k, q=None):
    return kj.PlanarHand(c, r, k, q)


def _power(points, phi, centers, radii, u):
    """(m, n) min over fingers of the power margins at angles phi (m, n) or (n,)."""
    phi = np.broadcast_to(phi, (len(points), np.shape(phi)[-1]))
    c, s = np.cos(phi)[..., None], np.sin(phi)[..., None]
    ru = np.stack([c * u[:, 0] - s * u[:, 1], s * u[:, 0] + c * u[:, 1]], -1)  # (m, n, 2, 2)
    e = (radii**2 - np.sum((points[:, None, None, :] + ru - centers) ** 2, -1)) / (2 * radii)
    return e.min(-1)


def brute(points, centers, radii, contacts, q=None, n=3600):
    """Numpy brute force over n object angles, the best one refined on a 1000x finer local
    grid: (member, power margin, feasible measure)."""
    q = contacts.mean(0) if q is None else q
    u = contacts - q
    phi = np.linspace(0, 2 * np.pi, n, endpoint=False)
    mn = _power(points, phi, centers, radii, u)
    best = phi[np.argmax(mn, 1)]
    local = best[:, None] + np.linspace(-1, 1, 2001)[None] * (2 * np.pi / n)
    mloc = _power(points, local, centers, radii, u).max(1)
    return mloc >= 0, mloc, (mn >= 0).mean(1) * 2 * np.pi


@functools.cache
def workspace(name, resolution=200):
    c, r, k, q = hand(name)
    return kj.planar_workspace(
        H(c, r, k, q), resolution=resolution, analytic=True, analytic_samples=2000
    )


@functools.cache
def ref_area(name):
    c, r, k, q = hand(name)
    return reference_area(H(c, r, k, q), n_rows=3000, n_cols=1500)


def random_points(name, n, seed=0):
    c, r, k, q = hand(name)
    W = workspace(name)
    rng = np.random.default_rng(seed)
    return rng.uniform([W.x[0], W.y[0]], [W.x[-1], W.y[-1]], (n, 2))


@pytest.mark.parametrize("name", ["double_rocker", "triple_rocker", "inner_hole"])
def test_member_margin_range_match_brute_force(name):
    c, r, k, q = hand(name)
    pts = random_points(name, 400)
    mem = np.asarray(kj.planar_workspace_member(pts, H(c, r, k, q)))
    mar = np.asarray(kj.planar_workspace_margin(pts, H(c, r, k, q)))
    rng = np.asarray(kj.planar_orientation_range(pts, H(c, r, k, q)))
    bm, bmar, brng = brute(pts, c, r, k, q)
    clear = np.abs(bmar) > 1e-5
    assert mem.any() and (~mem).any()
    np.testing.assert_array_equal(mem[clear], bm[clear])
    np.testing.assert_array_equal(mar[clear] >= 0, bm[clear])
    # Closed-form margin is the true max: >= brute force, and close to it.
    assert np.all(mar >= bmar - 1e-12)
    # Refined brute force resolves the angle to 2 pi / 3.6e6: |dm/dphi| < 3 gives 5e-6.
    np.testing.assert_allclose(mar, bmar, atol=6e-6)
    np.testing.assert_allclose(rng, brng, atol=3 * 2 * np.pi / 3600)


def test_batch_shapes_and_transforms():
    c, r, k, q = hand("double_rocker")
    pts = random_points("double_rocker", 24).reshape(2, 3, 4, 2)
    assert kj.planar_workspace_member(pts, H(c, r, k)).shape == (2, 3, 4)
    m = kj.planar_workspace_margin(pts, H(c, r, k))
    mj = jax.jit(kj.planar_workspace_margin)(pts, H(c, r, k))
    mv = jax.vmap(lambda p: kj.planar_workspace_margin(p, H(c, r, k)))(pts.reshape(-1, 2))
    np.testing.assert_allclose(mj, m, atol=1e-14)
    np.testing.assert_allclose(mv, m.reshape(-1), atol=1e-14)
    with pytest.raises(ValueError, match="centers"):
        H(np.zeros((3, 2)), r, k)
    with pytest.raises(ValueError, match=r"`radii` must have shape \(2,\), got \(2, 3\)"):
        H(c, np.ones((2, 3)), k)
    with pytest.raises(ValueError, match=r"`q` must have shape \(2,\), got \(3,\)"):
        H(c, r, k, np.zeros(3))
    with pytest.raises((ValueError, jaxtyping.TypeCheckError), match="points"):
        kj.planar_workspace_member(np.zeros((4, 3)), H(c, r, k))


def _fd(f, x, eps=1e-6):
    x = np.asarray(x, float)
    g = np.zeros_like(x)
    for i in np.ndindex(x.shape):
        e = np.zeros_like(x)
        e[i] = eps
        g[i] = (f(x + e) - f(x - e)) / (2 * eps)
    return g


def test_margin_gradients_match_finite_differences():
    c, r, k, _ = hand("crank_rocker")
    p = np.array([1.3, 0.7])
    q = np.array([1.1, 0.2])  # the tracked point q, off the contact line

    def m(p, c, r, k, q):
        return kj.planar_workspace_margin(p, H(c, r, k, q))

    grads = jax.jit(jax.grad(m, argnums=(0, 1, 2, 3, 4)))(p, c, r, k, q)
    args = [p, c, r, k, q]
    for i, g in enumerate(grads):

        def fi(x, i=i):
            a = list(args)
            a[i] = x
            return float(m(*a))

        np.testing.assert_allclose(g, _fd(fi, args[i]), atol=1e-6, rtol=1e-6)
    # Forward mode agrees with reverse mode.
    t = np.array([0.3, -0.8])
    _, jv = jax.jvp(lambda p: m(p, c, r, k, q), (p,), (t,))
    np.testing.assert_allclose(jv, np.dot(grads[0], t), atol=1e-12)


_grad_all = {
    fn: jax.jit(
        jax.grad(lambda p, c, r, k, q, fn=fn: fn(p, H(c, r, k, q)), argnums=(0, 1, 2, 3, 4))
    )
    for fn in (kj.planar_workspace_margin, kj.planar_orientation_range)
}


def test_degenerate_hands_are_finite():
    c, r, k, _ = hand("double_rocker")
    mid = k.mean(0)
    # (point, centers, radii, contacts, q): p at a center, q at a contact, coincident contacts,
    # a zero radius, p at the center with q at the contact.
    cases = [
        (c[0], c, r, k, mid),
        (np.array([0.5, 0.2]), c, r, k, k[0]),
        (np.array([0.5, 0.2]), c, r, np.array([[0.5, 0], [0.5, 0]]), np.array([0.5, 0])),
        (np.array([0.5, 0.2]), c, np.array([0.0, 2.2]), k, mid),
        (c[1] - (k[1] - k[0]), c, r, k, k[0]),
    ]
    for args in cases:
        for fn, g in _grad_all.items():
            assert np.isfinite(float(fn(args[0], H(*args[1:]))))
            assert all(np.all(np.isfinite(x)) for x in g(*args))
    # Zero radius: (almost) empty, no NaN. Unreachable disks: empty result.
    W0 = kj.planar_workspace(H(c, np.array([0.0, 2.2]), k), resolution=64)
    assert W0.area < 1e-9 and np.all(np.isfinite(W0.margin))
    far = kj.planar_workspace(H(np.array([[0.0, 0], [30, 0]]), r, k), resolution=64)
    assert far.area == 0.0 and far.result == kj.WorkspaceResults.empty and far.boundary == []


def test_sampler_agrees_with_exact_test():
    c, r, k, q = hand("double_rocker")
    pts, ang, ok = kj.planar_workspace_sample(jax.random.PRNGKey(0), H(c, r, k), 20000)
    pts, ok = np.asarray(pts), np.asarray(ok)
    assert ok.mean() > 0.3
    m = np.asarray(kj.planar_workspace_margin(pts[ok], H(c, r, k)))
    assert np.all(m >= -1e-12)
    # Coverage: every grid member lies near a sample.
    W = workspace("double_rocker")
    grid = np.stack(np.meshgrid(W.x[::6], W.y[::6]), -1).reshape(-1, 2)
    inside = np.asarray(kj.planar_workspace_margin(grid, H(c, r, k))) > 0.05
    from scipy.spatial import cKDTree

    d, _ = cKDTree(pts[ok]).query(grid[inside])
    assert d.max() < 0.1
    # The sampled contact angles reproduce the configurations: contact 2 lands in its disk.
    u = k - k.mean(0)
    a = np.asarray(ang)[ok]
    c2 = pts[ok] + np.stack(
        [np.cos(a) * u[1, 0] - np.sin(a) * u[1, 1], np.sin(a) * u[1, 0] + np.cos(a) * u[1, 1]], -1
    )
    assert np.all(np.linalg.norm(c2 - c[1], axis=1) <= r[1] + 1e-9)


def test_parallelogram_gives_the_disk():
    c, r, k, q = hand("change_point")
    pts = np.random.default_rng(1).uniform(-1.6, 1.6, (4000, 2))
    disk = np.linalg.norm(pts, axis=1) <= 1.0
    clear = np.abs(np.linalg.norm(pts, axis=1) - 1) > 1e-9
    mem = np.asarray(kj.planar_workspace_member(pts, H(c, r, k)))
    np.testing.assert_array_equal(mem[clear], disk[clear])
    W = workspace("change_point")
    h = W.x[1] - W.x[0]
    np.testing.assert_allclose(W.area, np.pi, rtol=3e-4)
    np.testing.assert_allclose(W.perimeter, 2 * np.pi, rtol=3e-4)
    assert len(W.boundary) == 1
    rad = np.linalg.norm(W.boundary[0], axis=1)
    assert np.abs(rad - 1).max() < 0.01 * h
    assert W.grashof.kind == 1


@pytest.mark.parametrize("name", list(HANDS))
def test_boundary_lies_on_analytic_curves(name):
    W = workspace(name)
    assert W.result == kj.WorkspaceResults.successful
    kind, shortest = EXPECTED_CLASS[name]
    assert int(W.grashof.kind) == kind
    if shortest is not None:
        assert int(W.grashof.shortest) == shortest
    h = W.x[1] - W.x[0]
    pieces = [p.points for p in W.analytic]
    assert {p.label for p in W.analytic} <= {"S1", "S2", "S3"}
    pts = np.concatenate(W.boundary)
    # Every extracted vertex is within a small fraction of a cell of S1 u S2 u S3 (trimmed)...
    assert point_segment_distance(pts, pieces).max() < 0.25 * h
    # ...and every trimmed analytic piece is covered by the extracted boundary.
    assert point_segment_distance(np.concatenate(pieces), W.boundary).max() < 0.6 * h
    # Area against the exact row-integration reference.
    np.testing.assert_allclose(W.area, ref_area(name), rtol=2e-4)


def test_labels_and_inner_circles():
    W = workspace("inner_hole")
    assert len(W.boundary) == 2  # outer boundary and the hole
    assert W.inner_circles.all()
    labels = {p.label for p in W.analytic}
    assert labels == {"S1", "S2", "S3"}
    c, r, k, q = hand("inner_hole")
    u = k - q
    d = np.linalg.norm(u, axis=1)
    # S1 pieces are on circles of radius d1 +- r1 about O1.
    for p in W.analytic:
        if p.label == "S1":
            rad = np.linalg.norm(p.points - c[0], axis=1)
            assert np.minimum(abs(rad - d[0] - r[0]), abs(rad - d[0] + r[0])).max() < 1e-9
    # Outer boundary counter-clockwise, hole clockwise.
    areas = sorted(
        0.5 * np.sum(b[:, 0] * np.roll(b[:, 1], -1) - np.roll(b[:, 0], -1) * b[:, 1])
        for b in W.boundary
    )
    assert areas[0] < 0 < areas[1]


def test_sextic_vanishes_on_coupler_curve():
    c, r, k, q = hand("triple_rocker")
    for crank in (0, 1):
        pts, ok, _ = kj.coupler_curve(H(c, r, k), n=500, crank=crank)
        pts = np.asarray(pts)[np.asarray(ok)]
        F = np.asarray(kj.coupler_sextic(pts, H(c, r, k)))
        Foff = np.asarray(kj.coupler_sextic(pts + np.array([0.05, 0.0]), H(c, r, k)))
        assert np.abs(F).max() < 1e-9 * np.abs(Foff).mean()
        # Both contacts on their boundaries at S3 points: the margin is >= 0 there.
        assert np.all(np.asarray(kj.planar_workspace_margin(pts, H(c, r, k))) >= -1e-12)


def test_area_converges_with_grid():
    c, r, k, q = hand("triple_rocker")
    ref = ref_area("triple_rocker")
    errs = [abs(kj.planar_workspace(H(c, r, k), resolution=n).area - ref) for n in (50, 100, 200)]
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 2e-4 * ref
    assert errs[0] / errs[2] > 6  # second order: ideally 16


def test_workspace_in_annuli():
    for name in ("double_crank", "inner_hole", "triple_rocker"):
        c, r, k, q = hand(name)
        pts = random_points(name, 3000, seed=3)
        mem = np.asarray(kj.planar_workspace_member(pts, H(c, r, k, q)))
        u = k - (k.mean(0) if q is None else q)
        d = np.linalg.norm(u, axis=1)
        for i in range(2):
            rad = np.linalg.norm(pts[mem] - c[i], axis=1)
            assert np.all(rad <= d[i] + r[i] + 1e-12)
            assert np.all(rad >= max(d[i] - r[i], 0) - 1e-12)


def test_grashof_classification():
    g = kj.grashof
    assert g(1.0, 2.0, 2.5, 2.2).name().startswith("Grashof double crank")
    assert g(3.0, 1.0, 2.5, 2.2).name().startswith("Grashof crank-rocker")
    assert g(3.0, 2.0, 1.0, 2.2).name().startswith("Grashof double rocker")
    assert g(3.0, 2.2, 2.5, 1.0).name().startswith("Grashof rocker-crank")
    assert int(g(2.0, 1.0, 2.0, 1.0).kind) == 1
    assert int(g(3.0, 1.2, 2.5, 1.4).kind) == 2
    kinds = jax.vmap(lambda a: g(a, 1.0, 1.5, 1.5).kind)(jnp.array([1.2, 2.0, 2.5]))
    np.testing.assert_array_equal(kinds, [0, 1, 2])


def test_orientation_range_and_dexterous_workspace():
    c, r, k, q = hand("double_rocker")
    D0 = kj.planar_dexterous_workspace(H(c, r, k), min_range=0.0, resolution=200)
    W = kj.planar_workspace(H(c, r, k), resolution=200)
    np.testing.assert_allclose(D0.area, W.area, rtol=1e-9)
    areas = [
        kj.planar_dexterous_workspace(H(c, r, k), min_range=a, resolution=200).area
        for a in (0.5, 1.5, 3.0)
    ]
    assert W.area > areas[0] > areas[1] > areas[2] > 0
    # Dexterous boundary points have exactly the required range (brute force).
    D = kj.planar_dexterous_workspace(H(c, r, k), min_range=1.5, resolution=200)
    pts = np.concatenate(D.boundary)[::7]
    _, _, brng = brute(pts, c, r, k)
    np.testing.assert_allclose(brng, 1.5, atol=0.03)
    g = jax.grad(lambda p: kj.planar_orientation_range(p, H(c, r, k)))(jnp.array([1.5, 0.3]))
    fd = _fd(lambda p: float(kj.planar_orientation_range(p, H(c, r, k))), np.array([1.5, 0.3]))
    np.testing.assert_allclose(g, fd, atol=1e-6)


def test_smoothed_area_gradient():
    c, r, k, _ = hand("double_rocker")
    q = k.mean(0) + np.array([0.1, 0.15])  # off the contact line
    W = kj.planar_workspace(H(c, r, k, q), resolution=60)
    x, y = jnp.asarray(W.x), jnp.asarray(W.y)
    f = jax.jit(lambda c, r, k, q: kj.planar_workspace_area_smooth(H(c, r, k, q), x=x, y=y))
    A = f(c, r, k, q)
    assert abs(A - W.area) < 0.05 * W.area
    grads = jax.grad(f, argnums=(0, 1, 2, 3))(c, r, k, q)
    args = [c, r, k, q]
    for i, g in enumerate(grads):

        def fi(a, i=i):
            b = list(args)
            b[i] = a
            return float(f(*b))

        np.testing.assert_allclose(g, _fd(fi, args[i]), rtol=1e-5, atol=1e-7)
    # A bigger fingertip workspace gives a bigger workspace.
    assert np.all(np.asarray(grads[1]) > 0)
    # vmap over hands (radii) equals a loop.
    radii = np.array([[2.0, 2.2], [1.9, 2.3]])
    av = jax.vmap(lambda rr: f(c, rr, k, q))(radii)
    np.testing.assert_allclose(av, [float(f(c, rr, k, q)) for rr in radii], atol=1e-13)


def test_smoothed_area_converges_to_the_area():
    c, r, k, _ = hand("double_rocker")
    ref = ref_area("double_rocker")

    def smooth(res, tau_cells):
        W = kj.planar_workspace(H(c, r, k), resolution=res)
        h = W.x[1] - W.x[0]
        return float(
            kj.planar_workspace_area_smooth(H(c, r, k), x=W.x, y=W.y, temperature=h * tau_cells)
        )

    # tau = h (the default) as the grid refines, and tau -> 0 on a fine grid.
    errs = [abs(smooth(n, 1.0) - ref) / ref for n in (50, 100, 200)]
    assert errs[0] > errs[1] > errs[2] and errs[2] < 2e-3
    fine = abs(smooth(200, 0.25) - ref) / ref
    assert fine < errs[2] and fine < 3e-4


def test_non_circular_fingertips():
    c, r, k, q = hand("double_rocker")
    fingers = [kj.disk_margin(c[0], r[0]), kj.disk_margin(c[1], r[1])]
    box = (np.array([-2.5, -3.0]), np.array([5.5, 3.0]))
    G = kj.general_planar_workspace(fingers, k, box=box, resolution=100, n_angles=720)
    np.testing.assert_allclose(G.area, ref_area("double_rocker"), rtol=3e-3)
    # A 2-link finger with joint limits: its margin agrees with sampling its kinematics.
    m, fk = kj.two_link_finger(
        np.array([0.0, 0]), np.array([1.2, 0.9]), np.array([-0.3, 1.8]), np.array([0.2, 2.2])
    )
    t1, t2 = np.meshgrid(np.linspace(-0.3, 1.8, 400), np.linspace(0.2, 2.2, 400))
    reach = np.asarray(jax.vmap(fk)(jnp.asarray(np.stack([t1.ravel(), t2.ravel()], -1))))
    assert np.asarray(jax.vmap(m)(jnp.asarray(reach))).min() > -1e-9
    grid = np.random.default_rng(1).uniform(-2.2, 2.2, (3000, 2))
    mg = np.asarray(jax.vmap(m)(jnp.asarray(grid)))
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(reach).query(grid)  # distance to the sampled reachable set
    assert (mg > 0).sum() > 300
    assert np.all(dist[mg >= 0] < 0.012)  # inside: on the sampled reachable set
    assert np.all(mg[dist > 0.02] < 0)  # away from every reachable sample: outside
    m2, _ = kj.two_link_finger(
        np.array([2.5, 0]), np.array([1.2, 0.9]), np.array([1.3, 3.4]), np.array([-2.2, -0.2])
    )
    kk = np.array([[0.0, 0], [0.8, 0]])
    H = kj.general_planar_workspace(
        [m, m2], kk, box=(np.array([-1.0, -1]), np.array([3.5, 3])), resolution=80, n_angles=180
    )
    assert H.result == kj.WorkspaceResults.successful and H.area > 0.5


def test_demo_writes_the_figures(tmp_path):
    pytest.importorskip("matplotlib")
    from kerrjax._cli.workspace_demo import gallery

    rows = gallery(tmp_path, resolution=96, save=True)
    assert (tmp_path / "workspace_fig10_gallery.png").stat().st_size > 10_000
    assert len(rows) == 8 and len({r["grashof"].split(" (")[0] for r in rows}) >= 5
    # `kerrjax workspace --save`: each hand's boundary and S1-S3 pieces, readable back
    from kerrjax.io import load_polylines

    for i, row in enumerate(rows):
        lines, labels = load_polylines(tmp_path / f"workspace_fig10_{i}.csv")
        assert labels.count("boundary") == row["loops"]
        assert {lb[-1] for lb in labels if lb != "boundary"} == set(row["labels"])
        assert all(p.shape[1] == 2 and len(p) >= 2 and np.isfinite(p).all() for p in lines)


def test_remaining_public_functions_under_transforms():
    c, r, k, _ = hand("triple_rocker")
    # Membership: jit and vmap equal eager.
    pts = random_points("triple_rocker", 32)
    hnd = H(c, r, k)
    mem = kj.planar_workspace_member(pts, hnd)
    np.testing.assert_array_equal(jax.jit(kj.planar_workspace_member)(pts, hnd), mem)
    np.testing.assert_array_equal(jax.vmap(lambda p: kj.planar_workspace_member(p, hnd))(pts), mem)
    rng_e = kj.planar_orientation_range(pts, hnd)
    np.testing.assert_allclose(jax.jit(kj.planar_orientation_range)(pts, hnd), rng_e, atol=1e-14)
    # Sampler: jit with static n gives the same draws as eager.
    key = jax.random.PRNGKey(3)
    eager = kj.planar_workspace_sample(key, hnd, 256)
    jitted = jax.jit(kj.planar_workspace_sample, static_argnums=2)(key, hnd, 256)
    for a, b in zip(eager, jitted, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-12)
    # ... vmap over keys equals a loop, and the sampled points are differentiable in the hand
    # (here: translating the whole hand translates every sample).
    # (jitted: the eager sampler runs op by op, ~2.5 s per call).
    keys = jnp.stack([key, jax.random.PRNGKey(4)])
    vs = jax.jit(jax.vmap(lambda kk: kj.planar_workspace_sample(kk, hnd, 256)[0]))(keys)
    np.testing.assert_allclose(vs[0], eager[0], atol=1e-12)

    def shifted(t):
        pts, _, ok = kj.planar_workspace_sample(key, H(c + t, r, k), 256)
        return jnp.sum(jnp.where(ok, pts[:, 0], 0.0)), ok

    gx, ok = jax.jit(jax.grad(shifted, has_aux=True))(jnp.array([0.0, 0.0]))
    np.testing.assert_allclose(gx, [float(jnp.sum(ok)), 0.0], atol=1e-9)
    # Orientation range: vmap over hands (radii) equals a loop.
    pts = np.array([[1.5, 0.1], [1.4, -0.3]])
    radii = np.array([[1.2, 1.4], [1.3, 1.5]])
    vm = jax.vmap(lambda rr: kj.planar_orientation_range(pts, H(c, rr, k)))(radii)
    for i, rr in enumerate(radii):
        np.testing.assert_allclose(vm[i], kj.planar_orientation_range(pts, H(c, rr, k)), atol=1e-14)
    # ... and over a stacked hand (a PlanarHand is a pytree).
    hands = jax.vmap(lambda rr: H(c, rr, k))(radii)
    assert hands.radii.shape == (2, 2)
    vh = jax.vmap(kj.planar_orientation_range, (None, 0))(pts, hands)
    np.testing.assert_allclose(vh, vm, atol=1e-14)
    # Coupler curve and sextic under jit; sextic gradient against finite differences.
    cc = jax.jit(kj.coupler_curve, static_argnums=(1, 2))(hnd, 64, 0)
    np.testing.assert_allclose(cc[0], kj.coupler_curve(hnd, n=64)[0], atol=1e-12)
    radii = np.array([[1.2, 1.4], [1.3, 1.5]])
    cv = jax.vmap(lambda rr: kj.coupler_curve(H(c, rr, k), n=64)[0])(radii)
    np.testing.assert_allclose(cv[1], kj.coupler_curve(H(c, radii[1], k), n=64)[0], atol=1e-12)

    def curve_sum(rr):
        pts, ok, _ = kj.coupler_curve(H(c, rr, k), n=64)
        return jnp.sum(jnp.where(ok[..., None], pts, 0.0))

    assert np.all(np.isfinite(jax.grad(curve_sum)(r)))
    x0 = np.array([1.3, 0.9])
    sextic = jax.jit(lambda x: kj.coupler_sextic(x, hnd))
    gs = jax.grad(sextic)(x0)
    np.testing.assert_allclose(gs, _fd(lambda x: float(sextic(x)), x0), rtol=1e-6)
    # General (sampled-angle) margin: jit and gradient against finite differences.
    fingers = [kj.disk_margin(c[0], r[0]), kj.disk_margin(c[1], r[1])]

    def gm_eager(p, kk):
        return kj.general_planar_margin(p, fingers, kk, n_angles=90)

    gm = jax.jit(gm_eager)
    np.testing.assert_allclose(gm(x0, k), gm_eager(x0, k), atol=1e-14)
    xs = np.array([[1.3, 0.9], [1.5, 0.2]])
    np.testing.assert_allclose(
        jax.vmap(lambda x: gm_eager(x, k))(xs), [float(gm(x, k)) for x in xs], atol=1e-14
    )
    gg = jax.jit(jax.grad(gm_eager, argnums=(0, 1)))(x0, k)
    np.testing.assert_allclose(gg[0], _fd(lambda x: float(gm(x, k)), x0), atol=1e-6)
    np.testing.assert_allclose(gg[1], _fd(lambda kk: float(gm(x0, kk)), k), atol=1e-6)
    # Grashof excess s + l - p - q is differentiable (the coupler 2.5 is neither s nor l).
    ge = jax.grad(lambda L: kj.grashof(3.0, 1.2, L, 1.4).excess)(2.5)
    assert float(ge) == -1.0


def test_configuration_sampling_for_non_circular_fingertips():
    c, r, k, _ = hand("double_rocker")
    fingers = [kj.disk_margin(c[0], r[0]), kj.disk_margin(c[1], r[1])]
    pts, phi, ok = jax.jit(kj.general_planar_sample, static_argnums=(1, 2, 3))(
        jax.random.PRNGKey(0), 4096, kj.disk_sampler(c[0], r[0]), tuple(fingers), k
    )
    pts, ok = np.asarray(pts), np.asarray(ok)
    assert ok.mean() > 0.1
    # Valid configurations are in the exact workspace; rejected ones violate finger 2 at phi.
    assert np.all(np.asarray(kj.planar_workspace_margin(pts[ok], H(c, r, k))) >= -1e-12)
    # Two 2R fingers: contact 1 from the finger's sampled kinematics, contact 2 checked by its
    # margin; every valid q is inside the sampled-angle workspace (up to the angle sampling).
    lim1, lim2 = np.array([-0.3, 1.8]), np.array([0.2, 2.2])
    m1, fk1 = kj.two_link_finger(np.array([0.0, 0]), np.array([1.2, 0.9]), lim1, lim2)
    m2, _ = kj.two_link_finger(
        np.array([2.5, 0]), np.array([1.2, 0.9]), np.array([1.3, 3.4]), np.array([-2.2, -0.2])
    )
    kk = np.array([[0.0, 0], [0.8, 0]])
    pts, phi, ok = kj.general_planar_sample(
        jax.random.PRNGKey(1), 4096, kj.fk_sampler(fk1, lim1, lim2), [m1, m2], kk
    )
    pts, phi, ok = np.asarray(pts), np.asarray(phi), np.asarray(ok)
    assert ok.sum() > 50
    u = kk - kk.mean(0)
    for i, mi in enumerate((m1, m2)):
        ci = pts[ok] + np.stack(
            [
                np.cos(phi[ok]) * u[i, 0] - np.sin(phi[ok]) * u[i, 1],
                np.sin(phi[ok]) * u[i, 0] + np.cos(phi[ok]) * u[i, 1],
            ],
            -1,
        )
        assert np.asarray(jax.vmap(mi)(jnp.asarray(ci))).min() > -1e-9
