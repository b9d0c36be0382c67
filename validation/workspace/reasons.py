"""The workspace study's reason codes: why a plate pose is not reachable.

A pose is reachable, or fails first on loop closure, the servo limit, the universal-joint
limit, the spherical-joint limit or a collision, in that order (:class:`Reason`); every
failure of a closed pose is kept as a bit mask (:class:`Flag`). Both are the kinematics'
own codes (:class:`~stewart.kinematics.results.Rule`,
:class:`~stewart.kinematics.closed_loop.RuleFlag`).
"""

from __future__ import annotations

import numpy as np

from stewart.kinematics.results import Rule, RuleFlag

#: Reason codes of a pose: reachable, or the first limit it violates (the kinematics'
#: :class:`~stewart.kinematics.results.Rule`: the study classifies with the same function,
#: :meth:`~stewart.kinematics.closed_loop.Kinematics.check_configuration`, as IK and FK).
Reason = Rule
#: Bit mask of every failure of one pose (``LOOP`` alone when the loops do not close).
Flag = RuleFlag


#: Human-readable label of each reason, indexed by :class:`Reason`.
REASON_LABELS = ("reachable", "rod cannot close (loop)", "servo limit",
                 "universal-joint limit", "spherical-joint limit", "collision")
#: Short names of the failure criteria, in the order of :class:`Reason` 1..5.
CRITERIA = ("loop", "servo", "universal", "spherical", "collision")
_REASON_ORDER = ((Flag.LOOP, Reason.LOOP), (Flag.SERVO, Reason.SERVO),
                 (Flag.UNIVERSAL, Reason.UNIVERSAL), (Flag.SPHERICAL, Reason.SPHERICAL),
                 (Flag.COLLISION, Reason.COLLISION))


def reason_from_flags(flags: int | np.ndarray) -> int | np.ndarray:
    """The :class:`Reason` code of a flag mask (scalar or integer array of any shape)."""
    arr = np.asarray(flags, dtype=np.int64)
    out = np.zeros(arr.shape, dtype=np.int8)
    for flag, reason in reversed(_REASON_ORDER):
        out = np.where(arr & int(flag), np.int8(reason), out)
    return int(out) if out.ndim == 0 else out
