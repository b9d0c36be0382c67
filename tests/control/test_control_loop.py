import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stewart.control.controllers.pid import PID, PIDSettings
from stewart.control.loop import ControlLoop, load_log
from stewart.control.observers.direct import DirectObserver
from stewart.control.references import QuinticMove, Setpoint, Square, quintic
from stewart.exceptions import InputError
from stewart.validation.sil.plants import FullModelPlant, ReducedModelPlant, SensorSettings

# Gentle gains: with the ball centre 35 mm above the plate's rotation point, a plate move
# shifts the ball (transport), and eq. 18's difference quotient turns that shift into a
# velocity: the loop is unstable at 200 Hz once kd (5/7)(h + 2/5 r) / Ts > 1, kd > 0.23 s.
GENTLE = PIDSettings(kp=0.4, ki=0.0, kd=0.15)


def test_quintic_and_references():
    s = np.linspace(0, 1, 101)
    y = quintic(s)
    assert y[0] == 0 and y[-1] == 1 and np.all(np.diff(y) >= 0)
    dy = np.gradient(y, s)
    assert abs(dy[0]) < 1e-3 and abs(dy[-1]) < 1e-3
    sq = Square(side=0.1, side_time=1.0)
    assert np.allclose(sq.position(np.array([0.0, 1.0, 2.0, 3.0, 4.0])),
                       [[0.05, -0.05], [0.05, 0.05], [-0.05, 0.05], [-0.05, -0.05],
                        [0.05, -0.05]])
    preview = QuinticMove((0, 0), (0.05, 0), 0.0, 1.0).preview(0.5, 20)
    assert preview.shape == (21, 2) and np.all(np.diff(preview[:, 0]) > 0)
    with pytest.raises(InputError):
        Setpoint((0.5, 0.0))


@given(side_time=st.sampled_from([0.05, 0.5, 1.0, 1.3, 2.5, 0.0503]),
       start=st.sampled_from([0.0, 0.25, 1.0, 0.0031]),
       dt=st.sampled_from([0.005, 0.01, 0.004, 0.0033]),
       k=st.integers(0, 5000), horizon=st.integers(0, 40))
def test_square_preview_table_is_the_quintics(side_time, start, dt, k, horizon):
    """The square's preview from its one-period table (on the tick grid, whole-tick period
    and start) equals the quintics evaluated at t + j dt, and off the grid or for other
    periods the quintics are used: either way the same positions to rounding."""
    sq = Square(side=0.1, side_time=side_time, start=start)
    for t in (k * dt, k * dt + 0.3 * dt):
        got = sq.preview(t, horizon, dt)
        want = sq.position(t + dt * np.arange(horizon + 1))
        assert got.shape == (horizon + 1, 2)
        # (both read the quintics at times rounded differently: t + j dt against start +
        # i dt; the positions then differ by the time's rounding times the speed)
        v_max = 1.875 * sq.side / side_time
        atol = 8 * np.finfo(float).eps * (1.0 + t) * v_max + 1e-17
        np.testing.assert_allclose(got, want, rtol=0, atol=atol)
    whole = abs(4 * side_time / dt - round(4 * side_time / dt)) < 1e-9
    assert (sq._tables[dt] is not False) == whole       # the table is used where it can be


def test_pid_signs_push_the_ball_back(stewart):
    from stewart.control.interfaces import Estimate

    pid = PID()
    out = pid.compute(Estimate(x=np.array([0.02, 0.0, -0.01, 0.0])), np.zeros((1, 2)),
                      np.zeros(2))
    # x > 0 needs beta < 0 (x'' = +5/7 g beta); y < 0 needs alpha < 0 (y'' = -5/7 g alpha).
    assert out.plate_angles[0] < 0 and out.plate_angles[1] < 0
    assert np.all(np.abs(out.plate_angles) <= 0.2)


def test_pid_integrator_does_not_wind_up():
    from stewart.control.interfaces import Estimate

    pid = PID(PIDSettings(kp=1.0, ki=1.0, kd=0.0))
    big = Estimate(x=np.array([0.5, 0.0, 0.0, 0.0]))
    for _ in range(1000):
        out = pid.compute(big, np.zeros((1, 2)), np.zeros(2))
    assert out.plate_angles[0] == pytest.approx(-0.2)
    assert abs(pid._sum[0]) * 1.0 <= 0.2 + 1e-12


def test_closed_loop_on_the_reduced_plant_reaches_a_setpoint(params, stewart, tmp_path):
    plant = ReducedModelPlant(stewart)
    loop = ControlLoop(params, plant, DirectObserver(), PID(GENTLE), Setpoint((0.02, -0.01)))
    log = loop.run(8.0, ball=(-0.03, 0.02))
    data = log.arrays()
    assert np.allclose(data["measurement"][-1], [0.02, -0.01], atol=3e-3)
    assert np.all(data["ik_ok"] == 1)
    path = log.save(tmp_path / "run.npz", {"controller": "pid"})
    again = load_log(path)
    assert np.array_equal(again["measurement"], data["measurement"])


def test_closed_loop_on_the_full_model_with_noise(params, stewart):
    plant = FullModelPlant(stewart, sensor=SensorSettings(noise=2e-4, seed=3))
    loop = ControlLoop(params, plant, DirectObserver(), PID(GENTLE), Setpoint((0.0, 0.0)))
    data = loop.run(8.0, ball=(0.03, -0.02)).arrays()
    assert np.linalg.norm(data["measurement"][-100:].mean(axis=0)) < 5e-3
    assert plant.simulator.events == []


def test_plot_command_turns_a_log_into_a_figure(params, stewart, tmp_path, capsys):
    from stewart.cli import main

    loop = ControlLoop(params, ReducedModelPlant(stewart), DirectObserver(), PID(GENTLE),
                       Setpoint((0.0, 0.0)))
    path = loop.run(0.5, ball=(0.01, 0.0)).save(tmp_path / "log.npz")
    assert main(["plot", str(path)]) == 0
    assert (tmp_path / "log.png").stat().st_size > 20_000
    assert main(["plot", str(tmp_path / "missing.npz")]) == 2
