"""The thesis's section V experiments: disturbances, the study's runs and its report."""

import math

import numpy as np
import pytest

from stewart import geometry as geo
from stewart.ball.base import G
from stewart.control.controllers.mpc import MPC, MPCSettings
from stewart.control.loop import ControlLoop
from stewart.control.references import Setpoint
from stewart.exceptions import InputError
from stewart.kinematics.analytic import analytic_ik
from stewart.validation.sil.disturbances import AngleDisturbance, DisturbedPlant, TrueStateObserver
from stewart.validation.sil.plants import ReducedModelPlant
from stewart.validation.thesis.analysis import analyse, offset_removed
from stewart.validation.thesis.parallel import run_specs
from stewart.validation.thesis.study import (
    THESIS_OFFSET,
    RunSpec,
    StudySettings,
    experiment_specs,
    run_one,
)


def _servo(params, beta, alpha):
    pose = geo.home_pose(params)
    pose[3], pose[4] = alpha, beta
    return analytic_ik(params, pose).servo_angles[0]


@pytest.mark.parametrize("d, command", [((0.05, 0.0), (0.0, 0.0)),
                                        ((0.05, -0.03), (-0.02, 0.0))])
def test_disturbed_plant_tilts_the_plate_by_d(stewart, params, d, command):
    """From rest at the centre: x'' = 5/7 g sin(beta + d_beta), y'' = -5/7 g sin(alpha + d_a)."""
    plant = DisturbedPlant(ReducedModelPlant(stewart, rate_limit=False), stewart,
                           AngleDisturbance(constant=d))
    plant.reset((0.0, 0.0))
    servo = _servo(params, *command)
    ticks = 20
    for _ in range(ticks):
        plant.apply(servo)
    # The plate starts at home + d; the first tick moves it (half way on average) to
    # command + d.
    dt = 0.005

    def accel(angles):
        return 5 / 7 * G * np.array([math.sin(angles[0]), -math.sin(angles[1])])

    net = np.array(command) + np.array(d)
    expected_v = accel(net) * (ticks * dt - dt / 2) + accel(np.array(d)) * dt / 2
    np.testing.assert_allclose(plant.true_state()[[1, 3]], expected_v, rtol=0.03, atol=1e-4)
    assert plant.unreachable == 0


def test_reduced_plant_keeps_the_servo_speed_limit(stewart, params):
    plant = ReducedModelPlant(stewart)
    plant.reset((0.0, 0.0))
    target = _servo(params, 0.15, -0.1)
    step = params.servo.max_speed * plant.control_dt
    previous = plant.servo.copy()
    for _ in range(40):
        plant.apply(target)
        assert np.all(np.abs(plant.servo - previous) <= step + 1e-12)
        previous = plant.servo.copy()
    np.testing.assert_allclose(plant.servo, target, atol=1e-12)   # arrives in the end
    np.testing.assert_allclose(plant.poses[-1][3:5], [-0.1, 0.15], atol=1e-6)


def test_pulse_and_validation():
    pulse = AngleDisturbance(pulse=(0.1, 0.1), pulse_start=0.2, pulse_duration=0.1)
    assert np.all(pulse.deterministic(0.1) == 0)
    np.testing.assert_allclose(pulse.deterministic(0.25), [0.1, 0.1])
    assert np.all(pulse.deterministic(0.31) == 0)
    assert not AngleDisturbance().active and pulse.active
    for bad in ({"constant": (0.5, 0.0)}, {"constant": (math.nan, 0.0)},
                {"process_noise": -1.0}, {"pulse_duration": -0.1}):
        with pytest.raises(InputError):
            AngleDisturbance(**bad)


def test_process_noise_on_the_reduced_plant_is_a_ball_acceleration(stewart, params):
    sigma = 0.01
    plant = DisturbedPlant(ReducedModelPlant(stewart), stewart,
                           AngleDisturbance(process_noise=sigma, seed=3))
    plant.reset((0.0, 0.0))
    servo = _servo(params, 0.0, 0.0)
    v = []
    for _ in range(400):
        plant.apply(servo)
        v.append(plant.true_state()[[1, 3]])
    dv = np.diff(np.array(v), axis=0)
    # per tick: dv = 5/7 g w Ts, w ~ N(0, sigma^2); the plate stays level
    np.testing.assert_allclose(dv.std(axis=0), 5 / 7 * G * sigma * 0.005, rtol=0.15)
    np.testing.assert_allclose(plant.plant.poses[-1][3:5], 0.0, atol=1e-9)


