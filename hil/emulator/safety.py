"""The emulator's safety monitor: the independent judge of every setpoint that reaches it.

A setpoint is unsafe when it is outside the firmware's or the cranks' limits, moves a
crank faster than the servos can, or does not assemble (closed-loop forward kinematics);
:class:`SafetyMonitor` counts each reason and the fastest step it saw. The tests take its
counts as the truth about what the PC sent.
"""

from __future__ import annotations

import numpy as np

from stewart.hil.protocol import ANGLE_SCALE
from stewart.hil.servo_map import ServoMap
from stewart.kinematics.closed_loop import Kinematics
from stewart.params import PlatformParams


class SafetyMonitor:
    """Judges every setpoint that reaches the platform (the tests' independent truth).

    Attributes:
        checked: setpoints judged; unsafe: counts per reason; worst_speed: the fastest
            crank step seen, as a fraction of ``max_speed`` (over the nominal period).
    """

    def __init__(self, params: PlatformParams, servo_map: ServoMap, kinematics: Kinematics,
                 dt: float) -> None:
        self.params, self.servo_map, self.kin, self.dt = params, servo_map, kinematics, dt
        c = servo_map.channels
        self.fw_min = np.array([x.fw_min for x in c]) - ANGLE_SCALE
        self.fw_max = np.array([x.fw_max for x in c]) + ANGLE_SCALE
        self.checked = 0
        self.unsafe = {"firmware_limit": 0, "crank_limit": 0, "too_fast": 0, "unreachable": 0}
        self.worst_speed = 0.0
        self._last: np.ndarray | None = None
        self._q = None

    def check(self, firmware: np.ndarray, crank: np.ndarray) -> bool:
        """Judge one setpoint; True if safe."""
        self.checked += 1
        ok = True
        if np.any(firmware < self.fw_min) or np.any(firmware > self.fw_max):
            self.unsafe["firmware_limit"] += 1
            ok = False
        s = self.params.servo
        if np.any(crank < s.angle_min - 2 * ANGLE_SCALE) or np.any(
                crank > s.angle_max + 2 * ANGLE_SCALE):
            self.unsafe["crank_limit"] += 1
            ok = False
        if self._last is not None:
            speed = float(np.max(np.abs(crank - self._last))) / (s.max_speed * self.dt)
            self.worst_speed = max(self.worst_speed, speed)
            if speed > 1.0 + 4 * ANGLE_SCALE / (s.max_speed * self.dt):
                self.unsafe["too_fast"] += 1
                ok = False
        fk = self.kin.forward(crank, q_init=self._q)
        if not fk.found:
            self.unsafe["unreachable"] += 1
            ok = False
        else:
            self._q = fk.q
        self._last = crank.copy()
        return ok

    def restart(self, crank: np.ndarray) -> None:
        """Servos just enabled at crank angles ``crank`` [rad], (6,): the speed reference."""
        self._last = np.array(crank, float)

    @property
    def total_unsafe(self) -> int:
        return sum(self.unsafe.values())
