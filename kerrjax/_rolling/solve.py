"""Rolling-contact finger kinematics: the contact core (eqs. 27, 29), eq. 30 and :func:`roll`.

Notation (paper section 2, palm frame P): the fingertip frame T has origin ``O_t`` and rotation
``T_r`` (from ``fk(theta)``); the object frame B has origin ``O_b`` and rotation ``B_r`` (from
``motion(t)``). The fingertip surface ``ᵀc(α, β)`` is written in T, the object surface ``ᴮc(η, ξ)``
in B. The state is ``θ′ = (θ, α, β, η, ξ)`` of length ``n_joints + 4``.

Equation 30 (its text is missing from the extraction; reconstructed from eqs. 22, 27 and 29, which
it stacks) reads ``M θ̇′ = R V_b`` with ``V_b = (Ȯ_b, ω_b)`` and, writing ``c_t = T_r ᵀc``,
``c_b = B_r ᴮc``, ``n_t = T_r ᵀn``, ``n_b = B_r ᴮn`` (``ᴮn`` the object's *inward* normal)::

        ⎡ J_p − c_t⊗ J_o      0            0        ⎤        ⎡ I   −c_b⊗ ⎤
    M = ⎢      0          T_r J_Tc    −B_r J_Bc     ⎥,   R = ⎢ 0     0   ⎥
        ⎣  −n_t⊗ J_o      T_r J_Tn    −B_r J_Bn     ⎦        ⎣ 0   −n_b⊗ ⎦

(rows: eq. 22, eq. 27, eq. 29; 9 × (n+4) and 9 × 6). Two of the nine rows are identically
dependent (the normal components of eqs. 27 and 29), so for a 3-joint finger the 9 × 7 system is
consistent with a unique solution.
"""

from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._core.linalg import lstsq, sigma_min, sigma_min_estimate, singular_values
from .._core.results import RESULTS, raise_if
from .._core.rotations import skew, so3_exp, vee_rate
from .._core.safe_math import normalize, safe_norm
from .._core.types import Array, ArrayLike, Float
from .._core.validation import check_shape
from .fingers import check_fk, finger_jacobians
from .surfaces import chart_quality, surface_frame

__all__ = [
    "RollResults",
    "RollSolution",
    "Eq30",
    "SmoothMotion",
    "contact_rates",
    "contact_residuals",
    "eq30",
    "place_object",
    "solve_contact",
]


class RollResults(RESULTS):
    """Result codes of `roll`, `roll_batch` and `solve_contact`, extending `kerrjax.RESULTS`
    (`successful`, `nonfinite`, `max_steps_reached`).

    `RollResults[sol.result]` is the human-readable message of a result.
    """

    inconsistent_start = (
        "The initial state violates the contact constraints (eq. 23 contact points coincide, "
        "eq. 24 normals aligned): see `start_residual`. Build a consistent start with "
        "`kerrjax.place_object` or `kerrjax.solve_contact`."
    )
    singular = (
        "The finger/contact became singular: the smallest singular value of the (row-scaled) "
        "eq. 30 matrix M fell below `singular_tol` (e.g. the finger's elbow singularity)."
    )
    chart_pole = (
        "A contact point reached a chart pole of its surface parametrization (the tangent "
        "Jacobian lost rank, e.g. a sphere's latitude ±π/2): re-parametrize the surface."
    )
    joint_limit = "A finger joint reached its joint limit (`fk.lower`/`fk.upper`)."
    left_domain = "A surface parameter left the surface's parameter domain (`surface.domain`)."
    solver_failed = (
        "The differential equation solver failed (e.g. the step size fell below 1e-11 of the "
        "span of `ts`)."
    )


# ----------------------------------------------------------------------------------------------
# pieces
# ----------------------------------------------------------------------------------------------


_RANK = 7  # rank of a regular eq.-30 M: 3 (eq. 22) + 4 (eqs. 27/29, two rows dependent)


def _sigma_rank(a, sweeps=8):
    """The singularity measure of the eq.-30 matrix ``a`` (9 × (n+4)): its ``min(n+4, 7)``-th
    singular value, i.e. the smallest one that is not zero by construction. A redundant finger
    (n > 3) has an (n − 3)-dimensional self-motion, so M has n − 3 structurally zero singular
    values that are not singularities; for n ≤ 3 this is the smallest singular value."""
    n = a.shape[1]
    if n <= _RANK:
        return sigma_min(a, sweeps)
    return jnp.sort(singular_values(a, sweeps))[n - _RANK]


def _singularity_estimate(a):
    """Per-step singularity margin of :func:`roll`: the cheap estimate below for n ≤ 3 joints;
    for redundant fingers (whose MᵀM is singular by construction) the Jacobi value of
    :func:`_sigma_rank`."""
    return sigma_min_estimate(a) if a.shape[1] <= _RANK else _sigma_rank(a)


_DTMIN = 1e-11  # smallest step, relative to the span of `ts` (see `roll`)


def _pose_twist(motion, t):
    """Object pose ``(O_b, B_r)`` and twist ``(Ȯ_b, ω_b)`` at time ``t`` (velocity by jvp in t)."""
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


def _split(y, n):
    y = jnp.asarray(y)
    if y.shape != (n + 4,):
        raise ValueError(
            f"the state `y` must have shape ({n + 4},) = (n_joints + 4,): (θ, α, β, η, ξ); "
            f"got {y.shape}"
        )
    return y[:n], y[n : n + 2], y[n + 2 : n + 4]


class _Kin(eqx.Module):
    o_t: Array
    t_r: Array
    b_r: Array
    j_p: Array
    j_o: Array
    tip: object
    obj: object
    c_t: Array  # palm-frame vectors (contact point relative to body origin; normals)
    c_b: Array
    n_t: Array
    n_b: Array


