"""Spatial hands of n != 3 fingers against a closed form (paper section 3 draws n = 3).

Congruent fingers: every fingertip ball sits where its contact is when the object is at a fixed
rotation R0 with q at a point a, ``O_i = a + R0 u_i`` (``u_i = c_i - q``), and all radii are
equal to r. If q is in the convex hull of the contacts (``sum_i lam_i u_i = 0``, ``lam`` convex
weights; here q is their centroid), the workspace is the ball of radius r about a and the margin
is ``M(p) = r - |p - a|`` exactly:

- at R = R0 every contact is at ``p - a`` from its center, so ``M(p) >= r - |p - a|``;
- for any R, with ``s_i = p + R u_i - O_i = (p - a) + (R - R0) u_i``, ``sum_i lam_i s_i = p - a``,
  so ``min_i (r - |s_i|) <= r - sum_i lam_i |s_i| <= r - |p - a|``.

At the maximizer R0 every finger is active, and Danskin's theorem gives ``dM/dp = -(p - a) /
|p - a|`` and ``sum_i dM/dr_i = sum_i lam_i = 1``."""

import functools

import jax
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import kerrjax as kj

A = np.array([0.2, -0.1, 0.3])
RADIUS = 0.8
N_PTS = 48


def congruent_hand(n, seed=0):
    rng = np.random.default_rng(seed)
    contacts = rng.normal(size=(n, 3))
    u = contacts - contacts.mean(0)
    r0 = Rotation.random(random_state=seed).as_matrix()
    return kj.SpatialHand(A + u @ r0.T, np.full(n, RADIUS), contacts)


def points(seed=1):
    return A + np.random.default_rng(seed).uniform(-1.3, 1.3, (N_PTS, 3)) * RADIUS


# Measured: 4 fingers 4e-16; 2 fingers 4.4e-6 (with two fingers the maximizers form a circle,
# the rotations about the contact line, and the regularized Newton polish converges slowly).
TOL = {2: 1e-5, 4: 1e-12}


@pytest.mark.parametrize("n", [2, 4])
def test_margin_and_membership_match_the_ball(n):
    hand = congruent_hand(n)
    pts = points()
    m = np.asarray(kj.spatial_workspace_margin(pts, hand))
    exact = RADIUS - np.linalg.norm(pts - A, axis=1)
    assert (exact > 0).sum() > 5 and (exact < 0).sum() > 5
    assert np.all(m <= exact + 1e-12)  # the value is attained: never above the maximum
    np.testing.assert_allclose(m, exact, atol=TOL[n])
    member = np.asarray(kj.spatial_workspace_member(pts, hand))
    clear = np.abs(exact) > TOL[n]
    np.testing.assert_array_equal(member[clear], exact[clear] >= 0)
    # Shell bounds are upper bounds of the margin for any number of fingers.
    assert np.all(m <= np.asarray(kj.spatial_shell_bounds(pts, hand)) + 1e-12)


def test_margin_gradients_match_the_closed_form():
    hand = congruent_hand(4)
    pts = points(2)
    pts = pts[np.abs(np.linalg.norm(pts - A, axis=1) - 0.5 * RADIUS) < 0.4 * RADIUS][:4]
    g = jax.vmap(
        jax.grad(lambda p, h: kj.spatial_workspace_margin(p, h), argnums=(0, 1)),
        in_axes=(0, None),
    )(pts, hand)
    gp, gh = np.asarray(g[0]), g[1]
    d = pts - A
    np.testing.assert_allclose(gp, -d / np.linalg.norm(d, axis=1, keepdims=True), atol=1e-9)
    np.testing.assert_allclose(np.asarray(gh.radii).sum(1), 1.0, atol=1e-9)


