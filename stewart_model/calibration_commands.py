"""The ``stewart calibrate`` subcommand."""

from __future__ import annotations

from .cli import Registry


def register(registry: Registry) -> None:
    """Register the calibration subcommands."""
