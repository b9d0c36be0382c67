"""A small QP interface for the controllers: one problem type, one result type, backends.

- :mod:`~stewart.control.qp.problem`: :class:`QPProblem` (``min 1/2 x'Hx + g'x`` s.t.
  ``A x = b``, ``l <= C x <= u``, ``lb <= x <= ub``), :class:`QPResult` and the backend
  interface :class:`QPSolver`.
- :mod:`~stewart.control.qp.proxsuite_backend`: :class:`ProxSuiteDense`, ProxSuite's dense
  ProxQP (the default), initialised once and updated.
- :mod:`~stewart.control.qp.daqp_backend`: :class:`DAQPSolver`, DAQP's dual active set on a
  kept workspace, hot started (:data:`HAVE_DAQP`).
- :mod:`~stewart.control.qp.osqp_backend`: :class:`OSQPSolver`, OSQP's ADMM on a kept
  workspace, polished (:data:`HAVE_OSQP`; never a dependency).
- :mod:`~stewart.control.qp.backends`: :func:`make_solver`, a backend by name.

Every backend keeps its workspace between calls and updates only the arrays that are not
the very same objects as in the previous call (see ``docs/qp.md`` for what each costs).
Importing one name loads only its module: ``QPProblem`` does not load ProxSuite.
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "BACKENDS": "backends",
    "DAQPSolver": "daqp_backend",
    "HAVE_DAQP": "daqp_backend",
    "HAVE_OSQP": "osqp_backend",
    "INITIAL_GUESSES": "proxsuite_backend",
    "OSQPSolver": "osqp_backend",
    "ProxSuiteDense": "proxsuite_backend",
    "QPProblem": "problem",
    "QPResult": "problem",
    "QPSolver": "problem",
    "failed_result": "problem",
    "make_solver": "backends",
})
