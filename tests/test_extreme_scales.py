"""Extreme scales (docs/design/working-range.md): scaled norms in frames, particular solutions
and margins, tested at the ends of the documented working range against closed forms and
against the same problem at scale 1 times s (homogeneity). Powers of two scale exactly, so
there the answers must agree to the bit; decimal scales (1e300) agree to rounding."""

import jax
import jax.numpy as jnp
import numpy as np

import kerrjax as kj
from kerrjax._core.safe_math import pow2_scale, safe_norm, scaled_norm

# The ends of the documented range of lengths, as decimal and as exact (power of two) scales.
ENDS = (1e-300, 1e300)
POW2_ENDS = (2.0**-996, 2.0**996)  # ~1.5e-300, ~6.7e299
SCALES = (*ENDS, *POW2_ENDS, 1e-200, 1e200)


def _planar_hand(s=1.0, u_zero=False):
    """The benchmark's double rocker (S1, S2, S3 boundary pieces), every length times s."""
    contacts = np.zeros((2, 2)) if u_zero else np.array([[0.0, 0.0], [1.0, 0.0]])
    centers = np.array([[0.0, 0.0], [3.0, 0.0]])
    return kj.PlanarHand(centers * s, np.array([2.0, 2.2]) * s, contacts * s)


def _spatial_hand(s=1.0, u_zero=False):
    ang = np.arange(3) * 2 * np.pi / 3
    ring = np.stack([np.cos(ang), np.sin(ang), 0 * ang], 1)
    contacts = np.zeros((3, 3)) if u_zero else ring
    # (q = 0 given: the mean of the ring has components of 1e-17, subnormal at 2^-996)
    radii = np.array([1.0, 0.9, 1.1])
    return kj.SpatialHand(1.5 * ring * s, radii * s, contacts * s, np.zeros(3))


def _close(a, b, scale=1.0):
    """a == b to rounding, relative to the problem's size `scale`."""
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-12 * scale)


def test_scaled_norm_ends_gradient_and_transforms():
    v = np.array([3.0, -4.0, 12.0])  # |v| = 13
    grad = jax.jit(jax.grad(scaled_norm))
    for s in (*SCALES, 1e-307, 1e307):
        n = scaled_norm(v * s)
        assert np.isfinite(n)
        np.testing.assert_allclose(n, 13.0 * s, rtol=1e-15)
        np.testing.assert_allclose(grad(v * s), v / 13.0, rtol=1e-15)
    # The gradient at 0 is 0, not NaN; the value of a non-finite vector is not finite.
    np.testing.assert_array_equal(grad(jnp.zeros(3)), 0.0)
    assert np.isnan(scaled_norm(jnp.array([np.nan, 1.0, 0.0])))
    assert scaled_norm(jnp.array([np.inf, 1.0, 0.0])) == np.inf
    # Ordinary vectors: the same bits as the unscaled norm; vmap, keepdims and axis.
    x = np.random.default_rng(0).normal(size=(64, 3)) * np.logspace(-8, 8, 64)[:, None]
    np.testing.assert_array_equal(jax.vmap(scaled_norm)(x), safe_norm(x))
    assert scaled_norm(x, axis=0, keepdims=True).shape == (1, 3)
    assert pow2_scale(v * 1e300) == 2.0 ** np.floor(np.log2(12e300))


def test_contact_frame_at_the_ends():
    n0 = np.array([0.3, -0.5, 0.8])
    ref = np.asarray(kj.contact_frame(n0))
    jac = jax.jit(jax.jacfwd(kj.contact_frame))
    J1 = np.asarray(jac(n0))
    # (at the top of the float64 range too: the largest component 1.7e308)
    np.testing.assert_allclose(kj.contact_frame(n0 / 0.8 * 1.7e308), ref, atol=1e-15)
    for s in SCALES:
        R = np.asarray(kj.contact_frame(n0 * s))
        np.testing.assert_allclose(R, ref, atol=1e-15)  # also R[:, 2] = n / |n| (closed form)
        np.testing.assert_allclose(R[:, 2], n0 / np.linalg.norm(n0), atol=1e-15)
        J = np.asarray(jac(n0 * s))  # frame(n) is of degree 0 in n: J(s n) = J(n) / s
        assert np.isfinite(J).all()
        np.testing.assert_allclose(J * s, J1, rtol=1e-12, atol=1e-14)


