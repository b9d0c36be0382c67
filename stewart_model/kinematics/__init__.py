"""Kinematics: closed-loop FK and IK on Pinocchio, the thesis's analytic IK, collisions.

- :mod:`~stewart.kinematics.closed_loop`: :class:`Kinematics`, forward and inverse
  kinematics on the six loop closures, built from :mod:`~stewart.kinematics.loops` (the
  shared Newton, the platform Jacobian), :mod:`~stewart.kinematics.forward`,
  :mod:`~stewart.kinematics.inverse` and :mod:`~stewart.kinematics.reachability` (the one
  reachability rule); :mod:`~stewart.kinematics.results` holds the settings and results.
- :mod:`~stewart.kinematics.analytic`: eq. 6 in its printed and corrected variants.
- :mod:`~stewart.kinematics.collision`: collision pairs between the platform's bodies (coal).
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "AnalyticIKResult": "analytic",
    "CollisionChecker": "collision",
    "CorrectedIK": "analytic",
    "FKResult": "results",
    "IKResult": "results",
    "Kinematics": "closed_loop",
    "Reachability": "results",
    "Rule": "results",
    "RuleFlag": "results",
    "SolverSettings": "results",
    "Variant": "analytic",
    "analytic_ik": "analytic",
    "condition_number": "loops",
    "leg_reach": "inverse",
})
