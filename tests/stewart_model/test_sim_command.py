import csv

import numpy as np
import pytest

from stewart.cli import main
from stewart.cli.sim import motion_function, parse_plate_motion
from stewart.exceptions import InputError


def test_plate_motion_syntax_and_derivatives(home):
    channels = parse_plate_motion("beta=sin:0.05@2,beta=step:0.02@0.5,alpha=0.01,z=ramp:0.01@1")
    f = motion_function(channels, home)
    t = np.array([0.1, 0.6, 1.5])
    pose, rate, acc = f(t)
    w = 2 * np.pi * 2
    assert np.allclose(pose[:, 4], 0.05 * np.sin(w * t) + np.where(t >= 0.5, 0.02, 0))
    assert np.allclose(pose[:, 3], 0.01) and np.allclose(pose[:, 2] - home[2], [0, 0, 0.005])
    assert np.allclose(rate[:, 4], 0.05 * w * np.cos(w * t))
    assert np.allclose(acc[:, 4], -0.05 * w * w * np.sin(w * t))
    eps = 1e-6
    numeric = (f(t + eps)[0][:, 4] - f(t - eps)[0][:, 4]) / (2 * eps)
    assert np.allclose(numeric, rate[:, 4], atol=1e-6)
    deg = parse_plate_motion("alpha=sin:3@1", deg=True)["alpha"][0]
    assert deg.value == pytest.approx(np.radians(3))


@pytest.mark.parametrize("bad", ["", "theta=0.1", "beta=sin:0.1", "beta=step:a@1",
                                 "beta=wobble:1@2", "beta=sin:0.1@1000"])
def test_bad_plate_motion_is_a_clear_error(bad):
    with pytest.raises(InputError, match="plate-motion"):
        parse_plate_motion(bad)


def test_sim_command_writes_csv_plot_and_replay(tmp_path, capsys):
    out, plot, html = tmp_path / "run.csv", tmp_path / "ball.png", tmp_path / "replay.html"
    code = main(["sim", "--plate-motion", "beta=0.05", "--duration", "0.3", "--out",
                 str(out), "--plot", str(plot), "--html", str(html)])
    assert code == 0
    with out.open() as f:
        header = f.readline()
        rows = list(csv.DictReader(f))
    # The method and step head the file (a comment line), then the columns.
    assert header.startswith("# stewart sim: RK4") and "2.5 ms" in header
    assert len(rows) == 61
    for key in ("t", "x", "y", "z", "alpha", "beta", "gamma", "ball_x", "ball_y",
                "servo_1", "servo_6"):
        assert key in rows[0]
    # The ball rolls towards +x on a plate tilted by +beta (5/7 g sin(beta)).
    t, x = float(rows[-1]["t"]), float(rows[-1]["ball_x"])
    assert x == pytest.approx(0.5 * 5 / 7 * 9.81 * np.sin(0.05) * t**2, rel=0.1)
    assert abs(float(rows[-1]["beta"]) - 0.05) < 0.005       # simulated, not commanded
    assert plot.stat().st_size > 10_000 and html.stat().st_size > 100_000


def test_sim_integrator_and_step_options(tmp_path, capsys):
    out = tmp_path / "euler.csv"
    args = ["sim", "--plate-motion", "beta=0.05", "--duration", "0.05", "--plot",
            str(tmp_path / "p.png"), "--html", str(tmp_path / "h.html")]
    assert main([*args, "--integrator", "euler", "--dt", "0.001", "--out", str(out)]) == 0
    assert out.read_text().startswith("# stewart sim: semi-implicit Euler (first order), "
                                      "steps of at most 1 ms")
    assert "integration: semi-implicit Euler" in capsys.readouterr().out
    assert main([*args, "--dt", "0.02"]) == 2
    assert "--dt = 0.02 s: allowed" in capsys.readouterr().err
    assert main([*args, "--integrator", "midpoint"]) == 2


def test_sim_rejects_an_unreachable_motion(tmp_path, capsys):
    assert main(["sim", "--plate-motion", "z=0.06", "--duration", "0.1", "--plot",
                 str(tmp_path / "p.png"), "--html", str(tmp_path / "h.html")]) == 2
    assert "not reachable" in capsys.readouterr().err


def test_mjcf_command(tmp_path, capsys):
    path = tmp_path / "stewart.xml"
    assert main(["mjcf", "--out", str(path)]) == 0
    text = path.read_text()
    assert text.count("<connect ") == 6 and text.count("<position ") == 6


def test_bench_sim_reports_a_real_time_factor(capsys):
    assert main(["bench", "sim", "--seconds", "0.2", "--json"]) == 0
    import json

    figures = json.loads(capsys.readouterr().out)
    assert figures["plant"]["real_time_factor"] > 0
    assert figures["with_ik"]["ticks"] == 40
    s = figures["settings"]
    assert (s["integrator"], s["physics_dt_s"]) == ("rk4", 0.0025)
    # RK4, 4 evaluations per step, 3 steps per 5 ms tick (2, 2 and 1 ms: the commands
    # take over 4 ms after each tick), the last evaluation of a step reused by the next.
    assert figures["plant"]["evaluations_per_second"] == pytest.approx(2400, abs=10)
