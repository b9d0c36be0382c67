"""The thesis's linear ball models: eqs. 16 and 21 and section IV-C's disturbance matrices.

``signs`` selects ``"project"`` (right for eq. 3 and the full model) or ``"thesis"`` (as
printed); the ``*_as_printed`` functions keep the printed typos, for the record
(:mod:`stewart.ball.base` has the conventions).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from stewart.ball.base import SIGNS, BallModel, G, PlateMotion
from stewart.exceptions import InputError, plain


class StateSpace(NamedTuple):
    """Continuous-time ``x' = A x + B u``, ``y = C x + D u`` (numpy arrays)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray


def _gain(signs: str, g: float) -> float:
    """``5/7 g`` with the sign of ``x_b''`` per unit ``beta`` in the chosen convention."""
    if signs not in SIGNS:
        raise InputError(f"signs must be one of {SIGNS}; got {plain(signs)}")
    return (5.0 / 7.0) * g * (1.0 if signs == "project" else -1.0)


def _angle_input_matrix(signs: str, g: float) -> np.ndarray:
    """B (4, 2) for input ``[beta, alpha]``: ``x_b'' = b beta``, ``y_b'' = -b alpha``."""
    b = _gain(signs, g)
    return np.array([[0.0, 0.0], [b, 0.0], [0.0, 0.0], [0.0, -b]])


def eq16(signs: str = "project", g: float = G) -> StateSpace:
    """Eq. 16 as the thesis means it (eq. 15 in state-space form), typos corrected.

    State ``[x_b, x_b', y_b, y_b']``, input ``u = [beta, alpha]`` [rad], output
    ``[x_b, y_b]``. Shapes: A (4, 4), B (4, 2), C (2, 4), D (2, 2).

    Corrections to the printed eq. 16a (see :func:`eq16_as_printed`): A's third row has
    its 1 on the diagonal (``y_b' = y_b``); it belongs in column 4 (``y_b' = y_b'``).
    The printed B has its columns swapped: it makes ``x_b''`` depend on ``alpha`` and
    ``y_b''`` on ``beta``, contradicting eq. 15, ``u = [beta, alpha]`` and section IV-C's
    B_d. ``signs="thesis"`` keeps eq. 15's signs (``x_b'' = -5/7 g beta``,
    ``y_b'' = +5/7 g alpha``); ``"project"`` the physical ones for eq. 3
    (``x_b'' = +5/7 g beta``, ``y_b'' = -5/7 g alpha``).
    """
    a = np.zeros((4, 4))
    a[0, 1] = a[2, 3] = 1.0
    c = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    return StateSpace(a, _angle_input_matrix(signs, g), c, np.zeros((2, 2)))


def eq16_as_printed(g: float = G) -> StateSpace:
    """Eq. 16 exactly as printed, typos included (for the record; do not simulate it).

    ``A[2, 2] = 1`` instead of ``A[2, 3] = 1`` and ``B = [[0, 0], [0, -5/7 g], [0, 0],
    [5/7 g, 0]]`` (columns swapped with respect to ``u = [beta, alpha]``).
    """
    a = np.zeros((4, 4))
    a[0, 1] = a[2, 2] = 1.0          # printed typo: row 3's 1 on the diagonal
    b = (5.0 / 7.0) * g
    b_printed = np.array([[0.0, 0.0], [0.0, -b], [0.0, 0.0], [b, 0.0]])
    c = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    return StateSpace(a, b_printed, c, np.zeros((2, 2)))


def eq21(signs: str = "project", g: float = G) -> StateSpace:
    """Eq. 21: eq. 16 with the plate angles as states and their rates as inputs.

    State ``[x_b, x_b', y_b, y_b', beta, alpha]``, input ``[beta', alpha']`` [rad/s],
    output ``[x_b, y_b]`` (eq. 21b). Shapes: A (6, 6), B (6, 2), C (2, 6), D (2, 2).
    Eq. 21a is not printed in the text; it is ``A = [[A16, B16], [0, 0]]``,
    ``B = [[0], [I2]]`` with eq. 16's (corrected) A16 and B16.
    """
    base = eq16(signs, g)
    a = np.zeros((6, 6))
    a[:4, :4] = base.A
    a[:4, 4:] = base.B
    b = np.zeros((6, 2))
    b[4:, :] = np.eye(2)
    c = np.zeros((2, 6))
    c[:, :4] = base.C
    return StateSpace(a, b, c, np.zeros((2, 2)))


def disturbance_matrices(signs: str = "project", model: str = "eq21", g: float = G
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Section IV-C's disturbance matrices ``(B_d, C_d)`` for ``d = [d_beta, d_alpha]``.

    The disturbance is an offset of the plate angles, so it enters like eq. 16's input.
    ``model="eq21"``: B_d (6, 2) (zero rows for the angle states), C_d (2, 2) = 0;
    ``model="eq16"``: B_d (4, 2), C_d (2, 2) = 0. The printed ones (4 x 2 and 2 x 4, see
    :func:`disturbance_matrices_as_printed`) do not fit model (21), which the text says
    they augment, and C_d must be ``p x n_d = 2 x 2``.
    """
    b4 = _angle_input_matrix(signs, g)
    if model == "eq16":
        return b4, np.zeros((2, 2))
    if model == "eq21":
        return np.vstack([b4, np.zeros((2, 2))]), np.zeros((2, 2))
    raise InputError(f"model must be 'eq16' or 'eq21'; got {plain(model)}")


def disturbance_matrices_as_printed(g: float = G) -> tuple[np.ndarray, np.ndarray]:
    """``(B_di (4, 2), C_di (2, 4))`` exactly as printed in section IV-C."""
    return _angle_input_matrix("thesis", g), np.zeros((2, 4))


class LinearBallModel(BallModel):
    """Eq. 16 (= eq. 21 driven by the true angles): input ``[beta, alpha]`` from the pose.

    ``printed=True`` uses the printed A and B (typos included), for the record.
    """

    def __init__(self, signs: str = "project", printed: bool = False, g: float = G) -> None:
        ss = eq16_as_printed(g) if printed else eq16(signs, g)
        self.A, self.B = ss.A, ss.B
        self.name = f"eq16 ({'printed' if printed else signs} signs)"

    def rhs(self, t: float, state: np.ndarray, plate_motion: PlateMotion) -> np.ndarray:
        u = np.array([plate_motion.pose[4], plate_motion.pose[3]])
        return np.append(self.A @ np.asarray(state[:4], float) + self.B @ u, 0.0)
