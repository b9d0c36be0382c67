import numpy as np
import pytest

from stewart.dynamics.platform import GRAVITY, DynamicsSettings, PlatformDynamics, _Body
from stewart.dynamics.simulator import SimulationSettings, Simulator
from stewart.exceptions import InputError, UnreachablePoseError


def _ball_acceleration_in_plate(sim, a):
    idx = sim.idx
    plate = _Body.of(sim.q[idx.plate_q], sim.v[idx.plate_v])
    ball = _Body.of(sim.q[idx.ball_q], sim.v[idx.ball_v])
    acc_world = ball.point_acceleration(a[idx.ball_v], np.zeros(3))
    return plate.rotation.T @ acc_world


@pytest.mark.parametrize(("alpha", "beta"), [(0.0, 0.1), (-0.08, 0.0), (0.05, -0.12)])
def test_ball_on_a_held_plate_accelerates_at_five_sevenths_g_sin_tilt(stewart, home, alpha,
                                                                      beta):
    sim = Simulator(stewart, SimulationSettings(servo_model="locked"))
    sim.reset(home + np.array([0, 0, 0, alpha, beta, 0]))
    tau = np.zeros(stewart.model.nv)
    a, force = sim.dynamics.accelerations(sim.q, sim.v, tau, True)
    acc = _ball_acceleration_in_plate(sim, a)
    # Gravity in the plate frame: R^T [0, 0, -g] = [g sin b, -g sin a cos b, -g cos a cos b].
    expected = 5 / 7 * GRAVITY * np.array([np.sin(beta), -np.sin(alpha) * np.cos(beta)])
    assert np.allclose(acc[:2], expected, rtol=1e-3, atol=1e-9)
    mass = stewart.params.ball_mass
    assert force.normal == pytest.approx(mass * GRAVITY * np.cos(alpha) * np.cos(beta),
                                         rel=1e-3)
    # Rolling needs friction 2/7 m g sin(tilt) along the slope.
    assert np.linalg.norm(force.tangential) == pytest.approx(
        2 / 7 * mass * np.linalg.norm(GRAVITY * np.array(
            [np.sin(beta), np.sin(alpha) * np.cos(beta)])), rel=1e-3)


def test_rolling_ball_with_spin_keeps_its_velocity_on_a_level_plate(stewart):
    sim = Simulator(stewart, SimulationSettings(servo_model="locked"))
    sim.reset(ball=(0.0, 0.0), ball_velocity=(0.1, -0.05))
    sim.v[sim.idx.ball_v[3:]] += np.array([0, 0, 40.0])   # spin about the normal
    a, _ = sim.dynamics.accelerations(sim.q, sim.v, np.zeros(stewart.model.nv), True)
    assert np.allclose(_ball_acceleration_in_plate(sim, a), 0, atol=1e-8)


def test_simulated_ball_follows_the_closed_form_on_a_tilted_plate(stewart, home):
    beta = 0.05
    sim = Simulator(stewart, SimulationSettings(servo_model="locked", integrator="rk4",
                                                physics_dt=0.001, contact_refresh=1))
    sim.reset(home + np.array([0, 0, 0, 0, beta, 0]))
    for _ in range(100):
        obs = sim.step()
    x_expected = 0.5 * 5 / 7 * GRAVITY * np.sin(beta) * obs.t**2
    assert obs.ball[0] == pytest.approx(x_expected, rel=1e-4)
    assert abs(obs.ball[1]) < 1e-9


def test_energy_is_conserved_with_locked_actuators(stewart, home):
    """The ball rolls on a tilted plate held still, for 1 s: its energy (about 1e-2 J is
    exchanged between potential and kinetic) drifts by less than 1e-8 J with RK4 at 1 ms
    (9e-10 J measured), and the drift falls at fourth order with the step (integration
    error, not a model error)."""
    drifts = []
    for dt in (1e-3, 5e-4):
        sim = Simulator(stewart, SimulationSettings(servo_model="locked", integrator="rk4",
                                                    physics_dt=dt, contact_refresh=1))
        sim.reset(home + np.array([0, 0, 0, 0.06, -0.04, 0]), ball=(-0.02, 0.01),
                  ball_velocity=(0.05, 0.08))
        e0 = sim.energy()
        energies = []
        for _ in range(200):
            sim.step()
            energies.append(sim.energy())
        drifts.append(np.max(np.abs(np.array(energies) - e0)))
        assert np.ptp(energies) < 1e-5 + drifts[-1]
    assert drifts[0] < 1e-8
    assert drifts[1] < drifts[0] / 8


