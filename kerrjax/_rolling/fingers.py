"""Finger kinematics for rolling contact (paper section 2, eqs. 18-19).

A finger is any callable `fk(theta) -> (O_t, T_r)`: the origin of the fingertip frame T and its
rotation matrix, both in the palm frame P, as functions of the joint angles `theta` (shape
`(n_joints,)`, radians). Two serial-chain descriptions are built in, both `equinox.Module`s
(so link lengths are pytree leaves and can be batched or differentiated):

* `DHFinger` -- standard Denavit-Hartenberg parameters;
* `PoEFinger` -- product of exponentials of revolute joint axes.

The Jacobians of eqs. 18-19 come from autodiff (`finger_jacobians`): `J_p = ∂O_t/∂θ` and
`J_o` from `Ṫ_r T_rᵀ = (J_o θ̇)⊗`, i.e. column `i` is `vee(∂T_r/∂θ_i T_rᵀ)`.

Joint limits are the `lower`/`upper` attributes (radians, `±inf` for none), watched by
`roll`.
"""

import functools
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp

from .._core.rotations import cos_sin, so3_exp, vee_rate
from .._core.types import Array, ArrayLike, Float
from .._core.validation import (
    check_box,
    check_finite,
    check_nonnegative,
    check_rotations,
    is_traced,
)

__all__ = [
    "DHFinger",
    "PoEFinger",
    "finger_jacobians",
    "finger_3r",
    "planar_finger",
    "check_fk",
]


def _check_theta(theta, n):
    theta = jnp.asarray(theta)
    if theta.shape != (n,):
        raise ValueError(f"`theta` must have shape ({n},) (one angle per joint), got {theta.shape}")
    return theta


def _check_values(owner: str, finger) -> None:
    """The value checks of a finger's fields (concrete fields only): every field finite but
    the limits, which may be infinite; the rotations orthonormal with det +1 (to 1e-6); and
    `lower <= upper` per joint."""
    for name in ("a", "alpha", "d", "offset", "axes", "points", "base_p", "tool_p", "home_p"):
        if hasattr(finger, name):
            check_finite(f"{owner}.{name}", getattr(finger, name))
    for name in ("base_R", "tool_R", "home_R"):
        if hasattr(finger, name):
            check_rotations(f"{owner}.{name}", getattr(finger, name), proper=True)
    check_box(f"{owner}.lower", finger.lower, f"{owner}.upper", finger.upper, strict=False)


def _param(owner, x, default, name, shape):
    """A finger parameter as a float array of `shape` (`default` everywhere if `None`)."""
    x = jnp.full(shape, default, dtype=float) if x is None else jnp.asarray(x, float)
    if x.shape != shape:
        raise ValueError(f"`{owner}.{name}` must have shape {shape}, got {x.shape}")
    return x


