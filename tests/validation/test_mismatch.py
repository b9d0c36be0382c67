import json
import math

import numpy as np
import pytest

from stewart.ball.models import G, PlateMotion, plate_kinematics
from stewart.cli import main
from stewart.exceptions import InputError
from stewart.validation.mismatch import models as mm
from stewart.validation.mismatch.study import Case, MismatchSettings, run_case, run_mismatch_study
from stewart.validation.report import clean_for_json

H = 0.1      # the MPC horizon


@pytest.fixture(scope="module")
def quick(params, stewart):
    """The quick study, run once for this module."""
    return run_mismatch_study(params, MismatchSettings.quick(), stewart=stewart)


@pytest.fixture(scope="module")
def still(stewart):
    """A plate held still at alpha = beta = 0.02 rad, the full model with RK4."""
    settings = MismatchSettings.quick(integrator="rk4", physics_dt=0.001)
    return {servo: run_case(stewart, Case("hold", 0.02, duration=0.35),
                            MismatchSettings(**{**settings.__dict__, "servo_model": servo}))
            for servo in ("locked", "servo")}


def worst(result, key):
    return float(np.max(result.errors[key][H]))


def test_on_a_still_plate_every_reduced_model_agrees_with_the_full_model(still):
    locked, servo = still["locked"], still["servo"]
    assert locked.starts[H].size >= 4 and not locked.run.events
    # The plate held exactly: both drives are the same still plate.
    for drive in mm.DRIVES:
        assert worst(locked, f"exact@{drive}") < 1e-6
        assert worst(locked, f"eq14_corrected@{drive}") < 1e-6
        assert worst(locked, f"eq16@{drive}") < 1e-5      # sin(0.02) ~ 0.02, cos ~ 1
    # Servos on: driven by the actual plate motion the exact model still agrees to ~1e-6 m;
    # driven by the command, the servos' deadband and chatter cost a fraction of a mm.
    assert worst(servo, "exact@actual") < 2e-6
    for model in ("eq16", "eq14_corrected", "exact"):
        assert worst(servo, f"{model}@commanded") < 3e-4
    # Eq. 14 as printed has gravity upside down: the ball "rolls uphill", off by twice
    # the displacement 5/7 g |tilt| T^2 / 2 after T = 0.1 s.
    tilt = math.hypot(math.sin(0.02), math.cos(0.02) * math.sin(0.02))
    expected = 2 * 0.5 * 5 / 7 * G * tilt * H**2
    for result in (locked, servo):
        assert worst(result, "eq14_printed@commanded") == pytest.approx(expected, rel=0.1)


def test_linear_model_error_grows_with_amplitude_and_frequency(quick):
    err = quick.sine_map(mm.LINEAR_KEY, H)
    assert np.all(np.isfinite(err))
    assert np.all(np.diff(err, axis=0) > 0)      # larger amplitude, larger error
    assert np.all(np.diff(err, axis=1) > 0)      # higher frequency, larger error


def test_eq14_as_printed_is_worse_than_eq14_corrected(quick):
    for drive in mm.DRIVES:
        printed = quick.sine_map(f"eq14_printed@{drive}", H)
        corrected = quick.sine_map(f"eq14_corrected@{drive}", H)
        assert np.all(printed[:, 0] > 1.5 * corrected[:, 0])      # low frequency: gravity
        assert np.nanmedian(printed) > 2 * np.nanmedian(corrected)
        square = quick.find("square")       # the smooth closed-loop run, over 1 s
        assert square.worst(f"eq14_printed@{drive}", 1.0) > 2 * square.worst(
            f"eq14_corrected@{drive}", 1.0)


def test_angular_acceleration_matters_more_at_high_frequency(quick):
    cost = quick.sine_map("no_angular_acceleration@actual", H)
    floor = quick.sine_map("exact@actual", H)
    assert np.all(cost[:, -1] > 3 * cost[:, 0])
    assert np.all(cost[:, -1] > 10 * floor[:, -1])


def test_exact_model_is_the_floor_and_commanded_equals_eq14_corrected(quick):
    assert quick.exact_agrees()
    # The judge's own error: the exact model along the plate motion of every physics step,
    # within 0.02 mm over every counted 1-s window (and some were counted).
    assert quick.floor_horizon == 1.0 and quick.floor_tolerance == 2e-5
    assert 0.0 < quick.floor() <= 2e-5
    level = [r for r in quick.cases if not r.case.tilted]
    assert sum(r.errors[mm.FLOOR_KEY][1.0].size for r in level) >= 8
    # Sampling that motion every 5 ms (the 'actual' drive) costs far more than the judge.
    square = quick.find("square")
    assert square.worst("exact@actual", 1.0) > 5 * square.worst(mm.FLOOR_KEY, 1.0)
    # Under the commanded motion (no translation, no yaw) eq. 14 corrected is exact.
    for r in quick.cases:
        if not r.case.tilted:
            assert np.allclose(r.errors["eq14_corrected@commanded"][H],
                               r.errors["exact@commanded"][H], atol=1e-9)
    # The base tilt costs about 5/7 g tilt T^2 / 2 over 1 s.
    tilted = quick.find("disturbance", tilted=True)
    assert tilted.worst("exact@actual", 1.0) > 0.02


