"""Workspaces of spatial hands of n >= 2 fingers with spherical fingertip workspaces (paper
section 3, Figs. 11-13, which draw three fingers).

The palm point p is in the total workspace W iff some object rotation R puts every contact
``p + R u_i`` (``u_i = c_i - q``) inside ball i (center O_i, radius r_i). We decide it by
maximizing the smallest distance margin

    M(p) = max_{R in SO(3)} min_i  f_i(R),   f_i(R) = r_i - |p + R u_i - O_i|,

so that p is in W iff M(p) >= 0. The maximization has three stages:

1. seeds: a fixed near-uniform set of rotations (super-Fibonacci spiral); the best
   ``MarginOptimizer.n_starts`` of them are refined;
2. ascent: a proximal bundle (SQP) method for the max-min. Each step maximizes the linearized
   ``min_i (f_i + g_i.w) - mu |w|^2 / 2`` (an n-variable simplex QP in the dual, solved by
   enumerating its supports of at most 4 fingers) and is accepted only if the true minimum
   improves; mu adapts like a trust region. It finds the basin and the active fingers, but
   converges only linearly at the kinks (two or more fingers active);
3. Newton: on the KKT system of the active fingers A (chosen by the minimum-norm multipliers at
   the ascent's end): ``f_i(R) = t`` (i in A), ``sum_i lam_i grad f_i = 0``, ``sum lam_i = 1``,
   with the exact Hessians of the ``f_i`` pulled back by ``exp(w) R``, and a primal-dual
   active-set rule. It converges quadratically; where a finger is only weakly active (its
   multiplier ~1e-4) it needs up to ~8 steps, hence the default of 10.

Every rotation visited is feasible for the value it gives, and the answer is the best value
actually attained, so M is never overestimated: a point reported inside is inside.

Derivatives use Danskin's theorem: dM = sum_i lambda_i df_i(R*) with the KKT multipliers lambda
of the active constraints at the maximizer (the minimum-norm convex combination of their
rotation gradients) -- exact where the maximizer is unique, and no differentiation through the
loop.

Scales: M is homogeneous of degree 1 in length, so the optimizer (whose tolerances and
safeguards are relative to the hand size, but whose squared lengths are not) runs in the hand's
own length unit, a power of two near its largest radius or offset (`planar._hand_unit`; exact,
so ordinary hands give the same bits as without it); see docs/design/working-range.md.
"""

import functools
import itertools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.compile import fast_jit
from .._core.linalg import lu_solve
from .._core.progress import ProgressLike, check_progress, eager, progress_bar
from .._core.rotations import rotation_grid
from .._core.rotations import so3_exp as exp
from .._core.safe_math import safe_norm, scaled_norm
from .._core.sharding import local_mesh, map_shards, shardable, sharded
from .._core.types import Array, ArrayLike, Bool, Float
from .._core.validation import (
    check_count,
    check_increasing,
    check_integer,
    check_nonnegative,
    check_points,
    check_positive,
    check_shape,
)
from .extract import grid_axes
from .fourbar import coupler_curve
from .hand import PlanarHand, SpatialHand, on_points, outer_box, require_fingers
from .planar import _in_unit
from .polylines import point_segment_distance
from .results import WorkspaceResults, workspace_result

__all__ = [
    "MarginOptimizer",
    "SpatialWorkspace",
    "spatial_workspace",
    "spatial_workspace_margin",
    "spatial_workspace_member",
    "spatial_shell_bounds",
    "spatial_workspace_volume_smooth",
]


class MarginOptimizer(eqx.Module):
    """How the spatial workspace margin `M(p) = max_R min_i (r_i - |p + R u_i - O_i|)` is
    maximized over SO(3) (paper section 3; the stages are those of the module
    `kerrjax._workspace.spatial`): seeding, a proximal bundle ascent from the best seeds, then a
    Newton polish on the KKT system of the active fingers. Taken as `optimizer=` by every
    function that computes the margin.

    All fields are static (they fix shapes and loop lengths): each distinct optimizer compiles
    once, and equal optimizers share the compilation.

    **Fields:**

    - `n_seeds`: rotations of the super-Fibonacci seeding grid.
    - `n_starts`: the best seeds refined, at most `n_seeds`. The default 2 was exact on every
        three-finger point checked; a four-finger hand needed 4 (see the spatial-workspace
        design notes).
    - `n_iter`: proximal bundle ascent steps per start (0 leaves the ascent out).
    - `n_newton`: Newton steps on the active fingers' KKT system after the ascent (0 turns the
        polish off; where a finger is only weakly active it needs up to ~8).

    **Raises:**

    `ValueError` naming the field if a count is not an integer of the right size, e.g.
    "`MarginOptimizer.n_starts` must be an integer >= 1, got 0".
    """

    n_seeds: int = eqx.field(static=True, default=128)
    n_starts: int = eqx.field(static=True, default=2)
    n_iter: int = eqx.field(static=True, default=20)
    n_newton: int = eqx.field(static=True, default=10)

    def __check_init__(self):
        check_count("MarginOptimizer", "n_seeds", self.n_seeds, 1)
        check_count("MarginOptimizer", "n_starts", self.n_starts, 1)
        check_count("MarginOptimizer", "n_iter", self.n_iter, 0)
        check_count("MarginOptimizer", "n_newton", self.n_newton, 0)
        if self.n_starts > self.n_seeds:
            raise ValueError(
                f"`MarginOptimizer.n_starts` must be at most `n_seeds` = {self.n_seeds}, "
                f"got {self.n_starts}"
            )


def _fvals(R, p, centers, radii, u):
    """f_i for rotation R (3, 3): (n,) margins and (n, 3) rotation gradients (space frame)."""
    v = u @ R.T  # rows R u_i
    w = p - centers
    s = w + v
    n = safe_norm(s)
    f = radii - n
    pos = n > 0
    g = -jnp.cross(v, w) / jnp.where(pos, n, 1.0)[:, None]
    g = jnp.where(pos[:, None], g, 0.0)
    return f, g