def _kinematics(fk, tip, obj, y, o_b, b_r, n):
    theta, ut, ub = _split(y, n)
    o_t, t_r, j_p, j_o = finger_jacobians(fk, theta)
    ft = surface_frame(tip, ut)
    fb = surface_frame(obj, ub)
    # the paper's object normal is the inward one
    fb = eqx.tree_at(lambda f: (f.n, f.J_n), fb, (-fb.n, -fb.J_n))
    return _Kin(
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


def _errors(k, o_b):
    e_c = k.o_t + k.c_t - o_b - k.c_b  # eq. 23
    e_n = k.n_t - k.n_b  # eq. 24
    return e_c, e_n


def _assemble(k, b_r, n, length_scale):
    """M (9 × (n+4)) and R (9 × 6) of eq. 30, eq.-29 rows multiplied by ``length_scale``."""
    z32 = jnp.zeros((3, 2))
    m22 = jnp.concatenate([k.j_p - skew(k.c_t) @ k.j_o, z32, z32], axis=1)
    m27 = jnp.concatenate([jnp.zeros((3, n)), k.t_r @ k.tip.J_c, -b_r @ k.obj.J_c], axis=1)
    m29 = jnp.concatenate([-skew(k.n_t) @ k.j_o, k.t_r @ k.tip.J_n, -b_r @ k.obj.J_n], axis=1)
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


def _tangent_basis(n):
    # an orthonormal basis of the contact plane ⟂ n (the solution does not depend on the choice)
    i = jnp.argmin(jnp.abs(n))
    e1 = normalize(jnp.cross(n, jnp.eye(3, dtype=n.dtype)[i]))
    return jnp.stack([e1, jnp.cross(n, e1)], axis=1)


def _surface_blocks(k, b_r):
    return (k.t_r @ k.tip.J_c, b_r @ k.obj.J_c, k.t_r @ k.tip.J_n, b_r @ k.obj.J_n)


def _solve(k, b_r, do_b, w_b, e_c, e_n, gain, method="qr"):
    """Block solve of eq. 30: θ̇ from the eq.-22 rows, then the surface rates from 27 and 29.

    ``method="qr"``: QR least squares of the 3 × n eq.-22 block and of the 6 × 4 eq.-27/29 block.
    ``method="direct"``: the same solution of the consistent system by exact small solves -- the
    3 × 3 eq.-22 block by its adjugate (3-joint fingers; QR otherwise) and eqs. 27/29 projected
    on the contact plane (their two independent rows each), eliminated through 2 × 2 inverses.
    """
    a22 = k.j_p - skew(k.c_t) @ k.j_o
    rhs22 = do_b - jnp.cross(k.c_b, w_b) - gain * e_c
    n = a22.shape[1]
    thetadot = _solve3(a22, rhs22) if (method == "direct" and n == 3) else lstsq(a22, rhs22)
    tc, bc, tn, bn = _surface_blocks(k, b_r)
    w_t = k.j_o @ thetadot
    g = jnp.cross(k.n_t, w_t) - jnp.cross(k.n_b, w_b) - gain * e_n
    if method == "qr":
        s = jnp.concatenate(
            [jnp.concatenate([tc, -bc], axis=1), jnp.concatenate([tn, -bn], axis=1)], axis=0
        )
        udot = lstsq(s, jnp.concatenate([jnp.zeros(3), g]))
    elif method == "direct":
        e = _tangent_basis(k.n_t)
        a, b, c, d = e.T @ tc, e.T @ bc, e.T @ tn, e.T @ bn
        b_inv_a = _inv2(b) @ a  # eq. 27: obj rates = B⁻¹ A tip rates
        ut = _inv2(c - d @ b_inv_a) @ (e.T @ g)  # eq. 29
        udot = jnp.concatenate([ut, b_inv_a @ ut])
    else:
        raise ValueError(f"`linear_solve` must be 'qr' or 'direct', got {method!r}")
    return jnp.concatenate([thetadot, udot])


class Eq30(eqx.Module):
    """Eq. 30 at one state: the assembled system, its solution and diagnostics.

    Attributes:
        M: shape ``(9, n+4)``; rows eq. 22, 27, 29 (the last three multiplied by
            ``length_scale``, see :func:`eq30`).
        R: shape ``(9, 6)``, same row scaling.
        V_b: object twist ``(Ȯ_b, ω_b)``, shape ``(6,)`` (length/s, rad/s).
        rates: ``θ̇′ = (θ̇, α̇, β̇, η̇, ξ̇)``, shape ``(n+4,)``.
        residual: ``‖M θ̇′ − R V_b‖`` (length/s), ~1e-15 on a consistent state.
        sigma_min: smallest singular value of M (the singularity measure of :func:`roll`); for a
            redundant finger (n > 3) the 7th, as M then has n − 3 structurally zero ones (the
            finger's self-motion, not a singularity).
        contact_error: eq. 23 residual ``O_t + T_r ᵀc − O_b − B_r ᴮc``, shape ``(3,)``.
        normal_error: eq. 24 residual ``T_r ᵀn − B_r ᴮn``, shape ``(3,)``.
    """

    M: Float[Array, "9 m"]
    R: Float[Array, "9 6"]
    V_b: Float[Array, "6"]
    rates: Float[Array, " m"]
    residual: Float[Array, ""]
    sigma_min: Float[Array, ""]
    contact_error: Float[Array, "3"]
    normal_error: Float[Array, "3"]


def _project(fk, tip, obj, o_b, b_r, y, n, length_scale, iterations):
    """Move ``y`` back onto the contact manifold of eqs. 23-24 at the pose ``(o_b, b_r)``.

    Gauss-Newton with minimum-norm steps in all ``n + 4`` unknowns on five independent
    residuals: eq. 23 (3) and the two components of eq. 24 in the tip's tangent plane (its
    normal component is second order). A step that is not finite or not small (a singular
    Jacobian) is not taken."""
    o_b, b_r = jnp.asarray(o_b), jnp.asarray(b_r)

    def residual(k, basis):
        e_c, e_n = _errors(k, o_b)
        return jnp.concatenate([e_c, length_scale * (basis.T @ e_n)])

    def g(y, basis):
        return residual(_kinematics(fk, tip, obj, y, o_b, b_r, n), basis)

    for _ in range(iterations):
        k = _kinematics(fk, tip, obj, y, o_b, b_r, n)  # once: the basis and the residual
        basis = jax.lax.stop_gradient(_tangent_basis(k.n_t))
        dy = lstsq(jax.jacfwd(g)(y, basis), residual(k, basis))
        ok = jnp.all(jnp.isfinite(dy)) & (safe_norm(dy) <= 1e-3 * (1.0 + safe_norm(y)))
        y = jnp.where(ok, y - dy, y)
    return y


class _ProjectedSolver(diffrax.AbstractAdaptiveSolver, diffrax.AbstractWrappedSolver):
    """A diffrax solver whose every step ends with :func:`_project` (``roll(project=...)``).

    The wrapped step is always told ``made_jump=True``, so that first-same-as-last solvers
    (Dopri8) re-evaluate the vector field at the projected state instead of reusing the
    derivative at the unprojected one. Error estimates and dense output are the wrapped
    solver's (for the step before projection)."""

    solver: diffrax.AbstractSolver
    n: int = eqx.field(static=True)
    length_scale: float = eqx.field(static=True)
    iterations: int = eqx.field(static=True)
    direction: Array  # +1 or -1: step times are diffrax's normalized ones, direction × t

    @property
    def term_structure(self):
        return self.solver.term_structure

    @property
    def interpolation_cls(self):  # pyright: ignore
        return self.solver.interpolation_cls

    @property
    def term_compatible_contr_kwargs(self):
        return self.solver.term_compatible_contr_kwargs

    def order(self, terms):
        return self.solver.order(terms)

    def strong_order(self, terms):
        return self.solver.strong_order(terms)

    def error_order(self, terms):
        return self.solver.error_order(terms)

    def init(self, terms, t0, t1, y0, args):
        return self.solver.init(terms, t0, t1, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        y1, y_error, dense_info, solver_state, result = self.solver.step(
            terms, t0, t1, y0, args, solver_state, True
        )
        fk, tip, obj, motion = args
        o_b, b_r = motion(self.direction * t1)
        y1 = _project(fk, tip, obj, o_b, b_r, y1, self.n, self.length_scale, self.iterations)
        return y1, y_error, dense_info, solver_state, result

    def func(self, terms, t0, y0, args):
        return self.solver.func(terms, t0, y0, args)


def _initial_step(field, t0, y0, args, direction, rtol, atol, error_order):
    """First step size by the Hairer-Norsett-Wanner heuristic (Solving ODEs I, II.4): the
    estimate that ``diffrax.PIDController`` means to make for ``dt0=None``.

    diffrax 0.7 wraps the terms (``WrapTerm``) before the controller sees them, so its own check
    for an ``ODETerm`` fails and every solve started at ``dt = 0.01`` whatever the problem
    (measured: all 64 benchmark trajectories), then spent a step or two growing out of it. Two
    field evaluations; no gradient (the step sequence is not differentiated); falls back to
    0.01 when the start is non-finite."""
    scale = atol + jnp.abs(y0) * rtol

    def rms(x):
        return jnp.sqrt(jnp.mean(x * x))

    f0 = field(t0, y0, args)
    d0, d1 = rms(y0 / scale), rms(f0 / scale)
    tiny = (d0 < 1e-5) | (d1 < 1e-5)
    h0 = jnp.where(tiny, 1e-6, 0.01 * d0 / jnp.where(tiny, 1.0, d1))
    f1 = field(t0 + direction * h0, y0 + direction * h0 * f0, args)
    d2 = rms((f1 - f0) / scale) / h0
    md = jnp.maximum(d1, d2)
    flat = md <= 1e-15
    h1 = jnp.where(
        flat, jnp.maximum(1e-6, 1e-3 * h0), (0.01 / jnp.where(flat, 1.0, md)) ** (1.0 / error_order)
    )
    h = jax.lax.stop_gradient(jnp.minimum(100.0 * h0, h1))
    return jnp.where(jnp.isfinite(h) & (h > 0), h, 0.01)


def _n_joints(fk, n_joints):
    if n_joints is not None:
        return int(n_joints)
    n = getattr(fk, "n_joints", None)
    if n is None:
        raise ValueError("pass `n_joints=` for a finger `fk` without an `n_joints` attribute")
    return int(n)


def _check_pose(pose):
    """``pose = (O_b (3,), B_r (3, 3))`` as arrays, or a ValueError naming ``pose``."""
    if not (isinstance(pose, tuple | list) and len(pose) == 2):
        raise ValueError("`pose` must be a pair (O_b of shape (3,), B_r of shape (3, 3))")
    o_b, b_r = (jnp.asarray(x) for x in pose)
    if o_b.shape != (3,) or b_r.shape != (3, 3):
        raise ValueError(f"`pose` must be (O_b (3,), B_r (3, 3)), got {o_b.shape}, {b_r.shape}")
    return o_b, b_r


def eq30(
    fk: Callable,
    tip: Callable,
    obj: Callable,
    y: Float[ArrayLike, " m"],
    pose: tuple,
    twist: Float[ArrayLike, "6"],
    *,
    length_scale: float = 1.0,
    stabilize: float = 0.0,
    n_joints: int | None = None,
    linear_solve: str = "qr",
) -> Eq30:
    """Assemble and solve eq. 30, ``M θ̇′ = R V_b``, at one state.

    Arguments:
        fk: finger, ``fk(theta) -> (O_t (3,), T_r (3, 3))`` in the palm frame.
        tip: fingertip surface ``ᵀc(α, β) -> (3,)`` in T, outward-oriented.
        obj: object surface ``ᴮc(η, ξ) -> (3,)`` in B, outward-oriented (its normal is negated
            to the paper's inward ``ᴮn``).
        y: state ``(θ, α, β, η, ξ)``, shape ``(n_joints + 4,)``.
        pose: object pose ``(O_b (3,), B_r (3, 3))``.
        twist: ``V_b = (Ȯ_b, ω_b)``, shape ``(6,)`` (length/s, rad/s).
        length_scale: the eq.-29 rows (normal directions, 1/s) are multiplied by this length so
            all nine rows are in length/s; it affects ``residual`` and ``sigma_min`` only, not the
            solution of a consistent system. Use a typical size of the bodies.
        stabilize: drift-correction gain ``k`` (1/s), see :func:`roll`; 0 is the paper's system.
        n_joints: number of joints, if ``fk`` has no ``n_joints`` attribute.
        linear_solve: ``"qr"`` (default; QR least squares of the blocks) or ``"direct"`` (the
            same solution by exact 3 × 3 / 2 × 2 solves on the contact plane).

    Returns:
        An :class:`Eq30`. The solve exploits the block structure: the eq.-22 rows contain only
        θ̇, so ``θ̇`` is their least-squares (QR) solution -- the *minimum-norm joint rates* for a
        finger with more than three joints -- and ``(α̇, β̇, η̇, ξ̇)`` is the QR least-squares
        solution of the 6 × 4 eq.-27/29 rows. For a 3-joint finger on a consistent state this is
        the unique solution ``lstsq(M, R V_b)`` (tested). Never forms ``(MᵀM)⁻¹Mᵀ``.
        Near a singularity (``sigma_min`` → 0) the rates blow up: see :func:`roll`'s events.
    """
    n = _n_joints(fk, n_joints)
    o_b, b_r = _check_pose(pose)
    twist = jnp.asarray(twist)
    if twist.shape != (6,):
        raise ValueError(f"`twist` must have shape (6,) = (Ȯ_b, ω_b), got {twist.shape}")
    k = _kinematics(fk, tip, obj, y, o_b, b_r, n)
    e_c, e_n = _errors(k, o_b)
    rates = _solve(k, b_r, twist[:3], twist[3:], e_c, e_n, stabilize, linear_solve)
    m, r = _assemble(k, b_r, n, length_scale)
    res = safe_norm(m @ rates - r @ twist)
    smin = _sigma_rank(m)
    return Eq30(
        M=m,
        R=r,
        V_b=twist,
        rates=rates,
        residual=res,
        sigma_min=smin,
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
):
    """The contact core: surface-parameter rates of two rolling bodies (eqs. 27 and 29).

    For two bodies in contact whose motions are both prescribed (and roll without slipping,
    eq. 22), return how the contact point moves over each surface. ``tip`` plays the fingertip
    (its outward normal) and ``obj`` the object (whose outward normal is negated to the paper's
    inward ``ᴮn``); the two normals must be aligned (eq. 24).

    Arguments:
        tip, obj: surfaces ``c(u) -> (3,)`` in their body frames, outward-oriented.
        tip_uv, obj_uv: current parameters ``(α, β)`` and ``(η, ξ)``, shape ``(2,)`` each.
        tip_rotation, obj_rotation: body rotations ``T_r``, ``B_r`` (3, 3) in the common frame.
        tip_omega, obj_omega: angular velocities ``ω_t``, ``ω_b`` (3,), rad/s. Only the relative
            angular velocity enters; the translational velocities are fixed by no-slip.

    Returns:
        ``(tip_uv_dot, obj_uv_dot)``, shape ``(2,)`` each: the QR least-squares solution of
        ``T_r J_Tc u̇_t − B_r J_Bc u̇_b = 0`` (eq. 27) and ``T_r J_Tn u̇_t − B_r J_Bn u̇_b =
        n_t × ω_t − n_b × ω_b`` (eq. 29). Singular when the relative curvature is degenerate
        (e.g. two equal spheres touching from inside) or at a chart pole.
    """
    ft = surface_frame(tip, tip_uv)
    fb = surface_frame(obj, obj_uv)
    t_r, b_r = jnp.asarray(tip_rotation), jnp.asarray(obj_rotation)
    tip_omega, obj_omega = jnp.asarray(tip_omega), jnp.asarray(obj_omega)
    for name, x, shape in (
        ("tip_rotation", t_r, (3, 3)),
        ("obj_rotation", b_r, (3, 3)),
        ("tip_omega", tip_omega, (3,)),
        ("obj_omega", obj_omega, (3,)),
    ):
        check_shape(name, x, shape)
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


def contact_residuals(fk: Callable, tip: Callable, obj: Callable, y, pose, *, n_joints=None):
    """Residuals of eq. 23 (points coincide, shape ``(3,)``, length) and eq. 24 (normals, ``(3,)``).

    Arguments as in :func:`eq30`. Returns ``(contact_error, normal_error)``.
    """
    n = _n_joints(fk, n_joints)
    o_b, b_r = _check_pose(pose)
    k = _kinematics(fk, tip, obj, y, o_b, b_r, n)
    return _errors(k, o_b)


def _align(a, b):
    """A rotation taking unit vector ``a`` to unit vector ``b`` (finite also for a = ±b)."""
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
):
    """Consistent start by placing the object: the pose that puts ``obj(obj_uv)`` on the fingertip.

    Returns the object pose ``(O_b (3,), B_r (3, 3))`` for which eqs. 23-24 hold exactly at the
    state ``(theta, tip_uv, obj_uv)``: ``B_r`` turns the object's inward normal onto the fingertip
    normal, then by ``spin`` (rad) about it; ``O_b`` makes the contact points coincide. Use it as
    ``motion(ts[0])``, e.g. ``SmoothMotion(p0=O_b, R0=B_r, ...)``.
    """
    theta = jnp.asarray(theta)
    o_t, t_r = check_fk(fk, theta)
    ft = surface_frame(tip, tip_uv)
    fb = surface_frame(obj, obj_uv)
    n_palm = t_r @ ft.n
    b_r = so3_exp(n_palm * spin) @ _align(-fb.n, n_palm)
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
):
    """Consistent start by Newton: the state nearest ``y_guess`` satisfying eqs. 23-24 at ``pose``.

    Gauss-Newton on the six residuals of eqs. 23-24 (eq. 24 times ``length_scale``) in all
    ``n_joints + 4`` unknowns, with minimum-norm least-squares steps (the solution set is a
    manifold: the contact may sit anywhere, so the step nearest the guess is taken). Runs a fixed
    number of ``iterations`` (jit/vmap friendly).

    Returns:
        ``(y, residual)``: the state, shape ``(n_joints + 4,)``, and the final residual norm (length
        units). Check ``residual`` (or let :func:`roll` flag ``inconsistent_start``).
    """
    n = _n_joints(fk, n_joints)
    o_b, b_r = _check_pose(pose)
    y_guess = jnp.asarray(y_guess, dtype=float)
    _split(y_guess, n)

    def g(y):
        k = _kinematics(fk, tip, obj, y, o_b, b_r, n)
        e_c, e_n = _errors(k, o_b)
        return jnp.concatenate([e_c, length_scale * e_n])

    def step(_, y):
        r = g(y)
        j = jax.jacfwd(g)(y)
        dy = jnp.linalg.lstsq(j, r, rcond=1e-10)[0]
        return y - dy

    y = jax.lax.fori_loop(0, iterations, step, y_guess)
    return y, safe_norm(g(y))


