"""The ball models side by side: the standard set the studies compare, and a simulator.

:func:`standard_models` builds the linear eq. 16, eq. 14 printed and corrected, and the
exact model for one ball; :func:`simulate` integrates any
:class:`~stewart.ball.base.BallModel` along a prescribed plate motion.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from stewart.ball.base import STATE_LAYOUT, BallModel, BallParams, PlateMotion, ball_params
from stewart.ball.eq14 import Eq14CorrectedModel, Eq14PrintedModel
from stewart.ball.exact import ExactBallModel
from stewart.ball.linear import LinearBallModel
from stewart.exceptions import InputError
from stewart.params import PlatformParams


def standard_models(params: BallParams | PlatformParams) -> dict[str, BallModel]:
    """The models the mismatch study compares, keyed by a short name."""
    ball = ball_params(params)
    return {
        "eq16": LinearBallModel("project", g=ball.gravity),
        "eq14_printed": Eq14PrintedModel(ball.radius, ball.gravity),
        "eq14_corrected": Eq14CorrectedModel(ball),
        "exact": ExactBallModel(ball),
    }


@dataclass(frozen=True)
class SimulationResult:
    """Trajectory of a :func:`simulate` run.

    Attributes:
        t: times [s], shape (N,).
        states: states in :data:`STATE_LAYOUT`, shape (N, 5) (indexed by time, state).
        success: the integrator reached the last time.
        message: the integrator's message.
    """

    t: np.ndarray
    states: np.ndarray
    success: bool
    message: str


def simulate(model: BallModel, plate_motion_fn: Callable[[float], PlateMotion],
             state0: np.ndarray, t_grid: np.ndarray, method: str = "DOP853",
             rtol: float = 1e-10, atol: float = 1e-12, rk4_substeps: int = 1
             ) -> SimulationResult:
    """Integrate a ball model along a prescribed plate motion.

    Args:
        model: any :class:`BallModel`.
        plate_motion_fn: ``t -> PlateMotion``.
        state0: initial state (5,).
        t_grid: increasing output times [s], shape (N,); the run starts at ``t_grid[0]``.
        method: a :func:`scipy.integrate.solve_ivp` method, or ``"rk4"`` for fixed-step
            RK4 with ``rk4_substeps`` steps per grid interval.
    """
    t_grid = np.asarray(t_grid, float)
    x0 = np.asarray(state0, float)
    if x0.shape != (5,):
        raise InputError(f"state0 must have shape (5,) {STATE_LAYOUT}; got {x0.shape}")
    if t_grid.ndim != 1 or t_grid.size < 2 or np.any(np.diff(t_grid) <= 0):
        raise InputError("t_grid must be an increasing 1-D array of at least 2 times")

    def f(t: float, x: np.ndarray) -> np.ndarray:
        return model.rhs(t, x, plate_motion_fn(t))

    if method != "rk4":
        sol = solve_ivp(f, (t_grid[0], t_grid[-1]), x0, method=method, t_eval=t_grid,
                        rtol=rtol, atol=atol)
        states = sol.y.T if sol.success else np.full((t_grid.size, 5), np.nan)
        if sol.success:
            return SimulationResult(t_grid, states, True, sol.message)
        states[: sol.y.shape[1]] = sol.y.T
        return SimulationResult(t_grid, states, False, sol.message)
    states = np.empty((t_grid.size, 5))
    states[0] = x = x0
    for i in range(t_grid.size - 1):
        t, dt = t_grid[i], (t_grid[i + 1] - t_grid[i]) / rk4_substeps
        for _ in range(rk4_substeps):
            k1 = f(t, x)
            k2 = f(t + dt / 2, x + dt / 2 * k1)
            k3 = f(t + dt / 2, x + dt / 2 * k2)
            k4 = f(t + dt, x + dt * k3)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t += dt
        states[i + 1] = x
    return SimulationResult(t_grid, states, True, "fixed-step RK4")
