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

from .._core.compile import fast_jit
from .._core.progress import ProgressLike, check_progress, eager, progress_bar
from .._core.rotations import rotation_grid
from .._core.rotations import so3_exp as exp
from .._core.safe_math import safe_norm
from .._core.sharding import local_mesh, sharded
from .._core.types import Array, ArrayLike, Float
from .._core.validation import check_integer, check_nonnegative
from .extract import contour_region, grid_axes, planar_margin_grid
from .hand import PlanarHand, SpatialHand, on_points, outer_box
from .planar import _batched, _overlap_one
from .results import WorkspaceResults, workspace_result
from .spatial import MarginOptimizer, _optimize, _seed_cache, _spatial_workspace

__all__ = [
    "DexterousWorkspace",
    "planar_dexterous_workspace",
    "spatial_orientation_range",
    "SpatialDexterousWorkspace",
    "spatial_dexterous_workspace",
]


class DexterousWorkspace(eqx.Module):
    """The planar dexterous workspace: the points where the feasible range of object angles is
    at least `min_range` (beyond the paper: its section 4 asks for it).

    **Fields:**

    - `area`: its area [length^2]; `perimeter`: the length of its boundary [length].
    - `boundary`: a list of closed `(m, 2)` polylines [length].
    - `x`, `y`: the grid axes [length].
    - `orientation_range`: the exact feasible measure of object angles on the grid, shape
        `(ny, nx)` [rad].
    - `min_range`: the required range [rad].
    - `result`: a `WorkspaceResults`: `successful` or `empty`.
    """

    area: float
    perimeter: float
    boundary: list[np.ndarray]
    x: np.ndarray
    y: np.ndarray
    orientation_range: np.ndarray
    min_range: float
    result: WorkspaceResults


def planar_dexterous_workspace(
    hand: PlanarHand,
    *,
    min_range: float = 0.0,
    resolution: int = 256,
    padding: int = 2,
) -> DexterousWorkspace:
    """The exact orientation-range map of a planar hand and its dexterous workspace.

    Beyond the paper (its section 4 asks for the range of orientations in the workspace).
    `orientation_range` is the measure of the object angles that keep both contacts in their
    disks with `q` at each grid point (the arc-overlap length of `planar_orientation_range`,
    exact). The dexterous workspace is its superlevel set at `min_range` (`min_range = 0`
    gives the total workspace), extracted with marching squares as for `planar_workspace`.
    Not jittable: the boundary polylines are data dependent. The jittable core is
    `planar_orientation_range` (exact, differentiable where the range is positive).

    **Arguments:**

    - `hand`: a `PlanarHand`.
    - `min_range`: the required range of object angles [rad].
    - `resolution`: grid cells along the longer side of the box.
    - `padding`: extra cells on every side.

    **Returns:**

    A `DexterousWorkspace`; `result` is `WorkspaceResults.empty` if no point has the range.

    **Raises:**

    `ValueError` if `min_range` is not finite and `>= 0`, or `resolution` or `padding` is not
    an integer `>= 1`.
    """
    check_nonnegative("min_range", min_range)
    resolution = check_integer("resolution", resolution, 1)
    padding = check_integer("padding", padding, 1)
    box = outer_box(hand)
    if box is None:
        z = np.zeros(0)
        return DexterousWorkspace(
            0.0, 0.0, [], z, z, np.zeros((0, 0)), min_range, workspace_result(False)
        )
    (x, y), _ = grid_axes(box[0], box[1], resolution, padding)
    grid = jnp.stack(jnp.meshgrid(jnp.asarray(x), jnp.asarray(y), indexing="xy"), -1)
    rng = np.asarray(_batched(_overlap_one, grid, hand.centers, hand.radii, hand.offsets))
    if min_range > 0:
        polys, area, perim, _ = contour_region(rng - min_range, x, y)
    else:
        # The range grows like a square root from the boundary of W: contour the margin instead.
        polys, area, perim, _ = contour_region(planar_margin_grid(x, y, hand), x, y)
    result = workspace_result(bool(polys))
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

    one_each = jax.vmap(one, in_axes=(0, None, None, None))
    return fast_jit(one_each, key=("orient", n_rot, n_axes, n_angles, opts))


@functools.cache
def _orient_spread(n_rot, n_axes, n_angles, opts, mesh):
    """`_orient_fn` with its points split over the devices of `mesh`."""
    return sharded(_orient_fn(n_rot, n_axes, n_angles, opts), mesh, in_axes=(0, None, None, None))


