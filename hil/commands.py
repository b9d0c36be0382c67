"""Subcommands owned by :mod:`hil`."""

from __future__ import annotations

from stewart_model.cli import Registry


def register(registry: Registry) -> None:
    """Register this package's subcommands."""
