"""The ball on the plate: the thesis's models and the exact reduced model.

Eqs. 14, 16 and 21 as printed and corrected, and the exact reduced model of a ball rolling
on a plate in arbitrary motion.

The symbolic derivation (:mod:`stewart.ball.derivation`, CasADi) is imported on its own.
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "BallParams": "models",
    "ExactBallModel": "models",
    "PlateMotion": "models",
    "ReducedBallStepper": "plant",
    "StateSpace": "models",
    "disturbance_matrices": "models",
    "eq14_corrected": "models",
    "eq14_printed": "models",
    "eq16": "models",
    "eq21": "models",
    "exact_rhs": "models",
    "simulate": "models",
})