def _fvals_hess(R, p, centers, radii, u):
    """f_i, their gradients g_i (n, 3) and Hessians H_i (n, 3, 3) of ``w -> f_i(exp(w) R)`` at
    w = 0. With s = p - O_i + exp(w) v (v = R u_i), exp(w) v = v + w x v + w x (w x v) / 2 + ...,
    so the second-order part of |s| is ``s^.(w x (w x v)) / 2 + (|w x v|^2 - (s^.(w x v))^2) /
    (2 |s|)`` (s^ = s / |s|); H = minus its Hessian. Zero where s = 0 (no NaN)."""
    v = u @ R.T
    w = p - centers
    s = w + v
    n = safe_norm(s)
    f = radii - n
    pos = n > 0
    ns = jnp.where(pos, n, 1.0)
    sh = s / ns[:, None]
    g = jnp.where(pos[:, None], -jnp.cross(v, w) / ns[:, None], 0.0)
    vxs = jnp.cross(v, sh)
    eye = jnp.eye(3, dtype=R.dtype)
    outer = sh[:, :, None] * v[:, None, :]
    hn = (
        0.5 * (outer + jnp.swapaxes(outer, 1, 2))
        - jnp.sum(sh * v, -1)[:, None, None] * eye
        + (
            jnp.sum(v * v, -1)[:, None, None] * eye
            - v[:, :, None] * v[:, None, :]
            - vxs[:, :, None] * vxs[:, None, :]
        )
        / ns[:, None, None]
    )
    return f, g, jnp.where(pos[:, None, None], -hn, 0.0)


def _min_norm_hull(G, active):
    """Convex weights lam (n,) over the rows of G (n, 3) restricted to ``active`` whose
    combination has minimum norm (Wolfe's problem, by enumeration of the supports: the
    minimum-norm point of a hull in R^3 is a combination of at most 4 of its points)."""
    n = G.shape[0]
    big = jnp.inf
    cands, norms = [], []
    for i in range(n):
        lam = jnp.zeros(n).at[i].set(1.0)
        cands.append(lam)
        norms.append(jnp.where(active[i], jnp.sum(G[i] ** 2), big))
    for i, j in itertools.combinations(range(n), 2):
        d = G[i] - G[j]
        dd = jnp.sum(d * d)
        t = jnp.where(dd > 0, -jnp.dot(G[j], d) / jnp.where(dd > 0, dd, 1.0), 0.0)
        ok = active[i] & active[j] & (t > 0) & (t < 1)
        lam = jnp.zeros(n).at[i].set(t).at[j].set(1 - t)
        x = lam @ G
        cands.append(lam)
        norms.append(jnp.where(ok, jnp.sum(x * x), big))
    for i, j, k in itertools.combinations(range(n), 3):
        # lam = (1 - a - b, a, b) on (i, j, k) minimizing |Gi + a (Gj - Gi) + b (Gk - Gi)|^2.
        e1, e2 = G[j] - G[i], G[k] - G[i]
        a11, a12, a22 = jnp.dot(e1, e1), jnp.dot(e1, e2), jnp.dot(e2, e2)
        b1, b2 = -jnp.dot(G[i], e1), -jnp.dot(G[i], e2)
        det = a11 * a22 - a12 * a12
        okd = det > 1e-12 * (a11 * a22 + 1e-300)
        dets = jnp.where(okd, det, 1.0)
        al = (b1 * a22 - b2 * a12) / dets
        be = (a11 * b2 - a12 * b1) / dets
        sub = jnp.stack([1 - al - be, al, be])
        lam = jnp.zeros(n).at[i].set(sub[0]).at[j].set(sub[1]).at[k].set(sub[2])
        ok = active[i] & active[j] & active[k] & okd & jnp.all(sub > 0)
        x = lam @ G
        cands.append(jnp.where(ok, lam, 0.0))
        norms.append(jnp.where(ok, jnp.sum(x * x), big))
    for i, j, k, m in itertools.combinations(range(n), 4):
        # The origin as an affine combination of four points (Cramer's rule, E x = -Gi).
        e1, e2, e3 = G[j] - G[i], G[k] - G[i], G[m] - G[i]
        det = jnp.dot(e1, jnp.cross(e2, e3))
        scale = safe_norm(e1) * safe_norm(e2) * safe_norm(e3)
        okd = jnp.abs(det) > 1e-12 * (scale + 1e-300)
        dets = jnp.where(okd, det, 1.0)
        g = -G[i]
        x1 = jnp.dot(g, jnp.cross(e2, e3)) / dets
        x2 = jnp.dot(e1, jnp.cross(g, e3)) / dets
        x3 = jnp.dot(e1, jnp.cross(e2, g)) / dets
        sub = jnp.stack([1 - x1 - x2 - x3, x1, x2, x3])
        lam = jnp.zeros(n).at[i].set(sub[0]).at[j].set(sub[1]).at[k].set(sub[2]).at[m].set(sub[3])
        ok = active[i] & active[j] & active[k] & active[m] & okd & jnp.all(sub > 0)
        x = lam @ G
        cands.append(jnp.where(ok, lam, 0.0))
        norms.append(jnp.where(ok, jnp.sum(x * x), big))
    norms = jnp.stack(norms)
    return jnp.stack(cands)[jnp.argmin(norms)]


