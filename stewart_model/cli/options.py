"""Command-line support shared by every package's subcommands: vector-valued options.

A vector option (``--servos``, ``--pose``, ``--ball``, ...) takes a fixed number of numbers,
in any of the forms people type::

    --servos -0.2,0.1,0,0,0,0       # a comma list after a space
    --servos=-0.2,0.1,0,0,0,0       # a comma list after '='
    --servos -0.2 0.1 0 0 0 0       # space-separated numbers
    --servos -0.2,0.1 0 0,0 0       # mixed

argparse reads a token that starts with ``-`` as an option unless it looks like a negative
number, and its test for that (``-0.2`` yes, ``-0.2,0.1`` and ``-1e-3`` no) is too narrow
for these forms; :func:`accept_negative_numbers` widens it on a parser (``stewart``'s
``build_parser`` does so on every subcommand's parser). Our parsers have no option that
looks like a negative number, so nothing is lost.

Bad values are argparse errors (exit code 2) that name the option, the expected count and
the bad value.
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Sequence
from typing import Any

#: Tokens that are values, not options, though they start with '-': a number or a list of
#: numbers (commas or semicolons), ``-inf`` and ``-nan`` included so that their error
#: says "not finite" rather than "expected one argument".
NEGATIVE_VALUE = re.compile(r"^-(\d|\.\d|inf|nan)[0-9a-z.,;+\-]*$", re.IGNORECASE)


def accept_negative_numbers(parser: argparse.ArgumentParser) -> None:
    """Let ``parser`` read ``-0.2,0.1`` and ``-1e-3`` as values (see the module)."""
    parser._negative_number_matcher = NEGATIVE_VALUE  # argparse has no API for it


def parse_vector(text: str | Sequence[str], count: int, option: str) -> tuple[float, ...]:
    """``count`` finite numbers from comma-, semicolon- or space-separated text.

    Args:
        text: one string or the tokens an option received.
        count: how many numbers are expected.
        option: the option's name for the message (``"--servos"``).

    Returns:
        The numbers as plain Python floats, a tuple of length ``count``.

    Raises:
        ValueError: ``"<option>: <what is wrong>"``, naming the expected count and the bad
            value.
    """
    tokens = [text] if isinstance(text, str) else list(text)
    parts = [p.strip() for t in tokens for p in re.split(r"[,;\s]+", t) if p.strip()]
    shown = " ".join(tokens)
    if len(parts) != count:
        raise ValueError(f"{option}: needs {count} numbers (comma- or space-separated); got "
                         f"{len(parts)} in {shown!r}")
    values = []
    for k, part in enumerate(parts, start=1):
        try:
            v = float(part)
        except ValueError:
            raise ValueError(f"{option}: value {k} of {count}, {part!r}, is not a number "
                             f"(in {shown!r})") from None
        if not math.isfinite(v):
            raise ValueError(f"{option}: value {k} of {count} is {part!r}; every value must "
                             f"be a finite number")
        values.append(v)
    return tuple(values)


class VectorAction(argparse.Action):
    """Collects an option's tokens into a tuple of ``count`` floats (see the module)."""

    def __init__(self, option_strings: list[str], dest: str, count: int = 1,
                 **kwargs: Any) -> None:
        if count < 1:
            raise ValueError("a vector option needs count >= 1")
        self.count = count
        kwargs.setdefault("nargs", "+")
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        name = option_string or self.option_strings[0]
        try:
            vector = parse_vector(values, self.count, name)
        except ValueError as exc:
            raise argparse.ArgumentError(self, str(exc).removeprefix(f"{name}: ")) from None
        setattr(namespace, self.dest, vector)


def add_vector_option(container: Any, *flags: str, count: int,
                      default: Sequence[float] | None = None, metavar: str | None = None,
                      help: str | None = None, **kwargs: Any) -> argparse.Action:
    """Add a vector option of ``count`` numbers to a parser or an argument group.

    The value in the namespace is a tuple of ``count`` plain floats (or ``default``, made a
    tuple of floats, when the option is absent). Every form of the module docstring is
    accepted on a parser that :func:`accept_negative_numbers` was applied to.

    Args:
        container: an ``ArgumentParser``, argument group or mutually exclusive group.
        flags: the option strings (``"--servos"``).
        count: how many numbers the option takes.
        default: the value when the option is absent.
        metavar: the value's name in the usage line (default ``N1,...,Nk``).
        help: the help text; the accepted forms are appended.
        kwargs: other ``add_argument`` keywords (``dest``, ``required``).
    """
    if default is not None:
        default = tuple(float(v) for v in default)
        if len(default) != count:
            raise ValueError(f"default of {flags[0]} has {len(default)} values, not {count}")
    text = (help + " " if help else "") + (f"({count} numbers, comma- or space-separated)"
                                           if count > 1 else "")
    return container.add_argument(*flags, action=VectorAction, count=count, default=default,
                                  metavar=metavar or ",".join(f"N{k}" for k in
                                                              range(1, count + 1)),
                                  help=text.strip() or None, **kwargs)


def is_vector_option(action: argparse.Action) -> bool:
    """Whether ``action`` was added by :func:`add_vector_option` (for tests and docs)."""
    return isinstance(action, VectorAction)
