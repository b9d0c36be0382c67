"""The tick's numeric fast paths in C (``stewart_model/_fastpath.c``), when they were built.

``pip install`` compiles the extension where a C compiler is found; without one the
install goes on and every caller uses its numpy code (the same arithmetic, 1.5-2x slower
per tick). ``STEWART_PURE_PYTHON=1`` in the environment turns the extension off (the
tests compare both paths; a user can rule the C code out when chasing a discrepancy).

:data:`FAST` is the module (functions ``mhe_fused``, ``affine_check``, ``servo_ik``,
``kf_predict``, ``kf_correct``, ``window_gate``, ``kf_step``, ``mpc_tick``, and the full
model's ``chart_stage``) or None; :func:`status` says which, for reports and the
benchmark's machine line.
"""

from __future__ import annotations

import os
from types import ModuleType

FAST: ModuleType | None
_WHY: str
if os.environ.get("STEWART_PURE_PYTHON", "") not in ("", "0"):
    FAST, _WHY = None, "off (STEWART_PURE_PYTHON is set)"
else:
    try:
        from stewart import _fastpath as FAST
        _WHY = "on (stewart_model/_fastpath.c, compiled)"
    except ImportError as exc:        # not built: no compiler at install time
        FAST, _WHY = None, f"off (not built: {exc})"


def status() -> str:
    """Whether the C fast paths are in use, and why not."""
    return _WHY