def _simplex_qp(c, Q):
    """argmin over the probability simplex of c.lam + lam^T Q lam / 2 for n variables, by
    enumerating the supports (the problem is convex: the best feasible stationary point wins).
    Q = G G^T / mu has rank <= 3 and the objective is linear along c, so some minimizer has at
    most 4 nonzero weights."""
    n = c.shape[0]
    big = jnp.inf
    cands, vals = [], []

    def obj(lam):
        return jnp.dot(c, lam) + 0.5 * lam @ Q @ lam

    for i in range(n):
        lam = jnp.zeros(n).at[i].set(1.0)
        cands.append(lam)
        vals.append(obj(lam))
    for i, j in itertools.combinations(range(n), 2):
        den = Q[i, i] - 2 * Q[i, j] + Q[j, j]
        num = Q[j, j] - Q[i, j] - c[i] + c[j]
        okd = den > 0
        t = jnp.where(okd, num / jnp.where(okd, den, 1.0), 0.0)
        ok = okd & (t > 0) & (t < 1)
        lam = jnp.zeros(n).at[i].set(t).at[j].set(1 - t)
        cands.append(lam)
        vals.append(jnp.where(ok, obj(lam), big))
    e3 = jnp.array([[-1.0, 1.0, 0.0], [-1.0, 0.0, 1.0]])
    for idx in itertools.combinations(range(n), 3):
        # lam = (1 - a - b, a, b) on the support: 2x2 normal equations.
        ix = jnp.array(idx)
        Qs, cs = Q[ix][:, ix], c[ix]
        A = e3 @ Qs @ e3.T
        rhs = -(e3 @ cs + e3 @ Qs[:, 0])
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        okd = det > 1e-13 * (A[0, 0] * A[1, 1] + 1e-300)
        dets = jnp.where(okd, det, 1.0)
        al = (rhs[0] * A[1, 1] - rhs[1] * A[0, 1]) / dets
        be = (A[0, 0] * rhs[1] - A[1, 0] * rhs[0]) / dets
        sub = jnp.stack([1 - al - be, al, be])
        lam = jnp.zeros(n).at[ix].set(sub)
        ok = okd & jnp.all(sub > 0)
        cands.append(jnp.where(ok, lam, 0.0))
        vals.append(jnp.where(ok, obj(lam), big))
    e4 = jnp.array([[-1.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 1.0]])
    for idx in itertools.combinations(range(n), 4):
        # lam = (1 - sum x, x) on the support: 3x3 normal equations (Cramer's rule).
        ix = jnp.array(idx)
        Qs, cs = Q[ix][:, ix], c[ix]
        A = e4 @ Qs @ e4.T
        rhs = -(e4 @ cs + e4 @ Qs[:, 0])
        cof = jnp.stack([jnp.cross(A[1], A[2]), jnp.cross(A[2], A[0]), jnp.cross(A[0], A[1])])
        det = jnp.dot(A[0], cof[0])
        okd = det > 1e-13 * (A[0, 0] * A[1, 1] * A[2, 2] + 1e-300)
        x = cof.T @ rhs / jnp.where(okd, det, 1.0)
        sub = jnp.concatenate([1 - jnp.sum(x, keepdims=True), x])
        lam = jnp.zeros(n).at[ix].set(sub)
        ok = okd & jnp.all(sub > 0)
        cands.append(jnp.where(ok, lam, 0.0))
        vals.append(jnp.where(ok, obj(lam), big))
    return jnp.stack(cands)[jnp.argmin(jnp.stack(vals))]