class DHFinger(eqx.Module):
    """Serial revolute finger from standard Denavit-Hartenberg parameters.

    Link `i` transform: `Rot_z(θ_i + offset_i) · Trans_z(d_i) · Trans_x(a_i) · Rot_x(alpha_i)`.
    The fingertip frame T is frame `n` followed by the fixed `tool` transform.

    **Fields:**

    - `a`, `alpha`, `d`, `offset`: DH parameters, each shape `(n,)` (lengths; rad).
    - `base_p`, `base_R`: palm-to-frame-0 translation `(3,)` and rotation `(3, 3)`.
    - `tool_p`, `tool_R`: frame-n-to-T translation `(3,)` and rotation `(3, 3)`.
    - `lower`, `upper`: joint limits, shape `(n,)`, rad.

    **Raises:**

    `ValueError` naming the parameter if one has the wrong shape, or, when concrete, if a DH
    parameter or translation is not finite, `base_R` or `tool_R` is not a rotation
    (orthonormal to 1e-6, det +1), or `lower > upper` for some joint (NaN included). Traced
    parameters (a finger built under `jit`/`vmap`) are taken as given.
    """

    a: Float[Array, " n"]
    alpha: Float[Array, " n"]
    d: Float[Array, " n"]
    offset: Float[Array, " n"]
    base_p: Float[Array, "3"]
    base_R: Float[Array, "3 3"]
    tool_p: Float[Array, "3"]
    tool_R: Float[Array, "3 3"]
    lower: Float[Array, " n"]
    upper: Float[Array, " n"]

    def __init__(
        self,
        a,
        alpha,
        d,
        offset=None,
        *,
        base_p=None,
        base_R=None,
        tool_p=None,
        tool_R=None,
        lower=None,
        upper=None,
    ):
        a = jnp.asarray(a, dtype=float)
        if a.ndim != 1:
            raise ValueError(f"`DHFinger.a` must have shape (n,), got {a.shape}")
        n = a.shape[0]

        vec = functools.partial(_param, "DHFinger")
        self.a = a
        self.alpha = vec(alpha, 0.0, "alpha", (n,))
        self.d = vec(d, 0.0, "d", (n,))
        self.offset = vec(offset, 0.0, "offset", (n,))
        self.base_p = vec(base_p, 0.0, "base_p", (3,))
        self.base_R = jnp.eye(3) if base_R is None else vec(base_R, 0.0, "base_R", (3, 3))
        self.tool_p = vec(tool_p, 0.0, "tool_p", (3,))
        self.tool_R = jnp.eye(3) if tool_R is None else vec(tool_R, 0.0, "tool_R", (3, 3))
        self.lower = vec(lower, -jnp.inf, "lower", (n,))
        self.upper = vec(upper, jnp.inf, "upper", (n,))
        _check_values("DHFinger", self)

    @property
    def n_joints(self) -> int:
        return self.a.shape[0]

    def __call__(
        self, theta: Float[ArrayLike, " n"]
    ) -> tuple[Float[Array, "3"], Float[Array, "3 3"]]:
        """Forward kinematics: `(O_t (3,), T_r (3, 3))` in the palm frame."""
        theta = _check_theta(theta, self.n_joints)
        p, r = self.base_p, self.base_R
        # columns of R updated in closed form (no 3 × 3 products: this fuses well under vmap)
        x, y, z = r[:, 0], r[:, 1], r[:, 2]
        ang = theta + self.offset
        cos, sin = cos_sin(ang)  # once per state, not per entry of R (and of its derivatives)
        for i in range(self.n_joints):
            c, s_ = cos[i], sin[i]
            x, y = c * x + s_ * y, c * y - s_ * x  # R · Rot_z
            p = p + self.a[i] * x + self.d[i] * z
            ca, sa = jnp.cos(self.alpha[i]), jnp.sin(self.alpha[i])
            y, z = ca * y + sa * z, ca * z - sa * y  # R · Rot_x
        # the tool transform from the columns, written out (r @ tool under vmap is a batched dot,
        # dearer than these 36 multiply-adds)
        tp, tr = self.tool_p, self.tool_R
        cols = [x * tr[0, j] + y * tr[1, j] + z * tr[2, j] for j in range(3)]
        return p + x * tp[0] + y * tp[1] + z * tp[2], jnp.stack(cols, axis=1)


class PoEFinger(eqx.Module):
    """Serial revolute finger as a product of exponentials (space form).

    `g(θ) = exp(ξ̂₁θ₁) ⋯ exp(ξ̂ₙθₙ) g₀` with revolute twists given by unit `axes` (n, 3) through
    `points` (n, 3) in the palm frame at `θ = 0`; `g₀ = (home_p, home_R)` is the fingertip
    frame at `θ = 0`. Limits as in `DHFinger`.

    **Raises:**

    `ValueError` naming the field for a wrong shape, a zero axis, or, when concrete, a
    non-finite axis, point or `home_p`, a `home_R` that is not a rotation (orthonormal to
    1e-6, det +1), or `lower > upper` for some joint.
    """

    axes: Float[Array, "n 3"]
    points: Float[Array, "n 3"]
    home_p: Float[Array, "3"]
    home_R: Float[Array, "3 3"]
    lower: Float[Array, " n"]
    upper: Float[Array, " n"]

    def __init__(self, axes, points, home_p, home_R=None, *, lower=None, upper=None):
        axes = jnp.asarray(axes, dtype=float)
        points = jnp.asarray(points, dtype=float)
        if axes.ndim != 2 or axes.shape[1] != 3:
            raise ValueError(f"`PoEFinger.axes` must have shape (n, 3), got {axes.shape}")
        n = axes.shape[0]
        if points.shape != (n, 3):
            raise ValueError(f"`PoEFinger.points` must have shape ({n}, 3), got {points.shape}")
        norms = jnp.linalg.norm(axes, axis=1, keepdims=True)
        if not is_traced(norms) and not bool(jnp.all(norms > 0)):
            raise ValueError(f"`PoEFinger.axes` must be non-zero vectors, got {axes}")
        self.axes = axes / norms
        self.points = points
        vec = functools.partial(_param, "PoEFinger")

        self.home_p = vec(home_p, 0.0, "home_p", (3,))
        self.home_R = jnp.eye(3) if home_R is None else vec(home_R, 0.0, "home_R", (3, 3))
        self.lower = vec(lower, -jnp.inf, "lower", (n,))
        self.upper = vec(upper, jnp.inf, "upper", (n,))
        _check_values("PoEFinger", self)

    @property
    def n_joints(self) -> int:
        return self.axes.shape[0]

    def __call__(
        self, theta: Float[ArrayLike, " n"]
    ) -> tuple[Float[Array, "3"], Float[Array, "3 3"]]:
        """Forward kinematics: `(O_t (3,), T_r (3, 3))` in the palm frame."""
        theta = _check_theta(theta, self.n_joints)
        p, r = jnp.zeros(3, dtype=theta.dtype), jnp.eye(3, dtype=theta.dtype)
        for i in range(self.n_joints):
            ri = so3_exp(self.axes[i] * theta[i])
            pi = self.points[i] - ri @ self.points[i]
            p, r = p + r @ pi, r @ ri
        return p + r @ self.home_p, r @ self.home_R


