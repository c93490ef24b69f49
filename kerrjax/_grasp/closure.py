"""Force closure: can the contacts resist every external wrench?

A grasp is force closure when the origin lies strictly inside its grasp wrench space, i.e. when
every wrench can be balanced by contact forces inside the friction sets. For contacts whose
friction sets are convex cones this holds exactly when W has rank 6 and some internal force
(`W C = 0`) lies strictly inside every contact's set (Murray, Li & Sastry 1994, Prop. 5.2):
then `C_int + C_p(F)·t` balances any F for a small enough `t`, after scaling. So the test is
the paper's max-min margin (eqs. 12–15) with F = 0 and the normal forces normalized.
"""

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp

from .._core.types import Array, ArrayLike, Bool, Float, Int
from .._core.validation import as_float, check_shape
from .cone_algebra import Cones
from .cones import friction_cones
from .contacts import contact_models, contact_slices, normal_index
from .grasp_matrix import PerContact, _decompose, _default_rtol, friction_constraints, grasp_matrix
from .lp import _default_tol
from .results import GraspResults
from .socp import SOCPSolution, solve_socp

__all__ = ["ForceClosure", "force_closure"]


class ForceClosure(eqx.Module):
    """The answer of `force_closure`.

    **Fields:**

    - `closure`: whether the grasp is force closure, shape `()` (bool).
    - `margin`: the largest d such that some internal force with normal forces summing to 1
      has every friction margin `>= d` (the exact cone's `μ c_n - ‖(c_x, c_y)‖`, or the
      pyramid's rows with `facets`; `c_n` itself for a frictionless contact; `μ_t c_n ∓ c_τ`
      for a soft contact's torsion), shape `()` (force units per unit total normal force).
      Positive exactly when `closure`: where W has rank < 6 it is reported as `min(d*, 0)`;
      `-inf` where no internal force has unit total normal force (W of rank n).
    - `C`: that internal force, shape `(n,)` (`W C = 0`).
    - `rank`: the numerical rank of W, shape `()`.
    - `result`: a `kerrjax.GraspResults` code of the cone program (`successful`,
      `max_steps_reached`, `nonfinite`, or `infeasible` when no internal force has unit total
      normal force, e.g. W of full column rank).
    - `program`: the `kerrjax.SOCPSolution` of the margin.
    """

    closure: Bool[Array, ""]
    margin: Float[Array, ""]
    C: Float[Array, " n"]
    rank: Int[Array, ""]
    result: GraspResults
    program: SOCPSolution


