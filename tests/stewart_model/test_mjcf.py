"""The MJCF export: structure, determinism, and Pinocchio's (and MuJoCo's) reading of it."""

import argparse
import dataclasses
import math
import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from stewart import geometry as geo
from stewart.description import mjcf
from stewart.description.urdf import COLORS
from stewart.dynamics.platform import DynamicsSettings, PlatformDynamics
from stewart.dynamics.servo import position_loop_gains
from stewart.dynamics.simulator import Simulator
from stewart.kinematics.closed_loop import Kinematics
from stewart.model import build_model
from stewart.params import dump_params, load_params


@pytest.fixture(scope="module")
def mjcf_text(params):
    return mjcf.generate_mjcf(params)


@pytest.fixture(scope="module")
def mjcf_model(params, tmp_path_factory):
    """Pinocchio's model of the MJCF file: (model, point-anchor constraints)."""
    path = mjcf.write_mjcf(params, tmp_path_factory.mktemp("mjcf") / "stewart.xml")
    model, point_anchors, frame_anchors = pin.buildModelAndConstraintsFromMJCF(str(path))
    assert len(frame_anchors) == 0
    return model, list(point_anchors)


def to_mjcf_q(stewart, mjcf_pin_model, q):
    """Our configuration written into Pinocchio's model of the MJCF, joint by joint by name."""
    out = pin.neutral(mjcf_pin_model)
    for ours, theirs in mjcf.pinocchio_joint_names().items():
        j1 = stewart.model.joints[stewart.model.getJointId(ours)]
        j2 = mjcf_pin_model.joints[mjcf_pin_model.getJointId(theirs)]
        assert j1.nq == j2.nq
        out[j2.idx_q:j2.idx_q + j2.nq] = q[j1.idx_q:j1.idx_q + j1.nq]
    return out


def loop_residuals(model, constraints, q):
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    out = []
    for cm in constraints:
        cd = cm.createData()
        cm.calc(model, data, cd)
        out.append(np.array(cd.constraint_position_error))
    return np.array(out)


def random_assemblies(kin, count, seed):
    """Closed-loop FK at random servo-angle sets in +-0.12 rad: ``count`` (q, servo) pairs.

    Sets that do not assemble (a few corners of the box) are skipped.
    """
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(10 * count):
        servo = rng.uniform(-0.12, 0.12, 6)
        fk = kin.forward(servo)
        if fk.found:
            out.append((fk.q, servo))
        if len(out) == count:
            return out
    raise AssertionError(f"only {len(out)} of {count} random servo sets assembled")


# ---------------------------------------------------------------------------- the file
def test_mjcf_structure(mjcf_text, params):
    root = ET.fromstring(mjcf_text)
    assert root.tag == "mujoco" and root.get("model") == "stewart_default"
    compiler = root.find("compiler")
    assert compiler.get("angle") == "radian" and compiler.get("autolimits") == "true"
    world = root.find("worldbody")
    top = world.findall("body")
    assert [b.get("name") for b in top] == ["base_link"], "Pinocchio reads only the first"
    assert root.find(".//freejoint") is None
    assert all(j.get("type") != "free" for j in root.iter("joint"))

    sites = {s.get("name") for s in root.iter("site")}
    connects = root.findall("equality/connect")
    assert [c.get("name") for c in connects] == [f"leg_{i}_closure" for i in range(1, 7)]
    for i, c in enumerate(connects, start=1):
        assert (c.get("site1"), c.get("site2")) == (f"rod_{i}_tip", f"plate_anchor_{i}")
        assert {c.get("site1"), c.get("site2")} <= sites
        assert c.get("body1") is None and c.get("anchor") is None

    joints = {j.get("name"): j for j in root.iter("joint")}
    actuators = root.findall("actuator/position")
    assert [a.get("joint") for a in actuators] == [f"servo_{i}" for i in range(1, 7)]
    limits = [params.servo.angle_min, params.servo.angle_max]
    sm = params.servo_model
    kp, kd = position_loop_gains(params)
    for a in actuators:
        assert np.array(a.get("ctrlrange").split(), float).tolist() == limits
        assert a.get("ctrllimited") == a.get("forcelimited") == "true"
        torques = [-sm.torque_limit, sm.torque_limit]
        assert np.array(a.get("forcerange").split(), float).tolist() == torques
        assert (float(a.get("kp")), float(a.get("kv"))) == (kp, kd)
        assert float(a.get("delay")) == sm.transport_delay
        assert int(a.get("nsample")) == mjcf.delay_samples(sm.transport_delay) == 8
        servo = joints[a.get("joint")]
        assert servo.get("type") == "hinge"
        assert np.array(servo.get("range").split(), float).tolist() == limits
        assert float(servo.get("armature")) == sm.armature
        assert np.array(servo.get("actuatorfrcrange").split(), float).tolist() == torques
    # Only the servo hinges carry armature; --no-delay drops exactly delay and nsample.
    assert {j.get("name") for j in root.iter("joint") if j.get("armature")} == {
        f"servo_{i}" for i in range(1, 7)}
    undelayed = ET.fromstring(mjcf.generate_mjcf(params, servo_delay=False))
    for a, b in zip(actuators, undelayed.findall("actuator/position"), strict=True):
        assert {k: v for k, v in a.attrib.items() if k not in ("delay", "nsample")} == b.attrib

    # Every moving body has its own inertial (no masses from geoms), as in the URDF.
    for body in root.iter("body"):
        assert body.find("inertial") is not None, body.get("name")
    # Colours are the URDF's.
    rgba = {g.get("name"): tuple(float(v) for v in g.get("rgba").split())
            for g in root.iter("geom")}
    assert rgba["ball"] == COLORS["ball"] and rgba["plate"] == COLORS["plate"]
    assert rgba["rod_3"] == COLORS["rod"] and rgba["servo_2_body"] == COLORS["servo"]
    assert {g.get("type") for g in root.iter("geom")} <= {"capsule", "cylinder", "box",
                                                          "sphere"}


