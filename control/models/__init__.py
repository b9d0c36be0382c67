"""Discrete-time prediction models for the estimators and controllers.

- :mod:`~stewart.control.models.discrete`: the discrete model (one class) and the ZOH.
- :mod:`~stewart.control.models.thesis`: eqs. 16, 21 and 23 (the thesis's models, ZOH).
- :mod:`~stewart.control.models.platform`: a model that knows the platform (servo lag and
  delay, pivot height, compliance, operating point).
- :mod:`~stewart.control.models.servo_lag`: the servo lag as the models take it.
- :mod:`~stewart.control.models.exact_ball`: the exact reduced ball model over one tick
  with its Jacobians (CasADi, the NMPC's).
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "DiscreteModel": "discrete",
    "ExactTickModel": "exact_ball",
    "discretise": "discrete",
    "IDENTIFIED_LAG": "servo_lag",
    "NO_LAG": "servo_lag",
    "PlatformModelSettings": "platform",
    "ServoLag": "servo_lag",
    "angle_input_model": "thesis",
    "augmented": "thesis",
    "platform_model": "platform",
    "rate_input_model": "thesis",
})
