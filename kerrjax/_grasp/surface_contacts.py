"""Contacts on an object's surface: positions and contact frames from surface parameters.

A surface is any callable `c(u) -> (3,)` of two parameters (the section-2 surfaces,
`kerrjax.Sphere`, `kerrjax.Ellipsoid`, ..., or a user's function), oriented so that
`∂₁c × ∂₂c` points out of the solid (every built-in is; `kerrjax.flipped` reverses a surface).
The contact frame is built from the chart's own tangents, so it is as smooth in `u` as the chart
is: there is no reference axis to switch, unlike `kerrjax.contact_frame`.
"""

from collections.abc import Callable

import jax
import jax.numpy as jnp

from .._core.safe_math import normalize
from .._core.types import Array, ArrayLike, Float
from .._core.validation import as_float, check_rotation, check_shape

__all__ = ["surface_contacts"]


def _one_contact(surface: Callable, u: Array) -> tuple[Array, Array]:
    c = jnp.asarray(surface(u))
    if c.shape != (3,):
        raise ValueError(f"`surface(u)` must return a point of shape (3,), got shape {c.shape}")
    J = jax.jacfwd(lambda v: jnp.asarray(surface(v)))(u)  # (3, 2): ∂₁c, ∂₂c
    n = -normalize(jnp.cross(J[:, 0], J[:, 1]))  # inward normal
    tx = normalize(J[:, 0])
    ty = jnp.cross(n, tx)
    return c, jnp.stack([tx, ty, n], axis=1)


def surface_contacts(
    surface: Callable,
    uv: Float[ArrayLike, "k 2"],
    pose: tuple[Float[ArrayLike, "3 3"], Float[ArrayLike, "3"]] | None = None,
) -> tuple[Float[Array, "k 3"], Float[Array, "k 3 3"]]:
    """Contact points and frames at surface parameters `uv`, in `grasp_matrix`'s convention.

    Contact i sits at `c(uv_i)`. Its frame has columns `(t_x, t_y, n)`: `n` the inward unit
    normal `-(∂₁c × ∂₂c)/|∂₁c × ∂₂c|`, `t_x = ∂₁c/|∂₁c|` (the first parameter's tangent, which is
    orthogonal to n by construction) and `t_y = n × t_x`; a right-handed rotation. Because the
    frame comes from the chart, it is smooth in `uv` wherever the chart is regular; at a chart
    pole (a sphere's latitude ±π/2) it degenerates (keep designs inside the domain, as
    `kerrjax.design_grasp` does).

    **Arguments:**

    - `surface`: the object surface `c(u) -> (3,)`, in the object frame, oriented so that
      `∂₁c × ∂₂c` points out of the solid (for `kerrjax.flipped(s)`, the inside of a shell, `n`
      then points into the shell's wall, away from the cavity).
    - `uv`: the contacts' surface parameters, shape `(k, 2)`.
    - `pose`: optionally the object pose `(R (3, 3), p (3,))`: points become `R c + p` and frames
      `R (t_x, t_y, n)`, so that wrenches are taken about the frame the pose maps into (the
      palm's origin). Default: the object frame, moments about its origin.

    **Returns:**

    `(positions, frames)`, shapes `(k, 3)` (length units) and `(k, 3, 3)`, ready for
    `kerrjax.grasp_matrix`. Derivatives in `uv` and in the pose come from autodiff.

    **Raises:**

    `ValueError` if `uv` is not `(k, 2)` with k ≥ 1, the surface does not return a `(3,)` point,
    or the pose has the wrong shapes (or, when concrete, `R` is not a rotation to 1e-6).
    """
    uv = check_shape("uv", as_float(uv), (None, 2))
    if uv.shape[0] == 0:
        raise ValueError("`uv` must hold at least one contact, got shape (0, 2)")
    positions, frames = jax.vmap(lambda u: _one_contact(surface, u))(uv)
    if pose is not None:
        if not isinstance(pose, (tuple, list)) or len(pose) != 2:
            raise ValueError(f"`pose` must be a pair (R (3, 3), p (3,)), got {type(pose).__name__}")
        R = check_rotation("pose[0] (R)", pose[0])
        p = check_shape("pose[1] (p)", as_float(pose[1]), (3,))
        positions = positions @ R.T + p
        frames = jnp.einsum("ij,kjl->kil", R, frames)
    return positions, frames
