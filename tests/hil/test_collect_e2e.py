"""Calibration end to end over the link: ``stewart emulate`` with hidden servo offsets and
a hidden base tilt -> ``stewart collect`` -> ``stewart calibrate`` -> ``stewart hil`` on the
calibrated file.

The emulator runs as its own process (the reduced ball model, which adds its base tilt to
the plate's angles: the calibration's base rotation to first order, exact to about 1e-5 rad
for a plate near level at yaw 0, so the level rows are taken at yaw 0). The tracker's
readings of the designed pose rows are the true plate poses: the closed-loop FK of the
commanded angles plus the hidden offsets (the emulator's servos reach them); the level rows
are the ball's own equilibrium search. The plain MPC (no disturbance observer) on the
nominal file settles the ball tens of millimetres off the centre; on the calibrated file
within 2 mm.
"""

import csv
from dataclasses import replace

import numpy as np
import pytest

from stewart.calibration.synthetic import workspace_poses
from stewart.cli.app import main
from stewart.hil.bench import start_emulator, stop_emulator
from stewart.hil.runner import RunSettings, run_hil
from stewart.kinematics.analytic import analytic_ik
from stewart.kinematics.closed_loop import Kinematics
from stewart.model import build_model
from stewart.params import load_params

TILT_DEG = (0.45, -0.3)
OFFSETS_DEG = (1.8, -1.2, 0.7, 1.5, -1.9, 1.1)
HIDDEN = ["--base-tilt-deg", ",".join(map(str, TILT_DEG)),
          "--servo-offsets-deg", ",".join(map(str, OFFSETS_DEG))]


def _settle(params_path, tmp_path, name) -> float:
    params = load_params(params_path)
    emulate, path, report_path = start_emulator(extra=[*HIDDEN, "--ball", "0.02,-0.01"])
    try:
        result = run_hil(params, RunSettings(port=path, controller="mpc",
                                             log=tmp_path / f"{name}.tlog", duration=8.0))
    finally:
        report = stop_emulator(emulate, report_path)
    assert result.ok, result.reason
    return float(np.linalg.norm(np.array(report["ball"])))


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("collect")
    params = load_params()
    # 16 tracker poses around home that both the nominal and the true platform reach.
    true = replace(params, servo_zero_offsets=tuple(np.radians(OFFSETS_DEG)))
    poses = workspace_poses(params, 16, np.random.default_rng(3), also=true)
    commanded = analytic_ik(params, poses).servo_angles
    header = ["kind", *(f"q{i}_deg" for i in range(1, 7))]
    readings = [["pose", "x", "y", "z", "alpha_deg", "beta_deg", "gamma_deg"]]
    kin = Kinematics(build_model(params))
    with open(tmp / "design.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for k, q in enumerate(commanded, start=1):
            writer.writerow(["pose", *np.degrees(q)])
            fk = kin.forward(q + np.radians(OFFSETS_DEG))
            assert fk.found
            readings.append([k, *fk.pose[:3], *np.degrees(fk.pose[3:])])
    with open(tmp / "readings.csv", "w", newline="") as f:
        csv.writer(f).writerows(readings)
    emulate, path, report_path = start_emulator(extra=HIDDEN)
    try:
        code = main(["collect", "--port", path, "--design", str(tmp / "design.csv"),
                     "--readings", str(tmp / "readings.csv"), "--level", "6",
                     "--level-yaw-deg", "0", "--film-auto", "--out", str(tmp / "data.csv")])
    finally:
        report = stop_emulator(emulate, report_path)
    assert report["enabled"] is False
    assert code == 0, "stewart collect failed (its message is in the captured stderr)"
    out = tmp / "cal"
    assert main(["calibrate", str(tmp / "data.csv"), "--free", "offsets,base_tilt",
                 "--out", str(out), "--no-plots", "--sigma-level-deg", "0.02"]) == 0
    return out / "default_calibrated.toml", tmp


def test_calibration_recovers_the_hidden_offsets_and_tilt(calibrated):
    cal = load_params(calibrated[0])
    offsets = np.degrees(cal.servo_zero_offsets) - OFFSETS_DEG
    tilt = np.degrees(cal.base_tilt) - TILT_DEG
    print(f"offset errors {np.round(offsets, 4).tolist()} deg, tilt errors "
          f"{np.round(tilt, 4).tolist()} deg")
    assert np.abs(offsets).max() < 0.3, offsets
    assert np.abs(tilt).max() < 0.05, tilt


def test_the_calibrated_file_centres_the_ball_with_the_plain_mpc(calibrated):
    path, tmp = calibrated
    nominal = _settle(None, tmp, "nominal")
    centred = _settle(path, tmp, "calibrated")
    print(f"ball settled {nominal * 1e3:.1f} mm off the centre (nominal file), "
          f"{centred * 1e3:.2f} mm (calibrated)")
    assert nominal > 0.01, nominal
    assert centred < 2e-3, centred
