"""The PID gain search: its runs, its scoring on synthetic runs and on a plant whose answer is
known, its outputs; and (slow) ``stewart study pid-search --quick`` on the full model."""

import math
from dataclasses import replace

import numpy as np
import pytest

from stewart.control.controllers.pid import PIDSettings
from stewart.exceptions import InputError
from stewart.params import load_params
from stewart.validation.pid_search import (
    SearchSettings,
    best,
    candidate_specs,
    format_table,
    loop_margins,
    read_csv,
    rolling_height,
    run_search,
    score_candidate,
    write_outputs,
)
from stewart.validation.thesis.study import RunResult, RunSpec, run_one

TS = 0.005


def _result(spec: RunSpec, error: np.ndarray, failure: str = "") -> RunResult:
    """A run whose ball is ``error`` [m] off a reference at the origin, along x."""
    n = len(error)
    state = np.zeros((n, 4))
    state[:, 0] = error
    return RunResult(spec, {"reference": np.zeros((n, 2))}, state, failure=failure)


def test_the_candidates_runs_are_the_studys_pid_runs_with_its_gains():
    pid = PIDSettings(kp=3.0, ki=0.02, kd=0.8, use_estimated_velocity=True,
                      derivative_filter=0.05)
    specs = candidate_specs(pid, [0, 2], square=True)
    assert sorted((s.experiment, s.seed) for s in specs) == [
        ("offset_free", 0), ("offset_free", 2), ("offset_free_square", 0)]
    for s in specs:
        assert s.plant == "full" and s.observer == "kf" and s.controller == "pd"
        assert s.control.pid == pid and s.disturbance.constant == (0.1, -0.1)
    assert [s.experiment for s in candidate_specs(pid, [1], square=False)] == ["offset_free"]


def test_score_of_an_exponential_decay_is_its_closed_form():
    """e(t) = e0 exp(-t / tau): its trailing 0.2 s mean is e(t) (tau / W)(exp(W / tau) - 1),
    within 2 mm after tau ln(e0 / 2 mm) + tau ln((tau / W)(exp(W / tau) - 1)); IAE ~ e0 tau."""
    spec = candidate_specs(PIDSettings(), [0], square=False)[0]
    t = np.arange(0, 6.0, TS)
    e0, tau = 0.02, 0.5
    row = score_candidate([_result(spec, e0 * np.exp(-t / tau))])
    assert row["held_all"] and row["runs"] == 1 and row["failure"] == ""
    assert row["max_excursion_mm"] == pytest.approx(20.0)
    w = 0.2
    lag = tau * math.log(tau / w * (math.exp(w / tau) - 1))
    assert row["settle_s"] == pytest.approx(tau * math.log(e0 / 2e-3) + lag, abs=2 * TS)
    assert row["iae_vb1_mm_s"] == pytest.approx(1e3 * e0 * tau, rel=0.01)
    assert math.isnan(row["iae_vb2_mm_s"])


def test_a_failed_run_fails_the_candidate():
    spec = candidate_specs(PIDSettings(), [0], square=False)[0]
    error = np.full(100, 0.01)
    error[50:] = np.nan
    rows = [score_candidate([_result(spec, np.full(100, 0.001))]),
            score_candidate([_result(spec, np.full(100, 0.001)),
                             _result(spec, error, "0.250 s: the ball left the plate")])]
    assert rows[1]["held"] == 1 and not rows[1]["held_all"]
    assert rows[1]["max_excursion_mm"] == pytest.approx(10.0)
    assert "left the plate" in rows[1]["failure"]
    rows[0].update(kp=1.0, ki=0.0, ki_per_s=0.0, kd=0.5)
    rows[1].update(kp=2.0, ki=0.0, ki_per_s=0.0, kd=0.5)
    assert best(rows) is rows[0] and best(rows[1:]) is None
    assert "**best**" in format_table(rows).splitlines()[2]


def _double_integrator(params, specs, workers=1, progress=None):
    """A plant whose answer is known: x'' = 5/7 g (u + d) per axis, d = (0.1, -0.1) rad,
    under eq. 17's linear law with the candidate's gains on the exact state (no limits),
    10 s, the ball lost beyond 105 mm."""
    sign = np.array([1.0, -1.0])
    g = 5.0 / 7.0 * 9.81 * sign
    out = []
    for spec in specs:
        pid = spec.control.pid
        x, v, total = np.zeros(2), np.zeros(2), np.zeros(2)
        errors, failure = [], ""
        for k in range(2000):
            total += x
            u = -sign * (pid.kp * x + pid.ki * total + pid.kd * v)
            v = v + TS * g * (u + np.array([0.1, -0.1]))
            x = x + TS * v
            if np.any(np.abs(x) > 0.105):
                failure = f"{k * TS:.3f} s: the ball left the plate"
                break
            errors.append(np.linalg.norm(x))
        e = np.full(2000, np.nan)
        e[:len(errors)] = errors
        out.append(_result(spec, e, failure))
        if progress:
            progress(1)
    return out


def test_the_search_finds_the_known_answer_on_a_double_integrator():
    """The closed loop s^3 + g' kd s^2 + g' kp s + g' ki / Ts is stable iff (Routh) kd > 0
    and g' kd kp > ki / Ts: with ki / Ts = 2 it is for kp = 2 and 4 with kd = 1, not with
    kd = 0 nor with kp = 0.1; of the stable ones the stiffer loop has the smaller error."""
    settings = SearchSettings(kp=(0.1, 2.0, 4.0), ki=(0.01,), kd=(0.0, 1.0), seeds=3,
                              check_seeds=2)
    result = run_search(None, settings, runner=_double_integrator)
    rows = {(r["kp"], r["kd"]): r for r in result.rows}
    assert not rows[(0.1, 1.0)]["held_all"]
    assert not any(rows[(kp, 0.0)]["held_all"] for kp in (0.1, 2.0, 4.0))
    assert rows[(2.0, 1.0)]["held_all"] and rows[(2.0, 1.0)]["runs"] == 4
    assert rows[(0.1, 0.0)]["runs"] == 2              # pruned after the first stage
    top = result.best()
    assert (top["kp"], top["kd"]) == (4.0, 1.0)
    assert top["confirmed"] is True and top["check_held"] == "2/2"
    assert rows[(2.0, 1.0)]["confirmed"] is None                # not needed


