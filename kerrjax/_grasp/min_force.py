"""The minimum contact force of Boyd & Wegbreit ("Fast computation of optimal contact forces",
IEEE T-RO 23(6), 2007): the contact forces that balance an external wrench with the smallest
largest normal force, under exact friction cones, torsion and joint-torque limits.

Written, as eqs. 12–15, over the null space: `C = C_p + N λ` (eqs. 3–4), so that the balance
`W C + F = 0` holds by construction and the program is `min t  s.t.  c_n,i <= t`, the friction
cones, and the linear rows `A C >= P`.
"""

from collections.abc import Sequence

import equinox as eqx
import jax.numpy as jnp

from .._core.results import raise_if, result_from_code
from .._core.types import Array, ArrayLike, Float
from .cone_algebra import Cones
from .cones import friction_cones
from .contacts import CONTACT_MODELS, contact_slices, normal_index
from .forces import _check_inputs, _polygon, _sanitize, _static_null_dim
from .grasp_matrix import PerContact, _models, _per_contact, friction_constraints
from .results import GraspResults
from .socp import SOCPSolution, solve_socp

__all__ = ["MinContactForce", "min_contact_force"]


class MinContactForce(eqx.Module):
    """The answer of `min_contact_force`.

    **Fields:**

    - `force`: the smallest largest normal force t* (force units), shape `()`; `+inf` where no
      contact forces hold F within the limits (`infeasible`) or the data are bad.
    - `C`: the contact forces that attain it, shape `(n,)` (`W C + F = 0`).
    - `lam`: their null-space coordinates λ (`C = C_p + N λ`), shape `(m,)`.
    - `result`: a `kerrjax.GraspResults` code: `successful`, `infeasible`, `unbalanced` (F not in
      the range of W), `rank_deficient` (W's null space is wider than `null_dim`), `nonfinite`
      or `max_steps_reached`.
    - `program`: the `kerrjax.SOCPSolution` of the cone program.
    """

    force: Float[Array, ""]
    C: Float[Array, " n"]
    lam: Float[Array, " m"]
    result: GraspResults
    program: SOCPSolution