def test_particular_solution_at_the_ends_and_beyond():
    ex = kj.paper_example()
    C1, _ = kj.particular_solution(ex.W, ex.F)
    ps = jax.jit(kj.particular_solution)
    for s in (1e300, 1e-300, *POW2_ENDS, 2.0**1020):
        C, res = ps(ex.W, ex.F * s)
        assert np.isfinite(C).all() and np.isfinite(res) and res < 1e-14
        np.testing.assert_allclose(C / s, C1, rtol=1e-15, atol=1e-16)  # C_p is linear in F
    # Beyond: C_p = -W⁺F overflows (W/4 has W⁺ times 4: C_p entries -2e308). Reported, not NaN.
    C, res = ps(ex.W / 4, ex.F * 1e308)
    assert not np.isfinite(C).all() and res == np.inf
    C, res = ps(ex.W, ex.F * 1e308)  # entries -0.5e308: still representable
    assert np.isfinite(C).all() and res < 1e-14
    # internal_forces on the overflowing one: nonfinite (it used to say unbalanced), no NaN
    sol = kj.internal_forces(ex.W / 4, ex.F * 1e308, ex.A, ex.P)
    assert sol.result == kj.GraspResults.nonfinite
    assert not np.isnan(np.asarray(sol.C)).any() and float(sol.d) == -np.inf


def _three_point_grasp(s):
    ang = np.arange(3) * 2 * np.pi / 3
    p = np.stack([np.cos(ang), np.sin(ang), 0.3 + 0 * ang], 1)
    frames = np.stack([np.asarray(kj.contact_frame(-q * np.array([1.0, 1.0, 0.0]))) for q in p])
    W = kj.grasp_matrix(p * s, frames, "point")
    F = np.array([0.1, 0.2, -1.0, 0.05, -0.02, 0.03]) * np.array([1, 1, 1, s, s, s])
    return W, F


def test_grasp_positions_at_the_ends():
    """Point contacts from 1e-12 to 1e300 length units: W = diag(1, 1, 1, s, s, s) W_1, so
    null(W), C_p, d* and C* are those at scale 1. Without the row equilibration the force rows
    fell below the rank tolerance from ~1e14 on, silently. (Below ~1e-13 the moment rows do,
    still: W cannot tell them from rounding noise; see docs/design/working-range.md.)"""
    A, P = kj.stack_constraints(
        kj.friction_constraints("point", 0.5, num_contacts=3),
        kj.normal_force_limits("point", 10.0, num_contacts=3),
    )
    solve = jax.jit(lambda W, F: kj.internal_forces(W, F, A, P))
    W1, F1 = _three_point_grasp(1.0)
    N1, (C1, _), sol1 = kj.null_space(W1), kj.particular_solution(W1, F1), solve(W1, F1)
    for s in (1e-12, 1e100, 1e300):
        W, F = _three_point_grasp(s)
        N = kj.null_space(W)
        assert N.shape == N1.shape
        np.testing.assert_allclose(N @ N.T, N1 @ N1.T, atol=1e-13)
        C_p, res = kj.particular_solution(W, F)
        assert res < 1e-13
        np.testing.assert_allclose(C_p, C1, atol=1e-13)
        sol = solve(W, F)
        assert sol.result == kj.GraspResults.successful
        np.testing.assert_allclose(sol.d, sol1.d, rtol=1e-12)
        np.testing.assert_allclose(sol.C, sol1.C, atol=1e-12)
    # An F that two point contacts cannot balance (the left null vector of W) is reported at
    # 1e100 too: the residual is that of the equilibrated balance, not hidden by |F| ~ 1e100.
    rng = np.random.default_rng(3)
    frames = np.stack([np.asarray(kj.contact_frame(rng.normal(size=3))) for _ in range(2)])
    p = rng.normal(size=(2, 3))
    for s in (1.0, 1e100):
        W = np.asarray(kj.grasp_matrix(p * s, frames, "point"))
        D = np.array([1, 1, 1, s, s, s])
        y = np.linalg.svd(W / D[:, None])[0][:, -1] * D
        assert kj.null_space(W).shape == (6, 1)
        assert kj.particular_solution(W, y)[1] > 0.1
    # Soft fingers (the paper's two) need their torsion for full rank: range 1e-12 to 1e12.
    ex = kj.paper_example()
    N1 = np.asarray(kj.null_space(ex.W))
    for s in (1e-12, 1e12):
        W = kj.grasp_matrix(ex.positions * s, ex.frames, ex.model)
        N = kj.null_space(W)
        np.testing.assert_allclose(N @ N.T, N1 @ N1.T, atol=1e-12)
        assert kj.particular_solution(W, ex.F * np.array([1, 1, 1, s, s, s]))[1] < 1e-13


