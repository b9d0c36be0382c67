"""Angles shared by every layer: the one wrap of an angle to [-pi, pi)."""

from __future__ import annotations

import numpy as np


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """``angle`` wrapped to [-pi, pi) [rad], elementwise; the same shape as ``angle``.

    Angle differences are wrapped with it too (``wrap_angle(a - b)`` is the signed
    shortest turn from ``b`` to ``a``).
    """
    return (angle + np.pi) % (2 * np.pi) - np.pi
