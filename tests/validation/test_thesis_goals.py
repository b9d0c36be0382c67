"""The platform controllers in ``stewart study thesis``: their runs, the goals table, the variants.

Truth: the goals table on hand-made analysis rows (one goal met, one missed, one not run);
the platform controllers in short closed loops on the reduced plant (the pivot model: it
must track the square and stabilise faster than the eq. 21 MPC with the thesis's weights,
and its offset-free variant must find the offset) and one on the full plant.
"""

from __future__ import annotations

import numpy as np
import pytest

from stewart.control.models.servo_lag import NO_LAG
from stewart.control.settings_file import DEFAULT_SETTINGS
from stewart.exceptions import InputError
from stewart.validation.thesis.analysis import analyse, goals_table, variant_table
from stewart.validation.thesis.report import format_goals, goals_markdown
from stewart.validation.thesis.study import (
    MODEL_VARIANTS,
    THESIS_OFFSET,
    StudySettings,
    experiment_specs,
    model_variant,
    run_one,
)


def _rows(plant="full"):
    return {
        "square": [{"plant": plant, "controller": "mpc-preview", "max |e| mm": 9.4,
                    "mean |e| mm": 5.8, "note": ""},
                   {"plant": plant, "controller": "pmpc-preview", "max |e| mm": 1.9,
                    "mean |e| mm": 0.9, "note": ""}],
        "disturbance": [{"plant": plant, "controller": "ampc", "back within 1 mm s": 1.2,
                         "note": ""},
                        {"plant": plant, "controller": "pmpc", "back within 1 mm s": 1.1,
                         "note": ""}],
        "stabilisation": [{"plant": plant, "controller": "ampc", "RT s": 0.56, "ST s": 1.34,
                           "note": ""},
                          {"plant": plant, "controller": "pmpc", "RT s": np.nan,
                           "ST s": np.nan, "note": "the ball left the plate"}],
        "offset_free": [{"plant": plant, "controller": "pid", "runs": 8, "failed runs": 3}],
        "offset_free_square": [{"plant": plant, "controller": "pid",
                                "note": "1.200 s: the ball left the plate"}],
    }


def test_goals_table_marks_met_missed_and_not_run_goals():
    goals = goals_table(_rows())
    assert list(goals) == ["full"]
    by = {(g["experiment"], g["new"].split(":")[0]): g for g in goals["full"]}
    square = by[("square", "pmpc-preview")]
    assert square["met"] == "yes"
    assert square["today"] == "mpc-preview: 9.40 / 5.80 mm"
    assert square["new"] == "pmpc-preview: 1.90 / 0.90 mm"
    assert by[("disturbance", "pmpc")]["met"] == "no"            # 1.1 s > 0.8 s
    assert by[("stabilisation", "pmpc")]["met"] == "no"          # NaN misses
    pid = by[("pid_v_b", "pid")]
    assert pid["met"] == "no" and pid["new"] == "pid: 4 of 9"
    assert ("obstacle", "obstacle-mpc") not in by                # experiment not run
    text = format_goals(goals)
    assert "pmpc-preview: 1.90 / 0.90 mm | <= 2 / <= 1 mm | yes" in text
    assert "| square | max / mean error |" in goals_markdown(goals, [])


def test_a_missing_new_controller_is_not_run():
    rows = _rows("reduced")
    rows["square"] = rows["square"][:1]
    square = [g for g in goals_table(rows)["reduced"] if g["experiment"] == "square"]
    assert [g["met"] for g in square] == ["not run"]


def test_model_variants_keep_one_option_each():
    m = DEFAULT_SETTINGS.platform_model
    assert model_variant("all", m) == m
    lag = model_variant("lag", m)
    assert lag.lag == m.lag and lag.transport_height == 0 and lag.compliance == 0
    pivot = model_variant("pivot", m)
    assert pivot.lag == NO_LAG and pivot.transport_height == m.transport_height
    assert model_variant("compliance", m).compliance == m.compliance
    assert model_variant("eq21", m).label() == "eq21"
    with pytest.raises(InputError, match="model variant"):
        model_variant("servo", m)


def test_the_platform_runs_sit_beside_today_s_and_the_variants_on_the_full_plant():
    specs = experiment_specs(StudySettings(experiments=("square", "offset_free"), seeds=2,
                                           quick=True))
    labels = [(s.plant, s.label, s.seed, s.variant, s.observer) for s in specs]
    assert ("reduced", "pmpc-preview", 0, "pivot", "truth") in labels
    assert ("full", "pmpc-preview", 0, "all", "pkf") in labels
    assert ("full", "pmpc-of-vi-c1", 1, "all", "pkf-vi-c1") in labels
    variants = {v for p, label, seed, v, _ in labels if "@" in label}
    assert variants == set(MODEL_VARIANTS) - {"all"}
    assert all(p == "full" and seed == 0 for p, label, seed, _, _ in labels if "@" in label)
    assert ("full", "pmpc-of-vi-c1@lag", 0, "lag", "pkf-vi-c1") in labels   # V-B: scheduled
    none = experiment_specs(StudySettings(experiments=("square",), quick=True, variants=False))
    assert not [s for s in none if "@" in s.label]


def _run(params, experiment, label, plant="reduced"):
    spec = next(s for s in experiment_specs(StudySettings(
        experiments=(experiment,), plants=(plant,), seeds=1, quick=True))
        if s.label == label)
    return run_one(params, spec)


@pytest.mark.parametrize("experiment, today, new, key, ratio, limit", [
    ("square", "mpc-preview", "pmpc-preview", "mean |e| mm", 0.6, ("max |e| mm", 2.0)),
    ("stabilisation", "ampc", "pmpc", "RT s", 0.8, ("PO %", 5.0)),
])
def test_platform_mpc_beats_the_thesis_weights_on_the_reduced_plant(
        params, experiment, today, new, key, ratio, limit):
    """The square tracked closer, the ball stabilised faster (with little overshoot)."""
    tables = analyse([_run(params, experiment, today), _run(params, experiment, new)])
    rows = {r["controller"]: r for r in tables[experiment]}
    assert rows[new][key] < ratio * rows[today][key]
    assert rows[new][limit[0]] < limit[1]


def test_platform_offset_free_mpc_finds_the_offset_on_its_filter(params):
    r = _run(params, "offset_free", "pmpc-of-vi-c1")
    assert not r.failure
    np.testing.assert_allclose(r.log["disturbance"][-200:].mean(axis=0), THESIS_OFFSET,
                               atol=0.02)
    row = analyse([r])["offset_free"][0]
    assert row["d found s"] < 2.0 and row["final rms |e| mm"] < 3.0


def test_platform_mpc_on_the_full_plant_and_the_variant_table(params):
    runs = [_run(params, "square", label, "full")
            for label in ("mpc-preview", "pmpc-preview", "pmpc-preview@eq21")]
    assert not any(r.failure for r in runs)
    rows = {r["controller"]: r for r in analyse(runs)["square"]}
    assert "pmpc-preview@eq21" not in rows                       # the variants apart
    assert rows["pmpc-preview"]["mean |e| mm"] < 0.5 * rows["mpc-preview"]["mean |e| mm"]
    table = variant_table(runs)
    assert [(r["variant"], r["controller"]) for r in table] == [
        ("today", "mpc-preview"), ("all", "pmpc-preview"), ("eq21", "pmpc-preview@eq21")]
    assert all(r["controller tick median us"] > 0 for r in table)
