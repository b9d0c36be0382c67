"""The ``stewart`` command line: one ``main(argv=None)``, subcommands from every package.

Each package owns its subcommands and registers them through the ``stewart.commands``
entry-point group (see ``pyproject.toml``): ``register(registry)`` adds
:class:`Command` objects. The entry point keeps the layering of DESIGN.md: this module
never imports ``validation``, ``control`` or ``hil``; it only asks the installed package's
metadata which modules offer commands.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import import_module
from importlib.metadata import entry_points

from stewart.cli.options import accept_negative_numbers
from stewart.exceptions import StewartError

#: Modules that register commands when the package metadata is missing (a source tree on
#: ``PYTHONPATH`` without ``pip install``). Same content as the entry points.
_FALLBACK_PROVIDERS = ("stewart.cli.commands:register", "stewart.control.commands:register",
                       "stewart.validation.commands:register", "stewart.hil.commands:register",
                       "stewart.hil.servo_setup.commands:register",
                       "stewart.cli.calibrate:register")


@dataclass(frozen=True)
class Command:
    """One subcommand.

    Attributes:
        path: the words that name it, e.g. ``("bench", "kinematics")``.
        help: one line for ``--help``.
        configure: adds the command's own arguments to its parser.
        run: executes it; returns the process exit code.
        params_option: whether the command takes ``--params FILE``.
    """

    path: tuple[str, ...]
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    params_option: bool = True


class Registry:
    """Collects :class:`Command` objects from the providers."""

    def __init__(self) -> None:
        self.commands: list[Command] = []

    def add(self, command: Command) -> None:
        if any(c.path == command.path for c in self.commands):
            raise RuntimeError(f"command {' '.join(command.path)!r} registered twice")
        self.commands.append(command)


def _providers() -> list[Callable[[Registry], None]]:
    found = list(entry_points(group="stewart.commands"))
    specs = [ep.value for ep in found] if found else list(_FALLBACK_PROVIDERS)
    out = []
    for spec in specs:
        module, _, attr = spec.partition(":")
        try:
            out.append(getattr(import_module(module), attr))
        except ModuleNotFoundError:
            continue
    return out


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every registered subcommand."""
    registry = Registry()
    for provider in _providers():
        provider(registry)
    parser = argparse.ArgumentParser(
        prog="stewart",
        description="Model, validate and control a ball-balancing rotary 6-6 Stewart "
                    "platform. SI units and radians unless a flag says degrees.")
    accept_negative_numbers(parser)
    groups: dict[tuple[str, ...], argparse._SubParsersAction] = {
        (): parser.add_subparsers(dest="command", metavar="COMMAND")}
    parsers: dict[tuple[str, ...], argparse.ArgumentParser] = {}
    for command in sorted(registry.commands, key=lambda c: c.path):
        for depth in range(1, len(command.path)):
            prefix = command.path[:depth]
            if prefix not in groups:
                sub = groups[prefix[:-1]].add_parser(prefix[-1], help=f"{prefix[-1]} commands")
                accept_negative_numbers(sub)
                parsers[prefix] = sub
                groups[prefix] = sub.add_subparsers(dest="_".join(prefix), metavar="COMMAND")
        leaf = groups[command.path[:-1]].add_parser(command.path[-1], help=command.help,
                                                    description=command.help)
        accept_negative_numbers(leaf)
        if command.params_option:
            leaf.add_argument("--params", metavar="FILE", default=None,
                              help="platform parameter file (TOML); default: the bundled "
                                   "default platform")
        command.configure(leaf)
        leaf.set_defaults(_run=command.run)
        parsers[command.path] = leaf
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``stewart`` command line; returns the exit code.

    Exit codes: 0 success, 1 a check failed or a result is not found (the command says
    which), 2 bad input (the message names the bad value and the allowed range), 141 the
    reader of standard output went away (``stewart geometry --json | head -c 100``: the
    output stops there quietly, as a process killed by SIGPIPE would, 128 + 13).
    """
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help (0) or a usage error (2): argparse said why
            return exc.code if isinstance(exc.code, int) else 2
        run = getattr(args, "_run", None)
        if run is None:
            parser.print_help()
            return 2
        try:
            code = int(run(args) or 0)
        except StewartError as exc:
            print(f"stewart: error: {exc}", file=sys.stderr)
            code = 2
        # A closed pipe shows on the flush of what is still buffered: flush here, where
        # it is caught, not at interpreter exit.
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        _silence_stdout()
        return BROKEN_PIPE_EXIT
    except KeyboardInterrupt:
        print("stewart: interrupted", file=sys.stderr)
        return 130


#: Exit code when standard output's reader closed the pipe (128 + SIGPIPE).
BROKEN_PIPE_EXIT = 141


def _silence_stdout() -> None:
    """Point standard output at the null device.

    The interpreter's last flush of the lost output then does not fail again (Python's
    documented recipe for SIGPIPE).
    """
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass  # no file descriptor (an in-memory stdout in tests): nothing to flush later


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
