"""Kinematic calibration: the analytic Jacobian, synthetic recovery, identifiability, bad data."""

import math

import numpy as np
import pytest

from stewart.angles import wrap_angle
from stewart.calibration import model as cm
from stewart.calibration.data import (
    CalibrationData,
    from_columns,
    load_calibration_data,
    to_columns,
    write_calibration_csv,
)
from stewart.calibration.identify import (
    CalibrationProblem,
    CalibrationSettings,
    calibrate,
    residual_summary,
)
from stewart.calibration.synthetic import perturbed_params, simulate, workspace_poses
from stewart.exceptions import InputError
from stewart.kinematics.analytic import analytic_ik

COUNTS = {"pose": 30, "tilt": 30, "level": 12, "film": 16}


def _wrapped(dx: np.ndarray) -> np.ndarray:
    out = dx.copy()
    angles = np.array([cm.is_angle(n) for n in cm.PARAMETER_NAMES])
    out[angles] = wrap_angle(out[angles])
    return out


def _mixed_data(params, rng, n=8):
    poses = workspace_poses(params, n, rng)
    q = analytic_ik(params, poses).servo_angles
    kinds = np.array((["pose", "tilt", "level", "film"] * n)[:n])
    q[kinds == "film"] = np.nan
    zeros = np.zeros((n, 6))      # the measurements do not enter the Jacobian
    return CalibrationData(kinds, q, zeros, rng.uniform(-0.05, 0.05, (n, 2)), zeros[:, :2],
                           tuple(f"row {i}" for i in range(n)))


def test_analytic_jacobian_matches_finite_differences(params):
    rng = np.random.default_rng(3)
    data = _mixed_data(params, rng)
    model = cm.MeasurementModel(params, data)
    x = cm.params_to_vector(perturbed_params(params, rng))
    jac = model.jacobian(x)
    fd = np.zeros_like(jac)
    for k, name in enumerate(cm.PARAMETER_NAMES):
        h = 1e-3 * cm.typical_scale(name)
        up, down = x.copy(), x.copy()
        up[k] += h
        down[k] -= h
        fd[:, k] = (model.residuals(up) - model.residuals(down)) / (2 * h)
    scale = np.abs(fd).max(axis=0) + 1e-6
    assert np.max(np.abs(jac - fd) / scale) < 1e-4


def test_fk_poses_satisfy_the_leg_constraints_of_the_perturbed_geometry(params):
    rng = np.random.default_rng(4)
    true = perturbed_params(params, rng)
    data = _mixed_data(params, rng)
    model = cm.MeasurementModel(params, data)
    p, poses = model.poses(cm.params_to_vector(true))
    rows = data.kinematic
    c, _, _ = cm.constraint_derivatives(p, data.commanded[rows], poses[rows])
    assert np.max(np.abs(c)) < 1e-10    # m^2: Pinocchio's loops are the leg lengths
    assert p.arm_lengths == true.arm_lengths


def test_vector_round_trips_through_params(params):
    true = perturbed_params(params, np.random.default_rng(5))
    x = cm.params_to_vector(true)
    assert np.allclose(_wrapped(cm.params_to_vector(cm.vector_to_params(params, x)) - x), 0,
                       atol=1e-15)
    assert cm.resolve_names("offsets,arm_length_2") == (
        *(f"servo_zero_offset_{i}" for i in range(1, 7)), "arm_length_2")
    with pytest.raises(InputError, match="unknown parameter or group 'offset'"):
        cm.resolve_names("offset")


@pytest.fixture(scope="module")
def recovery(params):
    rng = np.random.default_rng(11)
    true = perturbed_params(params, rng)
    noise = cm.NoiseLevels()
    data = simulate(true, params, COUNTS, noise, rng)
    result = calibrate(CalibrationProblem(params, data, CalibrationSettings(noise=noise)))
    return true, data, result, noise, rng


def test_synthetic_recovery_within_the_reported_uncertainty(recovery):
    true, _, result, _, _ = recovery
    assert result.found, result.message
    err = _wrapped(result.x - cm.params_to_vector(true))
    est = result.estimated
    z = np.abs(err[est]) / result.std[est]
    assert est.sum() >= 40                    # of 50: a few weak combinations are not
    assert np.all(z < 4.0), [n for n, e in zip(np.array(result.names)[est], z, strict=True)
                            if e >= 4]
    assert np.mean(z < 3.0) > 0.95
    assert 0.3 < np.median(z) < 1.2           # the uncertainty is not inflated either
    # Parameters kept at nominal: their true error lies within 3 typical errors.
    kept = [result.names.index(n) for n in result.identifiability.fixed]
    assert np.all(np.abs(err[kept]) <= 3 * result.std[kept])
    # The errors that matter most, in absolute terms.
    offsets = slice(0, 6)
    assert np.max(np.abs(err[offsets])) < math.radians(1.0)
    assert np.max(np.abs(err[cm.TILT_INDEX])) < 1e-3


