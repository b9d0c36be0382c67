"""The README's and the manuals' command lines work as written, and the README's command
table is the command line's.

Every ``stewart ...`` line of the README and of the pages under ``docs/`` (code blocks, with
``\\`` continuations, and inline code) is extracted. Each must parse with the real argument
parser (placeholders such as ``DIR`` or ``N`` replaced by sample values, ``[--optional]``
parts included), every
subcommand it shows must answer ``--help``, the cheap ones run in-process, and the
hardware-in-the-loop recipe on a tilted base runs as two processes. The long forms
(``--quick`` studies) run in the slow job.
"""

from __future__ import annotations

import json
import re
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from stewart.cli.app import build_parser, main

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
#: The documents whose command lines are checked: the README and every manual page.
DOCUMENTS = [README, *sorted((REPO / "docs").glob("*.md")), REPO / "hil" / "firmware" / "README.md"]

#: Placeholders of the README's command lines and the sample values they parse with.
PLACEHOLDERS = {"DIR": "out_dir", "N": "2", "FILE": "file.toml", "LOG": "run.npz",
                "URL": "loop://", "C": "pid", "O": "kf", "S": "1", "X,Y": "0,0",
                "TX,TY": "0,0", "SPEC": "beta=sin:0.03@1", "tilt|pose": "tilt",
                "PRIO": "10", "rk4|euler": "rk4"}

#: Subcommands cheap enough to run in-process on every CI run (a second or two each).
CHEAP = {("geometry",), ("ik",), ("fk",), ("mjcf",), ("urdf",)}


def _before_pipe(line: str) -> str:
    """A shell pipe ("| head -c 100") ends the command; "[-a | -b]" alternatives stay."""
    return re.split(r"\s\|\s+(?=[^-\s])", line)[0]


def readme_commands(kinds: bool = False) -> list:
    """Every ``stewart ...`` command line of the documents, in order (see the module).

    With ``kinds``: ``(kind, line)`` pairs, kind "code" (a code block's command line) or
    "inline" (inline code in the prose, which may name a command or a flag only).
    """
    found: list = []
    for document in DOCUMENTS:
        found += _commands_of(document.read_text(encoding="utf-8"))
    return found if kinds else [line for _, line in found]


def _commands_of(text: str) -> list[tuple[str, str]]:
    found: list[tuple[str, str]] = []
    prose: list[str] = []
    in_code, pending = False, ""
    for raw in text.splitlines():
        if raw.startswith("```"):
            in_code = not in_code
            continue
        if not in_code:
            prose.append(raw)
            continue
        line = re.sub(r"(^|\s)#.*$", "", raw).strip()  # shell comments
        if pending:
            line = f"{pending} {line}"
        elif not line.startswith("stewart "):
            continue
        if line.endswith("\\"):
            pending = line[:-1].rstrip()
            continue
        pending = ""
        found.append(("code", _before_pipe(line)))
    joined = " ".join(prose)  # inline code may wrap across lines
    found += [("inline", _before_pipe(m.group(1).strip()))
              for m in re.finditer(r"`(stewart(?: [^`]*)?)`", joined)]
    return found


def _paths() -> set[tuple[str, ...]]:
    parser = build_parser()
    out: set[tuple[str, ...]] = set()

    def walk(p, prefix):
        for action in p._actions:
            if action.__class__.__name__ == "_SubParsersAction":
                for name, sub in action.choices.items():
                    walk(sub, (*prefix, name))
                    out.add((*prefix, name))

    walk(parser, ())
    return out


PATHS = _paths()


def _argv(line: str, substitute: bool = True) -> list[str]:
    """The arguments of a README line, placeholders replaced, optional parts included."""
    line = line.replace("[", " ").replace("]", " ").replace(" ...", " ").replace(" | ", " ")
    words = shlex.split(line)[1:]
    return [PLACEHOLDERS.get(w, w) if substitute else w for w in words]


def _literal(line: str) -> bool:
    """The line runs as written: no placeholder, no optional part."""
    return "[" not in line and _argv(line) == _argv(line, substitute=False)


def _parses(argv: list[str]) -> bool:
    try:
        build_parser().parse_args(argv)
    except SystemExit:
        return False
    return True


def _command(argv: list[str]) -> tuple[str, ...]:
    longest: tuple[str, ...] = ()
    for n in range(1, len(argv) + 1):
        if tuple(argv[:n]) in PATHS:
            longest = tuple(argv[:n])
    return longest


def test_the_readme_command_table_lists_exactly_the_registered_subcommands():
    text = README.read_text(encoding="utf-8")
    section = text[text.index("## Commands"):]
    section = section[:section.index("\n## ", 1)]
    rows = re.findall(r"^\| `stewart ([a-z][a-z -]*)` \|", section, re.M)
    assert len(rows) == len(set(rows))
    groups = {p[:1] for p in PATHS if len(p) > 1}
    leaves = {p for p in PATHS if p not in groups}
    assert {tuple(r.split()) for r in rows} == leaves


