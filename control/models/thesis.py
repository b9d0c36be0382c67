"""Discrete-time ball models for the estimators and controllers (thesis eqs. 16, 19, 21, 23).

The continuous models come from :mod:`stewart.ball.models` (eq. 16: input the plate
angles ``[beta, alpha]``; eq. 21: the angles are states and their rates
``[beta', alpha']`` the input), with the project's signs by default
(``x_b'' = +5/7 g beta``, ``y_b'' = -5/7 g alpha``, ``docs/eq14_discrepancies.md``);
``signs="thesis"`` is kept for the record. They are discretised by zero-order hold
(eq. 19, :func:`scipy.signal.cont2discrete`) at ``Ts`` (5 ms, the 200 Hz control rate).

The disturbance ``d = [d_beta, d_alpha]`` [rad] of section IV-C is a constant offset of the
plate angles: it enters like eq. 16's input (through B of eq. 16, or like the angle states
of eq. 21), and ``C_d = 0``. It is discretised together with the input (a constant ``d`` is
exactly piecewise constant), so ``Bd`` here is the discrete
``(int_0^Ts exp(A tau) dtau) B_d``. :func:`augmented` builds eq. 23's model
``xi = [x, d]``, ``A_a = [[A, Bd], [0, I]]``, ``B_a = [[B], [0]]``, ``C_a = [C, Cd]``.

Detectability (section IV-C: the pair must be detectable): the augmented eq. 16 model
(state ``[x_b, x_b', y_b, y_b', d_beta, d_alpha]``, output the ball position) is observable
(:func:`is_detectable`). The augmented eq. 21 model with only the ball position measured is
not: ``beta`` and ``d_beta`` enter the ball's motion identically, so only their sum is seen
(``beta - d_beta`` is an undetectable mode at eigenvalue 1). It becomes observable when the
plate angles are outputs too (:func:`rate_input_model` with ``measure_angles=True``),
which they are in practice since the controller knows the angles it commanded.
"""

from __future__ import annotations

import numpy as np

from stewart.ball.models import G, disturbance_matrices, eq16, eq21
from stewart.control.models.discrete import DiscreteModel, discretise
from stewart.exceptions import InputError, plain

#: The thesis's sampling time [s] (200 Hz).
TS_DEFAULT = 0.005
BALL_STATES = ("x_b", "x_b_dot", "y_b", "y_b_dot")
ANGLE_STATES = ("beta", "alpha")
DISTURBANCES = ("d_beta", "d_alpha")
ANGLE_INPUTS = ("beta", "alpha")
RATE_INPUTS = ("beta_dot", "alpha_dot")
BALL_OUTPUTS = ("x_b", "y_b")


def angle_input_model(Ts: float = TS_DEFAULT, signs: str = "project", g: float = G
                      ) -> DiscreteModel:
    """Eq. 16 sampled at ``Ts``: state ``[x_b, x_b', y_b, y_b']``, input ``[beta, alpha]``.

    The plant model: the servos hold the commanded plate angles over a tick (ZOH).
    ``Bd`` (4, 2) equals ``B`` (the disturbance is an angle offset); ``Cd = 0``.
    """
    ss = eq16(signs, g)
    bd_c, cd = disturbance_matrices(signs, "eq16", g)
    ad, b, bd = discretise(ss.A, ss.B, ss.C, bd_c, Ts)
    return DiscreteModel(ad, b, ss.C, bd, cd, Ts, BALL_STATES, ANGLE_INPUTS, BALL_OUTPUTS,
                         DISTURBANCES, "eq16", signs)


def rate_input_model(Ts: float = TS_DEFAULT, signs: str = "project", g: float = G,
                     measure_angles: bool = False) -> DiscreteModel:
    """Eq. 21 sampled at ``Ts``.

    State ``[x_b, x_b', y_b, y_b', beta, alpha]``, input ``[beta', alpha']`` [rad/s].
    The MPC's model: the rate is held over a tick, so the angle ramps
    (``theta_k = theta_{k-1} + Ts theta'``, section IV-A) and the ball sees the ramp exactly.
    ``Bd`` (6, 2) has zero angle rows; ``Cd = 0``. Output ``[x_b, y_b]``, or with
    ``measure_angles`` also ``[beta, alpha]`` (p = 4; needed for a detectable augmented
    model, see the module docstring).
    """
    ss = eq21(signs, g)
    bd_c, _ = disturbance_matrices(signs, "eq21", g)
    c = np.vstack([ss.C, np.hstack([np.zeros((2, 4)), np.eye(2)])]) if measure_angles else ss.C
    outputs = BALL_OUTPUTS + ANGLE_STATES if measure_angles else BALL_OUTPUTS
    ad, b, bd = discretise(ss.A, ss.B, c, bd_c, Ts)
    return DiscreteModel(ad, b, c, bd, np.zeros((c.shape[0], 2)), Ts,
                         BALL_STATES + ANGLE_STATES, RATE_INPUTS, outputs, DISTURBANCES, "eq21",
                         signs)


