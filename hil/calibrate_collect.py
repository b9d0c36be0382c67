"""``stewart collect``: the calibration data collected over the serial link.

It plays a design (``stewart calibrate --design N`` writes ``design.csv``: a kind and six
commanded servo angles per row) on the platform and writes a data file that
``stewart calibrate`` reads, in three phases, the ball's part first:

1. ``level`` rows (``--level N``): at N plate positions, heights and yaws, the ball's own
   equilibrium search. The offset-free MPC with the Kalman filter (the loop of
   ``stewart hil``, on the nominal parameter file) holds the ball at a spot; once the ball
   has stayed put (its readings within ``still_tolerance`` for ``still_time``), it is at
   rest on a plate that is level in the world, and the mean commanded servo angles over that
   window are the row.
2. ``film`` rows (``--film-mark X,Y``): the plate held level (at the last level row's
   command: a plate level in the world keeps the ball where it is put), the user puts the
   ball on each printed mark ``(x, y)`` and presses Enter; the film's mean reading over
   ``film_time`` is logged against the mark.
3. the design's ``tilt`` and ``pose`` rows (the ball off the plate): each pose is slewed to,
   held for ``settle``, and the instrument read: an inclinometer's two angles or a
   tracker's pose, typed in at a prompt or taken from a readings CSV (``--readings``:
   columns ``pose`` (the design's row number, from 1) and ``alpha_deg, beta_deg`` or
   ``x, y, z, alpha_deg, beta_deg, gamma_deg``).

The commanded angles are logged as sent, before any servo zero offset (the physical crank
angle minus the parameter file's offsets): what the calibration needs. The link runs as in
``stewart servo`` (:class:`~stewart.hil.servo_setup.runner.SetupPlant`: ``stewart hil``'s
start-up, watchdog and command guard, any intact measurement counting as good, since the
ball leaves the plate at the design's tilts), and every exit path (the end, Ctrl-C,
SIGTERM, an error, a lost link) slews the plate to level and disables the servos.
"""

from __future__ import annotations

import csv
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stewart import geometry as geo
from stewart.calibration.data import (
    POSE_COLUMNS,
    SERVO_COLUMNS,
    CalibrationData,
    write_calibration_csv,
)
from stewart.calibration.synthetic import workspace_poses
from stewart.control.factory import make_controller, make_observer
from stewart.control.interfaces import Measurement, Plant
from stewart.control.loop import ControlLoop, LoopSettings
from stewart.control.references import Setpoint
from stewart.exceptions import InputError, plain
from stewart.hil.errors import FirmwareFault, HandshakeFailed, LinkLost
from stewart.hil.plant import HilPlant, HilSettings
from stewart.hil.protocol import BallMeasurement, check_line_budget
from stewart.hil.runner import _Signals
from stewart.hil.servo_map import ServoMap, load_servo_map
from stewart.hil.servo_setup.runner import SETUP_FAILSAFE, SetupPlant
from stewart.hil.transport import DEFAULT_BAUD, Link, open_port
from stewart.params import PlatformParams

#: What the instrument reads per kind: the data file's columns.
READ_COLUMNS = {"tilt": ("alpha_deg", "beta_deg"), "pose": POSE_COLUMNS}

#: Asks the user something and returns the answer (the terminal's ``input``, a script).
Ask = Callable[[str], str]


@dataclass(frozen=True)
class DesignRow:
    """One designed experiment: its number (from 1), kind and commanded angles [rad]."""

    number: int
    kind: str
    commanded: np.ndarray