def test_the_check_refutes_a_candidate_that_owes_its_place_to_its_seeds():
    """The stiffer loop loses the ball on every seed beyond the search's three: the check
    refutes it and confirms the next."""
    def runner(params, specs, workers=1, progress=None):
        out = _double_integrator(params, specs, workers, progress)
        for r in out:
            if r.spec.control.pid.kp == 4.0 and r.spec.seed >= 3:
                r.failure = "1.000 s: the ball left the plate"
        return out

    settings = SearchSettings(kp=(2.0, 4.0), ki=(0.01,), kd=(1.0,), seeds=3, check_seeds=2)
    result = run_search(None, settings, runner=runner)
    first, second = result.rows
    assert second["confirmed"] is False and second["check_held"] == "0/2"
    assert first["confirmed"] is True and result.best() is first
    assert "check" in format_table(result.rows)


def test_outputs_and_bad_grids(tmp_path):
    settings = SearchSettings(kp=(2.0, 4.0), ki=(0.02, 0.04), kd=(1.0,), seeds=1,
                              check_seeds=1)
    result = run_search(None, settings, runner=_double_integrator)
    paths = write_outputs(result, tmp_path)
    assert paths["plot"].stat().st_size > 1000
    lines = paths["csv"].read_text().splitlines()
    assert len(lines) == 5 and lines[0].startswith("kp,ki,ki_per_s,kd")
    assert "**best**" in paths["table"].read_text()
    back = read_csv(paths["csv"], settings)
    assert [(r["kp"], r["ki"], r["held"], r["confirmed"]) for r in back.rows] == [
        (r["kp"], r["ki"], r["held"], r["confirmed"]) for r in result.rows]
    assert back.best()["kp"] == result.best()["kp"]
    with pytest.raises(InputError):
        SearchSettings(kp=())
    with pytest.raises(InputError):
        SearchSettings(kd=(-1.0,))
    with pytest.raises(InputError):
        SearchSettings(seeds=0)


def test_loop_margins_of_a_pd_on_eq_16():
    """Without the servo's lag and delay and the plate's height a PD on x'' = g' u crosses
    over where g' |kp + j w kd| = w^2, with the PD's phase lead as its margin."""
    params = load_params()
    pd = PIDSettings(kp=1.0, ki=0.0, kd=0.5)
    fast = replace(params, servo_model=replace(params.servo_model, natural_frequency=2000.0,
                                               transport_delay=0.0))
    m = loop_margins(pd, fast, extra_delay=0.0, plate_height=False)
    g = 5.0 / 7.0 * 9.81
    w = m["crossover_rad_s"]
    assert g * abs(1.0 + 0.5j * w) == pytest.approx(w ** 2, rel=0.01)
    assert m["phase_margin_deg"] == pytest.approx(math.degrees(math.atan(0.5 * w)), abs=1.0)
    assert m["delay_phase_deg"] == 0.0


def test_the_plate_height_keeps_the_printed_gains_loop_above_1_up_to_nyquist():
    """The printed P = 15.2, I = 1, D = 4.2 have a margin on eq. 16 but, with the ball
    centre above the plate's axis, |L| > 1 at the Nyquist frequency; the filtered gains of
    the search cross over below 15 rad/s with a margin."""
    params = load_params()
    assert rolling_height(params) == pytest.approx(0.015 + 0.020 * 1.4)
    printed = PIDSettings(kp=15.2, ki=1.0, kd=4.2)
    on_eq16 = loop_margins(printed, params, plate_height=False)
    assert on_eq16["phase_margin_deg"] > 40
    full = loop_margins(printed, params)
    assert full["gain_at_nyquist"] > 2 and math.isnan(full["crossover_rad_s"])
    ours = loop_margins(PIDSettings(kp=2.0, ki=0.02, kd=1.0, derivative_filter=0.05), params)
    assert ours["crossover_rad_s"] < 15 and ours["phase_margin_deg"] > 30


@pytest.mark.slow
def test_quick_search_finds_gains_that_hold_the_ball_in_a_vb1_run(tmp_path):
    """``stewart study pid-search --quick`` on the full model; its best gains then hold the
    ball through a full-length V-B1 run on a seed the search did not see."""
    from stewart.cli import main

    assert main(["study", "pid-search", "--quick", "--out", str(tmp_path),
                 "--no-progress"]) == 0
    rows = (tmp_path / "pid_search.csv").read_text().splitlines()
    header = rows[0].split(",")
    found = [dict(zip(header, r.split(","), strict=True)) for r in rows[1:]]
    table = (tmp_path / "pid_search.md").read_text()
    top = next(r for r, line in zip(found, table.splitlines()[2:], strict=True)
               if "**best**" in line)
    pid = PIDSettings(kp=float(top["kp"]), ki=float(top["ki"]), kd=float(top["kd"]),
                      use_estimated_velocity=True,
                      derivative_filter=float(top["derivative_filter_s"]))
    spec = candidate_specs(pid, [3], square=False)[0]
    result = run_one(load_params(), spec)
    assert result.failure == ""
    assert np.nanmax(np.abs(result.true_state[:, [0, 2]])) < 0.09