def test_internal_forces_at_tiny_and_huge_force_scales():
    """F and every bound times t, from 1e-20 to 1e20: d* and C* are t times those at t = 1, for
    both methods and both distances. Until the equilibration scaled right-hand sides up as well
    as down, t = 1e-10 gave d* = 3.14 t (active set) against 3.06 t, and at 1e-14 a C* whose
    worst margin was -0.94 t, reported successful. (HiGHS itself, with absolute tolerances, is
    off by 10 % at 1e-14, so the reference is the t = 1 solution scaled.)"""
    W, F1 = _three_point_grasp(1.0)

    def rows(t):
        return kj.stack_constraints(
            kj.friction_constraints("point", 0.5, num_contacts=3),
            kj.normal_force_limits("point", 10.0 * t, num_contacts=3),
        )

    solve = jax.jit(kj.internal_forces, static_argnames=("method", "distance"))
    for method in ("active_set", "ipm"):
        for distance in ("paper", "euclidean"):
            A1, P1 = rows(1.0)
            ref = solve(W, F1, A1, P1, method=method, distance=distance)
            worst_ref = np.min(np.asarray(A1) @ np.asarray(ref.C) - np.asarray(P1))
            for t in (1e-20, 1e-10, 1e20):
                A, P = rows(t)
                sol = solve(W, F1 * t, A, P, method=method, distance=distance)
                assert sol.result == kj.GraspResults.successful, (method, distance, t)
                np.testing.assert_allclose(sol.d / t, ref.d, rtol=1e-9)
                np.testing.assert_allclose(sol.C / t, ref.C, atol=1e-9 * np.abs(ref.C).max())
                worst = np.min(np.asarray(A) @ np.asarray(sol.C) - np.asarray(P)) / t
                np.testing.assert_allclose(worst, worst_ref, rtol=1e-8)


def test_planar_margins_at_the_ends():
    pts = np.random.default_rng(0).uniform([-2.5, -3.0], [5.5, 3.0], (256, 2))
    h1 = _planar_hand()
    m1 = np.asarray(kj.planar_workspace_margin(pts, h1))
    in1 = np.asarray(kj.planar_workspace_member(pts, h1))
    o1 = np.asarray(kj.planar_orientation_range(pts, h1))
    g1 = np.asarray(jax.grad(lambda p: kj.planar_workspace_margin(p, h1).sum())(pts))
    # Contacts at q (u = 0): no orientation dependence, m = min_i (r_i² - |p - O_i|²) / (2 r_i).
    c, r = np.array([[0.0, 0.0], [3.0, 0.0]]), np.array([2.0, 2.2])
    closed = np.min((r**2 - np.sum((pts[:, None] - c) ** 2, -1)) / (2 * r), -1)
    clear = np.abs(m1) > 1e-9
    for s in SCALES:
        h = _planar_hand(s)
        m = np.asarray(kj.planar_workspace_margin(pts * s, h))
        assert np.isfinite(m).all()
        if s in POW2_ENDS:
            np.testing.assert_array_equal(m, m1 * s)  # exact
        _close(m / s, m1, 10.0)
        member = np.asarray(kj.planar_workspace_member(pts * s, h))
        np.testing.assert_array_equal(member[clear], in1[clear])
        np.testing.assert_allclose(kj.planar_orientation_range(pts * s, h), o1, atol=1e-9)
        g = jax.grad(lambda p, h=h: kj.planar_workspace_margin(p, h).sum())(pts * s)
        _close(g, g1)  # m is of degree 1, its gradient in p of degree 0
        m0 = kj.planar_workspace_margin(pts * s, _planar_hand(s, u_zero=True))
        _close(np.asarray(m0) / s, closed, 10.0)
    # The smoothed area (length²) at the ends of its own range, 1e±150.
    x, y = np.linspace(-2.5, 5.5, 24), np.linspace(-3.0, 3.0, 20)
    a1 = kj.planar_workspace_area_smooth(h1, x=x, y=y)
    for s in (1e-150, 1e150):
        a = kj.planar_workspace_area_smooth(_planar_hand(s), x=x * s, y=y * s)
        np.testing.assert_allclose(a / s**2, a1, rtol=1e-12)


