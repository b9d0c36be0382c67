"""``stewart collect`` against the emulator: level rows by the ball, film rows,
designed poses read by an instrument (here the emulator's truth), the data file.

The independent truth is the emulator's physics: its true crank angles (command + hidden
offsets) through the closed-loop FK, and its hidden base tilt."""

import threading
import time

import numpy as np
import pytest
from test_hil_e2e import EmulatorThread  # the emulator thread of stewart hil's end-to-end tests

from stewart.calibration.data import load_calibration_data
from stewart.cli.app import main
from stewart.exceptions import InputError
from stewart.hil.calibrate_collect import (
    CollectSettings,
    DesignRow,
    Instrument,
    collect,
    read_design,
    read_readings,
)
from stewart.hil.emulator.settings import EmulatorSettings

TILT = (np.radians(0.3), np.radians(-0.2))
OFFSETS = tuple(np.radians([1.2, -0.8, 0.5, 1.5, -1.4, 0.9]))


def world_tilt(crank: np.ndarray, kin, tilt) -> np.ndarray:
    """Eq. 3 (alpha, beta) of the plate in the world for true crank angles, as the reduced
    emulator has it (the base tilt added to the plate's angles)."""
    fk = kin.forward(crank)
    assert fk.found
    return fk.pose[3:5] + np.asarray(tilt)


class Truth(Instrument):
    """The tracker and the inclinometer: the emulator's true plate."""

    def __init__(self, emu, kin, tilt) -> None:
        super().__init__()
        self.emu, self.kin, self.tilt = emu, kin, tilt

    def read(self, row, crank):
        true = np.array(self.emu.emulator.physics.crank)
        if row.kind == "tilt":
            alpha, beta = np.degrees(world_tilt(true, self.kin, self.tilt))
            return {"alpha_deg": alpha, "beta_deg": beta}
        pose = self.kin.forward(true).pose
        return {"x": pose[0], "y": pose[1], "z": pose[2],
                **{c: float(np.degrees(v)) for c, v in
                   zip(("alpha_deg", "beta_deg", "gamma_deg"), pose[3:], strict=True)}}


def test_reads_a_design_and_readings(tmp_path):
    design = tmp_path / "design.csv"
    design.write_text("# proposed\nkind,q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,x\n"
                      "tilt,1,2,3,4,5,6,\npose,0,0,0,0,0,-1,\n")
    rows = read_design(design)
    assert [r.kind for r in rows] == ["tilt", "pose"] and rows[1].number == 2
    assert rows[0].commanded == pytest.approx(np.radians([1, 2, 3, 4, 5, 6]))
    design.write_text("kind,q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\nlevel,1,2,3,4,5,6\n")
    with pytest.raises(InputError, match="row 1: kind 'level'"):
        read_design(design)
    readings = tmp_path / "readings.csv"
    readings.write_text("pose,alpha_deg,beta_deg\n1,0.5,-0.25\n")
    got = read_readings(readings)
    assert got == {1: {"alpha_deg": 0.5, "beta_deg": -0.25}}
    row = DesignRow(1, "tilt", np.zeros(6))
    assert Instrument(None, got).read(row, np.zeros(6)) == got[1]
    assert Instrument(lambda _: "0.1, 0.2").read(DesignRow(2, "tilt", np.zeros(6)),
                                                np.zeros(6)) == {"alpha_deg": 0.1,
                                                                 "beta_deg": 0.2}
    with pytest.raises(InputError, match="pose 2: 'x' is not 2 numbers"):
        Instrument(lambda _: "x").read(DesignRow(2, "tilt", np.zeros(6)), np.zeros(6))
    with pytest.raises(InputError, match="no reading for pose 3"):
        Instrument(None, got).read(DesignRow(3, "tilt", np.zeros(6)), np.zeros(6))


def test_collects_level_film_and_designed_rows(params, kin, tmp_path):
    settings = EmulatorSettings(ball=(0.01, 0.01), base_tilt=TILT, servo_offsets=OFFSETS)
    design = [DesignRow(1, "tilt", np.radians([3.0, -2.0, 1.0, 2.5, -1.5, 0.5])),
              DesignRow(2, "pose", np.radians([-1.0, 1.0, 2.0, -2.0, 0.5, 1.5]))]
    asked = []
    with EmulatorThread(params, settings) as emu:
        result = collect(params, CollectSettings(port=emu.path, level=2, still_time=2.0,
                                                 film_marks=((0.0, 0.0),), film_time=0.2),
                         design, Truth(emu, kin, TILT), tmp_path / "data.csv",
                         ask=asked.append, say=lambda _: None)
    assert result.ok and result.reason == "done"
    assert emu.report["enabled"] is False and emu.report["unsafe_total"] == 0
    data = load_calibration_data(result.written)
    assert data.counts() == {"pose": 1, "tilt": 1, "level": 2, "film": 1}
    assert len(asked) == 2      # the film mark, then: take the ball off
    # Level rows: the true plate is level in the world within the ball's stillness.
    for q in data.commanded[data.mask("level")]:
        assert np.degrees(np.abs(world_tilt(q + OFFSETS, kin, TILT))).max() < 0.03
    # Designed rows keep the design's commanded angles; the readings are the truth's.
    assert data.commanded[data.mask("tilt")][0] == pytest.approx(design[0].commanded)
    true_tilt = world_tilt(design[0].commanded + OFFSETS, kin, TILT)
    assert data.pose[data.mask("tilt")][0, 3:5] == pytest.approx(true_tilt, abs=1e-4)


def test_command_line_checks_its_input(tmp_path, capsys):
    assert main(["collect", "--port", "loop://", "--out",
                 str(tmp_path / "d.csv")]) == 2
    assert "nothing to collect" in capsys.readouterr().err
    assert main(["collect", "--port", "loop://", "--out", str(tmp_path / "d.csv"),
                 "--film-mark", "1,x"]) == 2


def test_stop_ends_the_collection_safely(params, tmp_path):
    stop = threading.Event()
    stop.set()
    with EmulatorThread(params) as emu:
        result = collect(params, CollectSettings(port=emu.path, level=1), [],
                         Instrument(), tmp_path / "data.csv", ask=lambda _: "",
                         stop=stop, say=lambda _: None)
    assert result.reason == "stopped" and len(result.data) == 0 and result.written is None
    assert emu.report["enabled"] is False


def test_a_stop_during_a_prompt_ends_the_collection_safely(params, tmp_path):
    stop = threading.Event()

    def ask(_):
        stop.set()           # Ctrl-C while the prompt waits for Enter
        time.sleep(0.3)
        return ""

    with EmulatorThread(params) as emu:
        result = collect(params, CollectSettings(port=emu.path, film_marks=((0.0, 0.0),)),
                         [], Instrument(), tmp_path / "data.csv", ask=ask, stop=stop,
                         say=lambda _: None)
    assert result.ok and result.reason == "stopped" and len(result.data) == 0
    assert emu.report["enabled"] is False