def test_energy_is_conserved_by_the_passive_mechanism(stewart, home):
    """Servos unpowered, no friction: the whole mechanism sags under gravity, the ball
    rolls; kinetic + potential energy stays constant (RK4: to 1e-10 J at 1 ms, falling at
    fourth order with the step)."""
    drifts = []
    for dt in (1e-3, 5e-4):
        sim = Simulator(stewart, SimulationSettings(
            servo_model="free", integrator="rk4", physics_dt=dt, contact_refresh=1,
            dynamics=DynamicsSettings(armature=True)))
        sim.reset(home, ball=(0.02, 0.0))
        e0 = sim.energy()
        for _ in range(16):          # 80 ms: the plate drops a few mm
            sim.step()
        drifts.append(abs(sim.energy() - e0))
        assert sim.observe().plate_pose[2] < home[2] - 5e-4    # it really moved
    assert drifts[1] < 1e-9                        # [J], of a potential change of ~1e-2 J
    assert drifts[1] < drifts[0] / 8


def balance_command(obs, previous, gain=0.5, damping=0.25, rate=0.5, dt=0.005):
    """A gentle PD on the true ball state, rate-limited (signs of the full model:
    x'' = +5/7 g beta, y'' = -5/7 g alpha)."""
    (x, y), (vx, vy) = obs.ball, obs.ball_velocity
    wanted = np.array([gain * y + damping * vy, -(gain * x + damping * vx)])
    step = np.clip(wanted - previous, -rate * dt, rate * dt)
    return np.clip(previous + step, -0.1, 0.1)


def test_loop_closure_drift_stays_below_a_micrometre_over_ten_seconds(stewart, home):
    """Servo model on, a gentle controller balancing the ball for 10 s."""
    sim = Simulator(stewart, SimulationSettings())
    obs = sim.reset(home, ball=(0.03, -0.02))
    command = np.zeros(2)
    worst = 0.0
    for k in range(2000):                               # 10 s at 200 Hz
        command = balance_command(obs, command)
        obs = sim.command_pose(home + np.array([0, 0, 0, command[0], command[1], 0]))
        if k % 10 == 0:
            worst = max(worst, sim.loop_residual())
    assert worst < 1e-8                 # 6e-10 m measured (RK4 with Baumgarte)
    assert obs.contact and not sim.events
    assert np.linalg.norm(obs.ball) < 0.005     # balanced near the centre


def _ratios(run, steps):
    """Error ratios for halved steps: errors of ``run(dt)`` against the finest step."""
    reference = run(steps[-1])
    errors = np.array([np.max(np.abs(run(dt) - reference)) for dt in steps[:-1]])
    return errors, errors[:-1] / errors[1:]


@pytest.mark.parametrize(("integrator", "coarsest", "low", "high"),
                         [("rk4", 0.005, 12.0, 26.0), ("euler", 0.00125, 1.6, 2.6)])
def test_convergence_order_with_the_servos_locked(stewart, home, integrator, coarsest, low,
                                                  high):
    """A ball rolling with spin across a held, tilted plate: halving the step divides the
    error by 2^p, p the method's order (RK4 on the configuration space: 16; semi-implicit
    Euler: 2). Pinocchio's integrate() with the stages' twists averaged would give 4."""

    def run(dt):
        sim = Simulator(stewart, SimulationSettings(physics_dt=dt, integrator=integrator,
                                                    servo_model="locked"))
        sim.reset(home + np.array([0, 0, 0, 0.03, -0.02, 0.02]), ball=(0.02, -0.03),
                  ball_velocity=(0.1, 0.15))
        for _ in range(60):
            obs = sim.step()
        assert not sim.events
        return np.concatenate([obs.ball, obs.ball_velocity])

    errors, ratios = _ratios(run, [coarsest, coarsest / 2, coarsest / 4, coarsest / 32])
    # (Measured: RK4 32 then 21 from 5 ms, the coarsest pair not yet asymptotic; Euler 2.1.)
    assert np.all(ratios > low) and ratios[-1] < high, (errors, ratios)


