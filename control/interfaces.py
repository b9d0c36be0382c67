"""The control loop's interfaces: one loop for simulation and hardware (DESIGN.md).

reference -> observer -> controller -> plate angles -> IK -> servo angles -> plant ->
measurement. A :class:`Plant` is the simulated platform (``validation``) or the serial link
(``hil``); estimators are :class:`Observer` objects and controllers :class:`Controller`
objects, so that a controller that passed SIL runs on the hardware unchanged.

State and input conventions (the thesis's eq. 21, project signs, see
``docs/eq14_discrepancies.md``): the ball state is ``x = [x_b, x_b', y_b, y_b']`` and the
controllers' extended state ``[x_b, x_b', y_b, y_b', beta, alpha]``; plate angles are
``[beta, alpha]`` and plate rates ``[beta', alpha']`` (that order, as in the thesis);
``x_b'' = +5/7 g beta`` and ``y_b'' = -5/7 g alpha``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Measurement:
    """One touch-film reading.

    Attributes:
        t: time stamp [s].
        ball: ball position in the plate frame ``[x_b, y_b]`` [m], (2,).
        valid: the reading is usable (the ball presses on the film); False: no contact.
    """

    t: float
    ball: np.ndarray
    valid: bool = True


@dataclass(frozen=True)
class Estimate:
    """An observer's output.

    Attributes:
        x: ball state ``[x_b, x_b', y_b, y_b']`` [m, m/s], (4,).
        d: disturbance estimate ``[d_beta, d_alpha]`` [rad], (2,) (zeros if not estimated).
        outlier: the last measurement was rejected as an outlier (prediction only).
        solve_time: time spent [s]; iterations: solver iterations (0 for a Kalman filter).
    """

    x: np.ndarray
    d: np.ndarray = field(default_factory=lambda: np.zeros(2))
    outlier: bool = False
    solve_time: float = 0.0
    iterations: int = 0


@dataclass(frozen=True)
class ControlOutput:
    """A controller's output for one tick.

    Attributes:
        plate_angles: commanded ``[beta, alpha]`` [rad], (2,).
        plate_rates: ``[beta', alpha']`` [rad/s], (2,) (MPC's input; zeros for PID).
        status: "ok", or what went wrong ("fallback: ...").
        iterations: QP iterations (0 for PID); solve_time: [s].
        plan: predicted states (N+1, 6) when the controller has a plan, else None.
    """

    plate_angles: np.ndarray
    plate_rates: np.ndarray = field(default_factory=lambda: np.zeros(2))
    status: str = "ok"
    iterations: int = 0
    solve_time: float = 0.0
    plan: np.ndarray | None = None


class Plant(ABC):
    """The platform: takes six servo angles, returns the next measurement (one tick).

    Optional split of :meth:`apply` (duck typed, as the loop's other plant hooks): a plant
    with both ``send(servo_angles)`` (the command goes out, the call returns at once) and
    ``receive() -> Measurement`` (waits for the next measurement), where ``apply`` is the
    two in turn, lets the loop use the time between them (the controller's
    :meth:`Controller.prepare`) after the command is on its way. A plant without them is
    driven through :meth:`apply` alone.
    """

    control_dt: float = 0.005

    @abstractmethod
    def reset(self, ball: tuple[float, float] = (0.0, 0.0)) -> Measurement:
        """Start a run; returns the first measurement."""

    @abstractmethod
    def apply(self, servo_angles: np.ndarray) -> Measurement:
        """Send servo angles [rad], (6,); returns the measurement of the next tick."""


class Observer(ABC):
    """A state (and disturbance) estimator."""

    @abstractmethod
    def reset(self, measurement: Measurement) -> Estimate:
        """Start from the first measurement."""

    @abstractmethod
    def update(self, measurement: Measurement, plate_angles: np.ndarray,
               plate_rates: np.ndarray) -> Estimate:
        """One tick: the new measurement and the input applied since the last one."""


class Controller(ABC):
    """A ball controller: estimate and reference preview -> plate angles.

    Optional two-phase tick (duck typed): a controller with a ``prepare()`` method does in
    it the work for the next tick that does not need the next estimate (a real-time
    iteration's linearisation, condensing and QP set-up), so that :meth:`compute` (the
    feedback: estimate -> command) stays short. :class:`stewart.control.loop.ControlLoop`
    calls ``prepare()`` once after each :meth:`compute`, after the command has gone to a
    plant that splits ``send`` and ``receive`` (before it waits for the next measurement;
    other plants: before ``apply``), and logs its wall and CPU time as their own columns.
    A controller must give the same commands whether ``prepare()`` is called or not
    (without it, :meth:`compute` does the pending preparation itself first).
    """

    @abstractmethod
    def reset(self) -> None:
        """Forget the past (integrators, warm starts)."""

    @abstractmethod
    def compute(self, estimate: Estimate, reference: np.ndarray, plate_angles: np.ndarray
                ) -> ControlOutput:
        """One tick.

        Args:
            estimate: the observer's estimate.
            reference: ball position reference preview ``[x_ref, y_ref]`` for this tick and
                the next N, shape (N+1, 2) (a controller without preview uses row 0).
            plate_angles: the plate angles currently commanded ``[beta, alpha]`` (2,).
        """
