"""`kerrjax.roll`: the rolling integration of eq. 30, with a batching rule for `jax.vmap`.

`jax.vmap` of a diffrax solve is one batched `while` loop: every element steps until the
slowest has finished, and the step counts of random trajectories are skewed. `roll` therefore
carries a `jax.custom_batching.custom_vmap` rule: a large enough batch runs as `roll_batch`'s
loop (the same steps, on lanes that narrow as trajectories finish); a small one, one whose save
times are batched, or one with a `RollEvents.root_finder` runs the plain lockstep loop.

`custom_vmap` has no reverse mode, so the batched function sits inside a `custom_vjp` (or, for
diffrax's forward-mode adjoints, a `custom_jvp`) whose rule is the plain solve's own
`jax.vjp`/`jax.jvp`: `jax.vmap(jax.grad(...))` differentiates the lockstep loop with the chosen
diffrax adjoint, exactly as without the rule. Values that `motion`, `fk` or the surfaces capture
in Python closures (not as pytree leaves) are found by tracing the solve once and passed across
both custom rules explicitly, so closures can be batched and differentiated (a batch of
closures runs the lockstep loop).
"""

import functools
from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jax.extend.core import ClosedJaxpr, jaxpr_as_fun

from .._core.compile import fast_jit
from .._core.sharding import explain_vmap_sharding, per_shard
from .._core.types import ArrayLike, Float
from .._core.validation import is_traced
from .options import Compaction, RollConstraints, RollEvents, RollSteps
from .roll_batch import batch_solve
from .solve import RollSolution, SolveConfig, _Solve, check_ts, throw_if_failed

__all__ = ["roll"]

_FORWARD_ADJOINTS = (diffrax.ForwardMode, diffrax.DirectAdjoint)


def _solve(fk, tip, obj, motion, y0, ts, config: SolveConfig, adjoint) -> RollSolution:
    """One `diffrax.diffeqsolve` of eq. 30 (`jax.vmap` of it is the plain lockstep batch)."""
    ts = check_ts(ts)
    y0 = jnp.asarray(y0, dtype=float)
    p = _Solve(fk, tip, obj, y0, ts, config)
    args = (fk, tip, obj, motion)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(p.field),
        p.solver,
        ts[0],
        ts[-1],
        p.first_step(ts, y0, args),
        y0,
        args,
        saveat=diffrax.SaveAt(subs=[diffrax.SubSaveAt(ts=ts), diffrax.SubSaveAt(t1=True)]),
        stepsize_controller=p.controller(ts),
        adjoint=diffrax.RecursiveCheckpointAdjoint() if adjoint is None else adjoint,
        event=p.event(),
        max_steps=config.steps.max_steps,
        throw=False,
    )
    saved, final = sol.ys  # pyright: ignore[reportGeneralTypeIssues]  (the two SubSaveAts)
    t_final = sol.ts[1][-1]  # pyright: ignore[reportOptionalSubscript]
    return p.finish(args, y0, ts, saved, t_final, final[-1], sol.result, sol.event_mask, sol.stats)


# the same solve, compiled once per shapes and static options (eager calls of `roll`)
_solve_jit = fast_jit(_solve, filter=True)  # (the same program, compiled faster: see fast_jit)