def test_residuals_fall_to_the_noise_level(recovery, params):
    true, data, result, noise, rng = recovery
    assert 0.8 < result.noise_scale < 1.25
    rms = residual_summary(result, data)
    for kind, parts in rms.items():
        for quantity, v in parts.items():
            assert v["rms_before"] > 3 * v["noise"] or kind == "film", (kind, quantity, v)
            assert 0.5 * v["noise"] < v["rms_after"] < 1.3 * v["noise"], (kind, quantity, v)
    # Fresh experiments on the true platform: the calibrated model predicts them too.
    fresh = simulate(true, params, {"pose": 15, "tilt": 15}, noise, rng)
    model = cm.MeasurementModel(params, fresh, noise)
    r_cal = model.residuals(result.x)
    r_nom = model.residuals(cm.params_to_vector(params))
    assert np.sqrt(np.mean(r_cal**2)) < 1.5
    assert np.sqrt(np.mean(r_nom**2)) > 20


def test_tilt_only_data_report_the_plate_translation_gauge(params):
    rng = np.random.default_rng(12)
    true = perturbed_params(params, rng)
    data = simulate(true, params, {"tilt": 40, "level": 10}, cm.NoiseLevels(), rng)
    result = calibrate(CalibrationProblem(params, data, CalibrationSettings()))
    ident = result.identifiability
    # Orientation-only data cannot see where the plate frame's origin is: exact null
    # directions (numerically zero singular values), reported, and those parameters kept.
    assert np.sum(ident.singular_values < 1e-6) >= 2
    assert ident.fixed and not result.estimated[[result.names.index(n) for n in ident.fixed]
                                                ].any()
    assert all("not identifiable" in line for line in ident.describe())
    # What is estimated is consistent with the truth, and the fit reaches the noise.
    err = _wrapped(result.x - cm.params_to_vector(true))
    est = result.estimated
    assert np.all(np.abs(err[est]) < 4.5 * result.std[est])
    assert 0.7 < result.noise_scale < 1.3


def test_fixed_parameters_stay_nominal(params):
    rng = np.random.default_rng(13)
    true = params.with_changes(servo_zero_offsets=(0.02, -0.01, 0.03, 0.0, -0.02, 0.01),
                               base_tilt=(0.01, -0.005))
    data = simulate(true, params, {"tilt": 20, "level": 6}, cm.NoiseLevels(), rng)
    settings = CalibrationSettings(free=("offsets", "base_tilt"), fix=("base_tilt_y",))
    result = calibrate(CalibrationProblem(params, data, settings))
    assert result.x[cm.PARAMETER_NAMES.index("base_tilt_y")] == 0.0
    assert result.params.arm_lengths == (params.arm_length,) * 6
    settings = CalibrationSettings(free=("offsets", "base_tilt"))
    result = calibrate(CalibrationProblem(params, data, settings))
    assert result.found and not result.identifiability.fixed
    err = result.x[:6] - np.array(true.servo_zero_offsets)
    assert np.all(np.abs(err) < 3.5 * result.std[:6])
    tilt_err = np.array(result.params.base_tilt) - true.base_tilt
    assert np.all(np.abs(tilt_err) < 3.5 * result.std[cm.TILT_INDEX])


def test_outliers_are_tolerated_by_the_robust_loss(params):
    rng = np.random.default_rng(14)
    true = params.with_changes(servo_zero_offsets=(0.02, -0.01, 0.03, 0.0, -0.02, 0.01))
    data = simulate(true, params, {"tilt": 30}, cm.NoiseLevels(), rng)
    pose = data.pose.copy()
    pose[[3, 17], 3] += math.radians(2.0)            # two gross inclinometer errors
    bad = CalibrationData(data.kinds, data.commanded, pose, data.ball, data.film,
                          data.labels)
    errors, results = {}, {}
    for loss in ("linear", "soft_l1"):
        settings = CalibrationSettings(free=("offsets",), loss=loss)
        results[loss] = result = calibrate(CalibrationProblem(params, bad, settings))
        errors[loss] = np.max(np.abs(result.x[:6] - np.array(true.servo_zero_offsets)))
    assert errors["soft_l1"] < 0.2 * errors["linear"]
    assert errors["soft_l1"] < math.radians(0.3)
    # The two bad rows are named; the robust noise scale is not inflated by them.
    assert results["soft_l1"].outliers == ("synthetic row 4", "synthetic row 18")
    assert results["soft_l1"].noise_scale < 1.5 < results["linear"].noise_scale