class SmoothMotion(eqx.Module):
    """A smooth object motion ``motion(t) -> (O_b, B_r)``: drift plus sums of sines.

    ``O_b(t) = p0 + v t + Σ_k A_k sin(f_k t + φ_k)`` and ``B_r(t) = exp(w(t)⊗) R0`` with
    ``w(t) = w0 + s t + Σ_k B_k sin(g_k t + ψ_k)`` (``s`` a constant spin vector). Build one
    through a given start pose with :meth:`through`; :meth:`reversed` gives the motion
    ``t ↦ motion(T − t)`` exactly (same class, so no recompilation).

    Attributes:
        p0, v: (3,) length, length/s. lin_amp (K, 3) length, lin_freq (K,) rad/s, lin_phase (K,).
        R0: (3, 3). w0, spin: (3,) rad, rad/s. ang_amp (K, 3) rad, ang_freq (K,), ang_phase (K,).
    """

    p0: Float[Array, "3"]
    v: Float[Array, "3"]
    lin_amp: Float[Array, "K 3"]
    lin_freq: Float[Array, " K"]
    lin_phase: Float[Array, " K"]
    R0: Float[Array, "3 3"]
    w0: Float[Array, "3"]
    spin: Float[Array, "3"]
    ang_amp: Float[Array, "K 3"]
    ang_freq: Float[Array, " K"]
    ang_phase: Float[Array, " K"]

    def __call__(self, t):
        lin = jnp.sin(self.lin_freq * t + self.lin_phase)
        ang = jnp.sin(self.ang_freq * t + self.ang_phase)
        w = self.w0 + self.spin * t + ang @ self.ang_amp
        return self.p0 + self.v * t + lin @ self.lin_amp, so3_exp(w) @ self.R0

    @classmethod
    def through(
        cls,
        pose,
        *,
        v=None,
        lin_amp=None,
        lin_freq=None,
        lin_phase=None,
        spin=None,
        ang_amp=None,
        ang_freq=None,
        ang_phase=None,
    ) -> "SmoothMotion":
        """The motion with the given terms whose pose at ``t = 0`` is ``pose = (O_b, B_r)``."""
        o, r = (jnp.asarray(x, float) for x in pose)
        z3 = jnp.zeros(3)
        lin_amp = jnp.zeros((1, 3)) if lin_amp is None else jnp.asarray(lin_amp, float)
        k = lin_amp.shape[0]
        lin_freq = jnp.zeros(k) if lin_freq is None else jnp.asarray(lin_freq, float)
        lin_phase = jnp.zeros(k) if lin_phase is None else jnp.asarray(lin_phase, float)
        ang_amp = jnp.zeros((k, 3)) if ang_amp is None else jnp.asarray(ang_amp, float)
        ang_freq = jnp.zeros(k) if ang_freq is None else jnp.asarray(ang_freq, float)
        ang_phase = jnp.zeros(k) if ang_phase is None else jnp.asarray(ang_phase, float)
        w0 = z3
        p0 = o - jnp.sin(lin_phase) @ lin_amp
        r0 = so3_exp(jnp.sin(ang_phase) @ ang_amp).T @ r
        return cls(
            p0=p0,
            v=z3 if v is None else jnp.asarray(v, float),
            lin_amp=lin_amp,
            lin_freq=lin_freq,
            lin_phase=lin_phase,
            R0=r0,
            w0=w0,
            spin=z3 if spin is None else jnp.asarray(spin, float),
            ang_amp=ang_amp,
            ang_freq=ang_freq,
            ang_phase=ang_phase,
        )

    def reversed(self, T) -> "SmoothMotion":
        """The motion ``t ↦ self(T − t)``: drives ``−V_b(T − t)`` (same class and shapes)."""
        return SmoothMotion(
            p0=self.p0 + self.v * T,
            v=-self.v,
            lin_amp=self.lin_amp,
            lin_freq=-self.lin_freq,
            lin_phase=self.lin_freq * T + self.lin_phase,
            R0=self.R0,
            w0=self.w0 + self.spin * T,
            spin=-self.spin,
            ang_amp=self.ang_amp,
            ang_freq=-self.ang_freq,
            ang_phase=self.ang_freq * T + self.ang_phase,
        )