def check_fk(fk: Callable, theta) -> tuple[Array, Array]:
    """Call `fk(theta)` and check that it returns `(O_t (3,), T_r (3, 3))`; raise otherwise."""
    out = fk(theta)
    if not (isinstance(out, tuple | list) and len(out) == 2):
        raise ValueError(
            "`fk(theta)` must return a pair (O_t of shape (3,), T_r of shape (3, 3)), "
            f"got {type(out).__name__}"
        )
    o, r = jnp.asarray(out[0]), jnp.asarray(out[1])
    if o.shape != (3,) or r.shape != (3, 3):
        raise ValueError(
            f"`fk(theta)` must return (O_t (3,), T_r (3, 3)), got shapes {o.shape}, {r.shape}"
        )
    return o, r


def finger_jacobians(fk: Callable, theta: Float[ArrayLike, " n"]):
    """Finger Jacobians of eqs. 18-19 by forward-mode autodiff.

    **Arguments:**

    - `fk`: `fk(theta) -> (O_t (3,), T_r (3, 3))`.
    - `theta`: joint angles, shape `(n,)`, rad.

    **Returns:**

    `(O_t, T_r, J_p, J_o)`: tip origin `(3,)`, tip rotation `(3, 3)`, `J_p = ∂O_t/∂θ`
    `(3, n)` (length/rad) and `J_o` `(3, n)` with `ω_t = J_o θ̇` (from `Ṫ_r T_rᵀ`).

    **Raises:**

    `ValueError` if `theta` is not a vector or `fk` returns the wrong shapes.
    """
    theta = jnp.asarray(theta)
    if theta.ndim != 1:
        raise ValueError(f"`theta` must have shape (n_joints,), got {theta.shape}")

    def f(th):
        o, r = check_fk(fk, th)
        return (o, r), (o, r)

    (jp, jr), (o, r) = jax.jacfwd(f, has_aux=True)(theta)
    return o, r, jp, vee_rate(jr, r)  # column i: vee(∂T_r/∂θ_i T_rᵀ)


def finger_3r(lengths=(0.0, 1.0, 1.0), *, tool_p=None, tool_R=None, lower=None, upper=None):
    """A 3R spatial finger (the paper's minimum case): abduction about palm z, two flexion joints.

    DH parameters: joint 1 about `e_z` with `d₁ = lengths[0]`, `alpha₁ = π/2`; joints 2
    and 3 parallel, with link lengths `a₂ = lengths[1]`, `a₃ = lengths[2]`. The tip frame T
    sits at the end of link 3 (plus optional `tool_p`/`tool_R`). With `lengths[2] = 0` the
    tip origin lies on joint 3's axis. Elbow singularity at `θ₃ ∈ {0, π}`, shoulder
    singularity when the tip is on the z axis.

    **Raises:**

    `ValueError` if `lengths` is not three values, or a concrete length is not finite and
    `>= 0` (a negative link would fold the finger back on itself; traced lengths are taken
    as given); otherwise as `DHFinger`.
    """
    if len(lengths) != 3:
        raise ValueError(f"`lengths` must hold 3 link lengths, got {len(lengths)}")
    l1, l2, l3 = (jnp.asarray(x, float) for x in lengths)
    for i, x in enumerate((l1, l2, l3)):
        check_nonnegative(f"lengths[{i}]", x)
    z = jnp.zeros(())
    return DHFinger(
        a=jnp.stack([z, l2, l3]),
        alpha=jnp.array([jnp.pi / 2, 0.0, 0.0]),
        d=jnp.stack([l1, z, z]),
        tool_p=tool_p,
        tool_R=tool_R,
        lower=lower,
        upper=upper,
    )


def planar_finger(lengths, *, tool_p=None, tool_R=None, lower=None, upper=None):
    """A planar finger: `len(lengths)` revolute joints about the palm z axis, links along x.

    **Raises:**

    `ValueError` if `lengths` is not of shape `(n,)`, or a concrete length is not finite and
    `>= 0` (traced lengths are taken as given); otherwise as `DHFinger`.
    """
    lengths = jnp.asarray(lengths, float)
    if lengths.ndim != 1:
        raise ValueError(f"`lengths` must have shape (n,), got {lengths.shape}")
    check_nonnegative("lengths", lengths)
    n = lengths.shape[0]
    return DHFinger(
        a=lengths,
        alpha=jnp.zeros(n),
        d=jnp.zeros(n),
        tool_p=tool_p,
        tool_R=tool_R,
        lower=lower,
        upper=upper,
    )
