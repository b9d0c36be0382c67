"""End to end: ``stewart hil``'s loop against the emulator over a pseudo-terminal.

Most runs put the emulator in a thread of this process (fast to start); one pair of tests
runs the real commands as subprocesses (``stewart emulate --pty`` and ``stewart hil``).
The emulator's :class:`~stewart.hil.emulator.safety.SafetyMonitor` is the independent judge
of what reached the wire: limits, servo speed and assembly by its own forward kinematics.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from stewart.control.ticklog import load_log
from stewart.hil.commands import parse_faults
from stewart.hil.emulator.device import PlatformEmulator
from stewart.hil.emulator.settings import EmulatorSettings, FaultSettings
from stewart.hil.emulator.terminal import open_pty
from stewart.hil.errors import HandshakeFailed
from stewart.hil.failsafe import State
from stewart.hil.runner import RunSettings, run_hil
from stewart.hil.servo_map import load_servo_map
from stewart.hil.transport import Link


class EmulatorThread:
    """An emulator serving a fresh pty from a thread."""

    def __init__(self, params, settings: EmulatorSettings | None = None) -> None:
        self.emulator = PlatformEmulator(params, load_servo_map(), settings)
        self.port, self.path, self._slave = open_pty()
        self.stop = threading.Event()
        self.report: dict = {}
        self.thread = threading.Thread(target=self._serve, daemon=True)

    def _serve(self) -> None:
        self.report = self.emulator.serve(Link(self.port), stop=self.stop.is_set)

    def __enter__(self) -> EmulatorThread:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(5.0)
        self.port.close()
        os.close(self._slave)


def run(params, tmp_path, emulator: EmulatorSettings | None = None, **kw):
    with EmulatorThread(params, emulator) as emu:
        settings = RunSettings(port=emu.path, log=tmp_path / "run.tlog", **kw)
        result = run_hil(params, settings)
    return result, emu.report


def test_balances_the_ball_to_the_centre(params, tmp_path):
    result, report = run(params, tmp_path, EmulatorSettings(ball=(0.04, -0.03)),
                         controller="offset-free-mpc", duration=5.0)
    assert result.ok and result.reason == "end of run"
    final = np.linalg.norm(np.array(report["ball"]))
    assert final < 3e-3, f"ball {final * 1e3:.1f} mm from the centre"
    assert report["unsafe_total"] == 0 and report["checked"] > 900
    # The exit path levelled the plate and disabled the servos.
    assert report["enabled"] is False
    # Every tick was logged and the NPZ is what the .tlog holds.
    tlog, npz = (load_log(p) for p in result.log_paths)
    assert tlog["complete"] == 1 and len(tlog["t"]) == len(result.loop["t"]) == 1000
    assert np.array_equal(npz["measurement"], tlog["measurement"])


def test_delay_compensation_balances_and_writes_on_arrival(params, tmp_path):
    result, report = run(params, tmp_path, EmulatorSettings(ball=(-0.03, 0.03)),
                         controller="offset-free-mpc", delay_compensation=True, duration=4.0)
    assert result.ok and report["unsafe_total"] == 0
    assert np.linalg.norm(np.array(report["ball"])) < 3e-3
    # The command computed after measurement k is the one written when k + 1 arrives
    # (row k + 1 of the link's log; where the guard passed it unchanged). Behaviour, not a
    # speed: tests/hil/test_hil_plant.py checks that the write comes before the computation.
    link, loop = result.link, result.loop
    n = len(loop["t"]) - 1
    same = (link["guard_flags"][1:n + 1] == 0) & (link["state"][1:n + 1] == State.ARMED)
    assert same.sum() >= 100  # (ticks held or levelled by a stall are not compared)
    assert np.allclose(link["command"][1:n + 1][same], loop["servo_angles"][:n][same],
                       atol=1e-12)


def _rms_after(d: dict, t0: float) -> float:
    late = d["t"] >= t0
    err = np.linalg.norm(d["measurement"][late] - d["reference"][late], axis=1)
    return float(np.sqrt(np.mean(err**2)))


def _settled(d: dict, seconds: float) -> np.ndarray:
    """The mean measured ball position over the run's last ``seconds`` [m], (2,)."""
    late = d["t"] >= d["t"][-1] - seconds
    return d["measurement"][late].mean(axis=0)