def _csv_lines(path: Path) -> list[str]:
    """The lines of a CSV file without blank and ``#`` lines."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror}") from None
    return [line for line in lines if line.strip() and not line.lstrip().startswith("#")]


def read_design(path: str | Path) -> list[DesignRow]:
    """The rows of a design CSV (``kind`` ``tilt`` or ``pose``, ``q1_deg .. q6_deg``)."""
    path = Path(path)
    body = _csv_lines(path)
    rows = list(csv.DictReader(body))
    if not rows or any(c not in rows[0] for c in ("kind", *SERVO_COLUMNS)):
        raise InputError(f"{path}: expected a header with kind and {', '.join(SERVO_COLUMNS)}"
                         " (stewart calibrate --design writes one)")
    out = []
    for n, row in enumerate(rows, start=1):
        kind = row["kind"].strip()
        if kind not in READ_COLUMNS:
            raise InputError(f"{path} row {n}: kind {kind!r}: allowed tilt or pose")
        try:
            q = np.radians([float(row[c]) for c in SERVO_COLUMNS])
        except (TypeError, ValueError):
            raise InputError(f"{path} row {n}: six commanded angles expected") from None
        if not np.all(np.isfinite(q)):
            raise InputError(f"{path} row {n}: commanded angles must be finite")
        out.append(DesignRow(n, kind, q))
    return out


def read_readings(path: str | Path) -> dict[int, dict[str, float]]:
    """An instrument's readings by pose number: column ``pose`` plus the read columns."""
    path = Path(path)
    body = _csv_lines(path)
    out: dict[int, dict[str, float]] = {}
    for n, row in enumerate(csv.DictReader(body), start=1):
        try:
            number = int(row["pose"])
            out[number] = {k: float(v) for k, v in row.items()
                           if k != "pose" and v is not None and v.strip()}
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{path} row {n}: a pose number and numbers expected") from None
    return out


class Instrument:
    """The tilt or pose instrument: readings from a file, else asked for at a prompt.

    Args:
        ask: the prompt (None: readings only).
        readings: readings by pose number (:func:`read_readings`).

    :meth:`read` returns the values in the data file's units (m, deg) by column.
    """

    def __init__(self, ask: Ask | None = None,
                 readings: dict[int, dict[str, float]] | None = None) -> None:
        self.ask, self.readings = ask, readings or {}

    def read(self, row: DesignRow, crank: np.ndarray) -> dict[str, float]:
        """The reading for ``row`` (the plate there, the cranks at ``crank`` [rad])."""
        columns = READ_COLUMNS[row.kind]
        if row.number in self.readings:
            got = self.readings[row.number]
            missing = [c for c in columns if c not in got]
            if missing:
                raise InputError(f"readings of pose {row.number}: no {', '.join(missing)}")
            return {c: got[c] for c in columns}
        if self.ask is None:
            raise InputError(f"no reading for pose {row.number} ({row.kind}) and no prompt")
        answer = self.ask(f"pose {row.number} ({row.kind}): type {', '.join(columns)} "
                          "(m, deg), comma-separated: ")
        try:
            values = [float(v) for v in answer.replace(",", " ").split()]
        except ValueError:
            values = []
        if len(values) != len(columns) or not all(map(math.isfinite, values)):
            raise InputError(f"pose {row.number}: {answer!r} is not {len(columns)} numbers")
        return dict(zip(columns, values, strict=True))


@dataclass(frozen=True)
class CollectSettings:
    """What ``stewart collect`` connects to and collects.

    Attributes:
        port: serial device or pyserial URL; baud: line rate [baud].
        hil: the plant's settings (``stewart servo``'s: every command checked by FK).
        settle: hold time at a designed pose before the reading [s].
        move_timeout: a slew that has not arrived after this is an error [s].
        level: number of ``level`` rows (0: none).
        level_spot: where the ball is held during the level search [m], (2,).
        level_yaw: the level rows' yaws are random within +- this [rad] (their positions
            within +- 8 mm, their heights within +- 8 mm of home).
        still_time: how long the ball must stay put [s]; still_tolerance: how far its
            readings may spread meanwhile [m].
        level_timeout: the longest search per row [s].
        film_marks: the marks of the ``film`` rows [m], (M, 2).
        film_time: averaging time of a film reading [s].
        seed: seed of the level rows' positions, heights and yaws.
    """

    port: str
    baud: int = DEFAULT_BAUD
    hil: HilSettings = field(default_factory=lambda: HilSettings(failsafe=SETUP_FAILSAFE))
    settle: float = 0.5
    move_timeout: float = 5.0
    level: int = 0
    level_spot: tuple[float, float] = (0.0, 0.0)
    level_yaw: float = math.radians(5.0)
    still_time: float = 2.0
    still_tolerance: float = 1e-3
    level_timeout: float = 20.0
    film_marks: tuple[tuple[float, float], ...] = ()
    film_time: float = 0.5
    seed: int = 7

    def __post_init__(self) -> None:
        for name, low, high in (("settle", 0.0, 10.0), ("move_timeout", 0.1, 60.0),
                                ("still_time", 0.2, 30.0), ("still_tolerance", 1e-5, 0.01),
                                ("level_timeout", 1.0, 600.0), ("film_time", 0.0, 10.0),
                                ("level_yaw", 0.0, 0.2)):
            value = getattr(self, name)
            if not low <= value <= high:
                raise InputError(f"{name} = {plain(value)}: allowed [{low:g}, {high:g}]")
        if not 0 <= self.level <= 100:
            raise InputError(f"level = {self.level}: allowed 0 .. 100 rows")