def test_every_name_is_documented(mjcf_text):
    root = ET.fromstring(mjcf_text)
    doc = mjcf.__doc__
    names = set()
    for tag in ("body", "joint", "site"):
        names |= {el.get("name") for el in root.iter(tag)}
    names |= {el.get("name") for el in root.find("equality")}
    names |= {el.get("name") for el in root.find("actuator")}
    for name in sorted(names):
        generic = re.sub(r"(?<=_)[1-6](?=_|$)", "i", name)
        assert generic in doc, f"{name!r} ({generic!r}) is not in the module docstring"
    # Names are unique within each MuJoCo namespace.
    for tag in ("body", "joint", "site", "geom"):
        listed = [el.get("name") for el in root.iter(tag)]
        assert len(listed) == len(set(listed)), tag


def test_generation_is_deterministic(params, mjcf_text, tmp_path):
    assert mjcf.generate_mjcf(params) == mjcf_text
    path = mjcf.write_mjcf(params, tmp_path / "sub" / "stewart.xml")
    assert path.read_text(encoding="utf-8") == mjcf_text
    file = tmp_path / "default.toml"
    file.write_text(dump_params(params), encoding="utf-8")
    assert mjcf.generate_mjcf(load_params(file)) == mjcf_text


def test_module_import_is_light():
    code = ("import sys, stewart.description.mjcf; "
            "sys.exit(int(any(m in sys.modules for m in ('pinocchio', 'coal', 'mujoco'))))")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


# ---------------------------------------------------------------------------- Pinocchio
def test_pinocchio_reads_the_same_joints_and_masses(stewart, mjcf_model):
    model, constraints = mjcf_model
    ours = stewart.model
    assert (model.nq, model.nv) == (ours.nq, ours.nv)
    assert model.njoints == ours.njoints
    names = mjcf.pinocchio_joint_names()
    assert set(names.values()) == set(model.names[1:])
    assert pin.computeTotalMass(model) == pytest.approx(pin.computeTotalMass(ours), abs=1e-15)
    for our_name, their_name in names.items():
        j1, j2 = ours.getJointId(our_name), model.getJointId(their_name)
        assert np.abs(ours.inertias[j1].matrix() - model.inertias[j2].matrix()).max() < 1e-15
        jm1, jm2 = ours.joints[j1], model.joints[j2]
        assert (jm1.nq, jm1.nv) == (jm2.nq, jm2.nv)
        if jm1.nq == 1:
            for lim1, lim2 in ((ours.lowerPositionLimit, model.lowerPositionLimit),
                               (ours.upperPositionLimit, model.upperPositionLimit)):
                assert lim1[jm1.idx_q] == pytest.approx(lim2[jm2.idx_q], abs=1e-15)
    # The servo hinges' armature and torque limit, as our dynamics has them.
    dynamics = PlatformDynamics(stewart)
    servo_v = [model.joints[model.getJointId(f"servo_{i}")].idx_v for i in range(1, 7)]
    other_v = np.setdiff1d(np.arange(model.nv), servo_v)
    assert np.all(model.armature[servo_v] == dynamics.armature[stewart.index.servo_v])
    assert np.all(model.armature[other_v] == 0.0)
    assert np.all(model.effortLimit[servo_v] == stewart.params.servo_model.torque_limit)
    # The loops join rod i's tip and plate anchor i, in the file's order.
    plate = model.getJointId(names["plate_free"])
    assert len(constraints) == 6
    for i, cm in enumerate(constraints, start=1):
        assert cm.joint1_id == model.getJointId(f"ujoint_{i}_b")
        assert cm.joint2_id == plate
        for placement, site in ((cm.joint1_placement, f"rod_{i}_tip"),
                                (cm.joint2_placement, f"plate_anchor_{i}")):
            frame = model.frames[model.getFrameId(site)]
            assert np.allclose(placement.translation, frame.placement.translation,
                               atol=1e-15)


def test_default_configuration_is_the_home_assembly(stewart, kin, mjcf_model, params):
    model, constraints = mjcf_model
    q0 = model.referenceConfigurations["qpos0"]
    assert np.abs(q0 - to_mjcf_q(stewart, model, stewart.q_home)).max() < 1e-15
    assert np.abs(loop_residuals(model, constraints, q0)).max() < 1e-14
    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)
    plate = data.oMf[model.getFrameId("plate", pin.BODY)]
    assert np.allclose(plate.translation, geo.home_pose(params)[:3], atol=1e-15)
    assert np.allclose(plate.rotation, np.eye(3), atol=1e-15)
    # Pinocchio's q of the MJCF is MuJoCo's qpos with quaternions [x, y, z, w].
    qpos = mjcf.mujoco_qpos(stewart, stewart.q_home)
    for a in (21, 28):  # quaternion starts of plate and ball in qpos
        qpos[a:a + 4] = np.roll(qpos[a:a + 4], -1)
    assert np.abs(qpos - q0).max() < 1e-15


