"""Units of the hardware link: servo map, command guard, watchdog, transport, log file."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from stewart.control.ticklog import CHANNELS, TickLog, load_log, read_chunked_log
from stewart.exceptions import InputError
from stewart.hil.emulator.terminal import open_pty
from stewart.hil.errors import LinkLost
from stewart.hil.failsafe import (
    CLAMPED,
    NONFINITE,
    SLEWED,
    UNREACHABLE,
    CommandGuard,
    FailSafeSettings,
    State,
    Watchdog,
)
from stewart.hil.logwriter import ChunkedLogWriter
from stewart.hil.protocol import BallMeasurement, ServoSetpoints
from stewart.hil.runner import RunSettings
from stewart.hil.servo_map import ServoChannel, ServoMap, load_servo_map
from stewart.hil.transport import Link, open_port


# -- servo map ------------------------------------------------------------------------------
def test_servo_map_round_trip_and_the_documented_formula(params):
    m = ServoMap(tuple(ServoChannel(sign=s, zero=math.radians(z), scale=k, fw_min=-1.3,
                                    fw_max=1.3)
                       for s, z, k in [(1, 2, 1.0), (-1, -3, 1.1), (1, 0, 0.9), (-1, 1, 1.0),
                                       (1, -1, 1.05), (-1, 0, 0.95)]))
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, 6)
    off = rng.uniform(-0.05, 0.05, 6)
    fw = m.to_firmware(q, off)
    # firmware = zero + sign * scale * (q - offset), written out per servo:
    for i, c in enumerate(m.channels):
        assert fw[i] == pytest.approx(c.zero + c.sign * c.scale * (q[i] - off[i]))
    assert np.allclose(m.to_physical(fw, off), q, atol=1e-14)
    low, high = m.crank_limits(params)
    assert np.all(low >= params.servo.angle_min) and np.all(high <= params.servo.angle_max)


def test_default_map_file_and_bad_files(tmp_path, params):
    m = load_servo_map()
    assert [c.sign for c in m.channels] == [1, -1, 1, -1, 1, -1]
    bad = tmp_path / "bad.toml"
    bad.write_text("[[servo]]\nsign = 1\nmin_deg = -70\nmax_deg = 70\n")
    with pytest.raises(InputError, match="six"):
        load_servo_map(bad)
    bad.write_text(("[[servo]]\nsign = 2\nmin_deg = -70\nmax_deg = 70\n") * 6)
    with pytest.raises(InputError, match=r"servo 1.*sign = 2"):
        load_servo_map(bad)
    assert np.array_equal(params.servo_zero_offsets_array, np.zeros(6))  # uncalibrated


# -- command guard --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def guard(params):
    return CommandGuard(params, load_servo_map(), FailSafeSettings(), 0.005)


def test_guard_levels_the_plate_in_the_world_on_a_tilted_base(params, kin):
    """The guard's level pose (the exit's, the watchdog's) cancels a calibrated base tilt."""
    from stewart import geometry as geo
    from stewart.kinematics.analytic import analytic_ik

    untilted = CommandGuard(params, load_servo_map(), FailSafeSettings(), 0.005)
    home = analytic_ik(params, geo.home_pose(params)).servo_angles[0]
    np.testing.assert_allclose(untilted.level, home, atol=1e-12)
    tilt = (0.012, -0.009)                      # [rad]: Ry(tilt_y) Rx(tilt_x)
    tilted = params.with_changes(base_tilt=tilt)
    guard = CommandGuard(tilted, load_servo_map(), FailSafeSettings(), 0.005)
    fk = kin.forward(guard.level)
    assert fk.found
    plate_in_base = geo.rotation_matrix(*fk.pose[3:6])
    base_in_world = geo.rotation_matrix(tilt[0], tilt[1], 0.0)
    normal_in_world = base_in_world @ plate_in_base @ np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(normal_in_world, [0.0, 0.0, 1.0], atol=1e-9)
    assert np.max(np.abs(guard.level - home)) > 1e-3      # it did move the cranks
    guard.reset()
    out, _ = guard.toward_level()
    np.testing.assert_allclose(out, guard.level, atol=0)


