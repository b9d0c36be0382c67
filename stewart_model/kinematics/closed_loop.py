"""Closed-loop forward and inverse kinematics with Pinocchio's constraint Jacobians.

Both solvers are the same damped Newton / Levenberg-Marquardt iteration on the 18 loop
residuals (six 3-D point constraints, ``PointAnchorConstraintModel``), over a different
set of unknowns:

* forward kinematics: the servo angles are fixed; the 12 universal-joint angles and the
  plate's 6 free-flyer coordinates are solved for;
* inverse kinematics: the plate pose is fixed; the 6 servo and 12 universal-joint angles
  are solved for.

Steps are capped (a trust region in v-space) and a step that does not reduce the residual
is retried with more damping, so the iteration stays in the assembly mode it starts from.
The solvers check that it did (the sign of the Jacobian's determinant per leg is kept, no
universal joint flips) and report ``found=False`` otherwise, never a pose of another mode.

Whether a configuration is *reachable* is decided by one function,
:meth:`Kinematics.check_configuration`, which both solvers call on their result (with
``SolverSettings.check_limits``), and which the workspace study and the hardware's command
guard call too: the first rule a configuration violates, in the order loop closure (in the
home assembly mode, leg by leg), servo limits, universal-joint limits, spherical-joint
limits, collision (:class:`~stewart.kinematics.results.Rule`).

:class:`Kinematics` is assembled from one part per concept: the shared Newton on the
loops and the Jacobians (:mod:`stewart.kinematics.loops`), forward kinematics
(:mod:`stewart.kinematics.forward`), inverse kinematics (:mod:`stewart.kinematics.inverse`),
the reachability rule (:mod:`stewart.kinematics.reachability`); the settings and results
are in :mod:`stewart.kinematics.results`. This module builds the one object that holds
the Pinocchio data they share.
"""

from __future__ import annotations

import numpy as np

from stewart.exceptions import InputError
from stewart.kinematics.collision import CollisionChecker
from stewart.kinematics.forward import ForwardSolver
from stewart.kinematics.inverse import InverseSolver
from stewart.kinematics.loops import Workspace
from stewart.kinematics.reachability import ReachabilityRules
from stewart.kinematics.results import SolverSettings
from stewart.model import StewartModel


class Kinematics(ForwardSolver, InverseSolver, ReachabilityRules):
    """Forward/inverse kinematics and Jacobians of one :class:`StewartModel`.

    Holds its own Pinocchio data: one instance per thread.

    Args:
        stewart: the platform model.
        settings: solver settings.
        collision_checker: the collision checker :meth:`check_configuration` uses (default:
            one built on first use with :data:`REACHABILITY_PAIR_CATEGORIES`).
    """

    def __init__(self, stewart: StewartModel, settings: SolverSettings | None = None,
                 collision_checker: CollisionChecker | None = None) -> None:
        self.stewart = stewart
        self.settings = settings or SolverSettings()
        self.model = stewart.model
        data, cds = stewart.create_data()
        self._ws = Workspace(data=data, constraint_datas=cds, dv=np.zeros(self.model.nv),
                              jacobian=np.zeros((18, self.model.nv)))
        legs = np.arange(6)
        self._ik_block_rows = (3 * legs[:, None, None] + np.arange(3)[None, :, None])
        self._ik_block_cols = np.stack([legs, 6 + 2 * legs, 7 + 2 * legs], 1)[:, None, :]
        self._arange = np.arange(18)
        self._near_singular = False
        self._rod_joints = [self.model.getJointId(f"ujoint_{i}_b") for i in range(1, 7)]
        self._pairs = list(zip(stewart.constraint_models, cds, strict=True))
        p = stewart.params
        self._servo_limits = (p.servo.angle_min, p.servo.angle_max)
        # Home rod directions in the plate frame, for the spherical-joint cone check.
        rods0 = self._rod_directions(stewart.q_home)
        self._rod_home_in_plate = rods0 @ self._plate_rotation(stewart.q_home)
        self._checker = collision_checker
        idx = stewart.index
        cols = np.stack([idx.servo_v, idx.ujoint_v[0::2], idx.ujoint_v[1::2]], axis=1)
        self._leg_block_cols = cols[:, None, :]
        self._home_leg_signs = self._leg_mode_signs(stewart.q_home)
        if np.any(self._home_leg_signs == 0):
            raise InputError("the home configuration is singular for a leg (a zero "
                             "determinant of its IK Jacobian block)")
