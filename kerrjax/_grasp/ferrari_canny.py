"""The Ferrari–Canny ε quality metric of a grasp: the radius of the largest origin-centred ball in
the grasp wrench space of unit normal forces (Ferrari & Canny, ICRA 1992).

**Primitive wrenches.** Each contact i, at `p_i` with frame `(t_x, t_y, n)` (columns, n the unit
inward normal), contributes the wrenches `(f, m / ρ)` of a unit normal force at the edges of its
friction pyramid, inscribed in the Coulomb cone (the K-facet pyramid of
`kerrjax.friction_constraints`):

| model            | primitives (force f; moment m)                                        |
|------------------|-----------------------------------------------------------------------|
| `"frictionless"` | 1: `(n; p × n)`                                                       |
| `"point"`        | K: `(f_j; p × f_j)`, `f_j = n + μ (cos φ_j t_x + sin φ_j t_y)`        |
| `"soft"`         | K + 2: the K point-contact ones, then `(n; p × n ± μ_t n)`            |

(`φ_j = 2πj/K`.)

ρ (`torque_scale`, length units) makes moments commensurate with forces; by default it is the
largest distance of a contact from the object origin. A soft finger's torsion primitives are the
extreme torsions `±μ_t c_n` at zero tangential force (eq. 8 of Kerr & Roth with `c_n = 1`); the
K friction edges carry no torsion.

**Wrench spaces.** `norm="L1"` (the sum of the normal forces bounded by 1): the convex hull of the
union of every contact's primitives. `norm="Linf"` (each normal force 1): the convex hull of their
Minkowski sum, i.e. the Minkowski sum of the contacts' primitive hulls, whose points are the sums
`Σ_i w_{i, j_i}` of one primitive per contact (Π_i K_i points, at most `MAX_MINKOWSKI_POINTS`:
four soft contacts with K = 8 give 10⁴).

ε is the distance from the origin to the nearest facet of the wrench space when the origin is
strictly inside it, else 0; equivalently `ε = max(0, min_{|u|=1} h(u))` with h the support
function, `h(u) = max_j u·w_j` (L1) or `Σ_i max_j u·w_ij` (Linf).
"""

import functools
import itertools
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.results import RESULTS, result_from_code
from .._core.types import Array, ArrayLike, Float, Int
from .._core.validation import as_float, check_shape, is_traced
from .contacts import contact_models
from .grasp_matrix import PerContact, _per_contact

__all__ = [
    "MAX_MINKOWSKI_POINTS",
    "FerrariCanny",
    "FerrariCannyResults",
    "ferrari_canny",
    "ferrari_canny_exact",
]

#: The largest number of Minkowski-sum points (Π_i K_i) that `norm="Linf"` enumerates.
MAX_MINKOWSKI_POINTS = 10_000

_NORMS = ("L1", "Linf")


class FerrariCannyResults(RESULTS):  # pyright: ignore[reportGeneralTypeIssues]
    """Result codes of `ferrari_canny`, extending `kerrjax.RESULTS` (`successful`, `nonfinite`,
    `max_steps_reached`).

    `FerrariCannyResults[sol.result]` is the human-readable message of a result.
    """

    not_inside = (
        "The origin is not strictly inside the grasp wrench space (it lies outside or on its "
        "boundary, or the space is not full-dimensional): the grasp is not force closure and "
        "ε = 0."
    )
    invalid_value = (
        "A traced mu or mu_t is negative, or a traced torque_scale is not positive: ε = 0."
    )


class FerrariCanny(eqx.Module):
    """The answer of `ferrari_canny`.

    **Fields:**

    - `epsilon`: ε, the radius of the largest origin-centred ball in the grasp wrench space, shape
      `()` (force units, moments divided by ρ). 0 unless `result` is `successful` or
      `max_steps_reached`; never NaN.
    - `direction`: a unit 6-vector (force; moment / ρ), shape `(6,)`. When successful, the
      outward normal of the nearest facet: the wrench direction in which the grasp is weakest
      (`ε · direction` is the point where the ball touches the facet). For `not_inside`, a
      direction `u` with `max_w u·w <= 0` (up to rounding) where one was found (the grasp cannot
      produce any wrench with a positive component along `u`), else the nearest facet's normal;
      for `nonfinite` and `invalid_value`, `e_1`.
    - `facet`: the indices of six affinely independent points spanning the nearest facet, shape
      `(6,)`: rows of the primitives stacked contact after contact in the order of the module
      table (L1), or indices of the Minkowski sums (Linf) in row-major order over the contacts
      (contact 0 slowest: index `Σ_i j_i Π_{l > i} K_l`). Meaningful when successful.
    - `result`: a `kerrjax.FerrariCannyResults` code.
    """

    epsilon: Float[Array, ""]
    direction: Float[Array, "6"]
    facet: Int[Array, "6"]
    result: FerrariCannyResults


