"""Eq. 30 at one state: the kinematics of finger, fingertip and object, the assembled system
`M θ̇′ = R V_b` and its block solve; the contact core (eqs. 27, 29) and residuals (eqs. 23, 24).

Notation (paper section 2, palm frame P): the fingertip frame T has origin `O_t` and rotation
`T_r` (from `fk(theta)`); the object frame B has origin `O_b` and rotation `B_r` (from
`motion(t)`). The fingertip surface `ᵀc(α, β)` is written in T, the object surface `ᴮc(η, ξ)` in
B. The state is `θ′ = (θ, α, β, η, ξ)` of length `n_joints + 4`.

Equation 30 (built from eqs. 22, 27 and 29, which it stacks; the extraction displaces the
printed equation into section 3, and it agrees term by term) reads `M θ̇′ = R V_b` with
`V_b = (Ȯ_b, ω_b)` and, writing `c_t = T_r ᵀc`, `c_b = B_r ᴮc`, `n_t = T_r ᵀn`,
`n_b = B_r ᴮn` (`ᴮn` the object's *inward* normal):

```
        ⎡ J_p − c_t⊗ J_o      0            0        ⎤        ⎡ I   −c_b⊗ ⎤
    M = ⎢      0          T_r J_Tc    −B_r J_Bc     ⎥,   R = ⎢ 0     0   ⎥
        ⎣  −n_t⊗ J_o      T_r J_Tn    −B_r J_Bn     ⎦        ⎣ 0   −n_b⊗ ⎦
```

(rows: eq. 22, eq. 27, eq. 29; 9 × (n+4) and 9 × 6). Two of the nine rows are identically
dependent (the normal components of eqs. 27 and 29), so for a 3-joint finger the 9 × 7 system is
consistent with a unique solution.
"""

from collections.abc import Callable
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp

from .._core.linalg import lstsq, sigma_min, sigma_min_estimate, singular_values
from .._core.rotations import skew, vee_rate
from .._core.safe_math import normalize, safe_norm
from .._core.types import Array, ArrayLike, Float
from .._core.validation import check_shape
from .fingers import finger_jacobians
from .surfaces import SurfaceFrame, surface_frame

__all__ = ["Eq30", "contact_rates", "contact_residuals", "eq30"]

LinearSolve = Literal["qr", "direct"]

_RANK = 7  # rank of a regular eq.-30 M: 3 (eq. 22) + 4 (eqs. 27/29, two rows dependent)


def sigma_rank(a: Float[Array, "9 m"], sweeps: int = 8) -> Float[Array, ""]:
    """The singularity measure of the eq.-30 matrix `a` (9 × (n+4)): its `min(n+4, 7)`-th
    singular value, the smallest one that is not zero by construction. A redundant finger
    (n > 3) has an (n − 3)-dimensional self-motion, so M has n − 3 structurally zero singular
    values that are not singularities; for n ≤ 3 this is the smallest singular value."""
    n = a.shape[1]
    if n <= _RANK:
        return sigma_min(a, sweeps)
    return jnp.sort(singular_values(a, sweeps))[n - _RANK]


def singularity_estimate(a: Float[Array, "9 m"]) -> Float[Array, ""]:
    """The per-step singularity margin of `roll`'s event: `sigma_min_estimate` (an upper bound
    on σ_min, sharp near a singularity) for n ≤ 3 joints; for redundant fingers (whose MᵀM is
    singular by construction) the Jacobi value of `sigma_rank`."""
    return sigma_min_estimate(a) if a.shape[1] <= _RANK else sigma_rank(a)


def pose_twist(motion: Callable, t: Float[ArrayLike, ""]) -> tuple[Array, Array, Array, Array]:
    """Object pose `(O_b, B_r)` and twist `(Ȯ_b, ω_b)` at time `t` (velocity by jvp in `t`)."""
    t = jnp.asarray(t, dtype=float)

    def f(tt):
        o, r = motion(tt)
        o, r = jnp.asarray(o), jnp.asarray(r)
        if o.shape != (3,) or r.shape != (3, 3):
            raise ValueError(
                f"`motion(t)` must return (O_b (3,), B_r (3, 3)), got shapes {o.shape}, {r.shape}"
            )
        return o, r

    (o, r), (do, dr) = jax.jvp(f, (t,), (jnp.ones_like(t),))
    return o, r, do, vee_rate(dr, r)


