"""A live view fed row by row: the emulator's and the simulator's runs in the browser.

``stewart hil --view`` shows the control loop's own log. A run without such a log
(``stewart emulate``, ``stewart sim``) records into a :class:`LiveFeed` instead: a ring of
the newest rows in shared memory, with only the channels the view draws
(:data:`FEED_CHANNELS`), which the view process (:mod:`stewart.hil.liveview`) reads as it
reads a loop's log. Recording a row is a handful of array copies (a few microseconds); the
run never waits on the view.

:func:`open_live_feed` is what the physics' ``stewart sim`` finds through the
``stewart.live_view`` entry point (:mod:`stewart.cli.live_view`): the physics package may
not import this one.
"""

from __future__ import annotations

import math

from stewart.control.ticklog import TickLog
from stewart.exceptions import InputError, plain
from stewart.hil.liveview import LiveView
from stewart.params import PlatformParams

#: The channels of a feed (a subset of :data:`stewart.control.ticklog.CHANNELS`).
FEED_CHANNELS = {"t": 1, "measurement": 2, "estimate": 4, "reference": 2, "plate_angles": 2,
                 "servo_angles": 6, "tick_time": 1}
#: Rows the ring holds: 20 s at 200 Hz, far more than the view reads between two frames.
RING_ROWS = 4000


class LiveFeed:
    """A ring of rows in shared memory and the live view that shows them.

    Args:
        params: the platform.
        port: HTTP port of the page (0: any free port).
        labels: what the page calls the ``measurement`` (the ball drawn), ``estimate`` and
            ``reference`` channels (None: not drawn) and the ``tick`` plot; see
            :class:`LiveView`.
        title: the page's title.
        rows: the ring's length (at least 1000: the view reads up to 400 rows a frame).

    Attributes:
        url: the page's address.
        log: the ring (row ``i`` at index ``i % rows``; ``log.n`` counts every row).
    """

    def __init__(self, params: PlatformParams, port: int = 0,
                 labels: dict[str, str | None] | None = None,
                 title: str = "stewart live view", rows: int = RING_ROWS) -> None:
        if not (isinstance(rows, int) and rows >= 1000):
            raise InputError(f"rows = {plain(rows)}: allowed an integer >= 1000")
        self.log = TickLog(rows, FEED_CHANNELS, shared=True)
        try:
            self.view = LiveView(params, self.log, port=port, labels=labels, title=title)
        except BaseException:
            self.log.release()
            raise
        self.url = self.view.url

    def record(self, **values: object) -> None:
        """Append a row: a value per channel of :data:`FEED_CHANNELS` (missing ones: NaN)."""
        log = self.log
        n = log.n
        k = n % log.capacity
        for key, column in log.data.items():
            column[k] = values.get(key, math.nan)
        log.n = n + 1  # the row is complete before the count includes it

    def wait_for_page(self, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for a page to open the view; True if one did."""
        return self.view.wait_for_page(timeout)

    def close(self) -> None:
        """End the view (its page says "ended") and free the ring (idempotent)."""
        self.view.close()
        self.log.release()


def open_live_feed(params: PlatformParams, port: int = 0,
                   labels: dict[str, str | None] | None = None,
                   title: str = "stewart live view") -> LiveFeed:
    """A :class:`LiveFeed` (the ``stewart.live_view`` entry point)."""
    return LiveFeed(params, port=port, labels=labels, title=title)