def roll(
    fk: Callable,
    tip: Callable,
    obj: Callable,
    motion: Callable,
    y0: Float[ArrayLike, " m"],
    ts: Float[ArrayLike, " T"],
    *,
    solver: diffrax.AbstractSolver | None = None,
    steps: RollSteps = RollSteps(),  # noqa: B008 (immutable modules)
    events: RollEvents = RollEvents(),  # noqa: B008
    constraints: RollConstraints = RollConstraints(),  # noqa: B008
    adjoint: diffrax.AbstractAdjoint | None = None,
    n_joints: int | None = None,
    throw: bool = False,
    compaction: Compaction | None = Compaction(),  # noqa: B008
) -> RollSolution:
    """Finger-joint motion that keeps a fingertip rolling on a moving object (eq. 30).

    Integrates `θ̇′ = eq30(θ′, motion(t))` with `diffrax.diffeqsolve` (adaptive steps).
    Failures end with a `result` code; nothing raises inside jit.

    **Arguments:**

    - `fk`: finger `fk(theta) -> (O_t (3,), T_r (3, 3))` (palm frame), e.g. `finger_3r`; its
      `lower`/`upper` attributes are the joint limits.
    - `tip`: fingertip surface in T, `c(u) -> (3,)`, outward normal (e.g. `Sphere(r)`).
    - `obj`: object surface in B, outward normal (eqs. 24/29 use its negation, the inward
      normal).
    - `motion`: prescribed object pose `motion(t) -> (O_b (3,), B_r (3, 3))`; its velocity
      `(Ȯ_b, ω_b)` comes from forward-mode autodiff in `t` (`ω_b = vee(Ḃ_r B_rᵀ)`).
    - `y0`: state `(θ, α, β, η, ξ)` at `ts[0]`, shape `(n_joints + 4,)`; must satisfy eqs.
      23-24 (else `result = inconsistent_start`): see `place_object`, `solve_contact`.
    - `ts`: strictly monotonic save times, shape `(T,)`, seconds; the solve runs `ts[0] →
      ts[-1]` (backward in time if they decrease).
    - `solver`: a diffrax solver (default `diffrax.Dopri8()`).
    - `steps`: step-size control, a `RollSteps` (`rtol`, `atol`, `dt0`, `dtmax`,
      `max_steps`).
    - `events`: the stopping events, a `RollEvents` (`singular_tol`, `pole_tol`, `enabled`,
      `root_finder`).
    - `constraints`: how eqs. 23-24 are kept and checked and eq. 30 solved, a
      `RollConstraints` (`stabilize`, `project`, `length_scale`, `start_tol`,
      `linear_solve`).
    - `adjoint`: a diffrax adjoint for gradients (default `RecursiveCheckpointAdjoint`;
      `diffrax.ForwardMode()` for `jax.jvp`/`jax.jacfwd`).
    - `n_joints`: number of joints if `fk` has no `n_joints` attribute.
    - `throw`: raise (at run time, after the solve) if `result` is not successful. Under
      `vmap` one failing element raises for the whole batch.
    - `compaction`: how `jax.vmap(roll)` batches, a `Compaction`, or `None` for the lockstep
      loop; see below. No effect on a single solve.

    **Returns:**

    A `RollSolution`: the states at `ts`, their residuals of eqs. 23, 24 and 30, where the
    solve stopped, and its `result`, one of `RollResults`: `successful`,
    `inconsistent_start`, `singular`, `chart_pole`, `joint_limit`, `left_domain`, `nonfinite`,
    `max_steps_reached`, `solver_failed`.

    **Batching:**

    `jax.vmap(roll)` over `y0`, the motion's parameters, or the geometry (surfaces and fingers
    are `equinox` modules, so their dimensions are batchable leaves) works. Each element keeps
    its *own* adaptive step size. A plain batched loop would run until the slowest element has
    finished (a batch would cost `max(steps) × batch`); with the default `compaction`, a batch
    of at least `compaction.min_batch` runs as `roll_batch` instead: the same steps of every
    trajectory, on lanes that narrow as trajectories finish, so a batch costs about the sum of
    its trajectories' steps (plus a narrow tail). Either way element `i` is `roll` of element
    `i` to rounding, with the same step counts. `compaction=None` gives the lockstep loop.
    Smaller batches, batched `ts`, batched closures and a `root_finder` always run lockstep.
    Gradients (`jax.grad`/`jax.jvp` under `vmap`) always differentiate the lockstep loop with
    the chosen `adjoint`.

    **Raises:**

    `ValueError` (at trace time) for wrong shapes of `y0`/`ts`, a surface not returning `(3,)`,
    `fk`/`motion` returning the wrong shapes; `TypeError` if `compaction` is neither a
    `Compaction` nor `None`.
    """
    config = SolveConfig(solver, steps, events, constraints, n_joints)
    explain = explain_vmap_sharding(
        "kj.roll", "kj.sharded(jax.vmap(kj.roll ...), mesh) or kj.roll_batch on the sharded starts"
    )
    if compaction is not None and not isinstance(compaction, Compaction):
        raise TypeError(f"`compaction` must be a kerrjax.Compaction or None, got {compaction!r}")
    ts = check_ts(ts)  # (its values while concrete: inside the compiled solve they are unknown)
    eager = not any(is_traced(x) for x in jax.tree.leaves((fk, tip, obj, motion, y0, ts)))
    if compaction is None or eager:
        # An eager call (no transformation around it: no batching rule to install) runs one
        # compiled solve, cached across calls; traced once per shape and options, not per call.
        with explain:
            sol = (_solve_jit if eager else _solve)(fk, tip, obj, motion, y0, ts, config, adjoint)
        return throw_if_failed(sol) if throw else sol
    # (ts checked here while concrete: inside the trace below its values are unknown)
    y0_, ts_ = jnp.asarray(y0, dtype=float), check_ts(ts)
    dyn, static = eqx.partition((fk, tip, obj, motion, y0_, ts_), eqx.is_array)
    static_out = []

    def body(dyn):
        fk_, tip_, obj_, motion_, y0_, ts_ = eqx.combine(dyn, static)
        sol = _solve(fk_, tip_, obj_, motion_, y0_, ts_, config, adjoint)
        out, st = eqx.partition(sol, eqx.is_array)
        static_out.append(st)
        return out

    # One trace of the solve; the tracers it closes over (a batched or differentiated value
    # inside a Python closure) become explicit arguments of the custom rules below.
    with explain:
        closed, out_shape = jax.make_jaxpr(body, return_shape=True)(dyn)
    consts = list(closed.consts)
    hoist = [i for i, c in enumerate(consts) if is_traced(c)]
    out_tree = jax.tree.structure(out_shape)

    def run(hoisted, dyn):
        cs = list(consts)
        for i, h in zip(hoist, hoisted, strict=True):
            cs[i] = h
        flat = jaxpr_as_fun(ClosedJaxpr(closed.jaxpr, cs))(*jax.tree.leaves(dyn))
        return jax.tree.unflatten(out_tree, flat)

    batched = jax.custom_batching.custom_vmap(run)

    def _rule(axis_size, in_batched, hoisted, dyn):
        out_batched = jax.tree.map(lambda _: True, out_shape)
        h_b, d_b = in_batched
        if (
            any(jax.tree.leaves(h_b))
            or any(jax.tree.leaves(d_b[5]))
            or axis_size < compaction.min_batch
            or events.root_finder is not None
        ):
            axes = jax.tree.map(lambda b: 0 if b else None, in_batched)
            return jax.vmap(run, in_axes=tuple(axes))(hoisted, dyn), out_batched

        def lead(x, b):  # every leaf of a batched argument gets the batch axis
            return x if b else jnp.broadcast_to(x, (axis_size, *jnp.shape(x)))

        parts, in_axes = [], []
        for i, (part, flags) in enumerate(zip(dyn[:5], d_b[:5], strict=True)):
            whole = i == 4 or any(jax.tree.leaves(flags))  # (y0 always: roll_batch's (B, m))
            parts.append(jax.tree.map(lead, part, flags) if whole else part)
            in_axes.append(0 if whole else None)
        fk_, tip_, obj_, motion_, y0_, ts_ = eqx.combine((*parts, dyn[5]), static)
        axes_ = tuple(in_axes[:4])
        sol = batch_solve(fk_, tip_, obj_, motion_, y0_, ts_, axes_, config, compaction)
        out = eqx.partition(sol, eqx.is_array)[0]
        return jax.tree.map(lambda o, s: o.astype(s.dtype), out, out_shape), out_batched

    # (a batch sharded over devices runs on each device's own shard)
    batched.def_vmap(functools.partial(per_shard, _rule))

    if isinstance(adjoint, _FORWARD_ADJOINTS):
        solve = jax.custom_jvp(batched)
        solve.defjvp(lambda primals, tangents: jax.jvp(run, primals, tangents))
    else:
        solve = jax.custom_vjp(batched)
        # the residual is the plain solve's pullback (a pytree of arrays, e.g. diffrax's
        # checkpoints), so jax.grad costs what it costs without the batching rule
        solve.defvjp(
            lambda hoisted, dyn: jax.vjp(run, hoisted, dyn), lambda pullback, ct: pullback(ct)
        )
    sol = eqx.combine(solve([consts[i] for i in hoist], dyn), static_out[0])
    return throw_if_failed(sol) if throw else sol
