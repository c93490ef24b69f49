"""Gradient-based grasp design: contacts on a surface that maximize `grasp_quality`.

Many starts are optimized at once (`jax.vmap` over starts, `jax.lax.scan` over steps) with an
optax optimizer (Adam, cosine-decayed step). The quality is a max-min margin, concave and
piecewise linear in the internal forces but only piecewise smooth in the contact parameters: its
gradient (implicit, from the LP's active set) is exact where the active set is stable and jumps
where it changes. Each start therefore keeps the best design it visits, and the step decays to a
hundredth of its start, which settles the iterates on the kinks where such maxima usually sit.
Constraints enter as quadratic penalties: a minimum separation of the contacts, a hand's
reachability; the domain of the surface parameters is kept by projection (clipping).
"""

from collections.abc import Callable, Sequence
from typing import Literal, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .._core.progress import ProgressLike, check_progress, eager, progress_bar, reports
from .._core.rotations import so3_exp
from .._core.safe_math import safe_norm
from .._core.types import Array, ArrayLike, Bool, Float, Int, PRNGKeyArray
from .._core.validation import as_float, check_shape
from .contacts import contact_models
from .quality import _positive, grasp_quality
from .results import GraspResults
from .surface_contacts import surface_contacts

__all__ = ["GraspDesign", "design_grasp"]


class GraspDesign(eqx.Module):
    """The answer of `design_grasp`: the best start's design.

    **Fields:**

    - `uv`: the contacts' surface parameters, shape `(k, 2)`.
    - `positions`, `frames`: the contacts (`kerrjax.surface_contacts`), shapes `(k, 3)` and
      `(k, 3, 3)`, object frame.
    - `quality`: its `grasp_quality`, shape `()`; `d`, `result`: per task, shape `(m,)`.
    - `object_pose`: `(R (3, 3), p (3,))`, the object's pose in the palm frame (optimized with a
      hand, else the given or identity pose).
    - `feasible`: whether the design keeps the separation and (with a hand) is reachable.
    - `history`: the best start's quality at every step, shape `(steps,)`.
    - `start`: the index of the best start.
    - `all_uv`, `all_quality`, `all_feasible`, `all_history`: every start's best design, quality,
      feasibility (shapes `(S, k, 2)`, `(S,)`, `(S,)`) and history `(S, steps)`, when asked for
      with `return_all=True`, else `None`.
    """

    uv: Float[Array, "k 2"]
    positions: Float[Array, "k 3"]
    frames: Float[Array, "k 3 3"]
    quality: Float[Array, ""]
    d: Float[Array, " m"]
    result: GraspResults
    object_pose: tuple[Float[Array, "3 3"], Float[Array, "3"]]
    feasible: Bool[Array, ""]
    history: Float[Array, " steps"]
    start: Int[Array, ""]
    all_uv: Float[Array, "S k 2"] | None = None
    all_quality: Float[Array, " S"] | None = None
    all_feasible: Bool[Array, " S"] | None = None
    all_history: Float[Array, "S steps"] | None = None