# ----------------------------------------------------------------------------------------------
# roll
# ----------------------------------------------------------------------------------------------


class RollSolution(eqx.Module):
    """Solution of :func:`roll`.

    Attributes:
        ts: saved times, shape ``(T,)``.
        theta: joint angles at ``ts``, shape ``(T, n_joints)``, radians.
        tip_uv: fingertip surface parameters ``(α, β)`` at ``ts``, shape ``(T, 2)``.
        obj_uv: object surface parameters ``(η, ξ)`` at ``ts``, shape ``(T, 2)``.
        contact_residual: ``‖eq. 23 residual‖`` at ``ts`` (length), shape ``(T,)``.
        normal_residual: ``‖eq. 24 residual‖`` at ``ts`` (dimensionless), shape ``(T,)``.
        eq30_residual: ``‖M θ̇′ − R V_b‖`` at ``ts`` (length/s), shape ``(T,)``.
        sigma_min: smallest singular value of the row-scaled M at ``ts`` (the 7th for fingers
            with more than 3 joints, see :class:`Eq30`), shape ``(T,)``.
        t_final: time the solve stopped (``ts[-1]``, or the event time), shape ``()``.
        y_final: state at ``t_final``, shape ``(n_joints + 4,)``.
        start_residual: max of the scaled eq. 23/24 residuals at ``ts[0]``.
        result: a :class:`RollResults`.
        stats: diffrax statistics (``num_steps``, ``num_accepted_steps``, ...).

    Entries at saved times after an event are ``inf`` (diffrax's convention).
    """

    ts: Float[Array, " T"]
    theta: Float[Array, "T n"]
    tip_uv: Float[Array, "T 2"]
    obj_uv: Float[Array, "T 2"]
    contact_residual: Float[Array, " T"]
    normal_residual: Float[Array, " T"]
    eq30_residual: Float[Array, " T"]
    sigma_min: Float[Array, " T"]
    t_final: Float[Array, ""]
    y_final: Float[Array, " m"]
    start_residual: Float[Array, ""]
    result: RollResults
    stats: dict