class CollectPlant(SetupPlant):
    """:class:`SetupPlant` that remembers whether the ball was on the film.

    :attr:`ball_on`: the last reading's, which the film and level rows need.
    """

    ball_on = False

    def _sane(self, m: BallMeasurement) -> bool:
        self.ball_on = HilPlant._sane(self, m)
        return True


class _Held(Plant):
    """The started link as a plant for :class:`ControlLoop` (no restart on ``reset``).

    It keeps the readings, whether the ball was on the film, and the commands sent.
    """

    def __init__(self, plant: CollectPlant) -> None:
        self.plant = plant
        self.control_dt = plant.control_dt
        self.balls: list[np.ndarray] = []
        self.valid: list[bool] = []
        self.commands: list[np.ndarray] = []

    def reset(self, ball: tuple[float, float] = (0.0, 0.0)) -> Measurement:
        return self.apply(self.plant.guard.last.copy())

    def apply(self, servo_angles: np.ndarray) -> Measurement:
        m = self.plant.apply(servo_angles)
        self.balls.append(np.array(m.ball, float))
        self.valid.append(self.plant.ball_on)
        self.commands.append(self.plant.guard.last.copy())
        return m

    def still(self, ticks: int, tolerance: float) -> bool:
        """The last ``ticks`` readings valid and within ``tolerance`` per axis."""
        if len(self.balls) < ticks or not all(self.valid[-ticks:]):
            return False
        window = np.array(self.balls[-ticks:])
        return bool(np.all(np.ptp(window, axis=0) < tolerance))


