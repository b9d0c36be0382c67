"""The control tick's numeric fast paths in C (``control/_fastpath.c``), when they were built.

The Kalman filter's tick (``kf_step``, ``kf_predict``, ``kf_correct``; the eq. 16 filter's
and the platform filter's), the outlier gate's window test (``window_gate``), the MHE's
fused window (``mhe_fused``), the MPC's affine law and whole unconstrained tick
(``affine_check``, ``mpc_tick``; eq. 21's six states or the platform model's larger state)
and the QP tick around the backend (``mpc_qp_data``, ``mpc_qp_finish``). Loaded behind the
one switch of :mod:`stewart.fastpath` (``STEWART_PURE_PYTHON=1`` turns these off with the
physics' ones). :data:`FAST` is the module or None (every caller then runs its numpy code);
:func:`status` says which.
"""

from __future__ import annotations

from stewart.fastpath import load

FAST, _WHY = load("stewart.control._fastpath", "control/_fastpath.c")


def status() -> str:
    """Whether the control's C fast paths are in use, and why not."""
    return _WHY