def _refine(R0, p, centers, radii, u, step0, n_iter):
    """Proximal bundle (SQP) ascent of min_i f_i(exp(w) R): each step maximizes the linearized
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


def _newton(R0, p, centers, radii, u, n_newton):
    """Newton's method on the KKT system of the active fingers, started at the ascent's end R0.

    Unknowns: a rotation step w (3), the common value t and the multipliers lam (n); the
    fingers outside the active set A keep lam_i = 0. The linearized system (rechartered at
    each iterate R, rotations ``exp(w) R``) is

        (sum_i lam_i H_i - eps I) w + sum_{i in A} g_i dlam_i = -sum_i lam_i g_i
        sum_{i in A} dlam_i = 1 - sum_i lam_i
        g_i . w - dt = t - f_i  (i in A),   dlam_i = -lam_i  (i not in A),

    a (4 + n) x (4 + n) solve (eps = 1e-10 x hand size regularizes the one-finger case, whose
    maximizers form a circle). A starts as the support of the minimum-norm multipliers at R0;
    after each step a finger whose multiplier turned negative leaves it and a finger below the
    active ones joins it (a primal-dual active-set rule: the ascent's end can miss a third
    finger that is still ~1e-2 above the others). Returns the best rotation visited (R0
    included) and its value.
    """
    scale = jnp.max(radii) + jnp.max(safe_norm(u)) + 1e-30
    f, g, _ = _fvals_hess(R0, p, centers, radii, u)
    fmin = jnp.min(f)
    lam = _min_norm_hull(g, f - fmin <= 1e-3 * scale)
    dt = R0.dtype
    n = radii.shape[0]
    eye3 = jnp.eye(3, dtype=dt)
    rows_out = jnp.concatenate([jnp.zeros((n, 4), dt), jnp.eye(n, dtype=dt)], 1)

    def body(_, st):
        R, lam, act, t, best_R, best_v = st
        f, g, H = _fvals_hess(R, p, centers, radii, u)
        top = jnp.concatenate(
            [
                jnp.einsum("i,iab->ab", lam, H) - 1e-10 * scale * eye3,
                jnp.zeros((3, 1), dt),
                jnp.where(act[None, :], g.T, 0.0),
            ],
            1,
        )
        mid = jnp.concatenate([jnp.zeros(4, dt), jnp.where(act, 1.0, 0.0)])[None]
        rows_in = jnp.concatenate([g, -jnp.ones((n, 1), dt), jnp.zeros((n, n), dt)], 1)
        M = jnp.concatenate([top, mid, jnp.where(act[:, None], rows_in, rows_out)], 0)
        rhs = jnp.concatenate(
            [-(g.T @ lam), (1.0 - jnp.sum(lam))[None], jnp.where(act, t - f, -lam)]
        )
        x = lu_solve(M, rhs)  # (not jnp.linalg.solve: see docs/design/sharding.md)
        x = jnp.where(jnp.all(jnp.isfinite(x)), x, 0.0)
        Rn = exp(x[:3]) @ R
        fn = radii - safe_norm(p - centers + u @ Rn.T)
        vn = jnp.min(fn)
        lam_n = lam + x[4:]
        # Active-set update: drop negative multipliers, add fingers below the active ones.
        keep = act & (lam_n > 0)
        keep = jnp.where(jnp.any(keep), keep, fn <= vn)
        f_act = jnp.min(jnp.where(keep, fn, jnp.inf))
        act_n = keep | (fn < f_act)
        lam_n = jnp.where(keep, lam_n, 0.0)
        better = vn > best_v
        return (
            Rn,
            lam_n,
            act_n,
            t + x[3],
            jnp.where(better, Rn, best_R),
            jnp.where(better, vn, best_v),
        )

    st = jax.lax.fori_loop(0, n_newton, body, (R0, lam, lam > 0, fmin, R0, fmin))
    return st[4], st[5]


def _solve_one(p, centers, radii, u, seeds_u, opts):
    """Indices of the best ``n_starts`` seeds for one point: seeds_u (K, n, 3) are the seed
    rotations applied to the u_i."""
    w = p - centers
    vals = radii - safe_norm(w[None] + seeds_u)  # (K, n)
    vmin = jnp.min(vals, -1)
    top, idx = jax.lax.top_k(vmin, opts.n_starts)
    del top
    return idx


def _optimize(p, centers, radii, u, seeds, opts):
    seeds_u = jnp.einsum("kab,ib->kia", seeds, u)
    idx = _solve_one(p, centers, radii, u, seeds_u, opts)
    step0 = (8 * jnp.pi**2 / seeds.shape[0]) ** (1 / 3) / 2

    def one(R0):
        R, _ = _refine(R0, p, centers, radii, u, step0, opts.n_iter)
        return _newton(R, p, centers, radii, u, opts.n_newton)

    Rs, fs = jax.vmap(one)(seeds[idx])
    best = jnp.argmax(fs)
    return fs[best], Rs[best]


def _active_lambda(R, p, centers, radii, u):
    f, g = _fvals(R, p, centers, radii, u)
    scale = jnp.max(radii) + jnp.max(safe_norm(u)) + 1e-30
    active = f - jnp.min(f) <= 1e-6 * scale
    return _min_norm_hull(g, active), f


def _margin_core(p, centers, radii, u, opts):
    """M(p) with Danskin derivatives: the optimizer runs on stop-gradient inputs (so no
    derivative is traced through its loops, and ``grad`` compiles it once, not twice), and
    the derivative comes from ``sum_i lam_i f_i(R*)`` at the fixed maximizer R* and KKT
    multipliers lam, whose value is replaced by the optimizer's (equal at the optimum).
    Everything runs in the hand's length unit s (M(p) = s M(p/s) for the hand scaled by 1/s)."""
    sg = jax.lax.stop_gradient
    scale, p, centers, radii, u = _in_unit(p, centers, radii, u)
    seeds = _seed_cache(opts.n_seeds, radii.dtype)
    args = (sg(p), sg(centers), sg(radii), sg(u))
    m, R = _optimize(*args, seeds, opts)
    lam, _ = _active_lambda(R, *args)
    lin = jnp.dot(lam, _fvals(R, p, centers, radii, u)[0])
    # (a point ~1e154 hand sizes away: every f_i is -inf and lam·f NaN; its margin is -inf)
    return jnp.where(m == -jnp.inf, -jnp.inf, scale * (m + (lin - sg(lin))))


@functools.cache
def _seed_cache_np(n):
    return rotation_grid(n)


def _seed_cache(n, dtype=None):
    arr = _seed_cache_np(n)
    return jnp.asarray(arr if dtype is None else arr.astype(dtype))


def spatial_workspace_margin(
    points: Float[ArrayLike, "*batch 3"],
    hand: SpatialHand,
    *,
    optimizer: MarginOptimizer = MarginOptimizer(),  # noqa: B008 (immutable modules)
) -> Float[Array, "*batch"]:
    """The workspace margin `M(p) = max_R min_i (r_i - |p + R u_i - O_i|)` at palm points `p`.

    Paper section 3, spatial hands (Figs. 11-13): `p`, the palm position of the object point
    `q`, is in the total workspace iff `M(p) >= 0`. The maximum over SO(3) is found by seeding,
    a proximal bundle ascent and a Newton polish on the KKT system of the active fingers (see
    the module `kerrjax._workspace.spatial`). The value is attained by a rotation, so it is
    never above the true maximum: a point reported inside is inside. Jittable, vmappable (over
    points and hands) and differentiable in the points and in every field of the hand
    (Danskin's theorem, no differentiation through the optimizer's loop). Never NaN: zero
    radii and coincident contacts are fine.

    **Arguments:**

    - `points`: palm points `p`, shape `(..., 3)`, any batch shape [length].
    - `hand`: a `SpatialHand` of any number of fingers `n >= 2`.
    - `optimizer`: the maximization over SO(3), a `MarginOptimizer` (seeds, starts, ascent and
        Newton steps; static).

    **Returns:**

    The margins, shape `points.shape[:-1]` [length].

    **Working range:**

    As for `kerrjax.planar_workspace_margin`: `M` is homogeneous of degree 1 in length and the
    optimizer runs in the hand's own unit (a power of two near its largest radius or `|u_i|`
    component; exact), so scaling every length of the hand and the points by a power of two
    scales the margins by it exactly, for hands whose largest length is in `[1e-300, 1e300]`
    (points farther than ~1e150 hand sizes from the fingertip balls get `-inf`, their true
    margin being below -1e150 hand sizes; its gradient is not defined there). See
    docs/design/working-range.md.

    **Raises:**

    `ValueError` if `points` is not of shape `(..., 3)`.
    """
    return on_points(_vmargin(optimizer), points, hand, flatten=True)