def test_round_trip_kinematics_at_random_servo_angles(stewart, kin, mjcf_model):
    """Our closed-loop FK solutions close the MJCF's loops; bodies coincide to 1e-12 m."""
    model, constraints = mjcf_model
    data_ours, data = stewart.model.createData(), model.createData()
    worst = {"residual": 0.0, "tips": 0.0, "plate": 0.0, "joints": 0.0}
    for q, _ in random_assemblies(kin, 6, seed=11):
        q_mjcf = to_mjcf_q(stewart, model, q)
        worst["residual"] = max(worst["residual"],
                                np.abs(loop_residuals(model, constraints, q_mjcf)).max())
        pin.framesForwardKinematics(stewart.model, data_ours, q)
        pin.framesForwardKinematics(model, data, q_mjcf)
        for i in range(1, 7):
            for name in (f"rod_{i}_tip", f"plate_anchor_{i}"):
                diff = (data.oMf[model.getFrameId(name)].translation
                        - data_ours.oMf[stewart.model.getFrameId(name)].translation)
                worst["tips"] = max(worst["tips"], np.abs(diff).max())
        for name in ("plate", "ball", "crank_1", "rod_4"):
            rel = (data.oMf[model.getFrameId(name, pin.BODY)].inverse()
                   * data_ours.oMf[stewart.model.getFrameId(name, pin.BODY)])
            worst["plate"] = max(worst["plate"], np.abs(pin.log6(rel).vector).max())
        for ours, theirs in mjcf.pinocchio_joint_names().items():
            rel = (data.oMi[model.getJointId(theirs)].inverse()
                   * data_ours.oMi[stewart.model.getJointId(ours)])
            worst["joints"] = max(worst["joints"], np.abs(pin.log6(rel).vector).max())
    assert worst["residual"] < 1e-11, worst  # the FK's own tolerance
    assert worst["tips"] < 1e-12 and worst["plate"] < 1e-12 and worst["joints"] < 1e-12, worst


def test_geometry_matches_the_urdf(stewart, kin, mjcf_model, tmp_path, params):
    model, _ = mjcf_model
    path = mjcf.write_mjcf(params, tmp_path / "stewart.xml")
    visual = pin.buildGeomFromMJCF(model, str(path), pin.GeometryType.VISUAL)
    ours = stewart.visual_model
    assert visual.ngeoms == ours.ngeoms
    q, _ = random_assemblies(kin, 1, seed=5)[0]
    d1, d2 = stewart.model.createData(), model.createData()
    g1, g2 = pin.GeometryData(ours), pin.GeometryData(visual)
    pin.updateGeometryPlacements(stewart.model, d1, ours, g1, q)
    pin.updateGeometryPlacements(model, d2, visual, g2, to_mjcf_q(stewart, model, q))
    for k, obj in enumerate(visual.geometryObjects):
        urdf_name = "base_link_0" if obj.name == "base_plate" else f"{obj.name}_0"
        j = ours.getGeometryId(urdf_name)
        other = ours.geometryObjects[j]
        assert type(obj.geometry) is type(other.geometry), obj.name
        assert np.allclose(obj.meshColor, other.meshColor)
        rel = g2.oMg[k].inverse() * g1.oMg[j]
        assert np.abs(pin.log6(rel).vector).max() < 1e-12, obj.name
        for attr in ("radius", "halfLength", "halfSide"):
            if hasattr(obj.geometry, attr):
                assert np.allclose(getattr(obj.geometry, attr), getattr(other.geometry, attr),
                                   atol=1e-15), (obj.name, attr)


# ---------------------------------------------------------------------------- other params
def test_modified_parameters_and_the_cli_functions(params, tmp_path, capsys):
    variant = params.with_changes(name="variant", rod_length=0.095, plate_joint_radius=0.075,
                                  plate_mass=0.8, ball_radius=0.015)
    file = tmp_path / "variant.toml"
    file.write_text(dump_params(variant), encoding="utf-8")

    parser = argparse.ArgumentParser()
    parser.add_argument("--params", default=None)  # the CLI's shared option
    mjcf.configure_parser(parser)
    out = tmp_path / "variant.xml"
    assert mjcf.run(parser.parse_args(["--params", str(file), "--out", str(out)])) == 0
    assert capsys.readouterr().out.strip() == str(out)
    text = out.read_text(encoding="utf-8")
    assert text == mjcf.generate_mjcf(variant) != mjcf.generate_mjcf(params)
    assert mjcf.run(parser.parse_args([])) == 0
    assert capsys.readouterr().out == mjcf.generate_mjcf(params)
    assert mjcf.run(parser.parse_args(["--no-delay"])) == 0
    undelayed = capsys.readouterr().out
    assert undelayed == mjcf.generate_mjcf(params, servo_delay=False) != mjcf.generate_mjcf(
        params)
    assert "delay=" not in undelayed and "nsample=" not in undelayed

    stewart = build_model(variant)
    model, constraints, _ = pin.buildModelAndConstraintsFromMJCF(str(out))
    q0 = model.referenceConfigurations["qpos0"]
    assert np.abs(q0 - to_mjcf_q(stewart, model, stewart.q_home)).max() < 1e-15
    assert pin.computeTotalMass(model) == pytest.approx(pin.computeTotalMass(stewart.model))
    q, _ = random_assemblies(Kinematics(stewart), 1, seed=2)[0]
    q_mjcf = to_mjcf_q(stewart, model, q)
    assert np.abs(loop_residuals(model, list(constraints), q_mjcf)).max() < 1e-11
    data = model.createData()
    pin.framesForwardKinematics(model, data, q_mjcf)
    plate = data.oMf[model.getFrameId("plate", pin.BODY)]
    pose = stewart.plate_pose(q)
    assert np.allclose(plate.translation, pose[:3], atol=1e-12)
    assert np.allclose(plate.rotation, geo.rotation_matrix(*pose[3:]), atol=1e-12)