def test_rk4_keeps_its_order_under_the_servo_model_with_every_kink_a_step_end(stewart, home):
    """The servo model on a smooth commanded motion (tilt, yaw, heave, translation). With
    steps ending at every kink of the rate-limited references and no deadband, saturation
    or quantisation (state kinks), the full model converges at fourth order."""
    from dataclasses import replace

    from stewart.model import build_model

    p = stewart.params
    smooth = build_model(p.with_changes(servo_model=replace(
        p.servo_model, deadband=0.0, torque_limit=100.0, quantisation=0.0)))

    def run(dt):
        sim = Simulator(smooth, SimulationSettings(physics_dt=dt, servo_events="all"))
        sim.reset(home, ball=(0.01, 0.02), ball_velocity=(0.05, -0.1))
        for k in range(1, 41):
            t = 0.005 * k
            obs = sim.command_pose(home + np.array([0.002 * np.sin(4 * t), 0.0,
                                                    0.003 * np.sin(5 * t),
                                                    0.05 * np.sin(6 * t),
                                                    0.04 * np.sin(9 * t + 1.0),
                                                    0.03 * np.sin(3 * t)]))
        return np.concatenate([obs.ball, obs.plate_pose])

    errors, ratios = _ratios(run, [0.005, 0.0025, 0.00125, 0.005 / 32])
    assert np.all(ratios > 10.0), (errors, ratios)


def test_base_tilt_acts_like_a_plate_angle(stewart, home):
    tilt = 0.02
    sim = Simulator(stewart, SimulationSettings(
        servo_model="locked", dynamics=DynamicsSettings(base_tilt=(tilt, 0.0))))
    sim.reset(home)
    a, _ = sim.dynamics.accelerations(sim.q, sim.v, np.zeros(stewart.model.nv), True)
    acc = _ball_acceleration_in_plate(sim, a)
    assert acc[1] == pytest.approx(-5 / 7 * GRAVITY * np.sin(tilt), rel=1e-3)
    assert abs(acc[0]) < 1e-9


