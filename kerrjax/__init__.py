"""kerrjax: differentiable analysis of multifingered hands (Kerr & Roth, IJRR 4(4), 1986).

Section 1 (internal grasp forces, `kerrjax._grasp`), section 2 (rolling-contact finger
kinematics, `kerrjax._rolling`) and section 3 (hand workspaces, `kerrjax._workspace`) of the paper,
over one shared core (`kerrjax._core`); jittable, vmappable and differentiable. Importing kerrjax
changes no global JAX setting: enable float64 yourself with
``jax.config.update("jax_enable_x64", True)``.
"""

from importlib.metadata import version as _version

# isort: split
# --- the shared core ---
from ._core import RESULTS as RESULTS
from ._core import compilation_cache_dir as compilation_cache_dir
from ._core import enable_compilation_cache as enable_compilation_cache
from ._core import normalize as normalize
from ._core import result_message as result_message
from ._core import rotation_angle as rotation_angle
from ._core import sharded as sharded
from ._core import skew as skew
from ._core import so3_exp as so3_exp
from ._core import so3_log as so3_log
from ._core import vee as vee

# isort: split
# --- section 1: internal grasp forces ---
from ._grasp import CONTACT_MODELS as CONTACT_MODELS
from ._grasp import Cones as Cones
from ._grasp import FerrariCanny as FerrariCanny
from ._grasp import FerrariCannyResults as FerrariCannyResults
from ._grasp import ForceClosure as ForceClosure
from ._grasp import FrictionCones as FrictionCones
from ._grasp import GraspDesign as GraspDesign
from ._grasp import GraspForces as GraspForces
from ._grasp import GraspQuality as GraspQuality
from ._grasp import GraspResults as GraspResults
from ._grasp import LPSolution as LPSolution
from ._grasp import MinContactForce as MinContactForce
from ._grasp import PaperExample as PaperExample
from ._grasp import SmoothedMargin as SmoothedMargin
from ._grasp import SOCPSolution as SOCPSolution
from ._grasp import constraint_polygon as constraint_polygon
from ._grasp import contact_frame as contact_frame
from ._grasp import design_grasp as design_grasp
from ._grasp import ferrari_canny as ferrari_canny
from ._grasp import ferrari_canny_exact as ferrari_canny_exact
from ._grasp import force_closure as force_closure
from ._grasp import friction_cones as friction_cones
from ._grasp import friction_constraints as friction_constraints
from ._grasp import grasp_matrix as grasp_matrix
from ._grasp import grasp_quality as grasp_quality
from ._grasp import hand_jacobian as hand_jacobian
from ._grasp import internal_forces as internal_forces
from ._grasp import min_contact_force as min_contact_force
from ._grasp import normal_force_limits as normal_force_limits
from ._grasp import null_space as null_space
from ._grasp import paper_example as paper_example
from ._grasp import particular_solution as particular_solution
from ._grasp import smoothed_margin as smoothed_margin
from ._grasp import solve_lp as solve_lp
from ._grasp import solve_socp as solve_socp
from ._grasp import stack_constraints as stack_constraints
from ._grasp import surface_contacts as surface_contacts
from ._grasp import torque_constraints as torque_constraints

# isort: split
# --- section 2: rolling contact ---
from ._rolling import Compaction as Compaction
from ._rolling import Cylinder as Cylinder
from ._rolling import DHFinger as DHFinger
from ._rolling import Ellipsoid as Ellipsoid
from ._rolling import Eq30 as Eq30
from ._rolling import Hand as Hand
from ._rolling import HandReach as HandReach
from ._rolling import Plane as Plane
from ._rolling import PoEFinger as PoEFinger
from ._rolling import RollConstraints as RollConstraints
from ._rolling import RollEvents as RollEvents
from ._rolling import RollResults as RollResults
from ._rolling import RollSolution as RollSolution
from ._rolling import RollSteps as RollSteps
from ._rolling import SmoothMotion as SmoothMotion
from ._rolling import Sphere as Sphere
from ._rolling import Superellipsoid as Superellipsoid
from ._rolling import SurfaceFrame as SurfaceFrame
from ._rolling import Torus as Torus
from ._rolling import chart_quality as chart_quality
from ._rolling import contact_rates as contact_rates
from ._rolling import contact_residuals as contact_residuals
from ._rolling import eq30 as eq30
from ._rolling import finger_3r as finger_3r
from ._rolling import finger_jacobians as finger_jacobians
from ._rolling import flipped as flipped
from ._rolling import place_object as place_object
from ._rolling import planar_finger as planar_finger
from ._rolling import reach as reach
from ._rolling import roll as roll
from ._rolling import roll_batch as roll_batch
from ._rolling import solve_contact as solve_contact
from ._rolling import surface_frame as surface_frame
from ._rolling import surface_normal as surface_normal

# isort: split
# --- section 3: workspaces ---
from ._workspace import DexterousWorkspace as DexterousWorkspace
from ._workspace import GrashofClass as GrashofClass
from ._workspace import MarginOptimizer as MarginOptimizer
from ._workspace import PlanarHand as PlanarHand
from ._workspace import PlanarWorkspace as PlanarWorkspace
from ._workspace import SpatialDexterousWorkspace as SpatialDexterousWorkspace
from ._workspace import SpatialHand as SpatialHand
from ._workspace import SpatialSamples as SpatialSamples
from ._workspace import SpatialWorkspace as SpatialWorkspace
from ._workspace import WorkspaceResults as WorkspaceResults
from ._workspace import analytic_boundary as analytic_boundary
from ._workspace import coupler_curve as coupler_curve
from ._workspace import coupler_sextic as coupler_sextic
from ._workspace import disk_margin as disk_margin
from ._workspace import disk_sampler as disk_sampler
from ._workspace import fk_sampler as fk_sampler
from ._workspace import general_planar_margin as general_planar_margin
from ._workspace import general_planar_sample as general_planar_sample
from ._workspace import general_planar_workspace as general_planar_workspace
from ._workspace import grashof as grashof
from ._workspace import hand_grashof as hand_grashof
from ._workspace import pair_surface_meridian as pair_surface_meridian
from ._workspace import planar_dexterous_workspace as planar_dexterous_workspace
from ._workspace import planar_orientation_range as planar_orientation_range
from ._workspace import planar_workspace as planar_workspace
from ._workspace import planar_workspace_area_smooth as planar_workspace_area_smooth
from ._workspace import planar_workspace_margin as planar_workspace_margin
from ._workspace import planar_workspace_member as planar_workspace_member
from ._workspace import planar_workspace_sample as planar_workspace_sample
from ._workspace import s7_mechanism as s7_mechanism
from ._workspace import s7_surface as s7_surface
from ._workspace import spatial_boundary_labels as spatial_boundary_labels
from ._workspace import spatial_dexterous_workspace as spatial_dexterous_workspace
from ._workspace import spatial_orientation_range as spatial_orientation_range
from ._workspace import spatial_shell_bounds as spatial_shell_bounds
from ._workspace import spatial_workspace as spatial_workspace
from ._workspace import spatial_workspace_margin as spatial_workspace_margin
from ._workspace import spatial_workspace_member as spatial_workspace_member
from ._workspace import spatial_workspace_sample as spatial_workspace_sample
from ._workspace import spatial_workspace_volume_smooth as spatial_workspace_volume_smooth
from ._workspace import two_link_finger as two_link_finger

__version__ = _version("kerrjax")
