"""Beyond the paper: the orientation workspace and the dexterous workspace.

The paper's discussion (section 4, "hand workspaces") leaves open the range of orientations at
each point of the total workspace, and suggests "the minimum range of orientations possible
about any axis" and workspaces "for which a minimum range of orientations is possible at all
points". Planar: the feasible object angles at p form the overlap of two arcs, whose length is
exact (``planar_orientation_range``). Spatial: the feasible fraction of SO(3) (Haar measure,
quasi-Monte Carlo over a super-Fibonacci rotation set) and the smallest range about any axis,
measured along the rotations ``exp(t a) R*`` through the most central orientation R* (the
margin maximizer) for a set of axes a.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.rotations import rotation_grid
from .._core.rotations import so3_exp as exp
from .._core.safe_math import safe_norm
from .._core.types import Array, ArrayLike, Float
from .._core.validation import check_points
from .extract import contour_region, grid_axes, planar_margin_grid
from .planar import _batched, _overlap_one, bounding_box, prepare_hand
from .results import WorkspaceResults
from .spatial import _optimize, _Opts, _seed_cache

__all__ = [
    "DexterousWorkspace",
    "planar_dexterous_workspace",
    "spatial_orientation_range",
    "SpatialDexterousWorkspace",
    "spatial_dexterous_workspace",
]


class DexterousWorkspace(eqx.Module):
    """Planar dexterous workspace: the points where the feasible range of object angles is at
    least ``min_range``.

    Fields: area [length^2], perimeter [length], boundary (list of (m, 2) polylines), x, y, and
    ``orientation_range`` (ny, nx) the exact feasible measure of object angles [rad] on the grid,
    ``min_range`` [rad], result.
    """

    area: float
    perimeter: float
    boundary: list
    x: np.ndarray
    y: np.ndarray
    orientation_range: np.ndarray
    min_range: float
    result: WorkspaceResults


def planar_dexterous_workspace(
    centers: Float[ArrayLike, "2 2"],
    radii: Float[ArrayLike, "2"],
    contacts: Float[ArrayLike, "2 2"],
    q: Float[ArrayLike, "2"] | None = None,
    *,
    min_range: float = 0.0,
    resolution: int = 256,
    padding: int = 2,
) -> DexterousWorkspace:
    """The exact orientation-range map of a planar hand and its dexterous workspace.

    ``orientation_range`` is the measure [rad] of the object angles that keep both contacts in
    their disks with q at each grid point (the arc-overlap length, exact). The dexterous
    workspace is its superlevel set at ``min_range`` [rad] (``min_range = 0`` gives the total
    workspace), extracted with marching squares as for ``planar_workspace``.

    Not jittable: the boundary polylines are data dependent. The jittable core is
    :func:`planar_orientation_range` (exact, differentiable where the range is positive).
    """
    centers, radii, u = prepare_hand(centers, radii, contacts, q)
    box = bounding_box(centers, radii, u)
    if box is None:
        z = np.zeros(0)
        return DexterousWorkspace(
            0.0, 0.0, [], z, z, np.zeros((0, 0)), min_range, WorkspaceResults.empty
        )
    (x, y), _ = grid_axes(box[0], box[1], resolution, padding)
    grid = jnp.stack(jnp.meshgrid(jnp.asarray(x), jnp.asarray(y), indexing="xy"), -1)
    rng = np.asarray(_batched(_overlap_one, grid, centers, radii, u))
    if min_range > 0:
        polys, area, perim, _ = contour_region(rng - min_range, x, y)
    else:
        # The range grows like a square root from the boundary of W: contour the margin instead.
        polys, area, perim, _ = contour_region(planar_margin_grid(x, y, centers, radii, u), x, y)
    result = WorkspaceResults.successful if polys else WorkspaceResults.empty
    return DexterousWorkspace(area, perim, polys, x, y, rng, float(min_range), result)


def _axes(n):
    """n near-uniform unit vectors on the upper half sphere (an axis and its negative give the
    same range)."""
    k = np.arange(n) + 0.5
    zc = 1 - k / n  # in (0, 1)
    phi = np.pi * (1 + 5**0.5) * k
    s = np.sqrt(1 - zc**2)
    return np.stack([s * np.cos(phi), s * np.sin(phi), zc], 1)


@functools.cache
def _orient_fn(n_rot, n_axes, n_angles, opts):
    rots = rotation_grid(n_rot)
    axes = _axes(n_axes)
    ts = np.linspace(0, np.pi, n_angles + 1)[1:]

    def one(p, centers, radii, u):
        dt = radii.dtype
        Rs = jnp.asarray(rots, dt)
        f = radii - safe_norm(p - centers + jnp.einsum("kab,ib->kia", Rs, u))
        frac = jnp.mean(jnp.all(f >= 0, -1))
        m, Rstar = _optimize(p, centers, radii, u, _seed_cache(opts.n_seeds, dt), opts)
        # Feasibility along exp(t a) R* for t in (0, pi] and (-pi, 0).
        w = jnp.asarray(axes, dt)[:, None, :] * jnp.asarray(ts, dt)[None, :, None]
        Rt = exp(jnp.concatenate([w, -w], 1)) @ Rstar  # (n_axes, 2 n_angles, 3, 3)
        v = jnp.einsum("...ab,ib->...ia", Rt, u)
        ok = jnp.all(radii - safe_norm(p - centers + v) >= 0, -1)  # (n_axes, 2 n_angles)
        okp, okm = ok[:, :n_angles], ok[:, n_angles:]
        # First infeasible step on each side; the whole half turn if none.
        step = np.pi / n_angles
        first_p = jnp.where(jnp.all(okp, 1), n_angles, jnp.argmin(okp, 1))
        first_m = jnp.where(jnp.all(okm, 1), n_angles, jnp.argmin(okm, 1))
        rng = (first_p + first_m) * step
        full = jnp.all(okp, 1) & jnp.all(okm, 1)
        rng = jnp.where(full, 2 * np.pi, rng)
        min_rng = jnp.where(m >= 0, jnp.min(rng), 0.0)
        return frac, min_rng, m

    return jax.jit(jax.vmap(one, in_axes=(0, None, None, None)))


def spatial_orientation_range(
    points: Float[ArrayLike, "... 3"],
    centers: Float[ArrayLike, "3 3"],
    radii: Float[ArrayLike, "3"],
    contacts: Float[ArrayLike, "3 3"],
    q: Float[ArrayLike, "3"] | None = None,
    *,
    n_rotations: int = 4096,
    n_axes: int = 48,
    n_angles: int = 90,
) -> tuple[Float[Array, "..."], Float[Array, "..."], Float[Array, "..."]]:
    """Orientation workspace of a spatial three-finger hand at palm points p.

    Returns ``(fraction, min_range, margin)``:
        fraction: feasible fraction of SO(3) (Haar measure) with q at p, estimated on
            ``n_rotations`` super-Fibonacci rotations (quasi-Monte Carlo; error ~1/n).
        min_range: the smallest range [rad] of rotation about any of ``n_axes`` axes through the
            most central orientation R* (the maximizer of the margin): for each axis a the
            length of the interval of t around 0 with exp(t a) R* feasible, resolved to
            pi/``n_angles``, capped at 2 pi; 0 outside the workspace.
        margin: the workspace margin at p [length].
    The dexterous workspace for a required range is ``min_range >= required``. Jitted and
    vmapped over points; the outputs are piecewise constant (not for gradients).
    """
    points = check_points("points", points, 3)
    centers, radii, u = prepare_hand(centers, radii, contacts, q, n_fingers=3, dim=3)
    fn = _orient_fn(n_rotations, n_axes, n_angles, _Opts())
    flat = points.reshape(-1, 3).astype(radii.dtype)
    frac, rng, m = fn(flat, centers, radii, u)
    shp = points.shape[:-1]
    return frac.reshape(shp), rng.reshape(shp), m.reshape(shp)


class SpatialDexterousWorkspace(eqx.Module):
    """Orientation maps of a spatial hand on the grid of its workspace.

    Fields: x, y, z grid axes [length]; member (nx, ny, nz) bool (in W); fraction and
    min_range grids (feasible SO(3) fraction, smallest range about any axis [rad], 0 outside
    W); volume: voxel volume of W [length^3]; dexterous_volume: voxel volume of
    ``min_range >= required`` [length^3]; required [rad]; result.
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    member: np.ndarray
    fraction: np.ndarray
    min_range: np.ndarray
    volume: float
    dexterous_volume: float
    required: float
    result: WorkspaceResults


