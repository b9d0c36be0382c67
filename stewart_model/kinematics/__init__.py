"""Kinematics: closed-loop FK and IK on Pinocchio, the thesis's analytic IK, collisions.

- :mod:`~stewart.kinematics.closed_loop`: forward and inverse kinematics on the six loop
  closures, the one reachability rule, the platform Jacobian.
- :mod:`~stewart.kinematics.analytic`: eq. 6 in its printed and corrected variants.
- :mod:`~stewart.kinematics.collision`: collision pairs between the platform's bodies (coal).
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "AnalyticIKResult": "analytic",
    "CollisionChecker": "collision",
    "CorrectedIK": "analytic",
    "FKResult": "closed_loop",
    "IKResult": "closed_loop",
    "Kinematics": "closed_loop",
    "Reachability": "closed_loop",
    "Rule": "closed_loop",
    "SolverSettings": "closed_loop",
    "Variant": "analytic",
    "analytic_ik": "analytic",
    "condition_number": "closed_loop",
})
