"""``stewart settings``: print the control settings file's defaults, or check a file.

``stewart settings --print`` writes a complete, commented settings file with every key at
its default (it loads back to the same settings); ``stewart settings --check FILE`` loads
a file and prints the resolved settings (every key), or refuses it with the key that is
wrong (exit code 2). The file itself: :mod:`stewart.control.settings_file`,
docs/settings.md.
"""

from __future__ import annotations

import argparse
import sys

from stewart.cli.app import Command


def _configure(parser: argparse.ArgumentParser) -> None:
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--print", action="store_true", dest="print_defaults",
                      help="write the defaults as a complete, commented settings file")
    what.add_argument("--check", metavar="FILE", default=None,
                      help="load a settings file and print it resolved (every key)")
    parser.add_argument("--out", metavar="FILE.toml", default=None,
                        help="write to this file instead of standard output")


def _run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from stewart.control.settings_file import dump_settings, load_settings

    text = dump_settings(load_settings(args.check))
    if args.out:
        Path(args.out).write_text(text)
        print(f"settings: {args.out}")
    else:
        sys.stdout.write(text)
    return 0


#: The command, for :func:`stewart.control.commands.register`.
SETTINGS_COMMAND = Command(("settings",), "the control settings file: --print its defaults, "
                           "--check a file", _configure, _run, params_option=False)
