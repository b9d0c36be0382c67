import numpy as np
import pytest

from stewart.control.factory import (
    CONTROLLERS,
    OBSERVERS,
    make_controller,
    make_observer,
    make_reference,
)
from stewart.control.interfaces import Controller, Observer
from stewart.exceptions import InputError


def test_every_name_builds_a_fresh_object():
    for name in OBSERVERS:
        assert isinstance(make_observer(name), Observer)
        assert make_observer(name) is not make_observer(name)
    for name in CONTROLLERS:
        assert isinstance(make_controller(name), Controller)


def test_references_by_name():
    assert np.allclose(make_reference("center").preview(1.0, 3, 0.005), 0.0)
    assert np.allclose(make_reference("setpoint", point=(0.01, -0.02)).preview(0, 0, 0.005),
                       [[0.01, -0.02]])
    move = make_reference("move", point=(0.04, 0.0), move_time=1.0)
    assert np.allclose(move.preview(2.0, 0, 0.005), [[0.04, 0.0]])
    assert np.allclose(make_reference("square").preview(0.0, 0, 0.005), [[0.05, -0.05]])


@pytest.mark.parametrize("maker", [make_observer, make_controller, make_reference])
def test_unknown_names_are_refused_with_the_choices(maker):
    with pytest.raises(InputError, match="allowed"):
        maker("nope")


def test_the_mpcs_take_the_named_qp_solver():
    from stewart.control.controllers.mpc_settings import MPC_SOLVER
    from stewart.control.qp import HAVE_DAQP

    assert make_controller("mpc").solver.name == MPC_SOLVER
    assert make_controller("obstacle-mpc").solver.name == ("daqp" if HAVE_DAQP else "proxsuite")
    assert make_controller("obstacle-mpc", solver="proxsuite").solver.name == "proxsuite"
    if HAVE_DAQP:
        for name in ("mpc", "offset-free-mpc", "obstacle-mpc"):
            assert make_controller(name, solver="daqp").solver.name == "daqp"
    with pytest.raises(InputError, match="allowed"):
        make_controller("mpc", solver="gurobi")


def test_the_platform_controllers_and_filters_take_the_settings_file():
    from stewart.control.controllers.mpc_platform import PlatformMPC, PlatformOffsetFreeMPC
    from stewart.control.observers.kalman_platform import VI_C1_SCHEDULE, PlatformKalmanFilter
    from stewart.control.settings_file import DEFAULT_SETTINGS, settings_from_dict

    pmpc = make_controller("pmpc")
    assert type(pmpc) is PlatformMPC and not pmpc.uses_disturbance
    assert isinstance(make_controller("pmpc-of"), PlatformOffsetFreeMPC)
    assert pmpc.platform.model == DEFAULT_SETTINGS.platform_model
    assert pmpc.settings.q == DEFAULT_SETTINGS.platform_q
    assert pmpc.platform_model.n == 12                 # 6 + lag 2 (4) + one past command
    assert make_observer("pkf").settings.disturbance_schedule == ()
    assert make_observer("pkf-vi-c1").settings.disturbance_schedule == VI_C1_SCHEDULE
    s = settings_from_dict({"platform_model": {"delay": 0.0, "lag_order": 1,
                                               "time_constant": 0.02, "compliance": 0.0},
                            "platform_mpc": {"q": [50, 2, 50, 2, 0, 0]},
                            "mpc": {"horizon": 12}})
    c = make_controller("pmpc-of", settings=s)
    assert c.platform.model.lag.order == 1 and c.platform.model.lag.time_constant == 0.02
    assert c.platform.model.compliance == 0.0 and c.platform_model.n == 8
    assert c.settings.q == (50, 2, 50, 2, 0, 0) and c.N == 12
    kf = make_observer("pkf", s)
    assert isinstance(kf, PlatformKalmanFilter) and kf.n == 4 + 2 + 2
