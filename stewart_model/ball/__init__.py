"""The ball on the plate: the thesis's models and the exact reduced model.

Eqs. 14, 16 and 21 as printed and corrected, and the exact reduced model of a ball rolling
on a plate in arbitrary motion, one module each: :mod:`~stewart.ball.linear` (eqs. 16, 21
and the disturbance matrices), :mod:`~stewart.ball.eq14`, :mod:`~stewart.ball.exact`;
:mod:`~stewart.ball.base` holds what they share (conventions, the ball, the plate's
motion, the :class:`BallModel` interface) and :mod:`~stewart.ball.models` the standard
set and the simulator.

The symbolic derivation (:mod:`stewart.ball.derivation`, CasADi) is imported on its own.
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "BallModel": "base",
    "BallParams": "base",
    "ContactForces": "exact",
    "Eq14CorrectedModel": "eq14",
    "Eq14PrintedModel": "eq14",
    "ExactBallModel": "exact",
    "G": "base",
    "LinearBallModel": "linear",
    "PlateKinematics": "exact",
    "PlateMotion": "base",
    "SIGNS": "base",
    "ReducedBallStepper": "plant",
    "SOLID_BALL": "base",
    "STATE_LAYOUT": "base",
    "SimulationResult": "models",
    "StateSpace": "linear",
    "ball_params": "base",
    "contact_forces": "exact",
    "disturbance_matrices": "linear",
    "disturbance_matrices_as_printed": "linear",
    "eq14_corrected": "eq14",
    "eq14_printed": "eq14",
    "eq16": "linear",
    "eq16_as_printed": "linear",
    "eq21": "linear",
    "exact_rhs": "exact",
    "exact_step_quintic": "exact",
    "plate_kinematics": "exact",
    "simulate": "models",
    "standard_models": "models",
})