def test_guard_nonfinite_clamp_slew_unreachable(guard, params, kin):
    guard.reset()
    level = guard.level
    out, flags = guard(np.array([np.nan, 0, 0, 0, 0, 0]))
    assert flags == NONFINITE and np.array_equal(out, level)
    step = guard.max_step
    assert step == pytest.approx(0.8 * params.servo.max_speed * 0.005)
    target = level + np.array([0.5, -0.25, 0, 0, 0, 0.1])
    out, flags = guard(target)
    assert flags & SLEWED and not flags & CLAMPED
    assert np.max(np.abs(out - level)) == pytest.approx(step)
    # Same direction as asked: the step is parallel to target - level.
    d = out - level
    assert np.allclose(d / np.linalg.norm(d), (target - level) / np.linalg.norm(target - level))
    guard.reset()
    far = level.copy()
    far[2] = 5.0
    out, flags = guard(far)
    assert flags & CLAMPED and np.all(out <= guard.high + 1e-12)
    # Walk servo 1 up alone: the guard stops where the mechanism stops assembling.
    guard.reset()
    up = level.copy()
    up[0] = params.servo.angle_max
    seen = 0
    for _ in range(200):
        out, flags = guard(up)
        seen |= flags
    assert seen & UNREACHABLE
    assert kin.forward(guard.last).found  # what it holds does assemble (independent FK)
    assert not kin.forward(up).found


# -- watchdog -------------------------------------------------------------------------------
def test_watchdog_state_machine():
    w = Watchdog(FailSafeSettings(watchdog_timeout=0.02, level_after=0.1, rearm_ticks=5,
                                  contact_loss_ticks=3))
    for k in range(5):
        w.measurement(0.005 * k, True, True)
    assert w.state == State.ARMED and w.take_rearmed() and not w.take_rearmed()
    t = 0.02
    assert w.check(t + 0.0199) == State.ARMED
    assert w.check(t + 0.0201) == State.HOLD
    assert w.check(t + 0.1199) == State.HOLD
    assert w.check(t + 0.1201) == State.LEVEL
    for k in range(4):
        w.measurement(0.2 + 0.005 * k, True, True)
    assert w.state == State.LEVEL
    w.measurement(0.22, True, True)
    assert w.state == State.ARMED and w.trips == 1 and w.rearms == 1
    w.measurement(0.225, False, False)
    w.measurement(0.230, False, False)
    assert w.state == State.ARMED
    w.measurement(0.235, False, False)
    assert w.state == State.LEVEL and w.trips == 2
    with pytest.raises(InputError, match="watchdog_timeout"):
        FailSafeSettings(watchdog_timeout=0.001)


# -- transport ------------------------------------------------------------------------------
def test_link_over_a_pty_and_a_vanishing_peer():
    master, path, slave = open_pty()
    link = Link(open_port(path))
    peer = Link(master)
    try:
        m = BallMeasurement(timestamp_us=5, x=0.01, y=-0.02, contact=True)
        peer.send(m)
        got = link.receive(1.0)
        assert got is not None and got[1].x == pytest.approx(0.01)
        timeouts = _record_reads(link)
        t0 = time.perf_counter()
        assert link.receive(0.02) is None  # a blocking read that times out ...
        waited = time.perf_counter() - t0
        # ... never early (how late is the scheduler's business, not asserted), and by
        # sleeping in the read: its first read blocks for the whole timeout
        assert waited >= 0.02
        assert 0.0 < timeouts[0] <= 0.02 and len(timeouts) <= 3
        link.send(ServoSetpoints(angles=(0.1,) * 6, reply_to=3))
        back = peer.receive(1.0)
        assert back is not None and back[1].reply_to == 3
    finally:
        master.close()
        os.close(slave)
    with pytest.raises(LinkLost):
        link.receive(0.5)
    link.close()


