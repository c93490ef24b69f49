"""Section 2 of the paper: rolling-contact finger kinematics (surfaces as functions, fingers,
the contact equations 22-29, eq. 30, and `roll`, its integration with diffrax)."""

from .contact import place_object as place_object
from .contact import solve_contact as solve_contact
from .eq30 import Eq30 as Eq30
from .eq30 import contact_rates as contact_rates
from .eq30 import contact_residuals as contact_residuals
from .eq30 import eq30 as eq30
from .fingers import DHFinger as DHFinger
from .fingers import PoEFinger as PoEFinger
from .fingers import finger_3r as finger_3r
from .fingers import finger_jacobians as finger_jacobians
from .fingers import planar_finger as planar_finger
from .hand import Hand as Hand
from .hand import HandReach as HandReach
from .hand import reach as reach
from .motions import SmoothMotion as SmoothMotion
from .options import Compaction as Compaction
from .options import RollConstraints as RollConstraints
from .options import RollEvents as RollEvents
from .options import RollSteps as RollSteps
from .results import RollResults as RollResults
from .roll import roll as roll
from .roll_batch import roll_batch as roll_batch
from .solve import RollSolution as RollSolution
from .surfaces import Cylinder as Cylinder
from .surfaces import Ellipsoid as Ellipsoid
from .surfaces import Plane as Plane
from .surfaces import Sphere as Sphere
from .surfaces import Superellipsoid as Superellipsoid
from .surfaces import SurfaceFrame as SurfaceFrame
from .surfaces import Torus as Torus
from .surfaces import chart_quality as chart_quality
from .surfaces import flipped as flipped
from .surfaces import surface_frame as surface_frame
from .surfaces import surface_normal as surface_normal