def augmented(model: DiscreteModel) -> DiscreteModel:
    """Eq. 23: the disturbance appended to the state, ``xi = [x, d]``, ``d+ = d``.

    Returns a :class:`DiscreteModel` with ``n + n_d`` states and no disturbance input:
    ``A_a = [[A, Bd], [0, I]]`` (n + n_d, n + n_d), ``B_a = [[B], [0]]``,
    ``C_a = [C, Cd]``.
    """
    if model.n_d == 0:
        raise InputError("augmented(model): the model has no disturbance to augment "
                         "(n_d = 0; allowed n_d >= 1)")
    n, nd, m = model.n, model.n_d, model.m
    a = np.block([[model.A, model.Bd], [np.zeros((nd, n)), np.eye(nd)]])
    b = np.vstack([model.B, np.zeros((nd, m))])
    c = np.hstack([model.C, model.Cd])
    return DiscreteModel(a, b, c, np.zeros((n + nd, 0)), np.zeros((model.p, 0)), model.Ts,
                         model.state_names + model.disturbance_names, model.input_names,
                         model.output_names, (), f"eq23({model.source})", model.signs)


def observability_matrix(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``[C; C A; ...; C A^(n-1)]``, shape (p n, n)."""
    blocks, ca = [], np.asarray(C, float)
    for _ in range(A.shape[0]):
        blocks.append(ca)
        ca = ca @ A
    return np.vstack(blocks)


def _eigenvalue_clusters(A: np.ndarray, tol: float = 1e-4) -> list[complex]:
    """Distinct eigenvalues of A, clustered.

    A defective eigenvalue (a Jordan block, as the double integrator's 1) comes out of
    ``eigvals`` split by about ``eps^(1/k)``; the mean of each cluster is accurate.
    """
    clusters: list[list[complex]] = []
    for lam in sorted(np.linalg.eigvals(A), key=lambda z: (z.real, z.imag)):
        for cluster in clusters:
            if abs(lam - cluster[0]) <= tol * max(1.0, abs(lam)):
                cluster.append(lam)
                break
        else:
            clusters.append([lam])
    return [complex(np.mean(c)) for c in clusters]


def unobservable_eigenvalues(A: np.ndarray, C: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Eigenvalues ``lam`` of A failing the PBH test ``rank [A - lam I; C] = n``.

    ``tol`` is relative to the largest singular value of the stacked matrix.
    """
    n = A.shape[0]
    bad = []
    for lam in _eigenvalue_clusters(A):
        pbh = np.vstack([A - lam * np.eye(n), C])
        s = np.linalg.svd(pbh, compute_uv=False)
        if s[-1] <= tol * max(s[0], 1.0):
            bad.append(lam)
    return np.array(bad)


def is_observable(A: np.ndarray, C: np.ndarray, tol: float = 1e-9) -> bool:
    """Every mode of ``(A, C)`` passes the PBH rank test."""
    return unobservable_eigenvalues(A, C, tol).size == 0


def is_detectable(A: np.ndarray, C: np.ndarray, tol: float = 1e-9) -> bool:
    """Every unobservable mode of the discrete pair ``(A, C)`` is stable (``|lam| < 1``)."""
    return bool(np.all(np.abs(unobservable_eigenvalues(A, C, tol)) < 1.0 - 1e-12))


def check_detectable(model: DiscreteModel) -> None:
    """Raise :class:`InputError` if ``(model.A, model.C)`` is not detectable."""
    bad = unobservable_eigenvalues(model.A, model.C)
    bad = bad[np.abs(bad) >= 1.0 - 1e-12]
    if bad.size:
        raise InputError(f"model {plain(model.source)} is not detectable: unobservable modes at "
                         f"eigenvalues {bad.tolist()} (allowed: |lambda| < 1 only)")