def test_tilted_base_offset_free_mpc_settles_plain_mpc_does_not(params, tmp_path):
    """The README's tilted-base claim: on a base tilted by (0.5, -0.4) deg the offset-free
    MPC brings the ball to within 1 mm of the centre and estimates the tilt as its offset;
    plain MPC stays several mm off (the thesis's point for the offset-free formulation)."""
    from stewart.hil.failsafe import FailSafeSettings
    from stewart.hil.plant import HilSettings

    tilt = np.radians([0.5, -0.4])
    emulator = EmulatorSettings(base_tilt=tuple(tilt))  # the ball starts at (30, -20) mm
    # A stall of this shared machine longer than the PC's 20 ms watchdog would re-arm and
    # restart the observer, whose offset estimate then starts again from zero: this test
    # is about the offset, so the watchdog here tolerates stalls up to 0.2 s.
    hil = HilSettings(failsafe=FailSafeSettings(watchdog_timeout=0.2))
    free, report = run(params, tmp_path, emulator, controller="offset-free-mpc",
                       duration=8.0, hil=hil)
    assert free.ok and report["unsafe_total"] == 0
    assert free.summary["watchdog"]["trips"] == 0
    assert np.linalg.norm(_settled(free.loop, 2.0)) < 1e-3
    # d = [d_beta, d_alpha]: the base tilt about y acts as beta, about x as alpha.
    assert np.allclose(free.loop["disturbance"][-1], tilt[::-1], atol=np.radians(0.05))
    plain, report = run(params, tmp_path, emulator, controller="mpc", duration=8.0, hil=hil)
    assert plain.ok and report["unsafe_total"] == 0
    assert np.linalg.norm(_settled(plain.loop, 2.0)) > 5e-3


class _Counting:
    """A controller that counts its compute calls."""

    def __init__(self, name: str) -> None:
        from stewart.control.factory import make_controller

        self.inner, self.calls = make_controller(name), 0

    def reset(self) -> None:
        self.inner.reset()

    def compute(self, *args):
        self.calls += 1
        return self.inner.compute(*args)


def test_a_ball_knocked_off_at_speed_runs_no_controller_until_rearmed(params, tmp_path,
                                                                       monkeypatch):
    """The ball pushed off the plate at 1.5 m/s: the plate levels, and from then on the
    PC's ticks run neither the observer (its estimate stays where the ball was lost,
    instead of extrapolating for ever) nor the MPC."""
    import stewart.hil.runner

    counting = _Counting("offset-free-mpc")
    monkeypatch.setattr(stewart.hil.runner, "make_controller", lambda *a, **k: counting)
    emulator = EmulatorSettings(ball=(0.0, 0.0), faults=FaultSettings(
        pushes=((1.0, 1.5, 0.0),)))
    result, report = run(params, tmp_path, emulator, duration=2.5)
    assert result.ok and report["counts"]["pushes"] == 1
    loop, link = result.loop, result.link
    n = len(loop["t"])
    armed = link["state"][:n] == State.ARMED
    assert (~armed).sum() >= 150  # most of the 1.5 s after the push
    # gone: off the film (before the push, a stall of a loaded machine may also hold the
    # plate for a few ticks, with the ball still on it)
    gone = ~armed & (loop["t"][:n] >= 1.2)
    assert gone.sum() >= 100 and np.all(link["contact"][:n][gone] == 0)
    assert counting.calls == armed.sum()  # one compute per armed tick, none otherwise
    assert np.all(loop["controller_time"][~armed] == 0)
    assert np.all(np.abs(loop["estimate"][:, [0, 2]]) < 0.3)  # no runaway (was 117 m)
    assert any("paused" in str(x) for x in load_log(result.log_paths[0])["statuses"])