def split_state(y: Float[ArrayLike, " m"], n: int) -> tuple[Array, Array, Array]:
    """`(θ, (α, β), (η, ξ))` of a state of shape `(n + 4,)`, or a `ValueError` naming `y`."""
    y = jnp.asarray(y)
    if y.shape != (n + 4,):
        raise ValueError(
            f"the state `y` must have shape ({n + 4},) = (n_joints + 4,): (θ, α, β, η, ξ); "
            f"got {y.shape}"
        )
    return y[:n], y[n : n + 2], y[n + 2 : n + 4]


def n_joints_of(fk: Callable, n_joints: int | None) -> int:
    """The number of joints: `n_joints` if given, else `fk.n_joints`."""
    if n_joints is not None:
        return int(n_joints)
    n = getattr(fk, "n_joints", None)
    if n is None:
        raise ValueError(
            "`n_joints` must be given for a finger `fk` without an `n_joints` attribute"
        )
    return int(n)


def check_pose(pose: tuple) -> tuple[Array, Array]:
    """`pose = (O_b (3,), B_r (3, 3))` as arrays, or a `ValueError` naming `pose`."""
    if not (isinstance(pose, tuple | list) and len(pose) == 2):
        raise ValueError(
            f"`pose` must be a pair (O_b of shape (3,), B_r of shape (3, 3)), got {pose!r}"
        )
    o_b, b_r = (jnp.asarray(x) for x in pose)
    if o_b.shape != (3,) or b_r.shape != (3, 3):
        raise ValueError(f"`pose` must be (O_b (3,), B_r (3, 3)), got {o_b.shape}, {b_r.shape}")
    return o_b, b_r


class Kinematics(eqx.Module):
    """Finger, fingertip and object at one state, in the palm frame (`c_*`: contact point
    relative to the body's origin; `n_*`: normals, the object's inward)."""

    o_t: Float[Array, "3"]
    t_r: Float[Array, "3 3"]
    b_r: Float[Array, "3 3"]
    j_p: Float[Array, "3 n"]
    j_o: Float[Array, "3 n"]
    tip: SurfaceFrame
    obj: SurfaceFrame
    c_t: Float[Array, "3"]
    c_b: Float[Array, "3"]
    n_t: Float[Array, "3"]
    n_b: Float[Array, "3"]


def kinematics(
    fk: Callable,
    tip: Callable,
    obj: Callable,
    y: Float[ArrayLike, " m"],
    b_r: Float[Array, "3 3"],
    n: int,
) -> Kinematics:
    """The `Kinematics` of state `y` with the object at rotation `b_r`."""
    theta, ut, ub = split_state(y, n)
    o_t, t_r, j_p, j_o = finger_jacobians(fk, theta)
    ft = surface_frame(tip, ut)
    fb = surface_frame(obj, ub)
    # the paper's object normal is the inward one
    fb = eqx.tree_at(lambda f: (f.n, f.J_n), fb, (-fb.n, -fb.J_n))
    return Kinematics(
        o_t=o_t,
        t_r=t_r,
        b_r=b_r,
        j_p=j_p,
        j_o=j_o,
        tip=ft,
        obj=fb,
        c_t=t_r @ ft.c,
        c_b=b_r @ fb.c,
        n_t=t_r @ ft.n,
        n_b=b_r @ fb.n,
    )


def errors(k: Kinematics, o_b: Float[Array, "3"]) -> tuple[Array, Array]:
    """The residuals of eq. 23 (contact points coincide) and eq. 24 (normals aligned)."""
    e_c = k.o_t + k.c_t - o_b - k.c_b  # eq. 23
    e_n = k.n_t - k.n_b  # eq. 24
    return e_c, e_n


def assemble(k: Kinematics, n: int, length_scale: Float[ArrayLike, ""]) -> tuple[Array, Array]:
    """M (9 × (n+4)) and R (9 × 6) of eq. 30, eq.-29 rows multiplied by `length_scale`."""
    z32 = jnp.zeros((3, 2))
    tc, bc, tn, bn = _surface_blocks(k)
    m22 = jnp.concatenate([k.j_p - skew(k.c_t) @ k.j_o, z32, z32], axis=1)
    m27 = jnp.concatenate([jnp.zeros((3, n)), tc, -bc], axis=1)
    m29 = jnp.concatenate([-skew(k.n_t) @ k.j_o, tn, -bn], axis=1)
    eye, z33 = jnp.eye(3), jnp.zeros((3, 3))
    r22 = jnp.concatenate([eye, -skew(k.c_b)], axis=1)
    r27 = jnp.concatenate([z33, z33], axis=1)
    r29 = jnp.concatenate([z33, -skew(k.n_b)], axis=1)
    m = jnp.concatenate([m22, m27, length_scale * m29], axis=0)
    r = jnp.concatenate([r22, r27, length_scale * r29], axis=0)
    return m, r


