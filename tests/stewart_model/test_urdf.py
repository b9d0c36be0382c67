import re

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

from stewart import geometry as geo
from stewart.description.urdf import (
    URDF_DIR,
    URDF_FILENAME,
    generate_urdf,
    parse_loops,
    urdf_texts_match,
)
from stewart.exceptions import UrdfError
from stewart.model import build_model

COMMITTED = URDF_DIR / URDF_FILENAME


def test_committed_urdf_is_what_the_generator_writes(params):
    # Up to the last bits of the numbers, which differ between numpy builds.
    assert urdf_texts_match(COMMITTED.read_text(encoding="utf-8"), generate_urdf(params)), (
        "urdf/stewart_platform.urdf is stale: run `stewart urdf`")


def test_urdf_comparison_tolerates_the_last_bit_and_nothing_more(params):
    text = generate_urdf(params)
    # Seen between two numpy builds: the same angle, one ulp apart.
    value = re.search(r"-?\d+\.\d{12,}", text).group()
    last_bit = text.replace(value, repr(float(np.nextafter(float(value), np.inf))))
    assert last_bit != text and urdf_texts_match(text, last_bit)
    # A millimetre anywhere, a changed name, a number more or fewer: different files.
    first_xyz = text.index('xyz="') + len('xyz="')
    end = text.index(" ", first_xyz)
    moved = text[:first_xyz] + repr(float(text[first_xyz:end]) + 1e-3) + text[end:]
    assert not urdf_texts_match(text, moved)
    assert not urdf_texts_match(text, text.replace("plate_anchor_3", "plate_anchor_7"))
    assert not urdf_texts_match(text, text.replace('xyz="0 0 0"', 'xyz="0 0 0 0"', 1))
    assert not urdf_texts_match(text, text + "<!-- 1 -->")


def test_urdf_declares_six_spherical_closures(params):
    loops = parse_loops(generate_urdf(params))
    assert [lp.name for lp in loops] == [f"leg_{i}_closure" for i in range(1, 7)]
    assert all(lp.kind == "spherical" for lp in loops)
    assert [lp.link2 for lp in loops] == [f"plate_anchor_{i}" for i in range(1, 7)]


def test_yourdfpy_loads_and_validates_the_committed_file():
    robot = yourdfpy.URDF.load(str(COMMITTED), build_scene_graph=False, load_meshes=False)
    assert robot.validate()
    names = {j.name: j.type for j in robot.robot.joints}
    assert sum(t == "revolute" for t in names.values()) == 18
    assert names["plate_free"] == "floating" and names["ball_free"] == "floating"


def test_loop_errors_are_clear():
    text = generate_urdf(build_model().params)
    with pytest.raises(UrdfError, match="must name a link"):
        parse_loops(text.replace('<link2 link="plate_anchor_3"', '<link2 link="nowhere"'))
    with pytest.raises(UrdfError, match="only 'spherical'"):
        parse_loops(text.replace('type="spherical"', 'type="planar"', 1))
    with pytest.raises(UrdfError, match="well-formed"):
        parse_loops(text[:-40])


def test_model_sizes_and_index_maps(stewart):
    m = stewart.model
    assert (m.nq, m.nv) == (32, 30)
    idx = stewart.index
    assert len(set(idx.servo_v) | set(idx.ujoint_v) | set(idx.plate_v) | set(idx.ball_v)) == 30
    for i in range(6):
        joint = m.joints[m.getJointId(f"servo_{i + 1}")]
        assert idx.servo_q[i] == joint.idx_q and idx.servo_v[i] == joint.idx_v
    assert len(stewart.constraint_models) == 6
    assert stewart.collision_model.ngeoms > 20 and stewart.visual_model.ngeoms > 20


def test_home_configuration_closes_the_loops(stewart, kin):
    assert np.max(np.abs(kin.residual(stewart.q_home))) < 1e-12


def test_pinocchio_chain_matches_the_closed_form_geometry(stewart, params):
    """The URDF's joint frames put every arm tip where geometry.arm_tips says."""
    rng = np.random.default_rng(3)
    data = stewart.model.createData()
    for _ in range(10):
        q = stewart.q_home.copy()
        servo = rng.uniform(-1, 1, 6)
        q[stewart.index.servo_q] = servo
        pin.forwardKinematics(stewart.model, data, q)
        pin.updateFramePlacements(stewart.model, data)
        tips = np.array([data.oMi[stewart.model.getJointId(f"ujoint_{i}_a")].translation
                         for i in range(1, 7)])
        assert np.allclose(tips, geo.arm_tips(params, servo), atol=1e-14)
        servo_axes = np.array([data.oMi[stewart.model.getJointId(f"servo_{i}")].rotation
                               @ np.array([0, -1.0, 0]) for i in range(1, 7)])
        assert np.allclose(servo_axes, geo.servo_axes(params), atol=1e-14)


def test_other_parameter_files_work_everywhere(tmp_path, params):
    from stewart.kinematics.closed_loop import Kinematics
    from stewart.params import dump_params, load_params

    other = params.with_changes(name="wide", base_radius=0.09, rod_length=0.1)
    path = tmp_path / "wide.toml"
    path.write_text(dump_params(other))
    loaded = load_params(path)
    sm = build_model(loaded)
    kin = Kinematics(sm)
    pose = geo.home_pose(loaded) + np.array([0, 0, 0, 0.1, -0.1, 0])
    ik = kin.inverse(pose)
    assert ik.found
    assert np.allclose(kin.forward(ik.servo_angles).pose, pose, atol=1e-9)
