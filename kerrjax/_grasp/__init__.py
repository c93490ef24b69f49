"""Section 1 of the paper: internal grasp forces (contacts, the grasp matrix W and its null
space, friction and torque rows, the max-min margin LP of eqs. 12–15 and its solvers)."""

from .closure import ForceClosure as ForceClosure
from .closure import force_closure as force_closure
from .cone_algebra import Cones as Cones
from .cones import FrictionCones as FrictionCones
from .cones import friction_cones as friction_cones
from .contacts import CONTACT_MODELS as CONTACT_MODELS
from .contacts import contact_frame as contact_frame
from .ferrari_canny import FerrariCanny as FerrariCanny
from .ferrari_canny import FerrariCannyResults as FerrariCannyResults
from .ferrari_canny import ferrari_canny as ferrari_canny
from .ferrari_canny import ferrari_canny_exact as ferrari_canny_exact
from .forces import GraspForces as GraspForces
from .forces import SmoothedMargin as SmoothedMargin
from .forces import internal_forces as internal_forces
from .forces import smoothed_margin as smoothed_margin
from .grasp_matrix import constraint_polygon as constraint_polygon
from .grasp_matrix import friction_constraints as friction_constraints
from .grasp_matrix import grasp_matrix as grasp_matrix
from .grasp_matrix import hand_jacobian as hand_jacobian
from .grasp_matrix import normal_force_limits as normal_force_limits
from .grasp_matrix import null_space as null_space
from .grasp_matrix import particular_solution as particular_solution
from .grasp_matrix import stack_constraints as stack_constraints
from .grasp_matrix import torque_constraints as torque_constraints
from .lp import LPSolution as LPSolution
from .lp import solve_lp as solve_lp
from .min_force import MinContactForce as MinContactForce
from .min_force import min_contact_force as min_contact_force
from .paper import PaperExample as PaperExample
from .paper import paper_example as paper_example
from .results import GraspResults as GraspResults
from .socp import SOCPSolution as SOCPSolution
from .socp import solve_socp as solve_socp
