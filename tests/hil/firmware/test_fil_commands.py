"""The new-platform path against the firmware in the loop: ``stewart servo``, ``stewart
collect`` and ``stewart hil --experiment stabilise``, each as a user runs it, on the pty of
``fil_platform.py`` (the firmware's core on the host, ``fw_host``, with the ball physics).

The harness judges what the firmware did (the pulses in effect every tick, the setpoints it
refused, its own counters); each command's own output says what it found. The same commands
run against the emulator in tests/hil/test_servo_setup.py, test_collect_e2e.py and
test_experiments.py.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
from fil_platform import SERVO_CENTRE_US, SERVO_US_PER_DEG, PlatformProcess
from fw_project import (
    CLI_MODULE,
    Kinematics,
    analytic_ik,
    build_model,
    geometry,
    load_params,
    load_servo_map,
)

#: The firmware's command limits (servo_table.c: -75 .. +75 degrees), as pulses [0.5 us].
PULSE_LIMITS = tuple(2 * (SERVO_CENTRE_US + s * 75.0 * SERVO_US_PER_DEG) for s in (-1, 1))


def stewart(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """``stewart ARGS`` as a user runs it (its own process)."""
    return subprocess.run([sys.executable, "-m", CLI_MODULE, *args], capture_output=True,
                          text=True, timeout=timeout)


def pulses_within_the_firmware_limits(report: dict) -> bool:
    pulses = np.array(report["log"]["pulses"], float)
    on = np.array(report["log"]["on"], bool)
    return bool(np.all((pulses[on] >= PULSE_LIMITS[0]) & (pulses[on] <= PULSE_LIMITS[1])))


def test_servo_setup_writes_the_map_and_the_firmware_moves_one_servo(firmware_host, tmp_path):
    written = tmp_path / "servos.toml"
    with PlatformProcess(tmp_path) as platform:
        run = stewart("servo", "--port", platform.path, "--servo", "3", "--angle-deg", "5",
                      "--hold", "0.3", "--sign", "3=-1", "--zero", "3=1.5", "--write",
                      str(written), "--json")
        report = platform.stop()
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert out["ok"] and out["written"] == [str(written)]
    found, start = load_servo_map(written).channels, load_servo_map().channels
    assert found[2].sign == -1 and np.degrees(found[2].zero) == pytest.approx(1.5)
    assert [c.sign for k, c in enumerate(found) if k != 2] == \
        [c.sign for k, c in enumerate(start) if k != 2]
    # the firmware's own limits are the map's, and nothing outside them reached the servos
    assert [(c.fw_min, c.fw_max) for c in found] == [(c.fw_min, c.fw_max) for c in start]
    fw = report["firmware"]
    assert fw["stats"]["setpoints_refused"] == 0 and report["unsafe_total"] == 0
    assert pulses_within_the_firmware_limits(report)
    # servo 3 went to firmware angle 5 degrees (the others held), then all back to level
    pulses = np.array(report["log"]["pulses"], float)
    target = 2 * (SERVO_CENTRE_US + 5.0 * SERVO_US_PER_DEG)
    assert np.any(pulses[:, 2] == target)
    assert np.all(pulses[pulses[:, 2] == target][:, [0, 1, 3, 4, 5]] == 2 * SERVO_CENTRE_US)
    assert not report["log"]["on"][-1] and fw["state"] == 0


def test_servo_setup_refuses_a_move_past_the_firmware_limit(firmware_host, tmp_path):
    with PlatformProcess(tmp_path) as platform:
        run = stewart("servo", "--port", platform.path, "--servo", "2", "--angle-deg", "80",
                      "--hold", "0.2", "--json")
        report = platform.stop()
    assert run.returncode == 2, (run.stdout, run.stderr)
    assert report["firmware"]["stats"]["setpoints_refused"] == 0
    assert pulses_within_the_firmware_limits(report)
    assert report["unsafe_total"] == 0


def test_collect_plays_a_short_design_and_finds_level_rows(firmware_host, tmp_path):
    params = load_params()
    kin = Kinematics(build_model(params))
    poses = np.tile(geometry.home_pose(params), (3, 1))
    poses[:, 3:5] = np.radians([[2.0, 0.0], [0.0, -2.5], [-1.5, 1.5]])
    commanded = analytic_ik(params, poses).servo_angles
    design, readings = tmp_path / "design.csv", tmp_path / "readings.csv"
    rows = [["pose", "x", "y", "z", "alpha_deg", "beta_deg", "gamma_deg"]]
    with design.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["kind", *(f"q{i}_deg" for i in range(1, 7))])
        for k, q in enumerate(commanded, start=1):
            writer.writerow(["pose", *np.degrees(q)])
            fk = kin.forward(q)  # the jig reads the pose the firmware's servos put in place
            rows.append([k, *fk.pose[:3], *np.degrees(fk.pose[3:])])
    with readings.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    data = tmp_path / "data.csv"
    # the ball put near the level row's spot, and half a second still is enough: the
    # shorter the closed loop of the level row, the less a loaded machine can upset it
    with PlatformProcess(tmp_path, "--ball", "0.005", "0.0") as platform:
        run = stewart("collect", "--port", platform.path, "--design", str(design),
                      "--readings", str(readings), "--level", "1", "--level-yaw-deg", "0",
                      "--still-time", "0.5", "--film-auto", "--settle", "0.2",
                      "--out", str(data))
        report = platform.stop()
    assert run.returncode == 0, run.stdout + run.stderr
    with data.open() as f:
        kinds = [r["kind"] for r in csv.DictReader(line for line in f if not line.startswith("#"))]
    assert kinds.count("pose") == 3 and kinds.count("level") == 1, kinds
    fw = report["firmware"]
    assert fw["stats"]["setpoints_refused"] == 0 and report["unsafe_total"] == 0
    assert pulses_within_the_firmware_limits(report)
    assert not report["log"]["on"][-1] and fw["state"] == 0


def test_the_stabilise_experiment_centres_the_ball(firmware_host, tmp_path):
    log = tmp_path / "run.tlog"
    with PlatformProcess(tmp_path, "--ball", "0.03", "-0.02") as platform:
        run = stewart("hil", "--port", platform.path, "--experiment", "stabilise",
                      "--duration", "6", "--log", str(log), "--quiet")
        report = platform.stop()
    assert run.returncode == 0, run.stdout + run.stderr
    assert "Stabilisation" in run.stdout and "this run" in run.stdout
    metrics = json.loads(log.with_suffix(".metrics.json").read_text())
    assert metrics
    assert np.linalg.norm(report["ball"]) < 3e-3, report["ball"]
    assert report["unsafe_total"] == 0 and report["firmware"]["stats"]["watchdog_trips"] == 0
    assert pulses_within_the_firmware_limits(report)
