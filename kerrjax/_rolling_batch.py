"""Batched rolling with compaction: many trajectories of eq. 30 at about the cost of their steps.

A plain ``vmap`` of the solve runs one batched ``while`` loop: every element steps until the
slowest one has finished, so a batch costs ``max(steps) × batch``. Step counts of random
trajectories are skewed (the benchmark's 1,024: mean 6.6, max 18), so most of that work is spent
on finished elements.
:func:`roll_batch` runs the whole batch for a few steps (``first_steps``), then gathers the
unfinished trajectories ``chunk`` at a time and integrates each to its end from where it stopped
(a second, narrower ``vmap``), writing the results back per trajectory. ``kerrjax.roll``'s
batching rule calls it for large batches (``kerrjax.Compaction``).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from equinox._enum import EnumerationItem

from ._results import raise_if
from ._rolling import RollResult, RollSolution, _check_ts, _roll
from ._types import ArrayLike, Float

__all__ = ["roll_batch"]

_STATS = ("num_steps", "num_accepted_steps", "num_rejected_steps")


def _leading(tree, name):
    sizes = {np.shape(v)[0] if np.ndim(v) else None for v in jax.tree.leaves(tree)}
    if None in sizes or len(sizes) > 1:
        raise ValueError(f"`{name}`: batched (in_axes 0) leaves need one common leading axis, "
                         f"got leading sizes {sorted(s for s in sizes if s is not None)}")
    return sizes.pop() if sizes else None


@jax.custom_jvp
def _no_derivative(x):
    return x


@_no_derivative.defjvp
def _no_derivative_jvp(primals, tangents):
    raise TypeError(
        "roll_batch is not differentiable (its queue of rounds is a while loop); for gradients "
        "use jax.vmap(kerrjax.roll), whose reverse mode is diffrax's adjoint"
    )


def roll_batch(
    fk,
    tip,
    obj,
    motion,
    y0: Float[ArrayLike, "B m"],
    ts: Float[ArrayLike, " T"],
    *,
    in_axes=(None, None, None, 0),
    chunk: int = 64,
    first_steps: int = 8,
    max_steps: int = 4096,
    start_tol: float = 1e-8,
    throw: bool = False,
    **roll_options,
) -> RollSolution:
    """``jax.vmap(roll)`` over a batch of starts, with finished trajectories compacted away.

    ``jax.vmap(kerrjax.roll)`` runs batches of ``Compaction.min_batch`` or more through this
    function (its batching rule); call it directly to pass ``in_axes`` explicitly. Same answers
    as the lockstep ``jax.vmap(roll, in_axes=(*in_axes, 0, None))(fk, tip, obj, motion, y0, ts)``
    (with ``compaction=None``)
    to the integration tolerance (an unfinished trajectory is restarted where the first pass
    stopped it, so its step sequence differs; so does the step end at which an event stops a
    trajectory, unless a ``root_finder`` locates it), 1.4-1.9x faster on the benchmark's batches,
    whose step counts vary. Wrap it in ``jax.jit``; it compiles two ``vmap(roll)``s.

    Arguments:
        fk, tip, obj, motion: as in :func:`kerrjax.roll`; batched where ``in_axes`` says 0 (a
            pytree whose every array leaf has leading axis B, e.g. ``jax.vmap(kj.Sphere)(radii)``
            for B fingertip radii), shared where it says ``None``.
        y0: (B, n_joints + 4) starts, each satisfying eqs. 23-24 (as in :func:`roll`).
        ts: (T,) save times, shared by the batch.
        in_axes: ``0`` or ``None`` for each of ``(fk, tip, obj, motion)``.
        chunk: trajectories per round of the second pass (static; clipped to B). Small chunks
            waste fewer steps on finished trajectories, large ones amortise per-operation
            overhead; 32-64 was fastest for the benchmark's 1,024 on a 2-core CPU.
        first_steps: solver steps of the first pass over the whole batch (static). About the
            typical step count of a trajectory: fewer restart most trajectories (a restart
            chooses its first step afresh, which costs steps), more leave the batch waiting.
        max_steps: the step budget of each trajectory over both passes; a trajectory that
            exhausts it ends with ``max_steps_reached``.
        start_tol: the start check of eqs. 23-24 (applied to the starts, not to restarts).
        throw: raise (at run time) if any trajectory's result is not successful.
        roll_options: every other keyword of :func:`roll` (``rtol``, ``atol``, ``solver``,
            ``singular_tol``, ``events``, ``stabilise``, ``project``, ...), except ``adjoint``
            and ``compaction`` (each round is the lockstep solve).

    Returns:
        A :class:`RollSolution` with a leading batch axis on every field (as from ``vmap``);
        ``stats`` sums each trajectory's steps over its rounds.

    Not differentiable: under ``jax.grad``/``jax.jvp`` it raises a ``TypeError``; use
    ``jax.vmap(roll)`` for gradients.

    Raises:
        ValueError: (at trace time) wrong ``y0``/``ts``/``in_axes`` shapes, batched leaves whose
        leading axis is not B, a non-positive ``chunk``/``first_steps``, ``max_steps <=
        first_steps``, an ``adjoint`` option.
    """
    if "adjoint" in roll_options:
        raise ValueError("roll_batch is not differentiable: `adjoint` is not an option")
    y0 = jnp.asarray(y0, dtype=float)
    if y0.ndim != 2:
        raise ValueError(f"`y0` must have shape (B, n_joints + 4), got {y0.shape}")
    B = y0.shape[0]
    # (checked here: inside, each trajectory's save times are traced, so roll cannot)
    ts = _check_ts(ts)
    in_axes = tuple(in_axes)
    if len(in_axes) != 4 or any(a not in (0, None) for a in in_axes):
        raise ValueError(f"`in_axes` must be four entries, each 0 or None, got {in_axes}")
    for name, arg, ax in zip(("fk", "tip", "obj", "motion"), (fk, tip, obj, motion), in_axes):
        if ax == 0 and _leading(arg, name) not in (None, B):
            raise ValueError(f"`{name}`: batched leaves must have leading axis B = {B} (y0)")
    for name, v in (("chunk", chunk), ("first_steps", first_steps)):
        if int(v) < 1:
            raise ValueError(f"`{name}` must be a positive integer, got {v}")
    if int(max_steps) <= int(first_steps):
        raise ValueError(f"`max_steps` ({max_steps}) must exceed `first_steps` ({first_steps})")
    C = min(int(chunk), B)
    K = int(first_steps)
    guard = lambda v: _no_derivative(v) if eqx.is_inexact_array(v) else v  # noqa: E731
    fk, tip, obj, motion, y0, ts = jax.tree.map(guard, (fk, tip, obj, motion, y0, ts))
    sign = jnp.where(ts[-1] >= ts[0], 1.0, -1.0)

    def batched(steps, restart):
        def one(fk, tip, obj, motion, y, t0, tol, dt0):
            # restart at t0: save times before it collapse onto it (their rows are discarded)
            ts_lane = t0 + sign * jnp.maximum(sign * (ts - t0), 0.0)
            opts = {**roll_options, "dt0": dt0} if restart else roll_options
            return _roll(fk, tip, obj, motion, y, ts_lane, max_steps=steps, start_tol=tol,
                        throw=False, **opts)

        return jax.vmap(one, in_axes=(*in_axes, 0, 0, 0, 0))

    args = (fk, tip, obj, motion)

    def take(idx):
        return [jax.tree.map(lambda v: v[idx], a) if ax == 0 else a
                for a, ax in zip(args, in_axes)]

    rows = ("theta", "tip_uv", "obj_uv", "contact_residual", "normal_residual",
            "eq30_residual", "sigma_min")
    # the accumulated solution, for all B trajectories (rows of unreached times stay inf)
    proto = jax.eval_shape(batched(1, False), *take(jnp.zeros((C,), jnp.int32)), y0[:C],
                           jnp.zeros((C,)), jnp.zeros((C,)), jnp.zeros((C,)))
    acc = {k: jnp.full((B, *getattr(proto, k).shape[1:]), jnp.inf) for k in rows}
    acc.update(
        t_final=jnp.full((B,), ts[0]),
        y_final=y0,
        start_residual=jnp.full((B,), jnp.inf),
        code=jnp.zeros((B,), jnp.int32),
        fresh=jnp.ones((B,), bool),
        active=jnp.ones((B,), bool),
        **{k: jnp.zeros((B,), proto.stats[k].dtype) for k in _STATS},
    )

    def advance(acc, idx, solve):
        """Run ``solve`` on the trajectories ``idx`` from where they stopped; merge."""
        live, fresh = acc["active"][idx], acc["fresh"][idx]
        # a finished trajectory drawn into the round restarts at the end: a zero-length solve
        t0 = jnp.where(live, acc["t_final"][idx], ts[-1])
        # a restart's first step: the mean accepted step so far (instead of the controller's
        # initial guess, which costs evaluations and usually starts small)
        done_t = acc["t_final"][idx] - ts[0]
        n_acc = acc["num_accepted_steps"][idx]
        dt0 = jnp.where(live & (n_acc > 0), done_t / jnp.maximum(n_acc, 1), 1e-3 * (ts[-1] - ts[0]))
        sol = solve(*take(idx), acc["y_final"][idx], t0, jnp.where(fresh, start_tol, jnp.inf),
                    dt0)

        def put(key, new, mask):
            old = acc[key][idx]
            mask = mask.reshape(mask.shape + (1,) * (new.ndim - mask.ndim))
            return acc[key].at[idx].set(jnp.where(mask, new, old))

        # saved rows this round produced: times after its restart (all rows on a first round)
        row = live[:, None] & ((sign * (ts[None, :] - t0[:, None]) > 0) | fresh[:, None])
        out = {k: put(k, getattr(sol, k), row) for k in rows}
        for k in ("t_final", "y_final"):
            out[k] = put(k, getattr(sol, k), live)
        out["code"] = put("code", sol.result._value, live)
        out["start_residual"] = put("start_residual", sol.start_residual, live & fresh)
        for k in _STATS:
            out[k] = acc[k].at[idx].add(jnp.where(live, sol.stats[k], 0))
        more = (sol.result._value == RollResult.max_steps_reached._value)
        more &= out["num_steps"][idx] < max_steps
        out["fresh"] = acc["fresh"].at[idx].set(fresh & ~live)
        out["active"] = acc["active"].at[idx].set(jnp.where(live, more, acc["active"][idx]))
        return out

    # Pass 1: the whole batch, `first_steps` steps. Pass 2: the unfinished rest, `chunk` at a
    # time (the next `chunk` in index order), each to the end of its step budget.
    acc = advance(acc, jnp.arange(B), batched(K, False))
    rest = batched(int(max_steps) - K, True)

    def round_(acc):
        return advance(acc, jnp.argsort(~acc["active"], stable=True)[:C], rest)

    acc = jax.lax.while_loop(lambda acc: jnp.any(acc["active"]), round_, acc)
    result = EnumerationItem(acc["code"], RollResult)
    sol = RollSolution(
        ts=jnp.broadcast_to(ts, (B, ts.shape[0])),
        **{k: acc[k] for k in (*rows, "t_final", "y_final", "start_residual")},
        result=result,
        stats={**{k: acc[k] for k in _STATS}, "max_steps": max_steps},
    )
    if throw:
        sol = raise_if(result, sol, result != RollResult.successful)
    return sol
