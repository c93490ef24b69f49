"""``kerrjax.roll``: the rolling integration of eq. 30, with a batching rule for ``jax.vmap``.

``jax.vmap`` of a diffrax solve is one batched ``while`` loop: every element steps until the
slowest has finished. Step counts of random trajectories are skewed (the benchmark's 1,024 at
rtol 1e-8: mean 5.8, max 12), so much of that work is spent on finished elements. ``roll``
therefore carries a ``jax.custom_batching.custom_vmap`` rule: a large enough batch runs as
:func:`kerrjax.roll_batch` (the same steps, on lanes that narrow as trajectories finish); a
small one, one whose save times are batched, or one with a ``root_finder`` runs the plain
lockstep loop.

``custom_vmap`` has no reverse mode, so the batched function sits inside a ``custom_vjp`` (or,
for diffrax's forward-mode adjoints, a ``custom_jvp``) whose rule is the plain solve's own
``jax.vjp``/``jax.jvp``: ``jax.vmap(jax.grad(...))`` differentiates the lockstep loop with the
chosen diffrax adjoint, exactly as without the rule. Values that ``motion``, ``fk`` or the
surfaces capture in Python closures (not as pytree leaves) are found by tracing the solve once
and passed across both custom rules explicitly, so closures can be batched and differentiated
(a batch of closures runs the lockstep loop).
"""

from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jax.extend.core import ClosedJaxpr, jaxpr_as_fun

from .._core.results import raise_if
from .._core.types import ArrayLike, Float
from .roll_batch import _check_fractions, roll_batch
from .solve import RollResults, RollSolution, _check_ts, _roll

__all__ = ["Compaction", "roll"]


class Compaction(eqx.Module):
    """How ``jax.vmap(kerrjax.roll)`` batches trajectories (the ``compaction`` option of
    :func:`kerrjax.roll`; ``None`` there means the plain lockstep loop).

    A batch of at least ``min_batch`` trajectories with shared save times ``ts`` runs as
    :func:`kerrjax.roll_batch` with these ``fractions`` and ``min_width``: all trajectories
    step together until at most ``ceil(fractions[0] · B)`` are unfinished, those continue on
    that many lanes until at most ``ceil(fractions[1] · B)`` are left, and so on. Every
    trajectory takes the same steps as in the lockstep loop. Smaller batches, batched ``ts``,
    values captured in batched closures, and a ``root_finder`` run the lockstep loop.

    Attributes:
        fractions: the levels, as fractions of the batch (each level is one more compiled
            loop; (0.6, 0.15, 0.04) was the fastest tried on the benchmark's 1,024 on a 2-core
            CPU: 1.06-1.11x faster than (1/2, 1/8, 1/32)).
        min_width: the narrowest level.
        min_batch: smallest batch that is compacted (below it, lockstep costs less to compile
            and about the same to run).
    """

    fractions: tuple = eqx.field(static=True, default=(0.6, 0.15, 0.04))
    min_width: int = eqx.field(static=True, default=8)
    min_batch: int = eqx.field(static=True, default=128)

    def __check_init__(self):
        for name in ("min_width", "min_batch"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"Compaction: `{name}` must be a positive integer, got {v!r}")
        if not isinstance(self.fractions, tuple):  # (static: hashable)
            raise ValueError(f"Compaction: `fractions` must be a tuple, got {self.fractions!r}")
        _check_fractions(self.fractions, "Compaction: `fractions`")


_FORWARD_ADJOINTS = (diffrax.ForwardMode, diffrax.DirectAdjoint)


