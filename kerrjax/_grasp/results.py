"""Result codes of the section-1 solvers (`solve_lp`, `internal_forces`, `smoothed_margin`)."""

from .._core.results import RESULTS

__all__ = ["GraspResults"]


class GraspResults(RESULTS):  # pyright: ignore[reportGeneralTypeIssues]
    """Result codes of `solve_lp`, `internal_forces` and `smoothed_margin`, extending
    `kerrjax.RESULTS` (`successful`, `nonfinite`, `max_steps_reached`).

    `GraspResults[sol.result]` is the human-readable message of a result.
    """

    infeasible = "The linear program is infeasible: no point satisfies the constraints."
    unbounded = (
        "The linear program is unbounded: an improving ray exists. For internal_forces this means "
        "every margin can be raised without limit (d = +inf)."
    )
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
        "margin is feasible): the data are too badly scaled for it, even equilibrated. "
        "Rescale the rows, or use method='active_set'."
    )
