"""Consistent starts: states and poses that satisfy the contact constraints, eqs. 23-24."""

from collections.abc import Callable

import jax
import jax.numpy as jnp

from .._core.rotations import so3_exp
from .._core.safe_math import normalize, safe_norm
from .._core.types import Array, ArrayLike, Float
from .eq30 import check_pose, errors, kinematics, n_joints_of, split_state
from .fingers import check_fk
from .surfaces import surface_frame

__all__ = ["place_object", "solve_contact"]


def align(a: Float[Array, "3"], b: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """A rotation taking unit vector `a` to unit vector `b` (finite also for `a = ±b`)."""
    v = jnp.cross(a, b)
    c = jnp.dot(a, b)
    s = safe_norm(v)
    # a = -b: rotate by π about any axis ⟂ a
    perp = jnp.where(jnp.abs(a[0]) < 0.9, jnp.array([1.0, 0.0, 0.0]), jnp.array([0.0, 1.0, 0.0]))
    perp = normalize(perp - jnp.dot(perp, a) * a)
    axis = jnp.where(s > 1e-12, v / jnp.where(s > 1e-12, s, 1.0), perp)
    return so3_exp(axis * jnp.arctan2(s, c))


def place_object(
    fk: Callable,
    tip: Callable,
    obj: Callable,
    theta: Float[ArrayLike, " n"],
    tip_uv: Float[ArrayLike, "2"],
    obj_uv: Float[ArrayLike, "2"],
    spin: Float[ArrayLike, ""] = 0.0,
) -> tuple[Float[Array, "3"], Float[Array, "3 3"]]:
    """Consistent start by placing the object: the pose that puts `obj(obj_uv)` on the fingertip.

    `B_r` turns the object's inward normal onto the fingertip normal, then by `spin` about it;
    `O_b` makes the contact points coincide, so that eqs. 23-24 hold exactly at the state
    `(theta, tip_uv, obj_uv)`.

    **Arguments:**

    - `fk`, `tip`, `obj`: finger and surfaces, as in `roll`.
    - `theta`: joint angles, shape `(n_joints,)`, rad.
    - `tip_uv`, `obj_uv`: the contact's surface parameters, shape `(2,)` each.
    - `spin`: rotation of the object about the contact normal, rad.

    **Returns:**

    The object pose `(O_b (3,), B_r (3, 3))`: use it as `motion(ts[0])`, e.g. through
    `SmoothMotion.through(pose, ...)`.

    **Raises:**

    `ValueError` if `fk` or a surface returns the wrong shapes.
    """
    theta = jnp.asarray(theta)
    o_t, t_r = check_fk(fk, theta)
    ft = surface_frame(tip, tip_uv)
    fb = surface_frame(obj, obj_uv)
    n_palm = t_r @ ft.n
    b_r = so3_exp(n_palm * spin) @ align(-fb.n, n_palm)
    o_b = o_t + t_r @ ft.c - b_r @ fb.c
    return o_b, b_r


def solve_contact(
    fk: Callable,
    tip: Callable,
    obj: Callable,
    pose: tuple,
    y_guess: Float[ArrayLike, " m"],
    *,
    iterations: int = 30,
    length_scale: float = 1.0,
    n_joints: int | None = None,
) -> tuple[Float[Array, " m"], Float[Array, ""]]:
    """Consistent start by Newton: the state nearest `y_guess` satisfying eqs. 23-24 at `pose`.

    Gauss-Newton on the six residuals of eqs. 23-24 (eq. 24 times `length_scale`) in all
    `n_joints + 4` unknowns, with minimum-norm least-squares steps (the solution set is a
    manifold: the contact may sit anywhere, so the step nearest the guess is taken). Runs a
    fixed number of `iterations` (jit and vmap friendly).

    **Arguments:**

    - `fk`, `tip`, `obj`: finger and surfaces, as in `roll`.
    - `pose`: the object pose `(O_b (3,), B_r (3, 3))`.
    - `y_guess`: the starting state `(θ, α, β, η, ξ)`, shape `(n_joints + 4,)`.
    - `iterations`: number of Gauss-Newton steps (static).
    - `length_scale`: weight of the eq.-24 residuals (a typical size of the bodies).
    - `n_joints`: number of joints, if `fk` has no `n_joints` attribute.

    **Returns:**

    `(y, residual)`: the state, shape `(n_joints + 4,)`, and the final residual norm (length).
    Check `residual` (or let `roll` flag `inconsistent_start`).

    **Raises:**

    `ValueError` if `pose` or `y_guess` has the wrong shape.
    """
    n = n_joints_of(fk, n_joints)
    o_b, b_r = check_pose(pose)
    y_guess = jnp.asarray(y_guess, dtype=float)
    split_state(y_guess, n)

    def g(y):
        e_c, e_n = errors(kinematics(fk, tip, obj, y, b_r, n), o_b)
        return jnp.concatenate([e_c, length_scale * e_n])

    def step(_, y):
        r = g(y)
        j = jax.jacfwd(g)(y)
        dy = jnp.linalg.lstsq(j, r, rcond=1e-10)[0]
        return y - dy

    y = jax.lax.fori_loop(0, iterations, step, y_guess)
    return y, safe_norm(g(y))
