"""Result codes of the section-3 workspace computations."""

from .._core.results import RESULTS

__all__ = ["WorkspaceResults", "workspace_result"]


# equinox enumerations extend each other by subclassing, which pyright reads as subclassing a
# final Enum.
class WorkspaceResults(RESULTS):  # pyright: ignore[reportGeneralTypeIssues]
    """Outcome of a workspace computation, extending `kerrjax.RESULTS` (`successful`,
    `nonfinite`, `max_steps_reached`). `WorkspaceResults[ws.result]` is its message.

    - `empty`: no object pose puts every contact inside its fingertip workspace.
    - `degenerate`: a degenerate hand; the answer is computed without the analytic pieces.
    - `open_boundary`: a boundary contour did not close.
    """

    empty = "The workspace is empty: no object pose puts every contact inside its fingertip disk."
    degenerate = (
        "Degenerate hand (zero radii, coincident contacts or a zero-length link): the answer is "
        "computed but analytic boundary pieces that need the non-degenerate mechanism are omitted."
    )
    open_boundary = "A boundary contour did not close; enlarge the grid padding."


def workspace_result(nonempty: bool, closed: bool = True) -> WorkspaceResults:
    """`empty` unless `nonempty`, else `open_boundary` unless `closed`, else `successful`."""
    if not nonempty:
        return WorkspaceResults.empty
    if not closed:
        return WorkspaceResults.open_boundary
    # An inherited member is typed as the base enumeration's by pyright; it is this one's.
    return WorkspaceResults.successful  # pyright: ignore[reportReturnType]