# --------------------------------------------------------------------------------------------
# Arguments and primitive wrenches


def _check_options(facets, norm) -> int:
    if isinstance(facets, bool) or not isinstance(facets, int | np.integer) or facets < 3:
        raise ValueError(f"`facets` must be an integer >= 3, got {facets!r}")
    if norm not in _NORMS:
        raise ValueError(f"`norm` must be 'L1' or 'Linf', got {norm!r}")
    return int(facets)


def _set_sizes(models, K) -> list[int]:
    return [1 if m == "frictionless" else K if m == "point" else K + 2 for m in models]


def _check_minkowski(sizes) -> None:
    total = int(np.prod(sizes))
    if total > MAX_MINKOWSKI_POINTS:
        raise ValueError(
            f"`norm='Linf'` enumerates the Minkowski sum of the contacts' primitives, "
            f"{' x '.join(map(str, sizes))} = {total} points here: it must be at most "
            f"{MAX_MINKOWSKI_POINTS} (use fewer contacts or `facets`, or norm='L1')"
        )


def _arguments(positions, frames, model, mu, mu_t, torque_scale):
    """Shapes checked, the models normalized, every array in one float dtype."""
    p = as_float(positions)
    check_shape("positions", p, (None, 3))
    k = p.shape[0]
    if k == 0:
        raise ValueError("`positions` must hold at least one contact, got shape (0, 3)")
    R = as_float(frames)
    check_shape("frames", R, (k, 3, 3))
    models = contact_models(model, k)
    mu = _per_contact("mu", mu, k)
    if mu_t is None:
        if "soft" in models:
            raise ValueError("`mu_t` must be given when a contact is 'soft', got None")
        mu_t = jnp.zeros((k,), mu.dtype)
    else:
        mu_t = _per_contact("mu_t", mu_t, k)
    rho = None
    if torque_scale is not None:
        rho = as_float(torque_scale)
        check_shape("torque_scale", rho, ())
    dt = jnp.result_type(p, R, mu, mu_t, *(() if rho is None else (rho,)))
    p, R, mu, mu_t = (x.astype(dt) for x in (p, R, mu, mu_t))
    rho = None if rho is None else rho.astype(dt)
    for name, x, positive in (
        ("mu", mu, False),
        ("mu_t", mu_t, False),
        ("torque_scale", rho, True),
    ):
        if x is None or is_traced(x):
            continue
        xn = np.asarray(x)
        bad = xn[np.isfinite(xn)]
        if (bad <= 0).any() if positive else (bad < 0).any():
            raise ValueError(
                f"`{name}` must be {'positive' if positive else 'nonnegative'}, got {xn}"
            )
    return p, R, models, mu, mu_t, rho


def _primitive_sets(p, R, models, mu, mu_t, K, rho) -> list[Array]:
    """Each contact's primitive wrenches `(f; m / ρ)`, shape `(K_i, 6)` (the module table)."""
    phi = 2.0 * np.pi * np.arange(K) / K
    c, s = jnp.asarray(np.cos(phi), p.dtype), jnp.asarray(np.sin(phi), p.dtype)
    out = []
    for i, name in enumerate(models):
        tx, ty, n = R[i, :, 0], R[i, :, 1], R[i, :, 2]
        if name == "frictionless":
            f = n[None, :]
        else:
            f = n[None, :] + mu[i] * (c[:, None] * tx[None, :] + s[:, None] * ty[None, :])
        m = jnp.cross(p[i][None, :], f)
        if name == "soft":
            f = jnp.concatenate([f, n[None, :], n[None, :]])
            pn = jnp.cross(p[i], n)
            m = jnp.concatenate([m, (pn + mu_t[i] * n)[None, :], (pn - mu_t[i] * n)[None, :]])
        out.append(jnp.concatenate([f, m / rho], axis=1))
    return out


