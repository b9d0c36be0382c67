"""Observers, controllers and references by name: one place for the CLI's choices.

``stewart study thesis`` and ``stewart hil`` build the same estimators and controllers from
the same names, so a controller that passed SIL is the one that drives the hardware.

Observers: ``kf`` (Kalman filter on the disturbance-augmented model, the thesis's weights),
``ss-kf`` (its steady-state gain), ``mhe`` (moving horizon estimator, L = 10), ``direct``
(the measurement itself, finite-difference velocity).

Controllers: ``pid`` (eq. 17-18 with gains that stabilise this platform: the thesis's
15.2 / 1 / 4.2 do not, see :mod:`stewart.control.controllers.pid`), ``pid-thesis`` (the printed
gains), ``mpc``, ``offset-free-mpc``, ``obstacle-mpc`` (keep-out circle of radius 0.05 m at the
centre).

References: ``center``, ``setpoint`` (a point), ``square`` (Fig. 11), ``move`` (a quintic
move from the start to the point).
"""

from __future__ import annotations

from collections.abc import Callable

from stewart.control.controllers.mpc import MPC, OffsetFreeMPC
from stewart.control.controllers.mpc_settings import MPC_SOLVER, MPCSettings
from stewart.control.controllers.obstacle import OBSTACLE_SOLVER, ObstacleMPC, ObstacleSettings
from stewart.control.controllers.pid import PID, PIDSettings
from stewart.control.interfaces import Controller, Observer
from stewart.control.observers.direct import DirectObserver
from stewart.control.observers.kalman import KalmanFilter, SteadyStateKalmanFilter
from stewart.control.observers.mhe import MovingHorizonEstimator
from stewart.control.references import QuinticMove, Reference, Setpoint, Square
from stewart.exceptions import InputError

#: PID gains that stabilise the default platform's full model (kp [rad/m], ki, kd
#: [rad/(m/s)]), with the observer's velocity (the printed gains give growing oscillation).
STABLE_PID = PIDSettings(kp=1.0, ki=0.0, kd=0.5, use_estimated_velocity=True)

OBSERVERS: dict[str, Callable[[], Observer]] = {
    "kf": KalmanFilter,
    "ss-kf": SteadyStateKalmanFilter,
    "mhe": MovingHorizonEstimator,
    "direct": DirectObserver,
}


#: QP backends for the MPC controllers ("daqp" and "osqp" only where installed).
QP_SOLVERS = ("proxsuite", "daqp", "osqp")


def _controllers(delay_compensation: bool, solver: str | None = None
                 ) -> dict[str, Callable[[], Controller]]:
    mpc = MPCSettings(delay_compensation=delay_compensation, solver=solver or MPC_SOLVER)
    obstacle = mpc.replace(solver=solver or OBSTACLE_SOLVER)
    return {
        "pid": lambda: PID(STABLE_PID),
        "pid-thesis": lambda: PID(PIDSettings()),
        "mpc": lambda: MPC(mpc),
        "offset-free-mpc": lambda: OffsetFreeMPC(mpc),
        "obstacle-mpc": lambda: ObstacleMPC(obstacle, ObstacleSettings()),
    }


CONTROLLERS = tuple(_controllers(False))
REFERENCES = ("center", "setpoint", "square", "move")


def make_observer(name: str) -> Observer:
    """A fresh observer by name (see :data:`OBSERVERS`)."""
    if name not in OBSERVERS:
        raise InputError(f"observer {name!r}: allowed {sorted(OBSERVERS)}")
    return OBSERVERS[name]()


def make_controller(name: str, delay_compensation: bool = False,
                    solver: str | None = None) -> Controller:
    """A fresh controller by name (see :data:`CONTROLLERS`).

    ``solver``: the MPCs' QP backend (:data:`QP_SOLVERS`); None:
    :data:`stewart.control.controllers.mpc.MPC_SOLVER` (DAQP) for ``mpc`` and
    ``offset-free-mpc``, :data:`stewart.control.controllers.obstacle.OBSTACLE_SOLVER` (DAQP) for
    ``obstacle-mpc``.
    """
    if solver is not None and solver not in QP_SOLVERS:
        raise InputError(f"QP solver {solver!r}: allowed {list(QP_SOLVERS)}")
    table = _controllers(delay_compensation, solver)
    if name not in table:
        raise InputError(f"controller {name!r}: allowed {list(table)}")
    return table[name]()


def make_reference(name: str, point: tuple[float, float] = (0.03, 0.03),
                   start: tuple[float, float] = (0.0, 0.0), side: float = 0.1,
                   side_time: float = 1.0, move_time: float = 1.0) -> Reference:
    """A reference by name (see :data:`REFERENCES`); positions in metres, times in s."""
    if name == "center":
        return Setpoint((0.0, 0.0))
    if name == "setpoint":
        return Setpoint(point)
    if name == "square":
        return Square(side=side, side_time=side_time)
    if name == "move":
        return QuinticMove(start_point=start, end_point=point, duration=move_time)
    raise InputError(f"reference {name!r}: allowed {list(REFERENCES)}")
