"""Input handling at the command line: vector options in every form, bad numbers, pipes.

The vector-option test walks the registered parsers, so that an option added later is
tested in every form too (and an option of numbers not made with the shared helper fails).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import warnings

import numpy as np
import pytest

from stewart.cli.app import BROKEN_PIPE_EXIT, build_parser, main
from stewart.cli.options import is_vector_option, parse_vector

STEWART = [sys.executable, "-m", "stewart"]


def _leaves(parser: argparse.ArgumentParser, path=()):
    """``(path, parser)`` of every subcommand that runs something."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
        return
    for name, sub in subs[0].choices.items():
        yield from _leaves(sub, (*path, name))


def _vector_options():
    out = []
    for path, leaf in _leaves(build_parser()):
        for action in leaf._actions:
            if is_vector_option(action):
                out.append((path, action.option_strings[0], action.count))
    return out


VECTOR_OPTIONS = _vector_options()


def _filler(path, option):
    """Arguments that satisfy a command's other required options and positionals."""
    leaf = dict(_leaves(build_parser()))[path]
    exclusive = {a for g in leaf._mutually_exclusive_groups for a in g._group_actions
                 if option in a.option_strings for a in g._group_actions}
    out = []
    for action in leaf._actions:
        if not action.required or option in action.option_strings or action in exclusive:
            continue
        value = str(action.choices[0]) if action.choices else "x"
        out += [value] if not action.option_strings else [action.option_strings[0], value]
    return out


def test_every_vector_option_is_found():
    found = {(p, o) for p, o, _ in VECTOR_OPTIONS}
    for expected in [(("ik",), "--pose"), (("fk",), "--servos"), (("view",), "--pose"),
                     (("view",), "--servos"), (("sim",), "--ball"), (("sim",), "--base-tilt"),
                     (("hil",), "--point"), (("emulate",), "--ball"),
                     (("emulate",), "--base-tilt-deg"), (("emulate",), "--servo-offsets-deg")]:
        assert expected in found


def test_no_option_of_numbers_bypasses_the_helper():
    for path, leaf in _leaves(build_parser()):
        for action in leaf._actions:
            several = action.nargs not in (None, 0, "?") and action.option_strings
            if several and not is_vector_option(action):
                assert action.type not in (float, int), (path, action.option_strings)


def _forms(option, values):
    text = [repr(v) for v in values]
    forms = [[option, ",".join(text)], [f"{option}={','.join(text)}"], [option, *text]]
    if len(text) > 1:
        forms.append([option, ",".join(text[:2]), *text[2:]])          # mixed
        forms.append([option, ";".join(text)])
    return forms


@pytest.mark.parametrize(("path", "option", "count"), VECTOR_OPTIONS,
                         ids=[f"{' '.join(p)} {o}" for p, o, _ in VECTOR_OPTIONS])
def test_vector_option_accepts_every_form(path, option, count):
    parser = build_parser()
    filler = _filler(path, option)
    values = [-0.2, 1e-3, -1e-3, 0.0, 2.5, -0.04][:count] + [0.01] * max(0, count - 6)
    dest = next(a.dest for a in dict(_leaves(parser))[path]._actions
                if option in a.option_strings)
    for form in _forms(option, values):
        args = parser.parse_args([*path, *filler, *form])
        got = getattr(args, dest)
        assert got == tuple(values), form
        assert all(type(v) is float for v in got)       # plain floats, no numpy scalars


@pytest.mark.parametrize(("path", "option", "count"), VECTOR_OPTIONS,
                         ids=[f"{' '.join(p)} {o}" for p, o, _ in VECTOR_OPTIONS])
def test_vector_option_errors_name_option_count_and_value(capsys, path, option, count):
    filler = _filler(path, option)
    cases = [([option, *["-0.1"] * (count + 1)], [f"needs {count} numbers", "got"]),
             ([option, *["-0.1"] * (count - 1), "abc"], ["'abc'", "is not a number"]),
             ([option, *["0.1"] * (count - 1), "-nan"], ["-nan", "finite"])]
    if count > 1:
        cases.append(([f"{option}=-0.1"], [f"needs {count} numbers", "got 1"]))
    for argv, words in cases:
        assert main([*path, *filler, *argv]) == 2
        err = capsys.readouterr().err
        assert f"argument {option}" in err
        for word in words:
            assert word in err, (argv, err)
        assert "Traceback" not in err


def test_parse_vector_reads_what_people_type():
    assert parse_vector("-0.2, 0.1;0.3", 3, "--x") == (-0.2, 0.1, 0.3)
    assert parse_vector(["-1e-3", "2,3"], 3, "--x") == (-0.001, 2.0, 3.0)
    with pytest.raises(ValueError, match="--x: needs 2 numbers"):
        parse_vector("1", 2, "--x")