def test_counted_windows_keep_the_ball_on_the_film_and_in_contact(quick, params):
    half = np.array(params.touch_film_half_size)
    for r in quick.cases:
        run = r.run
        for horizon, starts in r.starts.items():
            n = round(horizon / 0.005)
            assert 0.0 <= r.coverage(horizon) <= 1.0
            for t0 in starts:
                k = round(t0 / 0.005)
                assert t0 >= quick.settings.settle_time - 1e-9
                assert np.all(run.good[k:k + n + 1])
                assert np.all(np.abs(run.ball[k:k + n + 1][:, [0, 2]]) <= half)
    # At 0.2 rad and low frequency the ball leaves the film: fewer windows count.
    big = quick.find("sine", 0.2, quick.settings.frequencies[0])
    assert big.run.stop == "ball left the film" and big.coverage(H) < 1.0


def test_envelope_is_not_empty_and_the_summary_is_json(quick):
    summary = quick.summary()
    text = json.dumps(clean_for_json(summary), allow_nan=False)
    env = json.loads(text)["envelope"]
    assert env["non_empty"] and env["cells_passing"] >= 1
    assert env["predictor"] == "eq16@commanded" and env["tolerance_m"] == 1e-3
    low = env["per_frequency"][0]
    assert low["max_amplitude_rad"] is not None
    assert low["peak_rate_rad_s"] == pytest.approx(2 * math.pi * low["frequency_hz"]
                                                   * low["max_amplitude_rad"])
    assert env["safe_peak_rate_rad_s"] is not None
    ranking = summary["ablation_ranking"]["0.1"]["closed_loop_max"]
    assert set(ranking) >= {"servo_dynamics_and_delay", "no_angular_acceleration",
                            "small_angle", "base_tilt"}


def test_stage_motion_from_samples_reproduces_a_smooth_motion():
    h = 0.005
    t = np.arange(0, 0.2 + h / 2, h)
    w = 2 * math.pi * 3

    def motion(tt):
        pose = np.zeros((tt.size, 6))
        rate, accel = np.zeros_like(pose), np.zeros_like(pose)
        pose[:, 4], rate[:, 4], accel[:, 4] = (0.1 * np.sin(w * tt), 0.1 * w * np.cos(w * tt),
                                               -0.1 * w * w * np.sin(w * tt))
        return pose, rate, accel

    pose, rate, _ = motion(t)
    sampled = mm.StageMotion.from_samples(pose, rate, h)
    exact = mm.StageMotion.analytic(motion, 0.0, t.size - 1, h)
    assert np.allclose(sampled.pose, exact.pose, atol=1e-6)
    assert np.allclose(sampled.rate[:, [0, 2]], exact.rate[:, [0, 2]])
    # The step mean of the acceleration: exactly the rate change over the step.
    assert np.allclose(sampled.accel[:, 0] * h, np.diff(rate, axis=0))
    linear = mm.StageMotion.piecewise_linear(pose, h)
    assert np.allclose(linear.pose[:, 2], pose[1:]) and np.all(linear.accel == 0)


def test_small_angle_kinematics():
    pose = np.array([0, 0, 0.08, 0.1, -0.15, 0.02])
    rates = np.array([0.01, 0, 0, 0.7, -0.4, 0.05])
    accel = np.array([0.2, -0.1, 0.3, 3.0, 2.0, -1.0])
    small = mm.small_angle_kinematics(PlateMotion(pose, rates, accel))
    exact = plate_kinematics(PlateMotion(pose, rates, accel))
    # Gravity's direction: [-beta, alpha, 1] instead of [-sin b, cos b sin a, cos a cos b].
    assert np.allclose(small.rotation[2], [0.15, 0.1, 1.0])
    assert np.allclose(small.omega, exact.omega, atol=0.1)
    assert not np.allclose(small.rotation, exact.rotation, atol=1e-3)
    level = PlateMotion(np.zeros(6), rates, accel)
    for a, b in zip(mm.small_angle_kinematics(level).__dict__.values(),
                    plate_kinematics(level).__dict__.values(), strict=True):
        assert np.allclose(a, b)


def test_settings_are_validated():
    with pytest.raises(InputError, match="amplitudes"):
        MismatchSettings(amplitudes=(0.1, 0.05))
    with pytest.raises(InputError, match="amplitudes"):
        MismatchSettings(amplitudes=(0.5,))
    with pytest.raises(InputError, match="horizons"):
        MismatchSettings(sine_duration=0.5)
    with pytest.raises(InputError, match="base_tilt_kinds"):
        MismatchSettings(base_tilt_kinds=("wobble",))
    with pytest.raises(InputError, match="servo_model"):
        MismatchSettings(servo_model="free")


def test_cli_study_mismatch_writes_the_report(tmp_path):
    out = tmp_path / "mm"
    assert main(["study", "mismatch", "--quick", "--out", str(out), "--no-progress"]) == 0
    assert (out / "index.html").is_file()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["envelope"]["non_empty"]
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert "mismatch_maps_100ms.png" in pngs and "mismatch_envelope.png" in pngs
    assert len(pngs) >= 5
    assert "Which simplification costs most" in (out / "index.html").read_text()