@functools.cache
def _vmargin(opts):
    def margins(p, c, r, u):
        return jax.vmap(lambda p: _margin_core(p, c, r, u, opts))(p)

    def run(p, c, r, u):
        # points sharded on explicit mesh axes: each device solves its own points
        return map_shards(lambda _, *a: margins(*a), p.shape[0], [True] + [False] * 3, p, c, r, u)

    # (and a batch of hands sharded so: each device solves its own hands)
    return fast_jit(shardable(run), key=("margin", opts))


def spatial_workspace_member(
    points: Float[ArrayLike, "*batch 3"],
    hand: SpatialHand,
    *,
    optimizer: MarginOptimizer = MarginOptimizer(),  # noqa: B008 (immutable modules)
) -> Bool[Array, "*batch"]:
    """Membership of palm points in the total workspace of a spatial hand (paper section 3):
    `spatial_workspace_margin(points, hand, optimizer=optimizer) >= 0`, with the same
    arguments, shape `points.shape[:-1]`. A point reported inside is inside (the margin is
    attained)."""
    return spatial_workspace_margin(points, hand, optimizer=optimizer) >= 0


def spatial_shell_bounds(
    points: Float[ArrayLike, "*batch 3"], hand: SpatialHand
) -> Float[Array, "*batch"]:
    """The upper bound `min_i (r_i - | |p - O_i| - d_i |)` of the workspace margin: the shells
    S1-S3 of paper section 3 (`d_i = |u_i|`).

    Each term is finger `i`'s best margin ignoring the others (`q`, `C_i`, `O_i` collinear), so
    the workspace lies inside every spherical shell `d_i - r_i <= |p - O_i| <= d_i + r_i`.
    Cheap; used to skip grid points far outside the workspace. Jittable, vmappable,
    differentiable. Its norms are scaled (`scaled_norm`), so it neither overflows nor
    underflows for lengths in `[1e-300, 1e300]`.

    **Arguments:**

    - `points`: palm points `p`, shape `(..., 3)` [length].
    - `hand`: a `SpatialHand`.

    **Returns:**

    The bounds, shape `points.shape[:-1]` [length].

    **Raises:**

    `ValueError` if `points` is not of shape `(..., 3)`.
    """
    p = check_points("points", points, 3)[..., None, :]
    d = scaled_norm(hand.offsets)
    return jnp.min(hand.radii - jnp.abs(scaled_norm(p - hand.centers) - d), -1)


def spatial_workspace_volume_smooth(
    hand: SpatialHand,
    *,
    x: Float[ArrayLike, " nx"],
    y: Float[ArrayLike, " ny"],
    z: Float[ArrayLike, " nz"],
    temperature: float | Float[ArrayLike, ""] | None = None,
    chunk: int = 4096,
    optimizer: MarginOptimizer = MarginOptimizer(),  # noqa: B008 (immutable modules)
) -> Float[Array, ""]:
    """Smoothed workspace volume `sum_p sigmoid(M(p) / tau) hx hy hz` over the grid `x` by `y`
    by `z` (`M` the margin of `spatial_workspace_margin`).

    A differentiable surrogate of the volume of the workspace of paper section 3 for hand
    design (the paper has no design objective). Jittable, vmappable and differentiable in every
    field of the hand: the gradient of each grid margin is Danskin's (KKT multipliers of the
    active fingers at the optimal rotation), so no derivative goes through the optimizer's
    loop. As `tau` and the spacing go to 0 it tends to the volume (at a fixed grid, `tau -> 0`
    gives the voxel count `h^3 #{M >= 0}`; with `tau` proportional to `h` the bias falls like
    `h^2`).

    **Arguments:**

    - `hand`: a `SpatialHand` of any number of fingers `n >= 2`.
    - `x`, `y`, `z`: uniform grid axes covering the workspace with a few cells to spare (e.g.
        the axes of `spatial_workspace`), shapes `(nx,)`, `(ny,)`, `(nz,)`, at least 2 points
        each, strictly increasing [length]; their lengths fix the shapes (static).
    - `temperature`: `tau` [length]; default a quarter of the largest grid spacing `h` (then
        the sigmoid's slope at the boundary, `1 / (4 tau) = 1 / h`, is that of the fraction of
        a cell inside the workspace).
    - `chunk`: grid points per batch (`lax.map`), which bounds the memory.
    - `optimizer`: the margin's `MarginOptimizer` (static).

    **Returns:**

    The smoothed volume, a scalar [length^3]. Degenerate hands give finite values and
    gradients (an empty workspace gives ~0, a zero radius only far-negative margins). NaN if a
    traced `temperature` (under `jit`, `vmap`, `grad`) is not positive and finite (a concrete
    one raises instead).

    **Raises:**

    `ValueError` if an axis is not one-dimensional or has fewer than 2 points, if a concrete
    axis is not finite and strictly increasing, if a concrete `temperature` is not finite and
    `> 0` (0 gives NaN, a negative one a volume larger than the grid), or if `chunk` is not an
    integer `>= 1`.
    """
    centers, radii, u = hand.centers, hand.radii, hand.offsets
    dt = radii.dtype
    axes = [check_shape(n, a, (None,)).astype(dt) for n, a in (("x", x), ("y", y), ("z", z))]
    for name, a in zip("xyz", axes, strict=True):
        check_increasing(name, a)
    chunk = check_integer("chunk", chunk, 1)
    hs = [a[1] - a[0] for a in axes]
    hmax = jnp.maximum(jnp.maximum(hs[0], hs[1]), hs[2])
    if temperature is None:
        return _smooth_volume(optimizer, chunk)(centers, radii, u, *axes, hmax / 4)
    tau = jnp.asarray(check_positive("temperature", temperature), dt)
    vol = _smooth_volume(optimizer, chunk)(centers, radii, u, *axes, tau)
    return jnp.where(jnp.isfinite(tau) & (tau > 0), vol, jnp.nan)