def test_true_state_observer_needs_a_simulated_plant():
    with pytest.raises(InputError, match="true_state"):
        TrueStateObserver(object())


def test_mpc_rise_time_is_set_by_the_velocity_weight(params, stewart):
    """Cheap control: x' = -sqrt(q_p / q_v) x, so RT(10-90 %) = ln 9 sqrt(q_v / q_p)."""
    plant = ReducedModelPlant(stewart)
    loop = ControlLoop(params, plant, TrueStateObserver(plant),
                       MPC(MPCSettings(preview=False, q=(5e3, 2e3, 5e3, 2e3, 0, 0))),
                       Setpoint((0.0, 0.0)))
    data = loop.run(3.0, ball=(0.05, 0.0)).arrays()
    from stewart.control.metrics import step_metrics

    m = step_metrics(data["t"], data["estimate"][:, 0], 0.0, start=0.05)
    assert m.rise_time == pytest.approx(math.log(9) * math.sqrt(2 / 5), rel=0.03)
    assert m.overshoot < 0.5


def test_offset_free_mpc_finds_and_removes_the_thesis_offset(params):
    settings = StudySettings(experiments=("offset_free",), plants=("reduced",), seeds=1,
                             quick=True)
    specs = [s for s in experiment_specs(settings) if s.controller == "offset-free-mpc"]
    result = run_one(params, specs[0])
    assert not result.failure
    d = result.log["disturbance"][-200:].mean(axis=0)
    np.testing.assert_allclose(d, THESIS_OFFSET, atol=0.02)
    tables = analyse([result])
    assert offset_removed(tables)
    row = tables["offset_free"][0]
    assert 0.0 < row["d found s"] < 4.0


def test_failed_runs_are_reported_not_raised(params):
    # PD (no integral action) under the thesis's 0.1 rad offset: the ball leaves the plate.
    spec = RunSpec("offset_free", "pd", "reduced", "pd", "truth", "setpoint", (0.0, 0.0),
                   (0.0, 0.0), 3.0, AngleDisturbance(constant=THESIS_OFFSET))
    result = run_one(params, spec)
    assert "left the plate" in result.failure or "assemble" in result.failure
    assert np.isnan(result.true_state[-1]).all()


def test_parallel_runs_equal_serial_runs(params):
    settings = StudySettings(experiments=("stabilisation",), plants=("reduced",), quick=True)
    specs = experiment_specs(settings)[:2]
    serial = run_specs(params, specs, workers=1)
    parallel = run_specs(params, specs, workers=2)
    for a, b in zip(serial, parallel, strict=True):
        assert a.spec == b.spec
        np.testing.assert_array_equal(a.true_state, b.true_state)


def test_study_settings_are_validated():
    with pytest.raises(InputError, match="experiments"):
        StudySettings(experiments=("nope",))
    with pytest.raises(InputError, match="seeds"):
        StudySettings(seeds=0)


def test_study_command_writes_tables_and_figures(tmp_path, capsys):
    from stewart.cli import main

    out = tmp_path / "thesis"
    assert main(["study", "thesis", "--quick", "--experiments", "stabilisation,obstacle",
                 "--plants", "reduced", "--workers", "1", "--no-progress", "--out",
                 str(out)]) == 0
    text = capsys.readouterr().out
    assert "Table I" in text and "thesis (SIL)" in text
    assert (out / "stabilisation.png").stat().st_size > 10_000
    assert (out / "obstacle.png").stat().st_size > 10_000
    assert "keep-out" in (out / "index.html").read_text()
    assert main(["study", "thesis", "--experiments", "bogus", "--out", str(out)]) == 2


def test_unknown_cluster_is_refused(params):
    specs = experiment_specs(StudySettings(experiments=("stabilisation",),
                                           plants=("reduced",), quick=True))[:1]
    with pytest.raises(InputError, match="cluster"):
        run_specs(params, specs, cluster="slurm://nowhere")


def test_runs_on_a_local_dask_cluster(params):
    pytest.importorskip("dask.distributed")
    specs = experiment_specs(StudySettings(experiments=("stabilisation",),
                                           plants=("reduced",), quick=True))[:2]
    serial = run_specs(params, specs)
    on_dask = run_specs(params, specs, workers=2, cluster="dask")
    for a, b in zip(serial, on_dask, strict=True):
        np.testing.assert_array_equal(a.true_state, b.true_state)
