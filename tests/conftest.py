"""Shared fixtures: the default platform's parameters, model and kinematics (built once)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from stewart_model import geometry as geo
from stewart_model.kinematics import Kinematics
from stewart_model.model import build_model
from stewart_model.params import load_params

settings.register_profile("default", max_examples=60, deadline=None,
                          suppress_health_check=[HealthCheck.function_scoped_fixture])
settings.load_profile("default")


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
