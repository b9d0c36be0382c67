"""The main job and the full studies, end to end (marked slow: `pytest -m slow`, run by the
second job of .ci/run; about 2 minutes)."""

import json

import pytest

from stewart.cli import main

pytestmark = pytest.mark.slow


def test_full_validate_writes_the_report_and_passes_its_verdicts(tmp_path, capsys):
    out = tmp_path / "validate"
    assert main(["validate", "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert all(summary["verdicts"].values())
    assert summary["ik_validation"]["corrected_on_reachable_poses"]["max_error_rad"] < 1e-9
    for name in ("index.html", "view.html", "platform_home.png", "ik_errors_box_grid.png",
                 "workspace_tilt_reasons.png"):
        assert (out / name).stat().st_size > 1000


def test_full_mismatch_study(tmp_path, capsys):
    out = tmp_path / "mismatch"
    assert main(["study", "mismatch", "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["envelope"]["non_empty"]
    assert summary["exact_model_agrees"]