class Collector:
    """The collection on a started link (see the module docstring).

    Args:
        plant: the started :class:`CollectPlant`.
        params: the platform (nominal: the IK of the level search, the offsets to log).
        settings: what to collect.
        ask: the prompt (film marks, the ball on or off, readings).
        stop: polled between steps; True ends the collection.
        say: progress messages.
    """

    def __init__(self, plant: CollectPlant, params: PlatformParams, settings: CollectSettings,
                 ask: Ask, stop: Callable[[], bool], say: Callable[[str], None]) -> None:
        self.plant, self.params, self.settings = plant, params, settings
        self.ask, self.stop, self.say = ask, stop, say
        self.level_pose = geo.home_pose(params)
        self.kinds: list[str] = []
        self.commanded: list[np.ndarray] = []
        self.pose: list[np.ndarray] = []
        self.ball: list[np.ndarray] = []
        self.film: list[np.ndarray] = []
        self.level_found = False
        # Built before the link starts: a controller's set-up takes longer than the
        # firmware's watchdog allows between setpoints.
        self.held = _Held(plant)
        poses = workspace_poses(params, settings.level, np.random.default_rng(settings.seed),
                                tilt=0.0, yaw=settings.level_yaw
                                ) if settings.level else np.zeros((0, 6))
        self.loops = []
        observer, controller = make_observer("kf"), make_controller("offset-free-mpc")
        for pose in poses:
            loop = ControlLoop(params, self.held, observer, controller,
                               Setpoint(settings.level_spot),
                               LoopSettings(control_dt=plant.control_dt))
            loop.home = pose.copy()
            loop.home[3:5] = 0.0
            self.loops.append(loop)

    def waiting(self, fn: Callable[[], object]) -> object:
        """``fn()`` (a prompt, an instrument) in a thread, the plate held meanwhile.

        (The firmware's watchdog wants a setpoint every period.) Returns its result or
        raises its exception; None at once when the stop is requested.
        """
        out: dict = {}

        def call() -> None:
            try:
                out["value"] = fn()
            except BaseException as exc:  # handed to the caller
                out["error"] = exc

        thread = threading.Thread(target=call, daemon=True)
        thread.start()
        hold = self.plant.guard.last.copy()
        while thread.is_alive():
            if self.stop():   # (the prompt's thread is left to the process's end)
                return None
            self.plant.apply(hold)
        if "error" in out:
            raise out["error"]
        return out.get("value")

    def _row(self, kind: str, commanded=None, pose=None, ball=None, film=None) -> None:
        nan6, nan2 = np.full(6, np.nan), np.full(2, np.nan)
        self.kinds.append(kind)
        self.commanded.append(nan6 if commanded is None else np.asarray(commanded, float))
        self.pose.append(nan6 if pose is None else np.asarray(pose, float))
        self.ball.append(nan2 if ball is None else np.asarray(ball, float))
        self.film.append(nan2 if film is None else np.asarray(film, float))

    def data(self) -> CalibrationData:
        """The rows collected so far."""
        n = len(self.kinds)
        return CalibrationData(np.array(self.kinds, dtype=str),
                               np.array(self.commanded).reshape(n, 6),
                               np.array(self.pose).reshape(n, 6),
                               np.array(self.ball).reshape(n, 2),
                               np.array(self.film).reshape(n, 2),
                               tuple(f"collected row {k + 1}" for k in range(n)))

    def _ticks(self, seconds: float) -> int:
        return max(1, round(seconds / self.plant.control_dt))

    def move(self, crank: np.ndarray) -> None:
        """Slew to the crank angles ``crank`` [rad] (the guard's slew limit), then settle."""
        plant, s = self.plant, self.settings
        deadline = time.perf_counter() + s.move_timeout
        while np.max(np.abs(plant.guard.last - crank)) > 1e-6:
            if time.perf_counter() > deadline:
                raise InputError("the fail-safe held a designed pose (guard counts "
                                 f"{plant.guard.count}): a limit or a pose that does not "
                                 "assemble")
            plant.apply(crank)
        for _ in range(self._ticks(s.settle)):
            plant.apply(crank)

    def film_rows(self) -> None:
        """One ``film`` row per mark, the plate level.

        Level: the last level row's command (without level rows, the nominal level pose).
        """
        s = self.settings
        self.level_crank = (self.held.commands[-1].copy() if self.level_found
                            else self.plant.guard.level.copy())
        self.move(self.level_crank)
        for mark in s.film_marks:
            if self.stop():
                return
            self.waiting(lambda mark=mark: self.ask(
                f"put the ball on the mark ({mark[0] * 1e3:+.1f}, {mark[1] * 1e3:+.1f}) mm "
                "and press Enter "))
            if self.stop():
                return
            readings = []
            for _ in range(self._ticks(s.film_time)):
                m = self.plant.apply(self.level_crank)
                if self.plant.ball_on:
                    readings.append(m.ball)
            if not readings:
                raise InputError(f"no valid film reading at the mark {mark}: is the ball on "
                                 "the film?")
            self._row("film", ball=mark, film=np.mean(readings, axis=0))

    def level_rows(self) -> None:
        """``level`` rows: the ball held still by the offset-free MPC at each pose."""
        s, held = self.settings, self.held
        need = self._ticks(s.still_time)
        offsets = self.params.servo_zero_offsets_array
        for k, loop in enumerate(self.loops, start=1):
            if self.stop():
                return
            start = len(held.balls)

            def done(start: int = start) -> bool:
                return self.stop() or (len(held.balls) - start > need
                                       and held.still(need, s.still_tolerance))

            loop.run(s.level_timeout, log=None, stop=done)
            if self.stop():
                return
            if not held.still(need, s.still_tolerance):
                raise InputError(f"level row {k}: the ball did not stay put within "
                                 f"{s.level_timeout:g} s (ball on the plate?)")
            crank = np.mean(held.commands[-need:], axis=0)
            self._row("level", commanded=crank - offsets)
            self.level_found = True
            self.say(f"level {k}/{s.level}: ball still at "
                     f"{np.round(held.balls[-1] * 1e3, 1).tolist()} mm")

    def design_rows(self, design: list[DesignRow], instrument: Instrument) -> None:
        """The designed ``tilt`` and ``pose`` rows, read by ``instrument``."""
        offsets = self.params.servo_zero_offsets_array
        for row in design:
            if self.stop():
                return
            crank = row.commanded + offsets
            self.move(crank)
            crank_now = self.plant.guard.last.copy()
            got = self.waiting(lambda row=row, c=crank_now: instrument.read(row, c))
            if got is None:
                return
            pose = np.full(6, np.nan)
            for j, c in enumerate(POSE_COLUMNS):
                if c in got:
                    pose[j] = math.radians(got[c]) if j >= 3 else got[c]
            self._row(row.kind, commanded=row.commanded, pose=pose)
            self.say(f"pose {row.number}/{len(design)} ({row.kind}) read")


