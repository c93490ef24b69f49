"""Exact Coulomb friction cones, `‖(c_x, c_y)‖ <= μ c_n`, for the max-min margin of eqs. 12–15.

The paper linearizes friction (eq. 7, four planes); `friction_constraints(..., facets=K)` gives
inscribed K-facet pyramids. Here each point or soft contact keeps its exact cone instead, and
`internal_forces(..., cones=friction_cones(...))` solves the margin problem as a second-order
cone program (`kerrjax.solve_socp`).
"""

from collections.abc import Sequence

import equinox as eqx
import jax.numpy as jnp

from .._core.types import Array, Float
from .contacts import contact_slices, normal_index
from .grasp_matrix import PerContact, _friction_mu, _models, _per_contact

__all__ = ["FrictionCones", "friction_cones"]


class FrictionCones(eqx.Module):
    """One exact friction cone `‖(c_x, c_y)‖ <= μ c_n` per contact with friction.

    Build it with `kerrjax.friction_cones`. A pytree: `mu` is an array (differentiable,
    batchable); the component indices are static.

    **Fields:**

    - `mu`: the friction coefficient of each cone, shape `(r,)`.
    - `index`: per cone, the indices `(i_x, i_y, i_n)` of `c_x, c_y, c_n` in the contact vector
      C (static).
    - `num_components`: the length n of C (static).
    """

    mu: Float[Array, " r"]
    index: tuple[tuple[int, int, int], ...] = eqx.field(static=True)
    num_components: int = eqx.field(static=True)

    @property
    def num_cones(self) -> int:
        """The number r of cones."""
        return len(self.index)

    def program_rows(self, N, C_p, t_coef):
        """The cones as rows `G x - h ∈ (Q³)^r` of a cone program in `x = (λ, e)`, with the
        contact vector `C = C_p + N λ` and one extra variable e: per cone
        `(μ c_n + t_coef e, c_x, c_y) ∈ Q³`. Shapes: N `(n, m)`, C_p `(n,)`, t_coef `()` or
        `(r,)`. Returns `(G, h)`, shapes `(3r, m + 1)` and `(3r,)`."""
        idx = jnp.asarray(self.index, int).reshape(-1, 3)
        r, m = idx.shape[0], N.shape[1]
        mu = self.mu.astype(N.dtype)
        zero = jnp.zeros((r, 1), N.dtype)
        t_col = jnp.broadcast_to(jnp.asarray(t_coef, N.dtype), (r,))[:, None]
        G = jnp.stack(
            [
                jnp.concatenate([mu[:, None] * N[idx[:, 2]], t_col], axis=1),
                jnp.concatenate([N[idx[:, 0]], zero], axis=1),
                jnp.concatenate([N[idx[:, 1]], zero], axis=1),
            ],
            axis=1,
        ).reshape(-1, m + 1)
        h = -jnp.stack([mu * C_p[idx[:, 2]], C_p[idx[:, 0]], C_p[idx[:, 1]]], axis=1).reshape(-1)
        return G, h

    def margins(self, C: Float[Array, " n"], *, euclidean: bool = False) -> Float[Array, " r"]:
        """Each cone's margin at the contact vector C: `μ c_n - ‖(c_x, c_y)‖` (the paper's
        distance), or with `euclidean=True` that divided by `√(1 + μ²)`, the Euclidean distance
        of the contact force `(c_x, c_y, c_n)` to the cone's surface (for a force inside the
        cone). Shape `(r,)`."""
        idx = jnp.asarray(self.index, int).reshape(-1, 3)
        ct = C[idx[:, :2]]
        # a norm with a finite derivative at 0 (the cone's axis)
        sq = jnp.sum(ct * ct, axis=1)
        nrm = jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)
        m = self.mu * C[idx[:, 2]] - nrm
        return m / jnp.sqrt(1.0 + self.mu**2) if euclidean else m


def friction_cones(
    model: str | Sequence[str], mu: PerContact, *, num_contacts: int | None = None
) -> FrictionCones:
    """The exact Coulomb cones `‖(c_x, c_y)‖ <= μ c_n` of the point and soft contacts.

    Pass the result as `internal_forces(..., cones=...)`. Frictionless contacts have no cone
    (their `c_n >= 0` is a linear row). A soft finger's torsion limit `|c_τ| <= μ_t c_n` (eq. 8)
    stays linear: pass it with the other rows, e.g. from
    `friction_constraints(model, mu, mu_t, pyramid=False)`, which gives eq. 5's `c_n >= 0` and
    eq. 8's rows without any pyramid.

    **Arguments:**

    - `model`: the contact model(s), one name or a sequence of k names (static).
    - `mu`: the Coulomb friction coefficient, a scalar or shape `(k,)` (one per contact; the
      entries of frictionless contacts are ignored, but still checked), in `[0, 1e6]`.
    - `num_contacts`: k, needed only when `model` is a single name.

    **Returns:**

    A `FrictionCones` with one cone per point or soft contact, in contact order.

    **Raises:**

    `ValueError` for an unknown model, a missing `num_contacts`, a `mu` of the wrong length, or
    a concrete `mu` outside `[0, 1e6]` (`kerrjax._grasp.grasp_matrix.MU_MAX`: from μ = 1e9 on
    the cone solver stops at `max_steps_reached`; NaN included; a traced `mu` is taken as
    given).
    """
    models = _models(model, num_contacts)
    mu = _friction_mu(_per_contact("mu", mu, len(models)))
    index, keep = [], []
    for i, (name, (start, _)) in enumerate(zip(models, contact_slices(models))):
        if name in ("point", "soft"):
            index.append((start, start + 1, normal_index(name, start)))
            keep.append(i)
    n = sum(stop - start for start, stop in contact_slices(models))
    return FrictionCones(
        mu=mu[jnp.asarray(keep, int)] if keep else jnp.zeros((0,), mu.dtype),
        index=tuple(index),
        num_components=n,
    )
