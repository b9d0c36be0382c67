from stewart.bench import format_table, run_kinematics_benchmark


def test_benchmark_reports_percentiles_without_asserting_times(params):
    figures = run_kinematics_benchmark(params, samples=30)
    for case in ("fk_cold", "fk_warm", "ik_cold", "ik_warm", "analytic_ik_single"):
        f = figures[case]
        assert 0 < f["median_us"] <= f["p99_us"] <= f["max_us"]
    assert figures["accuracy"]["all_found"]
    assert figures["accuracy"]["fk_warm_max_pose_error"] < 1e-9
    assert "median [us]" in format_table(figures)


def test_qp_replay_benchmark_solves_the_recorded_qps_on_every_backend(params):
    from stewart.validation.bench_qp import format_table, run_qp_benchmark

    figures = run_qp_benchmark(params, ticks=20, repeats=1)
    assert figures["qps"] == 20 and figures["n"] == 44 and figures["rows"] == 200
    for name in figures["backends"]:
        f = figures[name]
        assert f["failures"] == 0
        assert 0 < f["wall"]["median_us"] <= f["wall"]["max_us"]
        assert f["max_abs_diff"] < 1e-4      # every backend: DAQP's solutions
    assert min(figures[n]["ratio"] for n in figures["backends"]) == 1.0
    assert "ratio" in format_table(figures)


def test_paced_goals_put_the_transients_p99_over_three_floors():
    """Paced with the floor: the jumps' and the obstacle MPC's p99 against 3x the floor's
    p99; back to back or without the floor, no such goal."""
    from stewart.validation.bench_control import PACED_FLOOR_GOALS, goal_verdicts

    def case(p99):
        return {"tick": {"median_us": 1.0, "p99_us": p99, "max_us": 1e9}}

    figures = {"paced": True, "floor": case(200.0), "kf_mpc_jumps": case(599.0),
               "kf_obstacle_mpc": case(601.0)}
    got = {v["case"]: (v["limit_us"], v["met"]) for v in goal_verdicts(figures)
           if v["statistic"] == "p99"}
    assert got == {"kf_mpc_jumps": (600.0, True), "kf_obstacle_mpc": (600.0, False)}
    assert PACED_FLOOR_GOALS["kf_mpc_jumps"] == (("tick", "p99_us", 3.0),)
    for changed in ({"paced": False}, {"floor": None}):
        other = {k: v for k, v in {**figures, **changed}.items() if v is not None}
        assert not [v for v in goal_verdicts(other) if v["statistic"] == "p99"
                    and v["case"] == "kf_mpc_jumps"]


def test_best_of_repeats_is_each_ticks_least_cpu_and_checks_the_runs_are_the_same():
    """The per-tick minimum over runs, and the runs' identity (iterations, commands)."""
    import numpy as np

    from stewart.validation.bench_control import best_of_repeats

    rng = np.random.default_rng(0)
    iterations = rng.integers(0, 50, 200)
    angles = rng.normal(0, 0.1, (200, 2))
    cpu = rng.uniform(1e-5, 1e-4, (3, 200))
    cpu[1, 17] = 5e-3                      # a stall in one run only
    logs = [{"tick_cpu_time": c, "iterations": iterations.copy(),
             "plate_angles": angles.copy()} for c in cpu]
    best, same = best_of_repeats(logs)
    assert same and best.shape == (200,)
    np.testing.assert_array_equal(best, cpu.min(axis=0))
    assert best[17] < 1e-4
    logs[2]["iterations"] = iterations + (np.arange(200) == 40)
    assert not best_of_repeats(logs)[1]


def test_the_back_to_back_worst_tick_goal_judges_the_best_of_repeats(params):
    """A short bench run with repeats: tick_cpu_best is reported and judged, not the wall
    maximum; the same closed loop in every run."""
    from stewart.validation.bench_control import format_table, run_control_benchmark

    figures = run_control_benchmark(params, ticks=150, progress=False, paced=False,
                                    cases=["kf_mpc_jumps"], floor=False, repeats=2)
    entry = figures["kf_mpc_jumps"]
    assert entry["repeats"] == 2 and entry["repeats_identical"]
    assert entry["tick_cpu_best"]["max_us"] <= entry["tick_cpu"]["max_us"] + 1e-9
    judged = [v for v in figures["goals"] if v["case"] == "kf_mpc_jumps"]
    assert [(v["part"], v["statistic"]) for v in judged] == [("tick_cpu_best", "max")]
    assert "tick_cpu_best" in format_table(figures)
