"""Estimators, controllers and the control loop (``stewart.control``, folder ``control/``).

- :mod:`~stewart.control.interfaces`: the Plant / Observer / Controller interfaces.
- :mod:`~stewart.control.loop`: the one loop for simulation and hardware.
- :mod:`~stewart.control.ticklog`: its log (NPZ, shared memory, the chunked ``.tlog``).
- :mod:`~stewart.control.models`: discrete prediction models (the thesis's and the platform's).
- :mod:`~stewart.control.observers`: Kalman filters, the MHE, the direct observer.
- :mod:`~stewart.control.controllers`: PID, MPC, offset-free and obstacle MPC.
- :mod:`~stewart.control.qp`: the QP problem and its backends.
- :mod:`~stewart.control.references`, :mod:`~stewart.control.factory` (names for the CLI),
  :mod:`~stewart.control.realtime` (SCHED_FIFO, frozen GC).

Imports only the physics package (:mod:`stewart`), never validation or hil.
"""
