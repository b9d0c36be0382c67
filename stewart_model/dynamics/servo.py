"""The servo model: a command becomes a crank torque that makes the crank follow it.

A hobby servo is a position actuator. Per servo, in this order:

1. **transport delay**: a command acts ``transport_delay`` seconds after it arrives;
2. **quantisation**: the command is rounded to the servo's resolution;
3. **rate limit**: the servo's internal reference moves towards the command at no more than
   ``[servo].max_speed``. The reference is a continuous, piecewise-linear function of time
   (:meth:`ServoBank.reference_at`): it moves at exactly ``max_speed`` until it reaches the
   command and then stays. Its kinks are where a delayed command takes over
   (:meth:`ServoBank.next_switch`) and where a reference reaches its command
   (:meth:`ServoBank.arrivals`); an integrator that puts its steps there integrates a smooth
   right-hand side in between;
4. **position loop**: the crank torque is a PD law on the reference error, with a
   **deadband** (errors smaller than ``deadband`` produce no torque) and saturation at the
   stall torque. Acting on the crank joint whose inertia includes the motor's reflected
   inertia (``armature``), it makes a second-order lag with nominal natural frequency
   ``natural_frequency`` and damping ratio ``damping_ratio`` (nominal: for the armature
   and the crank alone; the plate and the ball, seen through the linkage, add inertia and
   lower it a little).

Defaults for a digital hobby servo are in the parameter file's ``[servo_model]`` table.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from stewart.checks import finite_vector
from stewart.exceptions import InputError
from stewart.params import PlatformParams


def position_loop_gains(params: PlatformParams) -> tuple[float, float]:
    """Gains of the servos' position loop: ``(kp [N m / rad], kd [N m s / rad])``.

    ``kp = I wn^2`` and ``kd = 2 zeta wn I`` with ``I`` the armature plus the crank's own
    inertia about its axis (a uniform bar of ``[links.crank].mass`` and ``arm_length``):
    the loop's nominal natural frequency ``wn`` and damping ratio ``zeta`` are those of the
    crank alone. Used by :class:`ServoBank` and by the MJCF export's position actuators.
    """
    sp = params.servo_model
    crank_inertia = params.crank.mass * params.arm_length**2 / 3.0
    inertia = sp.armature + crank_inertia
    return (inertia * sp.natural_frequency**2,
            2.0 * sp.damping_ratio * sp.natural_frequency * inertia)


class ServoBank:
    """The six servos of the platform (state: pending commands and the references).

    The state is the reference ``reference`` [rad], (6,), at time ``time`` [s], and the
    command it moves to, ``target`` [rad], (6,); between :meth:`advance_to` calls the
    reference at a later time is :meth:`reference_at` (exact: the target does not change
    before :meth:`next_switch`).

    Args:
        params: the platform (``servo`` limits and ``servo_model``).
        initial_angles: crank angles at the start [rad], (6,); also the first command.
        t0: the time of the start [s].
    """

    def __init__(self, params: PlatformParams, initial_angles: np.ndarray, t0: float = 0.0
                 ) -> None:
        sp = params.servo_model
        self.params = params
        self.delay = sp.transport_delay
        self.quantum = sp.quantisation
        self.deadband = sp.deadband
        self.max_speed = params.servo.max_speed
        self.torque_limit = sp.torque_limit
        #: Proportional gain [N m / rad] and damping gain [N m s / rad].
        self.kp, self.kd = position_loop_gains(params)
        self.reference = np.array(initial_angles, dtype=float)
        self.time = float(t0)
        self.target = self.reference.copy()
        self._pending: deque[tuple[float, np.ndarray]] = deque()
        self.saturated = np.zeros(6, dtype=bool)

    def command(self, t: float, angles: np.ndarray) -> None:
        """A command arriving at time ``t`` [s]: crank angles [rad], (6,)."""
        a = finite_vector("a servo command", angles, 6, "angles")
        low, high = self.params.servo.angle_min, self.params.servo.angle_max
        if np.any(a < low) or np.any(a > high):
            bad = int(np.flatnonzero((a < low) | (a > high))[0])
            raise InputError(f"servo {bad + 1} command {a[bad]:.4f} rad is outside the servo "
                             f"limits [{low:.4f}, {high:.4f}] rad")
        if self.quantum > 0:
            a = np.round(a / self.quantum) * self.quantum
        self._pending.append((t + self.delay, a))

    def next_switch(self) -> float:
        """When the next pending command takes over [s] (``inf`` if none is pending)."""
        return self._pending[0][0] if self._pending else math.inf

    def reference_at(self, t: float) -> np.ndarray:
        """The references at time ``t >= time`` [s], (6,), if no command takes over before."""
        step = self.max_speed * (t - self.time)
        return self.reference + np.minimum(np.maximum(self.target - self.reference, -step),
                                           step)

    def arrivals(self, t_end: float) -> np.ndarray:
        """Times in ``(time, t_end)`` [s] at which a reference reaches its target, sorted.

        (Kinks of the reference: its rate drops from ``max_speed`` to 0.)
        """
        if self.max_speed <= 0:
            return np.empty(0)
        when = self.time + np.abs(self.target - self.reference) / self.max_speed
        return np.unique(when[(when > self.time + 1e-12) & (when < t_end - 1e-12)])

    def advance_to(self, t: float) -> None:
        """Move the state to time ``t >= time`` [s]; commands due by then take over."""
        if t < self.time - 1e-12:
            raise InputError(f"servo time runs backwards: {t!r} s < {self.time!r} s")
        while self._pending and self._pending[0][0] <= t + 1e-12:
            when, target = self._pending.popleft()
            if when > self.time:
                self.reference = self.reference_at(when)
                self.time = when
            self.target = target
        self.reference = self.reference_at(t)
        self.time = t

    def path(self, t_end: float) -> tuple[np.ndarray, np.ndarray]:
        """The references from ``time`` to ``t_end`` [s] (commands taking over included).

        Returns:
            Breakpoint times (m + 1,) from ``time`` to ``t_end`` and the references there
            (m + 1, 6); every reference is linear in time between two breakpoints.
        """
        times, refs = [self.time], [self.reference]
        t, ref, target = self.time, self.reference, self.target
        pending = iter(list(self._pending))
        switch = next(pending, None)
        while t < t_end - 1e-12:
            end = t_end if switch is None else min(t_end, max(switch[0], t))
            if self.max_speed > 0:
                arrive = t + np.abs(target - ref) / self.max_speed
                inside = arrive[(arrive > t + 1e-12) & (arrive < end - 1e-12)]
                for when in sorted(set(inside.tolist())):
                    times.append(when)
                    step = self.max_speed * (when - t)
                    refs.append(ref + np.minimum(np.maximum(target - ref, -step), step))
            if end > t:
                step = self.max_speed * (end - t)
                ref = ref + np.minimum(np.maximum(target - ref, -step), step)
                times.append(end)
                refs.append(ref)
                t = end
            if switch is not None and switch[0] <= t + 1e-12:
                target = switch[1]
                switch = next(pending, None)
        return np.array(times), np.array(refs)

    def stage_references(self, h: float) -> np.ndarray:
        """References (3, 6) for the RK4 stages at ``time``, ``time + h/2``, ``time + h``.

        The rate-limited reference has kinks (where a reference reaches its command, where
        a delayed command takes over); at a kink inside a step RK4 would integrate the
        servo torque to second order only. These references are those at the stages for a
        reference linear over the step; with kinks, the middle and last ones are chosen so
        that the step integrates the reference itself exactly: with the weights of the
        velocity (1, 2, 2, 1)/6 and of the position (1, 1, 1, 0)/6 of RK4, ``r1 = r(t0)``,
        ``r_mid = 3 m1 - r1 / 2``, ``r_end = 6 m0 - r1 - 4 r_mid``, with
        ``m0 = 1/h int r``, ``m1 = 1/h^2 int (t0 + h - t) r`` over the step.
        """
        t0 = self.time
        speed = self.max_speed
        if speed > 0 and self.next_switch() >= t0 + h - 1e-12:
            # No command takes over: each reference moves at rate sigma until tau (its
            # arrival, capped at h), r(s) = r0 + sigma min(s, tau); moments in closed form
            # (floats: six values).
            middles, ends = [], []
            for r0, target in zip(self.reference.tolist(), self.target.tolist(),
                                  strict=True):
                gap = target - r0
                tau = min(abs(gap) / speed, h)
                sigma = speed if gap > 0 else -speed
                m0 = r0 + sigma * (tau - 0.5 * tau * tau / h)
                m1 = 0.5 * r0 + sigma * (0.5 * h * tau * tau - tau**3 / 3.0
                                         + 0.5 * tau * (h - tau) ** 2) / (h * h)
                middle = 3.0 * m1 - 0.5 * r0
                middles.append(middle)
                ends.append(6.0 * m0 - r0 - 4.0 * middle)
            return np.array([self.reference, middles, ends])
        times, refs = self.path(t0 + h)
        s = times - t0
        ds = np.diff(s)[:, None]
        left, right = refs[:-1], refs[1:]
        m0 = np.sum(ds * 0.5 * (left + right), axis=0) / h
        # (h - s) r is quadratic on each piece: Simpson is exact.
        w_left, w_right = (h - s[:-1])[:, None], (h - s[1:])[:, None]
        m1 = np.sum(ds / 6.0 * (w_left * left + 4.0 * (0.5 * (w_left + w_right))
                                * (0.5 * (left + right)) + w_right * right), axis=0) / h**2
        first = refs[0]
        middle = 3.0 * m1 - 0.5 * first
        return np.array([first, middle, 6.0 * m0 - first - 4.0 * middle])

    def torques(self, angles: np.ndarray, rates: np.ndarray, t: float | None = None,
                reference: np.ndarray | None = None) -> np.ndarray:
        """Crank torques [N m], (6,), for crank angles [rad] and rates [rad/s], (6,).

        The position loop follows ``reference`` [rad], (6,), if given, else the reference
        at time ``t`` [s] (:meth:`reference_at`), else the current ``reference``.
        """
        if reference is None:
            reference = self.reference if t is None else self.reference_at(t)
        return np.array(self.torque_list(np.asarray(reference, float).tolist(),
                                         np.asarray(angles, float).tolist(),
                                         np.asarray(rates, float).tolist()))

    def torque_list(self, reference: list[float], angles: list[float], rates: list[float]
                    ) -> list[float]:
        """:meth:`torques` on lists of six floats (the simulator's inner loop)."""
        db, limit, kp, kd = self.deadband, self.torque_limit, self.kp, self.kd
        out, saturated = [], []
        for r, a, w in zip(reference, angles, rates, strict=True):
            e = r - a
            e = e - db if e > db else (e + db if e < -db else 0.0)     # the deadband
            tau = kp * e - kd * w
            saturated.append(abs(tau) > limit)
            out.append(limit if tau > limit else (-limit if tau < -limit else tau))
        self.saturated = np.array(saturated)
        return out