def _points(sets, norm) -> Array:
    """The points whose hull is the wrench space: the union (L1) or the Minkowski sums (Linf)."""
    if norm == "L1":
        return jnp.concatenate(sets)
    acc = sets[0]
    for S in sets[1:]:
        acc = (acc[:, None, :] + S[None, :, :]).reshape(-1, 6)
    return acc


# --------------------------------------------------------------------------------------------
# The jittable search: a facet walk on the polar polytope, from the best sampled directions
#
# The wrench space is H = conv{w_j}; with the origin inside, its polar P = {v : w_j·v <= 1 ∀j}
# is a bounded polytope whose vertices are the facet normals of H scaled by 1/distance (the
# facet {x : v·x = 1} is at distance 1/|v|). So ε = 1 / max_{v ∈ P} |v|: a convex function
# maximized over a polytope, at a vertex. From v₀ = u / h(u) (on P's boundary, |v₀| = 1/h(u)) the
# walk (1) moves inside the face of the tight constraints, along the projection of v onto their
# null space, until a new constraint is tight, five times, reaching a vertex (a facet of H); then
# (2) pivots like the simplex method: with the facet's points M (6 × 6, rows) and its foot point
# x = v / |v|² = Mᵀλ (Σλ = 1), if some λ_i < 0 the edge `M d = -e_i` raises |v| (v·d = -λ_i |v|²
# > 0) and leads to the adjacent facet. Every step is nondecreasing in |v|, so each walk ends at
# a facet no farther than h(u) whose foot lies inside it: a local minimum of the facet distance.
# A direction in which no constraint blocks is a ray of P: the origin is not strictly inside H.


@functools.cache
def _sphere_directions(num: int) -> np.ndarray:
    """A fixed quasi-uniform set of `num` unit vectors of R⁶: the 12 axes ±e_i, the 64 diagonals
    (±1, …, ±1)/√6, and seeded Gaussian directions, spread by a few repulsion steps."""
    axes = np.concatenate([np.eye(6), -np.eye(6)])
    diag = np.array(list(itertools.product((-1.0, 1.0), repeat=6))) / np.sqrt(6.0)
    fixed = np.concatenate([axes, diag])[:num]
    rng = np.random.default_rng(20240601)
    X = rng.normal(size=(max(num - len(fixed), 0), 6))
    X /= np.linalg.norm(X, axis=1, keepdims=True)
    for _ in range(8):  # push each random point away from its nearest neighbours
        allp = np.concatenate([fixed, X])
        G = X @ allp.T
        np.fill_diagonal(G[:, len(fixed) :], -np.inf)
        near = np.argsort(-G, axis=1)[:, :6]
        push = (X[:, None, :] - allp[near]).sum(1)
        X = X + 0.05 * push
        X /= np.linalg.norm(X, axis=1, keepdims=True)
    return np.concatenate([fixed, X])


_NEIGHBOURS = 12


@functools.cache
def _neighbours(num: int, count: int) -> np.ndarray:
    """The `count` nearest neighbours of each of the `_sphere_directions(num)`, shape
    `(num, count)`."""
    U = _sphere_directions(num)
    G = U @ U.T
    np.fill_diagonal(G, -np.inf)
    return np.argsort(-G, axis=1)[:, :count].astype(np.int32)


def _tolerances(dtype):
    """`(piv, lam, inside)`: a point blocks a unit direction d only if its distance from the span
    of the tight points along d exceeds `piv |w|` (smaller would be rounding: e.g. a fourth
    primitive of a point contact lies in the span of three others, exactly); a facet is the local
    optimum when its foot's barycentric coordinates are >= -lam; the origin counts as inside when
    ε and every sampled h(u) exceed `inside · max|w|`."""
    eps = float(jnp.finfo(dtype).eps)
    return eps**0.625, 1e3 * eps, 1e3 * eps


def _ratio(W, wnorm, v, d, ok, piv):
    """The first point met along `v + t d` (d unit), among those marked `ok`: `(t, j, blocked)`.
    Near-ties (degenerate vertices) go to the smallest index, as Bland's rule needs."""
    s = W @ d
    slack = jnp.maximum(1.0 - W @ v, 0.0)
    ok = ok & (s > piv * wnorm)
    t = jnp.where(ok, slack / jnp.where(ok, s, 1.0), jnp.inf)
    t_min = jnp.min(t)
    tie = ok & (t <= t_min + 1e3 * jnp.finfo(W.dtype).eps * (jnp.linalg.norm(v) + t_min))
    j = jnp.argmax(tie)
    return jnp.where(ok[j], t[j], 0.0), j.astype(jnp.int32), ok[j]


