"""Validation of the thesis's analytic servo IK (eq. 6) against the Pinocchio closed-loop IK.

Modules: :mod:`~stewart.validation.ik_validation.study` (the poses, the judge, the
comparison: :func:`run_ik_validation`), :mod:`~stewart.validation.ik_validation.result`
(what it found) and :mod:`~stewart.validation.ik_validation.plots` (the error maps).
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "DESCRIPTIONS": "result",
    "IKValidationResult": "result",
    "IKValidationSettings": "study",
    "PoseSet": "result",
    "ReachableComparison": "result",
    "VariantStats": "result",
    "run_ik_validation": "study",
    "solve_pinocchio": "study",
    "write_plots": "plots",
})
