"""The control loop's send-first-then-prepare hook and the tick log's preparation columns.

Truth used here: the order in which a recording plant, observer and controller are called,
and a preparation that sleeps a known time (the column measures at least that).
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from stewart.control.interfaces import (
    Controller,
    ControlOutput,
    Estimate,
    Measurement,
    Observer,
    Plant,
)
from stewart.control.loop import ControlLoop
from stewart.control.references import Setpoint
from stewart.control.ticklog import CHANNELS, LATER_CHANNELS, TickLog, load_log

PREPARE_SLEEP = 0.002     # [s]


class _ApplyPlant(Plant):
    """A plant that only applies (no send / receive pair)."""

    def __init__(self, events: list) -> None:
        self.events = events

    def reset(self, ball=(0.0, 0.0)) -> Measurement:
        return Measurement(0.0, np.zeros(2))

    def apply(self, servo_angles: np.ndarray) -> Measurement:
        self.events.append("apply")
        return Measurement(0.0, np.zeros(2))


class _SplitPlant(_ApplyPlant):
    """A plant whose command goes out in send and whose measurement comes in receive."""

    def apply(self, servo_angles: np.ndarray) -> Measurement:
        self.send(servo_angles)
        return self.receive()

    def send(self, servo_angles: np.ndarray) -> None:
        self.events.append("send")

    def receive(self) -> Measurement:
        self.events.append("receive")
        return Measurement(0.0, np.zeros(2))


class _Observer(Observer):
    def __init__(self, events: list) -> None:
        self.events = events

    def reset(self, measurement: Measurement) -> Estimate:
        return Estimate(np.zeros(4))

    def update(self, measurement, plate_angles, plate_rates) -> Estimate:
        self.events.append("update")
        return Estimate(np.zeros(4))


class _Controller(Controller):
    """Holds the plate level; without ``prepares`` it has no prepare() at all."""

    def __init__(self, events: list, prepares: bool = True, sleep: float = 0.0) -> None:
        self.events, self.sleep = events, sleep
        if prepares:
            self.prepare = self._prepare

    def reset(self) -> None:
        pass

    def compute(self, estimate, reference, plate_angles) -> ControlOutput:
        self.events.append("compute")
        return ControlOutput(plate_angles=np.zeros(2))

    def _prepare(self) -> None:
        self.events.append("prepare")
        if self.sleep:
            time.sleep(self.sleep)


def _run(params, plant_cls, prepares: bool, ticks: int = 5, sleep: float = 0.0):
    events: list = []
    loop = ControlLoop(params, plant_cls(events), _Observer(events),
                       _Controller(events, prepares, sleep), Setpoint((0.0, 0.0)))
    log = loop.run(ticks * loop.settings.control_dt)
    return events, log.arrays()


def test_prepare_runs_after_send_and_before_the_next_measurement(params):
    events, log = _run(params, _SplitPlant, prepares=True)
    tick = ["compute", "send", "prepare", "receive"]
    assert events == tick + 4 * ["update", *tick]
    assert log["prepare_time"].shape == (5,)


def test_a_plant_without_send_and_receive_still_works(params):
    """The preparation then runs just before apply (the plant sends and waits in one)."""
    events, _ = _run(params, _ApplyPlant, prepares=True)
    tick = ["compute", "prepare", "apply"]
    assert events == tick + 4 * ["update", *tick]


@pytest.mark.parametrize("plant", [_SplitPlant, _ApplyPlant])
def test_a_controller_without_prepare_is_driven_as_before(params, plant):
    events, log = _run(params, plant, prepares=False)
    assert "prepare" not in events
    assert np.all(log["prepare_time"] == 0) and np.all(log["prepare_cpu_time"] == 0)


def test_the_log_times_the_preparation_apart_from_the_tick(params, tmp_path):
    """prepare_time covers the preparation (at least its sleep); the tick is its parts
    (observer, controller, IK), without it; the columns go through the NPZ log."""
    _, log = _run(params, _SplitPlant, prepares=True, ticks=4, sleep=PREPARE_SLEEP)
    assert np.all(log["prepare_time"] >= PREPARE_SLEEP)
    assert np.all(log["prepare_cpu_time"] >= 0)
    parts = log["observer_time"] + log["controller_time"] + log["ik_time"]
    np.testing.assert_allclose(log["tick_time"], parts, rtol=0, atol=1e-12)
    saved = TickLog(4)
    for k in range(4):
        saved.record(**{name: log[name][k] for name in CHANNELS})
    back = load_log(saved.save(tmp_path / "new.npz"))
    np.testing.assert_array_equal(back["prepare_time"], log["prepare_time"])


def test_logs_from_before_the_preparation_columns_still_load(tmp_path):
    old_channels = {k: w for k, w in CHANNELS.items() if k not in LATER_CHANNELS}
    old = TickLog(3, old_channels)
    for k in range(3):
        old.record(t=0.005 * k, tick_time=1e-4, tick_cpu_time=1e-4)
    data = load_log(old.save(tmp_path / "old.npz"))
    assert set(CHANNELS) <= set(data)
    np.testing.assert_array_equal(data["prepare_time"], np.zeros(3))
    np.testing.assert_array_equal(data["tick_time"], np.full(3, 1e-4))
