"""Every import of project code that the firmware tests use, in one place.

The firmware under ``hil/firmware`` imports nothing of ours; its tests drive it with the PC
side (``hil``), the physics (``stewart_model``) and the control loop. When the packages move
under one namespace, this module is the one edit.
"""

from __future__ import annotations

from pathlib import Path

from stewart import geometry
from stewart.cli import main as cli_main
from stewart.control.ticklog import load_log, read_chunked_log
from stewart.exceptions import InputError
from stewart.hil.commands import parse_faults
from stewart.hil.emulator.device import PlatformEmulator
from stewart.hil.emulator.physics import ReducedBall
from stewart.hil.emulator.safety import SafetyMonitor
from stewart.hil.emulator.settings import EmulatorSettings
from stewart.hil.emulator.terminal import open_pty
from stewart.hil.errors import HandshakeFailed
from stewart.hil.failsafe import FailSafeSettings, State
from stewart.hil.plant import HilPlant, HilSettings
from stewart.hil.protocol import (
    ANGLE_SCALE,
    POSITION_SCALE,
    PROTOCOL_VERSION,
    Acknowledgement,
    BallMeasurement,
    Configuration,
    MessageDecoder,
    MessageEncoder,
    ServoSetpoints,
    Status,
    check_line_budget,
    encode_body,
    encode_message,
)
from stewart.hil.runner import RunSettings, run_hil
from stewart.hil.servo_map import load_servo_map
from stewart.hil.transport import Link, open_port
from stewart.kinematics.analytic import analytic_ik
from stewart.kinematics.closed_loop import Kinematics
from stewart.model import build_model
from stewart.params import load_params

#: ``python -m CLI_MODULE ...`` runs the ``stewart`` command.
CLI_MODULE = "stewart"
#: The hil package's folder (PROTOCOL.md, the default servo map, the firmware).
HIL_DIR = Path(__file__).resolve().parents[3] / "hil"
FIRMWARE_DIR = HIL_DIR / "firmware"
HOST_DIR = FIRMWARE_DIR / "build" / "host"
BOARD_ELF = FIRMWARE_DIR / "build" / "mega2560" / "firmware.elf"


def stewart_hil_parser():
    """The argument parser of ``stewart hil`` (for its defaults)."""
    import argparse

    from stewart.hil.commands import _configure_hil

    parser = argparse.ArgumentParser()
    _configure_hil(parser)
    return parser


__all__ = [
    "ANGLE_SCALE", "BOARD_ELF", "CLI_MODULE", "FIRMWARE_DIR", "HIL_DIR", "HOST_DIR",
    "POSITION_SCALE", "PROTOCOL_VERSION", "Acknowledgement", "BallMeasurement",
    "Configuration", "EmulatorSettings", "FailSafeSettings", "HandshakeFailed", "HilPlant",
    "HilSettings", "InputError", "Kinematics", "Link", "MessageDecoder", "MessageEncoder",
    "PlatformEmulator", "ReducedBall", "RunSettings", "SafetyMonitor", "ServoSetpoints",
    "State", "Status", "analytic_ik", "build_model", "check_line_budget", "cli_main",
    "encode_body", "encode_message", "geometry", "load_log", "load_params", "load_servo_map",
    "open_port", "open_pty", "parse_faults", "read_chunked_log", "run_hil",
    "stewart_hil_parser",
]
