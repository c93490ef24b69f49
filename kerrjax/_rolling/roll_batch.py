"""Batched rolling: many trajectories of eq. 30 at about the cost of their own steps.

A plain `vmap` of the solve is one batched `while` loop in which every element steps until the
slowest one has finished: a batch costs `max(steps) × batch`, and the step counts of random
trajectories are skewed. `roll_batch` runs the same loop on *lanes* that narrow as trajectories
finish: all B trajectories step together until no more than `widths[0]` are unfinished; those
are gathered into `widths[0]` lanes and step on until no more than `widths[1]` are left; and so
on, the last lanes running to the end (`Compaction`). Finished trajectories are written out as
they end, so a narrow level costs only its own width.

The step loop is written here (diffrax's `diffeqsolve` runs one fixed batch from start to end),
from diffrax's own parts: the solver's `init`/`step` and dense interpolation, the
`PIDController`'s `init`/`adapt_step_size`. It follows `diffeqsolve`'s loop step for step (time
normalized to increase, the clip to `t1`, saving at `ts` by interpolation, event conditions
after every step, `max_steps`), so every trajectory takes the steps it takes in `roll` and
agrees with it to rounding. What it does not have: adjoints (it is the forward pass only) and
locating an event's time by root finding (`RollEvents.root_finder`); `roll`'s batching rule runs
those batches lockstep.
"""

from collections.abc import Callable

import diffrax
import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
import numpy as np
from diffrax import RESULTS, ODETerm

from .._core.compile import fast_jit
from .._core.progress import ProgressLike, check_progress, eager, progress_bar
from .._core.results import result_from_code
from .._core.sharding import map_shards
from .._core.types import Array, ArrayLike, Bool, Float, Int
from .options import Compaction, RollConstraints, RollEvents, RollSteps
from .solve import RollSolution, SolveConfig, _Solve, check_ts, throw_if_failed

__all__ = ["roll_batch"]

_STATS = ("num_steps", "num_accepted_steps", "num_rejected_steps")
# With progress on, an eager batch of at least `_PIECES_MIN` trajectories runs as
# `_PIECES` host-side pieces of one compiled size (the last padded), reported as each ends.
_PIECES, _PIECES_MIN = 10, 64


def _leading(tree, name: str) -> int | None:
    sizes = {np.shape(v)[0] if np.ndim(v) else None for v in jax.tree.leaves(tree)}
    if None in sizes or len(sizes) > 1:
        raise ValueError(
            f"`{name}`: batched (in_axes 0) leaves must have one common leading axis, "
            f"got leading sizes {sorted(s for s in sizes if s is not None)}"
        )
    return sizes.pop() if sizes else None


@jax.custom_jvp
def _no_derivative(x):
    return x


@_no_derivative.defjvp
def _no_derivative_jvp(primals, tangents):
    raise TypeError(
        "roll_batch is not differentiable (its step loop is its own, with no adjoint); for "
        "gradients use jax.vmap(kerrjax.roll), whose reverse mode is diffrax's adjoint"
    )


class _Lane(eqx.Module):
    """One lane of `roll_batch`'s loop: trajectory `idx` and diffeqsolve's loop state for it
    (internal time `τ = direction × t`)."""

    idx: Int[Array, ""]  # the trajectory in this lane
    active: Bool[Array, ""]  # its trajectory has not ended yet
    tprev: Float[Array, ""]
    tnext: Float[Array, ""]
    y: Float[Array, " m"]
    solver_state: object
    controller_state: object
    margin: Float[Array, ""]  # last value of the margin event's condition
    mask: dict  # diffrax's event mask {"margin", "nonfinite"}
    result: Int[Array, ""]  # diffrax.RESULTS value
    num_steps: Int[Array, ""]
    num_accepted_steps: Int[Array, ""]
    num_rejected_steps: Int[Array, ""]
    save_index: Int[Array, ""]  # next entry of ts to save


