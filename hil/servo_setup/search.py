"""Finding a servo's sign and zero by eye: the procedure a person follows, as code.

:func:`level_by_eye` drives the same actions as the keys (``up``, ``down``, ``flip``,
``finer``, ``zero``) from an *eye*: a function that says whether the selected arm's tip is
``higher`` or ``lower`` than horizontal, or ``level`` (:func:`stewart.hil.emulator.truth.look`
on the emulator's true crank angle in the tests; a person at the platform otherwise):

1. Step toward level (``down`` while the tip is higher, ``up`` while lower) by a coarse
   step until the eye's answer changes. If the arm only moves away for ``travel``, the
   sign is wrong: ``flip`` and go on (the same key now turns the other way).
2. At each crossing of the horizontal, take the next finer step and step back; when the
   finest step crosses it (or the eye says level), the arm is within that step of
   horizontal: ``zero``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from stewart.exceptions import InputError
from stewart.hil.emulator.truth import HIGHER, LEVEL, LOWER
from stewart.hil.servo_setup.runner import SetupRun
from stewart.hil.servo_setup.steps import STEPS_DEG, Action

#: Most moves :func:`level_by_eye` makes for one servo.
MAX_MOVES = 500

#: An eye: servo 1-6 -> ``"higher"``, ``"lower"`` or ``"level"`` (the arm tip to horizontal).
Eye = Callable[[int], str]


def level_by_eye(run: SetupRun, servo: int, eye: Eye, travel_deg: float = 6.0,
                 coarse_deg: float = 1.0) -> dict:
    """Find servo ``servo``'s sign and zero with ``eye`` (see the module docstring).

    Args:
        run: a started :class:`~stewart.hil.servo_setup.runner.SetupRun`.
        servo: 1-6.
        eye: what the person sees of that servo's arm.
        travel_deg: how far an arm may move away from level before the sign counts as
            wrong [deg] (firmware angle). With the rods on, one arm alone moves only a
            few degrees before the plate's joints reach their limits (about 8 deg on the
            default platform; the fail-safe holds it there).
        coarse_deg: the first step size [deg].

    Returns:
        ``{"servo", "sign", "zero_deg", "moves", "flipped"}``.

    Raises:
        InputError: no horizontal found within ``travel_deg`` either way.
    """
    act = run.act
    act(Action("select", servo))
    act(Action("step", coarse_deg))
    moves, flipped = 0, False
    seen = eye(servo)
    if seen == LEVEL:  # level already: one step up shows the sign
        act(Action("up"))
        moves += 1
        if eye(servo) == LOWER:
            act(Action("flip"))
            flipped = True
        seen = eye(servo)
    limit = max(1, math.ceil(travel_deg / coarse_deg))
    steps = 0
    while (now := eye(servo)) == seen and seen != LEVEL:
        if steps >= limit:
            if flipped:
                raise InputError(f"servo {servo}: no horizontal within {travel_deg:g} deg "
                                 "either way")
            act(Action("flip"))
            flipped, steps, limit = True, 0, 2 * limit
        act(Action("down" if seen == HIGHER else "up"))
        moves += 1
        steps += 1
    while now != LEVEL:
        finest = math.degrees(run.setup.step) <= STEPS_DEG[0] + 1e-9  # type: ignore[union-attr]
        if finest:
            break  # the finest step crossed the horizontal: within a step of it
        act(Action("finer"))
        before = now
        while (now := eye(servo)) == before:
            act(Action("down" if before == HIGHER else "up"))
            moves += 1
            if moves > MAX_MOVES:
                raise InputError(f"servo {servo}: no level after {MAX_MOVES} moves (does "
                                 "the eye answer consistently?)")
    act(Action("zero"))
    setup = run.setup
    i = servo - 1
    return {"servo": servo, "sign": setup.signs[i],  # type: ignore[union-attr]
            "zero_deg": math.degrees(setup.zero(i)), "moves": moves,  # type: ignore[union-attr]
            "flipped": flipped}
