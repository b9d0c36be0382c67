"""The control settings file: round trip, every refusal naming its key, what the factory builds."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from stewart.control.controllers.obstacle import ObstacleSettings
from stewart.control.factory import (
    CONTROLLERS,
    STABLE_PID,
    make_controller,
    make_observer,
    make_reference,
)
from stewart.control.settings_file import (
    DEFAULT_SETTINGS,
    OBSTACLE_SLACK,
    SCHEMA,
    SettingsError,
    check_keep_out,
    dump_settings,
    load_settings,
    settings_from_dict,
    settings_to_dict,
)
from stewart.exceptions import InputError


def test_the_printed_defaults_load_back_to_the_same_settings(tmp_path):
    text = dump_settings()
    path = tmp_path / "settings.toml"
    path.write_text(text)
    assert load_settings(path) == DEFAULT_SETTINGS
    assert load_settings(None) is DEFAULT_SETTINGS
    # complete: every key of the schema is in the file, each after a comment
    table = tomllib.loads(text)
    assert {s: set(k) for s, k in table.items()} == {s: set(k) for s, k in SCHEMA.items()}
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line and not line.startswith(("#", "[")):
            assert lines[i - 1].startswith("# "), line


def test_a_changed_file_round_trips_too():
    changed = settings_from_dict({"mpc": {"horizon": 12, "q": [9, 1, 9, 1, 0, 0]},
                                  "pid": {"ki": 0.02}, "mhe": {"window": 7},
                                  "kalman": {"outlier_factor": 2.5},
                                  "obstacle": {"solver": "proxsuite"},
                                  "reference": {"kind": "square", "side": 0.08}})
    again = settings_from_dict(tomllib.loads(dump_settings(changed)))
    assert again == changed and again != DEFAULT_SETTINGS
    assert changed.mhe.kalman.outliers.factor == 2.5   # the MHE shares the [kalman] weights


def test_no_file_is_the_factorys_previous_defaults():
    s = DEFAULT_SETTINGS
    assert s.pid == STABLE_PID and s.pid.ki == 0.0
    assert make_controller("pid").settings == STABLE_PID
    mpc = make_controller("mpc")
    assert mpc.settings.horizon == 20 and mpc.settings.q == (5.0, 2.0, 5.0, 2.0, 0.0, 0.0)
    assert make_observer("kf").settings == s.kalman
    assert make_observer("mhe").settings == s.mhe


def test_the_obstacle_defaults_keep_the_library_s_circle_with_the_smaller_slacks():
    obstacle = make_controller("obstacle-mpc").obstacle
    assert obstacle == DEFAULT_SETTINGS.obstacle
    assert (obstacle.slack_linear, obstacle.slack_quadratic) == OBSTACLE_SLACK == (1e3, 1e5)
    assert (obstacle.centre, obstacle.radius) == (ObstacleSettings().centre,
                                                  ObstacleSettings().radius)


BAD = [
    # (file, the key the message must name, a fragment of the allowed part)
    ({"mcp": {"horizon": 3}}, "[mcp]", "did you mean 'mpc'"),
    ({"horizon": 3}, "horizon", "a key outside any section"),
    ({"mpc": 3}, "[mpc]", "a [mpc] table"),
    ({"mpc": {"horizn": 3}}, "[mpc].horizn", "did you mean 'horizon'"),
    ({"mpc": {"horizon": 0}}, "[mpc].horizon = 0", "an integer in [1, 200]"),
    ({"mpc": {"horizon": 2.5}}, "[mpc].horizon = 2.5", "got a number"),
    ({"mpc": {"horizon": True}}, "[mpc].horizon = True", "got a boolean"),
    ({"mpc": {"q": [1, 2, 3]}}, "[mpc].q", "a list of 6 numbers"),
    ({"mpc": {"q": [1, 2, 3, 4, 5, -1]}}, "[mpc].q[5] = -1", "each in [0, 1e+06]"),
    ({"mpc": {"r": [0.2, "x"]}}, "[mpc].r[1] = 'x'", "got a string"),
    ({"mpc": {"solver": "gurobi"}}, "[mpc].solver = 'gurobi'", '"proxsuite"'),
    ({"mpc": {"terminal": "dar"}}, "[mpc].terminal = 'dar'", "did you mean 'dare'"),
    ({"mpc": {"preview": 1}}, "[mpc].preview = 1", "true or false"),
    ({"mpc": {"state_bound": [0.09, 5, 0.11, 5, 0.2, float("nan")]}},
     "[mpc].state_bound[5]", "(0, inf]"),
    ({"pid": {"kp": -1.0}}, "[pid].kp = -1.0", "[0, 10000] rad/m"),
    ({"pid": {"output_limit": 0.0}}, "[pid].output_limit = 0.0", "(0, 1] rad"),
    ({"kalman": {"measurement_var": [0.0, 1e-6]}}, "[kalman].measurement_var[0]",
     "(0, 1] m^2"),
    ({"kalman": {"outlier_min_samples": 20}}, "[kalman].outlier_min_samples = 20",
     "window = 15"),
    ({"mhe": {"window": 101}}, "[mhe].window = 101", "[1, 100]"),
    ({"obstacle": {"radius": 0.5}}, "[obstacle].radius = 0.5", "(0, 0.2] m"),
    ({"obstacle": {"centre": [0.0]}}, "[obstacle].centre", "a list of 2 numbers"),
    ({"reference": {"kind": "circle"}}, "[reference].kind = 'circle'", '"square"'),
    ({"reference": {"side_time": 0.0}}, "[reference].side_time = 0.0", "[0.05, 100] s"),
    ({"reference": {"point_deg": [1, 2]}}, "[reference].point_deg", "an unknown key"),
    ({"platform_model": {"lag_order": 3}}, "[platform_model].lag_order = 3", "[0, 2]"),
    ({"platform_model": {"lag_order": 0}}, "[platform_model].lag_order = 0",
     "a servo delay needs a lag of order 1 or 2"),
    ({"platform_model": {"delay": 0.2}}, "[platform_model].delay = 0.2", "[0, 0.1] s"),
    ({"platform_model": {"natural_frequency": 0.5}},
     "[platform_model].natural_frequency = 0.5", "[1, 10000] rad/s"),
    ({"platform_model": {"transport_height": -0.01}},
     "[platform_model].transport_height = -0.01", "[0, 0.5] m"),
    ({"platform_model": {"compliance": 2.0}}, "[platform_model].compliance = 2.0",
     "[0, 1] rad/m"),
    ({"platform_model": {"operating_point": [0.0, 0.6]}},
     "[platform_model].operating_point[1] = 0.6", "[-0.5, 0.5] rad"),
    ({"platform_model": {"lag": 2}}, "[platform_model].lag", "an unknown key"),
    ({"platform_mpc": {"q": [1, 2]}}, "[platform_mpc].q", "a list of 6 numbers"),
]


@pytest.mark.parametrize("table, key, allowed", BAD, ids=[b[1] for b in BAD])
def test_every_bad_key_type_or_range_is_refused_naming_the_key(table, key, allowed):
    with pytest.raises(InputError) as info:
        settings_from_dict(table, "mine.toml")
    message = str(info.value)
    assert isinstance(info.value, SettingsError)
    assert message.startswith(key), message
    assert allowed in message, message
    assert "mine.toml" in message


def test_an_unreadable_or_broken_file_is_refused(tmp_path):
    with pytest.raises(SettingsError, match="readable"):
        load_settings(tmp_path / "missing.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("[mpc\nhorizon = 3\n")
    with pytest.raises(SettingsError, match="valid TOML"):
        load_settings(broken)


def test_an_order_0_lag_takes_no_delay_whichever_order_the_file_gives():
    for body in ({"lag_order": 0, "delay": 0.0}, {"delay": 0.0, "lag_order": 0}):
        model = settings_from_dict({"platform_model": body}).platform_model
        assert model.lag.order == 0 and model.lag.delay == 0.0
        assert model.transport_height == DEFAULT_SETTINGS.platform_model.transport_height


def test_every_key_is_documented_with_its_unit_and_range():
    from pathlib import Path

    doc = (Path(__file__).parents[2] / "docs" / "settings.md").read_text()
    for section, keys in SCHEMA.items():
        assert f"## [{section}]" in doc
        for name, key in keys.items():
            row = next((line for line in doc.splitlines()
                        if line.startswith(f"| `{name}` |") and key.allowed() in line), None)
            assert row is not None, f"[{section}].{name}: no row with {key.allowed()!r}"


def test_a_file_changes_what_the_factory_builds():
    s = settings_from_dict({"mpc": {"horizon": 12, "r": [0.5, 0.7], "solver": "proxsuite"},
                            "pid": {"kp": 2.0, "ki": 0.03, "kd": 0.6},
                            "kalman": {"measurement_var": [1e-5, 2e-5]},
                            "mhe": {"window": 6},
                            "obstacle": {"radius": 0.04, "slack_linear": 500.0},
                            "reference": {"kind": "setpoint", "point": [0.02, -0.01]}})
    mpc = make_controller("offset-free-mpc", settings=s)
    assert mpc.settings.horizon == 12 and mpc.settings.r == (0.5, 0.7)
    assert np.allclose(np.diag(mpc.R), [0.5, 0.7])
    pid = make_controller("pid", settings=s)
    assert (pid.settings.kp, pid.settings.ki, pid.settings.kd) == (2.0, 0.03, 0.6)
    assert make_observer("kf", s).settings.measurement_var == (1e-5, 2e-5)
    mhe = make_observer("mhe", s)
    assert mhe.settings.horizon == 6 and mhe.settings.kalman.measurement_var == (1e-5, 2e-5)
    obstacle = make_controller("obstacle-mpc", settings=s)
    assert obstacle.obstacle.radius == 0.04 and obstacle.obstacle.slack_linear == 500.0
    assert obstacle.settings.horizon == 12
    assert np.allclose(make_reference(settings=s).preview(0.0, 0), [[0.02, -0.01]])
    # an explicit argument wins over the file
    assert np.allclose(make_reference("center", settings=s).preview(0.0, 0), 0.0)
    assert make_controller("mpc", delay_compensation=True, settings=s).settings.delay_compensation


def test_the_integral_term_removes_a_constant_offset_and_does_not_wind_up():
    """With ki from the file the PID's integrator cancels a constant plate offset; while
    the output saturates it stops integrating (the integral stays within its limit)."""
    from stewart.control.interfaces import Estimate

    pid = make_controller("pid", settings=settings_from_dict(
        {"pid": {"kp": 1.0, "ki": 0.01, "kd": 0.0, "integrator_limit": 0.05}}))
    est = Estimate(x=np.array([0.02, 0.0, 0.0, 0.0]), d=np.zeros(2))
    for _ in range(2000):
        pid.compute(est, np.zeros(2), np.zeros(2))
    assert abs(pid.settings.ki * pid._sum[0]) <= 0.05 + 1e-12
    far = Estimate(x=np.array([1.0, 0.0, 0.0, 0.0]), d=np.zeros(2))
    pid.reset()
    for _ in range(100):
        out = pid.compute(far, np.zeros(2), np.zeros(2))
    assert abs(out.plate_angles[0]) == pytest.approx(0.2)  # saturated
    assert pid._sum[0] == 0.0                                # and not integrating


@pytest.mark.parametrize("kind, extra", [("center", {}), ("square", {}),
                                          ("move", {"start": (0.07, 0.02),
                                                    "point": (-0.07, -0.02)})])
def test_a_reference_inside_the_keep_out_circle_is_refused(kind, extra):
    obstacle = ObstacleSettings(radius=0.05) if kind != "square" else \
        ObstacleSettings(radius=0.06)
    with pytest.raises(InputError, match="keep-out circle"):
        check_keep_out(make_reference(kind, **extra), obstacle, 30.0)


def test_a_reference_outside_the_circle_passes():
    check_keep_out(make_reference("setpoint", point=(-0.07, -0.02)), DEFAULT_SETTINGS.obstacle,
                   30.0)
    # the square of side 0.1 touches the 50 mm circle at its sides' middles, never inside
    check_keep_out(make_reference("square"), DEFAULT_SETTINGS.obstacle, 30.0)


def test_settings_to_dict_covers_the_controllers_the_file_tunes():
    values = settings_to_dict()
    assert values["mpc"]["horizon"] == 20 and values["obstacle"]["radius"] == 0.05
    assert set(CONTROLLERS) >= {"pid", "mpc", "offset-free-mpc", "obstacle-mpc"}
