"""The scripted form of ``stewart servo``: a script file and the flags, as actions.

A script holds one action per line (``#`` starts a comment, blank lines are skipped)::

    servo 3          # select servo 3 (the lines below act on it)
    angle 5          # go to firmware angle 5 deg, wait until there
    up 4             # four steps up (lifting the tip if the sign is right); down N
    step 0.5         # the step size [deg]; finer / coarser walk the sizes
    sign -1          # the sign (or: flip)
    zero             # the present angle is the arm horizontal (or: zero 4.5, in deg)
    hold 2           # keep the pose for 2 s
    write map.toml   # write the servo map found so far

The flags give the same actions in a fixed order, after the script's:
``--servo N --angle-deg A`` (a move), each ``--sign N=S``, each ``--zero N`` (servo N's
present angle is horizontal) or ``--zero N=DEG``, then ``--write FILE``.
"""

from __future__ import annotations

from pathlib import Path

from stewart.exceptions import InputError, plain
from stewart.hil.servo_setup.steps import ACTIONS, Action

#: Script words that take a count (``up 4``) rather than a value.
_REPEATED = ("up", "down")


def parse_script(text: str, where: str = "script") -> list[Action]:
    """The actions of a script's text (see the module docstring).

    Raises:
        InputError: an unknown word or a bad value, naming the line.
    """
    actions: list[Action] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        words = raw.split("#", 1)[0].split()
        if not words:
            continue
        name, args = words[0].lower(), words[1:]
        at = f"{where} line {number}"
        if name == "servo":
            name = "select"
        if name == "zero" and args:
            name = "zero_deg"
        if name not in ACTIONS or (name == "select" and not args):
            raise InputError(f"{at}: {plain(raw.strip())}: unknown action; allowed servo, "
                             "angle, up, down, step, finer, coarser, sign, flip, zero, hold, "
                             "write, quit")
        if len(args) > 1 or (args and not ACTIONS[name] and name not in _REPEATED
                             and name != "write"):
            raise InputError(f"{at}: {plain(raw.strip())}: too many values")
        try:
            if name in _REPEATED:
                count = int(args[0]) if args else 1
                if not 1 <= count <= 1000:
                    raise InputError(f"{name} {count}: allowed 1 .. 1000 steps")
                actions += [Action(name)] * count
            elif name == "write":
                actions.append(Action("write", args[0] if args else None))
            elif ACTIONS[name]:
                if not args:
                    raise InputError(f"{name}: needs a value")
                value: float = (int(args[0]) if name in ("select", "sign") else float(args[0]))
                actions.append(Action(name, value))
            else:
                actions.append(Action(name))
        except InputError as exc:  # (an InputError is a ValueError: this one first)
            raise InputError(f"{at}: {exc}") from None
        except ValueError:
            raise InputError(f"{at}: {plain(raw.strip())}: {plain(args[0])} is not a "
                             "number") from None
    return actions


def read_script(path: str | Path) -> list[Action]:
    """The actions of the script file ``path``."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise InputError(f"cannot read script {path}: {exc}") from None
    return parse_script(text, f"script {path}")


def _servo_value(option: str, item: str, need_value: bool) -> tuple[int, float | None]:
    """``N=V`` (or ``N`` where the value is optional) -> (servo, value)."""
    servo, sep, value = item.partition("=")
    try:
        n = int(servo)
        v = float(value) if sep else None
    except ValueError:
        raise InputError(f"{option} {plain(item)}: expected SERVO=VALUE, e.g. 3=-1"
                         if need_value else f"{option} {plain(item)}: expected SERVO or "
                         "SERVO=DEG, e.g. 3 or 3=4.5") from None
    if n not in range(1, 7):
        raise InputError(f"{option} {plain(item)}: servo {n}: allowed 1 .. 6")
    if need_value and v is None:
        raise InputError(f"{option} {plain(item)}: expected SERVO=VALUE, e.g. 3=-1")
    return n, v


def flag_actions(servo: int | None, angle_deg: float | None, signs: list[str] | None,
                 zeros: list[str] | None, write: str | None) -> list[Action]:
    """The scripted flags as actions, in the order of the module docstring.

    Raises:
        InputError: ``--angle-deg`` without ``--servo``, a bad ``N=V`` item.
    """
    actions: list[Action] = []
    if angle_deg is not None and servo is None:
        raise InputError("--angle-deg needs --servo N (the servo to move)")
    if servo is not None:
        actions.append(Action("select", servo))
        if angle_deg is not None:
            actions.append(Action("angle", angle_deg))
    for item in signs or []:
        n, v = _servo_value("--sign", item, True)
        if v not in (1.0, -1.0):
            raise InputError(f"--sign {plain(item)}: the sign must be +1 or -1")
        actions.append(Action("sign", int(v), servo=n))  # type: ignore[arg-type]
    for item in zeros or []:
        n, v = _servo_value("--zero", item, False)
        actions.append(Action("zero", servo=n) if v is None
                       else Action("zero_deg", v, servo=n))
    if write is not None:
        actions.append(Action("write", write))
    return actions
