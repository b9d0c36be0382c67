"""Closed loops on the full Pinocchio model: each controller stabilises it, the offset-free
MPC removes a constant offset (a tilted base), the obstacle MPC goes around the keep-out
circle. Measurement noise at 0.25 mm; the Kalman filter with the thesis's weights."""

import numpy as np
import pytest

from stewart.control.controllers.mpc import MPC, OffsetFreeMPC
from stewart.control.controllers.obstacle import ObstacleMPC, ObstacleSettings
from stewart.control.controllers.pid import PID, PIDSettings
from stewart.control.loop import ControlLoop
from stewart.control.observers.kalman import KalmanFilter
from stewart.control.references import Setpoint
from stewart.dynamics.platform import DynamicsSettings
from stewart.dynamics.simulation_settings import SimulationSettings
from stewart.validation.sil.plants import FullModelPlant, ReducedModelPlant, SensorSettings

NOISE = SensorSettings(noise=2.5e-4, seed=1)


def _run(params, stewart, controller, tilt=0.0, seconds=8.0, ball=(0.03, -0.02),
         observer=None):
    plant = FullModelPlant(stewart, SimulationSettings(
        dynamics=DynamicsSettings(base_tilt=(tilt, 0.0))), NOISE)
    loop = ControlLoop(params, plant, observer or KalmanFilter(), controller,
                       Setpoint((0.0, 0.0)))
    data = loop.run(seconds, ball=ball).arrays()
    assert not plant.simulator.events, plant.simulator.events
    return data, np.mean(data["measurement"][-200:], axis=0)


@pytest.mark.parametrize("controller", [
    PID(PIDSettings(kp=1.0, ki=0.0, kd=0.5, use_estimated_velocity=True)), MPC()],
    ids=["pid", "mpc"])
def test_each_controller_stabilises_the_full_model(params, stewart, controller):
    data, final = _run(params, stewart, controller)
    assert np.linalg.norm(final) < 2e-3
    assert np.all(data["ik_ok"] == 1)


def test_offset_free_mpc_removes_the_offset_of_a_tilted_base(params, stewart):
    tilt = 0.02                      # rad about the base x axis: acts like alpha
    _, plain = _run(params, stewart, MPC(), tilt=tilt)
    data, offset_free = _run(params, stewart, OffsetFreeMPC(), tilt=tilt)
    assert abs(plain[1]) > 0.02                  # plain MPC: tens of mm off
    assert np.linalg.norm(offset_free) < 1e-3    # offset-free: below a millimetre
    # The disturbance estimate recovers the tilt (d_alpha ~ base tilt about x).
    assert np.mean(data["disturbance"][-200:, 1]) == pytest.approx(tilt, abs=3e-3)


def test_mhe_with_offset_free_mpc_removes_the_offset_on_the_full_model(params, stewart):
    from stewart.control.observers.mhe import MovingHorizonEstimator

    tilt = 0.02
    data, final = _run(params, stewart, OffsetFreeMPC(), tilt=tilt,
                       observer=MovingHorizonEstimator())
    assert np.linalg.norm(final) < 1e-3
    assert np.mean(data["disturbance"][-200:, 1]) == pytest.approx(tilt, abs=3e-3)


def test_obstacle_mpc_goes_around_the_keep_out_circle(params, stewart):
    obstacle = ObstacleSettings(centre=(0.0, 0.0), radius=0.05)
    loop = ControlLoop(params, ReducedModelPlant(stewart, NOISE), KalmanFilter(),
                       ObstacleMPC(obstacle=obstacle), Setpoint((-0.07, 0.01)))
    data = loop.run(6.0, ball=(0.07, 0.0)).arrays()
    distance = np.linalg.norm(data["estimate"][:, [0, 2]], axis=1)
    # Soft constraint, and a plant (transport, angular acceleration) the MPC does not model:
    # a few millimetres of slack.
    assert np.min(distance) > 0.05 - 8e-3
    assert np.allclose(data["measurement"][-50:].mean(axis=0), [-0.07, 0.01], atol=3e-3)


def test_bench_control_reports_every_part(capsys, tmp_path):
    import json

    from stewart.cli import main

    assert main(["bench", "control", "--ticks", "100", "--json", "--plot",
                 str(tmp_path / "b.png")]) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for case in ("kf_mpc", "mhe_offset_free_mpc", "kf_obstacle_mpc"):
        for part in ("observer", "controller", "ik", "tick"):
            f = figures[case][part]
            assert 0 < f["median_us"] <= f["p99_us"] <= f["max_us"]
    assert (tmp_path / "b.png").stat().st_size > 10_000
    assert figures["paced"] is True
    assert {v["case"] for v in figures["goals"]} >= {"mhe_offset_free_mpc", "kf_obstacle_mpc"}
    for case in ("kf_mpc", "mhe_offset_free_mpc"):
        assert 0 <= figures[case]["qp_ticks"] <= 100
        f = figures[case]["tick_cpu"]
        assert 0 < f["median_us"] <= f["max_us"]
    assert figures["kf_mpc_qp_every_tick"]["qp_ticks"] == 100      # the solver comparison
    assert figures["pkf_pmpc_qp_every_tick"]["qp_ticks"] == 100     # the platform MPC's QP
    assert 0 <= figures["pkf_pmpc"]["qp_ticks"] <= 100
    assert figures["pkf_pmpc"]["controller_failures"] == 0
    floor = figures["floor"]["tick"]                  # the machine's own fixed-work tick
    assert 0 < floor["median_us"] <= floor["p99_us"] <= floor["max_us"]
    from stewart.validation.bench_control import format_table

    table = format_table(figures)
    assert "machine floor (60 fixed" in table and "ticks over 0.5 / 2 / 4 ms" in table
    assert "met (machine floor:" in table
    over = figures["mhe_offset_free_mpc"]["ticks_over_us"]
    assert list(over) == ["500", "2000", "4000"]
    assert 100 >= over["500"] >= over["2000"] >= over["4000"] >= 0
    assert (over["2000"] > 0) == (figures["mhe_offset_free_mpc"]["tick"]["max_us"] > 2000)
    assert main(["bench", "control", "--ticks", "100", "--unpaced", "--cases", "kf_mpc",
                 "--no-floor", "--plot", str(tmp_path / "c.png")]) == 0
    assert "machine floor" not in capsys.readouterr().out


