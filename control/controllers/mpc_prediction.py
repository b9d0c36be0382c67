"""The condensed MPC's building blocks: predictions, steady-state targets, the LQR.

:func:`prediction_matrices` condenses ``x_{k+1} = A x_k + B u_k + E d`` over the horizon
(``X = Sx x_0 + Su U + Sd d``), :func:`steady_state_maps` gives the target of the augmented
model's steady state (thesis eq. 23) and :func:`lqr_gain` the discrete LQR with its Riccati
solution (the terminal weight that makes the unconstrained MPC the LQR).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are

from stewart.control.models.discrete import DiscreteModel
from stewart.exceptions import InputError


def prediction_matrices(a: np.ndarray, b: np.ndarray, e: np.ndarray, horizon: int
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Condensed predictions of ``x_1..x_N``: ``X = Sx x_0 + Su U + Sd d``.

    Shapes: Sx (N n, n), Su (N n, N m) (block lower triangular), Sd (N n, n_d).
    """
    n, m = b.shape
    sx = np.zeros((horizon * n, n))
    su = np.zeros((horizon * n, horizon * m))
    sd = np.zeros((horizon * n, e.shape[1]))
    power = np.eye(n)
    powers = []           # A^0 .. A^{N-1}
    for i in range(horizon):
        powers.append(power)
        power = a @ power
        sx[i * n:(i + 1) * n] = power
    acc = np.zeros((n, e.shape[1]))
    for i in range(horizon):
        acc = a @ acc + e
        sd[i * n:(i + 1) * n] = acc
        for j in range(i + 1):
            su[i * n:(i + 1) * n, j * m:(j + 1) * m] = powers[i - j] @ b
    return sx, su, sd


def steady_state_maps(model: DiscreteModel) -> tuple[np.ndarray, np.ndarray]:
    """The target ``[x_s; u_s] = Mr r + Md d`` of the augmented model's steady state.

    Solves ``[[I - A, -B], [C, 0]] [x_s; u_s] = [E d; r]`` (see the module docstring);
    returns ``Mr`` (n + m, p) and ``Md`` (n + m, n_d). Raises
    :class:`~stewart.exceptions.InputError` if the target is not unique.
    """
    n, m = model.B.shape
    p = model.C.shape[0]
    lhs = np.block([[np.eye(n) - model.A, -model.B], [model.C, np.zeros((p, m))]])
    if np.linalg.matrix_rank(lhs) < n + m:
        raise InputError("the steady-state target is not unique for this model")
    rhs = np.block([[np.zeros((n, p)), model.Bd], [np.eye(p), np.zeros((p, model.Bd.shape[1]))]])
    sol = np.linalg.solve(lhs, rhs)
    return sol[:, :p], sol[:, p:]


def lqr_gain(model: DiscreteModel, q: np.ndarray, r: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """``(K, P)``: the discrete LQR gain ``u = -K x`` and the Riccati solution P."""
    p = solve_discrete_are(model.A, model.B, q, r)
    k = np.linalg.solve(r + model.B.T @ p @ model.B, model.B.T @ p @ model.A)
    return k, p