def _contact_models(model, n):
    if isinstance(model, str):
        per = CONTACT_MODELS.get(model)
        if per is None or n % per:
            return _models(model, None)  # (raises the usual error)
        return _models(model, n // per)
    return _models(model, None)


def min_contact_force(
    W: Float[ArrayLike, "6 n"],
    F: Float[ArrayLike, "6"],
    model: str | Sequence[str],
    mu: PerContact,
    *,
    mu_t: PerContact | None = None,
    A: Float[ArrayLike, "r n"] | None = None,
    P: Float[ArrayLike, " r"] | None = None,
    null_dim: int | None = None,
    max_steps: int = 100,
    tol: float | None = None,
    throw: bool = False,
) -> MinContactForce:
    """The contact forces that balance F with the smallest largest normal force (Boyd &
    Wegbreit 2007), under exact friction cones.

    Solves `min t  s.t.  W C + F = 0,  c_n,i <= t,  ‖(c_x, c_y)‖_i <= μ_i c_n,i` (point and
    soft contacts), `c_n,i >= 0` (eq. 5), `|c_τ,i| <= μ_t,i c_n,i` (soft contacts, eq. 8) and
    the linear rows `A C >= P` (e.g. joint-torque limits, eq. 9, from
    `kerrjax.torque_constraints`), as a second-order cone program (`kerrjax.solve_socp`) in
    `(λ, t)` with `C = C_p + N λ`. Jittable, vmappable, differentiable.

    **Arguments:**

    - `W`: the grasp matrix, shape `(6, n)` (`kerrjax.grasp_matrix`).
    - `F`: the external wrench on the object, shape `(6,)` (force; moment).
    - `model`: the contact model(s): one name (the number of contacts is then n divided by its
      components) or a sequence of k names; static.
    - `mu`: the Coulomb friction coefficient, a scalar or shape `(k,)`.
    - `mu_t`: the torsional friction coefficient of soft contacts (length units), a scalar or
      shape `(k,)`; required when a contact is `"soft"`.
    - `A`, `P`: optional further rows `A C >= P`, shapes `(r, n)` and `(r,)`.
    - `null_dim`, `max_steps`, `tol`: as in `kerrjax.internal_forces`.
    - `throw`: raise if the result is not `successful`.

    **Returns:**

    A `MinContactForce`.

    **Raises:**

    `ValueError` at trace time for wrong shapes, an unknown model, a model that does not fit
    W's columns, `A` without `P`, or a missing `mu_t` with soft contacts.

    **Derivatives:**

    Of `force`, `C` and `lam` with respect to W, F, μ, μ_t, A and P, from the cone program's
    implicit derivative (exact where the optimum is unique and strictly complementary).
    """
    n = jnp.shape(W)[-1] if jnp.ndim(W) == 2 else 0
    models = _contact_models(model, n)
    k = len(models)
    if "soft" in models and mu_t is None:
        raise ValueError("`mu_t` must be given when a contact is 'soft', got None")
    if (A is None) != (P is None):
        raise ValueError("`A` and `P` must be given together or not at all, got only one of them")
    A_f, P_f = friction_constraints(
        models, mu, 0.0 if mu_t is None else mu_t, num_contacts=k, pyramid=False
    )
    if A is not None:
        A_u, P_u = jnp.asarray(A), jnp.asarray(P)
        if A_u.ndim != 2 or A_u.shape[-1] != A_f.shape[1]:
            raise ValueError(f"`A` must have shape (r, {A_f.shape[1]}), got {A_u.shape}")
        A_f = jnp.concatenate([A_f.astype(A_u.dtype), A_u])
        P_f = jnp.concatenate([P_f.astype(P_u.dtype), P_u])
    W, F, A_all, P_all = _check_inputs(W, F, A_f, P_f)
    mu = _per_contact("mu", mu, k).astype(W.dtype)
    if W.shape[1] != A_f.shape[1]:
        raise ValueError(
            f"`model` must describe W's {W.shape[1]} columns, got models for {A_f.shape[1]}"
        )
    null_dim = _static_null_dim(W, null_dim)
    return _min_force(W, F, A_all, P_all, mu, models, null_dim, int(max_steps), tol, throw)


def _min_force(W, F, A, P, mu, models, null_dim, max_steps, tol, throw):
    dt = W.dtype
    finite, W, F, A, P = _sanitize(W, F, A, P, mu)
    mu = jnp.where(finite, mu, 0.0)
    N, C_p, balance, AN, b, _, rank = _polygon(W, F, A, P, null_dim, "paper")
    m = N.shape[1]
    ni = jnp.asarray(
        [normal_index(name, s) for name, (s, _) in zip(models, contact_slices(models))]
    )
    zero = lambda r: jnp.zeros((r, 1), dt)  # noqa: E731
    # x = (λ, t): the linear rows, then t - c_n,i >= 0, then (μ c_n, c_x, c_y) ∈ Q³ per cone
    G = [jnp.concatenate([AN, zero(AN.shape[0])], axis=1)]
    h = [b]
    G.append(jnp.concatenate([-N[ni], jnp.ones((len(models), 1), dt)], axis=1))
    h.append(C_p[ni])
    cones = friction_cones(models, mu)
    if cones.num_cones:
        G_cone, h_cone = cones.program_rows(N, C_p, 0.0)
        G.append(G_cone)
        h.append(h_cone)
    K = Cones(AN.shape[0] + len(models), (3,) * cones.num_cones)
    c = jnp.zeros((m + 1,), dt).at[m].set(1.0)
    sol = solve_socp(c, jnp.concatenate(G), jnp.concatenate(h), K, max_steps=max_steps, tol=tol)

    code = sol.result._value
    bal_tol = 100.0 * max(float(jnp.finfo(dt).eps) * 1e4, 1e-10 if tol is None else tol)
    extra = (W.shape[1] - rank) > m
    code = jnp.where(
        extra & (code == GraspResults.successful._value), GraspResults.rank_deficient._value, code
    )
    code = jnp.where(balance > bal_tol, GraspResults.unbalanced._value, code)
    code = jnp.where(finite, code, GraspResults.nonfinite._value)
    has_point = (code == GraspResults.successful._value) | (
        code == GraspResults.max_steps_reached._value
    )
    lam = jnp.where(has_point, sol.x[:m], 0.0)
    out = MinContactForce(
        force=jnp.where(has_point, sol.x[m], jnp.inf),
        C=jnp.where(has_point, C_p + N @ sol.x[:m], 0.0),
        lam=lam,
        result=result_from_code(code, GraspResults),
        program=sol,
    )
    if throw:
        out = raise_if(out.result, out, out.result != GraspResults.successful)
    return out