def test_machine_floor_is_paced_like_the_cases(monkeypatch):
    """The fixed-work tick on the 5 ms grid: 40 ticks take at least 40 periods (a lower
    bound, whatever the machine's load); back to back they never wait for the pacer; both
    report wall and CPU time."""
    import time

    from stewart.validation import bench_control
    from stewart.validation.bench_control import FLOOR_PRODUCTS, machine_floor

    waits = []
    paced_apply = bench_control.PacedPlant.apply

    def counted(self, *args, **kwargs):
        waits.append(1)
        return paced_apply(self, *args, **kwargs)

    monkeypatch.setattr(bench_control.PacedPlant, "apply", counted)
    t0 = time.perf_counter()
    paced = machine_floor(40, paced=True)
    assert time.perf_counter() - t0 >= 40 * 0.005 - 1e-3
    assert len(waits) == 40
    unpaced = machine_floor(40, paced=False)
    assert len(waits) == 40   # no wait back to back
    for figures in (paced, unpaced):
        assert figures["products"] == FLOOR_PRODUCTS
        for part in ("tick", "tick_cpu"):
            f = figures[part]
            assert 0 < f["median_us"] <= f["p99_us"] <= f["max_us"]


def test_bench_control_refuses_a_real_time_loop_that_never_sleeps(capsys):
    from stewart.cli import main

    for extra in (["--unpaced"], ["--busy-wait"]):
        assert main(["bench", "control", "--ticks", "100", "--realtime", "10", *extra]) == 2
        assert "throttled" in capsys.readouterr().err
    assert main(["bench", "control", "--ticks", "100", "--cases", "nope"]) == 2
    assert "allowed" in capsys.readouterr().err


class _Clock:
    """A plant that records when each measurement is asked for (and can overrun)."""

    control_dt = 0.005

    def __init__(self, work: float = 0.0):
        import time

        self.time, self.work, self.calls = time, work, []

    def reset(self, ball=(0.0, 0.0)):
        from stewart.control.interfaces import Measurement

        return Measurement(0.0, np.zeros(2))

    def apply(self, servo_angles):
        from stewart.control.interfaces import Measurement

        self.calls.append(self.time.perf_counter())
        if self.work:
            self.time.sleep(self.work)
        return Measurement(0.0, np.zeros(2))


@pytest.mark.parametrize("busy_wait", [False, True])
def test_paced_plant_hands_out_measurements_on_the_period_grid(busy_wait):
    import time

    from stewart.validation.bench_control import PacedPlant

    inner = _Clock()
    paced = PacedPlant(inner, 0.005, busy_wait)
    t0 = time.perf_counter()
    paced.reset()
    returned = []
    for _ in range(20):
        paced.apply(np.zeros(6))
        returned.append(time.perf_counter())
    # measurement k is never handed out before k + 1 periods (it cannot come early)
    assert all(r - t0 >= (k + 2) * 0.005 - 1e-4 for k, r in enumerate(returned))
    # a simulation that overruns the period: counted as late, no burst of catch-up ticks
    slow = PacedPlant(_Clock(work=0.008), 0.005, busy_wait)
    slow.reset()
    stamps = []
    for _ in range(5):
        slow.apply(np.zeros(6))
        stamps.append(time.perf_counter())
    assert slow.late >= 4
    assert np.all(np.diff(stamps) >= 0.008 - 1e-4)


def test_goal_verdicts_compare_each_goal_with_its_figure():
    from stewart.validation.bench_control import GOALS, goal_verdicts

    def case(p99, mx):
        return {"tick": {"median_us": 1.0, "p99_us": p99, "max_us": mx}}

    figures = {"mhe_offset_free_mpc": case(400.0, 2500.0), "kf_obstacle_mpc": case(1.0, 3999.0)}
    verdicts = {(v["case"], v["statistic"]): v["met"] for v in goal_verdicts(figures)}
    assert verdicts == {("mhe_offset_free_mpc", "p99"): True,
                        ("mhe_offset_free_mpc", "max"): False,
                        ("kf_obstacle_mpc", "max"): True}
    assert GOALS["mhe_offset_free_mpc"][0] == ("tick", "p99_us", 500.0)
    figures["floor"] = case(300.0, 9000.0)          # the machine's own fixed-work tick
    floors = {(v["case"], v["statistic"]): v["floor_us"] for v in goal_verdicts(figures)}
    assert floors == {("mhe_offset_free_mpc", "p99"): 300.0,
                      ("mhe_offset_free_mpc", "max"): 9000.0, ("kf_obstacle_mpc", "max"): 9000.0}