def test_fk_with_a_negative_first_angle_after_a_space(capsys, kin, home):
    servo = kin.inverse(home + np.array([0, 0, 0, 0.05, -0.08, 0])).servo_angles
    assert servo[0] < 0 or servo[3] < 0
    texts = [repr(v) for v in servo.tolist()]
    for argv in (["--servos", ",".join(texts)], ["--servos", *texts]):
        assert main(["fk", *argv, "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["reachable"] and np.allclose(out["pose"][3:5], [0.05, -0.08], atol=1e-9)


def test_fk_json_reports_a_passive_limit(capsys):
    assert main(["fk", "--servos", "1.2", "1.2", "1.2", "1.2", "1.2", "1.2", "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["reachable"] is False and out["pose"] is None
    assert out["rule"] == "universal" and out["loops_closed"] is True and out["leg"] == 1
    assert "universal joint 1" in out["reason"] and "45.00 deg" in out["reason"]
    assert main(["ik", "--json", "--pose", "0,0,0.0823,0,0,0"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["rule"] == "reachable" and record["leg"] is None


# ------------------------------------------------------------------ numbers out of range


@pytest.mark.parametrize(("argv", "words"), [
    (["ik", "--pose=1e308,0,0.0823,0,0,0"], ["x = 1e+308 m", "[-5, 5] m"]),
    (["ik", "--pose", "0", "0", "0.0823", "0", "0", "1e308"], ["gamma", "(-pi/2, pi/2)"]),
    (["ik", "--pose", "0,0,0.0823,1e308,0,0", "--deg"], ["1e+308 deg", "[-90, 90] deg"]),
    (["fk", "--servos", "1e308,0,0,0,0,0", "--deg"], ["1e+308 deg", "[-180, 180] deg"]),
    (["fk", "--servos", "-1e308", "0", "0", "0", "0", "0"], ["servo 1", "[-pi, pi]"]),
])
def test_huge_numbers_are_a_clear_error_without_warnings(capsys, argv, words):
    with warnings.catch_warnings():
        warnings.simplefilter("error")         # a numpy RuntimeWarning fails the test
        assert main(argv) == 2
    err = capsys.readouterr().err
    for word in words:
        assert word in err
    assert "Warning" not in err and "np." not in err


@pytest.mark.parametrize(("argv", "words"), [
    (["--ball", "nan", "0"], ["--ball", "finite"]),
    (["--ball", "5", "5"], ["--ball x = 5 m", "[-0.09, 0.09] m", "touch film"]),
    (["--ball", "0", "-0.2"], ["--ball y = -0.2 m", "[-0.11, 0.11] m"]),
    (["--duration", "-1"], ["--duration = -1 s", "(0, 1e+07] s"]),
    (["--duration", "nan"], ["--duration = nan s"]),
    (["--duration", "0"], ["--duration = 0 s"]),
    (["--noise", "-0.001"], ["--noise = -0.001 m", "[0, 0.01] m"]),
    (["--noise", "inf"], ["--noise = inf m"]),
    (["--base-tilt-deg", "10", "0"], ["--base-tilt-deg x = 10 deg"]),
    (["--servo-offsets-deg", "0", "0", "0", "0", "0", "-7"], ["servo 6 = -7 deg"]),
    (["--seed", "-1"], ["--seed = -1"]),
    (["--realtime", "100"], ["--realtime = 100"]),
    (["--faults", "corrupt=nan"], ["corrupt=nan", "finite"]),
    (["--faults", "lift=inf:1"], ["lift=inf:1", "finite"]),
])
def test_emulate_rejects_bad_numbers_before_it_starts(capsys, argv, words):
    assert main(["emulate", *argv]) == 2
    captured = capsys.readouterr()
    assert "PTY" not in captured.out and "REPORT" not in captured.out
    for word in words:
        assert word in captured.err, captured.err
    assert "Traceback" not in captured.err


def test_messages_show_plain_numbers(capsys, tmp_path):
    from stewart.dynamics.simulator import Simulator
    from stewart.exceptions import InputError
    from stewart.model import build_model
    from stewart.params import load_params

    sim = Simulator(build_model(load_params()))
    with pytest.raises(InputError) as info:
        sim.reset(ball=(np.float64(10.0), np.float64(0.0)))
    assert "= 10.0 m" in str(info.value) and "np." not in str(info.value)
    assert main(["sim", "--plate-motion", "beta=0", "--ball", "10,0", "--duration", "0.01",
                 "--plot", str(tmp_path / "a.png"), "--html", str(tmp_path / "a.html")]) == 2
    err = capsys.readouterr().err
    assert "10.0" in err and "np." not in err


# ------------------------------------------------------------------ a closed pipe


def _no_traceback(stderr: bytes) -> None:
    text = stderr.decode()
    assert "Traceback" not in text and "BrokenPipeError" not in text, text


def test_a_closed_pipe_ends_quietly():
    """The reader is gone before the command writes a byte: EPIPE on the first write."""
    proc = subprocess.Popen([*STEWART, "geometry", "--json"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()
    _, err = proc.communicate(timeout=120)
    _no_traceback(err)
    assert proc.returncode == BROKEN_PIPE_EXIT


@pytest.mark.parametrize("command", [
    "geometry --json | head -c 100",
    "ik --poses {rows} | head -c 100",   # ~200 kB of JSON lines: the pipe fills and breaks
])
def test_head_of_a_pipeline_ends_quietly(tmp_path, home, command):
    rows = tmp_path / "poses.csv"
    rows.write_text("".join(f"0,0,{home[2]},{a * 1e-4},0,0\n" for a in range(400)))
    cmd = " ".join(STEWART) + " " + command.format(rows=rows)
    done = subprocess.run(["bash", "-c", cmd], capture_output=True, timeout=300)
    _no_traceback(done.stderr)
    assert done.stderr == b""
    assert len(done.stdout) == 100
