"""A task-based grasp quality: the worst max-min margin over a set of task wrenches.

For a grasp (contacts on an object) and a set of task wrenches F_1 … F_m that it must hold, the
quality is `min_k d*(F_k)`, each `d*` the max-min margin of eqs. 12–15 (`internal_forces`) under
friction (eqs. 5, 7, 8), normal-force bounds `0 ≤ c_n ≤ f_max` and, when a hand is given, the
joint-torque limits of eq. 9 at the hand's configuration. It is what `kerrjax.design_grasp`
maximizes.
"""

from collections.abc import Sequence
from typing import Any, Literal, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.safe_math import safe_norm
from .._core.types import Array, ArrayLike, Bool, Float, Int
from .._core.validation import as_float, check_shape, is_traced
from .cones import friction_cones
from .contacts import contact_models
from .ferrari_canny import FerrariCannyResults, ferrari_canny
from .forces import GraspForces, internal_forces
from .grasp_matrix import (
    friction_constraints,
    grasp_matrix,
    hand_jacobian,
    normal_force_limits,
    stack_constraints,
    torque_constraints,
)
from .min_force import min_contact_force
from .results import GraspResults

__all__ = ["GraspQuality", "grasp_quality"]


class GraspQuality(eqx.Module):
    """The answer of `grasp_quality`.

    **Fields:**

    - `quality`: the grasp's quality, shape `()`. For `metric="margin"`, `min_k d_k` (force units
      with `distance="euclidean"`); negative when some task cannot be held. Never NaN; `-inf`
      only for bad data (then `result` says which).
    - `d`: each task's value, shape `(m,)` (`m = 1` for the force-closure form and for
      `metric="ferrari_canny"`).
    - `result`: each task's `kerrjax.GraspResults` code, shape `(m,)` (`impossible` for a task
      that cannot be held: its `d` is negative and says by how much).
    - `worst`: the index of the task that sets the quality, shape `()`.
    - `forces`: the per-task `kerrjax.GraspForces` (leading axis m) for `metric="margin"`, else
      `None`.
    - `reach_violation`: with a hand, how far each contact is from reachable, shape `(k,)`
      (length units for fingertip balls: `|x_i - O_i| - r_i` clipped at 0; for a `kerrjax.Hand`,
      the contact residual of eqs. 23–24 plus `length_scale` times the joint-limit violation in
      rad); zeros without a hand.
    - `reachable`: `reach_violation <= reach_tol` per contact, shape `(k,)`.
    - `hand_reach`: with a `kerrjax.Hand`, its `kerrjax.HandReach` (joint angles, fingertip
      parameters, residuals, hand Jacobian) at the grasp; else `None`.
    """

    quality: Float[Array, ""]
    d: Float[Array, " m"]
    result: GraspResults
    worst: Int[Array, ""]
    forces: GraspForces | None
    reach_violation: Float[Array, " k"]
    reachable: Bool[Array, " k"]
    hand_reach: Any = None


def _positive(name: str, value, allow_zero: bool = False):
    v = as_float(value)
    if not is_traced(v):
        a = np.asarray(v)
        ok = np.isfinite(a).all() and (a >= 0).all() if allow_zero else (a > 0).all()
        if not (ok and np.isfinite(a).all()):
            kind = "finite and >= 0" if allow_zero else "finite and > 0"
            raise ValueError(f"`{name}` must be {kind}, got {a.tolist()}")
    return v


def _is_ball_hand(hand) -> bool:
    return hasattr(hand, "centers") and hasattr(hand, "radii") and not hasattr(hand, "reach")


