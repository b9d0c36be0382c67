"""The physics' numeric fast paths in C (``stewart_model/_fastpath.c``), when they were built.

``pip install`` compiles the extensions where a C compiler is found; without one the
install goes on and every caller uses its numpy code (the same arithmetic, 1.5-2x slower
per tick). One switch for every fast path: ``STEWART_PURE_PYTHON=1`` in the environment
turns them all off (the tests compare both paths; a user can rule the C code out when
chasing a discrepancy). :func:`load` applies it; the control package's kernels
(``control/_fastpath.c``) load through it in :mod:`stewart.control.fastpath`.

:data:`FAST` is the physics module (functions ``servo_ik`` and the full model's
``chart_stage``) or None; :func:`status` says which, for reports and the benchmark's
machine line.
"""

from __future__ import annotations

import importlib
import os
from types import ModuleType


def load(name: str, source: str) -> tuple[ModuleType | None, str]:
    """The extension module ``name`` (built from ``source``) unless switched off or not built.

    Returns the module or None, and why, for :func:`status`: "on (...)" or "off (...)".
    """
    if os.environ.get("STEWART_PURE_PYTHON", "") not in ("", "0"):
        return None, "off (STEWART_PURE_PYTHON is set)"
    try:
        return importlib.import_module(name), f"on ({source}, compiled)"
    except ImportError as exc:        # not built: no compiler at install time
        return None, f"off (not built: {exc})"


FAST, _WHY = load("stewart._fastpath", "stewart_model/_fastpath.c")


def status() -> str:
    """Whether the physics' C fast paths are in use, and why not."""
    return _WHY