def test_quaternion_conversion():
    rng = np.random.default_rng(0)
    for _ in range(50):
        rot = pin.Quaternion(*rng.normal(size=4)).normalized().toRotationMatrix()
        w, x, y, z = mjcf.quaternion_wxyz(rot)
        assert np.allclose(pin.Quaternion(w, x, y, z).toRotationMatrix(), rot, atol=1e-15)
    for rot in (np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]),
                np.diag([-1.0, -1, 1])):
        w, x, y, z = mjcf.quaternion_wxyz(rot)
        assert np.allclose(pin.Quaternion(w, x, y, z).toRotationMatrix(), rot, atol=1e-15)


# ---------------------------------------------------------------------------- MuJoCo
#: MuJoCo 3.5 added actuator delays, which the export uses for the servos' transport delay.
MUJOCO_MIN_VERSION = (3, 5)


@pytest.fixture(scope="module")
def mujoco():
    """MuJoCo's Python package; the tests skip without it unless STEWART_REQUIRE_MUJOCO=1."""
    try:
        import mujoco as module
    except ImportError:
        module, reason = None, "mujoco is not installed"
    else:
        version = tuple(int(v) for v in module.__version__.split(".")[:2])
        reason = (f"mujoco {module.__version__} is older than "
                  f"{'.'.join(map(str, MUJOCO_MIN_VERSION))} (no actuator delays)")
        if version >= MUJOCO_MIN_VERSION:
            return module
    if os.environ.get("STEWART_REQUIRE_MUJOCO") == "1":
        pytest.fail(f"{reason}, but STEWART_REQUIRE_MUJOCO=1")
    pytest.skip(reason)


def without_deadband(params):
    """The parameters with the servos' deadband set to 0 (the part MJCF cannot express)."""
    return params.with_changes(servo_model=dataclasses.replace(params.servo_model,
                                                               deadband=0.0))


class MujocoPlatform:
    """Drives the exported MJCF in MuJoCo as the project's servo model would be driven.

    The file holds the servos' gains, armature, torque limit, crank limits and transport
    delay; this driver does the rest of :class:`stewart.dynamics.servo.ServoBank`'s pipeline
    to ``ctrl``: quantisation of each command and the rate limit per MuJoCo step (both
    commute with the delay, so their order does not matter). The deadband has no MuJoCo
    equivalent and is left out.

    Args:
        mujoco: the ``mujoco`` module.
        params: the platform parameters (the file is generated from them).
        float_ball: the ball floats, out of contact (gravity compensated): the mechanism
            alone.
        hold_pose: weld the plate to the world at this plate pose (6,) [m, rad] with
            MuJoCo's stiffest constraint: a held plate.
        servo_delay: as :func:`stewart.description.mjcf.generate_mjcf`'s.
    """

    def __init__(self, mujoco, params, *, float_ball=False, hold_pose=None, servo_delay=True):
        self.mj, self.params = mujoco, params
        spec = mujoco.MjSpec.from_string(mjcf.generate_mjcf(params, servo_delay))
        if hold_pose is not None:
            rot = geo.rotation_matrix(*hold_pose[3:])
            spec.worldbody.add_site(
                name="hold", quat=mjcf.quaternion_wxyz(rot),
                pos=hold_pose[:3] + rot @ np.array([0.0, 0.0, params.plate_surface_height]))
            weld = spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, name="hold",
                                     objtype=mujoco.mjtObj.mjOBJ_SITE,
                                     name1="plate_surface", name2="hold")
            weld.solref = list(mjcf.LOOP_SOLREF)
            weld.solimp[:3] = list(mjcf.LOOP_SOLIMP)
        if float_ball:  # before compiling: MuJoCo sizes gravity compensation then
            spec.body("ball").gravcomp = 1.0
            spec.geom("ball").contype = spec.geom("ball").conaffinity = 0
        self.m = m = spec.compile()
        self.d = mujoco.MjData(m)
        self.plate, self.ball = m.body("plate").id, m.body("ball").id
        self.ball_qpos = m.jnt_qposadr[m.joint("ball_x").id]
        self.servo_qpos = np.array([m.jnt_qposadr[m.joint(f"servo_{i}").id]
                                    for i in range(1, 7)])
        self.servo_dof = np.array([m.jnt_dofadr[m.joint(f"servo_{i}").id]
                                   for i in range(1, 7)])
        self.loops = np.array([m.equality(f"leg_{i}_closure").id for i in range(1, 7)])
        self.reference = self.target = np.zeros(6)

    def reset(self, stewart, q, ball=(0.0, 0.0)):
        """At rest at our configuration ``q`` (nq,), servos holding it, the ball on the
        plate at ``ball`` (x, y) [m] of the plate frame (or 0.2 m above it if floating)."""
        mj, m, d, p = self.mj, self.m, self.d, self.params
        mj.mj_resetData(m, d)
        d.qpos[:] = mjcf.mujoco_qpos(stewart, q)
        pose = stewart.plate_pose(q)
        rot = geo.rotation_matrix(*pose[3:])
        lift = 0.2 if m.body_gravcomp[self.ball] else 0.0
        d.qpos[self.ball_qpos:self.ball_qpos + 3] = pose[:3] + rot @ np.array(
            [ball[0], ball[1], p.plate_surface_height + p.ball_radius + lift])
        angles = d.qpos[self.servo_qpos].copy()
        self.reference, self.target = angles.copy(), angles.copy()
        d.ctrl[:] = angles
        for a in range(m.nu):   # the delayed ctrl has been holding these angles
            n = m.actuator_history[a, 0]
            if n:
                mj.mj_initCtrlHistory(m, d, a, None, np.full((n, 1), angles[a]))
        mj.mj_forward(m, d)

    def command(self, angles):
        """A servo command: crank angles [rad] (6,), quantised as the servos do."""
        quantum = self.params.servo_model.quantisation
        angles = np.asarray(angles, dtype=float)
        self.target = np.round(angles / quantum) * quantum if quantum > 0 else angles

    def advance(self, duration):
        """Step ``duration`` [s], the servo references rate-limited every step."""
        m, d = self.m, self.d
        step = self.params.servo.max_speed * m.opt.timestep
        for _ in range(round(duration / m.opt.timestep)):
            self.reference = self.reference + np.clip(self.target - self.reference,
                                                      -step, step)
            d.ctrl[:] = self.reference
            self.mj.mj_step(m, d)

    def plate_rotation(self):
        return self.d.xmat[self.plate].reshape(3, 3).copy()

    def plate_pose(self):
        """Plate pose ``[x, y, z, alpha, beta, gamma]`` in the base frame, (6,)."""
        return np.concatenate([self.d.xpos[self.plate],
                               geo.angles_from_rotation(self.plate_rotation())])

    def ball_in_plate(self):
        """Ball centre in the plate frame [m], (3,)."""
        return self.plate_rotation().T @ (self.d.xpos[self.ball] - self.d.xpos[self.plate])

    def loop_residual(self):
        """Largest violation of the six loop closures [m]."""
        rows = ((self.d.efc_type == self.mj.mjtConstraint.mjCNSTR_EQUALITY)
                & np.isin(self.d.efc_id, self.loops))
        return float(np.abs(self.d.efc_pos[rows]).max())

    def rolling_radius(self):
        """Distance from the ball centre to MuJoCo's contact point [m] (None: no contact).

        MuJoCo puts the contact point mid-way into the penetration, so the ball rolls on
        a radius shorter than its own by half the penetration depth.
        """
        for k in range(self.d.ncon):
            if self.ball in self.m.geom_bodyid[self.d.contact.geom[k]]:
                return self.params.ball_radius + 0.5 * float(self.d.contact.dist[k])
        return None


