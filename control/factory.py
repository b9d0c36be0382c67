"""Observers, controllers and references by name: one place for the CLI's choices.

``stewart study thesis`` and ``stewart hil`` build the same estimators and controllers from
the same names, so a controller that passed SIL is the one that drives the hardware.

Observers: ``kf`` (Kalman filter on the disturbance-augmented model, the thesis's weights),
``ss-kf`` (its steady-state gain), ``mhe`` (moving horizon estimator, L = 10), ``direct``
(the measurement itself, finite-difference velocity), ``pkf`` (the Kalman filter on the
platform model, :mod:`stewart.control.observers.kalman_platform`), ``pkf-vi-c1`` (the same
with VI-C1's time-varying disturbance weight).

Controllers: ``pid`` (eq. 17-18 with gains that stabilise this platform: the thesis's
15.2 / 1 / 4.2 do not, see :mod:`stewart.control.controllers.pid`), ``pid-thesis`` (the printed
gains), ``mpc``, ``offset-free-mpc``, ``obstacle-mpc`` (keep-out circle of radius 0.05 m at the
centre), ``pmpc`` and ``pmpc-of`` (the MPC and the offset-free MPC on the platform model:
servo lag and delay, pivot height, compliance; :mod:`stewart.control.controllers.mpc_platform`,
docs/platform_mpc.md), ``nmpc`` (the nonlinear MPC on the exact reduced ball model, one
real-time iteration per tick, :mod:`stewart.control.controllers.nmpc`).

References: ``center``, ``setpoint`` (a point), ``square`` (Fig. 11), ``move`` (a quintic
move from the start to the point).

Every number comes from a :class:`~stewart.control.settings_file.ControlSettings` (a
settings file, :mod:`stewart.control.settings_file`); without one, from its defaults.
"""

from __future__ import annotations

from collections.abc import Callable

from stewart.control.controllers.mpc import MPC, MPCSettings, OffsetFreeMPC
from stewart.control.controllers.mpc_platform import (
    PlatformMPC,
    PlatformOffsetFreeMPC,
    PlatformSettings,
)
from stewart.control.controllers.obstacle import ObstacleMPC
from stewart.control.controllers.pid import PID, PIDSettings
from stewart.control.interfaces import Controller, Observer
from stewart.control.observers.direct import DirectObserver
from stewart.control.observers.kalman import KalmanFilter, SteadyStateKalmanFilter
from stewart.control.observers.kalman_platform import (
    VI_C1_SCHEDULE,
    PlatformKalmanFilter,
    PlatformKalmanSettings,
)
from stewart.control.observers.mhe import MovingHorizonEstimator
from stewart.control.references import Reference
from stewart.control.settings_file import (
    DEFAULT_SETTINGS,
    STABLE_PID,
    ControlSettings,
    ReferenceSettings,
)
from stewart.exceptions import InputError

__all__ = ["CONTROLLERS", "OBSERVERS", "QP_SOLVERS", "REFERENCES", "STABLE_PID",
           "make_controller", "make_observer", "make_reference"]

OBSERVERS: dict[str, Callable[[ControlSettings], Observer]] = {
    "kf": lambda s: KalmanFilter(s.kalman),
    "ss-kf": lambda s: SteadyStateKalmanFilter(s.kalman),
    "mhe": lambda s: MovingHorizonEstimator(s.mhe),
    "direct": lambda s: DirectObserver(),
    "pkf": lambda s: PlatformKalmanFilter(PlatformKalmanSettings(s.kalman, s.platform_model)),
    "pkf-vi-c1": lambda s: PlatformKalmanFilter(PlatformKalmanSettings(
        s.kalman, s.platform_model, disturbance_schedule=VI_C1_SCHEDULE)),
}


#: QP backends for the MPC controllers ("daqp" and "osqp" only where installed).
QP_SOLVERS = ("proxsuite", "daqp", "osqp")


