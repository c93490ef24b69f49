"""A hand of section-2 fingers reaching a grasp: inverse kinematics of the contact conditions
(eqs. 23-24 at one instant) for every finger, and the hand Jacobian 𝒥 of eq. 9 there.

This joins the paper's two halves: section 1 describes a grasp by its contacts (points and
frames `(t_x, t_y, n)` in the object frame, `n` the inward normal) and needs the hand Jacobian
𝒥 of eq. 9 for the torque limits; section 2 describes fingers by forward kinematics and
fingertip surfaces. `reach` finds, per finger, the joint angles and fingertip-surface parameters
at which the fingertip touches its contact with the normals opposed, and returns 𝒥 there.

Per finger (palm frame P; `(O_t, T_r) = fk(θ)`, `ᵀc(u)` and `ᵀn(u)` the fingertip surface and
its outward normal; `(p, R)` the object pose; `p_i`, `n_i` the contact point and inward normal
in the object frame) the six equations

```
    O_t + T_r ᵀc(u) − (R p_i + p) = 0                    (eq. 23)
    ℓ · (T_r ᵀn(u) − R n_i)       = 0                    (eq. 24, ℓ = length_scale)
```

are solved in the `n_joints + 2` unknowns `(θ, u)` by Gauss-Newton with minimum-norm
least-squares steps. Both normals are unit vectors, so eq. 24 holds only two independent
equations: five in all, which a 3-joint finger meets at isolated solutions; a redundant finger
gets the solution nearest its start (minimum-norm steps), an unreachable contact the
least-squares one (and `reachable = False`).
"""

from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp

from .._core.rotations import skew
from .._core.safe_math import normalize, safe_norm
from .._core.types import Array, ArrayLike, Bool, Float
from .._core.validation import as_float, check_count, check_shape
from .fingers import check_fk, finger_jacobians
from .surfaces import surface_normal

__all__ = ["Hand", "HandReach", "reach"]

# Components per contact model and the frame columns that carry a force, in grasp_matrix's
# order (c_x, c_y, c_n[, c_t]); the same table as kerrjax._grasp.contacts, kept here because
# the sections do not import each other's private helpers.
_FORCE_AXES: dict[str, tuple[int, ...]] = {
    "frictionless": (2,),
    "point": (0, 1, 2),
    "soft": (0, 1, 2),
}
_RCOND = 1e-10  # relative cut-off of the least-squares steps' singular values