def _domain_margin(surface, u):
    dom = getattr(surface, "domain", None)
    if dom is None:
        return jnp.asarray(jnp.inf)
    lo, hi = dom
    big = 1e30
    below = jnp.where(jnp.isfinite(lo), u - lo, big)
    above = jnp.where(jnp.isfinite(hi), hi - u, big)
    return jnp.min(jnp.minimum(below, above))


def _pole_margin(k):
    """Signed chart quality of the two surfaces, the smaller of the two.

    ``(σ_min/σ_max)²`` of each body's ``J_c``, signed by ``∂₁c × ∂₂c`` against the *other* body's
    (continuous) contact normal. It crosses zero -- so an event fires -- even when one step
    carries the contact straight over a pole, where the unsigned quality would dip to zero and
    recover between two step ends.
    """
    cross_t = k.t_r @ jnp.cross(k.tip.J_c[:, 0], k.tip.J_c[:, 1])
    cross_b = k.b_r @ jnp.cross(k.obj.J_c[:, 0], k.obj.J_c[:, 1])  # outward-oriented
    sign_t = jnp.where(jnp.dot(cross_t, k.n_b) >= 0, 1.0, -1.0)
    sign_b = jnp.where(jnp.dot(cross_b, -k.n_t) >= 0, 1.0, -1.0)
    return jnp.minimum(sign_t * chart_quality(k.tip.J_c), sign_b * chart_quality(k.obj.J_c))


