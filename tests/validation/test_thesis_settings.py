"""``stewart study thesis --settings``: where a settings file retunes the study's runs."""

from __future__ import annotations

import pytest

from stewart.control.settings_file import DEFAULT_SETTINGS, settings_from_dict
from stewart.validation.thesis.study import (
    OBSTACLE,
    OFFSET_PID,
    StudySettings,
    controller,
    experiment_specs,
    run_one,
)

STUDY_CONTROLLERS = ("pd", "pd-thesis", "pid", "mpc", "ampc", "mpc-preview", "offset-free-mpc",
                     "offset-free-mpc-preview", "mpc-unconstrained-obstacle", "obstacle-mpc",
                     "obstacle-mpc-direct")


def test_the_settings_obstacle_defaults_are_the_study_s_full_model_ones():
    assert DEFAULT_SETTINGS.obstacle == OBSTACLE
    assert controller("obstacle-mpc").obstacle == OBSTACLE


def test_the_study_compares_the_detour_with_the_mpc_that_only_brakes():
    detour, braking = controller("obstacle-mpc"), controller("obstacle-mpc-direct")
    assert detour.planner is not None and detour.uses_disturbance
    assert braking.planner is None and not braking.uses_disturbance
    assert braking.obstacle.slack_linear == OBSTACLE.slack_linear
    specs = experiment_specs(StudySettings(experiments=("obstacle",), plants=("full",)))
    assert [s.controller for s in specs] == ["mpc-unconstrained-obstacle",
                                             "obstacle-mpc-direct", "obstacle-mpc"]


def test_the_default_settings_build_the_study_s_controllers_as_before():
    from stewart.control.controllers.mpc import MPCSettings
    from stewart.control.factory import STABLE_PID

    assert controller("pd").settings == STABLE_PID
    assert controller("mpc").settings == MPCSettings(preview=False)
    assert controller("mpc-preview").settings == MPCSettings(preview=True)
    for name in STUDY_CONTROLLERS:
        assert controller(name, DEFAULT_SETTINGS).settings == controller(name).settings


def test_a_file_retunes_the_runs_where_it_applies(params):
    control = settings_from_dict({"mpc": {"horizon": 12, "preview": True},
                                  "pid": {"kp": 1.5}, "obstacle": {"radius": 0.04},
                                  "kalman": {"measurement_var": [1e-5, 1e-5]}})
    assert controller("mpc", control).settings.horizon == 12
    assert controller("mpc", control).settings.preview is False        # V-A1 has none
    assert controller("mpc-preview", control).settings.preview is True
    assert controller("ampc", control).settings.q[0] == 50.0
    assert controller("pd", control).settings.kp == 1.5
    assert controller("pd-thesis", control).settings.kp == 15.2       # as printed
    assert controller("pid", control).settings == OFFSET_PID           # V-B's
    assert controller("obstacle-mpc", control).obstacle.radius == 0.04
    specs = experiment_specs(StudySettings(experiments=("stabilisation",),
                                           plants=("full",), quick=True, control=control))
    assert specs and all(s.control == control for s in specs)
    spec = next(s for s in specs if s.controller == "mpc")
    from dataclasses import replace

    result = run_one(params, replace(spec, plant="reduced", observer="kf", duration=0.5))
    assert not result.failure and len(result.log["t"]) == 100


def test_the_platform_runs_take_the_file_s_platform_sections():
    control = settings_from_dict({"platform_model": {"compliance": 0.05},
                                  "platform_mpc": {"q": [300, 4, 300, 4, 0, 0]},
                                  "mpc": {"horizon": 15}})
    c = controller("pmpc-of-preview", control)
    assert c.settings.q == (300, 4, 300, 4, 0, 0) and c.N == 15 and c.settings.preview
    assert c.platform.model.compliance == 0.05
    pivot = controller("pmpc", control, variant="pivot")
    assert pivot.platform.model.compliance == 0 and pivot.platform_model.n == 6
    assert not pivot.settings.preview


def test_a_bad_settings_file_stops_the_study_with_exit_code_2(tmp_path, capsys):
    from stewart.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text("[obstacle]\nradius = -1\n")
    assert main(["study", "thesis", "--settings", str(bad), "--out", str(tmp_path)]) == 2
    assert "[obstacle].radius = -1 is invalid" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["pd", "mpc"])
def test_unknown_study_controller_still_refused(name):
    with pytest.raises(Exception, match="allowed"):
        controller(name + "-nope", DEFAULT_SETTINGS)