def roll_batch(
    fk: Callable,
    tip: Callable,
    obj: Callable,
    motion: Callable,
    y0: Float[ArrayLike, "B m"],
    ts: Float[ArrayLike, " T"],
    *,
    in_axes: tuple = (None, None, None, 0),
    solver: diffrax.AbstractSolver | None = None,
    steps: RollSteps = RollSteps(),  # noqa: B008 (immutable modules)
    events: RollEvents = RollEvents(),  # noqa: B008
    constraints: RollConstraints = RollConstraints(),  # noqa: B008
    n_joints: int | None = None,
    compaction: Compaction = Compaction(),  # noqa: B008
    throw: bool = False,
    progress: ProgressLike = "auto",
) -> RollSolution:
    """`jax.vmap(roll)` over a batch of starts, on lanes that narrow as trajectories finish.

    `jax.vmap(roll)` runs batches of `Compaction.min_batch` or more through this loop (its
    batching rule); call it directly to pass `in_axes` explicitly. Every trajectory takes the
    steps it takes in `roll`, so the answers are the lockstep
    `jax.vmap(roll, in_axes=(*in_axes, 0, None))(fk, tip, obj, motion, y0, ts)`'s to rounding,
    with the same `stats`. Wrap it in `jax.jit`. Not differentiable: use `jax.vmap(roll)` for
    gradients.

    **Arguments:**

    - `fk`, `tip`, `obj`, `motion`: as in `roll`; batched where `in_axes` says 0 (a pytree
      whose every array leaf has leading axis B, e.g. `jax.vmap(kj.Sphere)(radii)` for B
      fingertip radii), shared where it says `None`.
    - `y0`: starts, shape `(B, n_joints + 4)`, each satisfying eqs. 23-24 (as in `roll`).
    - `ts`: save times shared by the batch, shape `(T,)`, seconds.
    - `in_axes`: `0` or `None` for each of `(fk, tip, obj, motion)`.
    - `solver`, `steps`, `events`, `constraints`, `n_joints`: as in `roll` (`steps.max_steps`
      is each trajectory's budget); `events.root_finder` must be `None`.
    - `compaction`: the levels of lanes, a `Compaction`. A batch smaller than its `min_batch`
      (128; per device for a sharded batch, as in `jax.vmap(roll)`) runs lockstep, on one
      level: each level is one more copy of the step loop to compile, and on so few lanes it
      saves little (`Compaction(min_batch=1)` compacts any batch).
    - `throw`: raise (at run time) if any trajectory's result is not successful.
    - `progress`: report the trajectories done: `"auto"` (a tqdm bar when the call is eager
      and runs in a terminal or a Jupyter kernel), `True` (a bar), `False`/`None` (nothing),
      or a callable called as `progress(done, B)`. Off under a trace (`jit`, `vmap`, `grad`):
      nothing is reported from inside a compiled program. When it reports, an eager batch of
      64 or more runs as 10 host-side pieces of one compiled size (each piece compacts its own
      lanes; every trajectory takes the same steps, so the answers agree to rounding); a
      smaller one is one piece.

    **Returns:**

    A `RollSolution` with a leading batch axis B on every field (as from `vmap`).

    **Raises:**

    `ValueError` (at trace time) for wrong `y0`/`ts`/`in_axes` shapes, batched leaves whose
    leading axis is not B, a `root_finder` or a `progress` that is not one of its values;
    `TypeError` under `jax.grad`/`jax.jvp`.
    """
    progress = check_progress(progress)
    if not isinstance(compaction, Compaction):
        raise TypeError(f"`compaction` must be a kerrjax.Compaction, got {compaction!r}")
    if events.root_finder is not None:
        raise ValueError(
            f"`events.root_finder` must be None in roll_batch (its loop stops at step ends), "
            f"got {events.root_finder!r}"
        )
    config = SolveConfig(solver, steps, events, constraints, n_joints)
    args = (fk, tip, obj, motion, y0, ts, tuple(in_axes), config, compaction)
    if eager(fk, tip, obj, motion, y0, ts):
        total = int(np.shape(y0)[0]) if np.ndim(y0) == 2 else 0
        with progress_bar(progress, total, "roll_batch", unit="traj") as bar:
            sol = _in_pieces(bar, *args) if bar.kind != "off" else batch_solve(*args)
    else:
        sol = batch_solve(*args)
    # the step budget per trajectory, as `jax.vmap(roll)` gives it (and laid out as the batch)
    budget = jnp.full_like(sol.stats["num_steps"], config.steps.max_steps)
    sol = eqx.tree_at(lambda s: s.stats, sol, {**sol.stats, "max_steps": budget})
    return throw_if_failed(sol) if throw else sol