def _joint_margin(fk, theta):
    lo = getattr(fk, "lower", None)
    hi = getattr(fk, "upper", None)
    big = 1e30
    m = jnp.asarray(big)
    if lo is not None:
        lo = jnp.asarray(lo)
        m = jnp.minimum(m, jnp.min(jnp.where(jnp.isfinite(lo), theta - lo, big)))
    if hi is not None:
        hi = jnp.asarray(hi)
        m = jnp.minimum(m, jnp.min(jnp.where(jnp.isfinite(hi), hi - theta, big)))
    return m


def _check_surface(surface, name):
    try:
        out = jax.eval_shape(surface, jax.ShapeDtypeStruct((2,), float))
    except Exception as err:  # noqa: BLE001 -- re-raised with context
        raise ValueError(f"`{name}` must be a surface c(u) with u of shape (2,): {err}") from err
    if getattr(out, "shape", None) != (3,):
        raise ValueError(
            f"`{name}` must return a point of shape (3,) for u of shape (2,), "
            f"got {getattr(out, 'shape', type(out))}"
        )


def _check_ts(ts):
    """Save times as a float array of shape (T,), T >= 2; when concrete, finite and strictly
    monotonic (else a ValueError naming ``ts``)."""
    ts = jnp.asarray(ts, dtype=float)
    if ts.ndim != 1 or ts.shape[0] < 2:
        raise ValueError(f"`ts` must have shape (T,) with T >= 2, got {ts.shape}")
    if not isinstance(ts, jax.core.Tracer):
        ts_np = np.asarray(ts)
        dts = np.diff(ts_np)
        if not (np.all(np.isfinite(ts_np)) and (np.all(dts > 0) or np.all(dts < 0))):
            raise ValueError(f"`ts` must be finite and strictly monotonic, got {ts_np}")
    return ts


