import json

import numpy as np
import pytest

from stewart import geometry as geo
from stewart.cli import main
from stewart.params import dump_params


def _json(capsys):
    return json.loads(capsys.readouterr().out)


def test_geometry_json_has_the_documented_keys(capsys, params):
    assert main(["geometry", "--json"]) == 0
    out = _json(capsys)
    for key in ("base_points", "plate_points", "servo_mount_angles", "arm_length",
                "rod_length", "home_pose", "ball_radius", "plate_surface_height",
                "servo_angle_convention"):
        assert key in out
    assert np.array(out["base_points"]).shape == (6, 3)
    assert np.array(out["plate_points"]).shape == (6, 3)
    assert len(out["home_pose"]) == 6
    assert np.allclose(out["servo_mount_angles"], np.radians([90, 90, 330, 330, 210, 210]))


def test_ik_json_reports_all_three_and_agrees(capsys, home):
    pose = home + np.array([0.002, 0, 0, 0.1, -0.05, 0.02])
    assert main(["ik", "--pose", ",".join(f"{v!r}" for v in pose.tolist()), "--json"]) == 0
    out = _json(capsys)
    assert out["reachable"] is True
    sa = out["servo_angles"]
    assert set(sa) == {"pinocchio", "analytic", "analytic_as_printed"}
    assert np.max(np.abs(np.array(sa["pinocchio"]) - sa["analytic"])) < 1e-9


def test_ik_deg_flag_converts_only_the_angles(capsys, home):
    pose_deg = [0, 0, home[2], 5.0, -3.0, 1.0]
    main(["ik", "--pose", ",".join(map(str, pose_deg)), "--deg", "--json"])
    deg = _json(capsys)
    pose_rad = [0, 0, home[2], *np.radians([5.0, -3.0, 1.0])]
    main(["ik", "--pose", ",".join(f"{float(v)!r}" for v in pose_rad), "--json"])
    rad = _json(capsys)
    assert np.allclose(deg["servo_angles"]["pinocchio"], rad["servo_angles"]["pinocchio"])


def test_unreachable_pose_is_said_and_sends_no_angles(capsys, home):
    assert main(["ik", "--pose", f"0,0,{home[2] + 0.06},0,0,0", "--json"]) == 1
    out = _json(capsys)
    assert out["reachable"] is False
    assert out["servo_angles"]["pinocchio"] is None
    assert "leg" in out["reason"]


def test_fk_json_and_round_trip(capsys, kin, home):
    pose = home + np.array([0, 0.003, 0, -0.05, 0.12, 0])
    servo = kin.inverse(pose).servo_angles
    assert main(["fk", "--servos", ",".join(f"{v!r}" for v in servo.tolist()), "--json"]) == 0
    out = _json(capsys)
    assert out["reachable"] is True
    assert np.allclose(out["pose"], pose, atol=1e-9)


def test_many_poses_from_a_csv_file(tmp_path, capsys, home):
    path = tmp_path / "poses.csv"
    lines = ["x,y,z,alpha,beta,gamma", "# degrees"]
    for a in (-10, 0, 10):
        lines.append(f"0,0,{home[2]},{a},{a / 2},0")
    lines.append(f"0,0,{home[2] + 0.06},0,0,0")
    path.write_text("\n".join(lines) + "\n")
    assert main(["ik", "--poses", str(path), "--deg"]) == 1  # the last one is unreachable
    records = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["reachable"] for r in records] == [True, True, True, False]
    servo_path = tmp_path / "servos.csv"
    servo_path.write_text("\n".join(",".join(map(repr, r["servo_angles"]["pinocchio"]))
                                    for r in records[:3]) + "\n")
    assert main(["fk", "--poses", str(servo_path)]) == 0
    poses = [json.loads(line)["pose"] for line in capsys.readouterr().out.splitlines()]
    assert np.allclose(poses[2][3:5], np.radians([10, 5]), atol=1e-9)


@pytest.mark.parametrize(("argv", "message"), [
    (["ik", "--pose", "0,0,0.08"], "needs 6"),
    (["ik", "--pose", "0,0,0.08,0,zero,0"], "not a number"),
    (["ik", "--pose", "0,0,0.08,0,inf,0"], "finite"),
    (["ik", "--pose", "0,0,0.08,0,2,0"], "outside (-pi/2, pi/2)"),
    (["fk", "--servos", "0,0,0,0,0,4"], "servo 6"),
    (["geometry", "--params", "/nonexistent.toml"], "readable"),
])
def test_bad_input_is_a_clear_error(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_params_option_works_for_the_kinematics_commands(tmp_path, capsys, params):
    other = params.with_changes(name="long_rods", rod_length=0.1)
    path = tmp_path / "long.toml"
    path.write_text(dump_params(other))
    assert main(["geometry", "--json", "--params", str(path)]) == 0
    height = _json(capsys)["home_pose"][2]
    assert np.isclose(height, geo.home_pose(other)[2])
    assert main(["ik", "--pose", f"0,0,{height},0.1,0,0", "--json", "--params", str(path)]) == 0
    assert _json(capsys)["reachable"]


def test_urdf_check_passes_on_the_committed_file(capsys):
    assert main(["urdf", "--check"]) == 0


def test_urdf_writes_a_custom_platform(tmp_path, params, capsys):
    path = tmp_path / "p.toml"
    path.write_text(dump_params(params.with_changes(name="mine")))
    assert main(["urdf", "--params", str(path), "--out", str(tmp_path)]) == 0
    assert (tmp_path / "stewart_mine.urdf").exists()
