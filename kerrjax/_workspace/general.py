"""Planar hands whose fingertip workspaces are not disks (beyond the paper's special case).

The paper (section 4) expects numerical methods for "actual hands with irregularly shaped
workspaces". Here every fingertip workspace V_i is given by a margin function ``m_i(x)`` (>= 0
inside, roughly a signed distance [length]); q is in W iff

    M(p) = max_phi min_i m_i(p + R(phi) u_i) >= 0,

decided by dense sampling of the object angle phi (vectorized), then the same marching-squares
extraction as for circular fingertip workspaces. Sampling phi underestimates M (by at most the
Lipschitz constant times |u_i| times half the angle step), so the workspace is approached from
inside.
"""

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .._core.safe_math import safe_norm
from .._core.types import Array, ArrayLike, Float
from .._core.validation import check_points, check_shape
from .extract import PlanarWorkspace, general_workspace_grid
from .results import WorkspaceResults

__all__ = [
    "disk_margin",
    "two_link_finger",
    "general_planar_margin",
    "general_planar_workspace",
    "general_planar_sample",
]


def disk_margin(center: Float[ArrayLike, "2"], radius: Float[ArrayLike, ""]) -> Callable:
    """Margin of a circular fingertip workspace: ``x -> radius - |x - center|`` [length]."""
    center = check_shape("center", center, (2,))

    def m(x):
        return radius - safe_norm(x - center)

    return m


def _wrap(a):
    return jnp.arctan2(jnp.sin(a), jnp.cos(a))


def two_link_finger(
    base: Float[ArrayLike, "2"],
    lengths: Float[ArrayLike, "2"],
    limits1: Float[ArrayLike, "2"],
    limits2: Float[ArrayLike, "2"],
) -> tuple[Callable, Callable]:
    """A planar 2R finger with joint limits: its fingertip-workspace margin and its kinematics.

    Arguments:
        base: (2,) position of the first joint [length].
        lengths: (2,) link lengths l1, l2 [length] (l1 != l2 keeps the reach an annulus).
        limits1, limits2: (2,) lower and upper joint limits [rad] (theta2 relative to link 1),
            each range shorter than 2 pi.

    Returns:
        ``(margin, fk)``: ``margin(x)`` is >= 0 iff the fingertip can reach x. It is the larger,
        over the two elbow branches of the inverse kinematics, of the smallest of the reach
        margins and the joint-limit margins, each scaled to a length (lever arms), so near the
        boundary it behaves like a signed distance. ``fk(theta (2,)) -> (2,)`` is the forward
        kinematics, whose sampled image is the reachable set (checked in the tests).
    """
    base = check_shape("base", base, (2,))
    lengths = check_shape("lengths", lengths, (2,))
    lim1 = check_shape("limits1", limits1, (2,))
    lim2 = check_shape("limits2", limits2, (2,))
    l1, l2 = lengths[0], lengths[1]

    def fk(theta):
        a1 = theta[0]
        a2 = theta[0] + theta[1]
        return base + jnp.stack(
            [l1 * jnp.cos(a1) + l2 * jnp.cos(a2), l1 * jnp.sin(a1) + l2 * jnp.sin(a2)]
        )

    def joint_margin(t, lim):
        mid = 0.5 * (lim[0] + lim[1])
        half = 0.5 * (lim[1] - lim[0])
        return half - jnp.abs(_wrap(t - mid))

    def margin(x):
        rel = x - base
        rho = safe_norm(rel)
        reach = jnp.minimum(rho - jnp.abs(l1 - l2), l1 + l2 - rho)
        c2 = jnp.clip((rho**2 - l1**2 - l2**2) / (2 * l1 * l2), -1.0, 1.0)
        inner = jnp.abs(c2) < 1
        t2abs = jnp.where(
            inner, jnp.arccos(jnp.where(inner, c2, 0.0)), jnp.where(c2 > 0, 0.0, jnp.pi)
        )
        best = -jnp.inf
        for s in (1.0, -1.0):
            t2 = s * t2abs
            t1 = jnp.arctan2(rel[1], rel[0]) - jnp.arctan2(l2 * jnp.sin(t2), l1 + l2 * jnp.cos(t2))
            mj = jnp.minimum(
                rho * joint_margin(t1, lim1), jnp.minimum(l1, l2) * joint_margin(t2, lim2)
            )
            best = jnp.maximum(best, jnp.minimum(reach, mj))
        return best

    return margin, fk


def _rot(phi):
    c, s = jnp.cos(phi), jnp.sin(phi)
    return jnp.stack([jnp.stack([c, -s]), jnp.stack([s, c])])


def general_planar_margin(
    points: Float[ArrayLike, "... 2"],
    finger_margins: Sequence[Callable],
    contacts: Float[ArrayLike, "n 2"],
    q: Float[ArrayLike, "2"] | None = None,
    *,
    n_angles: int = 720,
) -> Float[Array, "..."]:
    """``max_phi min_i m_i(p + R(phi) u_i)`` over ``n_angles`` object angles, at each point.

    Arguments:
        points: (..., 2) palm positions of q [length].
        finger_margins: one margin function per finger, ``m_i(x (2,)) -> ()`` (>= 0 inside).
        contacts: (n, 2) contact points in the object frame [length], n = len(finger_margins).
        q: (2,) tracked object point [length]; default the center of the contacts.
        n_angles: samples of the object angle in [0, 2 pi) (static).

    Returns:
        (...) margins; >= 0 means in the workspace (up to the angle sampling, which can only miss
        feasible poses, never invent them). Jittable, vmappable, differentiable a.e.
    """
    points = check_points("points", points, 2)
    n = len(finger_margins)
    contacts = check_shape("contacts", contacts, (n, 2))
    if q is None:
        q = jnp.mean(contacts, 0)
    q = check_shape("q", q, (2,))
    u = contacts - q
    phis = jnp.linspace(0, 2 * jnp.pi, n_angles, endpoint=False)
    rots = jax.vmap(_rot)(phis)  # (K, 2, 2)
    ru = jnp.einsum("kab,ib->kia", rots, u)  # (K, n, 2)

    def one(p):
        vals = jnp.stack([jax.vmap(finger_margins[i])(p + ru[:, i]) for i in range(n)], -1)
        return jnp.max(jnp.min(vals, -1))

    flat = points.reshape(-1, 2)
    return jax.vmap(one)(flat).reshape(points.shape[:-1])


