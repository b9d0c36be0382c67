"""Dynamics of the full model.

The constrained mechanism with the rolling ball, the servo model, and the simulator that
steps them in time.
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "ContactForce": "platform",
    "DynamicsSettings": "platform",
    "Event": "simulator",
    "Observation": "simulator",
    "PlatformDynamics": "platform",
    "ServoBank": "servo",
    "SimulationSettings": "simulation_settings",
    "Simulator": "simulator",
    "position_loop_gains": "servo",
})