def test_spatial_margin_at_the_ends():
    opt = kj.MarginOptimizer(n_seeds=32, n_starts=1, n_iter=8, n_newton=4)
    pts = np.random.default_rng(1).uniform(-1.2, 1.2, (8, 3)) * np.array([1, 1, 0.3])
    m1 = np.asarray(kj.spatial_workspace_margin(pts, _spatial_hand(), optimizer=opt))
    # Contacts at q: any rotation is optimal, M = min_i (r_i - |p - O_i|) (also the shell bound).
    h0 = _spatial_hand(u_zero=True)
    closed = np.min(np.asarray(h0.radii) - np.linalg.norm(pts[:, None] - h0.centers, axis=-1), -1)
    for s in (*ENDS, POW2_ENDS[0]):
        m = np.asarray(kj.spatial_workspace_margin(pts * s, _spatial_hand(s), optimizer=opt))
        assert np.isfinite(m).all()
        if s in POW2_ENDS:
            np.testing.assert_array_equal(m, m1 * s)
        _close(m / s, m1)
        h = _spatial_hand(s, u_zero=True)
        _close(kj.spatial_workspace_margin(pts * s, h, optimizer=opt) / s, closed)
        _close(kj.spatial_shell_bounds(pts * s, h) / s, closed)


def test_general_planar_margin_at_the_ends():
    pts = np.random.default_rng(2).uniform([-2.0, -2.5], [4.0, 2.5], (64, 2))
    contacts = np.array([[0.0, 0.0], [1.0, 0.0]])

    def fingers(s):
        m2, _ = kj.two_link_finger(
            np.array([3.0, 0.0]) * s,
            np.array([1.5, 0.9]) * s,
            np.array([-2.0, 2.0]),
            np.array([-2.5, 2.5]),
        )
        return [kj.disk_margin(np.zeros(2), 2.0 * s), m2]

    m1 = np.asarray(kj.general_planar_margin(pts, fingers(1.0), contacts, n_angles=16))
    # Disks with the contacts at q: M = min_i (r_i - |p - O_i|).
    c, r = np.array([[0.0, 0.0], [3.0, 0.0]]), np.array([2.0, 2.2])
    closed = np.min(r - np.linalg.norm(pts[:, None] - c, axis=-1), -1)
    for s in (*ENDS, POW2_ENDS[1]):
        m = np.asarray(kj.general_planar_margin(pts * s, fingers(s), contacts * s, n_angles=16))
        assert np.isfinite(m).all()
        if s in POW2_ENDS:
            np.testing.assert_array_equal(m, m1 * s)
        _close(m / s, m1, 10.0)
        disks = [kj.disk_margin(c[i] * s, r[i] * s) for i in range(2)]
        m0 = kj.general_planar_margin(pts * s, disks, np.zeros((2, 2)), n_angles=4)
        _close(np.asarray(m0) / s, closed, 10.0)
