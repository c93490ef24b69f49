"""kerrjax: differentiable analysis of multifingered hands (Kerr & Roth, IJRR 4(4), 1986).

Section 1 (internal grasp forces), section 2 (rolling-contact finger kinematics) and section 3
(hand workspaces) of the paper, jittable, vmappable and differentiable. Importing kerrjax changes
no global JAX setting: enable float64 yourself with ``jax.config.update("jax_enable_x64", True)``.
"""

# --- section 1: internal grasp forces (issue 2) ---
from ._contacts import CONTACT_MODELS as CONTACT_MODELS
from ._contacts import contact_frame as contact_frame
from ._forces import GraspForces as GraspForces
from ._forces import SmoothedMargin as SmoothedMargin
from ._forces import internal_forces as internal_forces
from ._forces import smoothed_margin as smoothed_margin
from ._grasp import constraint_polygon as constraint_polygon
from ._grasp import friction_constraints as friction_constraints
from ._grasp import grasp_matrix as grasp_matrix
from ._grasp import hand_jacobian as hand_jacobian
from ._grasp import normal_force_limits as normal_force_limits
from ._grasp import null_space as null_space
from ._grasp import particular_solution as particular_solution
from ._grasp import stack_constraints as stack_constraints
from ._grasp import torque_constraints as torque_constraints
from ._lp import LPSolution as LPSolution
from ._lp import solve_lp as solve_lp
from ._paper import paper_example as paper_example
from ._results import RESULTS as RESULTS

# isort: split
# --- section 2: rolling contact (issue 3) ---
from ._fingers import DHFinger as DHFinger
from ._fingers import PoEFinger as PoEFinger
from ._fingers import finger_3r as finger_3r
from ._fingers import finger_jacobians as finger_jacobians
from ._fingers import planar_finger as planar_finger
from ._geometry import normalise as normalise
from ._geometry import rotation_angle as rotation_angle
from ._geometry import skew as skew
from ._geometry import so3_exp as so3_exp
from ._geometry import so3_log as so3_log
from ._geometry import vee as vee
from ._rolling import Eq30 as Eq30
from ._rolling import RollResult as RollResult
from ._rolling import RollSolution as RollSolution
from ._rolling import SmoothMotion as SmoothMotion
from ._rolling import contact_rates as contact_rates
from ._rolling import contact_residuals as contact_residuals
from ._rolling import eq30 as eq30
from ._rolling import place_object as place_object
from ._rolling import solve_contact as solve_contact
from ._rolling_batch import roll_batch as roll_batch
from ._rolling_vmap import Compaction as Compaction
from ._rolling_vmap import roll as roll
from ._surfaces import Cylinder as Cylinder
from ._surfaces import Ellipsoid as Ellipsoid
from ._surfaces import Plane as Plane
from ._surfaces import Sphere as Sphere
from ._surfaces import Superellipsoid as Superellipsoid
from ._surfaces import SurfaceFrame as SurfaceFrame
from ._surfaces import Torus as Torus
from ._surfaces import chart_quality as chart_quality
from ._surfaces import flipped as flipped
from ._surfaces import surface_frame as surface_frame
from ._surfaces import surface_normal as surface_normal

# isort: split
# --- section 3: workspaces (issue 4) ---
from ._workspace._common import WORKSPACE_RESULTS as WORKSPACE_RESULTS
from ._workspace._extract import PlanarWorkspace as PlanarWorkspace
from ._workspace._extract import planar_workspace as planar_workspace
from ._workspace._fourbar import GrashofClass as GrashofClass
from ._workspace._fourbar import analytic_boundary as analytic_boundary
from ._workspace._fourbar import coupler_curve as coupler_curve
from ._workspace._fourbar import coupler_sextic as coupler_sextic
from ._workspace._fourbar import grashof as grashof
from ._workspace._fourbar import hand_grashof as hand_grashof
from ._workspace._general import disk_margin as disk_margin
from ._workspace._general import disk_sampler as disk_sampler
from ._workspace._general import fk_sampler as fk_sampler
from ._workspace._general import general_planar_margin as general_planar_margin
from ._workspace._general import general_planar_sample as general_planar_sample
from ._workspace._general import general_planar_workspace as general_planar_workspace
from ._workspace._general import two_link_finger as two_link_finger
from ._workspace._orientation import DexterousWorkspace as DexterousWorkspace
from ._workspace._orientation import SpatialDexterousWorkspace as SpatialDexterousWorkspace
from ._workspace._orientation import planar_dexterous_workspace as planar_dexterous_workspace
from ._workspace._orientation import spatial_dexterous_workspace as spatial_dexterous_workspace
from ._workspace._orientation import spatial_orientation_range as spatial_orientation_range
from ._workspace._planar import planar_orientation_range as planar_orientation_range
from ._workspace._planar import planar_workspace_area_smooth as planar_workspace_area_smooth
from ._workspace._planar import planar_workspace_margin as planar_workspace_margin
from ._workspace._planar import planar_workspace_member as planar_workspace_member
from ._workspace._planar import planar_workspace_sample as planar_workspace_sample
from ._workspace._s7 import s7_mechanism as s7_mechanism
from ._workspace._s7 import s7_surface as s7_surface
from ._workspace._spatial import SpatialWorkspace as SpatialWorkspace
from ._workspace._spatial import pair_surface_meridian as pair_surface_meridian
from ._workspace._spatial import spatial_boundary_labels as spatial_boundary_labels
from ._workspace._spatial import spatial_shell_bounds as spatial_shell_bounds
from ._workspace._spatial import spatial_workspace as spatial_workspace
from ._workspace._spatial import spatial_workspace_margin as spatial_workspace_margin
from ._workspace._spatial import spatial_workspace_member as spatial_workspace_member
from ._workspace._spatial import (
    spatial_workspace_volume_smooth as spatial_workspace_volume_smooth,
)

__version__ = "0.1.0"
