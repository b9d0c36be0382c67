"""Physics of the ball-balancing rotary 6-6 Stewart platform, on Pinocchio.

Geometry and parameters (:mod:`.params`, :mod:`.geometry`), the URDF with its loop
closures (:mod:`.urdf`), the Pinocchio model (:mod:`.model`), closed-loop kinematics
(:mod:`.kinematics`), the thesis's analytic servo IK (:mod:`.analytic_ik`) and the 3-D
view (:mod:`.view`). This package imports nothing else of the project.
"""

from .exceptions import InputError, ParameterError, StewartError, UnreachablePoseError
from .params import DEFAULT_PARAMS_PATH, PlatformParams, load_params

__all__ = [
    "DEFAULT_PARAMS_PATH",
    "InputError",
    "ParameterError",
    "PlatformParams",
    "StewartError",
    "UnreachablePoseError",
    "load_params",
]
