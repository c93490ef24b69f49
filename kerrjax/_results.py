"""Result codes of the grasp-force solvers (section 1), in the style of diffrax/optimistix."""

import equinox as eqx
import jax.numpy as jnp
from equinox._enum import EnumerationItem

__all__ = ["RESULTS"]


class RESULTS(eqx.Enumeration):
    """Result codes of :func:`kerrjax.solve_lp` and :func:`kerrjax.internal_forces`.

    ``RESULTS[sol.result]`` is the human-readable message of a code.
    """

    successful = ""
    infeasible = "The linear program is infeasible: no point satisfies the constraints."
    unbounded = (
        "The linear program is unbounded: an improving ray exists. For internal_forces this means "
        "every margin can be raised without limit (d = +inf)."
    )
    max_steps_reached = "The solver reached max_steps before converging."
    nonfinite = "The input contained NaN or inf (or the iteration broke down numerically)."
    unbalanced = (
        "F is not in the range of W: no contact forces balance the external wrench (eq. 1)."
    )
    rank_deficient = (
        "W has a larger null space than the static null_dim allows: pass a larger null_dim "
        "(for example n - 5 for two point contacts)."
    )
    invalid_null_space = (
        "The given N is not an orthonormal basis inside null(W) (|W N| or |NᵀN - I| above "
        "tolerance): C = C_p + N λ would not balance F."
    )
    impossible = (
        "d* < 0: no internal grasp force satisfies every constraint; d is the largest achievable "
        "minimum margin, i.e. minus the smallest possible worst violation."
    )
    invalid_temperature = "smoothed_margin: the temperature must be positive and finite."
    ill_conditioned = (
        "The LP solver reported eq. 14 infeasible, which it cannot be (λ = 0 with d below every "
        "margin is feasible): the data are too badly scaled for it (e.g. a Jacobian entry of "
        "1e9 beside ones). Rescale the rows, or use method='active_set'."
    )


def result_from_code(code) -> EnumerationItem:
    """Wrap an int32 code array as a :class:`RESULTS` item."""
    return EnumerationItem(jnp.asarray(code, jnp.int32), RESULTS)


def raise_if(result: EnumerationItem, x, failed):
    """``result.error_if(x, failed)`` (the ``throw=True`` option) whose message, under ``vmap``,
    is that of a failing element: equinox reports the largest code across the batch, which
    would otherwise be any element's (e.g. ``impossible``, not an error, beside a ``nonfinite``
    one). Codes of elements that did not fail are masked to ``successful`` (code 0)."""
    enum = result._enumeration
    return enum.where(failed, result, enum.successful).error_if(x, failed)
