"""Physics of the ball-balancing rotary 6-6 Stewart platform, on Pinocchio.

The package ``stewart`` (folder ``stewart_model/``).

Parameters and geometry (:mod:`.params`, :mod:`.geometry`), the URDF and MJCF descriptions
(:mod:`.description`), the Pinocchio model (:mod:`.model`), kinematics (:mod:`.kinematics`:
closed-loop FK/IK, eq. 6, collisions), dynamics (:mod:`.dynamics`: the constrained
mechanism with the ball, the servo model, the simulator), the ball models (:mod:`.ball`),
kinematic calibration (:mod:`.calibration`), the 3-D view (:mod:`.view`) and the command
line (:mod:`.cli`). The physics imports nothing of :mod:`stewart.control`,
:mod:`stewart.validation` or :mod:`stewart.hil`, which are sub-packages of this namespace
only so that the project installs under one name.
"""

from stewart.exceptions import InputError, ParameterError, StewartError, UnreachablePoseError
from stewart.params import DEFAULT_PARAMS_PATH, PlatformParams, load_params

__all__ = [
    "DEFAULT_PARAMS_PATH",
    "InputError",
    "ParameterError",
    "PlatformParams",
    "StewartError",
    "UnreachablePoseError",
    "load_params",
]