def test_rearm_restarts_the_observer_from_the_measurement(params, tmp_path):
    from stewart.control.factory import make_observer
    from stewart.control.interfaces import Measurement

    emulator = EmulatorSettings(ball=(0.02, 0.0), faults=FaultSettings(lifts=((1.0, 0.3),)))
    result, _ = run(params, tmp_path, emulator, controller="offset-free-mpc", duration=2.5)
    assert result.ok and result.summary["watchdog"]["rearms"] >= 1  # (the lift, and
    # any stall of this shared machine long enough for a hold)
    statuses = [str(x) for x in load_log(result.log_paths[0])["statuses"]]
    rearmed = [int(x.split(":")[0]) for x in statuses if "re-armed" in x]
    assert len(rearmed) == result.summary["watchdog"]["rearms"]
    loop = result.loop
    for k in rearmed:  # each tick of a re-arm starts the observer afresh
        fresh = make_observer("kf").reset(Measurement(t=0.0, ball=loop["measurement"][k]))
        assert np.allclose(loop["estimate"][k], fresh.x, atol=1e-12)
        assert np.allclose(loop["disturbance"][k], fresh.d, atol=1e-12)


def test_tracks_the_square_as_in_sil(params, stewart, tmp_path):
    from stewart.control.factory import make_controller, make_observer, make_reference
    from stewart.control.loop import ControlLoop
    from stewart.validation.sil.plants import ReducedModelPlant

    square = {"reference": "square", "side": 0.08, "side_time": 1.5}
    result, report = run(params, tmp_path, EmulatorSettings(ball=(0.0, 0.0)),
                         controller="pid", duration=7.0, **square)
    d = result.loop
    rms = _rms_after(d, 1.5)  # after the first side: the ball has caught up
    # The same controller on the SIL plant (the same exact reduced model, no link).
    sil = ControlLoop(params, ReducedModelPlant(stewart), make_observer("kf"),
                      make_controller("pid"),
                      make_reference("square", side=0.08, side_time=1.5)).run(7.0).arrays()
    assert rms < 0.02, f"rms tracking error {rms * 1e3:.1f} mm"
    assert abs(rms - _rms_after(sil, 1.5)) < 3e-3
    late = d["t"] >= 1.5  # it really went round: every quadrant's corner was visited
    assert np.all(d["measurement"][late].max(axis=0) > 0.025)
    assert np.all(d["measurement"][late].min(axis=0) < -0.025)
    assert report["unsafe_total"] == 0


def test_every_fault_no_unsafe_command_and_the_loop_recovers(params, tmp_path):
    faults = parse_faults(["all"])
    assert faults.blackouts and faults.lifts and faults.corrupt and faults.garbage
    result, report = run(params, tmp_path, EmulatorSettings(ball=(0.03, 0.02), faults=faults,
                                                            noise=5e-4, seed=4),
                         controller="offset-free-mpc", duration=8.0)
    c = report["counts"]
    for name in ("corrupted", "dropped", "garbage", "outliers", "blackout", "lifted"):
        assert c[name] > 0, name
    assert report["unsafe_total"] == 0, report["unsafe"]
    s = result.summary
    # The blackout and the lift took the servos away from the controller, and gave them back.
    assert s["watchdog"]["trips"] >= 2 and s["watchdog"]["rearms"] >= 2
    states = result.link["state"]
    assert np.any(states == State.HOLD) and np.any(states == State.LEVEL)
    assert s["decoder"]["crc_errors"] > 0
    # Back in control and balancing at the end (in its last second: a stall of this
    # shared machine in the very last ticks may hold the plate for a moment).
    assert np.any(states[-200:] == State.ARMED)
    assert np.linalg.norm(np.array(report["ball"])) < 8e-3
    assert any("re-armed" in str(x) for x in load_log(result.log_paths[0])["statuses"])


def test_an_exception_in_the_loop_still_levels_and_disables(params, tmp_path, monkeypatch):
    import stewart.hil.runner
    from stewart.control.factory import make_controller

    class Exploding:
        def __init__(self) -> None:
            self.inner, self.k = make_controller("pid"), 0

        def reset(self) -> None:
            self.inner.reset()

        def compute(self, *args):
            self.k += 1
            if self.k == 300:
                raise RuntimeError("controller bug")
            return self.inner.compute(*args)

    monkeypatch.setattr(stewart.hil.runner, "make_controller", lambda *a, **k: Exploding())
    with EmulatorThread(params) as emu:
        with pytest.raises(RuntimeError, match="controller bug"):
            run_hil(params, RunSettings(port=emu.path, duration=5.0,
                                        log=tmp_path / "boom.tlog"))
    assert emu.report["enabled"] is False and emu.report["unsafe_total"] == 0
    log = load_log(tmp_path / "boom.tlog")
    # 299 ticks with the controller and the one that raised; on a loaded machine the
    # fail-safe may also have held the plate for some ticks, logged without a controller
    ran = int(np.count_nonzero(log["controller_time"] > 0))
    assert log["complete"] == 1 and ran == 299 and len(log["t"]) >= 299
    assert "controller bug" in str(log["meta"])


