"""`spatial_workspace_sample` (issue 17, item 5): batched sampling of spatial hand configurations.

Checked: every valid sample is in W (`spatial_workspace_margin >= -1e-9`), its contacts are in
their balls (NumPy, directly) and its rotation is proper orthonormal; the samples cover W (every
voxel of a 12^3 grid over the hand's box whose center is well inside W, margin >= DELTA, holds a
sample); jit and vmap over keys. Kept fast: one sampler compilation of N rows and one margin
compilation of GRID^3 points, shared by the tests (module-level caches).
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import kerrjax as kj
from kerrjax._workspace.hand import outer_box

# The symmetric three-finger hand of Figs. 11-12 (as in test_workspace_spatial.py) and an
# asymmetric one (no symmetry to hide a missed region).
ANG = np.arange(3) * 2 * np.pi / 3
HANDS = {
    "symmetric": kj.SpatialHand(
        np.stack([1.5 * np.cos(ANG), 1.5 * np.sin(ANG), 0 * ANG], 1),
        np.ones(3),
        np.stack([np.cos(ANG), np.sin(ANG), 0 * ANG], 1),
    ),
    "asymmetric": kj.SpatialHand(
        np.array([[1.5, 0.1, -0.1], [-0.7, 1.3, 0.2], [-0.8, -1.2, 0.1]]),
        np.array([1.0, 1.1, 0.9]),
        np.array([[0.9, 0.1, 0.1], [-0.5, 0.8, -0.1], [-0.4, -0.8, 0.2]]),
    ),
}
N = 20_000  # samples per hand
GRID = 12  # voxels per axis (GRID^3 = 1728 voxel centers: also the margin's batch of samples)
DELTA = 0.1  # "well inside W": 10 % of the radii (at 0.1 the emptiest voxel holds >= 8 samples)

_sample = jax.jit(kj.spatial_workspace_sample, static_argnames=("n", "tries"))


@functools.cache
def samples(name):
    s = _sample(jax.random.key(0), n=N, hand=HANDS[name])
    return jax.tree.map(np.asarray, s)


@functools.cache
def voxel_margins(name):
    """(edges, margin at the GRID^3 voxel centers) over the hand's box."""
    lo, hi = outer_box(HANDS[name])
    edges = [np.linspace(lo[i], hi[i], GRID + 1) for i in range(3)]
    mids = [0.5 * (e[1:] + e[:-1]) for e in edges]
    centers = np.stack(np.meshgrid(*mids, indexing="ij"), -1).reshape(-1, 3)
    return edges, np.asarray(kj.spatial_workspace_margin(centers, HANDS[name]))


def voxel_counts(edges, q):
    idx = tuple(np.clip(np.searchsorted(edges[i], q[:, i]) - 1, 0, GRID - 1) for i in range(3))
    counts = np.zeros((GRID,) * 3, int)
    np.add.at(counts, idx, 1)
    return counts.reshape(-1)


@pytest.mark.parametrize("name", list(HANDS))
def test_samples_are_feasible_configurations(name):
    hand, s = HANDS[name], samples(name)
    assert s.q.shape == (N, 3) and s.R.shape == (N, 3, 3) and s.contacts.shape == (N, 3, 3)
    assert s.valid.shape == (N,) and s.valid.dtype == bool
    assert s.valid.mean() > 0.999  # one attempt succeeds 23-29 % of the time; 64 tries
    q, R, c = s.q[s.valid], s.R[s.valid], s.contacts[s.valid]
    # R proper orthonormal
    eye = np.einsum("nba,nbc->nac", R, R)
    assert np.abs(eye - np.eye(3)).max() < 1e-12
    assert np.abs(np.linalg.det(R) - 1).max() < 1e-12
    # contacts: R (c_i - q_obj) + q, each inside its ball (NumPy, directly)
    u = np.asarray(hand.contacts - hand.q)
    np.testing.assert_allclose(c, q[:, None, :] + np.einsum("nab,kb->nka", R, u), atol=1e-12)
    dist = np.linalg.norm(c - np.asarray(hand.centers), axis=-1)
    assert (dist <= np.asarray(hand.radii) + 1e-12).all()
    # in W: the margin (a lower bound of the true one) of GRID^3 of them (the grid's batch size)
    m = np.asarray(kj.spatial_workspace_margin(q[: GRID**3], hand))
    assert m.min() >= -1e-9
    # invalid rows are zeros and identities
    assert (s.q[~s.valid] == 0).all() and (s.R[~s.valid] == np.eye(3)).all()


@pytest.mark.parametrize("name", list(HANDS))
def test_samples_cover_the_workspace(name):
    edges, margin = voxel_margins(name)
    s = samples(name)
    counts = voxel_counts(edges, s.q[s.valid])
    deep = margin >= DELTA
    assert deep.sum() > 100  # (122 and 128 voxels)
    empty = np.flatnonzero(deep & (counts == 0))
    assert empty.size == 0, f"{empty.size} voxels well inside W hold no sample"
    # no sample in a voxel whose center is far outside W (a voxel is < 0.35 across)
    assert counts[margin < -0.5].sum() == 0
    # the check has teeth: dropping the samples of one half-box empties voxels well inside W
    q = s.q[s.valid]
    half = q[q[:, 2] < 0.0]
    assert (deep & (voxel_counts(edges, half) == 0)).sum() > 10