def reach_terms(hand, positions, frames, models, object_pose, tau_max, length_scale, joints=None):
    """`(violation (k,), torque rows or None, the hand's reach or None)` of a hand holding the
    contacts at `object_pose`."""
    k = positions.shape[0]
    if joints is not None:
        if hand is not None:
            raise ValueError("`joints` and `hand` must not both be given, got both")
        if tau_max is None:
            raise ValueError("`tau_max` must be given with `joints`, got None")
        if not isinstance(joints, (tuple, list)) or len(joints) != 2:
            raise ValueError(f"`joints` must be a pair (points, axes), got {type(joints).__name__}")
        J = hand_jacobian(positions, frames, models, *joints)
        tau = _positive("tau_max", tau_max)
        return jnp.zeros((k,), positions.dtype), torque_constraints(J, -tau, tau), None
    if hand is None:
        if tau_max is not None:
            raise ValueError("`tau_max` needs a `hand` of fingers or `joints`, got neither")
        return jnp.zeros((k,), positions.dtype), None, None
    if object_pose is None:
        R, p = jnp.eye(3, dtype=positions.dtype), jnp.zeros((3,), positions.dtype)
    else:
        R, p = object_pose
    if _is_ball_hand(hand):  # section 3: each contact inside its fingertip workspace ball
        centers = check_shape("hand.centers", hand.centers, (k, 3))
        x = positions @ jnp.asarray(R).T + p
        gap = x - centers
        dist = safe_norm(gap, axis=1)
        if tau_max is not None:
            raise ValueError("`tau_max` needs a kerrjax.Hand of fingers, got a hand of balls")
        return jnp.maximum(dist - hand.radii, 0.0), None, None
    if not hasattr(hand, "reach"):
        raise ValueError(
            "`hand` must be a kerrjax.Hand (fingers) or a kerrjax.SpatialHand (fingertip balls), "
            f"got {type(hand).__name__}"
        )
    # section 2 writes a pose (O_b, B_r): position first
    r = hand.reach(positions, frames, models, object_pose=(p, R), length_scale=length_scale)
    violation = r.residual + length_scale * jnp.maximum(-r.joint_margin, 0.0)
    rows = None
    if tau_max is not None:
        tau = _positive("tau_max", tau_max)
        rows = torque_constraints(r.J, -tau, tau)
    return violation, rows, r