_RUNNING, _OPTIMAL, _UNBOUNDED = 0, 1, 2


def _walk(W, wnorm, u, max_pivots: int):
    """One walk from the unit direction `u`; W (N, 6) constant (no gradient).

    Returns `(B, status, ray, pivots)`: the six indices of the last facet, its status
    (`_OPTIMAL`, `_UNBOUNDED`, or `_RUNNING` if out of pivots), when unbounded the unit ray
    direction, and the number of pivots."""
    dt = W.dtype
    N = W.shape[0]
    piv, lam_tol, inside = _tolerances(dt)
    eye = jnp.eye(6, dtype=dt)
    Wu = W @ u
    j0 = jnp.argmax(Wu).astype(jnp.int32)
    bounded = Wu[j0] > inside * jnp.max(wnorm)
    v = u / jnp.where(bounded, Wu[j0], 1.0)
    B = jnp.zeros((6,), jnp.int32).at[0].set(j0)
    Q = jnp.zeros((6, 6), dt).at[0].set(W[j0] / jnp.where(wnorm[j0] > 0, wnorm[j0], 1.0))
    tight = jnp.zeros((N,), bool).at[j0].set(True)

    def unit(x):
        nx = jnp.linalg.norm(x)
        return x / jnp.where(nx > 0, nx, 1.0)

    # (1) from v₀ on a facet of P to a vertex, keeping the tight constraints tight
    def grow(m, state):
        v, B, Q, tight, bounded, ray = state
        Pn = eye - Q.T @ Q  # the projector onto the null space of the tight rows
        d = Pn @ v
        alt = Pn[:, jnp.argmax(jnp.sum(Pn * Pn, axis=0))]
        d = unit(jnp.where(d @ d > 1e-12 * (v @ v), d, alt))
        # (a point in the span of the tight ones would make the vertex singular)
        indep = jnp.linalg.norm(W @ Pn, axis=1) > piv * wnorm
        t, j, blocked = _ratio(W, wnorm, v, d, indep & ~tight, piv)
        ray = jnp.where(bounded & ~blocked, d, ray)
        bounded = bounded & blocked
        v = v + t * d
        q = Pn @ W[j]
        q = unit(q - Q.T @ (Q @ q))
        Q = Q.at[m].set(jnp.where(bounded, q, 0.0))
        B = B.at[m].set(j)
        tight = tight.at[j].set(True)
        return v, B, Q, tight, bounded, ray

    ray0 = jnp.where(bounded, jnp.zeros_like(u), u)
    _, B, _, _, bounded, ray = jax.lax.fori_loop(1, 6, grow, (v, B, Q, tight, bounded, ray0))

    # (2) pivot to adjacent facets while the foot point lies outside the facet: Dantzig's rule
    # (most negative barycentric coordinate), Bland's (smallest index) after a degenerate pivot
    ones = jnp.ones((6,), dt)

    def cond(state):
        _, status, _, it, _ = state
        return (status == _RUNNING) & (it < max_pivots)

    def pivot(state):
        B, _, ray, it, bland = state
        Minv = jnp.linalg.inv(W[B])
        v = Minv @ ones
        lam = Minv.T @ v  # the foot's barycentric coordinates times |v|²
        neg = lam < -lam_tol * (v @ v)
        i = jnp.where(bland, jnp.argmin(jnp.where(neg, B, N)), jnp.argmin(lam))
        d = unit(-Minv[:, i])
        ok = jnp.ones((N,), bool).at[B].set(False)
        t, j, blocked = _ratio(W, wnorm, v, d, ok, piv)
        optimal = ~jnp.any(neg)
        status = jnp.where(optimal, _OPTIMAL, jnp.where(blocked, _RUNNING, _UNBOUNDED))
        ray = jnp.where(status == _UNBOUNDED, d, ray)
        B = jnp.where(status == _RUNNING, B.at[i].set(j), B)
        degenerate = t <= 1e3 * jnp.finfo(dt).eps * jnp.linalg.norm(v)
        return B, status, ray, it + 1, degenerate

    status0 = jnp.where(bounded, _RUNNING, _UNBOUNDED)
    B, status, ray, it, _ = jax.lax.while_loop(
        cond, pivot, (B, status0, ray, jnp.zeros((), jnp.int32), jnp.zeros((), bool))
    )
    return B, status, ray, it


