"""``stewart hil``: the control loop on the serial link, with every exit path made safe.

:func:`run_hil` opens the port, builds the :class:`~stewart.hil.plant.HilPlant` and the SIL
study's observer and controller (:mod:`stewart.control.factory`), runs
:class:`~stewart.control.loop.ControlLoop` paced by the measurements, and on *every* exit path
(end of run, Ctrl-C, SIGTERM, an exception, the port vanishing) slews the plate to level,
disables the servos and closes the log. The log is written while the loop runs by
:class:`~stewart.hil.logwriter.ChunkedLogWriter`, a separate process (``.tlog``; it outlives a
killed run and keeps every row recorded); a clean exit also writes the same content as
NPZ. A status line (rate, tick time, misses, ball, estimated offset, watchdog state) is
refreshed twice a second. ``RunSettings.view`` adds the live view in the browser
(:mod:`stewart.hil.liveview`, another process reading the same shared logs).
"""

from __future__ import annotations

import datetime as _dt
import signal
import sys
import threading
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TextIO

import numpy as np

from stewart.control.factory import make_controller, make_observer, make_reference
from stewart.control.interfaces import Observer
from stewart.control.loop import ControlLoop, LoopSettings
from stewart.control.realtime import RealtimePriority, check_sleeps, frozen_gc
from stewart.control.references import Reference
from stewart.control.settings_file import (
    DEFAULT_SETTINGS,
    ControlSettings,
    check_keep_out,
    settings_to_dict,
)
from stewart.control.ticklog import TickLog, read_chunked_log
from stewart.exceptions import InputError, plain
from stewart.hil.errors import FirmwareFault, HandshakeFailed, LinkLost
from stewart.hil.liveview import LiveView
from stewart.hil.logwriter import ChunkedLogWriter, StatusLine
from stewart.hil.plant import HilPlant, HilSettings
from stewart.hil.protocol import check_line_budget
from stewart.hil.servo_map import ServoMap, load_servo_map
from stewart.hil.transport import DEFAULT_BAUD, Link, open_port
from stewart.params import PlatformParams

#: The interpreter's thread switch interval during a run [s] (default 5 ms): how long the
#: loop may wait for the GIL held by the log writer or the status line.
SWITCH_INTERVAL = 1e-4

#: Longest run [s] (the logs are preallocated: ~0.4 kB per tick in memory).
MAX_DURATION = 3600.0


@dataclass(frozen=True)
class RunSettings:
    """What ``stewart hil`` runs.

    Attributes:
        port: serial device or pyserial URL.
        baud: line rate [baud]; checked against the 200 Hz line budget (worst case). The
            default is the reference firmware's (hil/firmware): 500000, exact from 16 MHz.
        controller, observer, reference: names from :mod:`stewart.control.factory`.
        point: setpoint / move target [m]; side: square side [m]; side_time: [s].
        duration: run length [s].
        delay_compensation: thesis VI-A delay handling (MPC plans for the next state and
            the command is written when the next measurement arrives).
        log: the ``.tlog`` path (an ``.npz`` next to it on a clean exit); None: no log.
        deadline: a tick whose setpoint is written later than this after its measurement
            arrived counts as a miss [s].
        realtime: SCHED_FIFO priority of the loop thread (1-99; 0: normal scheduling). Needs
            root or CAP_SYS_NICE; without it the run goes on at normal priority, with a
            warning.
        busy_wait: poll the port without sleeping between measurements (see
            :class:`stewart.hil.transport.Link`); not together with ``realtime``.
        qp_solver: the MPCs' QP backend (``stewart.control.factory.QP_SOLVERS``); None: each
            controller's own (ProxSuite; DAQP for the obstacle MPC).
        view: serve the live view (:mod:`stewart.hil.liveview`) on this HTTP port (0: any
            free port); None: no view.
        hil: plant settings (fail-safe, lifecycle).
        control: the observers', controllers' and references' settings (a settings file,
            :mod:`stewart.control.settings_file`); the reference's name, point, side and
            side time above win over its ``[reference]``.
        experiment: the thesis experiment this run is (:mod:`stewart.hil.experiments`),
            recorded in the log; None: none.
    """

    port: str
    baud: int = DEFAULT_BAUD
    controller: str = "offset-free-mpc"
    observer: str = "kf"
    reference: str = "center"
    point: tuple[float, float] = (0.03, 0.03)
    side: float = 0.1
    side_time: float = 1.0
    duration: float = 30.0
    delay_compensation: bool = False
    log: Path | None = None
    deadline: float = 0.004
    realtime: int = 0
    qp_solver: str | None = None
    busy_wait: bool = False
    view: int | None = None
    hil: HilSettings = field(default_factory=HilSettings)
    control: ControlSettings = DEFAULT_SETTINGS
    experiment: str | None = None

    def __post_init__(self) -> None:
        if not 0.0 < self.duration <= MAX_DURATION:
            raise InputError(f"duration = {plain(self.duration)} s: allowed "
                             f"(0, {MAX_DURATION:g}] s")
        if not 0.0005 <= self.deadline <= 0.05:
            raise InputError(f"deadline = {plain(self.deadline)} s: allowed [0.0005, 0.05] s")
        if not 0 <= self.realtime <= 99:
            raise InputError(f"realtime = {plain(self.realtime)}: allowed 0 (off) or 1 .. 99")
        check_sleeps(self.realtime, not self.busy_wait, "a busy-waiting loop")
        if self.view is not None and not 0 <= self.view <= 65535:
            raise InputError(f"view = {plain(self.view)}: allowed an HTTP port 0 (any) .. 65535")


