"""The live view of a physics command (``stewart sim --view``), from the package that has one.

The live view in the browser (a separate process serving meshcat's scene and live plots)
belongs to the hardware package, which this package may not import. That package offers
it through the ``stewart.live_view`` entry point (``pyproject.toml``), as every package
offers its commands through ``stewart.commands``: :func:`open_live_view` asks the installed
metadata for it. What it returns records rows and shows them:

- ``record(**row)``: one row, channels ``t`` [s], ``measurement`` (the ball drawn, plate
  frame [m], (2,)), ``estimate`` ((4,), x, vx, y, vy), ``reference`` ((2,)),
  ``plate_angles`` ((2,) [rad]), ``servo_angles`` ((6,) [rad]), ``tick_time`` [s];
  missing channels are not drawn;
- ``url``, ``wait_for_page(timeout) -> bool`` and ``close()``.
"""

from __future__ import annotations

from importlib import import_module
from importlib.metadata import entry_points
from typing import Any

from stewart.exceptions import InputError

#: The provider when the package metadata is missing (a source tree on ``PYTHONPATH``, or
#: an installation from before the entry point existed). Same content as the entry point.
_FALLBACK_PROVIDER = "stewart.hil.live_feed:open_live_feed"


def open_live_view(params: Any, port: int = 0, labels: dict[str, str | None] | None = None,
                   title: str = "stewart live view") -> Any:
    """A live view of ``params``'s platform on HTTP ``port`` (0: any free port).

    Args:
        params: the platform (:class:`stewart.params.PlatformParams`).
        port: HTTP port of the page.
        labels: what the page calls the ``measurement``, ``estimate`` and ``reference``
            channels (None for a channel the run does not record) and ``tick``, the title
            of the plot of ``tick_time``.
        title: the page's title.

    Raises:
        InputError: a bad port, or no package offers a live view.
    """
    if not (isinstance(port, int) and 0 <= port <= 65535):
        raise InputError(f"--view = {port!r}: allowed an HTTP port 0 (any) .. 65535")
    found = list(entry_points(group="stewart.live_view"))
    specs = [ep.value for ep in found] or [_FALLBACK_PROVIDER]
    for spec in specs:
        module, _, attr = spec.partition(":")
        try:
            provider = getattr(import_module(module), attr)
        except (ModuleNotFoundError, AttributeError):
            continue
        return provider(params, port=port, labels=labels, title=title)
    raise InputError("--view: no installed package offers a live view (stewart.hil does)")