def grasp_quality(
    positions: Float[ArrayLike, "k 3"],
    frames: Float[ArrayLike, "k 3 3"],
    model: str | Sequence[str],
    task_wrenches: Float[ArrayLike, "m 6"] | None = None,
    *,
    mu: Float[ArrayLike, ""] | Float[ArrayLike, " k"],
    mu_t: Float[ArrayLike, ""] | Float[ArrayLike, " k"] | None = None,
    f_max: Float[ArrayLike, ""] | Float[ArrayLike, " k"],
    facets: int | None = 4,
    cone: Literal["pyramid", "exact"] = "pyramid",
    metric: Literal["margin", "ferrari_canny", "min_force"] = "margin",
    hand=None,
    object_pose: tuple[Float[ArrayLike, "3 3"], Float[ArrayLike, "3"]] | None = None,
    tau_max: Float[ArrayLike, ""] | Float[ArrayLike, " j"] | None = None,
    joints: tuple[Float[ArrayLike, "k j 3"], Float[ArrayLike, "k j 3"]] | None = None,
    distance: Literal["paper", "euclidean"] = "euclidean",
    reach_tol: float = 1e-6,
    length_scale: float = 1.0,
    max_steps: int = 100,
) -> GraspQuality:
    """The worst max-min margin of a grasp over a set of task wrenches (eqs. 5–15).

    `quality = min_k d*(F_k)`: each `d*` is `kerrjax.internal_forces`' margin for the task wrench
    `F_k` under the friction rows `friction_constraints(model, mu, mu_t, facets=facets)` (or the
    exact cones, `cone="exact"`), the normal-force bounds `0 ≤ c_n ≤ f_max`
    (`normal_force_limits`) and, with a hand and `tau_max`, eq. 9's torque rows
    `-τ_max ≤ 𝒥ᵀ C ≤ τ_max` at the hand's configuration.

    **Arguments:**

    - `positions`, `frames`, `model`: the contacts, as in `kerrjax.grasp_matrix` (object frame,
      moments about its origin; e.g. from `kerrjax.surface_contacts`).
    - `task_wrenches`: the external wrenches (force; moment) the grasp must hold, shape `(m, 6)`,
      object frame. `None` gives the force-closure form: the largest internal-force margin with
      no external wrench (`F = 0`), normal forces bounded by `f_max`.
    - `mu`, `mu_t`: Coulomb and (soft contacts, length units) torsional friction, scalars or one
      per contact; `mu_t` is required when a contact is soft.
    - `f_max`: the largest normal force per contact (force units), scalar or `(k,)`, `> 0`.
    - `facets`: the pyramid's facets (`friction_constraints`; default 4, inscribed in the cone;
      `None` is the paper's eq. 7). Not used with `cone="exact"`.
    - `cone`: `"pyramid"` (an LP per task) or `"exact"` (the exact cones, an SOCP per task).
    - `metric`: `"margin"` (default, above); `"ferrari_canny"`, ε of `kerrjax.ferrari_canny` (no
      task wrenches, unit normal-force bounds: `f_max` is not used; `facets` default 8 where
      `None`); `"min_force"`, `f_max - max_k t*_k` with `t*_k` the smallest largest normal force
      that holds `F_k` (`kerrjax.min_contact_force`, exact cones): the force headroom.
    - `hand`: optional. A `kerrjax.Hand` of fingers (each contact reached by inverse kinematics;
      its hand Jacobian gives the torque rows when `tau_max` is given) or a `kerrjax.SpatialHand`
      whose fingertip workspace balls must hold the contacts (section 3).
    - `object_pose`: the object's pose in the palm frame `(R (3, 3), p (3,))` for the hand
      (default identity): rotation first, as in `kerrjax.surface_contacts` (section 2's
      `kerrjax.reach` takes `(p, R)`, its `(O_b, B_r)`).
    - `tau_max`: joint-torque limits (torque units), scalar or one per joint; needs a `Hand` or
      `joints`.
    - `joints`: instead of a hand, revolute joints fixed in the object frame, `(joint_points
      (k, j, 3), joint_axes (k, j, 3))` as in `kerrjax.hand_jacobian` (e.g. the paper's
      reconstructed Fig. 2 hand, `kerrjax.paper_example()`): 𝒥 from them gives eq. 9's rows.
    - `distance`: `"euclidean"` (default: each margin is a distance in force space, comparable
      across rows) or `"paper"` (eq. 12's margins).
    - `reach_tol`: the tolerance of `reachable`. `length_scale`: as in `kerrjax.Hand.reach`.
    - `max_steps`: the LP solver's step budget.

    **Returns:**

    A `GraspQuality`. A task that cannot be held gives its negative `d` and `impossible`, never
    NaN.

    **Raises:**

    `ValueError` for wrong shapes, `mu < 0`, `mu_t < 0`, `f_max <= 0` or `tau_max <= 0` (when
    concrete), a soft contact without `mu_t`, `tau_max` without a hand of fingers or `joints`,
    or an unknown `cone`/`metric`.

    **Derivatives:**

    `jax.grad` of `quality` with respect to positions, frames, μ, f_max, task wrenches and the
    object pose: implicit, as `internal_forces` (the gradient of the worst task where one task
    sets the minimum).
    """
    positions = check_shape("positions", as_float(positions), (None, 3))
    k = positions.shape[0]
    frames = check_shape("frames", as_float(frames), (k, 3, 3))
    models = contact_models(model, k)
    if cone not in ("pyramid", "exact"):
        raise ValueError(f"`cone` must be 'pyramid' or 'exact', got {cone!r}")
    if metric not in ("margin", "ferrari_canny", "min_force"):
        raise ValueError(
            f"`metric` must be 'margin', 'ferrari_canny' or 'min_force', got {metric!r}"
        )
    mu = _positive("mu", mu, allow_zero=True)
    if "soft" in models and mu_t is None:
        raise ValueError("`mu_t` must be given when a contact is soft, got None")
    mu_t = jnp.zeros(()) if mu_t is None else _positive("mu_t", mu_t, allow_zero=True)
    f_max = _positive("f_max", f_max)
    if task_wrenches is None:
        F = jnp.zeros((1, 6), positions.dtype)
    else:
        F = check_shape("task_wrenches", as_float(task_wrenches), (None, 6))
        if F.shape[0] == 0:
            raise ValueError("`task_wrenches` must hold at least one wrench, got shape (0, 6)")
    if tau_max is not None:
        tau_max = _positive("tau_max", tau_max)
    config = _Config(
        models, facets, cone, metric, distance, float(reach_tol), float(length_scale),
        int(max_steps),
    )  # fmt: skip
    return _quality(
        positions, frames, F, mu, mu_t, f_max, hand, object_pose, tau_max, joints, config
    )


