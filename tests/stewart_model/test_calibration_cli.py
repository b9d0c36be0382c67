"""End-to-end tests of ``stewart calibrate``: the bundled example, user files, the design."""

import json

import numpy as np
import pytest

from stewart.calibration.data import load_calibration_data, write_calibration_csv
from stewart.calibration.model import NoiseLevels
from stewart.calibration.synthetic import perturbed_params, simulate
from stewart.cli import main
from stewart.cli.calibrate import EXAMPLE_PATH
from stewart.params import load_params


def _summary(capsys):
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_the_bundled_example_is_generated_and_up_to_date(tmp_path):
    text = EXAMPLE_PATH.read_text()
    assert text.startswith("# SYNTHETIC example calibration data, GENERATED (not measured)")
    assert main(["calibrate", "--make-example", str(tmp_path / "again.csv")]) == 0
    assert (tmp_path / "again.csv").read_text() == text
    assert load_calibration_data(EXAMPLE_PATH).counts() == {
        "pose": 30, "tilt": 30, "level": 12, "film": 16}


def test_calibrate_the_example_writes_a_usable_parameter_file(tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["calibrate", "--example", "--out", str(out), "--json"]) == 0
    info = _summary(capsys)
    assert info["found"] and 0.8 < info["noise_scale"] < 1.25
    for kind, parts in info["residuals"].items():
        for v in parts.values():
            assert v["rms_after"] < 1.3 * v["noise"] < v["rms_before"] or kind == "film"
    for name in ("default_calibrated.toml", "stewart_default_calibrated.urdf", "summary.json",
                 "estimates.csv", "residuals.csv", "report.md", "residuals.png",
                 "identifiability.png"):
        assert (out / name).stat().st_size > 100, name
    toml = str(out / "default_calibrated.toml")
    calibrated = load_params(toml)
    assert calibrated.is_calibrated and calibrated.name == "default_calibrated"
    # Every other command takes it with --params; its URDF is the one in the report.
    assert main(["urdf", "--params", toml, "--check", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["fk", "--params", toml, "--servos", "0,0,0,0,0,0", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["reachable"]


def test_calibrate_a_user_file_with_fixed_parameters(tmp_path, capsys, params):
    rng = np.random.default_rng(21)
    true = params.with_changes(servo_zero_offsets=(0.02, -0.01, 0.03, -0.02, 0.0, 0.01),
                               base_tilt=(0.015, 0.0))
    data = simulate(true, params, {"tilt": 24, "level": 8}, NoiseLevels(), rng)
    path = write_calibration_csv(data, tmp_path / "mine.csv", "my inclinometer run")
    assert main(["calibrate", str(path), "--out", str(tmp_path / "r"), "--free",
                 "offsets,base_tilt", "--fix", "base_tilt_y", "--no-plots", "--json"]) == 0
    info = _summary(capsys)
    assert info["free_parameters"] == [f"servo_zero_offset_{i}" for i in range(1, 7)] + [
        "base_tilt_x"]
    est = {e["name"]: e for e in info["estimates"]}
    assert est["base_tilt_y"]["estimate"] == 0.0 and est["base_tilt_y"]["status"] == "fixed"
    assert est["arm_length_1"]["status"] == "fixed"
    assert abs(est["base_tilt_x"]["estimate"] - np.degrees(true.base_tilt[0])) < 0.05
    assert info["found"] and 0.7 < info["noise_scale"] < 1.3


def test_user_npz_with_perturbed_geometry(tmp_path, capsys, params):
    from stewart.calibration.data import to_columns

    rng = np.random.default_rng(22)
    true = perturbed_params(params, rng)
    data = simulate(true, params, {"pose": 25, "level": 6}, NoiseLevels(), rng)
    np.savez(tmp_path / "mine.npz", **to_columns(data))
    assert main(["calibrate", str(tmp_path / "mine.npz"), "--out", str(tmp_path / "r"),
                 "--no-plots", "--json"]) == 0
    info = _summary(capsys)
    assert info["experiments"] == {"pose": 25, "tilt": 0, "level": 6, "film": 0}
    assert 0.7 < info["noise_scale"] < 1.3


def test_bad_files_exit_2_naming_the_row(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("kind,q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,alpha_deg,beta_deg\n"
                   "tilt,0,0,0,0,0,0,0.1,0.2\ntilt,0,0,0,0,0,,0.1,0.2\n")
    assert main(["calibrate", str(bad), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "bad.csv line 3: column 'q6_deg'" in err
    assert main(["calibrate", "--out", str(tmp_path / "r")]) == 2
    assert "give a data file" in capsys.readouterr().err
    assert main(["calibrate", "--example", "--free", "arms"]) == 2
    assert "unknown parameter or group 'arms'" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["tilt", "pose"])
def test_design_proposes_reachable_poses_that_beat_random_ones(tmp_path, capsys, kind):
    out = tmp_path / "d"
    assert main(["calibrate", "--design", "24", "--design-kind", kind, "--out", str(out),
                 "--json"]) == 0
    info = _summary(capsys)
    assert info["log_det"]["design"] > info["log_det"]["random"]
    assert (len(info["not_identifiable"]["design"])
            <= len(info["not_identifiable"]["random"]))
    text = (out / "design.csv").read_text().splitlines()
    rows = [line for line in text if line.startswith(kind + ",")]
    assert len(rows) == 24