def test_mujoco_compiles_the_same_kinematics(mujoco, params, stewart, kin, mjcf_text):
    """The file's kinematics in MuJoCo: our closed-loop FK solutions close its loops."""
    m = mujoco.MjModel.from_xml_string(mjcf_text)
    d = mujoco.MjData(m)
    assert (m.nq, m.nv, m.nu, m.neq) == (32, 30, 6, 6)
    assert np.abs(m.qpos0 - mjcf.mujoco_qpos(stewart, stewart.q_home)).max() < 1e-15
    assert m.body_mass.sum() == pytest.approx(pin.computeTotalMass(stewart.model))
    mujoco.mj_forward(m, d)
    assert d.ncon == 0  # no contact at home: the excludes cover the touching links
    data = stewart.model.createData()
    for q, _ in random_assemblies(kin, 3, seed=7):
        d.qpos[:] = mjcf.mujoco_qpos(stewart, q)
        mujoco.mj_forward(m, d)
        pin.framesForwardKinematics(stewart.model, data, q)
        equality = d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
        assert np.abs(d.efc_pos[equality]).max() < 1e-11
        for i in range(1, 7):
            assert np.allclose(d.site(f"rod_{i}_tip").xpos,
                               data.oMf[stewart.model.getFrameId(f"rod_{i}_tip")].translation,
                               atol=1e-12)
        plate = data.oMf[stewart.model.getFrameId("plate", pin.BODY)]
        assert np.allclose(d.body("plate").xpos, plate.translation, atol=1e-12)
        assert np.allclose(d.body("plate").xmat.reshape(3, 3), plate.rotation, atol=1e-12)