def _support(U, sets, W, norm):
    """h(u) for each row of U: `max_j u·w_j` (L1), `Σ_i max_j u·w_ij` (Linf, per contact)."""
    if norm == "L1":
        return jnp.max(U @ W.T, axis=1)
    return jnp.sum(jnp.stack([jnp.max(U @ S.T, axis=1) for S in sets]), axis=0)


def ferrari_canny(
    positions: Float[ArrayLike, "k 3"],
    frames: Float[ArrayLike, "k 3 3"],
    model: str | Sequence[str],
    mu: PerContact,
    *,
    facets: int = 8,
    norm: str = "L1",
    torque_scale: Float[ArrayLike, ""] | None = None,
    mu_t: PerContact | None = None,
    directions: int = 2048,
    starts: int = 32,
    max_pivots: int = 64,
) -> FerrariCanny:
    """The Ferrari–Canny ε metric: the radius of the largest origin-centred ball inside the
    grasp wrench space of unit normal forces (jittable, vmappable, differentiable).

    The wrench space is the convex hull of the contacts' primitive wrenches (`norm="L1"`: of
    their union; `"Linf"`: of their Minkowski sum); the primitives, and ρ, are those of the
    table in `kerrjax._grasp.ferrari_canny` (friction-pyramid edges
    `f_j = n + μ (cos φ_j t_x + sin φ_j t_y)`, `φ_j = 2πj/K`, wrench `(f_j, (p × f_j)/ρ)`; a soft
    contact adds `(n, (p × n ± μ_t n)/ρ)`; a frictionless one has `(n, (p × n)/ρ)` only).
    ε = 0 where the origin is not strictly inside. `ferrari_canny_exact` computes the same ε
    from the convex hull (Qhull) on the host.

    **Method.** ε = min over unit u of the support function h(u) (L1: `max_j u·w_j`; Linf:
    `Σ_i max_j u·w_ij`, the sum of the contacts' support functions, evaluated without
    enumeration). h is evaluated on a fixed quasi-uniform set of `directions` unit vectors; from
    the `starts` directions of smallest h, a walk on the facets of the hull (the vertices of
    its polar) finds a facet no farther than h(u) whose foot point lies inside it, exactly (a
    pivoting method with exact 6 × 6 solves, not a smoothed optimization); the nearest of those
    facets gives ε = 1/‖M⁻¹ 1‖, M the facet's six points as rows. For Linf the walk runs over
    the enumerated Minkowski sums (at most `MAX_MINKOWSKI_POINTS`).

    **Limits.** Each walk ends at a *local* minimum of the facet distance over the sphere of
    directions; the support function can have several (e.g. an elongated wrench space), and
    the answer is exact when a start lies in the basin of the global one. The result is always
    the distance of a true facet, so never below the exact ε: an upper bound, reported as
    `successful` even when a nearer facet was missed. Measured against `ferrari_canny_exact`:
    equal to rounding on every grasp of the tests (150 random ones) and on 498 of 500 random
    three-soft-finger grasps (the benchmark's); the two misses were at most 1.4e-4 above the
    exact ε (about 0.1 %), and `directions=1024, starts=64` (about 1.8 times the cost) found
    all 500. Raise `directions`/`starts` where exactness matters more than speed, and for very
    elongated wrench spaces (large ρ against the grasp's size, or tiny μ). The verdict
    `not_inside` is certified: a sampled h(u) <= 0 or an unbounded edge of the polar. With
    float32 the tolerances (1000 eps · max|w|) make ε below ~1e-4 · max|w| read as 0.

    **Arguments:**

    - `positions`: the contact points in the object frame, relative to the origin about which
      moments are taken (the ball's centre), shape `(k, 3)` (length units).
    - `frames`: the contact frames, shape `(k, 3, 3)`, columns `(t_x, t_y, n)`, n the unit
      inward normal.
    - `model`: a contact model for every contact, or a sequence of k names (`"frictionless"`,
      `"point"`, `"soft"`); static.
    - `mu`: the Coulomb friction coefficient, a scalar or shape `(k,)`, >= 0.
    - `facets`: K, the number of edges of each friction pyramid (static, >= 3).
    - `norm`: `"L1"` or `"Linf"` (static).
    - `torque_scale`: ρ > 0 (length units), shape `()`; default `max_i |p_i|` (1 if all are 0).
    - `mu_t`: the torsional friction coefficient of soft contacts (length units), a scalar or
      shape `(k,)`, >= 0; required when a contact is `"soft"`.
    - `directions`, `starts`, `max_pivots`: the number of sampled directions, of walks (from
      the directions of smallest h), and the pivot budget of each walk (static).

    **Returns:**

    A `FerrariCanny` with `epsilon` (shape `()`), `direction` (shape `(6,)`), `facet` (shape
    `(6,)`) and `result`, one of `kerrjax.FerrariCannyResults`:

    - `successful`: ε > 0 is the distance to the nearest facet found.
    - `not_inside`: the origin is not strictly inside the wrench space (ε = 0).
    - `max_steps_reached`: the best walk ran out of pivots; ε is then the distance of a true
      facet, an upper bound on ε.
    - `nonfinite`: NaN or inf in the inputs (ε = 0).
    - `invalid_value`: a traced μ or μ_t < 0, or a traced ρ <= 0 (ε = 0).

    Never NaN, also in gradients.

    **Raises:**

    `ValueError` at trace time for a wrong shape, no contacts, an unknown contact model, a
    concrete μ or μ_t < 0 or ρ <= 0, a missing `mu_t` with soft contacts, `facets < 3`, an unknown
    `norm`, too many Minkowski points for Linf, or `starts` not in `[1, directions]`.

    **Derivatives:**

    By Danskin's theorem: ε = min over facets of the facet distance, so where the nearest facet
    is unique (and simplicial), dε is the derivative of `1/‖M⁻¹ 1‖` with the facet's indices held
    fixed (the search runs under `stop_gradient`); with respect to positions, frames (their raw
    entries), μ, μ_t and ρ (or through the default ρ). Where several facets tie, this is the
    derivative of one of them (an element of the Clarke subdifferential). Zero where ε = 0.

    **Batching:**

    Fixed shapes throughout: `jax.vmap` over grasps (one compile per configuration).
    """
    K = _check_options(facets, norm)
    for name, x in (("directions", directions), ("starts", starts), ("max_pivots", max_pivots)):
        if isinstance(x, bool) or not isinstance(x, int) or x < 1:
            raise ValueError(f"`{name}` must be a positive integer, got {x!r}")
    if starts > directions:
        raise ValueError(f"`starts` must be at most `directions` = {directions}, got {starts}")
    p, R, models, mu, mu_t, rho = _arguments(positions, frames, model, mu, mu_t, torque_scale)
    sizes = _set_sizes(models, K)
    if norm == "Linf":
        _check_minkowski(sizes)
    dt = p.dtype

    # (non-finite or invalid input is replaced by a harmless grasp, so that nothing NaN is
    # computed, in values or gradients; the answer is then masked)
    finite = jnp.all(jnp.stack([jnp.isfinite(x).all() for x in (p, R, mu, mu_t)]))
    valid = jnp.all(mu >= 0) & jnp.all(mu_t >= 0)
    if rho is not None:
        finite = finite & jnp.isfinite(rho)
        valid = valid & (rho > 0)
    good = finite & valid
    p = jnp.where(good, p, 0.0)
    R = jnp.where(good, R, jnp.eye(3, dtype=dt))
    mu, mu_t = jnp.where(good, mu, 0.0), jnp.where(good, mu_t, 0.0)
    if rho is None:
        sq = jnp.sum(p * p, axis=1)
        pos = sq > 0
        rho = jnp.max(jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0))
        rho = jnp.where(rho > 0, rho, 1.0)
    else:
        rho = jnp.where(good, rho, 1.0)

    sets = _primitive_sets(p, R, models, mu, mu_t, K, rho)
    W = _points(sets, norm)

    # the search, without gradients
    Wc = jax.lax.stop_gradient(W)
    wnorm = jnp.linalg.norm(Wc, axis=1)
    scale = jnp.max(wnorm)
    _, _, inside_tol = _tolerances(dt)
    U = jnp.asarray(_sphere_directions(directions), dt)
    h = _support(U, [jax.lax.stop_gradient(S) for S in sets], Wc, norm)
    # starts: the sampled local minima of h (over each direction's nearest neighbours) of
    # smallest h, one per basin rather than many in the best one
    nbr = jnp.asarray(_neighbours(directions, _NEIGHBOURS))
    local = h <= jnp.min(h[nbr], axis=1)
    _, top = jax.lax.top_k(-jnp.where(local, h, h + 2 * scale + 1), starts)
    B, status, ray, _ = jax.vmap(lambda u: _walk(Wc, wnorm, u, max_pivots))(U[top])
    unbounded = status == _UNBOUNDED
    sampled_out = h[top[0]] <= inside_tol * scale

    def facet_eps(Bc):
        v = jnp.linalg.solve(Wc[Bc], jnp.ones((6,), dt))
        return 1.0 / jnp.linalg.norm(v)

    eps_c = jnp.where(unbounded, jnp.inf, jax.vmap(facet_eps)(B))
    eps_c = jnp.where(jnp.isfinite(eps_c), eps_c, jnp.inf)
    c = jnp.argmin(eps_c)
    facet = B[c]
    searched = good & ~jnp.any(unbounded) & ~sampled_out & jnp.isfinite(eps_c[c])

    # ε in closed form at the selected facet (Danskin: its indices are constants)
    M = jnp.where(searched, W[facet], jnp.eye(6, dtype=dt))
    v = jnp.linalg.solve(M, jnp.ones((6,), dt))
    vv = jnp.sum(v * v)
    vv = jnp.where(searched & (vv > 0), vv, 1.0)
    eps = 1.0 / jnp.sqrt(vv)
    inside = searched & (jax.lax.stop_gradient(eps) > inside_tol * scale)
    epsilon = jnp.where(inside, eps, 0.0)

    e1 = jnp.zeros((6,), dt).at[0].set(1.0)
    witness = jnp.where(
        jnp.any(unbounded), ray[jnp.argmax(unbounded)], jnp.where(sampled_out, U[top[0]], e1)
    )
    normal = v * eps
    direction = jnp.where(
        inside,
        normal,
        jax.lax.stop_gradient(jnp.where(searched, normal, witness)),
    )
    direction = jnp.where(good, direction, e1)

    R_ = FerrariCannyResults
    code = jnp.where(
        ~finite,
        R_.nonfinite._value,
        jnp.where(
            ~valid,
            R_.invalid_value._value,
            jnp.where(
                ~inside,
                R_.not_inside._value,
                jnp.where(status[c] == _OPTIMAL, R_.successful._value, R_.max_steps_reached._value),
            ),
        ),
    )
    return FerrariCanny(
        epsilon=epsilon,
        direction=direction,
        facet=facet,
        result=result_from_code(code, FerrariCannyResults),
    )


