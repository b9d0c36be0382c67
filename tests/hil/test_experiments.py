"""``stewart hil --experiment``: the thesis's hardware experiments against the emulator.

Each experiment runs on the emulator in a thread of this process over a pty; its figures
must be what the metric functions give on the saved log, and the JSON beside the log must
hold them. One run goes through the real commands (``stewart emulate --pty`` and ``stewart
hil --experiment``) and ``stewart replay LOG --metrics``.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from stewart.control.log_metrics import obstacle_row, offset_free_row, stabilisation_row
from stewart.control.settings_file import DEFAULT_SETTINGS
from stewart.control.ticklog import load_log
from stewart.hil.emulator.settings import EmulatorSettings
from stewart.hil.experiments import EXPERIMENTS, experiment, jsonable, run_experiment
from stewart.hil.runner import RunSettings
from tests.hil.test_hil_e2e import EmulatorThread, _emulate, _finish, _stewart


def _run(params, tmp_path, name, emulator=None, **kw):
    exp = experiment(name)
    with EmulatorThread(params, emulator) as emu:
        s = RunSettings(port=emu.path, log=tmp_path / f"{name}.tlog",
                        controller=exp.controller, observer=exp.observer,
                        reference=exp.reference or "center",
                        duration=kw.pop("duration", exp.duration), **kw)
        done = run_experiment(params, s, exp)
    return done, emu.report


def _same_as_saved(done, exp):
    """The printed figures are the metric functions' on the saved log, and in the JSON."""
    tlog = load_log(done.run.log_paths[0])
    again = exp.measure(tlog, DEFAULT_SETTINGS)
    assert json.dumps(jsonable(again)) == json.dumps(jsonable(done.metrics))
    saved = json.loads(done.metrics_path.read_text())
    assert saved["experiment"] == exp.name and saved["metrics"] == jsonable(done.metrics)
    assert done.metrics_path.name.endswith(".metrics.json")
    assert "thesis (HIL)" in done.table or not exp.thesis


def test_stabilise_measures_table_one_on_the_emulator(params, tmp_path):
    done, report = _run(params, tmp_path, "stabilise", EmulatorSettings(ball=(0.04, -0.03)))
    assert done.run.ok and report["unsafe_total"] == 0
    m = done.metrics
    assert m["released at mm"] == pytest.approx([40.0, -30.0], abs=1.0)
    for axis in "xy":
        assert 0.1 < m[f"RT {axis} s"] < 2.0 and 0.2 < m[f"ST {axis} s"] < 4.0
        assert 0.0 <= m[f"PO {axis} %"] < 30.0
    _same_as_saved(done, EXPERIMENTS["stabilise"])
    assert m == stabilisation_row(load_log(done.run.log_paths[1]))  # the NPZ too


def test_square_tracks_after_the_first_lap(params, tmp_path):
    done, report = _run(params, tmp_path, "square", duration=8.0)
    assert done.run.ok and report["unsafe_total"] == 0
    assert 0.0 < done.metrics["mean |e| mm"] < done.metrics["max |e| mm"] < 40.0
    _same_as_saved(done, EXPERIMENTS["square"])


def test_offset_free_finds_the_base_tilt_with_the_vi_c1_schedule(params, tmp_path):
    tilt = (0.01, 0.007)   # VI-B: the surface the thesis's platform stood on [rad]
    done, report = _run(params, tmp_path, "offset-free",
                        EmulatorSettings(ball=(0.03, -0.02), base_tilt=tilt))
    assert done.run.ok and report["unsafe_total"] == 0
    m = done.metrics
    _same_as_saved(done, EXPERIMENTS["offset-free"])
    assert m == offset_free_row(load_log(done.run.log_paths[0]))
    misses = done.run.summary["latency"]["misses"]
    if misses > 20:   # a loaded host: late ticks shake the ball and the estimate
        pytest.skip(f"{misses} ticks over 4 ms: the figures measure the host, not the loop")
    # (the estimate's order is [d_beta, d_alpha]: the tilt about y, then about x)
    assert m["d final rad"] == pytest.approx(tilt[::-1], abs=2e-3)
    assert m["|e| < 2 mm from s"] < 6.0
    assert m["final rms |e| mm"] < 3.0


def test_obstacle_hops_across_the_keep_out_circle(params, tmp_path):
    done, report = _run(params, tmp_path, "obstacle", EmulatorSettings(ball=(0.07, 0.02)),
                        duration=9.0)
    assert done.run.ok and report["unsafe_total"] == 0
    m = done.metrics
    # (the first three hops: the figures are the metric functions' on the saved log)
    assert m["hops"] == 3 and 0 <= m["hops reached"] <= 3
    assert m["deepest intrusion mm"] == pytest.approx(max(0.0, 50.0 - m["closest to centre mm"]))
    _same_as_saved(done, EXPERIMENTS["obstacle"])
    assert m == obstacle_row(load_log(done.run.log_paths[0]), (0.0, 0.0), 0.05)


def test_the_obstacle_mpc_goes_round_the_circle_on_every_hop(params, tmp_path):
    """The whole experiment (18 s, six hops, five across the circle) with the settings
    file's obstacle MPC (the detour): the ball keeps out of the circle and reaches every
    set point (docs/obstacle.md)."""
    done, report = _run(params, tmp_path, "obstacle", EmulatorSettings(ball=(0.07, 0.02)))
    assert done.run.ok and report["unsafe_total"] == 0
    m = done.metrics
    trips = done.run.summary["watchdog"]["trips"]
    if trips:   # a loaded host: ticks late by 20 ms trip the watchdog, which levels the plate
        pytest.skip(f"{trips} watchdog trip(s): the figures measure the host, not the loop")
    assert m["hops"] == 6 and m["hops reached"] == 6
    assert m["deepest intrusion mm"] <= 2.0


def test_stewart_hil_experiment_and_replay_metrics_processes(tmp_path):
    emu, path = _emulate(tmp_path, "--ball", "0.04", "0.03")
    log = tmp_path / "cli.tlog"
    try:
        hil = _stewart("hil", "--port", path, "--experiment", "stabilise", "--controller",
                       "pid", "--duration", "3", "--log", str(log), "--quiet")
        out, err = hil.communicate(timeout=60)
    finally:
        report = _finish(emu, tmp_path)
    assert hil.returncode == 0, err
    assert report["unsafe_total"] == 0
    saved = json.loads((tmp_path / "cli.metrics.json").read_text())
    assert saved["run"]["controller"] == "pid" and saved["run"]["duration"] == 3.0
    assert saved["metrics"] == jsonable(stabilisation_row(load_log(log)))
    table = out[out.index(EXPERIMENTS["stabilise"].title):]
    assert "this run | pid (kf)" in table and "thesis (HIL) | mpc" in table
    replay = subprocess.run([sys.executable, "-m", "stewart", "replay", str(log), "--metrics"],
                            capture_output=True, text=True, timeout=60)
    assert replay.returncode == 0, replay.stderr
    assert replay.stdout == table.split("metrics: ")[0]