def _solve3(a, b):
    # exact 3 × 3 solve by the adjugate (Cramer); elementwise, so it fuses well under vmap
    c0, c1, c2 = a[:, 0], a[:, 1], a[:, 2]
    adj = jnp.stack([jnp.cross(c1, c2), jnp.cross(c2, c0), jnp.cross(c0, c1)])
    det = jnp.dot(c0, adj[0])
    det = jnp.where(det == 0, jnp.finfo(a.dtype).tiny, det)
    return adj @ b / det


def _inv2(m):
    det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    det = jnp.where(det == 0, jnp.finfo(m.dtype).tiny, det)
    return jnp.array([[m[1, 1], -m[0, 1]], [-m[1, 0], m[0, 0]]]) / det


def tangent_basis(n: Float[Array, "3"]) -> Float[Array, "3 2"]:
    """An orthonormal basis of the contact plane ⟂ `n` (solutions do not depend on the choice)."""
    i = jnp.argmin(jnp.abs(n))
    e1 = normalize(jnp.cross(n, jnp.eye(3, dtype=n.dtype)[i]))
    return jnp.stack([e1, jnp.cross(n, e1)], axis=1)


def _surface_blocks(k):
    return (k.t_r @ k.tip.J_c, k.b_r @ k.obj.J_c, k.t_r @ k.tip.J_n, k.b_r @ k.obj.J_n)


def check_linear_solve(method: str) -> None:
    """A `ValueError` naming `linear_solve` unless `method` is `"qr"` or `"direct"`."""
    if method not in ("qr", "direct"):
        raise ValueError(f"`linear_solve` must be 'qr' or 'direct', got {method!r}")


def solve_rates(
    k: Kinematics,
    do_b: Float[Array, "3"],
    w_b: Float[Array, "3"],
    e_c: Float[Array, "3"],
    e_n: Float[Array, "3"],
    gain: Float[ArrayLike, ""],
    method: str = "qr",
) -> Float[Array, " m"]:
    """Block solve of eq. 30: θ̇ from the eq.-22 rows, then the surface rates from 27 and 29.

    `method="qr"`: QR least squares of the 3 × n eq.-22 block and of the 6 × 4 eq.-27/29 block.
    `method="direct"`: the same solution of the consistent system by exact small solves -- the
    3 × 3 eq.-22 block by its adjugate (3-joint fingers; QR otherwise) and eqs. 27/29 projected
    on the contact plane (their two independent rows each), eliminated through 2 × 2 inverses.
    `gain` multiplies the residuals `e_c`, `e_n` subtracted from the right-hand sides (drift
    stabilization; 0 is the paper's system).
    """
    check_linear_solve(method)
    a22 = k.j_p - skew(k.c_t) @ k.j_o
    rhs22 = do_b - jnp.cross(k.c_b, w_b) - gain * e_c
    n = a22.shape[1]
    thetadot = _solve3(a22, rhs22) if (method == "direct" and n == 3) else lstsq(a22, rhs22)
    tc, bc, tn, bn = _surface_blocks(k)
    w_t = k.j_o @ thetadot
    g = jnp.cross(k.n_t, w_t) - jnp.cross(k.n_b, w_b) - gain * e_n
    if method == "qr":
        s = jnp.concatenate(
            [jnp.concatenate([tc, -bc], axis=1), jnp.concatenate([tn, -bn], axis=1)], axis=0
        )
        udot = lstsq(s, jnp.concatenate([jnp.zeros(3), g]))
    else:
        e = tangent_basis(k.n_t)
        a, b, c, d = e.T @ tc, e.T @ bc, e.T @ tn, e.T @ bn
        b_inv_a = _inv2(b) @ a  # eq. 27: obj rates = B⁻¹ A tip rates
        ut = _inv2(c - d @ b_inv_a) @ (e.T @ g)  # eq. 29
        udot = jnp.concatenate([ut, b_inv_a @ ut])
    return jnp.concatenate([thetadot, udot])


