"""One configured solve of eq. 30: the vector field, the event margins, the step-size control,
the first step, and the `RollSolution` with its diagnostics and result codes (`_Solve`), shared by
`roll` (through `diffrax.diffeqsolve`) and `roll_batch` (its own step loop)."""

from collections.abc import Callable
from typing import cast

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.results import raise_if
from .._core.safe_math import safe_norm
from .._core.types import Array, ArrayLike, Bool, Float
from .._core.validation import is_traced
from .eq30 import (
    assemble,
    errors,
    kinematics,
    n_joints_of,
    pose_twist,
    sigma_rank,
    singularity_estimate,
    solve_rates,
    split_state,
)
from .margins import MARGINS, PRIORITY, domain_margin, joint_margin, pole_margin
from .options import RollConstraints, RollEvents, RollSteps
from .projection import ProjectedSolver, project
from .results import RollResults

__all__ = ["RollSolution", "SolveConfig", "check_ts", "throw_if_failed"]

_DTMIN = 1e-11  # smallest step, relative to the span of `ts` (see `RollResults.solver_failed`)


class RollSolution(eqx.Module):
    """Solution of `roll` (with a leading batch axis on every field from `roll_batch` or
    `jax.vmap(roll)`).

    Entries at saved times after an event are `inf` (diffrax's convention).

    **Fields:**

    - `ts`: saved times, shape `(T,)`, seconds.
    - `theta`: joint angles at `ts`, shape `(T, n_joints)`, rad.
    - `tip_uv`: fingertip surface parameters `(α, β)` at `ts`, shape `(T, 2)`.
    - `obj_uv`: object surface parameters `(η, ξ)` at `ts`, shape `(T, 2)`.
    - `contact_residual`: `‖eq. 23 residual‖` at `ts` (length), shape `(T,)`.
    - `normal_residual`: `‖eq. 24 residual‖` at `ts` (dimensionless), shape `(T,)`.
    - `eq30_residual`: `‖M θ̇′ − R V_b‖` at `ts` (length/s), shape `(T,)`.
    - `sigma_min`: smallest singular value of the row-scaled M at `ts` (the 7th for fingers
      with more than 3 joints, see `Eq30`), shape `(T,)`.
    - `t_final`: time the solve stopped (`ts[-1]`, or the event's time), shape `()`.
    - `y_final`: state at `t_final`, shape `(n_joints + 4,)`.
    - `start_residual`: max of the scaled eq. 23/24 residuals at `ts[0]`, shape `()`.
    - `result`: a `RollResults` item.
    - `stats`: diffrax statistics (`num_steps`, `num_accepted_steps`, `num_rejected_steps`,
      `max_steps`).
    """

    ts: Float[Array, " T"]
    theta: Float[Array, "T n"]
    tip_uv: Float[Array, "T 2"]
    obj_uv: Float[Array, "T 2"]
    contact_residual: Float[Array, " T"]
    normal_residual: Float[Array, " T"]
    eq30_residual: Float[Array, " T"]
    sigma_min: Float[Array, " T"]
    t_final: Float[Array, ""]
    y_final: Float[Array, " m"]
    start_residual: Float[Array, ""]
    result: RollResults
    stats: dict


class SolveConfig(eqx.Module):
    """The options of one solve, as `roll` and `roll_batch` take them."""

    solver: diffrax.AbstractSolver | None
    steps: RollSteps
    events: RollEvents
    constraints: RollConstraints
    n_joints: int | None = eqx.field(static=True)


def check_ts(ts: Float[ArrayLike, " T"]) -> Float[Array, " T"]:
    """Save times as a float array of shape `(T,)`, `T >= 2`; when concrete, finite and strictly
    monotonic (else a `ValueError` naming `ts`)."""
    ts = jnp.asarray(ts, dtype=float)
    if ts.ndim != 1 or ts.shape[0] < 2:
        raise ValueError(f"`ts` must have shape (T,) with T >= 2, got {ts.shape}")
    if not is_traced(ts):
        ts_np = np.asarray(ts)
        dts = np.diff(ts_np)
        if not (np.all(np.isfinite(ts_np)) and (np.all(dts > 0) or np.all(dts < 0))):
            raise ValueError(f"`ts` must be finite and strictly monotonic, got {ts_np}")
    return ts