def force_closure(
    positions: Float[ArrayLike, "k 3"],
    frames: Float[ArrayLike, "k 3 3"],
    model: str | Sequence[str],
    mu: PerContact,
    *,
    mu_t: PerContact | None = None,
    facets: int | None = None,
    max_steps: int = 100,
    tol: float | None = None,
) -> ForceClosure:
    """Whether a grasp can resist every external wrench (force closure), with a margin.

    Solves, in `x = (λ, d)` with `C = N λ` over a basis N of null(W) (eq. 4),
    `max d  s.t.  Σ_i c_n,i = 1` and every friction margin of C `>= d`: per point or soft
    contact its exact cone `μ c_n - ‖(c_x, c_y)‖ >= d` (or, with `facets=K`, the K-facet
    inscribed pyramid's rows of `kerrjax.friction_constraints`), per contact `c_n >= d`, per
    soft contact the torsion rows `μ_t c_n ± c_τ >= d` (eq. 8). The grasp is force closure when
    W has rank 6 and d* > 0 (Murray, Li & Sastry 1994, Prop. 5.2). A second-order cone program
    (`kerrjax.solve_socp`), jittable, vmappable and differentiable.

    **Arguments:**

    - `positions`: the contact points, shape `(k, 3)` (length units).
    - `frames`: the contact frames `(t_x, t_y, n)` as columns, n the inward normal, shape
      `(k, 3, 3)`.
    - `model`: a contact model for all contacts, or a sequence of k names (`"frictionless"`,
      `"point"`, `"soft"`); static.
    - `mu`: the Coulomb friction coefficient, a scalar or shape `(k,)` (ignored for
      frictionless contacts).
    - `mu_t`: the torsional friction coefficient of soft contacts (length units), a scalar or
      shape `(k,)`; required when a contact is `"soft"`.
    - `facets`: `None` (default) for the exact cones, or K >= 3 for inscribed K-facet pyramids
      (then the program is a linear one; it agrees with a convex-hull test of the pyramid's
      edge wrenches).
    - `max_steps`, `tol`: as in `kerrjax.solve_socp`.

    **Returns:**

    A `ForceClosure`. `closure` is `rank == 6 & margin > 0` with the margin above the solver's
    tolerance (`1000 · tol`, relative to μ + 1): a grasp exactly on the boundary of force closure
    (e.g. μ at its critical value) reads as not force closure.

    **Raises:**

    `ValueError` at trace time for wrong shapes, an unknown model, a `mu`/`mu_t` of the wrong
    length, a missing `mu_t` with soft contacts, or `facets < 3`.

    **Derivatives:**

    Of `margin` and `C`, with respect to positions, frames, μ and μ_t, from the cone program's
    implicit derivative (`kerrjax.solve_socp`); `closure` and `rank` are piecewise constant.
    """
    p = as_float(positions)
    check_shape("positions", p, (None, 3))
    k = p.shape[0]
    models = contact_models(model, k)
    if "soft" in models and mu_t is None:
        raise ValueError("`mu_t` must be given when a contact is 'soft', got None")
    W = grasp_matrix(p, frames, models)
    n = W.shape[1]
    dt = W.dtype
    A_lin, _ = friction_constraints(
        models, mu, 0.0 if mu_t is None else mu_t, num_contacts=k, facets=facets,
        pyramid=facets is not None,
    )  # fmt: skip
    A_lin = A_lin.astype(dt)
    normals = (
        jnp.zeros((n,), dt)
        .at[jnp.asarray([normal_index(m, s) for m, (s, _) in zip(models, contact_slices(models))])]
        .set(1.0)
    )
    cones = None if facets is not None else friction_cones(models, mu, num_contacts=k)
    if cones is not None and cones.num_cones == 0:
        cones = None
    # (n - 6 columns: where W has rank < 6 the basis is short, but such a grasp is not force
    # closure anyway; with n <= 6, one column, zero when W has rank n)
    null_dim = max(n - 6, 1)
    N, _, rank = _decompose(W, null_dim, _default_rtol(W))

    # x = (λ, d): linear rows (A N) λ - d >= 0; per cone (μ c_n - d, c_x, c_y) ∈ Q³ with
    # c = N λ; the equality (normalsᵀ N) λ = 1. Minimize -d.
    m = N.shape[1]
    AN = A_lin @ N
    G = [jnp.concatenate([AN, -jnp.ones((AN.shape[0], 1), dt)], axis=1)]
    h = [jnp.zeros((AN.shape[0],), dt)]
    sizes: tuple[int, ...] = ()
    if cones is not None:
        G_cone, h_cone = cones.program_rows(N, jnp.zeros((n,), dt), -1.0)
        G.append(G_cone)
        h.append(h_cone)
        sizes = (3,) * cones.num_cones
    K = Cones(AN.shape[0], sizes)
    c = jnp.zeros((m + 1,), dt).at[m].set(-1.0)
    A_eq = jnp.concatenate([normals @ N, jnp.zeros((1,), dt)])[None, :]
    sol = solve_socp(
        c, jnp.concatenate(G), jnp.concatenate(h), K, A_eq, jnp.ones((1,), dt),
        max_steps=max_steps, tol=tol,
    )  # fmt: skip
    has_point = (sol.result == GraspResults.successful) | (
        sol.result == GraspResults.max_steps_reached
    )
    d = jnp.where(has_point, sol.x[m], -jnp.inf)
    full = rank == 6
    d = jnp.where(full, d, jnp.minimum(d, 0.0))
    threshold = 1e3 * (_default_tol(dt) if tol is None else float(tol))
    mu_arr = jnp.asarray(mu, dt)
    scale = 1.0 + jnp.max(jnp.where(jnp.isfinite(mu_arr), mu_arr, 0.0))
    closure = full & has_point & (jax.lax.stop_gradient(d) > threshold * scale)
    return ForceClosure(
        closure=closure,
        margin=d,
        C=jnp.where(has_point, N @ sol.x[:m], 0.0),
        rank=rank.astype(jnp.int32),
        result=sol.result,
        program=sol,
    )