def test_mujoco_reads_the_servo_model(mujoco, params):
    """The compiled actuators carry [servo_model]: gains, armature, limits and delay."""
    kp, kd = position_loop_gains(params)
    sm = params.servo_model
    # Independent of servo.py's formula: the gains give its nominal natural frequency and
    # damping ratio on the armature plus the crank (a uniform bar about its end).
    inertia = sm.armature + params.crank.mass * params.arm_length**2 / 3
    assert math.sqrt(kp / inertia) == pytest.approx(sm.natural_frequency, rel=1e-12)
    assert kd / (2 * math.sqrt(kp * inertia)) == pytest.approx(sm.damping_ratio, rel=1e-12)
    for servo_delay in (True, False):
        driver = MujocoPlatform(mujoco, params, servo_delay=servo_delay)
        m = driver.m
        for a in range(6):
            assert m.actuator_trnid[a, 0] == m.joint(f"servo_{a + 1}").id
            # MuJoCo's position actuator: force = kp ctrl - kp q - kv qdot.
            assert m.actuator_gainprm[a, 0] == pytest.approx(kp, rel=1e-15)
            assert m.actuator_biasprm[a, :3] == pytest.approx([0.0, -kp, -kd], rel=1e-15)
            assert m.actuator_ctrllimited[a] and m.actuator_forcelimited[a]
            assert m.actuator_ctrlrange[a].tolist() == [params.servo.angle_min,
                                                        params.servo.angle_max]
            assert m.actuator_forcerange[a].tolist() == [-sm.torque_limit, sm.torque_limit]
            if servo_delay:
                assert m.actuator_delay[a] == sm.transport_delay
                # The ring buffer reaches back at least the delay (MuJoCo extrapolates
                # silently beyond it).
                assert m.actuator_history[a, 0] * m.opt.timestep >= sm.transport_delay
            else:
                assert m.actuator_delay[a] == 0.0
        assert np.all(m.dof_armature[driver.servo_dof] == sm.armature)
        assert np.all(np.delete(m.dof_armature, driver.servo_dof) == 0.0)
    # The comment on the actuators names what the file cannot carry, with the values.
    text = mjcf.generate_mjcf(params)
    for word in (f"quantisation {sm.quantisation:g} rad", f"deadband {sm.deadband:g} rad",
                 f"rate limit {params.servo.max_speed:g} rad/s"):
        assert word in text
    assert "NOT in this file" in mjcf.generate_mjcf(params, servo_delay=False)


def test_mujoco_delays_the_servo_command_by_the_transport_delay(mujoco, params, stewart):
    """A step command answered exactly ``transport_delay`` later than without the delay.

    Without gravity and with the ball floating, the mechanism rests at home: the delayed
    response is the undelayed one shifted by delay / timestep steps, to rounding.
    """
    runs = {}
    step_cmd = np.array([0.02, -0.01, 0.015, 0.0, -0.02, 0.01])
    for servo_delay in (True, False):
        driver = MujocoPlatform(mujoco, params, float_ball=True, servo_delay=servo_delay)
        driver.m.opt.gravity[:] = 0.0
        driver.reset(stewart, stewart.q_home)
        driver.command(step_cmd)
        crank = []
        for _ in range(60):
            driver.advance(driver.m.opt.timestep)
            crank.append(driver.d.qpos[driver.servo_qpos].copy())
        runs[servo_delay] = np.array(crank)
    shift = round(params.servo_model.transport_delay / mjcf.TIMESTEP)
    assert shift == 8
    assert np.abs(runs[True][:shift]).max() < 1e-12           # nothing moves before
    assert np.abs(runs[False][shift - 1]).max() > 1e-4        # the undelayed one has moved
    assert np.abs(runs[True][shift:] - runs[False][:-shift]).max() < 1e-10


def test_mujoco_loops_stay_closed_while_the_servos_hold_poses(mujoco, params, stewart, kin,
                                                              home):
    """Home and tilted poses held by the servos with the ball on the plate (0.25 s)."""
    driver = MujocoPlatform(mujoco, params)
    for offset in ([0, 0, 0, 0, 0, 0], [0, 0, 0.01, 0.1, 0, 0], [0.01, -0.01, 0, 0.05, -0.08,
                                                                  0.1]):
        pose = home + np.array(offset, dtype=float)
        ik = kin.inverse(pose)
        assert ik.found
        driver.reset(stewart, ik.q, ball=(0.01, 0.0))
        assert driver.loop_residual() < 1e-11          # assembled by our IK
        worst = 0.0
        for _ in range(50):
            driver.advance(0.005)
            worst = max(worst, driver.loop_residual())
        assert worst < 1e-6, (offset, worst)
        # The servos hold the plate: it gives by its compliance only, a few mrad under the
        # plate's and the rolling ball's weight (the plate's sag is compared with the
        # project's model below).
        assert np.abs(driver.plate_pose()[3:] - pose[3:]).max() < 1e-2, offset
        assert driver.rolling_radius() is not None     # the ball is still on the plate


def project_static_pose(stewart, kin, dynamics, pose, moment):
    """Rest pose of the project's model under a moment on the plate (static solve).

    The servos command ``pose`` (IK) and act as the springs of their position loop (no
    deadband); a pure ``moment`` [N m] (3,) in the base frame acts on the plate; gravity
    as ``dynamics`` has it, the ball out of contact. Newton on the servo angles until the
    constrained accelerations of :class:`~stewart.dynamics.platform.PlatformDynamics`
    vanish at rest.

    Returns:
        The plate pose (6,).
    """
    idx = stewart.index
    kp, _ = position_loop_gains(stewart.params)
    ik = kin.inverse(pose)
    assert ik.found
    reference = ik.servo_angles

    def servo_accelerations(servo):
        fk = kin.forward(servo, q_init=ik.q)
        assert fk.found
        tau = np.zeros(stewart.model.nv)
        tau[idx.servo_v] = kp * (reference - servo)
        placement_plate = pin.XYZQUATToSE3(fk.q[idx.plate_q])
        tau[idx.plate_v[3:]] = placement_plate.rotation.T @ moment  # local angular part
        a, _ = dynamics.accelerations(fk.q, np.zeros(stewart.model.nv), tau, False)
        return a[idx.servo_v], fk.q

    servo = reference.copy()
    for _ in range(10):
        residual, q = servo_accelerations(servo)
        if np.abs(residual).max() < 1e-9:
            return stewart.plate_pose(q)
        jac = np.empty((6, 6))
        for k in range(6):
            h = np.zeros(6)
            h[k] = 1e-6
            jac[:, k] = (servo_accelerations(servo + h)[0] - residual) / 1e-6
        servo = servo - np.linalg.solve(jac, residual)
    raise AssertionError(f"static solve did not converge: {residual}")


