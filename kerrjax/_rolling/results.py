"""The result codes of section 2 (`roll`, `roll_batch`, `solve_contact`)."""

from .._core.results import RESULTS

__all__ = ["RollResults"]


class RollResults(RESULTS):  # pyright: ignore[reportGeneralTypeIssues]
    """Result codes of `roll` and `roll_batch`, extending `kerrjax.RESULTS` (`successful`,
    `nonfinite`, `max_steps_reached`).

    `RollResults[sol.result]` is the human-readable message of a result.
    """

    inconsistent_start = (
        "The initial state violates the contact constraints (eq. 23 contact points coincide, "
        "eq. 24 normals aligned): see `start_residual`. Build a consistent start with "
        "`kerrjax.place_object` or `kerrjax.solve_contact`."
    )
    singular = (
        "The finger/contact became singular: the smallest singular value of the (row-scaled) "
        "eq. 30 matrix M fell below `singular_tol` (e.g. the finger's elbow singularity)."
    )
    chart_pole = (
        "A contact point reached a chart pole of its surface parametrization (the tangent "
        "Jacobian lost rank, e.g. a sphere's latitude ±π/2): re-parametrize the surface."
    )
    joint_limit = "A finger joint reached its joint limit (`fk.lower`/`fk.upper`)."
    left_domain = "A surface parameter left the surface's parameter domain (`surface.domain`)."
    solver_failed = (
        "The differential equation solver failed (e.g. the step size fell below 1e-11 of the "
        "span of `ts`)."
    )
