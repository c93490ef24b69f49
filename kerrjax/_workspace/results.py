"""Result codes of the section-3 workspace computations."""

from .._core.results import RESULTS

__all__ = ["WorkspaceResults"]


class WorkspaceResults(RESULTS):
    """Outcome of a workspace computation, extending `kerrjax.RESULTS` (`successful`,
    `nonfinite`, `max_steps_reached`). `WorkspaceResults[ws.result]` is its message."""

    empty = "The workspace is empty: no object pose puts every contact inside its fingertip disk."
    degenerate = (
        "Degenerate hand (zero radii, coincident contacts or a zero-length link): the answer is "
        "computed but analytic boundary pieces that need the non-degenerate mechanism are omitted."
    )
    open_boundary = "A boundary contour did not close; enlarge the grid padding."