def test_mujoco_plate_is_as_stiff_as_the_project_model(mujoco, params, stewart, kin, home):
    """Tilt and yaw compliance at home: MuJoCo against the project's model.

    Without gravity the project's compliance is the closed form ``J J^T / kp`` (platform
    Jacobian, servo stiffness); with gravity it is the project's static solve (the plate's
    weight on the linkage makes it 5 % softer). The requirement was 10 %; MuJoCo agrees
    to 0.2 % (the exported gains of the previous file, kp 20 and no armature, gave 8x).
    """
    kp, _ = position_loop_gains(params)
    jac = kin.platform_jacobian(kin.inverse(home).q)
    closed_form = np.diag(jac @ jac.T / kp)[3:]

    driver = MujocoPlatform(mujoco, params, float_ball=True)
    # The plate's rocking (8 Hz) decays by e in 0.15 s only; extra damping on the servo
    # and universal joints, which does not change a rest pose, settles it in 0.5 s.
    driver.m.dof_damping[:18] = 0.003
    driver.m.dof_damping[driver.servo_dof] = 3.0
    ik = kin.inverse(home)
    moment = 0.1  # N m: 2-6 mrad, linear

    def mujoco_pose(axis, sign):
        driver.reset(stewart, ik.q)
        driver.d.xfrc_applied[driver.plate, 3 + axis] = sign * moment
        driver.advance(0.5)
        assert np.abs(driver.d.qvel).max() < 1e-6
        return driver.plate_pose()

    gravity = driver.m.opt.gravity.copy()
    for g in (0.0, 1.0):
        driver.m.opt.gravity[:] = g * gravity
        dynamics = PlatformDynamics(stewart, DynamicsSettings(gravity=g * 9.81))
        for axis in range(3):   # alpha, beta, gamma
            unit = np.eye(3)[axis]
            theirs = (mujoco_pose(axis, 1) - mujoco_pose(axis, -1))[3 + axis] / (2 * moment)
            ours = (project_static_pose(stewart, kin, dynamics, home, moment * unit)
                    - project_static_pose(stewart, kin, dynamics, home, -moment * unit)
                    )[3 + axis] / (2 * moment)
            if g == 0.0:
                assert ours == pytest.approx(closed_form[axis], rel=1e-4)
            else:
                assert ours > 1.03 * closed_form[axis]   # gravity softens it
            assert theirs == pytest.approx(ours, rel=2e-3), (g, axis, theirs, ours)


@pytest.mark.parametrize("tilt", [(0.0, 0.1), (0.08, 0.0), (0.05, -0.07)])
def test_mujoco_ball_rolls_at_five_sevenths_g_on_a_held_plate(mujoco, params, stewart, kin,
                                                             home, tilt):
    """A solid ball from rest on a welded, tilted plate: ``a = g sin(tilt) / (1 + I/(m r^2))``.

    MuJoCo's soft contact lets the ball sink in and puts the contact point mid-way into the
    penetration, so the ball rolls on ``r_c = r - depth/2`` (0.43 mm less here) and
    accelerates at ``g sin / (1 + 0.4 (r / r_c)^2)``: 0.7 % below 5/7 g sin. With that
    offset MuJoCo agrees to 0.06 % (the requirement was 1 %).
    """
    pose = home + np.array([0.0, 0.0, 0.0, *tilt, 0.0])
    driver = MujocoPlatform(mujoco, params, hold_pose=pose)
    ik = kin.inverse(pose)
    driver.reset(stewart, ik.q)
    rotation = driver.plate_rotation()
    times, positions, radii = [], [], []
    while driver.d.time < 0.3 - 1e-9:
        driver.advance(driver.m.opt.timestep)
        if driver.d.time > 0.05:       # after the ball has sunk into its contact
            times.append(driver.d.time)
            positions.append(driver.ball_in_plate()[:2])
            radii.append(driver.rolling_radius())
    assert None not in radii                                   # it rolled, never hopped
    assert np.abs(driver.plate_rotation() - rotation).max() < 1e-6   # the plate was held
    acceleration = 2.0 * np.polyfit(times, np.array(positions), 2)[0]       # (2,)
    gravity_in_plane = (rotation.T @ driver.m.opt.gravity)[:2]
    r, r_c = params.ball_radius, float(np.mean(radii))
    assert 0.97 * r < r_c < r
    expected = gravity_in_plane / (1.0 + 0.4 * (r / r_c) ** 2)
    ideal = 5.0 / 7.0 * gravity_in_plane
    scale = np.linalg.norm(ideal)
    assert np.linalg.norm(acceleration - expected) < 2.5e-3 * scale, (acceleration, expected)
    # The offset is what separates MuJoCo from 5/7 g sin: slower, by 0.3-1.5 %.
    assert 0.003 * scale < np.linalg.norm(ideal) - np.linalg.norm(acceleration) < 0.015 * scale