def spatial_dexterous_workspace(
    centers: Float[ArrayLike, "3 3"],
    radii: Float[ArrayLike, "3"],
    contacts: Float[ArrayLike, "3 3"],
    q: Float[ArrayLike, "3"] | None = None,
    *,
    required: float = 0.0,
    resolution: int = 24,
    n_rotations: int = 4096,
    n_axes: int = 48,
    n_angles: int = 90,
    chunk: int = 2048,
) -> SpatialDexterousWorkspace:
    """The dexterous workspace of a spatial hand: grid points of W (``spatial_workspace`` at
    ``resolution``) where the smallest range of rotation about any axis is at least
    ``required`` [rad], with the feasible SO(3) fraction and range maps (see
    :func:`spatial_orientation_range`). Volumes are voxel counts times the cell volume (the
    range is piecewise constant, so no iso-surface is fitted). Points are processed in chunks of
    ``chunk``.

    Not jittable: it first extracts W with :func:`spatial_workspace` (data-dependent grid box
    and point set). The jittable core is :func:`spatial_orientation_range`."""
    from .spatial import spatial_workspace

    W = spatial_workspace(centers, radii, contacts, q, resolution=resolution)
    shape = W.member.shape
    frac = np.zeros(shape)
    rng = np.zeros(shape)
    if W.result == WorkspaceResults.empty:
        return SpatialDexterousWorkspace(
            W.x, W.y, W.z, W.member, frac, rng, 0.0, 0.0, float(required), WorkspaceResults.empty
        )
    centers_, radii_, u = prepare_hand(centers, radii, contacts, q, n_fingers=3, dim=3)
    fn = _orient_fn(n_rotations, n_axes, n_angles, _Opts())
    idx = np.flatnonzero(W.member.ravel())
    ii, jj, kk = np.unravel_index(idx, shape)
    pts = np.stack([W.x[ii], W.y[jj], W.z[kk]], -1)
    f_out = np.empty(len(idx))
    r_out = np.empty(len(idx))
    for s in range(0, len(idx), chunk):
        blk = pts[s : s + chunk]
        pad = np.concatenate([blk, np.repeat(blk[:1], chunk - len(blk), 0)])
        f, r, _ = fn(jnp.asarray(pad, radii_.dtype), centers_, radii_, u)
        f_out[s : s + len(blk)] = np.asarray(f)[: len(blk)]
        r_out[s : s + len(blk)] = np.asarray(r)[: len(blk)]
    frac.ravel()[idx] = f_out
    rng.ravel()[idx] = r_out
    h = W.x[1] - W.x[0]
    vol = float(W.member.sum() * h**3)
    dex = float(np.sum(W.member & (rng >= required)) * h**3)
    return SpatialDexterousWorkspace(
        W.x, W.y, W.z, W.member, frac, rng, vol, dex, float(required), WorkspaceResults.successful
    )