def test_lift_off_is_reported_and_the_ball_lands_again(stewart, home):
    """Low gravity (3 m/s^2) and a fast plate motion: the ball leaves the plate; the contact
    never pulls, lift-off and touchdown are logged."""
    sim = Simulator(stewart, SimulationSettings(dynamics=DynamicsSettings(gravity=3.0)))
    sim.reset(home)
    forces = []
    for k in range(200):
        dz = 0.008 if (k // 10) % 2 == 0 else -0.008
        obs = sim.command_pose(home + np.array([0, 0, dz, 0, 0, 0]))
        if obs.contact:
            forces.append(obs.normal_force)
    kinds = [e.kind for e in sim.events]
    assert kinds[0] == "lift-off" and "touchdown" in kinds
    assert min(forces) >= 0.0


def test_unreachable_command_raises_and_bad_settings(stewart, home):
    sim = Simulator(stewart)
    sim.reset(home)
    with pytest.raises(UnreachablePoseError):
        sim.command_pose(home + np.array([0, 0, 0.06, 0, 0, 0]))
    with pytest.raises(InputError, match=r"physics_dt = 0\.5 s: allowed"):
        SimulationSettings(physics_dt=0.5)
    with pytest.raises(InputError, match="servo_model"):
        SimulationSettings(servo_model="magic")
    with pytest.raises(InputError, match="integrator = 'midpoint': allowed 'rk4', 'euler'"):
        SimulationSettings(integrator="midpoint")
    with pytest.raises(InputError, match="servo_events"):
        SimulationSettings(servo_events="some")
    with pytest.raises(InputError, match="off the plate"):
        sim.reset(home, ball=(0.5, 0.0))
    with pytest.raises(InputError, match="base_tilt"):
        DynamicsSettings(base_tilt=(1.0, 0.0))


def test_contact_response_from_the_factorisation_is_the_loops_response(stewart, home):
    """The accelerations are those of the loops under the returned contact force (plate
    axes -> world, on the ball at the contact point, minus on the plate): one more
    constraintDynamics solve with that force as joint torques gives the same result."""
    import pinocchio as pin

    sim = Simulator(stewart)
    sim.reset(home, ball=(0.02, -0.01), ball_velocity=(0.1, 0.05))
    for k in range(1, 30):
        sim.command_pose(home + np.array([0, 0, 0, 0.08 * np.sin(0.05 * k), 0.05, 0]))
    dyn, q, v = sim.dynamics, sim.q, sim.v
    tau = sim._torques(q, v, None)
    a, force = dyn.accelerations(q, v, tau, True)
    rot_p = pin.XYZQUATToSE3(q[sim.idx.plate_q]).rotation
    f_world = rot_p @ np.r_[force.tangential, force.normal]
    jac = dyn._jac.copy()                       # the contact Jacobian of that evaluation
    direct = pin.constraintDynamics(dyn.model, dyn._data, q, v, tau + jac.T @ f_world,
                                    dyn._loops, dyn._loop_datas, dyn.prox)
    assert np.allclose(a, direct, rtol=1e-9, atol=1e-9 * np.abs(a).max())
    assert force.normal > 0


def test_dynamics_are_fast_enough_to_benchmark(stewart):
    """Not a speed assertion (the benchmark reports the real-time factor): the evaluation
    runs and returns finite numbers."""
    dyn = PlatformDynamics(stewart)
    q, v = stewart.q_home, np.zeros(stewart.model.nv)
    a, force = dyn.accelerations(q, v, np.zeros(stewart.model.nv), True)
    assert np.all(np.isfinite(a)) and force.normal > 0


def test_full_model_ball_agrees_with_the_exact_reduced_model(stewart, home):
    """The ball of the full Pinocchio model, on the plate that the servos move, against the
    independently derived reduced model (stewart.ball.models) driven by the same
    plate motion: agreement to integration accuracy."""
    import pinocchio as pin

    from stewart.ball.models import BallParams, PlateKinematics, exact_rhs

    sim = Simulator(stewart, SimulationSettings(contact_refresh=1, physics_dt=0.0005,
                                                integrator="euler"))
    sim.reset(home, ball=(0.01, -0.01))
    idx = sim.idx
    record = []
    evaluate = sim._acceleration

    def recording(q, v, reference=None):
        a = evaluate(q, v, reference)
        record.append((q.copy(), v.copy(), a.copy()))
        return a

    sim._acceleration = recording
    for k in range(60):
        t = 0.005 * k
        obs = sim.command_pose(home + np.array(
            [0, 0, 0.002 * np.sin(6 * t), 0.03 * np.sin(5 * t), 0.04 * np.sin(7 * t), 0]))
    ball = BallParams.from_platform(stewart.params)
    state = np.array([0.01, 0.0, -0.01, 0.0, 0.0])
    for q, v, a in record:      # the same semi-implicit Euler steps as the simulator
        rot = pin.XYZQUATToSE3(q[idx.plate_q]).rotation
        vl, al = v[idx.plate_v], a[idx.plate_v]
        kin = PlateKinematics(rot, vl[3:], al[3:], al[:3] + np.cross(vl[3:], vl[:3]))
        d = exact_rhs(state, kin, ball)
        state[[1, 3, 4]] += 0.0005 * d[[1, 3, 4]]
        state[[0, 2]] += 0.0005 * state[[1, 3]]
    assert np.allclose(obs.ball, state[[0, 2]], atol=1e-6)
    assert np.allclose(obs.ball_velocity, state[[1, 3]], atol=1e-5)
    assert np.linalg.norm(obs.ball - [0.01, -0.01]) > 1e-3    # the ball did move
