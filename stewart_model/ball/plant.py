"""The exact reduced ball model stepped on the plate that six cranks put in place.

One period of a reduced-model plant: the cranks move at most ``max_step`` towards their
command, the closed-loop forward kinematics gives the plate pose they put in place (a base
tilt adds to the plate angles, to first order), and within the period the plate moves from
the last pose to the new one along a fifth-order profile (the servos move and stop within
the period: zero rate and acceleration at its ends), which gives the ball its exact transport
and angular-acceleration terms without the spikes of finite differences. The ball is
integrated with RK4 (``substeps`` per period, :func:`stewart.ball.models.exact_step_quintic`).
The SIL's reduced plant and the emulator's reduced physics both step this one model.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from stewart.ball.models import BallParams, exact_step_quintic

if TYPE_CHECKING:
    from stewart.kinematics.closed_loop import Kinematics
    from stewart.kinematics.results import FKResult


class ReducedBallStepper:
    """The ball's state and the plate's assembly of a reduced-model plant (module docstring).

    Args:
        kinematics: the closed-loop kinematics that assemble the plate.
        ball: the ball's parameters.
        dt: the period [s].
        substeps: RK4 steps per period.
        max_step: the largest crank move per period [rad] (``max_speed * dt``; ``inf``: at
            once).
        base_tilt: the base's tilt ``(about x, about y)`` [rad], added to the plate's
            ``alpha`` and ``beta``.

    Attributes:
        crank: the crank angles [rad], (6,).
        q: the assembled configuration (nq,).
        pose: the plate pose with the base tilt added, (6,).
        state: the ball's state (5,), layout :data:`stewart.ball.models.STATE_LAYOUT`.
    """

    def __init__(self, kinematics: Kinematics, ball: BallParams, dt: float, substeps: int = 5,
                 max_step: float = np.inf, base_tilt: tuple[float, float] = (0.0, 0.0)
                 ) -> None:
        self.kinematics, self.ball, self.dt, self.substeps = kinematics, ball, dt, substeps
        self.max_step = max_step
        self.base_tilt = np.array(base_tilt, dtype=float)

    def place(self, crank: np.ndarray, q: np.ndarray, pose: np.ndarray,
              ball: tuple[float, float]) -> None:
        """Put the plate at ``pose`` and the ball at rest at ``ball`` [m].

        ``pose`` (6,) is without the base tilt, assembled as ``q`` (nq,) with the cranks at
        ``crank`` (6,).
        """
        self.crank, self.q, self.pose = crank, q, self.tilted(pose)
        self.state = np.array([ball[0], 0.0, ball[1], 0.0, 0.0])

    def tilted(self, pose: np.ndarray) -> np.ndarray:
        """``pose`` (6,) with the base tilt added to its angles: a copy."""
        out = np.array(pose, dtype=float)
        out[3:5] += self.base_tilt
        return out

    def limited(self, target_crank: np.ndarray) -> np.ndarray:
        """The cranks one period on towards ``target_crank`` (6,): at most ``max_step`` each."""
        return self.crank + np.clip(target_crank - self.crank, -self.max_step, self.max_step)

    def move(self, crank: np.ndarray, cold_retry: bool = False) -> FKResult:
        """Put the cranks at ``crank`` (6,) and the plate where they put it.

        Assembly only (no limits judged). Forward kinematics starts from the current
        configuration; ``cold_retry``: where that fails, once more from home (a large jump
        of the command). Where the cranks do not assemble, nothing moves.
        """
        fk = self.kinematics.forward(crank, q_init=self.q, check_limits=False)
        if not fk.found and cold_retry:
            fk = self.kinematics.forward(crank, check_limits=False)
        if fk.found:
            self.crank, self.q, self.pose = crank, fk.q, self.tilted(fk.pose)
        return fk

    def roll(self, start_pose: np.ndarray) -> np.ndarray:
        """Integrate the ball over one period; the new state (5,).

        The plate moves from ``start_pose`` (6,), with the base tilt, to :attr:`pose`.
        """
        self.state = exact_step_quintic(self.state, start_pose, self.pose, self.dt, self.ball,
                                        self.substeps)
        return self.state
