"""Shared fixtures: the default platform's parameters, model and kinematics (built once)."""

from __future__ import annotations

import os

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