class Eq30(eqx.Module):
    """Eq. 30 at one state: the assembled system, its solution and diagnostics.

    **Fields:**

    - `M`: shape `(9, n+4)`; rows eq. 22, 27, 29 (the last three multiplied by `length_scale`,
      see `eq30`).
    - `R`: shape `(9, 6)`, same row scaling.
    - `V_b`: object twist `(Ȯ_b, ω_b)`, shape `(6,)` (length/s, rad/s).
    - `rates`: `θ̇′ = (θ̇, α̇, β̇, η̇, ξ̇)`, shape `(n+4,)`.
    - `residual`: `‖M θ̇′ − R V_b‖` (length/s), ~1e-15 on a consistent state.
    - `sigma_min`: smallest singular value of M (the singularity measure of `roll`); for a
      redundant finger (n > 3) the 7th, as M then has n − 3 structurally zero ones (the
      finger's self-motion, not a singularity).
    - `contact_error`: eq. 23 residual `O_t + T_r ᵀc − O_b − B_r ᴮc`, shape `(3,)`.
    - `normal_error`: eq. 24 residual `T_r ᵀn − B_r ᴮn`, shape `(3,)`.
    """

    M: Float[Array, "9 m"]
    R: Float[Array, "9 6"]
    V_b: Float[Array, "6"]
    rates: Float[Array, " m"]
    residual: Float[Array, ""]
    sigma_min: Float[Array, ""]
    contact_error: Float[Array, "3"]
    normal_error: Float[Array, "3"]


def eq30(
    fk: Callable,
    tip: Callable,
    obj: Callable,
    y: Float[ArrayLike, " m"],
    pose: tuple,
    twist: Float[ArrayLike, "6"],
    *,
    length_scale: Float[ArrayLike, ""] = 1.0,
    stabilize: Float[ArrayLike, ""] = 0.0,
    n_joints: int | None = None,
    linear_solve: LinearSolve = "qr",
) -> Eq30:
    """Assemble and solve eq. 30, `M θ̇′ = R V_b`, at one state.

    The solve exploits the block structure: the eq.-22 rows contain only θ̇, so `θ̇` is their
    least-squares (QR) solution -- the *minimum-norm joint rates* for a finger with more than
    three joints -- and `(α̇, β̇, η̇, ξ̇)` is the QR least-squares solution of the 6 × 4
    eq.-27/29 rows. For a 3-joint finger on a consistent state this is the unique solution
    `lstsq(M, R V_b)`. Never forms `(MᵀM)⁻¹Mᵀ`. Near a singularity (`sigma_min` → 0) the rates
    blow up: see `roll`'s events.

    **Arguments:**

    - `fk`: finger, `fk(theta) -> (O_t (3,), T_r (3, 3))` in the palm frame.
    - `tip`: fingertip surface `ᵀc(α, β) -> (3,)` in T, outward-oriented.
    - `obj`: object surface `ᴮc(η, ξ) -> (3,)` in B, outward-oriented (its normal is negated
      to the paper's inward `ᴮn`).
    - `y`: state `(θ, α, β, η, ξ)`, shape `(n_joints + 4,)`.
    - `pose`: object pose `(O_b (3,), B_r (3, 3))`.
    - `twist`: `V_b = (Ȯ_b, ω_b)`, shape `(6,)` (length/s, rad/s).
    - `length_scale`: the eq.-29 rows (normal directions, 1/s) are multiplied by this length so
      all nine rows are in length/s; it affects `residual` and `sigma_min` only, not the
      solution of a consistent system. Use a typical size of the bodies.
    - `stabilize`: drift-correction gain `k` (1/s), see `RollConstraints`; 0 is the paper's
      system.
    - `n_joints`: number of joints, if `fk` has no `n_joints` attribute.
    - `linear_solve`: `"qr"` (QR least squares of the blocks) or `"direct"` (the same solution
      by exact 3 × 3 / 2 × 2 solves on the contact plane).

    **Returns:**

    An `Eq30`.

    **Raises:**

    `ValueError` if `y`, `pose` or `twist` has the wrong shape, or `linear_solve` is unknown.
    """
    n = n_joints_of(fk, n_joints)
    o_b, b_r = check_pose(pose)
    twist = check_shape("twist", twist, (6,))
    k = kinematics(fk, tip, obj, y, b_r, n)
    e_c, e_n = errors(k, o_b)
    rates = solve_rates(k, twist[:3], twist[3:], e_c, e_n, stabilize, linear_solve)
    m, r = assemble(k, n, length_scale)
    return Eq30(
        M=m,
        R=r,
        V_b=twist,
        rates=rates,
        residual=safe_norm(m @ rates - r @ twist),
        sigma_min=sigma_rank(m),
        contact_error=e_c,
        normal_error=e_n,
    )


