"""The backends by name: :func:`make_solver` for the controllers' ``solver`` settings."""

from __future__ import annotations

from stewart.control.qp.problem import QPSolver
from stewart.exceptions import InputError, plain

#: The backends' names, the default first.
BACKENDS = ("proxsuite", "osqp", "daqp")


def make_solver(name: str = "proxsuite", **kwargs: object) -> QPSolver:
    """A backend by name: "proxsuite" (default), "osqp" or "daqp" (if installed).

    ``kwargs``: the MPC's solver settings (``eps_abs``, ``max_iter``, ``max_iter_in``,
    ``initial_guess``, ``check_duality_gap``); each backend takes those that mean
    something to it.
    """
    if name == "proxsuite":
        from stewart.control.qp.proxsuite_backend import ProxSuiteDense

        return ProxSuiteDense(**kwargs)
    if name == "osqp":
        from stewart.control.qp.osqp_backend import OSQPSolver

        # ProxSuite's iteration limits mean nothing to ADMM; the accuracy asked for is
        # what ADMM must reach where the polish fails (see its module).
        eps = kwargs.get("eps_abs")
        return OSQPSolver() if eps is None else OSQPSolver(eps_refine=float(eps))
    if name == "daqp":
        from stewart.control.qp.daqp_backend import DAQPSolver

        return DAQPSolver()
    raise InputError(f"solver must be one of {BACKENDS}; got {plain(name)}")