def spatial_orientation_range(
    points: Float[ArrayLike, "*batch 3"],
    hand: SpatialHand,
    *,
    n_rotations: int = 4096,
    n_axes: int = 48,
    n_angles: int = 90,
    optimizer: MarginOptimizer = MarginOptimizer(),  # noqa: B008 (immutable modules)
) -> tuple[Float[Array, "*batch"], Float[Array, "*batch"], Float[Array, "*batch"]]:
    """The orientation workspace of a spatial hand at palm points `p`.

    Beyond the paper: its discussion (section 4) suggests "the minimum range of orientations
    possible about any axis". The dexterous workspace for a required range is
    `min_range >= required`. Jitted and vmapped over points (and vmappable over hands); the
    outputs are piecewise constant (not for gradients).

    **Arguments:**

    - `points`: palm points `p`, shape `(..., 3)` [length].
    - `hand`: a `SpatialHand` of any number of fingers `n >= 2`.
    - `n_rotations`: the super-Fibonacci rotations of the feasible fraction (static).
    - `n_axes`: the rotation axes of the smallest range (static).
    - `n_angles`: the steps of a half turn about each axis (static).
    - `optimizer`: the `MarginOptimizer` of the margin and of `R*` (static).

    **Returns:**

    `(fraction, min_range, margin)`, each of shape `points.shape[:-1]`:

    - `fraction`: the feasible fraction of SO(3) (Haar measure) with `q` at `p`, estimated on
        `n_rotations` rotations (quasi-Monte Carlo; error ~`1 / n_rotations`).
    - `min_range`: the smallest range of rotation [rad] about any of `n_axes` axes through the
        most central orientation `R*` (the maximizer of the margin): for each axis `a` the
        length of the interval of `t` around 0 with `exp(t a) R*` feasible, resolved to
        `pi / n_angles`, capped at `2 pi`; 0 outside the workspace.
    - `margin`: the workspace margin at `p` [length] (`spatial_workspace_margin`).

    **Raises:**

    `ValueError` if `points` is not of shape `(..., 3)`, or `n_rotations`, `n_axes` or
    `n_angles` is not an integer `>= 1`.
    """
    n_rotations = check_integer("n_rotations", n_rotations, 1)
    n_axes = check_integer("n_axes", n_axes, 1)
    n_angles = check_integer("n_angles", n_angles, 1)
    fn = _orient_fn(n_rotations, n_axes, n_angles, optimizer)
    return on_points(fn, points, hand, flatten=True)


