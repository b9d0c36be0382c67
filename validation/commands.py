"""Subcommands owned by :mod:`validation`: ``stewart validate``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from stewart_model.cli import Command, Registry
from stewart_model.params import load_params


def _configure_validate(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="reports/validate", metavar="DIR",
                        help="report folder (default: reports/validate)")
    parser.add_argument("--quick", action="store_true",
                        help="coarse grids and few samples (about 20 s)")
    parser.add_argument("--no-view", action="store_true", help="skip the 3-D view HTML")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def _run_validate(args: argparse.Namespace) -> int:
    from .validate import ValidateSettings, run_validate

    params = load_params(args.params)
    summary = run_validate(params, Path(args.out), ValidateSettings(
        quick=args.quick, view=not args.no_view, progress=not args.no_progress))
    verdicts = summary["verdicts"]
    print(f"report: {Path(args.out) / 'index.html'}")
    print(json.dumps(verdicts, indent=2))
    return 0 if all(verdicts.values()) else 1


def register(registry: Registry) -> None:
    """Register this package's subcommands."""
    registry.add(Command(("validate",), "run every validation on a platform and write a "
                         "report (HTML + summary.json)", _configure_validate, _run_validate))
