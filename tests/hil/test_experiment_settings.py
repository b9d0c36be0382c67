"""``stewart hil --experiment``'s definitions without a link: names, overrides, the run clock,
the table and the JSON."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from stewart.control.interfaces import Measurement
from stewart.control.observers.kalman_platform import ScheduledKalmanFilter
from stewart.control.setpoint_hops import SetpointHops
from stewart.control.settings_file import DEFAULT_SETTINGS
from stewart.exceptions import InputError
from stewart.hil.experiments import (
    EXPERIMENTS,
    RunClock,
    experiment,
    format_metrics,
    measure_log,
    write_metrics,
)


def test_each_experiment_names_known_parts():
    from stewart.control.factory import CONTROLLERS, OBSERVERS, REFERENCES

    assert list(EXPERIMENTS) == ["stabilise", "square", "offset-free", "obstacle"]
    for exp in EXPERIMENTS.values():
        assert exp.controller in CONTROLLERS and exp.observer in OBSERVERS
        assert exp.reference is None or exp.reference in REFERENCES
        assert 0 < exp.duration <= 60 and exp.note
    assert isinstance(experiment("obstacle").build_reference(), SetpointHops)
    assert isinstance(experiment("offset-free").build_observer(DEFAULT_SETTINGS), RunClock)
    assert experiment("square").build_observer(DEFAULT_SETTINGS) is None
    with pytest.raises(InputError, match="allowed"):
        experiment("nope")


def test_the_vi_c1_schedule_counts_from_the_first_measurement():
    clock = RunClock(ScheduledKalmanFilter(DEFAULT_SETTINGS.kalman))
    boot = 1234.5                                   # the firmware's clock at the start
    clock.reset(Measurement(t=boot, ball=np.zeros(2)))
    assert clock.inner.disturbance_factor == 1.0
    for t, factor in ((1.0, 1.0), (1.6, 0.1), (3.1, 0.01)):
        clock.update(Measurement(t=boot + t, ball=np.zeros(2)), np.zeros(2), np.zeros(2))
        assert clock.inner.disturbance_factor == factor


def test_the_table_and_the_json(tmp_path):
    exp = experiment("stabilise")
    row = {"RT x s": 0.5, "ST x s": math.nan, "released at mm": [40.0, -30.0], "note": ""}
    text = format_metrics(exp, row, "pid (kf)")
    lines = text.splitlines()
    assert lines[0] == exp.title
    assert lines[2] == "  this run | pid (kf) | 0.5 | n/a | 40, -30 | "
    assert lines[3].startswith("  thesis (HIL) | pid | 0.45 | 2.2")
    path = write_metrics(tmp_path / "run.metrics.json", exp, row, {"controller": "pid"})
    saved = json.loads(path.read_text())
    assert saved["metrics"]["ST x s"] is None and saved["thesis_hil"] == exp.thesis


def test_a_log_without_an_experiment_needs_a_name():
    t = np.arange(0, 1, 0.005)
    log = {"t": t, "estimate": np.zeros((len(t), 4)), "reference": np.zeros((len(t), 2)),
           "meta": np.array(json.dumps({"controller": "mpc", "observer": "kf"}))}
    with pytest.raises(InputError, match="records no experiment"):
        measure_log(log)
    exp, row, text = measure_log(log, "square")
    assert exp.name == "square" and row["max |e| mm"] == 0.0 and "mpc (kf)" in text