def test_the_readme_shows_commands():
    lines = readme_commands()
    assert len(lines) > 60
    assert "stewart emulate --pty --base-tilt-deg 0.5 -0.4 --noise 2.5e-3" in lines


def test_every_readme_command_names_a_subcommand_and_parses(capsys):
    bad = []
    for kind, line in readme_commands(kinds=True):
        argv = _argv(line)
        path = _command(argv)
        if not argv:
            continue  # "`stewart`" alone
        if not path:
            bad.append(f"{line}: no such subcommand")
            continue
        if len(argv) == len(path) and any(q[:len(path)] == path and len(q) > len(path)
                                          for q in PATHS):
            continue  # a group named in prose ("`stewart bench`")
        try:
            build_parser().parse_args(argv)
        except SystemExit as exc:
            err = capsys.readouterr().err
            if exc.code == 0:
                continue  # "--help"
            # Prose may name a command and some of its flags without the required ones
            # ("`stewart hil --realtime 80` puts ...") or a flag without its value
            # ("`stewart hil --qp-solver`"); the flags it names must still exist and parse.
            mention = ("required" in err or "expected one argument" in err
                       or "expected at least one argument" in err)
            if kind == "inline" and mention:
                continue
            bad.append(f"{line}: {err.strip().splitlines()[-1]}")
    assert not bad, "\n".join(bad)


def test_every_subcommand_the_readme_shows_answers_help(capsys):
    shown = {_command(_argv(line)) for line in readme_commands()} - {()}
    assert {("hil",), ("emulate",), ("bench", "hil"), ("replay",), ("plot",)} <= shown
    for path in sorted(shown):
        assert main([*path, "--help"]) == 0, path
        assert "usage: stewart" in capsys.readouterr().out


def test_the_readme_documents_every_exit_code_of_stewart_hil(capsys):
    from stewart.hil.commands import HIL_EXIT_CODES

    assert main(["hil", "--help"]) == 0
    assert HIL_EXIT_CODES.splitlines()[0] in capsys.readouterr().out
    section = (REPO / "docs" / "hil.md").read_text(encoding="utf-8")
    for code in re.findall(r"^\s+(\d+)\s", HIL_EXIT_CODES, re.M):
        assert re.search(rf"\b{code}\b", section), code
    assert "3 the device or the link failed" in section


def test_the_cheap_readme_commands_run(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    ran = 0
    for line in readme_commands():
        argv = _argv(line)
        if _command(argv) not in CHEAP or not _literal(line) or not _parses(argv):
            continue  # a mention ("`stewart ik --json` prints"), checked above
        if "--params" in argv and not Path(argv[argv.index("--params") + 1]).exists():
            continue  # the user's own file ("mine.toml", a calibration's output)
        assert main(argv) == 0, line
        ran += 1
    capsys.readouterr()
    assert ran >= 5


def _line(*needles: str) -> list[str]:
    for line in readme_commands():
        if all(n in line for n in needles):
            return _argv(line)
    raise AssertionError(f"no README line with {needles}")


def test_the_readme_hil_recipe_on_a_tilted_base(tmp_path):
    """``stewart emulate --pty --base-tilt-deg 0.5 -0.4 --noise 2.5e-3`` in one terminal,
    ``stewart hil --port ... --reference center`` in the other, as the README shows them
    (only the port and a shorter --duration changed): the run starts and ends normally."""
    emulate = _line("emulate --pty --base-tilt-deg")
    hil = _line("hil --port /dev/pts/7", "--reference center")
    emu = subprocess.Popen([sys.executable, "-m", "stewart", *emulate, "--report",
                            str(tmp_path / "emu.json")], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        first = emu.stdout.readline()
        assert first.startswith("PTY "), first + emu.stderr.read()
        hil[hil.index("--port") + 1] = first.split()[1]
        hil[hil.index("--duration") + 1] = "3"
        run = subprocess.run([sys.executable, "-m", "stewart", *hil, "--no-log",
                              "--quiet"], capture_output=True, text=True, timeout=120)
    finally:
        emu.send_signal(signal.SIGTERM)
        emu.wait(20)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.startswith("end of run: 600 ticks")
    report = json.loads((tmp_path / "emu.json").read_text())
    assert report["unsafe_total"] == 0 and not report["enabled"]


@pytest.mark.slow
def test_the_readme_quick_forms_run(tmp_path, monkeypatch):
    """The README's ``--quick`` studies and the bundled calibration example."""
    monkeypatch.chdir(tmp_path)  # their reports go to relative folders: into tmp_path
    for needles in (("study thesis --quick",), ("validate --out", "--quick"),
                    ("calibrate --example",)):
        argv = [w for w in _line(*needles) if w not in ("--cluster", "dask")]
        assert main(argv) == 0, argv
