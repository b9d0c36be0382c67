"""Real-time hygiene for the thread that runs a control loop.

Two things that a Python loop at 200 Hz needs besides fast arithmetic, measured in
``stewart bench control``:

* :class:`RealtimePriority`: SCHED_FIFO for the calling thread (Linux, root or
  CAP_SYS_NICE), so that ordinary processes do not preempt a tick. Only for a loop that
  sleeps between ticks: the kernel throttles real-time threads that use more than
  ``sched_rt_runtime_us`` (95 %) of a second, a 50 ms stall once a second for a loop that
  never sleeps.
* :func:`frozen_gc`: one full collection, then :func:`gc.freeze` for the duration. The
  objects alive before the loop (the model, the solvers, the imported modules: about 8 *
  10^4 of them) move to a permanent generation, so a full collection during the loop scans
  only what the loop made. Unfrozen, a full collection of this process took 30 ms here.
"""

from __future__ import annotations

import gc
import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TextIO

from stewart.exceptions import InputError


def check_sleeps(priority: int, sleeps: bool, what: str) -> None:
    """Refuse SCHED_FIFO ``priority`` (> 0) for a loop that never sleeps (``sleeps``).

    Such a thread is throttled by the kernel for 50 ms every second (``what``: the loop,
    named in the error).
    """
    if priority and not sleeps:
        raise InputError(f"{what} with real-time priority {priority}: a SCHED_FIFO thread "
                         "that never sleeps is throttled by the kernel for 50 ms every "
                         "second; choose one")


class RealtimePriority:
    """SCHED_FIFO ``priority`` (1-99) for the calling thread while inside; 0: unchanged.

    Not allowed (no permission, not Linux): a note on ``stream`` and normal scheduling;
    :attr:`active` tells which.
    """

    def __init__(self, priority: int, stream: TextIO | None = None,
                 who: str = "stewart") -> None:
        self.priority, self.stream, self.who = int(priority), stream, who
        self.saved: tuple[int, os.sched_param] | None = None
        self.active = False

    def __enter__(self) -> RealtimePriority:
        if self.priority and hasattr(os, "sched_setscheduler"):
            try:
                self.saved = (os.sched_getscheduler(0), os.sched_getparam(0))
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
                self.active = True
            except OSError as exc:
                if self.stream is not None:
                    print(f"{self.who}: no real-time priority ({exc}); running at normal "
                          "priority", file=self.stream)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.active and self.saved is not None:
            try:
                os.sched_setscheduler(0, self.saved[0], self.saved[1])
            except OSError:
                pass
            self.active = False


@contextmanager
def frozen_gc() -> Iterator[None]:
    """Collect once, then keep everything alive now out of later collections (see above)."""
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()
