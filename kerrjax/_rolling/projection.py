"""Projection back onto the contact manifold of eqs. 23-24 (`RollConstraints(project=...)`)."""

from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from .._core.linalg import lstsq
from .._core.safe_math import safe_norm
from .._core.types import Array, ArrayLike, Float
from .eq30 import errors, kinematics, tangent_basis

__all__ = ["ProjectedSolver", "project"]


def project(
    fk: Callable,
    tip: Callable,
    obj: Callable,
    pose: tuple[Array, Array],
    y: Float[Array, " m"],
    n: int,
    length_scale: Float[ArrayLike, ""],
    iterations: int,
) -> Float[Array, " m"]:
    """Move `y` back onto the contact manifold of eqs. 23-24 at the pose `(O_b, B_r)`.

    Gauss-Newton with minimum-norm steps in all `n + 4` unknowns on five independent
    residuals: eq. 23 (3) and the two components of eq. 24 in the tip's tangent plane (its
    normal component is second order). A step that is not finite or not small (a singular
    Jacobian) is not taken."""
    o_b, b_r = (jnp.asarray(x) for x in pose)

    def residual(k, basis):
        e_c, e_n = errors(k, o_b)
        return jnp.concatenate([e_c, length_scale * (basis.T @ e_n)])

    def g(y, basis):
        return residual(kinematics(fk, tip, obj, y, b_r, n), basis)

    for _ in range(iterations):
        k = kinematics(fk, tip, obj, y, b_r, n)  # once: the basis and the residual
        basis = jax.lax.stop_gradient(tangent_basis(k.n_t))
        dy = lstsq(jax.jacfwd(g)(y, basis), residual(k, basis))
        ok = jnp.all(jnp.isfinite(dy)) & (safe_norm(dy) <= 1e-3 * (1.0 + safe_norm(y)))
        y = jnp.where(ok, y - dy, y)
    return y


class ProjectedSolver(diffrax.AbstractAdaptiveSolver, diffrax.AbstractWrappedSolver):
    """A diffrax solver whose every step ends with `project`.

    The wrapped step is always told `made_jump=True`, so that first-same-as-last solvers
    (Dopri8) re-evaluate the vector field at the projected state instead of reusing the
    derivative at the unprojected one. Error estimates and dense output are the wrapped
    solver's (for the step before projection)."""

    solver: diffrax.AbstractSolver  # pyright: ignore[reportIncompatibleVariableOverride]
    n: int = eqx.field(static=True)
    length_scale: float = eqx.field(static=True)
    iterations: int = eqx.field(static=True)
    direction: Array  # +1 or -1: step times are diffrax's normalized ones, direction × t

    # (diffrax declares these as class variables; a wrapper must read them from its solver)
    @property
    def term_structure(self):  # pyright: ignore[reportIncompatibleVariableOverride]
        return self.solver.term_structure

    @property
    def interpolation_cls(self):  # pyright: ignore[reportIncompatibleMethodOverride]
        return self.solver.interpolation_cls

    @property
    def term_compatible_contr_kwargs(self):  # pyright: ignore[reportIncompatibleVariableOverride]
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
        pose = motion(self.direction * t1)
        y1 = project(fk, tip, obj, pose, y1, self.n, self.length_scale, self.iterations)
        return y1, y_error, dense_info, solver_state, result

    def func(self, terms, t0, y0, args):
        return self.solver.func(terms, t0, y0, args)
