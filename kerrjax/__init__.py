"""kerrjax: differentiable analysis of multifingered hands (Kerr & Roth, IJRR 4(4), 1986).

Section 1 (internal grasp forces), section 2 (rolling-contact finger kinematics) and section 3
(hand workspaces) of the paper, jittable, vmappable and differentiable. Importing kerrjax changes
no global JAX setting: enable float64 yourself with ``jax.config.update("jax_enable_x64", True)``.
"""

# --- section 1: internal grasp forces (issue 2) ---

# --- section 2: rolling contact (issue 3) ---

# --- section 3: workspaces (issue 4) ---

__version__ = "0.1.0"