def _check_surface(surface: Callable, name: str) -> None:
    try:
        out = jax.eval_shape(surface, jax.ShapeDtypeStruct((2,), float))
    except Exception as err:  # noqa: BLE001 -- re-raised with context
        raise ValueError(f"`{name}` must be a surface c(u) with u of shape (2,): {err}") from err
    if getattr(out, "shape", None) != (3,):
        raise ValueError(
            f"`{name}` must return a point of shape (3,) for u of shape (2,), "
            f"got {getattr(out, 'shape', type(out))}"
        )


def _finite_or_zero(y: Array) -> Array:
    return jnp.where(jnp.isfinite(y), y, 0.0)


def _initial_step(field, t0, y0, args, direction, rtol, atol, error_order) -> Float[Array, ""]:
    """First step size by the Hairer-Norsett-Wanner heuristic (Solving ODEs I, II.4): the
    estimate that `diffrax.PIDController` means to make for `dt0=None`.

    diffrax 0.7 wraps the terms (`WrapTerm`) before the controller sees them, so its own check
    for an `ODETerm` fails and every solve would start at `dt = 0.01` whatever the problem, then
    spend a step or two growing out of it. Two field evaluations; no gradient (the step
    sequence is not differentiated); falls back to 0.01 when the start is non-finite."""
    scale = atol + jnp.abs(y0) * rtol

    def rms(x):
        return jnp.sqrt(jnp.mean(x * x))

    def first_guess(f0):
        d0, d1 = rms(y0 / scale), rms(f0 / scale)
        tiny = (d0 < 1e-5) | (d1 < 1e-5)
        return d1, jnp.where(tiny, 1e-6, 0.01 * d0 / jnp.where(tiny, 1.0, d1))

    # The two evaluations, f0 = f(t0, y0) and f1 = f(t0 + h0, y0 + h0 f0), as one loop of two
    # iterations: one copy of the vector field in the compiled program instead of two.
    def evaluate(i, fs):
        h0 = direction * first_guess(fs[0])[1] * (i > 0)
        return fs.at[i].set(field(t0 + h0, y0 + h0 * fs[0], args))

    f0, f1 = jax.lax.fori_loop(0, 2, evaluate, jnp.zeros((2,) + y0.shape, y0.dtype))
    d1, h0 = first_guess(f0)
    d2 = rms((f1 - f0) / scale) / h0
    md = jnp.maximum(d1, d2)
    flat = md <= 1e-15
    h1 = jnp.where(
        flat, jnp.maximum(1e-6, 1e-3 * h0), (0.01 / jnp.where(flat, 1.0, md)) ** (1.0 / error_order)
    )
    h = jax.lax.stop_gradient(jnp.minimum(100.0 * h0, h1))
    return jnp.where(jnp.isfinite(h) & (h > 0), h, 0.01)


# inherited items type as the base enumeration's; at run time they are RollResults items
_SUCCESSFUL = cast(RollResults, RollResults.successful)
_NONFINITE = cast(RollResults, RollResults.nonfinite)
_MAX_STEPS = cast(RollResults, RollResults.max_steps_reached)


def throw_if_failed(sol: RollSolution) -> RollSolution:
    """`sol`, raising at run time (after the solve) unless its result is `successful` (the
    `throw` option; under `vmap` one failing element raises for the whole batch)."""
    failed = sol.result != RollResults.successful
    return eqx.tree_at(lambda s: s.y_final, sol, raise_if(sol.result, sol.y_final, failed))


