"""The paper's Fig. 2 example, reconstructed (section 1).

What the text gives: W (6 × 8, two soft fingers), F = (0, 1, 1, 0, 0, 0), N and C_p. What it
omits (figure and hand Jacobian), reconstructed here and documented in the README:

* Contact geometry, read off W column by column: contact 1 at `(0, -1, 0)` with inward normal
  `+e_y` and frame `(t_x, t_y, n) = (e_z, e_x, e_y)`; contact 2 at `(0, 1, 0)` with normal
  `-e_y` and frame `(e_x, e_z, -e_y)`; moments about the center of mass at the origin.
  `kerrjax.grasp_matrix` of this geometry reproduces the paper's W entry for entry.
* The hand (our choice, consistent with "fingers constrained to move in the plane of the
  paper"): two planar 2R fingers in the y–z plane, all joint axes `+e_x`. Finger 1 has joints
  at `(0, -2, -1)` and `(0, -1.5, -0.5)`, finger 2 the mirror image `(0, 2, -1)`,
  `(0, 1.5, -0.5)`; the fingertips touch the object at the contacts. Joint torques come from
  the in-plane force components only; the soft-finger torsion (about ±e_y) and the
  out-of-plane friction component are carried by the finger structure, not by joints.
* N: the paper's basis `((c_1n + c_2n)/√2, (c_1t + c_2t)/√2)` so that λ1 is the squeeze and
  λ2 the common torsion, as in its Fig. 3.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._core.types import Array
from .grasp_matrix import (
    friction_constraints,
    grasp_matrix,
    hand_jacobian,
    stack_constraints,
    torque_constraints,
)

__all__ = ["PaperExample", "paper_example"]


class PaperExample(eqx.Module):
    """Everything needed to rerun the paper's Fig. 2/3 example (see the module docstring).

    **Fields:**

    - `positions`, `frames`, `model`: the two soft-finger contacts, shapes `(2, 3)`, `(2, 3, 3)`.
    - `W`, `F`: the paper's grasp matrix, shape `(6, 8)`, and external wrench, shape `(6,)`.
    - `N`: the paper's null-space basis, shape `(8, 2)`.
    - `J`, `joint_points`, `joint_axes`: the reconstructed hand, shapes `(8, 4)`, `(2, 2, 3)`,
      `(2, 2, 3)`.
    - `A`, `P`: the constraint rows of eqs. 5, 7, 8, 9, shapes `(22, 8)` and `(22,)`.
    - `mu`, `mu_t`, `tau_max`: the coefficients used.
    - `labels`: a name for each constraint row.
    """

    positions: Array
    frames: Array
    model: tuple[str, ...] = eqx.field(static=True)
    W: Array
    F: Array
    N: Array
    J: Array
    joint_points: Array
    joint_axes: Array
    A: Array
    P: Array
    mu: float = eqx.field(static=True)
    mu_t: float = eqx.field(static=True)
    tau_max: float = eqx.field(static=True)
    labels: tuple[str, ...] = eqx.field(static=True)


def paper_example(mu: float = 0.25, mu_t: float = 0.5, tau_max: float = 5.0) -> PaperExample:
    """The Fig. 2 grasp of section 1, with the paper's μ = 0.25, μ_t = 0.5, τ_max = -τ_min = 5.

    **Arguments:**

    - `mu`, `mu_t`: the Coulomb and torsional friction coefficients (eqs. 7, 8).
    - `tau_max`: the joint-torque limit, `τ_min = -τ_max` (eq. 9).

    **Returns:**

    A `PaperExample`. Its constraint rows, in order: per contact eq. 5, the four planes of eq. 7
    (`±c_x`, `±c_y`), the two of eq. 8; then the joint-torque rows of eq. 9 (τ >= τ_min for the
    four joints, then τ <= τ_max). `labels` names each row.
    """
    dt = jnp.result_type(float)
    positions = jnp.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]], dt)
    e = np.eye(3)
    frames = jnp.asarray(
        np.stack([np.stack([e[2], e[0], e[1]], 1), np.stack([e[0], e[2], -e[1]], 1)]), dt
    )
    model = ("soft", "soft")
    W = grasp_matrix(positions, frames, model)
    F = jnp.array([0.0, 1.0, 1.0, 0.0, 0.0, 0.0], dt)
    N = np.zeros((8, 2))
    N[[2, 6], 0] = N[[3, 7], 1] = np.sqrt(0.5)
    joint_points = jnp.array(
        [[[0.0, -2.0, -1.0], [0.0, -1.5, -0.5]], [[0.0, 2.0, -1.0], [0.0, 1.5, -0.5]]], dt
    )
    joint_axes = jnp.broadcast_to(jnp.array([1.0, 0.0, 0.0], dt), (2, 2, 3))
    J = hand_jacobian(positions, frames, model, joint_points, joint_axes)
    A, P = stack_constraints(
        friction_constraints(model, mu, mu_t), torque_constraints(J, -tau_max, tau_max)
    )
    labels = []
    for i in (1, 2):
        labels += [f"c{i}n >= 0 (5)", f"c{i}x >= -mu c{i}n (7)", f"c{i}x <= mu c{i}n (7)"]
        labels += [f"c{i}y >= -mu c{i}n (7)", f"c{i}y <= mu c{i}n (7)"]
        labels += [f"c{i}t >= -mu_t c{i}n (8)", f"c{i}t <= mu_t c{i}n (8)"]
    joints = ["tau11", "tau12", "tau21", "tau22"]
    labels += [f"{j} >= tau_min (9)" for j in joints] + [f"{j} <= tau_max (9)" for j in joints]
    return PaperExample(
        positions=positions,
        frames=frames,
        model=model,
        W=W,
        F=F,
        N=jnp.asarray(N, dt),
        J=J,
        joint_points=joint_points,
        joint_axes=joint_axes,
        A=A,
        P=P,
        mu=float(mu),
        mu_t=float(mu_t),
        tau_max=float(tau_max),
        labels=tuple(labels),
    )
