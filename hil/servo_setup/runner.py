"""The servo set-up over the serial link, with ``stewart hil``'s start-up, fail-safe and exit.

:class:`SetupPlant` is :class:`~stewart.hil.plant.HilPlant` with one change: every
measurement that arrives intact counts as good, whatever the ball does (the set-up needs
no ball, and one servo moved alone tilts the plate). So the start-up is ``stewart hil``'s
(configuration acknowledged, a run of measurements, the level pose sent, then the
enable), the :class:`~stewart.hil.failsafe.Watchdog` watches the link (no measurement for
``watchdog_timeout``: hold, then level; re-armed after a run of good ones) and every
command passes the :class:`~stewart.hil.failsafe.CommandGuard` (crank and firmware limits,
the slew limit, forward kinematics: here on every command, not only on changed ones).

:class:`SetupRun` ticks the plant once per measurement (200 Hz) with the firmware
angles that :class:`~stewart.hil.servo_setup.steps.ServoSetup` asks for, expressed as crank
angles in the map found so far; when that map changes (a sign flipped, a zero taken) the
guard is moved to the new map with the same firmware angles, so nothing jumps.

:func:`run_servo_setup` opens the port, starts the run, lets a driver (a list of
actions, the terminal, a test's eye) act on it, and on *every* exit path (the end,
``quit``, Ctrl-C, SIGTERM, an error, the link lost) slews to level in the map found so
far, disables the servos and closes the port, as ``stewart hil`` does.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from stewart.exceptions import InputError, plain
from stewart.hil.errors import FirmwareFault, HandshakeFailed, LinkLost
from stewart.hil.failsafe import FailSafeSettings
from stewart.hil.plant import HilPlant, HilSettings
from stewart.hil.protocol import BallMeasurement, check_line_budget
from stewart.hil.runner import _Signals, latency_stats
from stewart.hil.servo_map import ServoMap, load_servo_map
from stewart.hil.servo_setup.steps import Action, ServoSetup
from stewart.hil.transport import DEFAULT_BAUD, Link, open_port
from stewart.params import PlatformParams

#: The set-up's fail-safe: every command is checked by forward kinematics.
SETUP_FAILSAFE = FailSafeSettings(verify_all=True)


class SetupPlant(HilPlant):
    """:class:`~stewart.hil.plant.HilPlant` for the set-up: any intact measurement is good."""

    def _sane(self, m: BallMeasurement) -> bool:
        return True

    def set_map(self, servo_map: ServoMap) -> None:
        """Use ``servo_map`` from now on; the servos keep their firmware angles."""
        firmware = self.servo_map.to_firmware(self.guard.last, self.offsets)
        low, high = servo_map.crank_limits(self.params, self.offsets)
        self.servo_map = servo_map
        self.guard.low, self.guard.high = low, high
        self.guard.reset(servo_map.to_physical(firmware, self.offsets))


@dataclass(frozen=True)
class SetupSettings:
    """What ``stewart servo`` connects to and how it moves.

    Attributes:
        port: serial device or pyserial URL.
        baud: line rate [baud] (checked against the 200 Hz line budget).
        hil: the plant's settings (start-up, fail-safe, exit ramp).
        settle: after a move has arrived, hold this long before the next action [s].
        move_timeout: a move that has not arrived after this is an error [s] (the guard
            held it: a limit or a pose that does not assemble).
    """

    port: str
    baud: int = DEFAULT_BAUD
    hil: HilSettings = field(default_factory=lambda: HilSettings(failsafe=SETUP_FAILSAFE))
    settle: float = 0.1
    move_timeout: float = 3.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.settle <= 10.0:
            raise InputError(f"settle = {plain(self.settle)} s: allowed [0, 10] s")
        if not 0.1 <= self.move_timeout <= 60.0:
            raise InputError(f"move_timeout = {plain(self.move_timeout)} s: allowed "
                             "[0.1, 60] s")


class SetupRun:
    """The set-up on a started link (see the module docstring).

    Args:
        link: the open link.
        params: the platform (limits, geometry, ``servo_zero_offsets``).
        servo_map: the map to start from.
        settings: port and movement settings.

    Attributes:
        plant: the :class:`SetupPlant`.
        setup: the step logic (after :meth:`start`).
        ticks: measurements handled.
    """

    def __init__(self, link: Link, params: PlatformParams, servo_map: ServoMap,
                 settings: SetupSettings) -> None:
        self.settings = settings
        self.plant = SetupPlant(link, params, servo_map, settings.hil, ticks=2000)
        self.setup: ServoSetup | None = None
        self.ticks = 0

    def start(self) -> ServoSetup:
        """Start the link (``stewart hil``'s start-up); the servos hold the level pose."""
        plant = self.plant
        plant.reset()
        self.setup = ServoSetup(plant.servo_map, plant.offsets, self.commanded())
        self._limits()
        return self.setup

    def _limits(self) -> None:
        """The setup's firmware range: the guard's crank limits in the present map."""
        plant, setup = self.plant, self._setup
        a = plant.servo_map.to_firmware(plant.guard.low, plant.offsets)
        b = plant.servo_map.to_firmware(plant.guard.high, plant.offsets)
        setup.low, setup.high = np.minimum(a, b), np.maximum(a, b)
        setup.target = np.clip(setup.target, setup.low, setup.high)

    @property
    def _setup(self) -> ServoSetup:
        if self.setup is None:
            raise InputError("the servo set-up has not been started")
        return self.setup

    def commanded(self) -> np.ndarray:
        """The firmware angles last sent (through the guard) [rad], (6,)."""
        plant = self.plant
        return plant.servo_map.to_firmware(plant.guard.last, plant.offsets)

    def arrived(self) -> bool:
        """Whether the command has reached the target (the guard slews toward it)."""
        return bool(np.max(np.abs(self.commanded() - self._setup.target)) < 1e-6)

    def controlling(self) -> bool:
        """Whether the set-up drives the servos (the watchdog is ARMED)."""
        return self.plant.controlling()

    def pull_back(self) -> int:
        """Make the command the target (after the guard held it); the servo furthest off."""
        setup = self._setup
        i = int(np.argmax(np.abs(self.commanded() - setup.target)))
        setup.target = np.clip(self.commanded(), setup.low, setup.high)
        return i

    def tick(self) -> None:
        """One period: the target's command is sent, the next measurement awaited."""
        plant = self.plant
        plant.apply(plant.servo_map.to_physical(self._setup.target, plant.offsets))
        self.ticks += 1

    def act(self, action: Action, wait: bool = True) -> str:
        """Apply ``action``; with ``wait``, tick until a move has arrived and settled."""
        setup = self._setup
        message = setup.apply(action)
        new = setup.servo_map()
        if new.channels != self.plant.servo_map.channels:
            self.plant.set_map(new)
            self._limits()
        if action.name == "hold":
            self.hold(float(action.value))  # type: ignore[arg-type]
        elif wait and action.name in ("up", "down", "angle"):
            self.wait_arrived()
        return message

    def wait_arrived(self) -> None:
        """Tick until the command reaches the target, then ``settle`` more.

        Raises:
            InputError: not there after ``move_timeout`` (the guard held the command).
        """
        deadline = time.perf_counter() + self.settings.move_timeout
        while not self.arrived():
            if time.perf_counter() > deadline:
                i = int(np.argmax(np.abs(self.commanded() - self._setup.target)))
                raise InputError(
                    f"servo {i + 1} stopped at {math.degrees(self.commanded()[i]):+.2f} deg, "
                    f"short of {self._setup.angle_deg(i):+.2f} deg: the fail-safe held it "
                    f"(guard counts {self.plant.guard.count}; a limit or a pose that does "
                    "not assemble)")
            self.tick()
        self.hold(self.settings.settle)

    def hold(self, seconds: float, stop: Callable[[], bool] | None = None) -> None:
        """Keep ticking for ``seconds`` [s] (``inf``: until ``stop``)."""
        end = time.perf_counter() + seconds
        while time.perf_counter() < end and not (stop is not None and stop()):
            self.tick()

    def close(self) -> None:
        """Level (in the map found so far), disable, close the port."""
        self.plant.close()


@dataclass
class SetupResult:
    """The outcome of :func:`run_servo_setup`.

    Attributes:
        reason: why it ended ("done", "quit", "stopped by SIGINT", "link lost: ...").
        ok: it ended as asked; False: the link or the firmware failed.
        servos: per servo ``servo``, ``sign``, ``zero_deg``, ``zeroed``.
        written: the map files written.
        summary: the plant's counters (link, guard, watchdog) and ``latency``, measurement
            received -> setpoint written (:func:`stewart.hil.runner.latency_stats`, over the
            first rows of the link's log).
    """

    reason: str
    ok: bool
    servos: list[dict]
    written: list
    summary: dict


#: What drives a run: it acts on the run until done, or until the event is set.
Driver = Callable[[SetupRun, threading.Event], str]


def run_servo_setup(params: PlatformParams, settings: SetupSettings, drive: Driver,
                    servo_map: ServoMap | None = None,
                    stop: threading.Event | None = None) -> SetupResult:
    """Open the port, start the set-up, let ``drive`` act; always level and disable.

    Args:
        params: the platform.
        settings: port and movement settings.
        drive: acts on the started run; returns the reason it ended.
        servo_map: the map to start from (default: the bundled one).
        stop: set it to end early (SIGINT and SIGTERM set it too).

    Raises:
        InputError: bad input (a port that cannot be opened, a bad action); the servos
            were levelled and disabled first.
        HandshakeFailed: the firmware did not come up (the servos were never enabled).
    """
    check_line_budget(settings.baud)
    servo_map = servo_map or load_servo_map()
    stop = stop or threading.Event()
    link = Link(open_port(settings.port, settings.baud))
    try:
        run = SetupRun(link, params, servo_map, settings)
    except BaseException:
        link.close()
        raise
    reason, ok, error = "done", True, None
    with _Signals(stop) as signals:
        try:
            run.start()
            reason = drive(run, stop)
            if stop.is_set() and signals.which:
                reason = f"stopped by {signals.which}"
        except LinkLost as exc:
            reason, ok = f"link lost: {exc}", False
        except FirmwareFault as exc:
            reason, ok = f"firmware fault: {exc}", False
        except (HandshakeFailed, InputError) as exc:
            reason, ok, error = str(exc), False, exc
        except BaseException as exc:
            reason, ok, error = f"exception: {plain(exc)}", False, exc
        finally:
            signals.exiting = True
            run.close()
    if error is not None:
        raise error
    setup = run.setup
    return SetupResult(reason, ok, setup.table() if setup is not None else [],
                       list(setup.written) if setup is not None else [],
                       {**run.plant.summary(),
                        "latency": latency_stats(run.plant.log.arrays(), 0.004)})


def run_actions(actions: list[Action], final_hold: float = 0.0) -> Driver:
    """A driver that applies ``actions`` in order, each move awaited, then holds.

    ``final_hold`` [s] (``inf``: until stopped) keeps the last pose before the exit.
    """

    def drive(run: SetupRun, stop: threading.Event) -> str:
        for action in actions:
            if stop.is_set():
                return "stopped"
            if action.name == "quit":
                return "quit"
            run.act(action)
        run.hold(final_hold, stop.is_set)
        return "done"

    return drive