def parameter_box(
    surface: Callable, bounds, margin: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`(lo, hi, clip_lo, clip_hi)`, each `(2,)`: the box starts are drawn from and the box the
    designs are kept in.

    `bounds` (a pair of `(2,)` arrays) gives both. Else the surface's `domain`, shrunk by
    `margin` at its finite ends (a chart pole is no place for a contact); a parameter with an
    infinite end (an angle, such as a sphere's longitude) is drawn from `[-π, π]` and not clipped
    at that end, so that a design may wrap around."""
    if bounds is not None:
        if not isinstance(bounds, (tuple, list)) or len(bounds) != 2:
            raise ValueError(f"`bounds` must be a pair (lower, upper), got {bounds!r}")
        lo, hi = (np.asarray(b, dtype=float) for b in bounds)
        if lo.shape != (2,) or hi.shape != (2,):
            raise ValueError(f"`bounds` must be a pair of (2,) arrays, got {lo.shape}, {hi.shape}")
        clip_lo, clip_hi = lo, hi
    else:
        dom = getattr(surface, "domain", None)
        if dom is None:
            dom = (np.full(2, -np.inf), np.full(2, np.inf))
        d_lo, d_hi = (np.array(b, dtype=float) for b in dom)
        clip_lo = np.where(np.isfinite(d_lo), d_lo + margin, -np.inf)
        clip_hi = np.where(np.isfinite(d_hi), d_hi - margin, np.inf)
        lo = np.where(np.isfinite(clip_lo), clip_lo, -np.pi)
        hi = np.where(np.isfinite(clip_hi), clip_hi, np.pi)
    if not (np.isfinite(lo).all() and np.isfinite(hi).all() and (lo < hi).all()):
        raise ValueError(f"`bounds` must be finite with lower < upper, got {lo} and {hi}")
    return lo, hi, clip_lo, clip_hi


def _separation_violation(positions: Array, min_separation: float) -> Array:
    k = positions.shape[0]
    if k < 2 or min_separation <= 0:
        return jnp.zeros((), positions.dtype)
    i, j = np.triu_indices(k, 1)
    gap = positions[i] - positions[j]
    dist = safe_norm(gap, axis=1)
    return jnp.sum(jnp.maximum(1.0 - dist / min_separation, 0.0) ** 2)


def design_grasp(
    surface: Callable,
    model: str | Sequence[str],
    task_wrenches: Float[ArrayLike, "m 6"] | None,
    *,
    n_contacts: int,
    mu: Float[ArrayLike, ""] | Float[ArrayLike, " k"],
    mu_t: Float[ArrayLike, ""] | Float[ArrayLike, " k"] | None = None,
    f_max: Float[ArrayLike, ""] | Float[ArrayLike, " k"],
    key: PRNGKeyArray,
    n_starts: int = 64,
    steps: int = 300,
    learning_rate: float = 0.05,
    uv_init: Float[ArrayLike, "S k 2"] | None = None,
    min_separation: float = 0.0,
    bounds: tuple | None = None,
    domain_margin: float = 0.05,
    facets: int | None = 4,
    cone: Literal["pyramid", "exact"] = "pyramid",
    metric: Literal["margin", "ferrari_canny", "min_force"] = "margin",
    distance: Literal["paper", "euclidean"] = "euclidean",
    hand=None,
    object_pose: tuple[Float[ArrayLike, "3 3"], Float[ArrayLike, "3"]] | None = None,
    optimize_pose: bool | None = None,
    tau_max: Float[ArrayLike, ""] | Float[ArrayLike, " j"] | None = None,
    joints: tuple[Float[ArrayLike, "k j 3"], Float[ArrayLike, "k j 3"]] | None = None,
    penalty: float = 10.0,
    length_scale: float = 1.0,
    hand_iterations: int = 4,
    return_all: bool = False,
    progress: ProgressLike = "auto",
) -> GraspDesign:
    """Contacts on `surface` that maximize `grasp_quality` for the task wrenches, from many
    starts at once.

    Maximizes `grasp_quality(surface_contacts(surface, uv), ...)` over the contacts' surface
    parameters `uv` (and, with a hand, the object's pose in the palm), minus quadratic penalties
    for contacts closer than `min_separation` and for unreachable contacts, with Adam (optax) and
    a cosine-decayed step, `n_starts` starts under `jax.vmap`. Each start keeps the best design
    it visits (penalized objective); the answer is the best feasible start (or, if none is
    feasible, the best).

    **Arguments:**

    - `surface`: the object surface `c(u) -> (3,)` (outward-oriented; `kerrjax.Sphere`, ...).
    - `model`, `task_wrenches`, `mu`, `mu_t`, `f_max`, `facets`, `cone`, `metric`, `distance`,
      `tau_max`, `joints`: as in `kerrjax.grasp_quality` (`task_wrenches=None`: the
      force-closure form). With `metric="ferrari_canny"` the quality is 0, with a zero
      gradient, for every grasp not in force closure: such starts do not move, so use enough
      starts (or start from a margin design).
    - `n_contacts`: k, the number of contacts (static).
    - `key`: a PRNG key for the starts (uniform in the parameter box).
    - `n_starts`, `steps`, `learning_rate`: the optimizer (static). `learning_rate` is in
      surface-parameter units (radians for the angle charts).
    - `uv_init`: your own starts, shape `(S, k, 2)` (then `key` and `n_starts` are not used).
    - `min_separation`: the smallest distance between two contacts (length units; 0: none).
    - `bounds`: the parameter box `(lower (2,), upper (2,))`; default the surface's `domain`
      shrunk by `domain_margin` at finite ends; a parameter with an infinite end (an angle) is
      drawn from `[-π, π]` and left free at that end (give `bounds` for a plane or a cylinder's
      height).
    - `hand`, `object_pose`: a `kerrjax.Hand` or `kerrjax.SpatialHand` that must reach the
      contacts, and the object's (initial) pose in the palm `(R, p)`. With a hand the pose is
      optimized too (`optimize_pose`, default True with a hand).
    - `penalty`: the weight of the penalties, in units of `max(f_max)`.
    - `length_scale`: the length that makes reach residuals comparable (`grasp_quality`).
    - `hand_iterations`: with a `kerrjax.Hand`, the Gauss-Newton steps of each design step's
      inverse kinematics, warm-started from the previous step's solution (the first step and
      the final answer use the hand's own `iterations` from its own guesses).
    - `return_all`: also return every start's design.
    - `progress`: report progress from the host-side loop: `"auto"` (a tqdm bar when the call
        is eager and standard error is a terminal or a Jupyter kernel runs it, else nothing),
        `True` (a tqdm bar on standard error), `False`/`None` (nothing), or a callable, called
        as `progress(done, total)` after each piece of work. Off under a trace (`jit`, `vmap`,
        `grad`). The answer does not depend on it. Here a piece is an optimizer step of every
        start: with progress on, the steps run in about 10 compiled segments (one or two
        compilations) instead of one loop; off, or under a trace, as one compiled loop.

    **Returns:**

    A `GraspDesign`.

    **Raises:**

    `ValueError` for a wrong shape, bad bounds, `n_starts`/`steps` < 1, a `progress` not one
    of its values, or anything `grasp_quality` rejects.
    """
    progress = check_progress(progress)
    k = int(n_contacts)
    if k < 1:
        raise ValueError(f"`n_contacts` must be >= 1, got {n_contacts}")
    models = contact_models(model, k)
    if int(steps) < 1:
        raise ValueError(f"`steps` must be >= 1, got {steps}")
    lo, hi, clip_lo, clip_hi = parameter_box(surface, bounds, float(domain_margin))
    if uv_init is None:
        if int(n_starts) < 1:
            raise ValueError(f"`n_starts` must be >= 1, got {n_starts}")
        u = jax.random.uniform(key, (int(n_starts), k, 2), dtype=jnp.result_type(float))
        uv0 = lo + (hi - lo) * u
    else:
        uv0 = check_shape("uv_init", as_float(uv_init), (None, k, 2))
    if object_pose is None:
        R0, p0 = jnp.eye(3, dtype=uv0.dtype), jnp.zeros((3,), uv0.dtype)
    else:
        R0, p0 = (as_float(x) for x in object_pose)
        R0 = check_shape("object_pose[0] (R)", R0, (3, 3))
        p0 = check_shape("object_pose[1] (p)", p0, (3,))
    if optimize_pose is None:
        optimize_pose = hand is not None
    F = None if task_wrenches is None else as_float(task_wrenches)
    data = {
        "mu": as_float(mu), "mu_t": None if mu_t is None else as_float(mu_t),
        "f_max": as_float(f_max), "F": F, "R0": R0, "p0": p0,
        "tau_max": None if tau_max is None else as_float(tau_max),
        "joints": None if joints is None else tuple(as_float(a) for a in joints),
        "lo": jnp.asarray(clip_lo, uv0.dtype), "hi": jnp.asarray(clip_hi, uv0.dtype),
    }  # fmt: skip
    config = _Config(
        models, int(steps), float(learning_rate), float(min_separation), facets, cone, metric,
        distance, bool(optimize_pose), float(penalty), float(length_scale),
        float(np.max(np.asarray(f_max, dtype=float))), int(hand_iterations),
    )  # fmt: skip
    # check the arguments before anything runs: values here, shapes by tracing grasp_quality
    # once without compiling it
    _positive("mu", mu, allow_zero=True)
    _positive("f_max", f_max)
    for name, v in (("mu_t", mu_t), ("tau_max", tau_max)):
        if v is not None:
            _positive(name, v, allow_zero=name == "mu_t")

    def check():
        positions, frames = surface_contacts(surface, uv0[0])
        return grasp_quality(
            positions, frames, models, F, mu=mu, mu_t=mu_t, f_max=f_max, facets=facets,
            cone=cone, metric=metric, distance=distance, hand=hand, object_pose=(R0, p0),
            tau_max=tau_max,
            joints=joints, length_scale=length_scale,
        )  # fmt: skip

    jax.eval_shape(check)
    if eager(uv0, data, surface, hand) and reports(progress):
        with progress_bar(progress, config.steps, "design_grasp", unit="step") as bar:
            best_x, quality, feasible, hist, g_all = _optimize_segments(
                surface, hand, uv0, data, config, bar
            )
    else:  # (one compiled loop: no progress, or under a trace)
        best_x, quality, feasible, hist, g_all = _optimize(surface, hand, uv0, data, config)
    score = jnp.where(feasible, quality, -jnp.inf)
    s = jnp.where(jnp.any(feasible), jnp.argmax(score), jnp.argmax(quality))
    x, g = jax.tree.map(lambda a: a[s], (best_x, g_all))
    positions, frames = surface_contacts(surface, x["uv"])
    pose = _pose_of(x, data, config)
    extra = (best_x["uv"], quality, feasible, hist) if return_all else (None,) * 4
    return GraspDesign(
        x["uv"], positions, frames, g.quality, g.d, g.result, pose, feasible[s], hist[s], s, *extra
    )


class _Config(NamedTuple):
    models: tuple[str, ...]
    steps: int
    learning_rate: float
    min_separation: float
    facets: int | None
    cone: str
    metric: str
    distance: str
    optimize_pose: bool
    penalty: float
    length_scale: float
    f_scale: float
    hand_iterations: int


def _pose_of(x, data, config):
    if config.optimize_pose:
        return so3_exp(x["w"]) @ data["R0"], data["p0"] + x["t"]
    return data["R0"], data["p0"]


def _evaluate(surface, hand, x, data, config):
    positions, frames = surface_contacts(surface, x["uv"])
    g = grasp_quality(
        positions, frames, config.models, data["F"], mu=data["mu"], mu_t=data["mu_t"],
        f_max=data["f_max"], facets=config.facets, cone=config.cone,  # pyright: ignore
        metric=config.metric,  # pyright: ignore
        distance=config.distance, hand=hand, object_pose=_pose_of(x, data, config),  # pyright: ignore
        tau_max=data["tau_max"], joints=data["joints"], length_scale=config.length_scale,
    )  # fmt: skip
    sep = _separation_violation(positions, config.min_separation)
    reach = jnp.sum((g.reach_violation / config.length_scale) ** 2)
    objective = g.quality - config.penalty * config.f_scale * (sep + reach)
    feasible = (sep <= 1e-12) & jnp.all(g.reachable) & jnp.isfinite(g.quality)
    return objective, (g, feasible)


def _warm(hand, g, config):
    """A `kerrjax.Hand` warm-started at the last configuration (few Newton steps per design
    step, and the same branch throughout); other hands as they are."""
    if hand is None or not hasattr(hand, "warm_started") or g.hand_reach is None:
        return hand
    return hand.warm_started(g.hand_reach, config.hand_iterations)


def _opt(config: _Config):
    schedule = optax.cosine_decay_schedule(config.learning_rate, config.steps, alpha=0.01)
    return optax.adam(schedule)


def _start(surface, hand, uv_start, data, config: _Config):
    """One start's loop state before its first step: `(x, opt_state, best_x, best_obj, h)`."""
    x0 = {"uv": uv_start}
    if config.optimize_pose:
        x0["w"] = jnp.zeros((3,), uv_start.dtype)
        x0["t"] = jnp.zeros((3,), uv_start.dtype)
    warm = _warm(hand, _evaluate(surface, hand, x0, data, config)[1][0], config)
    return (x0, _opt(config).init(x0), x0, jnp.array(-jnp.inf, uv_start.dtype), warm)


def _steps(surface, carry, data, config: _Config, n: int):
    """`n` steps of one start from loop state `carry`: the new state and the `(n,)` qualities."""
    opt = _opt(config)

    def step(carry, _):
        x, state, best_x, best_obj, h = carry
        (obj, (g, _)), dx = jax.value_and_grad(
            lambda x: _evaluate(surface, h, x, data, config), has_aux=True
        )(x)
        obj = jnp.where(jnp.isfinite(obj), obj, -jnp.inf)
        better = obj > best_obj
        best_x = jax.tree.map(lambda a, b: jnp.where(better, a, b), x, best_x)
        best_obj = jnp.where(better, obj, best_obj)
        dx = jax.tree.map(lambda v: jnp.where(jnp.isfinite(v), -v, 0.0), dx)  # ascent
        upd, state = opt.update(dx, state, x)
        x: dict = optax.apply_updates(x, upd)  # pyright: ignore[reportAssignmentType]
        x = {**x, "uv": jnp.clip(x["uv"], data["lo"], data["hi"])}
        return (x, state, best_x, best_obj, _warm(h, g, config)), g.quality

    return jax.lax.scan(step, carry, None, length=n)


def _finish(surface, hand, carry, data, config: _Config):
    """One start's answer from its final loop state: `(best_x, quality, feasible, g)`."""
    x, _, best_x, best_obj, h = carry
    final_obj, _ = _evaluate(surface, h, x, data, config)
    best_x = jax.tree.map(lambda a, b: jnp.where(final_obj > best_obj, a, b), x, best_x)
    # the answer is judged by a full solve from the hand's own initial guesses
    _, (g, feasible) = _evaluate(surface, hand, best_x, data, config)
    return best_x, g.quality, feasible, g


@eqx.filter_jit
def _optimize(surface, hand, uv0, data, config: _Config):
    """Every start's whole run, in one compiled call (no progress)."""

    def run(uv_start):
        carry = _start(surface, hand, uv_start, data, config)
        carry, hist = _steps(surface, carry, data, config, config.steps)
        best_x, quality, feasible, g = _finish(surface, hand, carry, data, config)
        return best_x, quality, feasible, hist, g

    return jax.vmap(run)(uv0)


@eqx.filter_jit
def _start_all(surface, hand, uv0, data, config: _Config):
    return jax.vmap(lambda uv: _start(surface, hand, uv, data, config))(uv0)


@eqx.filter_jit
def _steps_all(surface, carry, data, config: _Config, n: int):
    return jax.vmap(lambda c: _steps(surface, c, data, config, n))(carry)


@eqx.filter_jit
def _finish_all(surface, hand, carry, data, config: _Config):
    return jax.vmap(lambda c: _finish(surface, hand, c, data, config))(carry)


def _optimize_segments(surface, hand, uv0, data, config: _Config, bar):
    """`_optimize` with its steps run in about 10 host-side segments (one compiled segment,
    and one for a shorter last), `bar` counting the steps done."""
    size = -(-config.steps // 10)
    carry = _start_all(surface, hand, uv0, data, config)
    hists = []
    for s in range(0, config.steps, size):
        n = min(size, config.steps - s)
        carry, h = _steps_all(surface, carry, data, config, n)
        hists.append(h)
        jax.block_until_ready(h)
        bar.update(n)
    best_x, quality, feasible, g = _finish_all(surface, hand, carry, data, config)
    return best_x, quality, feasible, jnp.concatenate(hists, axis=1), g