def _record_reads(link: Link) -> list[float]:
    """Wrap ``link``'s port reads: the list of the timeouts they were called with [s]."""
    timeouts: list[float] = []
    read = link._read_some

    def recorded(timeout: float) -> bytes:
        timeouts.append(timeout)
        return read(timeout)

    link._read_some = recorded  # type: ignore[method-assign]
    return timeouts


def test_busy_wait_link_spins_but_keeps_time_and_delivers():
    master, path, slave = open_pty()
    link = Link(open_port(path), busy_wait=True)
    peer = Link(master)
    try:
        timeouts = _record_reads(link)
        t0 = time.perf_counter()
        assert link.receive(0.03) is None               # nothing: back at the deadline ...
        assert time.perf_counter() - t0 >= 0.03          # (never early)
        # ... having spun, not slept: every read of the wait polled without blocking, and
        # it read again until the deadline (at least twice: before and at the deadline).
        # Counting reads, not CPU time: a loaded machine takes CPU time from a spinning
        # thread, but it cannot make it block.
        assert len(timeouts) >= 2 and all(t == 0.0 for t in timeouts)
        threading.Timer(0.01, lambda: peer.send(BallMeasurement(
            timestamp_us=7, x=0.02, y=0.0, contact=True))).start()
        got = link.receive(1.0)
        assert got is not None and got[1].x == pytest.approx(0.02)
    finally:
        master.close()
        os.close(slave)
    link.close()
    with pytest.raises(InputError, match="throttled"):
        RunSettings(port="x", busy_wait=True, realtime=10)


def test_socket_url_sets_tcp_nodelay():
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    conns = []
    threading.Thread(target=lambda: conns.append(server.accept()[0]), daemon=True).start()
    port = open_port(f"socket://127.0.0.1:{server.getsockname()[1]}")
    try:
        assert port._socket.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY) == 1
        link = Link(port)
        time.sleep(0.05)
        conns[0].sendall(Link.frame(BallMeasurement(timestamp_us=1, x=0, y=0, contact=True)))
        got = link.receive(1.0)
        assert got is not None and got[1].contact
        conns[0].close()
        with pytest.raises(LinkLost):
            link.receive(0.5)
    finally:
        port.close()
        server.close()
    with pytest.raises(InputError, match="cannot open serial port"):
        open_port("/dev/does-not-exist")


# -- crash-surviving log ---------------------------------------------------------------------
def test_chunked_log_round_trip_and_a_cut_tail(tmp_path):
    log = TickLog(500)
    writer = ChunkedLogWriter(tmp_path / "a.tlog", {"loop": log}, {"run": 1}, interval=0.01)
    for k in range(300):
        log.record(t=k * 0.005, measurement=(k, -k), valid=1)
        if k == 100:
            log.statuses.append((k, "hello"))
            time.sleep(0.05)  # the writer thread flushes meanwhile
    writer.close({"done": True})
    data = load_log(tmp_path / "a.tlog")
    assert data["complete"] == 1 and len(data["t"]) == 300
    assert np.array_equal(data["measurement"][:, 0], np.arange(300))
    assert set(CHANNELS) <= set(data) and list(data["statuses"]) == ["100:hello"]
    assert '"done": true' in str(data["meta"]) and '"run": 1' in str(data["meta"])
    raw = (tmp_path / "a.tlog").read_bytes()
    (tmp_path / "cut.tlog").write_bytes(raw[:-5])  # the last block (meta) cut
    cut = read_chunked_log(tmp_path / "cut.tlog")
    assert cut["complete"] == 0 and len(cut["t"]) == 300
    (tmp_path / "cut.tlog").write_bytes(raw[:-200])  # into the last chunk of rows
    cut = read_chunked_log(tmp_path / "cut.tlog")
    assert cut["complete"] == 0 and len(cut["t"]) == 101  # the chunk written at k = 100
    assert np.array_equal(cut["measurement"][:, 0], np.arange(101))