@dataclass
class RunResult:
    """The outcome of :func:`run_hil`.

    Attributes:
        reason: why the run ended ("end of run", "stopped by SIGINT", "link lost: ...",
            "firmware fault: ...", "exception: ...").
        ok: the run ended normally (end of run or a stop request); False: the link was
            lost or the firmware took the servos away (``stewart hil`` exits 3).
        loop: the loop's channels (:meth:`stewart.control.ticklog.TickLog.arrays`).
        link: the link's channels (:data:`stewart.hil.plant.LINK_CHANNELS`).
        summary: counters and timing figures (JSON-ready).
        log_paths: files written.
    """

    reason: str
    ok: bool
    loop: dict
    link: dict
    summary: dict
    log_paths: list[Path]


def latency_stats(link: dict, deadline: float) -> dict:
    """Latency from measurement received to setpoint written, over the measurement ticks.

    Returns:
        ``{"n", "median_us", "p99_us", "max_us", "misses", "timeouts", "ticks"}``: misses
        count ticks later than ``deadline`` [s]; timeouts, ticks with no measurement.
    """
    lat = np.asarray(link.get("latency", []), float)
    timeout = np.asarray(link.get("timeout", []), float) > 0.5
    good = lat[~timeout & np.isfinite(lat)] if lat.size else lat
    if good.size == 0:
        return {"n": 0, "misses": 0, "timeouts": int(timeout.sum()), "ticks": int(lat.size)}
    us = good * 1e6
    return {"n": int(us.size), "median_us": float(np.median(us)),
            "p99_us": float(np.percentile(us, 99)), "max_us": float(us.max()),
            "misses": int(np.sum(good > deadline)), "timeouts": int(timeout.sum()),
            "ticks": int(lat.size)}


class _Signals:
    """SIGINT and SIGTERM set the stop flag (a second SIGINT: KeyboardInterrupt).

    Once the exit path has begun (level, disable, close), signals are ignored.
    """

    def __init__(self, stop: threading.Event) -> None:
        self.stop, self.saved, self.which = stop, {}, ""
        self.exiting = False

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.saved[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: object) -> None:
        if self.exiting:  # the exit path (level, disable, close) must not be cut short
            return
        if signum == signal.SIGINT and self.stop.is_set():
            raise KeyboardInterrupt
        self.which = signal.Signals(signum).name
        self.stop.set()

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self.saved.items():
            signal.signal(sig, handler)


def _meta(params: PlatformParams, s: RunSettings, servo_map: ServoMap) -> dict:
    return {"kind": "hil", "platform": params.name, "controller": s.controller,
            "observer": s.observer, "reference": s.reference, "port": s.port,
            "baud": s.baud, "duration": s.duration,
            "delay_compensation": s.delay_compensation, "qp_solver": s.qp_solver,
            "busy_wait": s.busy_wait, "experiment": s.experiment,
            "servo_map": servo_map.name, "settings": settings_to_dict(s.control),
            "failsafe": asdict(s.hil.failsafe),
            "started_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")}


def _start_view(params: PlatformParams, s: RunSettings, loop_log: TickLog,
                status: TextIO | None) -> LiveView | None:
    """The live view of the run (``s.view``), its address printed; None without one."""
    if s.view is None:
        return None
    obstacle = s.control.obstacle
    keep_out = ((*obstacle.centre, obstacle.radius) if s.controller == "obstacle-mpc"
                else None)
    view = LiveView(params, loop_log, port=s.view, keep_out=keep_out)
    print(f"live view: {view.url}", file=status or sys.stderr, flush=True)
    return view


