"""The options of `roll` and `roll_batch`, grouped by what they control, each validated once."""

from typing import TYPE_CHECKING

import equinox as eqx
import numpy as np
import optimistix as optx
from jaxtyping import Real

from .._core.types import Array, ArrayLike
from .._core.validation import check_count, is_traced
from .eq30 import LinearSolve, check_linear_solve

__all__ = ["Compaction", "RollConstraints", "RollEvents", "RollSteps"]

# a number: a Python float or int, or a 0-d (traced) array (spelt for pyright as diffrax does)
if TYPE_CHECKING:
    Scalar = int | float | Array | np.ndarray
else:
    Scalar = Real[ArrayLike, ""]


def _value(x):
    """`x` as a NumPy value when it is known at trace time, else `None` (a tracer)."""
    return None if is_traced(x) else np.asarray(x)


def _check(owner: str, name: str, x, ok, requirement: str) -> None:
    """A `ValueError` naming `owner.name` if the concrete value `x` fails `ok`."""
    v = _value(x)
    if v is not None and not (v.shape == () and bool(ok(v))):
        raise ValueError(f"`{owner}.{name}` must be {requirement}, got {x!r}")


class RollSteps(eqx.Module):
    """Step-size control of `roll`'s adaptive integration (a `diffrax.PIDController`).

    **Fields:**

    - `rtol`, `atol`: relative and absolute tolerances of the PID step-size controller.
    - `dt0`: the first step's magnitude, seconds (its sign follows `ts`); `None` (default): the
      Hairer-Wanner estimate from two field evaluations, the one diffrax's controller intends.
    - `dtmax`: largest step, seconds (`None`: unbounded). Events are detected at step ends, so
      without a `RollEvents.root_finder` the solve stops at most one step after the crossing:
      `dtmax` bounds that overshoot.
    - `max_steps`: the step budget (static); past it the result is `max_steps_reached`.

    **Raises:**

    `ValueError` naming the field if a tolerance is negative, `dt0` is zero, `dtmax` is not
    positive, or `max_steps` is not a positive integer.
    """

    rtol: Scalar = 1e-8
    atol: Scalar = 1e-10
    dt0: Scalar | None = None
    dtmax: Scalar | None = None
    max_steps: int = eqx.field(static=True, default=4096)

    def __check_init__(self):
        _check("RollSteps", "rtol", self.rtol, lambda v: v >= 0, "a number >= 0")
        _check("RollSteps", "atol", self.atol, lambda v: v >= 0, "a number >= 0")
        if self.dt0 is not None:
            _check("RollSteps", "dt0", self.dt0, lambda v: v != 0, "a non-zero number")
        if self.dtmax is not None:
            _check("RollSteps", "dtmax", self.dtmax, lambda v: v > 0, "a number > 0")
        check_count("RollSteps", "max_steps", self.max_steps, 1)


class RollEvents(eqx.Module):
    """The events that stop `roll` with a `RollResults` code.

    With `enabled`, diffrax events watch the singularity, chart-pole, joint-limit and
    parameter-domain margins and a non-finite state: the solve stops at the event (at the end
    of that step, or at the exact time with `root_finder`) with the matching `result` code.

    **Fields:**

    - `singular_tol`: stop with `singular` when the smallest singular value of the (row-scaled)
      eq.-30 matrix M falls below this. At every step end it is estimated by four steps of
      inverse iteration on `MᵀM`, returning `‖M x‖` for the approximate singular vector `x`:
      an upper bound on `σ_min(M)`, sharp near a singularity, so the event never fires while
      `σ_min(M) ≥ singular_tol`. For fingers with more than 3 joints the measure is M's 7th
      singular value (their self-motion makes the smallest ones zero). A planar finger in this
      spatial problem is singular by construction (it cannot move its tip out of its plane),
      and is reported so. `RollSolution.sigma_min` at the saved times is the converged value.
    - `pole_tol`: stop with `chart_pole` when a surface's `(σ_min/σ_max)²` of `J_c` falls
      below this.
    - `enabled`: watch the events at all (static).
    - `root_finder`: an optimistix root finder (e.g. `optx.Newton(1e-10, 1e-10)`) to locate an
      event's time exactly; `None` stops at the end of the step on which the event's margin
      crossed zero (cheaper to compile). If the root find fails the result is
      `solver_failed`: seen when one step carried a contact right across a chart pole (Newton
      from a step end past the pole); a `RollSteps.dtmax` that keeps steps short against the
      motion avoids it.

    **Raises:**

    `ValueError` naming the field if a tolerance is negative.
    """

    singular_tol: Scalar = 1e-3
    pole_tol: Scalar = 1e-4
    enabled: bool = eqx.field(static=True, default=True)
    root_finder: optx.AbstractRootFinder | None = None

    def __check_init__(self):
        _check("RollEvents", "singular_tol", self.singular_tol, lambda v: v >= 0, "a number >= 0")
        _check("RollEvents", "pole_tol", self.pole_tol, lambda v: v >= 0, "a number >= 0")
        if not isinstance(self.enabled, bool):
            raise ValueError(f"`RollEvents.enabled` must be a bool, got {self.enabled!r}")


