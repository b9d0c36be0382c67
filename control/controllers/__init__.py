"""The controllers: PID, MPC, offset-free, obstacle and platform-model MPC.

PID (eqs. 17-18), MPC and offset-free MPC (eq. 20, IV-C), the obstacle-avoiding MPC
(V-A3), the MPC on the platform model (servo lag, pivot height), and the nonlinear MPC on
the exact reduced ball model.
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "MPC": "mpc",
    "MPCSettings": "mpc_settings",
    "NMPC": "nmpc",
    "NMPCSettings": "nmpc",
    "ObstacleMPC": "obstacle",
    "ObstacleSettings": "obstacle",
    "OffsetFreeMPC": "mpc",
    "PID": "pid",
    "PIDSettings": "pid",
    "PlatformMPC": "mpc_platform",
    "PlatformOffsetFreeMPC": "mpc_platform",
    "PlatformSettings": "mpc_platform",
})