def general_planar_workspace(
    finger_margins: Sequence[Callable],
    contacts: Float[ArrayLike, "n 2"],
    q: Float[ArrayLike, "2"] | None = None,
    *,
    box: tuple[Float[ArrayLike, "2"], Float[ArrayLike, "2"]],
    resolution: int = 256,
    padding: int = 2,
    n_angles: int = 720,
) -> PlanarWorkspace:
    """Workspace of a planar hand with arbitrary fingertip workspaces, on a grid over ``box``
    = (lo (2,), hi (2,)) [length] that must contain W; same extraction as
    ``planar_workspace`` (``grashof`` and ``analytic`` are None).

    Not jittable: the boundary polylines have a data-dependent number and length (marching
    squares runs in numpy). The jittable, differentiable core is
    :func:`general_planar_margin` (jit, vmap and grad are tested)."""
    fn = jax.jit(lambda g: general_planar_margin(g, finger_margins, contacts, q, n_angles=n_angles))

    def field_fn(grid):
        flat = np.asarray(grid).reshape(-1, 2)
        size = 4096
        out = np.empty(len(flat))
        for s in range(0, len(flat), size):
            blk = flat[s : s + size]
            pad = np.concatenate([blk, np.repeat(blk[:1], size - len(blk), 0)])
            out[s : s + len(blk)] = np.asarray(fn(jnp.asarray(pad)))[: len(blk)]
        return out.reshape(np.shape(grid)[:-1])

    x, y, field, polys, area, perim, closed = general_workspace_grid(
        field_fn, box[0], box[1], resolution, padding
    )
    result = (
        WorkspaceResults.empty
        if not polys
        else WorkspaceResults.successful
        if closed
        else WorkspaceResults.open_boundary
    )
    return PlanarWorkspace(area, perim, polys, x, y, field, None, None, None, result)


def general_planar_sample(
    key,
    n: int,
    sample_first: Callable,
    finger_margins: Sequence[Callable],
    contacts: Float[ArrayLike, "m 2"],
    q: Float[ArrayLike, "2"] | None = None,
) -> tuple[Float[Array, "n 2"], Float[Array, " n"], Float[Array, " n"]]:
    """Sample hand configurations for arbitrary fingertip workspaces and map them to q.

    Contact 1 is drawn by ``sample_first(key, n) -> (n, 2)`` (points of V_1, e.g. the forward
    kinematics of uniformly drawn joint angles, or uniform in a disk), the object angle uniformly;
    a configuration is valid when every other contact is inside its workspace
    (``finger_margins[i](c_i) >= 0`` for i >= 1; ``finger_margins[0]`` is not used).

    Returns ``(points, angles, valid)``: (n, 2) palm positions of q, (n,) object angles [rad] and
    the (n,) validity mask. Jittable with static ``n`` and static callables.
    """
    m = len(finger_margins)
    contacts = check_shape("contacts", contacts, (m, 2))
    if q is None:
        q = jnp.mean(contacts, 0)
    q = check_shape("q", q, (2,))
    u = contacts - q
    k1, k2 = jax.random.split(key)
    c1 = sample_first(k1, n)
    phi = jax.random.uniform(k2, (n,), c1.dtype, 0.0, 2 * jnp.pi)
    rots = jax.vmap(_rot)(phi)
    pts = c1 - jnp.einsum("nab,b->na", rots, u[0])
    valid = jnp.ones(n, bool)
    for i in range(1, m):
        ci = pts + jnp.einsum("nab,b->na", rots, u[i])
        valid = valid & (jax.vmap(finger_margins[i])(ci) >= 0)
    return pts, phi, valid


def disk_sampler(center: Float[ArrayLike, "2"], radius: float) -> Callable:
    """``(key, n) -> (n, 2)`` points uniform in a disk (for :func:`general_planar_sample`)."""

    def sample(key, n):
        k1, k2 = jax.random.split(key)
        rad = radius * jnp.sqrt(jax.random.uniform(k1, (n,)))
        ang = 2 * jnp.pi * jax.random.uniform(k2, (n,))
        return jnp.asarray(center) + rad[:, None] * jnp.stack([jnp.cos(ang), jnp.sin(ang)], -1)

    return sample


def fk_sampler(fk: Callable, limits1, limits2) -> Callable:
    """``(key, n) -> (n, 2)`` fingertip points from uniformly drawn joint angles within the
    limits (the reachable set by sampling the forward kinematics)."""
    lo = jnp.array([limits1[0], limits2[0]])
    hi = jnp.array([limits1[1], limits2[1]])

    def sample(key, n):
        th = lo + (hi - lo) * jax.random.uniform(key, (n, 2))
        return jax.vmap(fk)(th)

    return sample
