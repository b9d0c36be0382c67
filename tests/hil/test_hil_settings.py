"""``stewart hil --settings FILE`` against the emulator: the file's reference and MPC run.

The emulator serves a pseudo-terminal from a thread; ``stewart hil`` runs in-process
through :func:`stewart.cli.main`, so the flags and the file are parsed as a user's are.
"""

from __future__ import annotations

import contextlib
import json
import os
import threading

import numpy as np
import pytest

from stewart.cli import main
from stewart.control.ticklog import load_log
from stewart.hil.emulator.device import PlatformEmulator
from stewart.hil.emulator.settings import EmulatorSettings
from stewart.hil.emulator.terminal import open_pty
from stewart.hil.servo_map import load_servo_map
from stewart.hil.transport import Link

pytestmark = pytest.mark.e2e


@contextlib.contextmanager
def emulated_pty(params, ball=(0.02, -0.01)):
    """The path of a pty served by an emulator thread (stopped and closed on exit)."""
    port, path, slave = open_pty()
    emulator = PlatformEmulator(params, load_servo_map(), EmulatorSettings(ball=ball))
    stop = threading.Event()
    worker = threading.Thread(target=lambda: emulator.serve(Link(port), stop=stop.is_set),
                              daemon=True)
    worker.start()
    try:
        yield path
    finally:
        stop.set()
        worker.join(5.0)
        port.close()
        os.close(slave)


def test_stewart_hil_runs_the_settings_file(params, tmp_path, capsys):
    settings = tmp_path / "mine.toml"
    settings.write_text('[mpc]\nhorizon = 12\nr = [0.3, 0.3]\n\n'
                        '[reference]\nkind = "setpoint"\npoint = [0.02, -0.01]\n')
    log = tmp_path / "run.tlog"
    with emulated_pty(params) as path:
        rc = main(["hil", "--port", path, "--settings", str(settings), "--duration", "1.5",
                   "--log", str(log), "--quiet", "--json"])
    assert rc == 0, capsys.readouterr().err
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["reason"] == "end of run"
    run = load_log(log)
    meta = json.loads(str(run["meta"]))
    assert meta["settings"]["mpc"]["horizon"] == 12 and meta["settings"]["mpc"]["r"] == [0.3, 0.3]
    assert meta["reference"] == "setpoint"
    assert np.allclose(run["reference"], [0.02, -0.01])   # the file's point, every tick
    # a flag wins over the file
    with emulated_pty(params) as path:
        rc = main(["hil", "--port", path, "--settings", str(settings), "--duration", "0.5",
                   "--point", "0.01,0.01", "--log", str(log), "--quiet", "--json"])
    assert rc == 0
    assert np.allclose(load_log(log)["reference"], [0.01, 0.01])


def test_a_bad_settings_file_is_exit_code_2_naming_the_key(tmp_path, capsys):
    settings = tmp_path / "bad.toml"
    settings.write_text("[mpc]\nhorizon = 0\n")
    assert main(["hil", "--port", "/dev/null-nothing", "--settings", str(settings)]) == 2
    err = capsys.readouterr().err
    assert "[mpc].horizon = 0 is invalid: allowed an integer in [1, 200]" in err


def test_the_obstacle_mpc_refuses_a_reference_inside_its_circle(tmp_path, capsys):
    # the default reference, the centre, is the keep-out circle's centre: refused before
    # the port is opened
    assert main(["hil", "--port", "/dev/null-nothing", "--controller", "obstacle-mpc",
                 "--no-log"]) == 2
    err = capsys.readouterr().err
    assert "keep-out circle" in err and "(0, 0) m" in err and "--reference setpoint" in err
    settings = tmp_path / "obstacle.toml"
    settings.write_text('[reference]\nkind = "setpoint"\npoint = [0.01, 0.02]\n')
    assert main(["hil", "--port", "/dev/null-nothing", "--controller", "obstacle-mpc",
                 "--settings", str(settings), "--no-log"]) == 2
    assert "keep-out circle" in capsys.readouterr().err
