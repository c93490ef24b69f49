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

from .._core.safe_math import pow2_scale, safe_norm
from .._core.types import Array, ArrayLike, Bool, Float, PRNGKeyArray
from .._core.validation import (
    check_box,
    check_finite,
    check_integer,
    check_nonnegative,
    check_points,
    check_positive,
    check_range,
    check_shape,
)
from .extract import PlanarWorkspace, general_workspace_grid
from .planar import safe_arccos
from .results import workspace_result

__all__ = [
    "disk_margin",
    "two_link_finger",
    "general_planar_margin",
    "general_planar_workspace",
    "general_planar_sample",
]


def disk_margin(center: Float[ArrayLike, "2"], radius: Float[ArrayLike, ""]) -> Callable:
    """The margin of a circular fingertip workspace, for `general_planar_margin`.

    **Arguments:**

    - `center`: the center of the disk, shape `(2,)` [length].
    - `radius`: its radius, a scalar [length].

    **Returns:**

    The function `x -> radius - |x - center|` [length] of a point `x` of shape `(2,)`. The norm
    is taken in units of a power of two near the radius (exact), so the margin scales with the
    disk for radii in `[1e-300, 1e300]`; points more than ~1e150 radii from the disk get
    `-inf` (see docs/design/working-range.md).

    **Raises:**

    `ValueError` if `center` is not of shape `(2,)`, or a concrete `radius` is not finite and
    `>= 0` (a traced one is taken as given).
    """
    center = check_shape("center", center, (2,))
    check_nonnegative("radius", check_shape("radius", radius, ()))
    # (a fixed unit rather than `scaled_norm`'s per-call one: this runs n_angles times a point)
    unit = pow2_scale(radius)

    def m(x):
        return radius - unit * safe_norm((x - center) / unit)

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

    Beyond the paper's circular fingertip workspaces (its section 4 asks for "actual hands with
    irregularly shaped workspaces").

    **Arguments:**

    - `base`: the position of the first joint, shape `(2,)` [length].
    - `lengths`: the link lengths `l1, l2`, shape `(2,)` [length] (`l1 != l2` keeps the reach
        an annulus).
    - `limits1`, `limits2`: the lower and upper joint limits, shape `(2,)` each [rad]
        (`theta2` relative to link 1), each range shorter than `2 pi`.

    **Returns:**

    `(margin, fk)`: `margin(x)` is `>= 0` iff the fingertip can reach `x`. It is the larger,
    over the two elbow branches of the inverse kinematics, of the smallest of the reach margins
    and the joint-limit margins, each scaled to a length (lever arms), so near the boundary it
    behaves like a signed distance [length]. `fk(theta)` maps joint angles `(2,)` to the
    fingertip position `(2,)`; its sampled image is the reachable set (checked in the tests).
    The margin is computed in the finger's own length unit (a power of two near its longer
    link; exact), so it scales with the finger for lengths in `[1e-300, 1e300]`; points more
    than ~1e150 link lengths away get `-inf` (see docs/design/working-range.md).

    **Raises:**

    `ValueError` if an argument is not of shape `(2,)`, or, for concrete values, if a link
    length is not finite and `> 0`, or a joint range `limits[1] - limits[0]` is not in
    `[0, 2 pi)` (lower above upper, or a full turn; traced values are taken as given).
    """
    base = check_shape("base", base, (2,))
    lengths = check_positive("lengths", check_shape("lengths", lengths, (2,)))
    lim1 = check_shape("limits1", limits1, (2,))
    lim2 = check_shape("limits2", limits2, (2,))
    for name, lim in (("limits1", lim1), ("limits2", lim2)):
        check_range(f"{name}[1] - {name}[0]", lim[1] - lim[0], 0.0, 2 * np.pi, hi_open=True)
    l1, l2 = lengths[0], lengths[1]
    # The elbow cosine squares lengths: take them in units of a power of two near the longer
    # link (exact, so ordinary fingers give the same bits), lest they overflow or underflow.
    unit = pow2_scale(lengths)
    n1, n2 = l1 / unit, l2 / unit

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
        rn = safe_norm(rel / unit)
        rho = unit * rn
        reach = jnp.minimum(rho - jnp.abs(l1 - l2), l1 + l2 - rho)
        t2abs = safe_arccos((rn**2 - n1**2 - n2**2) / (2 * n1 * n2))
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


def _offsets(contacts, q, n: int):
    """`u_i = c_i - q`, shape `(n, 2)`, after the shape checks of `contacts` and `q`."""
    contacts = check_shape("contacts", contacts, (n, 2))
    q = jnp.mean(contacts, 0) if q is None else check_shape("q", q, (2,))
    return contacts - q


def _rot(phi):
    c, s = jnp.cos(phi), jnp.sin(phi)
    return jnp.stack([jnp.stack([c, -s]), jnp.stack([s, c])])


def general_planar_margin(
    points: Float[ArrayLike, "*batch 2"],
    finger_margins: Sequence[Callable],
    contacts: Float[ArrayLike, "n 2"],
    q: Float[ArrayLike, "2"] | None = None,
    *,
    n_angles: int = 720,
) -> Float[Array, "*batch"]:
    """The workspace margin `max_phi min_i m_i(p + R(phi) u_i)` of a planar hand with arbitrary
    fingertip workspaces, over `n_angles` object angles.

    Beyond the paper's disks (section 4 expects numerical methods for irregular workspaces);
    the disk case is `planar_workspace_margin`. Jittable, vmappable, differentiable a.e.

    **Arguments:**

    - `points`: palm positions `p` of `q`, shape `(..., 2)` [length].
    - `finger_margins`: one margin function per finger, `m_i(x (2,)) -> ()`, `>= 0` inside
        (e.g. `disk_margin`, `two_link_finger`).
    - `contacts`: the contact points in the object frame, shape `(n, 2)` [length],
        `n = len(finger_margins)`.
    - `q`: the tracked object point, shape `(2,)` [length]; default the center of the
        contacts.
    - `n_angles`: samples of the object angle in `[0, 2 pi)` (static).

    **Returns:**

    The margins, shape `points.shape[:-1]`; `>= 0` means in the workspace, up to the angle
    sampling, which can only miss feasible poses, never invent them. Only the finger margins
    square lengths (this function adds and rotates them), so the working range is theirs:
    `disk_margin` and `two_link_finger` scale with the hand for lengths in `[1e-300, 1e300]`.

    **Raises:**

    `ValueError` if a shape is wrong, there are no finger margins, or `n_angles` is not an
    integer `>= 1`.
    """
    points = check_points("points", points, 2)
    n_angles = check_integer("n_angles", n_angles, 1)
    n = len(finger_margins)
    if n == 0:
        raise ValueError("`finger_margins` must hold at least one margin function, got none")
    u = _offsets(contacts, q, n)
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
    """The workspace of a planar hand with arbitrary fingertip workspaces, on a grid.

    The same extraction as `planar_workspace` (marching squares on the margin
    `general_planar_margin`). Not jittable: the boundary polylines have a data-dependent
    number and length. The jittable, differentiable core is `general_planar_margin`.

    **Arguments:**

    - `finger_margins`, `contacts`, `q`, `n_angles`: as for `general_planar_margin`.
    - `box`: `(lo, hi)`, shapes `(2,)`, a box that contains the workspace [length].
    - `resolution`: grid cells along the longer side of the box.
    - `padding`: extra cells on every side.

    **Returns:**

    A `PlanarWorkspace` whose `grashof`, `analytic` and `inner_circles` are `None`; `result`
    is `successful`, `empty` or `open_boundary`.

    **Raises:**

    `ValueError` if `box` is not a pair of shape-`(2,)` points with `lo < hi` entrywise (a box
    given high-to-low would give a negative area), if `resolution` or `padding` is not an
    integer `>= 1`, or as `general_planar_margin`.
    """
    if not (isinstance(box, tuple | list) and len(box) == 2):
        raise ValueError(f"`box` must be a pair (lo, hi) of points of shape (2,), got {box!r}")
    lo = check_shape("box[0] (lo)", box[0], (2,))
    hi = check_shape("box[1] (hi)", box[1], (2,))
    check_box("box[0] (lo)", lo, "box[1] (hi)", hi)
    resolution = check_integer("resolution", resolution, 1)
    padding = check_integer("padding", padding, 1)
    n_angles = check_integer("n_angles", n_angles, 1)
    if len(finger_margins) == 0:
        raise ValueError("`finger_margins` must hold at least one margin function, got none")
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
        field_fn, lo, hi, resolution, padding
    )
    result = workspace_result(bool(polys), closed)
    return PlanarWorkspace(area, perim, polys, x, y, field, None, None, None, result)


def general_planar_sample(
    key: PRNGKeyArray,
    n: int,
    sample_first: Callable,
    finger_margins: Sequence[Callable],
    contacts: Float[ArrayLike, "m 2"],
    q: Float[ArrayLike, "2"] | None = None,
) -> tuple[Float[Array, "n 2"], Float[Array, " n"], Bool[Array, " n"]]:
    """Sample hand configurations for arbitrary fingertip workspaces and map them to `q`.

    Contact 1 is drawn by `sample_first(key, n) -> (n, 2)` (points of `V_1`, e.g.
    `fk_sampler` or `disk_sampler`), the object angle uniformly; a configuration is valid when
    every other contact is inside its workspace (`finger_margins[i](c_i) >= 0` for `i >= 1`;
    `finger_margins[0]` is not used). Jittable with static `n` and static callables.

    **Arguments:**

    - `key`: a JAX PRNG key.
    - `n`: the number of samples (static).
    - `sample_first`: the sampler of contact 1.
    - `finger_margins`, `contacts`, `q`: as for `general_planar_margin`.

    **Returns:**

    `(points, angles, valid)`: the palm positions of `q`, shape `(n, 2)` [length], the object
    angles, shape `(n,)` [rad], and the validity mask, shape `(n,)`.

    **Raises:**

    `ValueError` if a shape is wrong, there are no finger margins, or `n` is not an integer
    `>= 1`.
    """
    n = check_integer("n", n, 1)
    if len(finger_margins) == 0:
        raise ValueError("`finger_margins` must hold at least one margin function, got none")
    u = _offsets(contacts, q, len(finger_margins))
    k1, k2 = jax.random.split(key)
    c1 = sample_first(k1, n)
    phi = jax.random.uniform(k2, (n,), c1.dtype, 0.0, 2 * jnp.pi)
    rots = jax.vmap(_rot)(phi)
    pts = c1 - jnp.einsum("nab,b->na", rots, u[0])
    valid = jnp.ones(n, bool)
    for i in range(1, len(finger_margins)):
        ci = pts + jnp.einsum("nab,b->na", rots, u[i])
        valid = valid & (jax.vmap(finger_margins[i])(ci) >= 0)
    return pts, phi, valid


def disk_sampler(center: Float[ArrayLike, "2"], radius: float) -> Callable:
    """A sampler `(key, n) -> (n, 2)` of points uniform in a disk of `radius` [length] about
    `center` `(2,)` [length], for `general_planar_sample`. `ValueError` if `center` is not of
    shape `(2,)` or a concrete `radius` is not finite and `>= 0`."""
    center = check_shape("center", center, (2,))
    check_nonnegative("radius", check_shape("radius", radius, ()))

    def sample(key, n):
        k1, k2 = jax.random.split(key)
        rad = radius * jnp.sqrt(jax.random.uniform(k1, (n,)))
        ang = 2 * jnp.pi * jax.random.uniform(k2, (n,))
        return jnp.asarray(center) + rad[:, None] * jnp.stack([jnp.cos(ang), jnp.sin(ang)], -1)

    return sample


def fk_sampler(
    fk: Callable, limits1: Float[ArrayLike, "2"], limits2: Float[ArrayLike, "2"]
) -> Callable:
    """A sampler `(key, n) -> (n, 2)` of fingertip points `fk(theta)` from joint angles drawn
    uniformly within the limits `(2,)` [rad] (the reachable set by sampling the forward
    kinematics), for `general_planar_sample`. `ValueError` if a limit is not of shape `(2,)`,
    or concrete limits are not finite with lower `<=` upper."""
    lim1 = check_shape("limits1", limits1, (2,))
    lim2 = check_shape("limits2", limits2, (2,))
    for name, lim in (("limits1", lim1), ("limits2", lim2)):
        check_finite(name, lim)
        check_box(f"{name}[0]", lim[0], f"{name}[1]", lim[1], strict=False)
    lo = jnp.stack([lim1[0], lim2[0]])
    hi = jnp.stack([lim1[1], lim2[1]])

    def sample(key, n):
        th = lo + (hi - lo) * jax.random.uniform(key, (n, 2))
        return jax.vmap(fk)(th)

    return sample