@functools.cache
def _smooth_volume(opts, chunk):
    """Jitted core of the smoothed volume (cached, so eager calls reuse the compilation)."""

    def run(centers, radii, u, x, y, z, tau):
        grid = jnp.stack(jnp.meshgrid(x, y, z, indexing="ij"), -1).reshape(-1, 3)

        def one(p):
            return jax.nn.sigmoid(_margin_core(p, centers, radii, u, opts) / tau)

        vals = jax.lax.map(one, grid, batch_size=min(chunk, grid.shape[0]))
        return jnp.sum(vals) * (x[1] - x[0]) * (y[1] - y[0]) * (z[1] - z[0])

    # (a batch of hands sharded on explicit mesh axes: each device takes its own hands)
    return fast_jit(shardable(run))


def _optimize_batch_impl(pts, centers, radii, u, opts):
    scale, pts, centers, radii, u = _in_unit(pts, centers, radii, u)  # (see `_margin_core`)
    seeds = _seed_cache(opts.n_seeds, radii.dtype)

    def one(p):
        m, R = _optimize(p, centers, radii, u, seeds, opts)
        lam, f = _active_lambda(R, p, centers, radii, u)
        return m * scale, R, f * scale

    return jax.vmap(one)(pts)


@functools.cache
def _optimize_batch(opts):
    """`_optimize_batch_impl` for `opts`, jitted (stored by the command: see fast_jit)."""
    return fast_jit(
        lambda pts, c, r, u: _optimize_batch_impl(pts, c, r, u, opts), key=("optimize", opts)
    )


# The batch sizes of the host-side loops over points: each compiles the optimizer once (~4 s),
# so a loop runs batches of one of these few sizes, the last one padded.
_BUCKETS = (1 << 10, 1 << 13, 1 << 16)