@dataclass
class CollectResult:
    """The outcome of :func:`collect`: why it ended, whether as asked, the rows, the file."""

    reason: str
    ok: bool
    data: CalibrationData
    written: Path | None
    summary: dict


def collect(params: PlatformParams, settings: CollectSettings, design: list[DesignRow],
            instrument: Instrument, out: Path | None, ask: Ask = input,
            servo_map: ServoMap | None = None, stop: threading.Event | None = None,
            say: Callable[[str], None] = print) -> CollectResult:
    """Open the port, collect (level, film, design), write ``out``; always level, disable.

    Raises:
        InputError: bad input or a step that failed (the servos were levelled and
            disabled first; the rows collected so far are written).
        HandshakeFailed: the firmware did not come up.
    """
    check_line_budget(settings.baud)
    servo_map = servo_map or load_servo_map()
    stop = stop or threading.Event()
    link = Link(open_port(settings.port, settings.baud))
    try:
        plant = CollectPlant(link, params, servo_map, settings.hil, ticks=2000)
    except BaseException:
        link.close()
        raise
    collector = Collector(plant, params, settings, ask, stop.is_set, say)
    reason, ok, error = "done", True, None
    with _Signals(stop) as signals:
        try:
            plant.reset()
            if settings.level:
                collector.level_rows()
            if settings.film_marks and not stop.is_set():
                collector.film_rows()
            if design and not stop.is_set():
                if settings.film_marks or settings.level:
                    collector.waiting(lambda: ask("take the ball off the plate and press "
                                                  "Enter "))
                collector.design_rows(design, instrument)
            if stop.is_set():
                reason = f"stopped by {signals.which}" if signals.which else "stopped"
        except (LinkLost, FirmwareFault) as exc:   # a result: the rows so far are kept
            what = "link lost" if isinstance(exc, LinkLost) else "firmware fault"
            reason, ok = f"{what}: {exc}", False
        except BaseException as exc:
            ok, error = False, exc
            reason = (str(exc) if isinstance(exc, (HandshakeFailed, InputError))
                      else f"exception: {plain(exc)}")
        finally:
            signals.exiting = True
            plant.close()
    data = collector.data()
    written = None
    if out is not None and len(data):
        written = write_calibration_csv(
            data, out, f"Collected over {settings.port} for {params.name}: {reason}.\n"
            f"Rows: {data.counts()}")
    if error is not None:
        raise error
    return CollectResult(reason, ok, data, written, plant.summary())