class Hand(eqx.Module):
    """A hand of section-2 fingers, each with its fingertip surface, in the palm frame.

    **Fields:**

    - `fingers`: k forward-kinematics callables `fk(θ) -> (O_t (3,), T_r (3, 3))` in the palm
      frame (`DHFinger`, `PoEFinger`, or any callable). Joint limits are read from their
      `lower`/`upper` attributes (rad); a callable without them has none (`±inf`).
    - `tips`: k fingertip surfaces `c(u) -> (3,)` in the fingertip frame T, outward normals
      (the built-ins, e.g. `Sphere`).
    - `theta0`: k initial joint guesses, shape `(n_i,)` each (rad); `n_i` is static.
    - `tip_uv0`: initial fingertip-surface parameters, shape `(k, 2)`.
    - `iterations`: the number of Gauss-Newton steps of `reach` (static).

    **Raises:**

    `ValueError` naming the field if the lengths differ, a shape is wrong, a finger's
    `n_joints` disagrees with its `theta0`, or `iterations` is not an integer >= 1.
    """

    fingers: tuple
    tips: tuple
    theta0: tuple
    tip_uv0: Float[Array, "k 2"]
    iterations: int = eqx.field(static=True, default=30)

    def __init__(
        self,
        fingers: Sequence[Callable],
        tips: Sequence[Callable],
        theta0: Sequence[Float[ArrayLike, " _n"]],
        tip_uv0: Float[ArrayLike, "k 2"],
        iterations: int = 30,
    ):
        fingers, tips = tuple(fingers), tuple(tips)
        k = len(fingers)
        if k == 0:
            raise ValueError("`fingers` must hold at least one finger, got none")
        if len(tips) != k:
            raise ValueError(f"`tips` must hold {k} surfaces (one per finger), got {len(tips)}")
        if len(theta0) != k:
            raise ValueError(
                f"`theta0` must hold {k} joint vectors (one per finger), got {len(theta0)}"
            )
        thetas = []
        for i, (fk, th) in enumerate(zip(fingers, theta0)):
            th = as_float(th)
            if th.ndim != 1:
                raise ValueError(f"`theta0[{i}]` must have shape (n_joints,), got {th.shape}")
            n = getattr(fk, "n_joints", None)
            if n is not None and int(n) != th.shape[0]:
                raise ValueError(
                    f"`theta0[{i}]` must have shape ({int(n)},) (finger {i}'s joints), "
                    f"got {th.shape}"
                )
            thetas.append(th)
        check_count("Hand", "iterations", iterations, 1)
        self.fingers = fingers
        self.tips = tips
        self.theta0 = tuple(thetas)
        self.tip_uv0 = check_shape("tip_uv0", as_float(tip_uv0), (k, 2))
        self.iterations = iterations

    @property
    def n_joints(self) -> tuple[int, ...]:
        """The number of joints of each finger."""
        return tuple(th.shape[0] for th in self.theta0)

    def warm_started(self, previous: "HandReach", iterations: int | None = None) -> "Hand":
        """This hand with `previous`'s configuration as its initial guesses, and optionally
        another number of Gauss-Newton `iterations`: for a sequence of nearby grasps (as in
        `kerrjax.design_grasp`), where a few steps from the last solution suffice and the solve
        stays on the same branch. The guesses carry no derivative."""
        theta = tuple(jax.lax.stop_gradient(t) for t in previous.theta)
        uv = jax.lax.stop_gradient(previous.tip_uv)
        its = self.iterations if iterations is None else iterations
        return Hand(self.fingers, self.tips, theta, uv, its)

    def reach(
        self,
        positions: Float[ArrayLike, "k 3"],
        frames: Float[ArrayLike, "k 3 3"],
        model: str | Sequence[str] = "soft",
        *,
        object_pose: tuple | None = None,
        tol: float = 1e-8,
        length_scale: float = 1.0,
    ) -> "HandReach":
        """`kerrjax.reach(self, ...)`: this hand's configuration holding the contacts."""
        return reach(
            self, positions, frames, model, object_pose=object_pose, tol=tol,
            length_scale=length_scale,
        )  # fmt: skip


class HandReach(eqx.Module):
    """What `reach` returns: the hand's configuration at the grasp and its Jacobian there.

    **Fields:**

    - `theta`: k joint vectors, shape `(n_i,)` each (rad).
    - `tip_uv`: the fingertip-surface parameters at the contacts, shape `(k, 2)`.
    - `residual`: per finger, the norm of its eq. 23-24 residuals after solving, shape `(k,)`
      (length units; the eq.-24 part times `length_scale`).
    - `joint_margin`: per finger, `min_j min(θ_j − lower_j, upper_j − θ_j)`, shape `(k,)`
      (rad; `+inf` without limits); negative outside the limits.
    - `J`: the hand Jacobian 𝒥 of eq. 9, shape `(n, Σ n_i)` for n contact components:
      `τ = 𝒥ᵀ C`, column block i (finger i's joints) zero outside contact i's components.
    - `reachable`: `residual <= tol` and `joint_margin >= 0`, shape `(k,)`.
    """

    theta: tuple
    tip_uv: Float[Array, "k 2"]
    residual: Float[Array, " k"]
    joint_margin: Float[Array, " k"]
    J: Float[Array, "n j"]
    reachable: Bool[Array, " k"]


def _models(model, k: int) -> tuple[str, ...]:
    names = (model,) * k if isinstance(model, str) else tuple(model)
    if len(names) != k:
        raise ValueError(
            f"`model` must be one contact model or {k} (one per contact), got {len(names)}"
        )
    for name in names:
        if name not in _FORCE_AXES:
            raise ValueError(
                f"`model` must name a contact model, one of {sorted(_FORCE_AXES)}, got {name!r}"
            )
    return names