class _Solve:
    """One configured solve of eq. 30 (the options of :func:`roll`), shared by :func:`_roll`
    (``diffrax.diffeqsolve``) and :func:`kerrjax.roll_batch` (its own step loop): the vector
    field, the event margins, the step-size controller, the first step, and the diagnostics and
    result codes computed from a finished integration (:meth:`finish`).

    Plain Python holding static options, callables and the direction of ``ts``; the values
    (``args = (fk, tip, obj, motion)``, ``y0``) are passed to the methods, so one instance
    serves a batch that shares ``ts``."""

    def __init__(
        self,
        fk,
        tip,
        obj,
        y0,
        ts,
        *,
        rtol,
        atol,
        solver,
        stabilize,
        project,
        length_scale,
        singular_tol,
        pole_tol,
        events,
        dt0,
        dtmax,
        n_joints,
        root_finder,
        linear_solve,
    ):
        self.n = n = _n_joints(fk, n_joints)
        _split(y0, n)
        # diffrax integrates in normalized time direction × t (increasing): event conditions
        # and solver steps see that time
        self.direction = jnp.where(ts[-1] >= ts[0], 1.0, -1.0)
        _check_surface(tip, "tip")
        _check_surface(obj, "obj")
        solver = diffrax.Dopri8() if solver is None else solver
        if int(project) < 0:
            raise ValueError(f"`project` must be a number of iterations >= 0, got {project}")
        if project:
            solver = _ProjectedSolver(solver, n, float(length_scale), int(project), self.direction)
        self.solver, self.project = solver, int(project)
        self.rtol, self.atol, self.dt0, self.dtmax = rtol, atol, dt0, dtmax
        self.stabilize, self.length_scale, self.linear_solve = stabilize, length_scale, linear_solve
        self.singular_tol, self.pole_tol = singular_tol, pole_tol
        self.events, self.root_finder = events, root_finder

    def field(self, t, y, args):
        fk, tip, obj, motion = args
        o_b, b_r, do_b, w_b = _pose_twist(motion, t)
        k = _kinematics(fk, tip, obj, y, o_b, b_r, self.n)
        e_c, e_n = _errors(k, o_b)
        return _solve(k, b_r, do_b, w_b, e_c, e_n, self.stabilize, self.linear_solve)

    def margins(self, t, y, args):
        """All event margins from one kinematics evaluation (each crosses zero at its event),
        in the order of ``_MARGINS``."""
        fk, tip, obj, motion = args
        y = _finite_or_zero(y)
        o_b, b_r = motion(t)
        k = _kinematics(fk, tip, obj, y, jnp.asarray(o_b), jnp.asarray(b_r), self.n)
        theta, ut, ub = _split(y, self.n)
        sigma = _singularity_estimate(_assemble(k, k.b_r, self.n, self.length_scale)[0])
        return jnp.stack(
            [
                sigma - self.singular_tol,
                _pole_margin(k) - self.pole_tol,
                _joint_margin(fk, theta),
                jnp.minimum(_domain_margin(tip, ut), _domain_margin(obj, ub)),
            ]
        )

    def margin_condition(self, t, y, args, **kw):
        """The margin event's condition at diffrax's normalized time ``t`` (``direction ×``
        the true time, negated for a backward solve): the smallest margin at the true time."""
        return jnp.min(self.margins(self.direction * t, y, args))

    @staticmethod
    def nonfinite_condition(t, y, args, **kw):
        """The non-finite event's condition: the state is not finite."""
        return jnp.logical_not(jnp.all(jnp.isfinite(y)))

    def event(self):
        """The diffrax event (``None`` without events), with the two conditions above (diffrax
        calls them by keyword, with its normalized time)."""
        if not self.events:
            return None
        return diffrax.Event(
            {"margin": self.margin_condition, "nonfinite": self.nonfinite_condition},
            root_finder=self.root_finder,
            direction={"margin": False, "nonfinite": None},
        )

    def controller(self, ts):
        # dtmin: a vector field that turns non-finite ahead (e.g. the object motion) makes the
        # controller reject and shrink forever; stop at a tiny step instead (and probe in
        # `finish`).
        span = jnp.abs(ts[-1] - ts[0])
        return diffrax.PIDController(
            rtol=self.rtol,
            atol=self.atol,
            dtmax=self.dtmax,
            dtmin=_DTMIN * span,
            force_dtmin=False,
        )

    def first_step(self, ts, y0, args):
        """The signed first step: ``dt0`` if given, else the Hairer-Wanner estimate."""
        error_order = self.solver.error_order(diffrax.ODETerm(self.field))
        if self.dt0 is not None:  # (its magnitude: the sign is the direction of ts)
            return self.direction * jnp.abs(self.dt0)
        if error_order is None:
            return None
        direction = self.direction
        h = _initial_step(self.field, ts[0], y0, args, direction, self.rtol, self.atol, error_order)
        h = jnp.minimum(h, jnp.abs(ts[-1] - ts[0]))
        if self.dtmax is not None:
            h = jnp.minimum(h, self.dtmax)
        return direction * h

    def finish(self, args, y0, ts, ys, t_final, y_final, result, event_mask, stats, start_tol):
        """The :class:`RollSolution` of a finished integration: ``ys`` (T, m) the states saved at
        ``ts`` (``inf`` rows after a stop), ``(t_final, y_final)`` where it stopped, ``result``
        a ``diffrax.RESULTS`` item, ``event_mask`` diffrax's ``{"margin", "nonfinite"}`` flags
        (``None`` without events)."""
        n, fk, motion = self.n, args[0], args[3]
        span = jnp.abs(ts[-1] - ts[0])
        if self.project:
            # Saved times between step ends are dense-output values of unprojected steps, off
            # the manifold by an interpolation error rather than one step's drift: project them
            # with one more iteration (rows past an early stop are inf and are left alone).
            def proj(t, y):
                o_b, b_r = motion(t)
                ok = jnp.all(jnp.isfinite(y))
                yp = _project(
                    fk,
                    args[1],
                    args[2],
                    o_b,
                    b_r,
                    jnp.where(ok, y, 0.0),
                    n,
                    self.length_scale,
                    self.project + 1,
                )
                return jnp.where(ok, yp, y)

            ys = jax.vmap(proj)(ts, ys)

        # diagnostics at the saved times, in one batched evaluation; row 0, the first saved
        # time, is evaluated at the start state y0 itself (the start check). The final state
        # needs only its event margins (which event stopped the solve), not the SVD and
        # residuals of a saved row.
        valid = jnp.all(jnp.isfinite(ys), axis=1)
        all_y = jnp.concatenate([y0[None], jnp.where(valid[1:, None], ys[1:], y0)])

        def diag(t, y):
            o_b, b_r, do_b, w_b = _pose_twist(motion, t)
            k = _kinematics(fk, args[1], args[2], y, o_b, b_r, n)
            e_c, e_n = _errors(k, o_b)
            rates = _solve(k, b_r, do_b, w_b, e_c, e_n, self.stabilize, self.linear_solve)
            m, r = _assemble(k, b_r, n, self.length_scale)
            v = jnp.concatenate([do_b, w_b])
            return safe_norm(e_c), safe_norm(e_n), safe_norm(m @ rates - r @ v), _sigma_rank(m)

        ec, en, r30, smin = jax.vmap(diag)(ts, all_y)
        # the event margins at the start and at the final state
        mg_start, mg_final = jax.lax.stop_gradient(
            jax.vmap(self.margins, in_axes=(0, 0, None))(
                jnp.stack([ts[0], t_final]), jnp.stack([y0, y_final]), args
            )
        )
        start_res = jnp.maximum(ec[0] / self.length_scale, en[0])

        out = RollResults.successful
        out = RollResults.where(
            result == diffrax.RESULTS.successful, out, RollResults.solver_failed
        )
        out = RollResults.where(
            result == diffrax.RESULTS.max_steps_reached, RollResults.max_steps_reached, out
        )

        # The step size collapsed: if the vector field is non-finite just past t_final (a
        # motion that turns NaN/inf mid-run), say so; otherwise it stays `solver_failed`.
        # Evaluated only then: a while loop that runs at most once, because under vmap a `cond`
        # becomes a select that evaluates the probe for every element, while a batched loop
        # runs only if some element needs it (and costs nothing otherwise).
        def field_nonfinite_ahead(carry):
            t_end, y_end = jax.lax.stop_gradient((t_final, _finite_or_zero(y_final)))
            probe_t = t_end + self.direction * span * jnp.logspace(-10, -2, 9)
            ok = jax.vmap(lambda t: jnp.all(jnp.isfinite(self.field(t, y_end, args))))(probe_t)
            return jnp.zeros((), bool), ~jnp.all(ok)

        dt_min = result == diffrax.RESULTS.dt_min_reached
        _, ahead = jax.lax.while_loop(
            lambda c: c[0], field_nonfinite_ahead, (dt_min, jnp.zeros((), bool))
        )
        out = RollResults.where(dt_min & ahead, RollResults.nonfinite, out)
        if self.events:
            occurred = result == diffrax.RESULTS.event_occurred
            # Which margin stopped the solve: among those crossed at the final state, the most
            # specific cause wins (a chart pole also makes M singular, so `singular` comes
            # last).
            rel = (mg_final / (jnp.abs(mg_start) + 1e-300))[jnp.array(_PRIORITY)]
            crossed = rel <= 1e-6  # (a root-found event sits at ~0, a step-end one below 0)
            which = jnp.where(jnp.any(crossed), jnp.argmax(crossed), jnp.argmin(rel))
            for rank, i in enumerate(_PRIORITY):
                hit = occurred & event_mask["margin"] & (which == rank)
                out = RollResults.where(hit, getattr(RollResults, _MARGINS[i]), out)
            out = RollResults.where(occurred & event_mask["nonfinite"], RollResults.nonfinite, out)
            # conditions already violated at the start never "cross" zero: check them
            for i in reversed(_PRIORITY):
                out = RollResults.where(mg_start[i] <= 0, getattr(RollResults, _MARGINS[i]), out)
        out = RollResults.where(
            jnp.all(jnp.isfinite(y_final)) | (out != RollResults.successful),
            out,
            RollResults.nonfinite,
        )
        out = RollResults.where(~(start_res <= start_tol), RollResults.inconsistent_start, out)
        out = RollResults.where(jnp.isfinite(start_res), out, RollResults.nonfinite)

        inf = jnp.inf
        ec, en, r30, smin = (jnp.where(valid, x, inf) for x in (ec, en, r30, smin))
        return RollSolution(
            ts=ts,
            theta=ys[:, :n],
            tip_uv=ys[:, n : n + 2],
            obj_uv=ys[:, n + 2 :],
            contact_residual=ec,
            normal_residual=en,
            eq30_residual=r30,
            sigma_min=smin,
            t_final=t_final,
            y_final=y_final,
            start_residual=start_res,
            result=out,
            stats=stats,
        )