# --------------------------------------------------------------------------------------------
# The exact evaluation on the host (Qhull)


def _np_primitive_sets(p, R, models, mu, mu_t, K, rho) -> list[np.ndarray]:
    """`_primitive_sets` in NumPy (written out again: the host reference shares no code with the
    jittable path but the argument checks)."""
    phi = 2.0 * np.pi * np.arange(K) / K
    out = []
    for i, name in enumerate(models):
        tx, ty, n = R[i, :, 0], R[i, :, 1], R[i, :, 2]
        fs = (
            [n]
            if name == "frictionless"
            else [n + mu[i] * (np.cos(a) * tx + np.sin(a) * ty) for a in phi]
        )
        ws = [np.concatenate([f, np.cross(p[i], f) / rho]) for f in fs]
        if name == "soft":
            for sign in (1.0, -1.0):
                ws.append(np.concatenate([n, (np.cross(p[i], n) + sign * mu_t[i] * n) / rho]))
        out.append(np.array(ws))
    return out


def ferrari_canny_exact(
    positions: Float[ArrayLike, "k 3"],
    frames: Float[ArrayLike, "k 3 3"],
    model: str | Sequence[str],
    mu: PerContact,
    *,
    facets: int = 8,
    norm: str = "L1",
    torque_scale: Float[ArrayLike, ""] | None = None,
    mu_t: PerContact | None = None,
) -> tuple[float, np.ndarray]:
    """The Ferrari–Canny ε of `ferrari_canny`, exactly, from the convex hull of the primitive
    wrenches (`scipy.spatial.ConvexHull`, Qhull) on the host: not jittable.

    The points are those of `ferrari_canny` (the union of the primitives for L1, the
    Π_i K_i Minkowski sums for Linf), built again in NumPy; ε is the smallest distance from the
    origin to a facet hyperplane of their hull, refined by a least-squares fit of the hyperplane
    through the hull's points on that facet, and 0 when the origin is not strictly inside (the
    points do not span R⁶ affinely, or a facet passes within `1000 eps · max|w|` of the origin or
    beyond it).

    **Arguments:** as `ferrari_canny` (in float64), without its search options.

    **Returns:**

    `(epsilon, direction)`: ε as a Python float, and a unit NumPy 6-vector: the outward normal
    of the nearest facet; for ε = 0 a direction u with `max_w u·w <= 0` (up to rounding): the
    normal of the most violated facet, or of the points' affine hull when it is not
    full-dimensional.

    **Raises:**

    `TypeError` for traced arguments (under `jit`, `vmap`, `grad`: use `ferrari_canny`).
    `ValueError` as `ferrari_canny`, and for non-finite inputs.
    """
    from scipy.spatial import ConvexHull, QhullError

    for name, x in (
        ("positions", positions),
        ("frames", frames),
        ("mu", mu),
        ("mu_t", mu_t),
        ("torque_scale", torque_scale),
    ):
        if any(is_traced(leaf) for leaf in jax.tree.leaves(x)):
            raise TypeError(
                f"`{name}` must be a concrete array: ferrari_canny_exact runs Qhull on the host "
                "and cannot be traced (use kerrjax.ferrari_canny under jit/vmap/grad)"
            )
    K = _check_options(facets, norm)
    p, R, models, mu, mu_t, rho = _arguments(positions, frames, model, mu, mu_t, torque_scale)
    if norm == "Linf":
        _check_minkowski(_set_sizes(models, K))
    p, R, mu, mu_t = (np.asarray(x, np.float64) for x in (p, R, mu, mu_t))
    if rho is None:
        rho = float(np.max(np.linalg.norm(p, axis=1)))
        rho = rho if rho > 0 else 1.0
    else:
        rho = float(rho)
    if not all(np.isfinite(x).all() for x in (p, R, mu, mu_t, rho)):
        raise ValueError("the inputs of ferrari_canny_exact must be finite, got NaN/inf")

    sets = _np_primitive_sets(p, R, models, mu, mu_t, K, rho)
    if norm == "L1":
        pts = np.concatenate(sets)
    else:
        pts = np.array([np.sum(c, axis=0) for c in itertools.product(*sets)])
    scale = float(np.max(np.linalg.norm(pts, axis=1)))
    tol = 1e3 * np.finfo(np.float64).eps * scale

    centred = pts - pts.mean(axis=0)
    _, sv, Vt = np.linalg.svd(centred, full_matrices=True)
    sv = np.concatenate([sv, np.zeros(6 - len(sv))]) if len(sv) < 6 else sv
    if sv[5] <= 1e-10 * max(sv[0], 1e-300):  # not full-dimensional: no interior
        u = Vt[5]
        return 0.0, u if pts.mean(axis=0) @ u <= 0 else -u
    try:
        hull = ConvexHull(pts)
    except QhullError:  # (Qhull found the points flat after all)
        u = Vt[5]
        return 0.0, u if pts.mean(axis=0) @ u <= 0 else -u
    normals, offsets = hull.equations[:, :6], hull.equations[:, 6]
    dist = -offsets  # normal·x + offset <= 0 inside: the origin's distance to each facet plane
    i = int(np.argmin(dist))
    eps, u = float(dist[i]), normals[i] / np.linalg.norm(normals[i])
    if eps <= tol:
        return 0.0, u
    on = np.abs(pts @ u - eps) <= 1e-9 * scale
    v = np.linalg.lstsq(pts[on], np.ones(int(on.sum())), rcond=None)[0]
    if np.all(np.abs(pts[on] @ v - 1.0) <= 1e-9) and np.all(pts @ v <= 1.0 + 1e-9):
        eps, u = float(1.0 / np.linalg.norm(v)), v / np.linalg.norm(v)
    return eps, u
