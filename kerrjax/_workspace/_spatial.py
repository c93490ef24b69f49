"""Workspaces of spatial three-finger hands with spherical fingertip workspaces (paper sec. 3).

The palm point p is in the total workspace W iff some object rotation R puts every contact
``p + R u_i`` (``u_i = c_i - q``) inside ball i (centre O_i, radius r_i). We decide it by
maximising the smallest distance margin

    M(p) = max_{R in SO(3)} min_i  f_i(R),   f_i(R) = r_i - |p + R u_i - O_i|,

so that p is in W iff M(p) >= 0. The maximisation: a fixed near-uniform set of rotations
(super-Fibonacci spiral) seeds it, the best few seeds are refined by an ascent for max-min
functions (each step follows the minimum-norm element of the convex hull of the gradients of the
nearly active f_i, the steepest-ascent direction of a max-min, with step doubling/halving and
monotone acceptance). Every accepted rotation is feasible for the value it reports, so M is never
overestimated: a point reported inside is inside.

Derivatives use Danskin's theorem: dM = sum_i lambda_i df_i(R*) with the KKT multipliers lambda
of the active constraints at the maximiser (the minimum-norm convex combination of their
rotation gradients) -- exact where the maximiser is unique, and no differentiation through the
loop.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._types import Array, ArrayLike, Float
from ._common import RESULTS, check_points, safe_norm
from ._extract import grid_axes
from ._planar import prepare_hand
from ._so3 import exp, rotation_grid

__all__ = [
    "SpatialWorkspace",
    "spatial_workspace",
    "spatial_workspace_margin",
    "spatial_workspace_member",
    "spatial_shell_bounds",
]


def _fvals(R, p, centers, radii, u):
    """f_i for rotation R (3, 3): (3,) margins and (3, 3) rotation gradients (space frame)."""
    v = u @ R.T  # rows R u_i
    w = p - centers
    s = w + v
    n = safe_norm(s)
    f = radii - n
    pos = n > 0
    g = -jnp.cross(v, w) / jnp.where(pos, n, 1.0)[:, None]
    g = jnp.where(pos[:, None], g, 0.0)
    return f, g


def _min_norm_hull(G, active):
    """Convex weights lam (3,) over the rows of G (3, 3) restricted to ``active`` whose
    combination has minimum norm (Wolfe's problem for <= 3 points, by enumeration)."""
    big = jnp.inf
    cands, norms = [], []
    for i in range(3):
        lam = jnp.zeros(3).at[i].set(1.0)
        cands.append(lam)
        norms.append(jnp.where(active[i], jnp.sum(G[i] ** 2), big))
    for i, j in ((0, 1), (0, 2), (1, 2)):
        d = G[i] - G[j]
        dd = jnp.sum(d * d)
        t = jnp.where(dd > 0, -jnp.dot(G[j], d) / jnp.where(dd > 0, dd, 1.0), 0.0)
        ok = active[i] & active[j] & (t > 0) & (t < 1)
        lam = jnp.zeros(3).at[i].set(t).at[j].set(1 - t)
        x = lam @ G
        cands.append(lam)
        norms.append(jnp.where(ok, jnp.sum(x * x), big))
    # Triangle: lam = (1 - a - b, a, b) minimising |G0 + a (G1 - G0) + b (G2 - G0)|^2 (Cramer).
    e1, e2 = G[1] - G[0], G[2] - G[0]
    a11, a12, a22 = jnp.dot(e1, e1), jnp.dot(e1, e2), jnp.dot(e2, e2)
    b1, b2 = -jnp.dot(G[0], e1), -jnp.dot(G[0], e2)
    det = a11 * a22 - a12 * a12
    okd = det > 1e-12 * (a11 * a22 + 1e-300)
    dets = jnp.where(okd, det, 1.0)
    al = (b1 * a22 - b2 * a12) / dets
    be = (a11 * b2 - a12 * b1) / dets
    lam = jnp.stack([1 - al - be, al, be])
    ok = jnp.all(active) & okd & jnp.all(lam > 0)
    x = lam @ G
    cands.append(jnp.where(ok, lam, 0.0))
    norms.append(jnp.where(ok, jnp.sum(x * x), big))
    norms = jnp.stack(norms)
    return jnp.stack(cands)[jnp.argmin(norms)]


class _Opts(eqx.Module):
    n_seeds: int = eqx.field(static=True, default=128)
    n_starts: int = eqx.field(static=True, default=2)
    n_iter: int = eqx.field(static=True, default=25)


def _simplex_qp(c, Q):
    """argmin over the probability simplex of c.lam + lam^T Q lam / 2 for 3 variables, by
    enumerating the supports (the problem is convex: the best feasible stationary point wins)."""
    big = jnp.inf
    cands, vals = [], []

    def obj(lam):
        return jnp.dot(c, lam) + 0.5 * lam @ Q @ lam

    for i in range(3):
        lam = jnp.zeros(3).at[i].set(1.0)
        cands.append(lam)
        vals.append(obj(lam))
    for i, j in ((0, 1), (0, 2), (1, 2)):
        den = Q[i, i] - 2 * Q[i, j] + Q[j, j]
        num = Q[j, j] - Q[i, j] - c[i] + c[j]
        okd = den > 0
        t = jnp.where(okd, num / jnp.where(okd, den, 1.0), 0.0)
        ok = okd & (t > 0) & (t < 1)
        lam = jnp.zeros(3).at[i].set(t).at[j].set(1 - t)
        cands.append(lam)
        vals.append(jnp.where(ok, obj(lam), big))
    # lam = (1 - a - b, a, b): 2x2 normal equations.
    e = jnp.array([[-1.0, 1.0, 0.0], [-1.0, 0.0, 1.0]])
    A = e @ Q @ e.T
    rhs = -(e @ c + e @ Q[:, 0])
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    okd = det > 1e-13 * (A[0, 0] * A[1, 1] + 1e-300)
    dets = jnp.where(okd, det, 1.0)
    al = (rhs[0] * A[1, 1] - rhs[1] * A[0, 1]) / dets
    be = (A[0, 0] * rhs[1] - A[1, 0] * rhs[0]) / dets
    lam = jnp.stack([1 - al - be, al, be])
    ok = okd & jnp.all(lam > 0)
    cands.append(jnp.where(ok, lam, 0.0))
    vals.append(jnp.where(ok, obj(lam), big))
    return jnp.stack(cands)[jnp.argmin(jnp.stack(vals))]


def _refine(R0, p, centers, radii, u, step0, n_iter):
    """Proximal bundle (SQP) ascent of min_i f_i(exp(w) R): each step maximises the linearised
    min_i (f_i + g_i.w) - mu |w|^2 / 2 (a 3-variable simplex QP in the dual), accepted only if
    the true minimum improves; mu adapts like a trust region."""
    scale = jnp.max(radii) + jnp.max(safe_norm(u)) + 1e-30

    def body(_, st):
        R, f, g, mu = st
        fmin = jnp.min(f)
        lam = _simplex_qp(f - fmin, g @ g.T / mu)
        w = (lam @ g) / mu
        Rn = exp(w) @ R
        fn, gn = _fvals(Rn, p, centers, radii, u)
        acc = jnp.min(fn) > fmin
        R = jnp.where(acc, Rn, R)
        f = jnp.where(acc, fn, f)
        g = jnp.where(acc, gn, g)
        mu = jnp.where(acc, jnp.maximum(mu * 0.5, 1e-6 * scale), mu * 4.0)
        mu = jnp.minimum(mu, 1e30)
        return R, f, g, mu

    f0, g0 = _fvals(R0, p, centers, radii, u)
    mu0 = (jnp.max(safe_norm(g0)) + 1e-12 * scale) / step0
    R, f, _, _ = jax.lax.fori_loop(0, n_iter, body, (R0, f0, g0, mu0))
    return R, jnp.min(f)


def _solve_one(p, centers, radii, u, seeds_u, opts):
    """(M, R*) for one point: seeds_u (K, 3, 3) are the seed rotations applied to the u_i."""
    w = p - centers
    vals = radii - safe_norm(w[None] + seeds_u)  # (K, 3)
    vmin = jnp.min(vals, -1)
    top, idx = jax.lax.top_k(vmin, opts.n_starts)
    del top
    return idx


def _optimise(p, centers, radii, u, seeds, opts):
    seeds_u = jnp.einsum("kab,ib->kia", seeds, u)
    idx = _solve_one(p, centers, radii, u, seeds_u, opts)
    step0 = (8 * jnp.pi**2 / seeds.shape[0]) ** (1 / 3) / 2
    Rs, fs = jax.vmap(lambda R0: _refine(R0, p, centers, radii, u, step0, opts.n_iter))(
        seeds[idx])
    best = jnp.argmax(fs)
    return fs[best], Rs[best]


def _active_lambda(R, p, centers, radii, u):
    f, g = _fvals(R, p, centers, radii, u)
    scale = jnp.max(radii) + jnp.max(safe_norm(u)) + 1e-30
    active = f - jnp.min(f) <= 1e-6 * scale
    return _min_norm_hull(g, active), f


@functools.partial(jax.custom_jvp, nondiff_argnums=(4, 5))
def _margin_core(p, centers, radii, u, seeds_key, opts):
    seeds = _seed_cache(seeds_key, radii.dtype)
    m, _ = _optimise(p, centers, radii, u, seeds, opts)
    return m


@_margin_core.defjvp
def _margin_core_jvp(seeds_key, opts, primals, tangents):
    p, centers, radii, u = primals
    seeds = _seed_cache(seeds_key, radii.dtype)
    m, R = _optimise(p, centers, radii, u, seeds, opts)
    R = jax.lax.stop_gradient(R)
    lam, _ = _active_lambda(R, p, centers, radii, u)

    def fv(p, centers, radii, u):
        return _fvals(R, p, centers, radii, u)[0]

    _, df = jax.jvp(fv, primals, tangents)
    return m, jnp.dot(jax.lax.stop_gradient(lam), df)


@functools.cache
def _seed_cache_np(n):
    return rotation_grid(n)


def _seed_cache(n, dtype=None):
    arr = _seed_cache_np(n)
    return jnp.asarray(arr if dtype is None else arr.astype(dtype))


def spatial_workspace_margin(
    points: Float[ArrayLike, "... 3"],
    centers: Float[ArrayLike, "3 3"],
    radii: Float[ArrayLike, "3"],
    contacts: Float[ArrayLike, "3 3"],
    q: Float[ArrayLike, "3"] | None = None,
    *,
    n_seeds: int = 128,
    n_starts: int = 2,
    n_iter: int = 25,
) -> Float[Array, "..."]:
    """Workspace margin ``max_R min_i (r_i - |p + R u_i - O_i|)`` [length] at palm points p.

    Paper section 3, "spatial-hand workspaces": p (the palm position of the object point q) is
    in the total workspace iff the margin is >= 0.

    Arguments:
        points: (..., 3) palm points [length], any batch shape.
        centers: (3, 3) centres O_i of the spherical fingertip workspaces [length].
        radii: (3,) their radii r_i [length].
        contacts: (3, 3) contact points c_i in the object frame [length].
        q: (3,) the tracked object point [length]; default the centre of the contacts.
        n_seeds: rotations of the seeding grid (static); n_starts: seeds refined (static);
            n_iter: ascent iterations per seed (static).

    Returns:
        (...) margins. A lower bound of the true maximum (the ascent only accepts improvements
        of a feasible value); the check against brute force over 10^5 rotations is in the tests.
        Differentiable in the points and in every hand parameter (Danskin's theorem; see the
        module docstring). Never NaN: zero radii and coincident contacts are fine.
    """
    points = check_points("points", points, 3)
    centers, radii, u = prepare_hand(centers, radii, contacts, q, n_fingers=3, dim=3)
    opts = _Opts(n_seeds, n_starts, n_iter)
    flat = points.reshape(-1, 3).astype(radii.dtype)
    out = _vmargin(opts)(flat, centers, radii, u)
    return out.reshape(points.shape[:-1])


@functools.cache
def _vmargin(opts):
    return jax.jit(jax.vmap(lambda p, c, r, u: _margin_core(p, c, r, u, opts.n_seeds, opts),
                            in_axes=(0, None, None, None)))


def spatial_workspace_member(points, centers, radii, contacts, q=None, **kwargs):
    """``spatial_workspace_margin(...) >= 0`` (see there): bool array of shape points[:-1]."""
    return spatial_workspace_margin(points, centers, radii, contacts, q, **kwargs) >= 0


def spatial_shell_bounds(points, centers, radii, contacts, q=None):
    """Upper bound ``min_i (r_i - | |p - O_i| - d_i |)`` of the margin: the shells S1-S3.

    Each term is finger i's best margin ignoring the others (q, C_i, O_i collinear), so W lies
    inside every spherical shell ``d_i - r_i <= |p - O_i| <= d_i + r_i``. Cheap; used to skip
    grid points far outside W.
    """
    centers, radii, u = prepare_hand(centers, radii, contacts, q, n_fingers=3, dim=3)
    p = jnp.asarray(points)[..., None, :]
    d = safe_norm(u)
    return jnp.min(radii - jnp.abs(safe_norm(p - centers) - d), -1)


def _optimise_batch_impl(pts, centers, radii, u, opts):
    seeds = _seed_cache(opts.n_seeds, radii.dtype)

    def one(p):
        m, R = _optimise(p, centers, radii, u, seeds, opts)
        lam, f = _active_lambda(R, p, centers, radii, u)
        return m, R, f

    return jax.vmap(one)(pts)


_optimise_batch = jax.jit(_optimise_batch_impl, static_argnums=(4,))


class SpatialWorkspace(eqx.Module):
    """A spatial hand workspace on a grid.

    Fields:
        volume: volume of W [length^3] from the closed marching-cubes mesh (divergence theorem).
        verts: (nv, 3) mesh vertices [length]; faces: (nf, 3) triangles (outward normals).
        x, y, z: grid axes [length]; margin: (nx, ny, nz) margin grid (indexing "ij") [length];
            far-outside points hold the shell upper bound instead of the exact margin.
        member: (nx, ny, nz) bool, margin >= 0.
        n_exact: number of grid points whose margin was computed by optimisation.
        result: :class:`RESULTS` code.
    """

    volume: float
    verts: np.ndarray
    faces: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    margin: np.ndarray
    member: np.ndarray
    n_exact: int
    result: RESULTS


def spatial_bounding_box(centers, radii, u):
    c = np.asarray(centers)
    outer = np.linalg.norm(np.asarray(u), axis=1) + np.asarray(radii)
    lo = np.max(c - outer[:, None], axis=0)
    hi = np.min(c + outer[:, None], axis=0)
    if np.any(hi <= lo):
        return None
    return lo, hi


def _margin_on_grid(lo, hi, resolution, padding, chunk, centers, radii, u, opts):
    """Margin on a padded cubic grid over [lo, hi]; far-outside points keep the shell bound."""
    (x, y, z), h = grid_axes(lo, hi, resolution, padding)
    shape = (len(x), len(y), len(z))
    margin = np.empty(shape).reshape(-1)
    need_idx = []
    # Shell bound, chunked over x-slabs.
    c_np, r_np = np.asarray(centers), np.asarray(radii)
    d_np = np.linalg.norm(np.asarray(u), axis=1)
    gy, gz = np.meshgrid(y, z, indexing="ij")
    slab = len(y) * len(z)
    for ix, xv in enumerate(x):
        pts = np.stack([np.full(gy.size, xv), gy.ravel(), gz.ravel()], -1)
        dist = np.linalg.norm(pts[:, None, :] - c_np[None], axis=-1)
        ub = np.min(r_np - np.abs(dist - d_np), -1)
        margin[ix * slab : (ix + 1) * slab] = ub
        need_idx.append(ix * slab + np.flatnonzero(ub >= -2 * np.sqrt(3) * h))
    need = np.concatenate(need_idx)
    # Batches of a power-of-two size (few compilations), at most ``chunk`` points.
    size = int(min(chunk, 1 << max(int(np.ceil(np.log2(max(len(need), 1)))), 8)))
    for s in range(0, len(need), size):
        idx = need[s : s + size]
        n_real = len(idx)
        pad = np.concatenate([idx, np.full(size - n_real, idx[0])]) if n_real < size else idx
        ii, jj, kk = np.unravel_index(pad, shape)
        pts = jnp.asarray(np.stack([x[ii], y[jj], z[kk]], -1))
        m, _, _ = _optimise_batch(pts, centers, radii, u, opts)
        margin[idx] = np.asarray(m)[:n_real]
    return (x, y, z), h, margin.reshape(shape), len(need)


def spatial_workspace(
    centers: Float[ArrayLike, "3 3"],
    radii: Float[ArrayLike, "3"],
    contacts: Float[ArrayLike, "3 3"],
    q: Float[ArrayLike, "3"] | None = None,
    *,
    resolution: int = 48,
    padding: int = 2,
    chunk: int = 32768,
    n_seeds: int = 128,
    n_starts: int = 2,
    n_iter: int = 25,
) -> SpatialWorkspace:
    """Total workspace of a spatial three-finger hand with spherical fingertip workspaces.

    The margin (:func:`spatial_workspace_margin`) is evaluated on a cubic grid over the
    intersection of the outer balls (radius d_i + r_i about O_i), padded by ``padding`` cells.
    Grid points whose shell bound (:func:`spatial_shell_bounds`) is below ``-2 sqrt(3) h`` cannot
    be next to the boundary (the margin is 1-Lipschitz) and keep the bound; the rest are solved
    in chunks of ``chunk`` points, so memory is bounded by the chunk, not the grid (10^7 grid
    points need ~80 MB per float field). Marching cubes (scikit-image) gives a closed mesh and
    the divergence theorem its volume.

    Arguments:
        centers, radii, contacts, q: the hand (see :func:`spatial_workspace_margin`).
        resolution: cells along the longest side of the box. padding: extra cells each side.
        chunk: points per optimisation batch. n_seeds, n_starts, n_iter: see the margin.

    Returns:
        :class:`SpatialWorkspace`; an empty workspace gives volume 0, an empty mesh and
        ``RESULTS.empty``. Not jittable (the mesh is data dependent).
    """
    from skimage import measure

    centers, radii, u = prepare_hand(centers, radii, contacts, q, n_fingers=3, dim=3)
    opts = _Opts(n_seeds, n_starts, n_iter)
    box = spatial_bounding_box(centers, radii, u)
    empty = SpatialWorkspace(0.0, np.zeros((0, 3)), np.zeros((0, 3), int), np.zeros(0),
                             np.zeros(0), np.zeros(0), np.zeros((0, 0, 0)),
                             np.zeros((0, 0, 0), bool), 0, RESULTS.empty)
    if box is None:
        return empty
    # Coarse pass on the box of the outer balls, then the fine grid on the box of the points
    # that can be within reach of W (the margin is 1-Lipschitz in p).
    coarse = max(12, min(24, resolution // 3))
    lo, hi = box
    for _ in range(4):
        (xc, yc, zc), hc, mc, _ = _margin_on_grid(lo, hi, coarse, 1, chunk, centers, radii, u,
                                                  opts)
        near = mc >= -np.sqrt(3) * hc
        if not near.any():
            return empty
        ii, jj, kk = np.nonzero(near)
        lo_n = np.array([xc[ii.min()], yc[jj.min()], zc[kk.min()]]) - hc
        hi_n = np.array([xc[ii.max()], yc[jj.max()], zc[kk.max()]]) + hc
        shrink = np.prod(hi_n - lo_n) / np.prod(hi - lo)
        lo, hi = np.maximum(lo, lo_n), np.minimum(hi, hi_n)
        if shrink > 0.5:
            break
    (x, y, z), h, margin, n_exact = _margin_on_grid(lo, hi, resolution, padding, chunk, centers,
                                                     radii, u, opts)
    member = margin >= 0
    if not member.any():
        return SpatialWorkspace(0.0, np.zeros((0, 3)), np.zeros((0, 3), int), x, y, z, margin,
                                member, n_exact, RESULTS.empty)
    verts, faces, _, _ = measure.marching_cubes(margin, 0.0, spacing=(h, h, h))
    verts = verts + np.array([x[0], y[0], z[0]])
    volume = mesh_volume(verts, faces)
    return SpatialWorkspace(abs(volume), verts, faces, x, y, z, margin, member, n_exact,
                            RESULTS.successful)


def mesh_volume(verts: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume of a closed triangle mesh (divergence theorem)."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    return float(np.sum(np.einsum("ij,ij->i", a, np.cross(b, c))) / 6.0)


def spatial_boundary_labels(verts, centers, radii, contacts, q=None, tol=1e-6, n_seeds=128,
                            n_starts=2, n_iter=25):
    """Which of the paper's surfaces S1-S7 each boundary point lies on, from the active
    constraints at the optimal rotation: one active finger i -> S_i (i = 1, 2, 3); two active
    fingers j, k -> S_4 (2, 3), S_5 (1, 3), S_6 (1, 2); all three -> S_7.

    ``tol`` is relative to the hand size. Returns (labels (n,) int in 1..7, R* (n, 3, 3),
    f (n, 3) the finger margins at R*).
    """
    centers, radii, u = prepare_hand(centers, radii, contacts, q, n_fingers=3, dim=3)
    opts = _Opts(n_seeds, n_starts, n_iter)
    _, R, f = _optimise_batch(jnp.asarray(verts), centers, radii, u, opts)
    f = np.asarray(f)
    scale = float(np.max(np.asarray(radii)) + np.max(np.linalg.norm(np.asarray(u), axis=1)))
    act = f - f.min(1, keepdims=True) <= tol * scale
    code = act[:, 0] * 1 + act[:, 1] * 2 + act[:, 2] * 4
    table = np.array([0, 1, 2, 6, 3, 5, 4, 7])
    return table[code], np.asarray(R), f


_PAIR_LABEL = {(1, 2): 4, (0, 2): 5, (0, 1): 6}


def pair_surface_meridian(centers, radii, contacts, q=None, pair=(1, 2), n: int = 2000):
    """Meridian curve of the surface S_k (k = 4, 5, 6) of the paper (fig. 12).

    With contacts i and j on their spheres and the third ignored, the bounding surface is swept
    when O_i, O_j, C_i, C_j and q are coplanar: q then traces the coupler curve of the planar
    four-bar (ground |O_iO_j|, cranks r_i, r_j, coupler |C_iC_j|) with q on either side of the
    line C_iC_j (the "near" and "far" curves), revolved about the line O_iO_j.

    Returns ``(curves, label)``: a list of (m, 2) polylines of (axial coordinate along O_i -> O_j
    measured from O_i, distance from the axis) [length], NaN where the linkage cannot be
    assembled, and the paper's index k.
    """
    from ._fourbar import coupler_curve

    centers, radii, u = prepare_hand(centers, radii, contacts, q, n_fingers=3, dim=3)
    i, j = pair
    oi, oj = np.asarray(centers[i]), np.asarray(centers[j])
    g = float(np.linalg.norm(oj - oi))
    ui, uj = np.asarray(u[i]), np.asarray(u[j])
    L = float(np.linalg.norm(uj - ui))
    ec = (uj - ui) / max(L, 1e-300)
    a = float(np.dot(-ui, ec))
    h = float(np.linalg.norm(-ui - a * ec))
    curves = []
    for side in (1.0, -1.0):
        cen2 = jnp.array([[0.0, 0.0], [g, 0.0]])
        rad2 = jnp.array([float(radii[i]), float(radii[j])])
        con2 = jnp.array([[0.0, 0.0], [L, 0.0]])
        q2 = jnp.array([a, side * h])
        for crank in (0, 1):
            pts, ok, _ = coupler_curve(cen2, rad2, con2, q2, n=n, crank=crank)
            pts = np.where(np.asarray(ok)[..., None], np.asarray(pts), np.nan)
            for b in range(2):
                curves.append(np.stack([pts[b, :, 0], np.abs(pts[b, :, 1])], -1))
    return curves, _PAIR_LABEL[(min(i, j), max(i, j))]


def distance_to_pair_surface(points, centers, radii, contacts, q=None, pair=(1, 2),
                             n: int = 1500):
    """Distance of points (m, 3) to the revolved coupler surface S_k of ``pair`` [length]
    (the distance to a surface of revolution is the distance in the meridian half-plane)."""
    from ._common import point_segment_distance

    curves, _ = pair_surface_meridian(centers, radii, contacts, q, pair, n)
    c = np.asarray(centers)
    e = (c[pair[1]] - c[pair[0]]) / np.linalg.norm(c[pair[1]] - c[pair[0]])
    rel = np.asarray(points) - c[pair[0]]
    zp = rel @ e
    rp = np.linalg.norm(rel - zp[:, None] * e, axis=1)
    dist = point_segment_distance(np.stack([zp, rp], -1), curves)
    return dist
