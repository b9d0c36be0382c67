"""The MJCF export: structure, determinism, and Pinocchio's (and MuJoCo's) reading of it."""

import argparse
import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from stewart_model import geometry as geo
from stewart_model import mjcf
from stewart_model.kinematics import Kinematics
from stewart_model.model import build_model
from stewart_model.params import dump_params, load_params
from stewart_model.urdf import COLORS, SERVO_EFFORT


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
    for a in actuators:
        assert np.array(a.get("ctrlrange").split(), float).tolist() == limits
        assert np.array(a.get("forcerange").split(), float).tolist() == [-SERVO_EFFORT,
                                                                        SERVO_EFFORT]
        servo = joints[a.get("joint")]
        assert servo.get("type") == "hinge"
        assert np.array(servo.get("range").split(), float).tolist() == limits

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
    code = ("import sys, stewart_model.mjcf; "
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
def test_mujoco_compiles_the_same_kinematics(params, stewart, kin, mjcf_text):
    """Runs only where MuJoCo is installed (it is not a dependency of the project)."""
    mujoco = pytest.importorskip("mujoco")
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
