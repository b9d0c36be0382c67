"""stewart.control.realtime (SCHED_FIFO, frozen GC), the small SPD solve and the host steal
counter."""

from __future__ import annotations

import gc
import os
import sys

import numpy as np
import pytest

from stewart.control.observers.support import spd_solve
from stewart.control.realtime import RealtimePriority, frozen_gc


def test_frozen_gc_freezes_inside_and_unfreezes_after():
    with frozen_gc():
        assert gc.get_freeze_count() > 1000      # the process's objects, set aside
        gc.collect()                              # still works, on what the loop made
    assert gc.get_freeze_count() == 0


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="Linux only")
def test_realtime_priority_is_restored_or_reported(capsys):
    before = os.sched_getscheduler(0)
    with RealtimePriority(0) as rt:
        assert not rt.active and os.sched_getscheduler(0) == before
    with RealtimePriority(1, sys.stderr, "test") as rt:
        if rt.active:
            assert os.sched_getscheduler(0) == os.SCHED_FIFO
        else:
            assert "no real-time priority" in capsys.readouterr().err
    assert os.sched_getscheduler(0) == before


def test_spd_solve_matches_numpy_and_refuses_an_indefinite_matrix():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(6, 6))
    spd = a @ a.T + 6 * np.eye(6)
    b = rng.normal(size=(6, 3))
    np.testing.assert_allclose(spd_solve(spd, b), np.linalg.solve(spd, b), rtol=1e-12)
    np.testing.assert_allclose(spd_solve(spd, b[:, 0]), np.linalg.solve(spd, b[:, 0]),
                               rtol=1e-12)
    with pytest.raises(np.linalg.LinAlgError, match="positive definite"):
        spd_solve(np.diag([1.0, -1.0]), np.ones(2))


def test_host_steal_counter_reads_proc_stat():
    from stewart.validation.bench_control import host_steal_seconds

    value = host_steal_seconds()
    if os.path.exists("/proc/stat"):
        assert value is not None and value >= 0.0
        assert host_steal_seconds() >= value       # a counter
    else:
        assert value is None