def test_no_acknowledgement_nothing_is_enabled(params, tmp_path):
    """A port where nobody answers: the start-up fails and no setpoint is sent."""
    port, path, slave = open_pty()
    try:
        with pytest.raises(HandshakeFailed) as info:
            run_hil(params, RunSettings(port=path, duration=1.0, log=None))
        assert info.value.stage == "ack"
        got = os.read(port.fd, 4096)
        from stewart.hil.protocol import MessageDecoder, ServoSetpoints

        messages = MessageDecoder().feed(got)
        assert messages and not any(isinstance(m, ServoSetpoints) for m in messages)
    finally:
        port.close()
        os.close(slave)


# -- the real commands, as subprocesses ------------------------------------------------------
def _stewart(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "stewart", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _emulate(tmp_path, *extra: str) -> tuple[subprocess.Popen, str]:
    emu = _stewart("emulate", "--pty", "--report", str(tmp_path / "emu.json"), *extra)
    line = emu.stdout.readline()
    assert line.startswith("PTY "), line + emu.stderr.read()
    return emu, line.split()[1]


def _finish(emu: subprocess.Popen, tmp_path) -> dict:
    emu.send_signal(signal.SIGTERM)
    emu.wait(10)
    return json.loads((tmp_path / "emu.json").read_text())


def test_stewart_emulate_and_stewart_hil_processes(tmp_path):
    emu, path = _emulate(tmp_path, "--ball", "0.03", "-0.03", "--faults", "drop=0.01")
    try:
        hil = _stewart("hil", "--port", path, "--controller", "offset-free-mpc",
                       "--duration", "4", "--log", str(tmp_path / "cli.tlog"), "--json")
        out, err = hil.communicate(timeout=60)
    finally:
        report = _finish(emu, tmp_path)
    assert hil.returncode == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["reason"] == "end of run" and summary["loop_ticks"] == 800
    assert report["unsafe_total"] == 0 and report["enabled"] is False
    assert np.linalg.norm(report["ball"]) < 5e-3
    assert "Hz" in err  # the live status line
    plot = subprocess.run([sys.executable, "-m", "stewart", "plot",
                           str(tmp_path / "cli.tlog")], capture_output=True, text=True)
    assert plot.returncode == 0 and (tmp_path / "cli.png").exists()


def _wait_for_rows(path, rows: int = 200, timeout: float = 60.0) -> None:
    """Until the run's log holds ``rows`` ticks (the loop is running): no fixed sleeps."""
    from stewart.control.ticklog import read_chunked_log

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if len(read_chunked_log(path).get("t", ())) >= rows:
                return
        except (OSError, ValueError):
            pass
        time.sleep(0.1)
    raise AssertionError(f"{path} did not reach {rows} ticks in {timeout} s")


def test_sigterm_sigint_and_a_vanishing_port_end_safely(tmp_path):
    # SIGTERM, then SIGINT (Ctrl-C), to stewart hil mid-run: level, disable, log closed.
    emu, path = _emulate(tmp_path)
    try:
        hil = _stewart("hil", "--port", path, "--controller", "pid", "--duration", "30",
                       "--log", str(tmp_path / "term.tlog"), "--quiet")
        _wait_for_rows(tmp_path / "term.tlog")
        hil.send_signal(signal.SIGTERM)
        out, err = hil.communicate(timeout=20)
        assert hil.returncode == 0 and "stopped by SIGTERM" in out, err
        log = load_log(tmp_path / "term.tlog")
        assert log["complete"] == 1 and 200 <= len(log["t"]) < 6000
        # Ctrl-C in a terminal: SIGINT to the whole process group (the log writer too).
        hil = _stewart("hil", "--port", path, "--controller", "pid", "--duration", "30",
                       "--log", str(tmp_path / "int.tlog"), start_new_session=True)
        _wait_for_rows(tmp_path / "int.tlog")
        os.killpg(hil.pid, signal.SIGINT)
        out, err = hil.communicate(timeout=20)
        assert hil.returncode == 0 and "stopped by SIGINT" in out, err
        log = load_log(tmp_path / "int.tlog")
        assert log["complete"] == 1 and "SIGINT" in str(log["meta"])
    finally:
        report = _finish(emu, tmp_path)
    assert report["enabled"] is False and report["unsafe_total"] == 0, report["unsafe"]
    assert report["counts"]["configurations"] == 6  # off, on, off: twice
    # The emulator dies mid-run: the loop ends with "link lost", exit code 3 (the device
    # or the link failed), log kept.
    emu, path = _emulate(tmp_path)
    hil = _stewart("hil", "--port", path, "--controller", "pid", "--duration", "30",
                   "--log", str(tmp_path / "lost.tlog"), "--quiet")
    _wait_for_rows(tmp_path / "lost.tlog")
    emu.kill()
    emu.wait()
    out, err = hil.communicate(timeout=20)
    assert hil.returncode == 3, err
    assert "link lost" in out and "stewart hil: link lost" in err
    log = load_log(tmp_path / "lost.tlog")
    assert log["complete"] == 1 and len(log["t"]) > 100


def test_bench_hil_runs_the_named_observer(tmp_path, capsys):
    """`stewart bench hil --observer mhe` against the emulator process: the summary names
    the observer, counts the ticks of the run and reports the loop's tick percentiles."""
    from stewart.cli import main

    rc = main(["bench", "hil", "--duration", "2", "--observer", "mhe", "--out",
               str(tmp_path), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["observer"] == "mhe" and summary["controller"] == "offset-free-mpc"
    assert 300 <= summary["ticks"] <= 401
    tick = summary["loop_tick_us"]
    assert 0 < tick["median"] <= tick["p99"] <= tick["max"]
    assert summary["unsafe_total"] == 0
    assert (tmp_path / "summary.json").exists() and (tmp_path / "latency.png").exists()


def test_kill_9_of_stewart_hil_the_firmware_watchdog_levels_and_disables(tmp_path):
    """`kill -9` of stewart hil mid-run leaves no PC to level the plate: the emulator's own
    watchdog (PROTOCOL.md 9.7, 250 ms by default) slews to the safe pose (the level pose
    the PC sent before enabling), disables the servos, reports FAULT and keeps streaming;
    the next PC finds it so on the port."""
    from stewart.hil.protocol import Acknowledgement, BallMeasurement, Status
    from stewart.hil.transport import open_port

    emu, path = _emulate(tmp_path)
    fault, off = None, 0
    try:
        hil = _stewart("hil", "--port", path, "--controller", "pid", "--duration", "30",
                       "--log", str(tmp_path / "killed.tlog"), "--quiet")
        _wait_for_rows(tmp_path / "killed.tlog")
        hil.send_signal(signal.SIGKILL)
        hil.wait()
        link = Link(open_port(path, exclusive=False))
        deadline = time.monotonic() + 30  # (a bound on the test, not on the firmware)
        while time.monotonic() < deadline and not (fault is not None and off >= 10):
            got = link.receive(1.0)
            if got is None:
                continue
            msg = got[1]
            if isinstance(msg, Acknowledgement) and msg.acked_type == 0:
                fault = msg
            elif isinstance(msg, BallMeasurement) and fault is not None:
                off += not msg.servos_enabled
        link.close()
    finally:
        report = _finish(emu, tmp_path)
    assert fault is not None and fault.status == Status.FAULT and not fault.servos_enabled
    assert fault.acked_seq == 0 and fault.streaming and off >= 10  # it goes on streaming
    assert report["counts"]["watchdog"] == 1 and report["fault"] and not report["enabled"]
    event = report["watchdog"][0]
    assert event["quiet_s"] >= 0.25  # never before watchdog_ms
    # at the safe pose, reached at the servos' speed within 1 s of periods (200 at 200 Hz)
    assert event["deviation_rad"] < 1e-3 and event["periods"] <= 201
    assert report["unsafe_total"] == 0
