import json

import numpy as np

from stewart.kinematics.analytic import Variant
from stewart.validation.ik_validation import IKValidationSettings, run_ik_validation, write_plots


def test_quick_validation_finds_the_thesis_errors_and_the_fix(params, stewart, tmp_path):
    result = run_ik_validation(params, IKValidationSettings.quick(), stewart)
    summary = result.summary()
    json.dumps(summary)
    reach = summary["corrected_on_reachable_poses"]
    assert reach["agrees_to_1e-9"] and reach["poses"] > 50
    assert result.stat(Variant.CORRECTED).max_error_box < 1e-9
    # The printed formula is wrong by radians where it gives an angle at all, and gives
    # none for most reachable poses (|l|^4 in c_i).
    printed = result.stat(Variant.AS_PRINTED)
    assert printed.missing > 0.5 * result.stat(Variant.CORRECTED).compared
    assert printed.max_error_box > 1.0
    # Branch swap alone: every servo off by more than a radian (the folded-back arm).
    assert result.stat(Variant.LENGTH_FIXED).median_error > 1.0
    assert result.stat(Variant.LENGTH_FIXED).missing == 0
    paths = write_plots(result, tmp_path)
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_pinocchio_side_is_independent_of_eq6(params, stewart):
    """Where eq. 36 has no solution for some leg, Pinocchio does not close that pose."""
    result = run_ik_validation(params, IKValidationSettings.quick(), stewart)
    wide = result.pose_sets[-1]
    no_solution = ~np.all(np.isfinite(wide.analytic["corrected"]), axis=1)
    assert no_solution.any()
    assert not np.any(wide.closed[no_solution])
