from stewart.bench import format_table, run_kinematics_benchmark


def test_benchmark_reports_percentiles_without_asserting_times(params):
    figures = run_kinematics_benchmark(params, samples=30)
    for case in ("fk_cold", "fk_warm", "ik_cold", "ik_warm", "analytic_ik_single"):
        f = figures[case]
        assert 0 < f["median_us"] <= f["p99_us"] <= f["max_us"]
    assert figures["accuracy"]["all_found"]
    assert figures["accuracy"]["fk_warm_max_pose_error"] < 1e-9
    assert "median [us]" in format_table(figures)
