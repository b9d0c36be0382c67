"""The servo set-up's step logic: one servo at a time, its sign, its zero, the map file.

:class:`ServoSetup` holds what the set-up has found so far and the firmware angles it
commands; it does no I/O. Every way of driving the set-up goes through
:meth:`ServoSetup.apply` with an :class:`Action`: the keys of the interactive form
(:data:`KEYS`), the lines of a script and the flags of the scripted form
(:mod:`stewart.hil.servo_setup.script`), and the "eye" search of
:mod:`stewart.hil.servo_setup.search`.

Angles: the set-up works in the firmware's own angles (the servo map's
``firmware = zero + sign * scale * (crank - offset)``, :mod:`stewart.hil.servo_map`), in
radians inside. ``up`` and ``down`` step the selected servo by the step size in the
direction that lifts (lowers) the arm tip *if the sign is right*: when ``up`` lowers the
tip, the sign is wrong (``flip``). ``zero`` takes the selected servo's firmware angle as
the one at which its arm is horizontal; with a platform ``servo_zero_offsets`` the map's
``zero_deg`` is that angle plus ``sign * scale * offset`` (so that ``crank = 0`` maps to
it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from stewart.exceptions import InputError, plain
from stewart.hil.servo_map import ServoMap, load_servo_map

#: The step sizes ``finer`` and ``coarser`` walk through [deg].
STEPS_DEG = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0)
#: The step size at the start [deg].
DEFAULT_STEP_DEG = 1.0

#: Action names and how many arguments each takes (see :class:`Action`).
ACTIONS = {"select": 1, "up": 0, "down": 0, "finer": 0, "coarser": 0, "step": 1,
           "flip": 0, "sign": 1, "zero": 0, "zero_deg": 1, "angle": 1, "hold": 1,
           "write": 1, "quit": 0}


@dataclass(frozen=True)
class Action:
    """One step of the set-up.

    Attributes:
        name: one of :data:`ACTIONS`: ``select`` (servo 1-6), ``up`` / ``down`` (one step),
            ``finer`` / ``coarser`` (the next step size of :data:`STEPS_DEG`), ``step``
            (a step size [deg]), ``flip`` (the sign), ``sign`` (+1 / -1), ``zero`` (the
            present angle is horizontal), ``zero_deg`` (the firmware angle [deg] at which
            the arm is horizontal), ``angle`` (go to a firmware angle [deg]), ``hold``
            (keep the pose for seconds), ``write`` (the map file: a path, or None for
            :attr:`ServoSetup.write_path`), ``quit``.
        value: the argument (a number, or a path for ``write``); None without one.
        servo: the servo 1-6 it acts on (None: the selected one).
    """

    name: str
    value: float | str | None = None
    servo: int | None = None

    def __post_init__(self) -> None:
        if self.name not in ACTIONS:
            raise InputError(f"action {plain(self.name)}: allowed {', '.join(ACTIONS)}")
        if (self.value is not None) != bool(ACTIONS[self.name]) and self.name != "write":
            raise InputError(f"action {self.name}: takes {ACTIONS[self.name]} argument(s)")
        if self.servo is not None and self.servo not in range(1, 7):
            raise InputError(f"servo {plain(self.servo)}: allowed 1 .. 6")
        if self.name == "select" and self.value not in range(1, 7):
            raise InputError(f"servo {plain(self.value)}: allowed 1 .. 6")
        if self.name == "sign" and self.value not in (1, -1):
            raise InputError(f"sign {plain(self.value)}: allowed +1 or -1")
        if self.name in ("step", "zero_deg", "angle", "hold") and not (
                isinstance(self.value, (int, float)) and math.isfinite(self.value)):
            raise InputError(f"action {self.name} {plain(self.value)}: needs a finite number")
        if self.name == "step" and not STEPS_DEG[0] <= float(self.value) <= STEPS_DEG[-1]:
            raise InputError(f"step {plain(self.value)} deg: allowed [{STEPS_DEG[0]:g}, "
                             f"{STEPS_DEG[-1]:g}] deg")
        if self.name == "hold" and not 0.0 <= float(self.value) <= 3600.0:
            raise InputError(f"hold {plain(self.value)} s: allowed [0, 3600] s")


#: The interactive form's keys and their actions (arrows arrive as escape sequences).
KEYS = {"\x1b[A": Action("up"), "\x1bOA": Action("up"), "+": Action("up"), "=": Action("up"),
        "\x1b[B": Action("down"), "\x1bOB": Action("down"), "-": Action("down"),
        "[": Action("finer"), "]": Action("coarser"), "s": Action("flip"),
        "z": Action("zero"), "w": Action("write"), "q": Action("quit"),
        **{str(n): Action("select", n) for n in range(1, 7)}}


class ServoSetup:
    """What the set-up found and what it commands (see the module docstring).

    Args:
        base: the map to start from (signs, zeros, scales and the firmware limits).
        offsets: the platform's ``servo_zero_offsets`` [rad], (6,).
        firmware: the firmware angles commanded at the start [rad], (6,).

    Attributes:
        target: the firmware angles asked for [rad], (6,).
        signs: the signs found so far (the base map's until changed).
        horizontal: per servo the firmware angle with the arm horizontal [rad], (6,).
        zeroed: per servo, whether its zero was taken (or set) in this set-up.
        selected: the servo acted on, 0-5.
        step: the step size [rad].
        low, high: the firmware angles the target is kept within [rad], (6,) each.
        write_path: where ``write`` writes when no path is given (the ``w`` key).
    """

    def __init__(self, base: ServoMap, offsets: np.ndarray, firmware: np.ndarray) -> None:
        self.base = base
        self.offsets = np.asarray(offsets, float)
        self.target = np.array(firmware, float)
        self.signs = [c.sign for c in base.channels]
        self.horizontal = np.array([c.zero - c.sign * c.scale * o
                                    for c, o in zip(base.channels, self.offsets, strict=True)])
        self.zeroed = [False] * 6
        self.selected = 0
        self.step = math.radians(DEFAULT_STEP_DEG)
        self.low = np.array([c.fw_min for c in base.channels])
        self.high = np.array([c.fw_max for c in base.channels])
        self.write_path: Path | None = None
        self.written: list[Path] = []

    # -- the map ----------------------------------------------------------------------------
    def zero(self, i: int) -> float:
        """Servo ``i``'s (0-5) map zero [rad]: its horizontal angle plus the offset term."""
        c = self.base.channels[i]
        return float(self.horizontal[i] + self.signs[i] * c.scale * self.offsets[i])

    def servo_map(self) -> ServoMap:
        """The map with the signs and zeros found so far."""
        channels = tuple(replace(c, sign=self.signs[i], zero=self.zero(i))
                         for i, c in enumerate(self.base.channels))
        return ServoMap(channels, name="stewart servo")

    # -- the actions ------------------------------------------------------------------------
    def apply(self, action: Action) -> str:
        """Apply ``action``; returns a line that says what it did."""
        name, v = action.name, action.value
        i = self.selected if action.servo is None else action.servo - 1
        label = f"servo {i + 1}"
        if name == "select":
            self.selected = int(v) - 1  # type: ignore[arg-type]
            return f"servo {self.selected + 1} selected"
        if name in ("up", "down"):
            direction = 1.0 if name == "up" else -1.0
            self._move(i, self.target[i] + direction * self.signs[i] * self.step)
            return f"{label} {name}: {self.angle_deg(i):+.2f} deg"
        if name in ("finer", "coarser", "step"):
            now = math.degrees(self.step)
            if name == "step":
                new = float(v)  # type: ignore[arg-type]
            elif name == "finer":
                new = max([s for s in STEPS_DEG if s < now - 1e-9], default=STEPS_DEG[0])
            else:
                new = min([s for s in STEPS_DEG if s > now + 1e-9], default=STEPS_DEG[-1])
            self.step = math.radians(new)
            return f"step {new:g} deg"
        if name in ("flip", "sign"):
            self.signs[i] = -self.signs[i] if name == "flip" else int(v)  # type: ignore[arg-type]
            return f"{label} sign {self.signs[i]:+d}"
        if name == "zero":
            self.horizontal[i] = self.target[i]
            self.zeroed[i] = True
            return f"{label} zero {math.degrees(self.zero(i)):+.2f} deg (arm horizontal)"
        if name == "zero_deg":
            c = self.base.channels[i]
            zero = math.radians(float(v))  # type: ignore[arg-type]
            self.horizontal[i] = zero - self.signs[i] * c.scale * self.offsets[i]
            self.zeroed[i] = True
            return f"{label} zero {float(v):+.2f} deg"  # type: ignore[arg-type]
        if name == "angle":
            fw = math.radians(float(v))  # type: ignore[arg-type]
            if not self.low[i] <= fw <= self.high[i]:
                raise InputError(f"{label}: angle {float(v):g} deg outside its limits "  # type: ignore[arg-type]
                                 f"[{math.degrees(self.low[i]):.2f}, "
                                 f"{math.degrees(self.high[i]):.2f}] deg (firmware angle)")
            self._move(i, fw)
            return f"{label} to {self.angle_deg(i):+.2f} deg"
        if name == "write":
            path = Path(str(v)) if v is not None else self.write_path
            if path is None:
                raise InputError("write: no file given")
            written = write_servo_map(self.servo_map(), path)
            self.written.append(written)
            return f"servo map written: {written}"
        return name  # hold and quit: the run acts on them

    def _move(self, i: int, firmware: float) -> None:
        self.target[i] = float(np.clip(firmware, self.low[i], self.high[i]))

    def angle_deg(self, i: int) -> float:
        """Servo ``i``'s (0-5) target firmware angle [deg]."""
        return math.degrees(self.target[i])

    def table(self) -> list[dict]:
        """Per servo: ``servo``, ``sign``, ``zero_deg``, ``zeroed`` (JSON-ready)."""
        return [{"servo": i + 1, "sign": self.signs[i],
                 "zero_deg": round(math.degrees(self.zero(i)), 4), "zeroed": self.zeroed[i]}
                for i in range(6)]


def servo_map_text(servo_map: ServoMap, comment: str = "") -> str:
    """The TOML text of ``servo_map`` in the format :func:`load_servo_map` reads."""
    lines = [f"# {line}" if line else "#" for line in comment.splitlines()]
    lines += ["# firmware angle = zero_deg + sign * scale * (crank angle - servo zero offset)",
              "", "[meta]", f'name = "{servo_map.name}"']
    for c in servo_map.channels:
        lines += ["", "[[servo]]", f"sign = {c.sign}",
                  f"zero_deg = {round(math.degrees(c.zero), 4)!r}",
                  f"scale = {c.scale!r}", f"min_deg = {round(math.degrees(c.fw_min), 6)!r}",
                  f"max_deg = {round(math.degrees(c.fw_max), 6)!r}"]
    return "\n".join(lines) + "\n"


def write_servo_map(servo_map: ServoMap, path: str | Path) -> Path:
    """Write ``servo_map`` to ``path`` (TOML) and read it back; returns the path.

    Raises:
        InputError: the file cannot be written, or does not read back as written.
    """
    path = Path(path)
    text = servo_map_text(servo_map, "Servo signs and zeros found by `stewart servo` "
                                     "(docs/servo_setup.md).")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    except OSError as exc:
        raise InputError(f"cannot write servo map {path}: {exc}") from None
    back = load_servo_map(path)
    if [c.sign for c in back.channels] != [c.sign for c in servo_map.channels]:
        raise InputError(f"servo map {path} does not read back as written")
    return path
