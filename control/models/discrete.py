"""The discrete-time linear model every estimator and controller predicts with.

:class:`DiscreteModel` is ``x+ = A x + B u + Bd d``, ``y = C x + Cd d`` sampled at ``Ts``,
with labelled states, inputs, outputs and disturbances and its shapes checked;
:func:`discretise` is the zero-order hold (thesis eq. 19) that the models of
:mod:`stewart.control.models.thesis` and :mod:`stewart.control.models.platform` are built
with. The disturbance ``d`` (section IV-C: a constant offset of the plate angles) is
discretised together with the input, exact for a constant ``d``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import cont2discrete

from stewart.exceptions import InputError, plain


@dataclass(frozen=True)
class DiscreteModel:
    """``x+ = A x + B u + Bd d``, ``y = C x + Cd d`` sampled at ``Ts``.

    Attributes:
        A: (n, n); B: (n, m); C: (p, n); Bd: (n, n_d); Cd: (p, n_d) (numpy arrays).
        Ts: sampling time [s].
        state_names, input_names, output_names, disturbance_names: labels, lengths n, m,
            p, n_d.
        source: the continuous model ("eq16", "eq21", "eq23(eq16)", ...).
        signs: the sign convention ("project" or "thesis").
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    Bd: np.ndarray
    Cd: np.ndarray
    Ts: float
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    disturbance_names: tuple[str, ...] = ()
    source: str = ""
    signs: str = "project"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.Ts) and self.Ts > 0):
            raise InputError(f"DiscreteModel.Ts = {plain(self.Ts)}: allowed a finite value > 0 s")
        n, m, p, nd = (len(self.state_names), len(self.input_names), len(self.output_names),
                       len(self.disturbance_names))
        shapes = {"A": (n, n), "B": (n, m), "C": (p, n), "Bd": (n, nd), "Cd": (p, nd)}
        for name, shape in shapes.items():
            arr = np.array(getattr(self, name), dtype=float)
            if arr.shape != shape:
                raise InputError(f"DiscreteModel.{name} has shape {arr.shape}; the names "
                                 f"require {shape}")
            if not np.all(np.isfinite(arr)):
                raise InputError(f"DiscreteModel.{name} must be finite")
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]

    @property
    def p(self) -> int:
        return self.C.shape[0]

    @property
    def n_d(self) -> int:
        return self.Bd.shape[1]

    def step(self, x: np.ndarray, u: np.ndarray, d: np.ndarray | None = None) -> np.ndarray:
        """Next state (n,) from the state (n,), input (m,) and disturbance (n_d,)."""
        x_next = self.A @ x + self.B @ u
        return x_next if d is None or self.n_d == 0 else x_next + self.Bd @ d

    def output(self, x: np.ndarray, d: np.ndarray | None = None) -> np.ndarray:
        """Output (p,) of the state (n,) and disturbance (n_d,)."""
        y = self.C @ x
        return y if d is None or self.n_d == 0 else y + self.Cd @ d


def discretise(A: np.ndarray, B: np.ndarray, C: np.ndarray, Bd: np.ndarray, Ts: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zero-order hold of ``x' = A x + B u + Bd d`` (eq. 19): ``(A_d, B_d, Bd_d)``.

    ``u`` and ``d`` are held over each interval; ``C`` is unchanged (``D = 0``).
    Shapes: A (n, n), B (n, m), Bd (n, n_d) -> (n, n), (n, m), (n, n_d).
    """
    if not (math.isfinite(Ts) and Ts > 0):
        raise InputError(f"Ts = {plain(Ts)}: allowed a finite sampling time > 0 s")
    m = B.shape[1]
    inputs = np.hstack([B, Bd])
    ad, bd_all, _, _, _ = cont2discrete((A, inputs, C, np.zeros((C.shape[0], inputs.shape[1]))),
                                        Ts, method="zoh")
    return ad, bd_all[:, :m], bd_all[:, m:]