def _in_pieces(bar, fk, tip, obj, motion, y0, ts, in_axes, config, compaction) -> RollSolution:
    """`batch_solve` of an eager batch in host-side pieces, each reported to `bar` as it ends:
    `_PIECES` pieces of one compiled size (the last padded with copies of the last trajectory)
    for a batch of at least `_PIECES_MIN` on one device, else one piece."""
    y0 = jnp.asarray(y0, dtype=float)
    B = y0.shape[0] if y0.ndim == 2 else 0
    leaves = [v for v in jax.tree.leaves((fk, tip, obj, motion, y0)) if isinstance(v, jax.Array)]
    if B < _PIECES_MIN or any(len(v.sharding.device_set) > 1 for v in leaves):
        sol = batch_solve(fk, tip, obj, motion, y0, ts, in_axes, config, compaction)
        bar.update(B)
        return sol
    size = -(-B // _PIECES)
    if B >= compaction.min_batch:  # the pieces compact as the whole batch would
        compaction = Compaction(compaction.fractions, compaction.min_width, min_batch=1)
    pieces = []
    for start in range(0, B, size):
        idx = np.minimum(np.arange(start, start + size), B - 1)
        fk_, tip_, obj_, motion_ = (
            jax.tree.map(lambda v, idx=idx: jnp.asarray(v)[idx], a) if ax == 0 else a
            for a, ax in zip((fk, tip, obj, motion), in_axes)
        )
        sol = _batch_solve_jit(fk_, tip_, obj_, motion_, y0[idx], ts, in_axes, config, compaction)
        pieces.append(jax.block_until_ready(sol))
        bar.update(min(size, B - start))

    def join(*xs):  # (batch axis on every field but max_steps, replaced in roll_batch)
        return jnp.concatenate(xs)[:B] if np.ndim(xs[0]) else xs[0]

    return jax.tree.map(join, *pieces)


def batch_solve(
    fk, tip, obj, motion, y0, ts, in_axes: tuple, config: SolveConfig, compaction: Compaction
) -> RollSolution:
    """The loop of `roll_batch` (its arguments, with the options as one `SolveConfig`)."""
    y0 = jnp.asarray(y0, dtype=float)
    if y0.ndim != 2:
        raise ValueError(f"`y0` must have shape (B, n_joints + 4), got {y0.shape}")
    B = y0.shape[0]
    # (checked here: inside, each trajectory's save times are traced, so roll cannot)
    ts = check_ts(ts)
    if len(in_axes) != 4 or any(a not in (0, None) for a in in_axes):
        raise ValueError(f"`in_axes` must be four entries, each 0 or None, got {in_axes}")
    for name, arg, ax in zip(("fk", "tip", "obj", "motion"), (fk, tip, obj, motion), in_axes):
        if ax == 0 and _leading(arg, name) not in (None, B):
            raise ValueError(f"`{name}`: batched leaves must have leading axis B = {B} (y0)")
    # A batch sharded over devices runs its own lanes on each device (`map_shards`): lanes
    # narrow per shard, and nothing is gathered.
    batched = [
        ax == 0 and eqx.is_array(v)
        for a, ax in zip((fk, tip, obj, motion), in_axes)
        for v in jax.tree.leaves(a)
    ]
    batched += [True, False]  # y0, ts

    def local(_, fk, tip, obj, motion, y0, ts):
        return _lanes(fk, tip, obj, motion, y0, ts, in_axes, config, compaction)

    return map_shards(local, B, batched, fk, tip, obj, motion, y0, ts)


# one compiled piece (`_in_pieces`), cached across the pieces and calls of one size
_batch_solve_jit = fast_jit(batch_solve, filter=True)


def _lanes(
    fk, tip, obj, motion, y0, ts, in_axes: tuple, config: SolveConfig, compaction: Compaction
) -> RollSolution:
    """`batch_solve` on one device's batch (checked arguments)."""
    B = y0.shape[0]
    # below min_batch one level (lockstep): each level is one more copy of the step loop to
    # compile (roll_batch of 16: 36 -> 23 CPU s) and saves little on so few lanes
    widths = compaction.widths(B) if B >= compaction.min_batch else ()
    max_steps = config.steps.max_steps
    guard = lambda v: _no_derivative(v) if eqx.is_inexact_array(v) else v  # noqa: E731
    fk, tip, obj, motion, y0, ts = jax.tree.map(guard, (fk, tip, obj, motion, y0, ts))
    batched_args = (fk, tip, obj, motion)

    def take(idx):
        return tuple(
            jax.tree.map(lambda v: v[idx], a) if ax == 0 else a
            for a, ax in zip(batched_args, in_axes)
        )

    first = take(0)  # one trajectory's arguments, for the checks of the options
    p = _Solve(first[0], first[1], first[2], y0[0], ts, config)

    # diffeqsolve's normalized time: tau = direction * t increases from t0 to t1
    direction = p.direction
    taus = direction * ts
    t0, t1 = taus[0], taus[-1]
    t1_floor = t1  # (diffrax's threshold for the clip to t1: 100 ULPs below it)
    for _ in range(100):
        t1_floor = eqxi.prevbefore(t1_floor)
    term = ODETerm(lambda tau, y, args: direction * p.field(direction * tau, y, args))
    solver, controller = p.solver, p.controller(ts)
    error_order = solver.error_order(term)
    if error_order is None:
        raise ValueError(f"`solver` must be adaptive (have an error estimate), got {solver!r}")
    event = p.events.enabled
    ok = RESULTS.successful._value

    margin = p.margin_condition  # (at the normalized time tau, as diffrax calls it)

    def nonfinite(y):
        return p.nonfinite_condition(None, y, None)

    def start(idx):
        """Trajectory `idx`'s lane at its start, as diffeqsolve initializes its loop."""
        args, y = take(idx), y0[idx]
        dt0 = p.first_step(ts, y, args)
        dt0 = None if dt0 is None else direction * dt0
        tnext, cstate = controller.init(term, t0, t1, y, dt0, args, solver.func, error_order)
        tnext = jnp.minimum(tnext, t1)
        false = jnp.zeros((), bool)
        mask = {"margin": false, "nonfinite": nonfinite(y) if event else false}
        result = jnp.where(mask["nonfinite"], RESULTS.event_occurred._value, ok)
        zero = jnp.zeros((), jnp.int32)
        return _Lane(
            idx=jnp.asarray(idx, jnp.int32),
            active=jnp.ones((), bool),
            tprev=t0,
            tnext=tnext,
            y=y,
            solver_state=solver.init(term, t0, tnext, y, args),
            controller_state=cstate,
            margin=margin(t0, y, args) if event else jnp.zeros(()),
            mask=mask,
            result=result.astype(jnp.int32),
            num_steps=zero,
            num_accepted_steps=zero,
            num_rejected_steps=zero,
            save_index=zero,
        )

    def going(lane):  # diffeqsolve's loop condition
        return (lane.tprev < t1) & (lane.result == ok) & (lane.num_steps < max_steps)

    def step(lane):
        """diffeqsolve's loop body for this lane; also the rows it saves at `ts`."""
        args = take(lane.idx)
        # (made_jump: always False, as the PID controller without jump_ts returns it; the
        # projecting solver ignores it)
        y1, y_error, dense_info, sstate, sresult = solver.step(
            term, lane.tprev, lane.tnext, lane.y, args, lane.solver_state, False
        )
        y_error = jax.tree.map(lambda e: jnp.where(jnp.isnan(e), jnp.inf, e), y_error)
        keep, tprev, tnext, _, cstate, cresult = controller.adapt_step_size(
            lane.tprev, lane.tnext, lane.y, y1, args, y_error, error_order, lane.controller_state
        )
        tprev = jnp.minimum(tprev, t1)
        tnext = jnp.where(tnext > t1_floor, jnp.where(keep, t1, tprev + 0.5 * (t1 - tprev)), tnext)
        y = jnp.where(keep, y1, lane.y)
        sstate = jax.tree.map(lambda a, b: jnp.where(keep, a, b), sstate, lane.solver_state)
        result = jnp.where(lane.result == ok, jnp.where(keep, sresult._value, ok), lane.result)
        result = jnp.where(result == ok, cresult._value, result)

        # ts in this step (from save_index on, up to its end), by dense interpolation
        interp = solver.interpolation_cls(t0=lane.tprev, t1=lane.tnext, **dense_info)
        j = jnp.arange(taus.shape[0])
        save = keep & (j >= lane.save_index) & (taus <= lane.tnext)
        rows = jax.vmap(interp.evaluate)(taus)

        mask, mg = lane.mask, lane.margin
        if event:
            # (at the candidate step end: the new state where the step is kept, else the
            # margin stays)
            mg = jnp.where(keep, margin(lane.tnext, y1, args), lane.margin)
            m_hit = (jnp.sign(lane.margin) > 0) & (jnp.sign(mg) <= 0)
            nf_hit = nonfinite(y) & ~m_hit
            mask = {"margin": m_hit, "nonfinite": nf_hit}
            result = jnp.where(m_hit | nf_hit, RESULTS.event_occurred._value, result)
        new = eqx.tree_at(
            lambda s: (
                s.tprev,
                s.tnext,
                s.y,
                s.solver_state,
                s.controller_state,
                s.margin,
                s.mask,
                s.result,
                s.num_steps,
                s.num_accepted_steps,
                s.num_rejected_steps,
                s.save_index,
            ),
            lane,
            (
                tprev,
                tnext,
                y,
                sstate,
                cstate,
                mg,
                mask,
                result.astype(jnp.int32),
                lane.num_steps + 1,
                lane.num_accepted_steps + keep,
                lane.num_rejected_steps + ~keep,
                (lane.save_index + jnp.sum(save)).astype(jnp.int32),
            ),
        )
        return new, rows, save

    def where(c, a, b):
        return jax.tree.map(
            lambda u, v: jnp.where(c.reshape(c.shape + (1,) * (u.ndim - 1)), u, v), a, b
        )

    def iterate(carry):
        lanes, out = carry
        live = lanes.active & jax.vmap(going)(lanes)
        stepped, rows, save = jax.vmap(step)(lanes)
        lanes = where(live, stepped, lanes)
        save &= live[:, None]
        idx = jnp.where(lanes.active, lanes.idx, B)  # (B: out of range, dropped)
        out["ys"] = (
            out["ys"]
            .at[idx]
            .set(jnp.where(save[..., None], rows, out["ys"].at[idx].get(mode="clip")), mode="drop")
        )
        # trajectories that have ended: write them out, free their lanes
        ended = lanes.active & ~jax.vmap(going)(lanes)
        done = jnp.where(ended, lanes.idx, B)
        res = jnp.where(
            (lanes.tprev < t1) & (lanes.result == ok),
            RESULTS.max_steps_reached._value,
            lanes.result,
        )
        for key, val in (
            ("t_final", direction * lanes.tprev),
            ("y_final", lanes.y),
            ("result", res),
            ("margin", lanes.mask["margin"]),
            ("nonfinite", lanes.mask["nonfinite"]),
            *((k, getattr(lanes, k)) for k in _STATS),
        ):
            out[key] = out[key].at[done].set(val.astype(out[key].dtype), mode="drop")
        return eqx.tree_at(lambda s: s.active, lanes, lanes.active & ~ended), out

    m = y0.shape[1]
    out = dict(
        ys=jnp.full((B, ts.shape[0], m), jnp.inf),
        t_final=jnp.zeros((B,)),
        y_final=jnp.zeros((B, m)),
        result=jnp.zeros((B,), jnp.int32),
        margin=jnp.zeros((B,), bool),
        nonfinite=jnp.zeros((B,), bool),
        **{k: jnp.zeros((B,), jnp.int32) for k in _STATS},
    )
    lanes = jax.vmap(start)(jnp.arange(B))  # level 0: every trajectory in its own lane
    for w in (*widths, 0):
        lanes, out = jax.lax.while_loop(
            lambda c, w=w: jnp.sum(c[0].active) > w, iterate, (lanes, out)
        )
        if w:  # the (at most w) unfinished ones move to w lanes
            order = jnp.argsort(~lanes.active, stable=True)[:w]
            lanes = jax.tree.map(lambda v, order=order: v[order], lanes)

    # diagnostics and result codes of every trajectory, at full width (as roll's own)
    def finish(idx, ys, t_final, y_final, result, margin_hit, nonfinite_hit, stats):
        mask = {"margin": margin_hit, "nonfinite": nonfinite_hit} if event else None
        return p.finish(
            take(idx),
            y0[idx],
            ts,
            ys,
            t_final,
            y_final,
            result_from_code(result, RESULTS),
            mask,
            stats,
        )

    sol = jax.vmap(finish)(
        jnp.arange(B),
        out["ys"],
        out["t_final"],
        out["y_final"],
        out["result"],
        out["margin"],
        out["nonfinite"],
        {k: out[k] for k in _STATS},
    )
    return eqx.tree_at(lambda s: s.stats, sol, {**sol.stats, "max_steps": max_steps})