def _batch_size(n: int, chunk: int = 1 << 16, devices: int = 1) -> int:
    """The batch size of a loop over `n` points: the largest bucket not above `n` (the smallest
    for fewer points), so that at most one batch is padding; at most `chunk`; a multiple of
    `devices` (an even split)."""
    size = max((b for b in _BUCKETS if b <= n), default=_BUCKETS[0])
    size = int(min(chunk, size))
    return -(-size // devices) * devices


def _in_batches(run, pts: np.ndarray, size: int):
    """`run(batch, n_real)` over `pts` in batches of `size` points (the last padded with copies
    of its first point; `n_real` of each batch are real), its outputs (a tuple of arrays with
    the batch axis first) cut to the real points and joined as NumPy arrays. `run` is called
    once per batch, in order, so it may also report each one."""
    outs = []
    for s in range(0, len(pts), size):
        part = pts[s : s + size]
        n_real = len(part)
        if n_real < size:
            part = np.concatenate([part, np.repeat(part[:1], size - n_real, axis=0)])
        outs.append([np.asarray(o)[:n_real] for o in run(part, n_real)])
    return [np.concatenate(o) for o in zip(*outs, strict=True)]


@functools.cache
def _optimize_spread(opts, mesh):
    """`_optimize_batch` with its points split over the devices of `mesh`."""
    return sharded(
        lambda pts, c, r, u: _optimize_batch_impl(pts, c, r, u, opts),
        mesh,
        in_axes=(0, None, None, None),
    )


class SpatialWorkspace(eqx.Module):
    """A spatial hand workspace on a grid (paper section 3, Fig. 11).

    **Fields:**

    - `volume`: the volume of the workspace [length^3], from the closed marching-cubes mesh
        (divergence theorem).
    - `verts`: the mesh vertices, shape `(nv, 3)` [length]; `faces`: its triangles, shape
        `(nf, 3)`, outward normals.
    - `x`, `y`, `z`: the grid axes [length].
    - `margin`: the margin on the grid, shape `(nx, ny, nz)` (indexing "ij") [length];
        far-outside points hold the shell upper bound (`spatial_shell_bounds`) instead of the
        exact margin.
    - `member`: `margin >= 0`, shape `(nx, ny, nz)`.
    - `n_exact`: the number of grid points whose margin was computed by optimization.
    - `result`: a `WorkspaceResults`: `successful` or `empty`.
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
    result: WorkspaceResults


def _margin_on_grid(lo, hi, resolution, padding, chunk, hand, opts, mesh, bar):
    """Margin on a padded cubic grid over [lo, hi]; far-outside points keep the shell bound.
    Each batch of points is split over the devices of `mesh`; `bar` (`progress_bar`) counts
    the points solved."""
    centers, radii, u = hand.centers, hand.radii, hand.offsets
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
    bar.add_total(len(need))
    # Batches of 2^10, 2^13 or 2^16 points (`_batch_size`), at most ``chunk``.
    size = _batch_size(len(need), chunk, mesh.devices.size)
    # (on the default device alone the unsharded program, which the command stores: fast_jit)
    alone = mesh.devices.size == 1 and mesh.devices.flat[0] == jax.devices()[0]
    run = _optimize_batch(opts) if alone else _optimize_spread(opts, mesh)

    def solve(idx, n_real):
        ii, jj, kk = np.unravel_index(idx[:, 0], shape)
        m, _, _ = run(jnp.asarray(np.stack([x[ii], y[jj], z[kk]], -1)), centers, radii, u)
        bar.update(n_real)
        return (m,)

    if len(need):
        (margin[need],) = _in_batches(solve, need[:, None], size)
    return (x, y, z), h, margin.reshape(shape), len(need)


def spatial_workspace(
    hand: SpatialHand,
    *,
    resolution: int = 48,
    padding: int = 2,
    chunk: int = 32768,
    optimizer: MarginOptimizer = MarginOptimizer(),  # noqa: B008 (immutable modules)
    mesh: jax.sharding.Mesh | None = None,
    progress: ProgressLike = "auto",
) -> SpatialWorkspace:
    """The total workspace of a spatial hand with spherical fingertip workspaces.

    Paper section 3, Fig. 11. The margin (`spatial_workspace_margin`) is evaluated on a cubic
    grid over the intersection of the outer balls (radius `d_i + r_i` about `O_i`), padded by
    `padding` cells. Grid points whose shell bound (`spatial_shell_bounds`) is below
    `-2 sqrt(3) h` cannot be next to the boundary (the margin is 1-Lipschitz) and keep the
    bound; the rest are solved in batches of at most `chunk` points, so memory is bounded by
    the chunk, not the grid. Marching cubes (scikit-image) gives a closed mesh and the
    divergence theorem its volume.

    Not jittable: the grid box, the set of points that need the optimizer and the mesh all
    depend on the data, and marching cubes runs in NumPy. The jittable, vmappable,
    differentiable cores are `spatial_workspace_margin` (on any fixed batch of points) and,
    for a differentiable volume, `spatial_workspace_volume_smooth` on a fixed grid (e.g. this
    function's `x, y, z`).

    **Arguments:**

    - `hand`: a `SpatialHand` of any number of fingers `n >= 2`.
    - `resolution`: cells along the longest side of the box.
    - `padding`: extra cells on every side.
    - `chunk`: points per optimization batch.
    - `optimizer`: the margin's `MarginOptimizer` (static).
    - `mesh`: the devices each batch is split over, a 1-D `jax.sharding.Mesh`; default every
        device of this process (`jax.local_devices()`; several CPU devices need
        `XLA_FLAGS=--xla_force_host_platform_device_count=D` before JAX starts). The answer
        does not depend on it.
    - `progress`: report progress from the host-side loop: `"auto"` (a tqdm bar when the call
        is eager and standard error is a terminal or a Jupyter kernel runs it, else nothing),
        `True` (a tqdm bar on standard error), `False`/`None` (nothing), or a callable, called
        as `progress(done, total)` after each piece of work. Off under a trace (`jit`, `vmap`,
        `grad`). The answer does not depend on it. Here a piece is a grid point solved by the
        optimizer; `total` grows as each pass (the coarse passes on the box, then the fine
        grid) finds its points.

    **Returns:**

    A `SpatialWorkspace`. An empty workspace gives volume 0, an empty mesh and
    `result == WorkspaceResults.empty`.

    **Raises:**

    `ValueError` if `resolution` or `chunk` is not an integer `>= 1`, `padding` not an
    integer `>= 1` (so that the mesh closes), or `progress` not one of its values.
    """
    resolution = check_integer("resolution", resolution, 1)
    padding = check_integer("padding", padding, 1)
    chunk = check_integer("chunk", chunk, 1)
    progress = check_progress(progress)
    mesh = local_mesh(mesh)
    traced = not eager(hand)
    with progress_bar(progress, 0, "spatial workspace", unit="pt", traced=traced) as bar:
        return _spatial_workspace(hand, resolution, padding, chunk, optimizer, mesh, bar)


def _spatial_workspace(hand, resolution, padding, chunk, optimizer, mesh, bar):
    """`spatial_workspace` with checked arguments; `bar` counts the points solved."""
    from skimage import measure

    box = outer_box(hand)
    empty = SpatialWorkspace(
        0.0,
        np.zeros((0, 3)),
        np.zeros((0, 3), int),
        np.zeros(0),
        np.zeros(0),
        np.zeros(0),
        np.zeros((0, 0, 0)),
        np.zeros((0, 0, 0), bool),
        0,
        workspace_result(False),
    )
    if box is None:
        return empty
    # Coarse pass on the box of the outer balls, then the fine grid on the box of the points
    # that can be within reach of W (the margin is 1-Lipschitz in p).
    coarse = max(12, min(24, resolution // 3))
    lo, hi = box
    for _ in range(4):
        (xc, yc, zc), hc, mc, _ = _margin_on_grid(
            lo, hi, coarse, 1, chunk, hand, optimizer, mesh, bar
        )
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
    (x, y, z), h, margin, n_exact = _margin_on_grid(
        lo, hi, resolution, padding, chunk, hand, optimizer, mesh, bar
    )
    member = margin >= 0
    if not member.any():
        return SpatialWorkspace(
            0.0,
            np.zeros((0, 3)),
            np.zeros((0, 3), int),
            x,
            y,
            z,
            margin,
            member,
            n_exact,
            workspace_result(False),
        )
    verts, faces, _, _ = measure.marching_cubes(margin, 0.0, spacing=(h, h, h))
    verts = verts + np.array([x[0], y[0], z[0]])
    volume = mesh_volume(verts, faces)
    return SpatialWorkspace(
        abs(volume), verts, faces, x, y, z, margin, member, n_exact, workspace_result(True)
    )


def mesh_volume(verts: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume of a closed triangle mesh (divergence theorem)."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    return float(np.sum(np.einsum("ij,ij->i", a, np.cross(b, c))) / 6.0)


def spatial_boundary_labels(
    points: Float[ArrayLike, "m 3"],
    hand: SpatialHand,
    *,
    tol: float = 1e-6,
    optimizer: MarginOptimizer = MarginOptimizer(),  # noqa: B008 (immutable modules)
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which of the surfaces S1-S7 of paper section 3 (Figs. 11-13) each boundary point lies
    on, from the active fingers at the optimal rotation: one active finger `i` gives `S_i`
    (`i = 1, 2, 3`); two active fingers `j, k` give S4 (2, 3), S5 (1, 3), S6 (1, 2); all three
    give S7.

    The labels are those of the paper's three-finger hand. Not jittable (NumPy output for mesh
    vertices); the S7 surface derived from the Fig. 13 mechanism is `s7_surface`.

    **Arguments:**

    - `points`: boundary points, e.g. the `verts` of a `SpatialWorkspace`, shape `(m, 3)`
        [length].
    - `hand`: a three-finger `SpatialHand`.
    - `tol`: a finger is active if its margin is within `tol` times the hand size
        (`max r_i + max d_i`) of the smallest.
    - `optimizer`: the margin's `MarginOptimizer` (static).

    **Returns:**

    `(labels, R, f)` as NumPy arrays: the labels in `1..7`, shape `(m,)`; the optimal
    rotations, shape `(m, 3, 3)`; the finger margins there, shape `(m, 3)` [length].

    **Raises:**

    `ValueError` unless the hand has three fingers, or if `tol` is not finite and `>= 0`.
    """
    require_fingers(hand, 3, "the S1-S7 labels of Figs. 11-13")
    check_nonnegative("tol", tol)
    centers, radii, u = hand.centers, hand.radii, hand.offsets
    verts = np.asarray(points, float).reshape(-1, 3)
    if len(verts) == 0:
        return np.zeros(0, int), np.zeros((0, 3, 3)), np.zeros((0, 3))
    # (in batches of a few fixed sizes: a mesh of any size compiles no new program)
    R, f = _in_batches(
        lambda pts, _: _optimize_batch(optimizer)(jnp.asarray(pts), centers, radii, u)[1:],
        verts,
        _batch_size(len(verts)),
    )
    scale = float(np.max(np.asarray(radii)) + np.max(np.linalg.norm(np.asarray(u), axis=1)))
    act = f - f.min(1, keepdims=True) <= tol * scale
    code = act[:, 0] * 1 + act[:, 1] * 2 + act[:, 2] * 4
    table = np.array([0, 1, 2, 6, 3, 5, 4, 7])
    return table[code], np.asarray(R), f


_PAIR_LABEL = {(1, 2): 4, (0, 2): 5, (0, 1): 6}


def pair_surface_meridian(
    hand: SpatialHand, pair: tuple[int, int] = (1, 2), n: int = 2000
) -> tuple[list[np.ndarray], int]:
    """The meridian curve of the surface S_k (k = 4, 5, 6) of paper section 3 (Fig. 12).

    With contacts `i` and `j` on their spheres and the third ignored, the bounding surface is
    swept when `O_i`, `O_j`, `C_i`, `C_j` and `q` are coplanar: `q` then traces the coupler
    curve of the planar four-bar (ground `|O_iO_j|`, cranks `r_i`, `r_j`, coupler `|C_iC_j|`)
    with `q` on either side of the line `C_iC_j` (the "near" and "far" curves), revolved about
    the line `O_iO_j`. Not jittable (NumPy output); the jittable core is `coupler_curve`.

    **Arguments:**

    - `hand`: a three-finger `SpatialHand`.
    - `pair`: the two fingers `(i, j)`, 0-based.
    - `n`: samples per curve.

    **Returns:**

    `(curves, label)`: a list of `(m, 2)` polylines of (axial coordinate along `O_i -> O_j`
    measured from `O_i`, distance from the axis) [length], NaN where the linkage cannot be
    assembled (NaN rows separate pieces; nothing else is NaN), and the paper's index `k`.

    **Raises:**

    `ValueError` unless the hand has three fingers, `pair` is two distinct finger indices in
    `{0, 1, 2}`, and `n` is an integer `>= 2`.
    """
    require_fingers(hand, 3, "the surfaces S4-S6 of Fig. 12")
    if tuple(sorted(pair)) not in _PAIR_LABEL:
        raise ValueError(f"`pair` must be two distinct fingers of (0, 1, 2), got {pair!r}")
    n = check_integer("n", n, 2)
    centers, radii, u = hand.centers, hand.radii, hand.offsets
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
        hand2 = PlanarHand(
            jnp.array([[0.0, 0.0], [g, 0.0]]),
            jnp.array([float(radii[i]), float(radii[j])]),
            jnp.array([[0.0, 0.0], [L, 0.0]]),
            jnp.array([a, side * h]),
        )
        for crank in (0, 1):
            pts, ok, _ = coupler_curve(hand2, n=n, crank=crank)
            pts = np.where(np.asarray(ok)[..., None], np.asarray(pts), np.nan)
            for b in range(2):
                curves.append(np.stack([pts[b, :, 0], np.abs(pts[b, :, 1])], -1))
    return curves, _PAIR_LABEL[(min(i, j), max(i, j))]


def distance_to_pair_surface(points, hand: SpatialHand, pair=(1, 2), n: int = 1500):
    """Distance of points (m, 3) to the revolved coupler surface S_k of ``pair`` [length]
    (the distance to a surface of revolution is the distance in the meridian half-plane)."""
    curves, _ = pair_surface_meridian(hand, pair, n)
    c = np.asarray(hand.centers)
    e = (c[pair[1]] - c[pair[0]]) / np.linalg.norm(c[pair[1]] - c[pair[0]])
    rel = np.asarray(points) - c[pair[0]]
    zp = rel @ e
    rp = np.linalg.norm(rel - zp[:, None] * e, axis=1)
    dist = point_segment_distance(np.stack([zp, rp], -1), curves)
    return dist
