"""Subcommands owned by :mod:`control`: ``stewart plot LOG``, ``stewart settings``."""

from __future__ import annotations

import argparse
from pathlib import Path

from stewart.cli.app import Command, Registry
from stewart.control.settings_command import SETTINGS_COMMAND


def _configure_plot(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", metavar="LOG", help="a control-loop log (.npz)")
    parser.add_argument("--out", metavar="FILE.png", default=None,
                        help="figure to write (default: LOG with .png)")


def _run_plot(args: argparse.Namespace) -> int:
    from stewart.control.plotting import plot_log
    from stewart.control.ticklog import load_log

    log = load_log(args.log)
    out = Path(args.out) if args.out else Path(args.log).with_suffix(".png")
    print(plot_log(log, out, title=Path(args.log).name))
    return 0


def register(registry: Registry) -> None:
    """Register this package's subcommands."""
    registry.add(Command(("plot",), "turn a control-loop log into figures", _configure_plot,
                         _run_plot, params_option=False))
    registry.add(SETTINGS_COMMAND)