_MARGINS = ("singular", "chart_pole", "joint_limit", "left_domain")
_PRIORITY = (1, 3, 2, 0)  # chart_pole, left_domain, joint_limit, singular


def _finite_or_zero(y):
    return jnp.where(jnp.isfinite(y), y, 0.0)


def _roll(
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
) -> RollSolution:
    """The unbatched implementation of :func:`kerrjax.roll` (same arguments; see its docstring).

    ``jax.vmap`` of this function is the plain lockstep batch; ``kerrjax.roll`` adds the
    compacting batching rule around it."""
    ts = _check_ts(ts)
    y0 = jnp.asarray(y0, dtype=float)
    p = _Solve(
        fk,
        tip,
        obj,
        y0,
        ts,
        rtol=rtol,
        atol=atol,
        solver=solver,
        stabilize=stabilize,
        project=project,
        length_scale=length_scale,
        singular_tol=singular_tol,
        pole_tol=pole_tol,
        events=events,
        dt0=dt0,
        dtmax=dtmax,
        n_joints=n_joints,
        root_finder=root_finder,
        linear_solve=linear_solve,
    )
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
        max_steps=max_steps,
        throw=False,
    )
    out = p.finish(
        args,
        y0,
        ts,
        sol.ys[0],
        sol.ts[1][-1],
        sol.ys[1][-1],
        sol.result,
        sol.event_mask,
        sol.stats,
        start_tol,
    )
    if throw:
        out = eqx.tree_at(
            lambda s: s.y_final,
            out,
            raise_if(out.result, out.y_final, out.result != RollResults.successful),
        )
    return out
