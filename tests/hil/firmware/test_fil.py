"""Firmware in the loop: the firmware's core on the host (``fw_host``: real 5 ms ticks, a
simulated film and ADC), its servos and film driven by the ball physics of
``fil_platform.py``, and ``stewart hil`` on the other end of the line.

The harness is the independent judge: the pulses the servos got (the emulator's safety
monitor, the timeline of the firmware's own watchdog), the ball's true position, and what
the firmware received and sent as the PC's own decoder reads it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np
from fil_platform import PlatformProcess
from fw_project import (
    CLI_MODULE,
    RunSettings,
    State,
    Status,
    load_params,
    read_chunked_log,
    run_hil,
)

CONFIG = 0x43
LEVEL = 3000  # the level pose's pulses: firmware angle 0 on every servo [0.5 us counts]
MAX_STEP = 54  # the firmware's slew, 2.70 degrees per tick, at 10 us per degree [0.5 us]
WATCHDOG_TICKS = 50  # Configuration.watchdog_ms = 250 ms


def run_pc(path: str, tmp_path, **kw):
    return run_hil(load_params(), RunSettings(port=path, log=tmp_path / "run.tlog", **kw))


def acks(report: dict) -> list[tuple[int, int, int, int]]:
    """(acked_type, status, servos_enabled, streaming) of every acknowledgement sent."""
    return [(a[1], a[3], a[4], a[5]) for a in report["acks"]]


def test_offset_free_mpc_balances_the_ball(firmware_host, tmp_path):
    with PlatformProcess(tmp_path, "--ball", "0.04", "-0.03") as platform:
        result = run_pc(platform.path, tmp_path, controller="offset-free-mpc", duration=5.0)
        report = platform.stop()
    assert result.ok and result.reason == "end of run"
    assert report["released"] and report["unsafe_total"] == 0, report["unsafe"]
    assert report["checked"] > 900
    final = np.linalg.norm(report["ball"])
    assert final < 3e-3, f"ball {final * 1e3:.1f} mm from the centre"
    # configured off, enabled, disabled with streaming off: three acknowledged configurations
    assert acks(report) == [(CONFIG, Status.OK, 0, 1), (CONFIG, Status.OK, 1, 1),
                            (CONFIG, Status.OK, 0, 0)]
    fw = report["firmware"]
    assert fw["state"] == 0 and fw["stats"]["watchdog_trips"] == 0
    assert fw["rx_errors"] == report["to_firmware_errors"] == 0
    assert fw["stats"]["setpoints"] == len(report["setpoints"]) > 900
    assert fw["film_violations"] == 0  # no drive pattern ever shorted an electrode


def test_link_faults_cost_frames_not_safety(firmware_host, tmp_path):
    faults = "corrupt=0.03,drop=0.02,garbage=0.03,blackout=2.0:0.1,lift=4.0:0.15,outlier=0.01"
    with PlatformProcess(tmp_path, "--ball", "0.03", "0.02", "--faults", faults,
                         "--seed", "3") as platform:
        result = run_pc(platform.path, tmp_path, controller="offset-free-mpc", duration=8.0)
        report = platform.stop()
    c = report["counts"]
    for name in ("corrupted", "dropped", "garbage", "blackout", "lifted", "outliers"):
        assert c[name] > 0, name
    assert result.ok and report["unsafe_total"] == 0, report["unsafe"]
    # the blackout and the lift took the servos from the controller, and gave them back
    s = result.summary
    assert s["watchdog"]["trips"] >= 2 and s["watchdog"]["rearms"] >= 2
    assert result.link["state"][-1] == State.ARMED
    # the firmware counted exactly the bad frames the PC's decoder finds in what reached it
    fw = report["firmware"]
    assert fw["rx_errors"] == report["to_firmware_errors"] > 0
    # 100 ms without setpoints is the PC's watchdog's business, not the firmware's (250 ms)
    assert fw["stats"]["watchdog_trips"] == 0
    assert np.linalg.norm(report["ball"]) < 8e-3


def watchdog_timeline(report: dict, last_setpoint: int) -> dict:
    """Check the firmware watchdog's pulses after the last setpoint it received (hold, slew to
    the level pose at the slew limit, hold it, off) and return where each phase began."""
    on = np.array(report["log"]["on"])
    pulses = np.array(report["log"]["pulses"])
    k = last_setpoint + 2  # applied at the next tick, in the plant's log one entry later
    held = pulses[k]
    assert on[k]
    move = k
    while on[move] and np.array_equal(pulses[move], held):
        move += 1
    # held for watchdog_ms after the last setpoint, never less (one tick of alignment). The
    # watchdog runs on the firmware's clock; a host build that falls a whole period behind
    # on a loaded machine skips that period (its "overruns"), which then has no log entry.
    skipped = int(report["firmware"].get("overruns", 0))
    assert move - last_setpoint >= WATCHDOG_TICKS - 1 - skipped, (move, last_setpoint, skipped)
    assert move - last_setpoint <= WATCHDOG_TICKS + 3
    # then every servo slews to the level pose, at most the slew limit per tick
    at = move
    while on[at] and not np.all(pulses[at] == LEVEL):
        step = np.abs(pulses[at] - pulses[at - 1])
        assert np.all(step <= MAX_STEP + 1), step
        assert np.all(np.abs(pulses[at] - LEVEL) <= np.abs(pulses[at - 1] - LEVEL))
        at += 1
    assert np.all(pulses[at] == LEVEL), "the servos were switched off away from the level pose"
    off = at
    while on[off]:
        off += 1
    assert off - at >= 10  # the level pose held while the servos catch up, then off
    assert off - move <= 200  # all within the watchdog's second
    assert not on[off:].any()  # and off for good
    return {"move": move, "level": at, "off": off}


def fault_tick(report: dict) -> int:
    (fault,) = [a[0] for a in report["acks"] if a[1] == 0 and a[3] == Status.FAULT]
    return fault


def test_a_long_blackout_makes_the_firmware_level_disable_and_report(firmware_host, tmp_path):
    with PlatformProcess(tmp_path, "--faults", "blackout=2.0:0.6") as platform:
        result = run_pc(platform.path, tmp_path, controller="offset-free-mpc", duration=4.0)
        report = platform.stop()
    assert report["unsafe_total"] == 0, report["unsafe"]
    fault = fault_tick(report)
    last = max(t for t, *_ in report["setpoints"] if t < fault)
    phases = watchdog_timeline(report, last)
    assert abs(fault - phases["off"]) <= 2
    fw = report["firmware"]
    assert fw["stats"]["watchdog_trips"] == 1
    # the FAULT report itself was lost in the blackout; the PC saw the servos off in the
    # measurements after it, ended the run (exit code 3 from stewart hil) and sent no more
    # than what was on its way; the firmware applied none of it
    assert not result.ok and result.reason.startswith("firmware fault"), result.reason
    late = [t for t, *_ in report["setpoints"] if t > fault]
    assert len(late) <= 3 and fw["stats"]["setpoints_ignored"] == len(late)
    m = report["measurements"]
    after = [f for t, f in zip(m["tick"], m["flags"], strict=True) if t > fault + 1]
    assert after and not any(f & 2 for f in after)  # streaming on, servos off
    # the PC's exit configuration cleared the fault
    assert acks(report)[-1] == (CONFIG, Status.OK, 0, 0)
    assert fw["state"] == 0


def test_the_pc_killed_with_sigkill_the_firmware_levels_and_disables(firmware_host, tmp_path):
    with PlatformProcess(tmp_path, "--ball", "0.02", "0.02") as platform:
        log = tmp_path / "killed.tlog"
        pc = subprocess.Popen([sys.executable, "-m", CLI_MODULE, "hil", "--port", platform.path,
                               "--duration", "30", "--log", str(log), "--quiet"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                              start_new_session=True)
        try:
            _wait_for_rows(log, 300)
            pc.kill()
            pc.wait(10)
            platform.wait_for("FAULT", 20.0)
            platform.wait_for("SERVOS-OFF", 20.0)
        finally:
            try:
                os.killpg(pc.pid, signal.SIGKILL)  # its log writer, if still there
            except ProcessLookupError:
                pass
        report = platform.stop()
    assert report["unsafe_total"] == 0, report["unsafe"]
    fault = fault_tick(report)
    last = max(t for t, *_ in report["setpoints"])
    assert last < fault
    phases = watchdog_timeline(report, last)
    assert abs(fault - phases["off"]) <= 2
    m = report["measurements"]
    after = [f for t, f in zip(m["tick"], m["flags"], strict=True) if t > fault + 1]
    assert after and not any(f & 2 for f in after)  # streaming on, servos off
    assert report["firmware"]["stats"]["watchdog_trips"] == 1


def _wait_for_rows(path, rows: int, timeout: float = 90.0) -> None:
    """Until the PC's log holds ``rows`` ticks (its loop is running)."""
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if len(read_chunked_log(path).get("t", ())) >= rows:
                return
        except (OSError, ValueError):
            pass
        time.sleep(0.1)
    raise AssertionError(f"{path} did not reach {rows} ticks in {timeout} s")