class _Config(NamedTuple):
    models: tuple[str, ...]
    facets: int | None
    cone: str
    metric: str
    distance: str
    reach_tol: float
    length_scale: float
    max_steps: int


@eqx.filter_jit
def _quality(positions, frames, F, mu, mu_t, f_max, hand, object_pose, tau_max, joints, config):
    """The quality once the arguments are checked: compiled once per configuration and shapes
    (also for eager calls, whose loop over tasks would otherwise be traced anew each call)."""
    models, facets, cone, metric, distance = config[:5]
    reach_tol, length_scale, max_steps = config[5:]
    violation, torque_rows, hand_reach = reach_terms(
        hand, positions, frames, models, object_pose, tau_max, length_scale, joints
    )
    reachable = violation <= reach_tol

    if metric == "ferrari_canny":
        fc = ferrari_canny(positions, frames, models, mu, mu_t=mu_t, facets=facets or 8)
        ok = (fc.result == FerrariCannyResults.successful) | (
            fc.result == FerrariCannyResults.max_steps_reached
        )
        result = GraspResults.where(
            ok,
            GraspResults.successful,  # pyright: ignore[reportArgumentType]
            GraspResults.impossible,
        )
        result = jax.tree.map(lambda v: v[None], result)
        eps = fc.epsilon[None]
        return GraspQuality(
            fc.epsilon, eps, result, jnp.array(0), None, violation, reachable, hand_reach
        )

    W = grasp_matrix(positions, frames, models)
    pairs = [normal_force_limits(models, f_max)]
    if torque_rows is not None:
        pairs.append(torque_rows)
    if metric == "min_force":
        A, P = stack_constraints(friction_constraints(models, mu, mu_t, pyramid=False), *pairs)
        sols = jax.lax.map(  # a loop over tasks, as for the margin below
            lambda f: min_contact_force(W, f, models, mu, mu_t=mu_t, A=A, P=P, max_steps=max_steps),
            F,
        )
        head = jnp.max(f_max) - sols.force
        head = jnp.where(jnp.isfinite(head), head, -jnp.inf)
        worst = jnp.argmin(head)
        bad, worse = GraspResults.infeasible._value, GraspResults.impossible._value
        result = jax.tree.map(lambda v: jnp.where(v == bad, worse, v), sols.result)
        return GraspQuality(
            head[worst], head, result, worst, None, violation, reachable, hand_reach
        )

    if cone == "exact":
        rows = friction_constraints(models, mu, mu_t, pyramid=False)
        cones = friction_cones(models, mu)
    else:
        rows = friction_constraints(models, mu, mu_t, facets=facets)
        cones = None
    A, P = stack_constraints(rows, *pairs)
    # The tasks are a loop (lax.map), not a vmap: under a caller's vmap over designs each task
    # is then one batch of designs for internal_forces' chunked batch-last kernel. A vmap here
    # would nest two batch axes inside that kernel, which ran 7x slower (2 cores, 3 tasks).
    forces = jax.lax.map(
        lambda f: internal_forces(W, f, A, P, distance=distance, cones=cones, max_steps=max_steps),
        F,
    )
    d = jnp.where(jnp.isnan(forces.d), -jnp.inf, forces.d)
    worst = jnp.argmin(d)
    return GraspQuality(d[worst], d, forces.result, worst, forces, violation, reachable, hand_reach)
