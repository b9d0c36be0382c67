"""Shared fixtures (the default platform's parameters, model and kinematics, built once) and
the list of end-to-end tests.

End-to-end tests (the ``e2e`` marker: subprocesses of ``stewart``, pseudo-terminals, the
firmware in the loop, closed loops and studies on the full model) are named here, by module
or by test, rather than marked in each file: one list to read when the fast suite (``-m
"not slow and not e2e"``) grows past its three minutes.
"""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from stewart import geometry as geo
from stewart.kinematics.closed_loop import Kinematics
from stewart.model import build_model
from stewart.params import load_params

# Profiles (choose with HYPOTHESIS_PROFILE): "default" explores new random inputs on every
# run; "ci" draws the same inputs on every run (CI must not go red on an input that no
# commit introduced); "thorough" draws ten times as many, to hunt for failures before a
# release (`HYPOTHESIS_PROFILE=thorough python -m pytest -q`, about 20 minutes).
_COMMON = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
settings.register_profile("default", max_examples=60, **_COMMON)
settings.register_profile("ci", max_examples=60, derandomize=True, **_COMMON)
settings.register_profile("thorough", max_examples=600, **_COMMON)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


#: Test modules that are end-to-end as a whole (paths under tests/).
E2E_MODULES = (
    "hil/test_hil_e2e.py",
    "hil/test_experiments.py",
    "hil/test_collect_e2e.py",
    "hil/firmware/test_fil.py",
    "hil/firmware/test_fil_commands.py",
    "hil/firmware/test_emulator_agreement.py",
    "hil/firmware/test_simavr.py",
    "validation/test_closed_loop.py",
    "validation/test_calibration_sil.py",
    "validation/test_mismatch.py",
    "validation/test_thesis_study.py",
)
#: Single end-to-end tests in otherwise quick modules: (path under tests/, test name).
E2E_TESTS = (
    ("validation/test_identification.py", "test_identified_defaults_match_a_fresh_identification"),
    ("validation/test_ik_validation.py",
     "test_quick_validation_finds_the_thesis_errors_and_the_fix"),
    ("test_readme.py", "test_the_readme_hil_recipe_on_a_tilted_base"),
    ("stewart_model/test_calibration_cli.py",
     "test_calibrate_the_example_writes_a_usable_parameter_file"),
    ("stewart_model/test_dynamics.py",
     "test_loop_closure_drift_stays_below_a_micrometre_over_ten_seconds"),
    ("stewart_model/test_cli_input.py", "test_a_closed_pipe_ends_quietly"),
    ("stewart_model/test_cli_input.py", "test_head_of_a_pipeline_ends_quietly"),
    ("hil/test_liveview.py", "test_browser_shows_the_ball_where_the_log_says"),
    ("hil/test_liveview.py", "test_hil_run_with_the_view_on_the_emulator"),
    ("hil/test_live_feed.py", "test_emulate_view_shows_the_true_ball"),
    ("hil/test_live_feed.py",
     "test_emulate_view_shows_the_true_ball_and_what_it_sends_during_a_run"),
    ("hil/test_live_feed.py", "test_sim_view_shows_the_simulated_ball_paced_to_real_time"),
)
_TESTS_DIR = os.path.dirname(os.path.abspath(__file__))


#: Test folders whose tests run a device (the emulator, the firmware on the host or in
#: simavr) in another process on the wall clock, over a pseudo-terminal. On a shared machine
#: a stall of the host (a second or more without the CPU) can make such a device miss its
#: deadlines (its watchdog fires, a measurement comes late) although nothing is wrong: each
#: of these tests gets one rerun (pytest-rerunfailures; shown as ``R`` in the summary, and a
#: test that fails twice fails). Tests elsewhere get none.
WALL_CLOCK_DIRS = ("hil/",)
#: Single tests elsewhere that run such a device too: (path under tests/, test name).
WALL_CLOCK_TESTS = (("test_readme.py", "test_the_readme_hil_recipe_on_a_tilted_base"),)
#: The rerun: how many, and the pause before it [s] (for the machine's load to pass).
WALL_CLOCK_RERUNS, WALL_CLOCK_RERUN_DELAY = 1, 2.0


def pytest_collection_modifyitems(config, items):
    """Mark the tests of :data:`E2E_MODULES` and :data:`E2E_TESTS` with ``e2e``, and give
    the tests of :data:`WALL_CLOCK_DIRS` and :data:`WALL_CLOCK_TESTS` their rerun."""
    singles, clocked = set(E2E_TESTS), set(WALL_CLOCK_TESTS)
    rerun = config.pluginmanager.hasplugin("rerunfailures")
    for item in items:
        path = os.path.relpath(str(item.path), _TESTS_DIR).replace(os.sep, "/")
        name = item.name.split("[", 1)[0]
        if path in E2E_MODULES or (path, name) in singles:
            item.add_marker(pytest.mark.e2e)
        if rerun and (path.startswith(WALL_CLOCK_DIRS) or (path, name) in clocked):
            item.add_marker(pytest.mark.flaky(reruns=WALL_CLOCK_RERUNS,
                                              reruns_delay=WALL_CLOCK_RERUN_DELAY))


@pytest.fixture(scope="session")
def chromium() -> str:
    """The headless Chromium of the ``browser`` tests: skips without one, fails instead when
    ``STEWART_REQUIRE_BROWSER=1`` (CI)."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    if os.environ.get("STEWART_REQUIRE_BROWSER") == "1":
        pytest.fail("headless Chromium is required (STEWART_REQUIRE_BROWSER=1) but missing")
    pytest.skip("chromium is not installed")


@pytest.fixture(scope="session")
def params():
    return load_params()


@pytest.fixture(scope="session")
def stewart(params):
    return build_model(params)


@pytest.fixture(scope="session")
def kin(stewart):
    return Kinematics(stewart)


@pytest.fixture(scope="session")
def home(params):
    return geo.home_pose(params)


def box_pose(home: np.ndarray, dx: float, dy: float, dz: float, alpha: float, beta: float,
             gamma: float) -> np.ndarray:
    return home + np.array([dx, dy, dz, alpha, beta, gamma])