class _Solve:
    """One configured solve of eq. 30 (`roll`'s options), shared by `roll`
    (`diffrax.diffeqsolve`) and `roll_batch` (its own step loop): the vector field, the event
    margins, the step-size controller, the first step, and the diagnostics and result codes
    computed from a finished integration (`finish`).

    Plain Python holding static options, callables and the direction of `ts`; the values
    (`args = (fk, tip, obj, motion)`, `y0`) are passed to the methods, so one instance serves a
    batch that shares `ts`."""

    def __init__(self, fk, tip, obj, y0: Array, ts: Array, config: SolveConfig):
        self.n = n = n_joints_of(fk, config.n_joints)
        split_state(y0, n)
        # diffrax integrates in normalized time direction × t (increasing): event conditions
        # and solver steps see that time
        self.direction = jnp.where(ts[-1] >= ts[0], 1.0, -1.0)
        _check_surface(tip, "tip")
        _check_surface(obj, "obj")
        self.steps, self.events, self.constraints = config.steps, config.events, config.constraints
        solver = diffrax.Dopri8() if config.solver is None else config.solver
        c = config.constraints
        if c.project:
            scale = float(np.asarray(c.length_scale))  # (static in the solver)
            solver = ProjectedSolver(solver, n, scale, c.project, self.direction)
        self.solver = solver

    def field(self, t, y, args):
        fk, tip, obj, motion = args
        o_b, b_r, do_b, w_b = pose_twist(motion, t)
        k = kinematics(fk, tip, obj, y, b_r, self.n)
        e_c, e_n = errors(k, o_b)
        c = self.constraints
        return solve_rates(k, do_b, w_b, e_c, e_n, c.stabilize, c.linear_solve)

    def margins(self, t, y, args):
        """All event margins from one kinematics evaluation (each crosses zero at its event),
        in the order of `MARGINS`."""
        fk, tip, obj, motion = args
        y = _finite_or_zero(y)
        _, b_r = motion(t)
        k = kinematics(fk, tip, obj, y, jnp.asarray(b_r), self.n)
        m = assemble(k, self.n, self.constraints.length_scale)[0]
        return self._margins(fk, tip, obj, y, k, m)

    def _margins(self, fk, tip, obj, y, k, m):
        """`margins` from the state's kinematics `k` and eq.-30 matrix `m` (finite `y`)."""
        theta, ut, ub = split_state(y, self.n)
        sigma = singularity_estimate(m)
        return jnp.stack(
            [
                sigma - self.events.singular_tol,
                pole_margin(k) - self.events.pole_tol,
                joint_margin(fk, theta),
                jnp.minimum(domain_margin(tip, ut), domain_margin(obj, ub)),
            ]
        )

    def margin_condition(self, t, y, args, **kw):
        """The margin event's condition at diffrax's normalized time `t` (`direction ×` the
        true time, negated for a backward solve): the smallest margin at the true time."""
        return jnp.min(self.margins(self.direction * t, y, args))

    @staticmethod
    def nonfinite_condition(t, y, args, **kw):
        """The non-finite event's condition: the state is not finite."""
        return jnp.logical_not(jnp.all(jnp.isfinite(y)))

    def event(self) -> diffrax.Event | None:
        """The diffrax event (`None` without events), with the two conditions above (diffrax
        calls them by keyword, with its normalized time)."""
        if not self.events.enabled:
            return None
        return diffrax.Event(
            {"margin": self.margin_condition, "nonfinite": self.nonfinite_condition},
            root_finder=self.events.root_finder,
            direction={"margin": False, "nonfinite": None},
        )

    def controller(self, ts: Array) -> diffrax.PIDController:
        # dtmin: a vector field that turns non-finite ahead (e.g. the object motion) makes the
        # controller reject and shrink forever; stop at a tiny step instead (and probe in
        # `finish`).
        span = jnp.abs(ts[-1] - ts[0])
        return diffrax.PIDController(
            rtol=self.steps.rtol,
            atol=self.steps.atol,
            dtmax=self.steps.dtmax,
            dtmin=_DTMIN * span,
            force_dtmin=False,
        )

    def first_step(self, ts, y0, args):
        """The signed first step: `dt0` if given, else the Hairer-Wanner estimate."""
        s = self.steps
        if s.dt0 is not None:  # (its magnitude: the sign is the direction of ts)
            return self.direction * jnp.abs(s.dt0)
        error_order = self.solver.error_order(diffrax.ODETerm(self.field))
        if error_order is None:
            return None
        h = _initial_step(self.field, ts[0], y0, args, self.direction, s.rtol, s.atol, error_order)
        h = jnp.minimum(h, jnp.abs(ts[-1] - ts[0]))
        if s.dtmax is not None:
            h = jnp.minimum(h, s.dtmax)
        return self.direction * h

    def _project_saved(self, args, ts, ys):
        """Project the states saved between step ends (dense-output values of unprojected
        steps, off the manifold by an interpolation error rather than one step's drift) with
        one more iteration; rows past an early stop are inf and are left alone."""
        fk, tip, obj, motion = args
        c = self.constraints

        def proj(t, y):
            ok = jnp.all(jnp.isfinite(y))
            y_ok = jnp.where(ok, y, 0.0)
            yp = project(fk, tip, obj, motion(t), y_ok, self.n, c.length_scale, c.project + 1)
            return jnp.where(ok, yp, y)

        return jax.vmap(proj)(ts, ys)

    def _diagnostics(self, args, t, y):
        """Residuals of eqs. 23, 24 and 30 and the singularity measure at one state (NaN where
        `y` is not finite), and the event margins there (`margins`), from one kinematics."""
        fk, tip, obj, motion = args
        c = self.constraints
        finite = jnp.all(jnp.isfinite(y))
        y = _finite_or_zero(y)
        o_b, b_r, do_b, w_b = pose_twist(motion, t)
        k = kinematics(fk, tip, obj, y, b_r, self.n)
        e_c, e_n = errors(k, o_b)
        rates = solve_rates(k, do_b, w_b, e_c, e_n, c.stabilize, c.linear_solve)
        m, r = assemble(k, self.n, c.length_scale)
        v = jnp.concatenate([do_b, w_b])
        diag = (safe_norm(e_c), safe_norm(e_n), safe_norm(m @ rates - r @ v), sigma_rank(m))
        diag = tuple(jnp.where(finite, x, jnp.nan) for x in diag)
        return diag, self._margins(fk, tip, obj, y, k, m)

    def _nonfinite_ahead(self, args, span, t_final, y_final, dt_min: Bool[Array, ""]):
        """Whether the vector field is non-finite just past `t_final` (a motion that turns
        NaN/inf mid-run), evaluated only where `dt_min`: a while loop that runs at most once,
        because under vmap a `cond` becomes a select that evaluates the probe for every
        element, while a batched loop runs only if some element needs it."""

        def probe(carry):
            t_end, y_end = jax.lax.stop_gradient((t_final, _finite_or_zero(y_final)))
            probe_t = t_end + self.direction * span * jnp.logspace(-10, -2, 9)
            ok = jax.vmap(lambda t: jnp.all(jnp.isfinite(self.field(t, y_end, args))))(probe_t)
            return jnp.zeros((), bool), ~jnp.all(ok)

        _, ahead = jax.lax.while_loop(lambda c: c[0], probe, (dt_min, jnp.zeros((), bool)))
        return ahead

    def _result(self, args, span, t_final, y_final, result, event_mask, mg_start, mg_final):
        """The `RollResults` code of a finished integration (before the start check)."""
        out = _SUCCESSFUL
        out = RollResults.where(
            result == diffrax.RESULTS.successful, out, RollResults.solver_failed
        )
        out = RollResults.where(result == diffrax.RESULTS.max_steps_reached, _MAX_STEPS, out)
        # The step size collapsed: if the vector field is non-finite just past t_final, say so;
        # otherwise it stays `solver_failed`.
        dt_min = result == diffrax.RESULTS.dt_min_reached
        ahead = self._nonfinite_ahead(args, span, t_final, y_final, dt_min)
        out = RollResults.where(dt_min & ahead, _NONFINITE, out)
        if self.events.enabled:
            occurred = result == diffrax.RESULTS.event_occurred
            # Which margin stopped the solve: among those crossed at the final state, the most
            # specific cause wins (a chart pole also makes M singular, so `singular` comes
            # last).
            rel = (mg_final / (jnp.abs(mg_start) + 1e-300))[jnp.array(PRIORITY)]
            crossed = rel <= 1e-6  # (a root-found event sits at ~0, a step-end one below 0)
            which = jnp.where(jnp.any(crossed), jnp.argmax(crossed), jnp.argmin(rel))
            for rank, i in enumerate(PRIORITY):
                hit = occurred & event_mask["margin"] & (which == rank)
                out = RollResults.where(hit, getattr(RollResults, MARGINS[i]), out)
            out = RollResults.where(occurred & event_mask["nonfinite"], _NONFINITE, out)
            # conditions already violated at the start never "cross" zero: check them
            for i in reversed(PRIORITY):
                out = RollResults.where(mg_start[i] <= 0, getattr(RollResults, MARGINS[i]), out)
        finite_end = jnp.all(jnp.isfinite(y_final)) | (out != RollResults.successful)
        return RollResults.where(finite_end, out, _NONFINITE)

    def finish(
        self,
        args: tuple,
        y0: Float[Array, " m"],
        ts: Float[Array, " T"],
        ys: Float[Array, "T m"],
        t_final: Float[Array, ""],
        y_final: Float[Array, " m"],
        result: diffrax.RESULTS,
        event_mask: dict | None,
        stats: dict,
    ) -> RollSolution:
        """The `RollSolution` of a finished integration: `ys` the states saved at `ts` (`inf`
        rows after a stop), `(t_final, y_final)` where it stopped, `result` a `diffrax.RESULTS`
        item, `event_mask` diffrax's `{"margin", "nonfinite"}` flags (`None` without
        events)."""
        n = self.n
        span = jnp.abs(ts[-1] - ts[0])
        if self.constraints.project:
            ys = self._project_saved(args, ts, ys)

        # Diagnostics at the saved times, in one batched evaluation; row 0, the first saved
        # time, is evaluated at the start state y0 itself (the start check). The event margins
        # at the start (row 0) and at the final state (one more row, whose diagnostics are not
        # used: only which event stopped the solve is read there) come from the same
        # evaluation: one copy of the kinematics in the compiled program instead of two.
        valid = jnp.all(jnp.isfinite(ys), axis=1)
        all_y = jnp.concatenate([y0[None], jnp.where(valid[1:, None], ys[1:], y0), y_final[None]])
        all_t = jnp.concatenate([ts, t_final[None]])
        diag, mg = jax.vmap(lambda t, y: self._diagnostics(args, t, y))(all_t, all_y)
        ec, en, r30, smin = (x[:-1] for x in diag)
        mg_start, mg_final = jax.lax.stop_gradient((mg[0], mg[-1]))
        c = self.constraints
        start_res = jnp.maximum(ec[0] / c.length_scale, en[0])
        out = self._result(args, span, t_final, y_final, result, event_mask, mg_start, mg_final)
        out = RollResults.where(~(start_res <= c.start_tol), RollResults.inconsistent_start, out)
        out = RollResults.where(jnp.isfinite(start_res), out, _NONFINITE)

        inf = jnp.inf
        ec, en, r30, smin = (jnp.where(valid, x, inf) for x in (ec, en, r30, smin))
        return RollSolution(
            ts=ts,
            theta=ys[:, :n],
            tip_uv=ys[:, n : n + 2],
            obj_uv=ys[:, n + 2 :],
            contact_residual=ec,
            normal_residual=en,
            eq30_residual=r30,
            sigma_min=smin,
            t_final=t_final,
            y_final=y_final,
            start_residual=start_res,
            result=out,
            stats=stats,
        )