class SpatialDexterousWorkspace(eqx.Module):
    """Orientation maps of a spatial hand on the grid of its workspace (beyond the paper).

    **Fields:**

    - `x`, `y`, `z`: the grid axes [length].
    - `member`: in the workspace, shape `(nx, ny, nz)`.
    - `fraction`: the feasible fraction of SO(3), shape `(nx, ny, nz)`, 0 outside.
    - `min_range`: the smallest range about any axis, shape `(nx, ny, nz)` [rad], 0 outside.
    - `volume`: the voxel volume of the workspace [length^3].
    - `dexterous_volume`: the voxel volume of `min_range >= required` [length^3].
    - `required`: the required range [rad].
    - `result`: a `WorkspaceResults`: `successful` or `empty`.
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
    hand: SpatialHand,
    *,
    required: float = 0.0,
    resolution: int = 24,
    n_rotations: int = 4096,
    n_axes: int = 48,
    n_angles: int = 90,
    chunk: int = 2048,
    optimizer: MarginOptimizer = MarginOptimizer(),  # noqa: B008 (immutable modules)
    mesh: jax.sharding.Mesh | None = None,
    progress: ProgressLike = "auto",
) -> SpatialDexterousWorkspace:
    """The dexterous workspace of a spatial hand: the grid points of its workspace
    (`spatial_workspace` at `resolution`) where the smallest range of rotation about any axis
    is at least `required`, with the feasible SO(3) fraction and range maps
    (`spatial_orientation_range`).

    Beyond the paper (its section 4 suggests it). Volumes are voxel counts times the cell
    volume (the range is piecewise constant, so no iso-surface is fitted). Not jittable: it
    first extracts the workspace with `spatial_workspace` (data-dependent grid box and point
    set). The jittable core is `spatial_orientation_range`.

    **Arguments:**

    - `hand`: a `SpatialHand` of any number of fingers `n >= 2`.
    - `required`: the required range [rad].
    - `resolution`: cells along the longest side of the grid box.
    - `n_rotations`, `n_axes`, `n_angles`: as for `spatial_orientation_range` (static).
    - `chunk`: points per batch of the orientation ranges (the workspace itself is extracted
        in `spatial_workspace`'s own batches, so that both share compiled programs).
    - `optimizer`: the `MarginOptimizer` of the workspace's margin and of `R*` (static).
    - `mesh`: the devices each batch is split over (as in `spatial_workspace`); default every
        device of this process.
    - `progress`: report progress from the host-side loop: `"auto"` (a tqdm bar when the call
        is eager and standard error is a terminal or a Jupyter kernel runs it, else nothing),
        `True` (a tqdm bar on standard error), `False`/`None` (nothing), or a callable, called
        as `progress(done, total)` after each piece of work. Off under a trace (`jit`, `vmap`,
        `grad`). The answer does not depend on it. Here a piece is a grid point: first those
        the workspace's optimizer solves (as in `spatial_workspace`), then the workspace's
        points, chunk by chunk; `total` grows as each stage finds its points.

    **Returns:**

    A `SpatialDexterousWorkspace`; `result` is `WorkspaceResults.empty` for an empty
    workspace.

    **Raises:**

    `ValueError` if `required` is not finite and `>= 0`, `resolution`, `n_rotations`,
    `n_axes`, `n_angles` or `chunk` is not an integer `>= 1`, or `progress` not one of its
    values.
    """
    check_nonnegative("required", required)
    for name, value in (
        ("resolution", resolution),
        ("n_rotations", n_rotations),
        ("n_axes", n_axes),
        ("n_angles", n_angles),
        ("chunk", chunk),
    ):
        check_integer(name, value, 1)
    progress = check_progress(progress)
    mesh = local_mesh(mesh)
    traced = not eager(hand)
    with progress_bar(progress, 0, "dexterous workspace", unit="pt", traced=traced) as bar:
        return _dexterous(
            hand, required, resolution, n_rotations, n_axes, n_angles, chunk, optimizer, mesh, bar
        )


def _dexterous(hand, required, resolution, n_rotations, n_axes, n_angles, chunk, opts, mesh, bar):
    """`spatial_dexterous_workspace` with checked arguments; `bar` counts the points done."""
    # (spatial_workspace's defaults for padding and chunk)
    W = _spatial_workspace(hand, resolution, 2, 32768, opts, mesh, bar)
    shape = W.member.shape
    frac = np.zeros(shape)
    rng = np.zeros(shape)
    if W.result == WorkspaceResults.empty:
        return SpatialDexterousWorkspace(
            W.x, W.y, W.z, W.member, frac, rng, 0.0, 0.0, float(required), workspace_result(False)
        )
    centers, radii, u = hand.centers, hand.radii, hand.offsets
    fn = _orient_spread(n_rotations, n_axes, n_angles, opts, mesh)
    chunk = -(-chunk // mesh.devices.size) * mesh.devices.size  # (an even split)
    idx = np.flatnonzero(W.member.ravel())
    ii, jj, kk = np.unravel_index(idx, shape)
    pts = np.stack([W.x[ii], W.y[jj], W.z[kk]], -1)
    f_out = np.empty(len(idx))
    bar.add_total(len(idx))
    r_out = np.empty(len(idx))
    for s in range(0, len(idx), chunk):
        blk = pts[s : s + chunk]
        pad = np.concatenate([blk, np.repeat(blk[:1], chunk - len(blk), 0)])
        f, r, _ = fn(jnp.asarray(pad, radii.dtype), centers, radii, u)
        f_out[s : s + len(blk)] = np.asarray(f)[: len(blk)]
        r_out[s : s + len(blk)] = np.asarray(r)[: len(blk)]
        bar.update(len(blk))
    frac.ravel()[idx] = f_out
    rng.ravel()[idx] = r_out
    h = W.x[1] - W.x[0]
    vol = float(W.member.sum() * h**3)
    dex = float(np.sum(W.member & (rng >= required)) * h**3)
    return SpatialDexterousWorkspace(
        W.x, W.y, W.z, W.member, frac, rng, vol, dex, float(required), workspace_result(True)
    )