def _limits(fk, n: int, i: int) -> tuple[Array, Array]:
    """Finger i's joint limits `(lower, upper)`, shape `(n,)` each (`±inf` where it has none)."""
    out = []
    for name, default in (("lower", -jnp.inf), ("upper", jnp.inf)):
        v = getattr(fk, name, None)
        v = jnp.full((n,), default) if v is None else as_float(v)
        if v.shape not in ((), (n,)):
            raise ValueError(f"`fingers[{i}].{name}` must have shape ({n},), got {v.shape}")
        out.append(jnp.broadcast_to(v, (n,)))
    return out[0], out[1]


def _residual_fn(fk, tip, n: int, length_scale):
    normal = surface_normal(tip)

    def g(y, target):
        q, nq = target
        o_t, t_r = check_fk(fk, y[:n])
        u = y[n:]
        e_c = o_t + t_r @ jnp.asarray(tip(u)) - q  # eq. 23
        e_n = t_r @ normal(u) - nq  # eq. 24
        return jnp.concatenate([e_c, length_scale * e_n])

    return g


def _solve_finger(g, y0, target, iterations: int):
    """Gauss-Newton on `g(·, target) = 0` from `y0`, differentiable by the implicit function
    theorem: the loop sees only stop-gradient'ed inputs; one last step
    `y = y* − J_y⁺ g(y*, target)` with `y*` and `J_y` constant carries the derivative
    `dy = −J_y⁺ ∂g/∂x dx` (exact at a zero residual; the Gauss-Newton derivative of the
    least-squares solution otherwise)."""
    fixed = jax.lax.stop_gradient(target)

    def step(_, y):
        jac = jax.jacfwd(g)(y, fixed)
        return y - jnp.linalg.lstsq(jac, g(y, fixed), rcond=_RCOND)[0]

    y_star = jax.lax.stop_gradient(jax.lax.fori_loop(0, iterations, step, y0))
    pinv = jnp.linalg.pinv(jax.jacfwd(g)(y_star, fixed), rtol=_RCOND)
    return y_star - pinv @ g(y_star, target)