_KILLED_RUN = """
import sys, time
from stewart.control.ticklog import TickLog
from stewart.hil.logwriter import ChunkedLogWriter
log = TickLog(100000, shared=True)
w = ChunkedLogWriter(sys.argv[1], {"loop": log}, interval=0.05)
k = 0
while True:
    log.record(t=k * 0.005, measurement=(k, 0), valid=1)
    k += 1
    if k == 500:
        log.statuses.append((k, "half way"))
    if k % 200 == 0:
        print(k, flush=True)
    time.sleep(0.0002)
"""


def test_a_killed_run_keeps_every_row_it_recorded(tmp_path):
    path = tmp_path / "killed.tlog"
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_RUN, str(path)],
                            stdout=subprocess.PIPE, text=True)
    for _ in range(5):
        written = int(proc.stdout.readline())
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:  # the writer process finishes on its own
        data = read_chunked_log(path)
        if "died" in str(data["meta"]):
            break
        time.sleep(0.05)
    assert "died" in str(data["meta"]) and data["complete"] == 1
    n = len(data["t"])
    assert n >= written  # every row up to the kill, not only up to the last chunk
    assert np.array_equal(data["measurement"][:, 0], np.arange(n))
    assert list(data["statuses"]) == ["500:half way"]


def test_shared_log_is_readable_from_another_process_and_released(tmp_path):
    log = TickLog(50, shared=True)
    for k in range(20):
        log.record(t=k, valid=1)
    log.statuses.append((3, "x" * 500))  # truncated to its slot
    other = TickLog.attach(log.layout())
    assert other.n == 20 and np.array_equal(other.data["t"][:20, 0], np.arange(20))
    assert other.shared_statuses()[0][0] == 3
    other.release(unlink=False)
    log.release()
    assert log.arrays()["t"].tolist() == list(range(20))  # copied out before freeing


# -- replay and the command line -------------------------------------------------------------
def test_replay_puts_the_plate_and_the_ball_where_the_log_says(stewart, kin, params, tmp_path):
    import pinocchio as pin

    from stewart import geometry as geo
    from stewart.hil.replay import replay_configurations, write_replay
    from stewart.kinematics.analytic import analytic_ik

    poses = np.repeat(geo.home_pose(params)[None], 40, axis=0)
    poses[:, 3] = np.linspace(0, 0.1, 40)
    servo = analytic_ik(params, poses).servo_angles
    ball = np.column_stack([np.linspace(-0.05, 0.05, 40), np.full(40, 0.02)])
    log = {"servo_angles": servo, "measurement": ball}
    frames = replay_configurations(stewart, log, fps=50)  # every 4th tick
    assert len(frames) == 10
    data = stewart.model.createData()
    q = frames[-1]
    pin.framesForwardKinematics(stewart.model, data, q)
    plate = data.oMf[stewart.frame_ids["plate"]]
    assert np.allclose(stewart.plate_pose(q), poses[36], atol=1e-6)
    ball_centre = plate.actInv(q[stewart.index.ball_q][:3])
    assert np.allclose(ball_centre[:2], ball[36], atol=1e-9)
    path = write_replay(stewart, log, tmp_path / "r.html", fps=50)
    assert path.stat().st_size > 10_000


def test_cli_bad_input_names_the_value(tmp_path, capsys):
    from stewart.cli import main

    assert main(["emulate", "--faults", "drop=0.9", "--duration", "0.1"]) == 2
    assert "drop" in capsys.readouterr().err
    assert main(["emulate", "--faults", "wobble=1"]) == 2
    assert "allowed corrupt" in capsys.readouterr().err
    assert main(["hil", "--port", "/dev/nonexistent-port", "--no-log", "--quiet"]) == 2
    assert "cannot open serial port" in capsys.readouterr().err
    assert main(["hil", "--port", "x", "--baud", "9600", "--no-log"]) == 2
    assert "cannot keep 200 Hz" in capsys.readouterr().err