# ------------------------------------------------------------------------------ bad data
HEADER = "kind,q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,alpha_deg,beta_deg\n"


def _csv(tmp_path, text, name="d.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_wrong_column_is_named_with_the_allowed_ones(tmp_path):
    path = _csv(tmp_path, "kind,q1,q2_deg\ntilt,1,2\n")
    with pytest.raises(InputError, match=r"unknown column 'q1'; allowed columns: kind, q1_deg"):
        load_calibration_data(path)


def test_a_nan_names_the_line_and_the_column(tmp_path):
    path = _csv(tmp_path, "# comment\n" + HEADER + "tilt,0,0,0,0,0,0,0.1,0.2\n"
                "tilt,0,0,0,0,0,0,nan,0.2\n")
    with pytest.raises(InputError, match=r"d\.csv line 4: column 'alpha_deg' is nan"):
        load_calibration_data(path)
    path = _csv(tmp_path, HEADER + "tilt,0,0,0,0,0,0,,0.2\n")
    with pytest.raises(InputError, match=r"line 2: column 'alpha_deg' .*missing"):
        load_calibration_data(path)
    path = _csv(tmp_path, HEADER + "tilt,0,0,zero,0,0,0,0,0.2\n")
    with pytest.raises(InputError, match=r"line 2: column 'q3_deg' is 'zero', not a number"):
        load_calibration_data(path)
    path = _csv(tmp_path, HEADER + "wobble,0,0,0,0,0,0,0,0.2\n")
    with pytest.raises(InputError, match=r"line 2: kind 'wobble' is not one of"):
        load_calibration_data(path)
    path = _csv(tmp_path, "kind,q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\npose,0,0,0,0,0,0\n")
    with pytest.raises(InputError, match=r"line 2: a pose row needs the column 'x'"):
        load_calibration_data(path)


def test_too_few_experiments_for_the_freed_parameters(tmp_path, params):
    path = _csv(tmp_path, HEADER + "".join("tilt,0,0,0,0,0,0,0.1,0.2\n" for _ in range(5)))
    data = load_calibration_data(path)
    with pytest.raises(InputError, match=r"too few experiments: 5 rows give 10 measured "
                                         r"values for 44 free parameters"):
        calibrate(CalibrationProblem(params, data))


def test_an_unreachable_experiment_is_named(tmp_path, params):
    path = _csv(tmp_path, HEADER + "tilt,0,0,0,0,0,0,0.1,0.2\n"
                "tilt,60,60,-60,-60,0,0,0,0\n" + "tilt,0,0,0,0,0,0,0.1,0.2\n" * 4)
    data = load_calibration_data(path)
    with pytest.raises(InputError, match=r"d\.csv line 3: the platform cannot reach the "
                                         r"commanded servo angles"):
        calibrate(CalibrationProblem(params, data, CalibrationSettings(free=("offsets",))))
    path = _csv(tmp_path, HEADER + "tilt,0,0,0,0,0,85,0.1,0.2\n" * 6)
    with pytest.raises(InputError, match=r"line 2: q6_deg = 85.000 deg is outside the servo "
                                         r"limits \[-70, 70\] deg"):
        calibrate(CalibrationProblem(params, load_calibration_data(path),
                                     CalibrationSettings(free=("offsets",))))


def test_csv_and_npz_round_trip(tmp_path, params):
    rng = np.random.default_rng(15)
    data = simulate(params, params, {"pose": 3, "tilt": 3, "level": 2, "film": 2},
                    cm.NoiseLevels(), rng)
    again = load_calibration_data(write_calibration_csv(data, tmp_path / "a.csv", "hello"))
    assert (tmp_path / "a.csv").read_text().startswith("# hello\nkind,")
    npz = tmp_path / "a.npz"
    np.savez(npz, **to_columns(data))
    from_npz = load_calibration_data(npz)
    for other in (again, from_npz):
        assert list(other.kinds) == list(data.kinds)
        for name in ("commanded", "pose", "ball", "film"):
            assert np.allclose(getattr(other, name), getattr(data, name), equal_nan=True,
                               rtol=1e-9, atol=1e-12)
    with pytest.raises(InputError, match="row 0: kind 'nope'"):
        from_columns({"kind": ["nope"]}, source="a.npz", labels=["a.npz row 0"])
