"""The NMPC beside the linear MPC on both plants (:mod:`stewart.validation.nmpc_comparison`).

Prints the table, writes the figure and the figures as JSON.

Run: ``python scripts/nmpc_compare.py [--plants reduced full] [--plot docs/nmpc.png]
[--json reports/nmpc.json]`` (a few minutes on a 2-core machine: the full model is the
slow part).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from stewart.bench import machine_info, machine_line
from stewart.params import load_params
from stewart.validation.nmpc_comparison import (
    EXPERIMENTS,
    PLANTS,
    format_table,
    plot_comparison,
    run_comparison,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plants", nargs="+", choices=PLANTS, default=list(PLANTS))
    parser.add_argument("--experiments", nargs="+", choices=list(EXPERIMENTS),
                        default=list(EXPERIMENTS))
    parser.add_argument("--plot", default="reports/nmpc.png")
    parser.add_argument("--json", default="reports/nmpc.json")
    args = parser.parse_args()
    figures = run_comparison(load_params(), args.experiments, tuple(args.plants))
    print(format_table(figures))
    print(machine_line(machine_info()))
    print(f"plot: {plot_comparison(figures, args.plot)}")
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"/".join(k): v for k, v in figures["runs"].items()}, indent=1))


if __name__ == "__main__":
    main()
