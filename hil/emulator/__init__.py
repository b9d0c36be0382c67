"""The platform emulator (``stewart emulate``).

The firmware's side of the protocol with a simulated ball and plate.
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "EmulatorSettings": "settings",
    "FaultSettings": "settings",
    "PlatformEmulator": "device",
    "SafetyMonitor": "device",
    "open_pty": "device",
})