def test_jit_and_vmap_over_keys():
    hand = HANDS["asymmetric"]
    keys = jax.random.split(jax.random.key(1), 3)

    @jax.jit
    def batch(keys, hand):
        return jax.vmap(lambda k: kj.spatial_workspace_sample(k, 64, hand, tries=8))(keys)

    out = batch(keys, hand)
    assert out.q.shape == (3, 64, 3) and out.contacts.shape == (3, 64, 3, 3)
    one = kj.spatial_workspace_sample(keys[1], 64, hand, tries=8)
    np.testing.assert_allclose(out.q[1], one.q, rtol=0, atol=1e-12)
    assert (np.asarray(out.valid[1]) == np.asarray(one.valid)).all()
    assert not np.allclose(out.q[0], out.q[1])  # different keys, different samples
    # a legacy uint32 key works too, and the same key gives the same samples
    legacy = kj.spatial_workspace_sample(jax.random.PRNGKey(3), 64, hand, tries=8)
    again = kj.spatial_workspace_sample(jax.random.PRNGKey(3), 64, hand, tries=8)
    assert (np.asarray(legacy.q) == np.asarray(again.q)).all()


def test_two_and_four_fingers_and_scale():
    # two fingers (no arc), four fingers (one by rejection), and a hand scaled by 2^-40
    c4 = np.array([[1.2, 0, 0], [-0.6, 1.0, 0], [-0.6, -1.0, 0], [0, 0, 1.2]])
    u4 = np.array([[0.8, 0, 0], [-0.4, 0.7, 0], [-0.4, -0.7, 0], [0, 0, 0.8]])
    hands = [
        kj.SpatialHand(c4[:2], np.array([1.0, 0.7]), u4[:2]),
        kj.SpatialHand(c4, np.array([1.0, 0.9, 1.1, 1.0]), u4),
    ]
    for hand in hands:
        s = kj.spatial_workspace_sample(jax.random.key(2), 256, hand, tries=16)
        v = np.asarray(s.valid)
        assert v.mean() > 0.5
        c = np.asarray(s.contacts)[v]
        dist = np.linalg.norm(c - np.asarray(hand.centers), axis=-1)
        assert (dist <= np.asarray(hand.radii) + 1e-12).all()
        # the smallest ball's contact is drawn in it: its distance is spread over the ball
        j = int(np.argmin(np.asarray(hand.radii)))
        assert dist[:, j].max() > 0.8 * float(hand.radii[j])
    k = 2.0**-40
    hand = hands[1]
    small = kj.SpatialHand(hand.centers * k, hand.radii * k, hand.contacts * k)
    s, ss = (
        kj.spatial_workspace_sample(jax.random.key(2), 256, h, tries=16) for h in (hand, small)
    )
    assert (np.asarray(s.valid) == np.asarray(ss.valid)).all()
    np.testing.assert_array_equal(np.asarray(ss.q), np.asarray(s.q) * k)


def test_zero_radius_and_gradient():
    # a zero radius: contact a sits at its center; never NaN
    hand = kj.SpatialHand(
        HANDS["symmetric"].centers, jnp.array([0.0, 1.0, 1.0]), HANDS["symmetric"].contacts
    )
    s = kj.spatial_workspace_sample(jax.random.key(4), 64, hand, tries=8)
    assert np.isfinite(np.asarray(s.q)).all()
    v = np.asarray(s.valid)
    assert v.any()
    c0 = np.asarray(s.contacts)[v, 0]
    np.testing.assert_allclose(
        c0, np.broadcast_to(np.asarray(hand.centers[0]), c0.shape), atol=1e-12
    )

    # differentiable in the hand (reparametrized draws): finite, nonzero gradients
    def mean_q(radii):
        h = kj.SpatialHand(HANDS["symmetric"].centers, radii, HANDS["symmetric"].contacts)
        out = kj.spatial_workspace_sample(jax.random.key(5), 16, h, tries=4)
        return jnp.sum(jnp.where(out.valid[:, None], out.q, 0.0))

    g = jax.grad(mean_q)(jnp.ones(3))
    assert np.isfinite(np.asarray(g)).all() and np.abs(np.asarray(g)).max() > 0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(n=0), "`n`"),
        (dict(tries=0), "`tries`"),
        (dict(key=jnp.zeros(3, jnp.uint32)), "`key`"),
        (dict(key=jax.random.split(jax.random.key(0), 2)), "`key`"),
    ],
)
def test_bad_inputs(kwargs, match):
    args = dict(key=jax.random.key(0), n=4, hand=HANDS["symmetric"], tries=2) | kwargs
    with pytest.raises((ValueError, TypeError), match=rf"{match}|parameter '{match[1:-1]}'"):
        kj.spatial_workspace_sample(args.pop("key"), args.pop("n"), args.pop("hand"), **args)