def _controllers(delay_compensation: bool, solver: str | None = None,
                 settings: ControlSettings = DEFAULT_SETTINGS
                 ) -> dict[str, Callable[[], Controller]]:
    s = settings
    mpc = s.mpc.replace(delay_compensation=delay_compensation or s.mpc.delay_compensation,
                        solver=solver or s.mpc.solver)
    obstacle = mpc.replace(solver=solver or s.obstacle_solver)
    platform = PlatformSettings(model=s.platform_model)
    pmpc = mpc.replace(q=s.platform_q)
    return {
        "pid": lambda: PID(s.pid),
        "pid-thesis": lambda: PID(PIDSettings()),
        "mpc": lambda: MPC(mpc),
        "offset-free-mpc": lambda: OffsetFreeMPC(mpc),
        "obstacle-mpc": lambda: ObstacleMPC(obstacle, s.obstacle),
        "pmpc": lambda: PlatformMPC(pmpc, platform),
        "pmpc-of": lambda: PlatformOffsetFreeMPC(pmpc, platform),
        "nmpc": lambda: _nmpc(mpc),
    }


def _nmpc(mpc: MPCSettings) -> Controller:
    """The NMPC with the MPC's weights, bounds and backend (its own model settings).

    (Imported here: the NMPC loads CasADi, which no other controller needs.)
    """
    from stewart.control.controllers.nmpc import NMPC, NMPCSettings

    if mpc.delay_compensation:
        raise InputError("controller 'nmpc' has no delay compensation")
    return NMPC(NMPCSettings(mpc))


CONTROLLERS = tuple(_controllers(False))
REFERENCES = ("center", "setpoint", "square", "move")


def make_observer(name: str, settings: ControlSettings | None = None) -> Observer:
    """A fresh observer by name (see :data:`OBSERVERS`), weighted as ``settings`` say."""
    if name not in OBSERVERS:
        raise InputError(f"observer {name!r}: allowed {sorted(OBSERVERS)}")
    return OBSERVERS[name](settings or DEFAULT_SETTINGS)


def make_controller(name: str, delay_compensation: bool = False,
                    solver: str | None = None, settings: ControlSettings | None = None
                    ) -> Controller:
    """A fresh controller by name (see :data:`CONTROLLERS`), tuned as ``settings`` say.

    ``delay_compensation``: True turns it on whatever the settings say. ``solver``: the
    MPCs' QP backend (:data:`QP_SOLVERS`); None: the settings' (by default
    :data:`stewart.control.controllers.mpc_settings.MPC_SOLVER`, DAQP where installed, for
    ``mpc`` and ``offset-free-mpc``,
    :data:`stewart.control.controllers.obstacle.OBSTACLE_SOLVER` (DAQP) for ``obstacle-mpc``).
    """
    if solver is not None and solver not in QP_SOLVERS:
        raise InputError(f"QP solver {solver!r}: allowed {list(QP_SOLVERS)}")
    table = _controllers(delay_compensation, solver, settings or DEFAULT_SETTINGS)
    if name not in table:
        raise InputError(f"controller {name!r}: allowed {list(table)}")
    return table[name]()


def make_reference(name: str | None = None, point: tuple[float, float] | None = None,
                   start: tuple[float, float] | None = None, side: float | None = None,
                   side_time: float | None = None, move_time: float | None = None,
                   settings: ControlSettings | None = None) -> Reference:
    """A reference by name (see :data:`REFERENCES`); positions in metres, times in s.

    Every argument left None is the settings' ``[reference]`` value (by default
    ``center``, point (0.03, 0.03), start (0, 0), side 0.1 m, 1 s per side, 1 s move).
    """
    base = (settings or DEFAULT_SETTINGS).reference
    given = {"kind": name, "point": point, "start": start, "side": side,
             "side_time": side_time, "move_time": move_time}
    chosen = ReferenceSettings(**{k: getattr(base, k) if v is None else v
                                  for k, v in given.items()})
    if chosen.kind not in REFERENCES:
        raise InputError(f"reference {chosen.kind!r}: allowed {list(REFERENCES)}")
    return chosen.build()