class RollConstraints(eqx.Module):
    """How `roll` keeps the contact constraints (eqs. 23-24) and solves eq. 30.

    **Fields:**

    - `stabilize`: drift stabilization gain `k` (1/s). The integrated surface parameters drift
      off the algebraic constraints 23-24 (eq. 30 only keeps their derivatives zero); `k > 0`
      adds `−k·(eq. 23 residual)` to the eq.-22 right-hand side and `−k·(eq. 24 residual)` to
      eq. 29, so residuals decay like `exp(−k t)` instead of accumulating. Zero (default)
      integrates the paper's equations unchanged; `k` of order 1-10 / s.
    - `project`: number of Gauss-Newton iterations that, after every step, move the state back
      onto the contact manifold of eqs. 23-24 at the step's end time (minimum-norm correction
      in all `n_joints + 4` unknowns; a step that is not small is refused; static). `0`
      (default) is off; `1` holds the residual at rounding level at step ends. The states
      saved at `ts` (dense-output interpolations between step ends) are projected too, with
      `project + 1` iterations. Costs one Jacobian of the constraints and one extra
      vector-field evaluation per step. Combines with `stabilize`.
    - `length_scale`: length that scales the eq.-29 rows of M (see `eq30`) and the eq.-24
      residual in `start_residual` and in the projection (a concrete number when `project`).
    - `start_tol`: tolerance of the start check, the max of `‖eq. 23‖/length_scale` and
      `‖eq. 24‖` at `ts[0]` (`inconsistent_start` above it).
    - `linear_solve`: `"qr"` or `"direct"`, see `eq30` (static).

    **Raises:**

    `ValueError` naming the field if `stabilize` or `start_tol` is negative, `length_scale`
    not positive, `project` not an integer >= 0, or `linear_solve` unknown.
    """

    stabilize: Scalar = 0.0
    project: int = eqx.field(static=True, default=0)
    length_scale: Scalar = 1.0
    start_tol: Scalar = 1e-8
    linear_solve: LinearSolve = eqx.field(static=True, default="qr")

    def __check_init__(self):
        _check("RollConstraints", "stabilize", self.stabilize, lambda v: v >= 0, "a number >= 0")
        _check(
            "RollConstraints", "length_scale", self.length_scale, lambda v: v > 0, "a number > 0"
        )
        _check("RollConstraints", "start_tol", self.start_tol, lambda v: v >= 0, "a number >= 0")
        check_count("RollConstraints", "project", self.project, 0)
        check_linear_solve(self.linear_solve)


class Compaction(eqx.Module):
    """How a batch of trajectories runs on lanes that narrow as trajectories finish
    (`roll_batch`, and `jax.vmap(roll)`'s batching rule).

    All trajectories step together until at most `ceil(fractions[0] · B)` are unfinished,
    those continue on that many lanes until at most `ceil(fractions[1] · B)` are left, and so
    on. Every trajectory takes the same steps as in the lockstep loop.

    **Fields:**

    - `fractions`: the levels, as fractions of the batch, each in (0, 1) (static; each level
      is one more compiled loop).
    - `min_width`: the narrowest level (static; narrower lanes cost more per trajectory).
    - `min_batch`: smallest batch that `jax.vmap(roll)` and `roll_batch` compact (static;
      below it, lockstep costs less to compile and about the same to run).

    **Raises:**

    `ValueError` naming the field if `fractions` is not a tuple of numbers in (0, 1), or
    `min_width` or `min_batch` is not a positive integer.
    """

    fractions: tuple[float, ...] = eqx.field(static=True, default=(0.6, 0.15, 0.04))
    min_width: int = eqx.field(static=True, default=8)
    min_batch: int = eqx.field(static=True, default=128)

    def __check_init__(self):
        check_count("Compaction", "min_width", self.min_width, 1)
        check_count("Compaction", "min_batch", self.min_batch, 1)
        good = isinstance(self.fractions, tuple) and all(
            isinstance(f, int | float) and not isinstance(f, bool) and 0 < f < 1
            for f in self.fractions
        )
        if not good:
            raise ValueError(
                f"`Compaction.fractions` must be a tuple of numbers in (0, 1), "
                f"got {self.fractions!r}"
            )

    def widths(self, batch: int) -> tuple[int, ...]:
        """The lane widths of the levels after the first (static): `ceil(f · batch)` for each
        fraction, decreasing, at least `min_width`."""
        out = []
        for f in self.fractions:
            w = max(int(np.ceil(f * batch)), int(self.min_width))
            if w < (out[-1] if out else batch):
                out.append(w)
        return tuple(out)