def side_by_side(mujoco, params, motion, duration, ball):
    """The project's Simulator and the MuJoCo file driven by the same servo commands.

    Every 5 ms the plate pose ``motion(t)`` (6,) goes through our IK (warm-started) to six
    crank angles, which both plants receive (the Simulator's servo model delays, quantises
    and rate-limits them itself; :class:`MujocoPlatform` quantises and rate-limits, the
    file delays). Both start at rest at ``motion(0)`` with the ball at rest at ``ball``.

    Returns:
        ``(sim_ball, mj_ball, sim_pose, mj_pose, events)``: ball centres (n, 2) [m] in the
        plate frame, plate poses (n, 6), the Simulator's events.
    """
    stewart = build_model(params)
    kin = Kinematics(stewart)
    sim = Simulator(stewart)
    driver = MujocoPlatform(mujoco, params)
    ik = kin.inverse(motion(0.0))
    assert ik.found
    sim.reset(motion(0.0), ball)
    driver.reset(stewart, ik.q, ball)
    dt = sim.settings.control_dt
    out = {"sim_ball": [], "mj_ball": [], "sim_pose": [], "mj_pose": []}
    for k in range(round(duration / dt)):
        ik = kin.inverse(motion(k * dt), q_init=ik.q)
        assert ik.found
        observation = sim.step(ik.servo_angles)
        driver.command(ik.servo_angles)
        driver.advance(dt)
        out["sim_ball"].append(observation.ball)
        out["mj_ball"].append(driver.ball_in_plate()[:2])
        out["sim_pose"].append(observation.plate_pose)
        out["mj_pose"].append(driver.plate_pose())
    return (*(np.array(v) for v in out.values()), sim.events)


def test_mujoco_plate_sags_under_a_rolling_ball_as_the_project_model(mujoco, params, home):
    """The plate held at beta = 0.1 rad while the ball rolls out from the centre (0.45 s).

    The previous file's soft servos let the plate sag from 0.103 to 0.151 rad (the
    project's model: 0.101 to 0.109). Without the deadband, which MJCF cannot express,
    both now sag from 0.100 to 0.104 rad and agree to 0.05 mrad; the balls to 0.9 mm
    (MuJoCo's contact offset makes its ball roll 0.7 % slower, see the held-plate test).
    The deadband's play doubles the project's sag (to 0.110 rad, 5.4 mrad beyond MuJoCo's).
    """
    pose = home + np.array([0.0, 0.0, 0.0, 0.0, 0.1, 0.0])
    sim_ball, mj_ball, sim_pose, mj_pose, events = side_by_side(
        mujoco, without_deadband(params), lambda t: pose, 0.45, (0.0, 0.0))
    assert events == []
    assert mj_ball[-1, 0] > 0.06                                  # it rolled out
    assert np.abs(mj_pose[:, 3:] - sim_pose[:, 3:]).max() < 3e-4
    assert np.linalg.norm(mj_ball - sim_ball, axis=1).max() < 1.5e-3
    sag = mj_pose[:, 4] - pose[4]
    assert 0.0 < sag[-1] < 0.01 and sag[-1] > sag[0]           # it sags, by mrad


def one_hertz_tilt(home):
    """A 1 Hz tilt oscillation of 0.05 rad (alpha) and 0.04 rad (beta), from its peak."""
    def motion(t):
        wave = math.cos(2.0 * math.pi * t)
        return home + np.array([0.0, 0.0, 0.0, 0.05 * wave, 0.04 * wave, 0.0])
    return motion


def test_mujoco_driven_plate_motion_follows_stewart_sim(mujoco, params, home):
    """The 1 Hz tilt oscillation with the ball on the plate (1.5 s), no deadband.

    The previous file's soft servos threw the ball off. With the project's servo model
    less the deadband (which MJCF cannot express, next test), ball and plate agree to
    0.4 mm and 0.7 mrad over 1.5 s (0.5 mm over 2 s; the Simulator's semi-implicit Euler,
    with its RK4 0.9 mm): what remains is MuJoCo's soft contact. The transport delay,
    in the file, matters as much as the contact: a file without it
    (``servo_delay=False``) leads the project's plate by 4 ms and puts the ball 4.3 mm
    off in 2 s.
    """
    sim_ball, mj_ball, sim_pose, mj_pose, events = side_by_side(
        mujoco, without_deadband(params), one_hertz_tilt(home), 1.5, (0.01, -0.01))
    assert events == []
    assert np.abs(mj_pose[:, 3:] - sim_pose[:, 3:]).max() < 1.5e-3
    assert np.linalg.norm(mj_ball - sim_ball, axis=1).max() < 2e-3
    assert np.ptp(mj_ball, axis=0).min() > 0.02              # the ball did move, by cm


def test_mujoco_driven_plate_with_the_servo_deadband(mujoco, params, home):
    """The same motion against the project's full servo model, deadband included (1 s).

    The deadband (1.5 mrad of play per crank, no MuJoCo equivalent) is what separates the
    two: the plates differ by up to 4.2 mrad (the requirement: within 6 mrad) and the
    balls drift apart by 6.4 mm in 1 s (27 mm in 2 s: each model on its own path).
    """
    sim_ball, mj_ball, sim_pose, mj_pose, events = side_by_side(
        mujoco, params, one_hertz_tilt(home), 1.0, (0.01, -0.01))
    assert events == []
    assert np.abs(mj_pose[:, 3:] - sim_pose[:, 3:]).max() < 6e-3
    assert np.linalg.norm(mj_ball - sim_ball, axis=1).max() < 1e-2
