"""The shared core: types, validation, rotations (one SO(3)), small dense linear algebra,
batching, sharding over devices and the base result enumeration. Sections import from here,
never from each other's private modules."""

from .cache import compilation_cache_dir as compilation_cache_dir
from .cache import enable_compilation_cache as enable_compilation_cache
from .results import RESULTS as RESULTS
from .results import result_message as result_message
from .rotations import rotation_angle as rotation_angle
from .rotations import skew as skew
from .rotations import so3_exp as so3_exp
from .rotations import so3_log as so3_log
from .rotations import vee as vee
from .safe_math import normalize as normalize
from .sharding import sharded as sharded