def run_hil(params: PlatformParams, s: RunSettings, servo_map: ServoMap | None = None,
            stop: threading.Event | None = None, status: TextIO | None = None,
            progress: bool = False, observer: Observer | None = None,
            reference: Reference | None = None) -> RunResult:
    """Run the loop on the link (see the module docstring); never leaves the servos on.

    Args:
        params: the platform.
        s: run settings.
        servo_map: the firmware mapping (default: the bundled one).
        stop: set it to end the run early (SIGINT and SIGTERM set it too).
        status: stream for the live status line (None: no status).
        progress: show a tqdm bar of the run's ticks (from the writer process).
        observer, reference: use these instead of the ones ``s`` names (an experiment's
            own, :mod:`stewart.hil.experiments`).

    Raises:
        InputError: bad settings or a port that cannot be opened.
        HandshakeFailed: the firmware did not come up (the servos were never enabled, and
            the firmware was told to disable them and stop streaming).
    """
    check_line_budget(s.baud)
    servo_map = servo_map or load_servo_map()
    observer = observer or make_observer(s.observer, s.control)
    controller = make_controller(s.controller, s.delay_compensation, s.qp_solver, s.control)
    reference = reference or make_reference(s.reference, point=s.point, side=s.side,
                                            side_time=s.side_time, settings=s.control)
    if s.controller == "obstacle-mpc":
        check_keep_out(reference, s.control.obstacle, s.duration)
    hil = s.hil
    if s.delay_compensation and not hil.send_on_arrival:
        hil = replace(hil, send_on_arrival=True)
    ticks = round(s.duration / hil.control_dt)
    stop = stop or threading.Event()
    link = Link(open_port(s.port, s.baud), busy_wait=s.busy_wait)
    try:
        # The log writer, the status line and the progress bar run in another process:
        # nothing else in this one competes with the loop for the GIL.
        status_to_stderr = status is sys.stderr
        shared = s.log is not None or status_to_stderr or progress or s.view is not None
        plant = HilPlant(link, params, servo_map, hil, ticks=ticks + 16, shared_log=shared)
        loop_log = TickLog(ticks, shared=shared)
        writer = (ChunkedLogWriter(s.log, {"loop": loop_log, "link": plant.log},
                                   _meta(params, s, servo_map),
                                   status=s.deadline if status_to_stderr else None,
                                   progress=ticks if progress else None)
                  if shared else None)
        line = (StatusLine(loop_log, plant.log, s.deadline, status).start()
                if status is not None and not status_to_stderr else None)
        view = _start_view(params, s, loop_log, status)
    except BaseException:
        link.close()
        raise
    loop = ControlLoop(params, plant, observer, controller, reference,
                       LoopSettings(control_dt=hil.control_dt))
    reason, ok, error = "end of run", True, None
    switch = sys.getswitchinterval()
    # The loop thread must get the GIL back at once when a measurement arrives: another
    # thread (a status thread without a writer process, a caller's) could otherwise keep
    # it for up to 5 ms (the default).
    sys.setswitchinterval(SWITCH_INTERVAL)
    # (frozen GC: the objects built so far are never scanned again, shorter GC pauses)
    with _Signals(stop) as signals, frozen_gc(), RealtimePriority(
            s.realtime, status or sys.stderr, "stewart hil") as rt:
        try:
            loop.run(s.duration, log=loop_log, stop=stop.is_set)
            if stop.is_set():
                reason = f"stopped by {signals.which}" if signals.which else "stopped"
        except LinkLost as exc:
            reason, ok = f"link lost: {exc}", False
        except FirmwareFault as exc:
            reason, ok = f"firmware fault: {exc}", False
        except HandshakeFailed as exc:
            reason, ok, error = f"start-up failed ({exc.stage}): {exc}", False, exc
        except BaseException as exc:
            reason, ok, error = f"exception: {plain(exc)}", False, exc
        finally:
            signals.exiting = True
            plant.close()
            sys.setswitchinterval(switch)
            if line is not None:
                line.stop()
            if view is not None:
                view.close()
            summary = {"reason": reason, **plant.summary(),
                       "latency": latency_stats(plant.log.arrays(), s.deadline),
                       "loop_ticks": loop_log.n, "realtime": rt.active}
            paths: list[Path] = []
            if writer is not None:
                closed = writer.close({"summary": summary, "reason": reason})
                if s.log is not None:
                    paths.append(closed)
            loop_log.release()
            plant.log.release()
            if s.log is not None:
                if ok:
                    npz = s.log.with_suffix(".npz")  # type: ignore[union-attr]
                    np.savez(npz, **read_chunked_log(s.log))  # type: ignore[arg-type]
                    paths.append(npz)
    if error is not None:
        raise error  # after the safe exit; a lost link is a result, not an error
    return RunResult(reason, ok, loop_log.arrays(), plant.log.arrays(), summary, paths)