def contact_rates(
    tip: Callable,
    obj: Callable,
    tip_uv: Float[ArrayLike, "2"],
    obj_uv: Float[ArrayLike, "2"],
    tip_rotation: Float[ArrayLike, "3 3"],
    tip_omega: Float[ArrayLike, "3"],
    obj_rotation: Float[ArrayLike, "3 3"],
    obj_omega: Float[ArrayLike, "3"],
) -> tuple[Float[Array, "2"], Float[Array, "2"]]:
    """The contact core: surface-parameter rates of two rolling bodies (eqs. 27 and 29).

    For two bodies in contact whose motions are both prescribed (and roll without slipping,
    eq. 22), how the contact point moves over each surface. `tip` plays the fingertip (its
    outward normal) and `obj` the object (whose outward normal is negated to the paper's inward
    `ᴮn`); the two normals must be aligned (eq. 24).

    **Arguments:**

    - `tip`, `obj`: surfaces `c(u) -> (3,)` in their body frames, outward-oriented.
    - `tip_uv`, `obj_uv`: current parameters `(α, β)` and `(η, ξ)`, shape `(2,)` each.
    - `tip_rotation`, `obj_rotation`: body rotations `T_r`, `B_r`, shape `(3, 3)`, in the
      common frame.
    - `tip_omega`, `obj_omega`: angular velocities `ω_t`, `ω_b`, shape `(3,)`, rad/s. Only the
      relative angular velocity enters; the translational velocities are fixed by no-slip.

    **Returns:**

    `(tip_uv_dot, obj_uv_dot)`, shape `(2,)` each: the QR least-squares solution of
    `T_r J_Tc u̇_t − B_r J_Bc u̇_b = 0` (eq. 27) and `T_r J_Tn u̇_t − B_r J_Bn u̇_b =
    n_t × ω_t − n_b × ω_b` (eq. 29). Singular when the relative curvature is degenerate (e.g.
    two equal spheres touching from inside) or at a chart pole.

    **Raises:**

    `ValueError` if an argument has the wrong shape.
    """
    ft = surface_frame(tip, tip_uv)
    fb = surface_frame(obj, obj_uv)
    t_r = check_shape("tip_rotation", tip_rotation, (3, 3))
    b_r = check_shape("obj_rotation", obj_rotation, (3, 3))
    tip_omega = check_shape("tip_omega", tip_omega, (3,))
    obj_omega = check_shape("obj_omega", obj_omega, (3,))
    s = jnp.concatenate(
        [
            jnp.concatenate([t_r @ ft.J_c, -b_r @ fb.J_c], axis=1),
            jnp.concatenate([t_r @ ft.J_n, b_r @ fb.J_n], axis=1),
        ],
        axis=0,
    )
    rhs = jnp.concatenate(
        [jnp.zeros(3), jnp.cross(t_r @ ft.n, tip_omega) + jnp.cross(b_r @ fb.n, obj_omega)]
    )
    udot = lstsq(s, rhs)
    return udot[:2], udot[2:]


def contact_residuals(
    fk: Callable,
    tip: Callable,
    obj: Callable,
    y: Float[ArrayLike, " m"],
    pose: tuple,
    *,
    n_joints: int | None = None,
) -> tuple[Float[Array, "3"], Float[Array, "3"]]:
    """Residuals of eq. 23 (the contact points coincide) and eq. 24 (the normals are aligned).

    **Arguments:**

    As in `eq30`.

    **Returns:**

    `(contact_error, normal_error)`: shape `(3,)` each, length and dimensionless.

    **Raises:**

    `ValueError` if `y` or `pose` has the wrong shape.
    """
    n = n_joints_of(fk, n_joints)
    o_b, b_r = check_pose(pose)
    return errors(kinematics(fk, tip, obj, y, b_r, n), o_b)