def roll(
    fk: Callable,
    tip: Callable,
    obj: Callable,
    motion: Callable,
    y0: Float[ArrayLike, " m"],
    ts: Float[ArrayLike, " T"],
    *,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    solver: diffrax.AbstractSolver | None = None,
    adjoint: diffrax.AbstractAdjoint | None = None,
    stabilize: float = 0.0,
    project: int = 0,
    length_scale: float = 1.0,
    singular_tol: float = 1e-3,
    pole_tol: float = 1e-4,
    start_tol: float = 1e-8,
    max_steps: int = 4096,
    events: bool = True,
    dt0: float | None = None,
    dtmax: float | None = None,
    n_joints: int | None = None,
    throw: bool = False,
    root_finder: optx.AbstractRootFinder | None = None,
    linear_solve: str = "qr",
    compaction: Compaction | None = Compaction(),  # noqa: B008 (an immutable module)
) -> RollSolution:
    """Finger-joint motion that keeps a fingertip rolling on a moving object (eq. 30).

    Integrates ``θ̇′ = eq30(θ′, motion(t))`` with ``diffrax.diffeqsolve`` (adaptive steps).

    Arguments:
        fk: finger ``fk(theta) -> (O_t (3,), T_r (3, 3))`` (palm frame), e.g.
            :func:`kerrjax.finger_3r`; its ``lower``/``upper`` attributes are the joint limits.
        tip: fingertip surface in T, ``c(u) -> (3,)``, outward normal (e.g. ``Sphere(r)``).
        obj: object surface in B, outward normal (eqs. 24/29 use its negation, the inward normal).
        motion: prescribed object pose ``motion(t) -> (O_b (3,), B_r (3, 3))``; its velocity
            ``(Ȯ_b, ω_b)`` comes from forward-mode autodiff in ``t`` (``ω_b = vee(Ḃ_r B_rᵀ)``).
        y0: state ``(θ, α, β, η, ξ)`` at ``ts[0]``, shape ``(n_joints + 4,)``; must satisfy eqs.
            23-24 (else ``result = inconsistent_start``): see :func:`place_object`,
            :func:`solve_contact`.
        ts: strictly monotonic save times, shape ``(T,)``, seconds; the solve runs ``ts[0] →
            ts[-1]`` (backward in time if they decrease).
        rtol, atol: tolerances of the PID step-size controller.
        solver: a diffrax solver (default ``diffrax.Dopri8()``).
        adjoint: a diffrax adjoint for reverse-mode gradients (default
            ``RecursiveCheckpointAdjoint``; ``diffrax.ForwardMode()`` for ``jax.jvp``/``jacfwd``).
        stabilize: drift stabilization gain ``k`` (1/s). The integrated surface parameters drift
            off the algebraic constraints 23-24 (eq. 30 only keeps their derivatives zero);
            ``k > 0`` adds ``−k·(eq. 23 residual)`` to the eq.-22 right-hand side and ``−k·(eq. 24
            residual)`` to eq. 29, so residuals decay like ``exp(−k t)`` instead of accumulating.
            Zero (default) integrates the paper's equations unchanged. ``k`` of order 1-10 / s.
        project: number of Gauss-Newton iterations that, after every step, move the state back
            onto the contact manifold of eqs. 23-24 at the step's end time (minimum-norm
            correction in all ``n_joints + 4`` unknowns; a step that is not small is refused).
            ``0`` (default) is off; ``1`` holds the residual at rounding level at step ends. The
            states saved at ``ts`` (dense-output interpolations between step ends) are projected
            too, with ``project + 1`` iterations. Costs one Jacobian of the constraints and one
            extra vector-field evaluation per step. Combines with ``stabilize``.
        length_scale: length that scales the eq.-29 rows of M (see :func:`eq30`) and the eq.-24
            residual in ``start_residual``.
        singular_tol: stop with ``singular`` when the smallest singular value of the
            (row-scaled) eq.-30 matrix M falls below this. At every step end it is estimated by
            four steps of inverse iteration on ``MᵀM`` (Cholesky, in plain jnp), returning
            ``‖M x‖`` for the approximate singular vector ``x``: an upper bound on ``σ_min(M)``,
            sharp near a singularity, so the event never fires while ``σ_min(M) ≥ singular_tol``.
            For fingers with more than 3 joints the measure is M's 7th singular value (one-sided
            Jacobi at every step end), since their self-motion makes the smallest ones zero. A
            planar finger in this spatial problem is singular by construction (it cannot move
            its tip out of its plane), and is reported so.
            ``sigma_min`` at the saved times is the converged value (one-sided Jacobi).
        pole_tol: stop with ``chart_pole`` when a surface's ``(σ_min/σ_max)²`` of ``J_c`` falls
            below this.
        start_tol: tolerance of the start check (max of ``‖eq. 23‖/length_scale``, ``‖eq. 24‖``).
        max_steps: solver step limit (static).
        events: watch singularity, chart pole, joint limit, parameter domain and non-finite
            state with diffrax events: the solve stops at the event (at the end of that step, or
            at the exact time with ``root_finder``) with the matching ``result`` code.
        dt0: initial step, its magnitude (the sign follows ``ts``; default: the Hairer-Wanner
            estimate from two field evaluations, the one diffrax's controller intends; diffrax
            0.7 itself starts at 0.01).
        dtmax: largest step (default: unbounded). Events are detected at step ends, so without
            a ``root_finder`` the solve stops at most one step after the crossing: ``dtmax``
            bounds that overshoot.
        n_joints: number of joints if ``fk`` has no ``n_joints`` attribute.
        throw: raise (at run time, after the solve) if ``result`` is not successful. Under
            ``vmap`` one failing element raises for the whole batch.
        root_finder: an optimistix root finder (e.g. ``optx.Newton(1e-10, 1e-10)``) to locate
            an event's time exactly; default ``None`` stops at the end of the step on which the
            event's margin crossed zero (cheaper to compile). If the root find fails the result
            is ``solver_failed``: seen when one step carried a contact right across a chart pole
            (Newton from a step end past the pole); a ``dtmax`` that keeps steps short against
            the motion avoids it (tested with ``dtmax = 0.01`` s at 2.5 rad/s).
        linear_solve: ``"qr"`` or ``"direct"``, see :func:`eq30`.
        compaction: how ``jax.vmap(roll)`` batches (a :class:`Compaction`, or ``None`` for the
            lockstep loop); see *Batching* below. No effect on a single solve.

    Returns:
        A :class:`RollSolution`. Failures end with a ``result`` code (never raise inside jit).

    Batching: ``jax.vmap(roll)`` over ``y0``, the motion's parameters, or the geometry (surfaces
    and fingers are ``equinox`` modules, so their dimensions are batchable leaves) works. Each
    element keeps its *own* adaptive step size. A plain batched loop would run until the slowest
    element has finished (a batch would cost ``max(steps) × batch``); with the default
    ``compaction``, a batch of at least ``compaction.min_batch`` runs as
    :func:`kerrjax.roll_batch` instead: the same steps of every trajectory, on lanes that
    narrow as trajectories finish, so a batch costs about the sum of its trajectories' steps
    (plus a narrow tail). Either way element ``i`` is ``roll`` of element ``i`` to rounding,
    with the same step counts. ``compaction=None`` gives the lockstep loop. Smaller batches,
    batched ``ts``, batched closures and a ``root_finder`` always run lockstep. Gradients
    (``jax.grad``/``jax.jvp`` under ``vmap``) always differentiate the lockstep loop with the
    chosen ``adjoint``.

    Raises:
        ValueError: (at trace time) wrong shapes of ``y0``/``ts``, a surface not returning
        ``(3,)``, ``fk``/``motion`` returning the wrong shapes.
        TypeError: ``compaction`` neither a :class:`Compaction` nor ``None``.
    """
    options = dict(
        rtol=rtol,
        atol=atol,
        solver=solver,
        adjoint=adjoint,
        stabilize=stabilize,
        project=project,
        length_scale=length_scale,
        singular_tol=singular_tol,
        pole_tol=pole_tol,
        start_tol=start_tol,
        max_steps=max_steps,
        events=events,
        dt0=dt0,
        dtmax=dtmax,
        n_joints=n_joints,
        root_finder=root_finder,
        linear_solve=linear_solve,
    )
    if compaction is None:
        return _roll(fk, tip, obj, motion, y0, ts, throw=throw, **options)
    if not isinstance(compaction, Compaction):
        raise TypeError(f"`compaction` must be a kerrjax.Compaction or None, got {compaction!r}")
    # (ts checked here while concrete: inside the trace below its values are unknown)
    y0, ts = jnp.asarray(y0, dtype=float), _check_ts(ts)
    dyn, static = eqx.partition((fk, tip, obj, motion, y0, ts), eqx.is_array)
    static_out = []

    def body(dyn):
        sol = _roll(*eqx.combine(dyn, static), throw=False, **options)
        out, st = eqx.partition(sol, eqx.is_array)
        static_out.append(st)
        return out

    # One trace of the solve; the tracers it closes over (a batched or differentiated value
    # inside a Python closure) become explicit arguments of the custom rules below.
    closed, out_shape = jax.make_jaxpr(body, return_shape=True)(dyn)
    consts = list(closed.consts)
    hoist = [i for i, c in enumerate(consts) if isinstance(c, jax.core.Tracer)]
    out_tree = jax.tree.structure(out_shape)

    def run(hoisted, dyn):
        cs = list(consts)
        for i, h in zip(hoist, hoisted, strict=True):
            cs[i] = h
        flat = jaxpr_as_fun(ClosedJaxpr(closed.jaxpr, cs))(*jax.tree.leaves(dyn))
        return jax.tree.unflatten(out_tree, flat)

    batched = jax.custom_batching.custom_vmap(run)

    @batched.def_vmap
    def _rule(axis_size, in_batched, hoisted, dyn):
        out_batched = jax.tree.map(lambda _: True, out_shape)
        h_b, d_b = in_batched
        if (
            any(jax.tree.leaves(h_b))
            or any(jax.tree.leaves(d_b[5]))
            or axis_size < compaction.min_batch
            or root_finder is not None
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
        sol = roll_batch(
            fk_,
            tip_,
            obj_,
            motion_,
            y0_,
            ts_,
            in_axes=tuple(in_axes[:4]),
            fractions=compaction.fractions,
            min_width=compaction.min_width,
            **{k: v for k, v in options.items() if k not in ("adjoint", "root_finder")},
        )
        out = eqx.partition(sol, eqx.is_array)[0]
        return jax.tree.map(lambda o, s: o.astype(s.dtype), out, out_shape), out_batched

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
    if throw:
        sol = eqx.tree_at(
            lambda s: s.y_final,
            sol,
            raise_if(sol.result, sol.y_final, sol.result != RollResults.successful),
        )
    return sol