@functools.cache
def workspace(n):
    # n_starts=4: with the default 2 seeds refined, one of the 1727 grid points within 2 cells
    # of the sphere (an outside one, margin -0.063) ends at a local maximum 2.8e-3 below it,
    # which moves the mesh volume by 8e-6 (relative); with 4 every grid margin is exact.
    return kj.spatial_workspace(
        congruent_hand(n), resolution=16, chunk=4096, optimizer=kj.MarginOptimizer(n_starts=4)
    )


@pytest.mark.parametrize("n", [2, 4])
def test_workspace_volume_is_the_ball(n):
    from skimage import measure

    W = workspace(n)
    assert W.result == kj.WorkspaceResults.successful
    g = np.stack(np.meshgrid(W.x, W.y, W.z, indexing="ij"), -1)
    exact = RADIUS - np.linalg.norm(g - A, axis=-1)
    clear = np.abs(exact) > TOL[n]
    np.testing.assert_array_equal(W.member[clear], exact[clear] >= 0)
    # Marching cubes of the closed-form field on the same grid: the same mesh volume...
    h = W.x[1] - W.x[0]
    verts, faces, _, _ = measure.marching_cubes(exact, 0.0, spacing=(h, h, h))
    a, b, c = (verts[faces[:, i]] for i in range(3))
    v_exact_grid = abs(np.sum(np.einsum("ij,ij->i", a, np.cross(b, c))) / 6.0)
    np.testing.assert_allclose(W.volume, v_exact_grid, rtol=10 * TOL[n])
    # ...and close to the ball's (marching cubes inscribes: it is smaller).
    ball = 4 / 3 * np.pi * RADIUS**3
    assert 0.95 * ball < W.volume < ball


def test_orientation_range_and_smoothed_volume_of_four_fingers():
    hand = congruent_hand(4)
    pts = points(3)[:16]
    frac, rng, m = (np.asarray(a) for a in kj.spatial_orientation_range(pts, hand))
    exact = RADIUS - np.linalg.norm(pts - A, axis=1)
    np.testing.assert_allclose(m, exact, atol=1e-12)
    # Outside the ball no rotation is feasible; well inside, some are.
    assert np.all(frac[exact < 0] == 0) and np.all(rng[exact < 0] == 0)
    assert np.all(rng[exact > 0.1] > 0)
    assert np.all((frac >= 0) & (frac <= 1))
    # The smoothed volume on a coarse grid, and its radius gradient (bigger balls, bigger W).
    ax = np.linspace(-1.0, 1.0, 6) * 1.2 * RADIUS

    def vol(h):
        return kj.spatial_workspace_volume_smooth(
            h, x=A[0] + ax, y=A[1] + ax, z=A[2] + ax, chunk=64
        )

    v, g = jax.jit(jax.value_and_grad(vol))(hand)
    ball = 4 / 3 * np.pi * RADIUS**3
    assert 0.5 * ball < float(v) < 1.5 * ball
    assert np.all(np.asarray(g.radii) > 0)


def test_three_finger_constructions_reject_other_hands():
    hand = congruent_hand(4)
    with pytest.raises(ValueError, match="`hand` must have 3 fingers"):
        kj.spatial_boundary_labels(np.zeros((2, 3)), hand)
    with pytest.raises(ValueError, match="`hand` must have 3 fingers"):
        kj.s7_surface(hand)
    with pytest.raises(ValueError, match="`hand` must have 3 fingers"):
        kj.s7_mechanism(np.eye(3), hand)
    with pytest.raises(ValueError, match="`hand` must have 3 fingers"):
        kj.pair_surface_meridian(hand)
    with pytest.raises(ValueError, match="`centers` must have at least 2 rows"):
        kj.SpatialHand(np.zeros((1, 3)), np.ones(1), np.zeros((1, 3)))
    with pytest.raises(ValueError, match=r"`radii` must have shape \(4,\), got \(2, 3\)"):
        kj.SpatialHand(np.zeros((4, 3)), np.ones((2, 3)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"`contacts` must have shape \(4, 3\)"):
        kj.SpatialHand(np.zeros((4, 3)), np.ones(4), np.zeros((3, 3)))