def reach(
    hand: Hand,
    positions: Float[ArrayLike, "k 3"],
    frames: Float[ArrayLike, "k 3 3"],
    model: str | Sequence[str] = "soft",
    *,
    object_pose: tuple | None = None,
    tol: float = 1e-8,
    length_scale: float = 1.0,
) -> HandReach:
    """Place every finger on its contact (eqs. 23-24) and form the hand Jacobian 𝒥 (eq. 9).

    Finger i must touch contact i: its fingertip point `O_t + T_r ᵀc(u)` equals `R p_i + p`
    and its outward fingertip normal `T_r ᵀn(u)` equals the object's inward normal `R n_i`
    (the fingertip presses into the object). Per finger, Gauss-Newton with minimum-norm
    least-squares steps on the six residuals (eq. 24 times `length_scale`) in the
    `n_i + 2` unknowns `(θ_i, u_i)`, for `hand.iterations` steps from `hand.theta0[i]`,
    `hand.tip_uv0[i]` (jit and vmap friendly; nothing raises on a bad contact, read
    `reachable`).

    At the solution, contact component j of finger i (force along frame column `t_x`, `t_y`
    or `n`, or the soft finger's torsion about `n`) needs the joint torques
    `τ_i = J_cᵀ f + J_oᵀ m`: f the force the fingertip applies in the palm frame, m the
    torsion moment `c_t R n_i`, `J_c = J_p − (T_r ᵀc)⊗ J_o` the Jacobian of the
    fingertip-body point at the contact and `J_o` the fingertip's angular-velocity Jacobian
    (eqs. 18-19). For revolute fingers this is `kerrjax.hand_jacobian` with the joint axes
    expressed in the object frame.

    **Arguments:**

    - `hand`: the `Hand`.
    - `positions`: the contact points in the object frame, shape `(k, 3)` (length units).
    - `frames`: the contact frames in the object frame, shape `(k, 3, 3)`, columns
      `(t_x, t_y, n)`, `n` the inward object normal (as in `grasp_matrix`; unit columns --
      eq. 24 uses `n` normalized, 𝒥 the columns as given, as `hand_jacobian` does).
    - `model`: a contact model for every contact or a sequence of k (`"frictionless"`,
      `"point"`, `"soft"`, the canonical names only); static. It fixes the rows of 𝒥 only.
    - `object_pose`: `(p (3,), R (3, 3))`, the object frame in the palm frame (default: the
      palm frame itself).
    - `tol`: the largest `residual` that counts as reached (length units).
    - `length_scale`: the weight of the eq.-24 residuals (a typical size of the bodies).

    **Returns:**

    A `HandReach`. Its fields are differentiable with respect to `positions`, `frames` and
    `object_pose` by the implicit function theorem at the solution (not through the
    iterations): `dy = −J_y⁺ ∂g/∂x dx` with `J_y` the 6 × (n_i + 2) Jacobian of the
    residuals. Where a contact is unreachable the derivatives stay finite (those of the
    least-squares solution to first order in the residual).

    **Raises:**

    `ValueError` for a wrong shape of `positions`, `frames` or `object_pose`, a `model` of the
    wrong length or an unknown name, a finger's `lower`/`upper` of the wrong shape, or a finger
    or surface that returns the wrong shapes.
    """
    k = len(hand.fingers)
    pos = check_shape("positions", as_float(positions), (k, 3))
    fr = check_shape("frames", as_float(frames), (k, 3, 3))
    models = _models(model, k)
    if object_pose is None:
        o_b, b_r = jnp.zeros(3, pos.dtype), jnp.eye(3, dtype=pos.dtype)
    else:
        if not (isinstance(object_pose, tuple | list) and len(object_pose) == 2):
            raise ValueError(
                "`object_pose` must be a pair (p of shape (3,), R of shape (3, 3)), "
                f"got {type(object_pose).__name__}"
            )
        o_b = check_shape("object_pose[0] (p)", as_float(object_pose[0]), (3,))
        b_r = check_shape("object_pose[1] (R)", as_float(object_pose[1]), (3, 3))

    thetas, uvs, residuals, margins, blocks = [], [], [], [], []
    n_total = sum(hand.n_joints)
    start = 0
    for i, (fk, tip, name) in enumerate(zip(hand.fingers, hand.tips, models)):
        n = hand.n_joints[i]
        lo, hi = _limits(fk, n, i)
        g = _residual_fn(fk, tip, n, length_scale)
        target = (b_r @ pos[i] + o_b, b_r @ normalize(fr[i, :, 2]))
        y0 = jnp.concatenate([hand.theta0[i], hand.tip_uv0[i]])
        y = _solve_finger(g, jax.lax.stop_gradient(y0), target, hand.iterations)
        theta, uv = y[:n], y[n:]
        residuals.append(safe_norm(g(y, target)))
        margins.append(jnp.min(jnp.minimum(theta - lo, hi - theta)))
        thetas.append(theta)
        uvs.append(uv)

        # eq. 9: rows of contact i's components, columns of finger i's joints
        _, t_r, j_p, j_o = finger_jacobians(fk, theta)
        j_c = j_p - skew(t_r @ jnp.asarray(tip(uv))) @ j_o  # the fingertip-body point
        axes = b_r @ fr[i]  # frame columns in the palm frame
        rows = [axes[:, a] @ j_c for a in _FORCE_AXES[name]]
        if name == "soft":
            rows.append(axes[:, 2] @ j_o)
        block = jnp.stack(rows)
        blocks.append(jnp.pad(block, ((0, 0), (start, n_total - start - n))))
        start += n

    residual = jnp.stack(residuals)
    joint_margin = jnp.stack(margins)
    return HandReach(
        theta=tuple(thetas),
        tip_uv=jnp.stack(uvs),
        residual=residual,
        joint_margin=joint_margin,
        J=jnp.concatenate(blocks, axis=0),
        reachable=(residual <= tol) & (joint_margin >= 0),
    )
