"""The control settings file: every tunable number of the observers, controllers and references.

One TOML file with the sections ``[pid]``, ``[kalman]``, ``[mhe]``, ``[mpc]``, ``[obstacle]``,
``[platform_model]``, ``[platform_mpc]`` and ``[reference]`` (docs/settings.md lists every
key with its unit and range).
:func:`load_settings` checks a file against :data:`SCHEMA` before any value is used: an
unknown section or key, a wrong type or a value out of its range is refused with a
:class:`SettingsError` naming the key as the file spells it, the value and what is allowed
(with a close match for a misspelt name). Keys left out keep their defaults, so a file
needs only what it changes. The result is a frozen :class:`ControlSettings` that
:mod:`stewart.control.factory` builds from; :data:`DEFAULT_SETTINGS` is what the factory
uses without a file. :func:`dump_settings` writes a complete, commented file that loads
back to the same settings (``stewart settings --print``).

SI units and radians throughout; a key would carry degrees only if its name ended in
``_deg`` (none does: every angle here is in rad).

The defaults are the library's, except the obstacle MPC's: slack penalties 1e3 and 1e5
instead of :class:`~stewart.control.controllers.obstacle.ObstacleSettings`'s 1e4 and 1e6
(with the larger ones an MPC that brakes at the circle brakes so hard that the ball lifts
off the full model), the reference round the circle (``planner = "detour"``) and the
observer's offset estimate (``offset_free``): with these the thesis study's obstacle
experiment goes round the circle and reaches its set point on the full model
(docs/obstacle.md).
"""

from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from stewart.checks import is_number, range_text, type_name
from stewart.control.controllers.mpc_settings import MPCSettings, q_per_axis
from stewart.control.controllers.obstacle import (
    OBSTACLE_SOLVER,
    PLANNERS,
    SLACKS,
    ObstacleSettings,
)
from stewart.control.controllers.pid import PIDSettings
from stewart.control.models.platform import DEFAULT_TRANSPORT_HEIGHT, PlatformModelSettings
from stewart.control.models.servo_lag import IDENTIFIED_LAG
from stewart.control.observers.kalman_settings import KalmanSettings
from stewart.control.observers.mhe_settings import MHESettings
from stewart.control.references import QuinticMove, Reference, Setpoint, Square
from stewart.exceptions import InputError, plain

#: The QP backends a file may name ("daqp" and "osqp" only where installed).
SOLVERS = ("proxsuite", "daqp", "osqp")
#: The reference kinds of ``[reference].kind``.
REFERENCE_KINDS = ("center", "setpoint", "square", "move")
#: The slack penalties of the obstacle MPC that keep the ball on the full model (module
#: docstring): ``(slack_linear, slack_quadratic)``.
OBSTACLE_SLACK = (1e3, 1e5)


class SettingsError(InputError):
    """A settings file (or a value for it) is invalid.

    Attributes:
        key: ``[section].key`` as the file spells it (``[section]`` for a section).
        value: the value given (None for a missing table).
        allowed: what the key accepts.
    """

    def __init__(self, key: str, value: object, allowed: str, detail: str = "",
                 show_value: bool = True) -> None:
        self.key, self.value, self.allowed = key, value, allowed
        message = key + (f" = {plain(value)}" if show_value else "")
        message += f" is invalid: allowed {allowed}"
        if detail:
            message += f" ({detail})"
        super().__init__(message)


@dataclass(frozen=True)
class ReferenceSettings:
    """The reference the loop follows (:mod:`stewart.control.references`).

    Attributes:
        kind: one of :data:`REFERENCE_KINDS`.
        point: set point / move target ``[x, y]`` [m].
        start: the move's start ``[x, y]`` [m].
        side: the square's side [m]; side_time: its time per side [s].
        move_time: the move's duration [s].
    """

    kind: str = "center"
    point: tuple[float, float] = (0.03, 0.03)
    start: tuple[float, float] = (0.0, 0.0)
    side: float = 0.1
    side_time: float = 1.0
    move_time: float = 1.0

    def build(self) -> Reference:
        """The reference itself."""
        if self.kind == "center":
            return Setpoint((0.0, 0.0))
        if self.kind == "setpoint":
            return Setpoint(self.point)
        if self.kind == "square":
            return Square(side=self.side, side_time=self.side_time)
        if self.kind == "move":
            return QuinticMove(start_point=self.start, end_point=self.point,
                               duration=self.move_time)
        raise InputError(f"reference {self.kind!r}: allowed {list(REFERENCE_KINDS)}")


#: The PID of ``pid``: gains that stabilise the default platform's full model, with the
#: observer's velocity and no integral term (the printed gains oscillate; see
#: :mod:`stewart.control.controllers.pid`).
STABLE_PID = PIDSettings(kp=1.0, ki=0.0, kd=0.5, use_estimated_velocity=True)
#: The obstacle MPC's keep-out circle: radius 0.05 m at the centre, :data:`OBSTACLE_SLACK`,
#: a reference round the circle and the observer's offset estimate (module docstring).
KEEP_OUT = ObstacleSettings(slack_linear=OBSTACLE_SLACK[0], slack_quadratic=OBSTACLE_SLACK[1],
                            planner="detour", offset_free=True)
#: The platform controllers' prediction model (docs/platform_mpc.md): the identified
#: second-order servo lag with its 6 ms delay, the pivot 43 mm below the ball's contact
#: lever, the plate's compliance of 0.07 rad/m (identified by `stewart study servo-lag`,
#: :mod:`stewart.validation.compliance`); linearised at the level plate.
PLATFORM_MODEL = PlatformModelSettings(lag=IDENTIFIED_LAG,
                                       transport_height=DEFAULT_TRANSPORT_HEIGHT,
                                       compliance=0.07)
#: The platform MPCs' state weights, per axis (position, velocity): 100 and 2.5 times the
#: thesis's 5 and 2. With the thesis's weights the loop's time constant is sqrt(2/5) =
#: 0.63 s whatever the model, and the feed-forward, not the model, carries the tracking;
#: a model that knows the platform pays off once the feedback is stiff
#: (docs/platform_mpc.md).
PLATFORM_Q = q_per_axis((500.0, 5.0, 0.0, 500.0, 5.0, 0.0))


@dataclass(frozen=True)
class ControlSettings:
    """Everything a settings file sets (see the module docstring).

    Attributes:
        pid: the ``pid`` controller's gains and limits.
        kalman: the Kalman filters' weights and outlier gate (shared by the MHE).
        mhe: the MHE's window and bounds (its ``kalman`` is :attr:`kalman`).
        mpc: the MPCs' settings (``mpc``, ``offset-free-mpc``, and ``obstacle-mpc``'s base).
        obstacle: the obstacle MPC's keep-out circle and slack penalties.
        obstacle_solver: the obstacle MPC's QP backend.
        platform_model: the prediction model of ``pmpc``, ``pmpc-of`` and the platform
            Kalman filters ``pkf``, ``pkf-vi-c1``.
        platform_q: the platform MPCs' state weights (the rest of their settings are
            :attr:`mpc`'s).
        reference: the reference.
    """

    pid: PIDSettings = STABLE_PID
    kalman: KalmanSettings = field(default_factory=KalmanSettings)
    mhe: MHESettings = field(default_factory=MHESettings)
    mpc: MPCSettings = field(default_factory=MPCSettings)
    obstacle: ObstacleSettings = KEEP_OUT
    obstacle_solver: str = OBSTACLE_SOLVER
    platform_model: PlatformModelSettings = PLATFORM_MODEL
    platform_q: tuple[float, ...] = PLATFORM_Q
    reference: ReferenceSettings = field(default_factory=ReferenceSettings)


DEFAULT_SETTINGS = ControlSettings()


@dataclass(frozen=True)
class Key:
    """One key of the file: its type, unit, range and the field it sets.

    Attributes:
        kind: "number", "int", "bool", "choice" or "vector".
        unit: the unit ("" when none).
        doc: what it is, in a few words.
        low, high, open_low, open_high: the range of a number (of each entry of a vector).
        size: a vector's length.
        choices: the values of a "choice".
        target: ``(attribute of ControlSettings, field)``; the field may be dotted
            (``outliers.factor``).
    """

    kind: str
    unit: str
    doc: str
    target: tuple[str, str]
    low: float = -math.inf
    high: float = math.inf
    open_low: bool = False
    open_high: bool = False
    size: int = 0
    choices: tuple[str, ...] = ()

    def allowed(self) -> str:
        """What the key accepts, as the errors and the docs say it."""
        if self.kind == "bool":
            return "true or false"
        if self.kind == "choice":
            return "one of " + ", ".join(f'"{c}"' for c in self.choices)
        interval = range_text(self.low, self.high, self.open_low, self.unit, self.open_high)
        if self.kind == "int":
            return f"an integer in {interval}"
        if self.kind == "vector":
            return f"a list of {self.size} numbers, each in {interval}"
        return f"a number in {interval}"


def _num(unit: str, doc: str, target: tuple[str, str], low: float, high: float,
         open_low: bool = False, open_high: bool = False) -> Key:
    return Key("number", unit, doc, target, low, high, open_low, open_high)


def _int(doc: str, target: tuple[str, str], low: int, high: int) -> Key:
    return Key("int", "", doc, target, low, high)


def _vec(size: int, unit: str, doc: str, target: tuple[str, str], low: float, high: float,
         open_low: bool = False, open_high: bool = False) -> Key:
    return Key("vector", unit, doc, target, low, high, open_low, open_high, size=size)


def _bool(doc: str, target: tuple[str, str]) -> Key:
    return Key("bool", "", doc, target)


def _choice(doc: str, target: tuple[str, str], choices: tuple[str, ...]) -> Key:
    return Key("choice", "", doc, target, choices=choices)


_INF = math.inf
#: Every section and key a settings file may hold.
SCHEMA: dict[str, dict[str, Key]] = {
    "pid": {
        "kp": _num("rad/m", "proportional gain", ("pid", "kp"), 0, 1e4),
        "ki": _num("rad/m per sample", "integral gain (eq. 17 sums the errors without Ts)",
                   ("pid", "ki"), 0, 1e4),
        "kd": _num("rad s/m", "derivative gain", ("pid", "kd"), 0, 1e4),
        "output_limit": _num("rad", "largest plate angle commanded", ("pid", "output_limit"),
                             0, 1, open_low=True),
        "integrator_limit": _num("rad", "anti-windup: the integral term's largest size, "
                                 "ki sum(e)",
                                 ("pid", "integrator_limit"), 0, 1, open_low=True),
        "use_estimated_velocity": _bool("derivative on the observer's velocity (false: "
                                        "eq. 18's difference quotient)",
                                        ("pid", "use_estimated_velocity")),
        "derivative_filter": _num("s", "time constant of the derivative's low-pass (0: none)",
                                  ("pid", "derivative_filter"), 0, 1),
    },
    "kalman": {
        "measurement_var": _vec(2, "m^2", "R: touch-film noise variance [x_b, y_b]",
                                ("kalman", "measurement_var"), 0, 1, open_low=True),
        "process_var": _vec(4, "m^2, (m/s)^2", "Q: per-step process noise variance "
                            "[x_b, x_b', y_b, y_b']", ("kalman", "process_var"), 0, 1,
                            open_low=True),
        "disturbance_var": _vec(2, "rad^2", "Q_d: per-step random walk of [d_beta, d_alpha]",
                                ("kalman", "disturbance_var"), 0, 1, open_low=True),
        "initial_std": _vec(6, "m, m/s, rad", "prior standard deviation of "
                            "[x_b, x_b', y_b, y_b', d_beta, d_alpha]",
                            ("kalman", "initial_std"), 0, 10, open_low=True),
        "outlier_gate": _bool("reject outlying measurements (VI-A)",
                              ("kalman", "outliers.enabled")),
        "outlier_window": _int("innovations the gate's spread is taken over",
                               ("kalman", "outliers.window"), 2, 1000),
        "outlier_factor": _num("standard deviations", "a measurement this far off is an "
                               "outlier", ("kalman", "outliers.factor"), 0, 100,
                               open_low=True),
        "outlier_min_samples": _int("innovations before the window's spread is used "
                                    "(<= outlier_window)", ("kalman", "outliers.min_samples"),
                                    2, 1000),
        "outlier_max_consecutive": _int("rejections in a row before one is accepted",
                                        ("kalman", "outliers.max_consecutive"), 1, 1000),
    },
    "mhe": {
        "window": _int("L: measurements in the window", ("mhe", "horizon"), 1, 100),
        "state_bounds": _vec(4, "m, m/s", "symmetric bounds on [x_b, x_b', y_b, y_b'] "
                             "(inf: none)", ("mhe", "state_bounds"), 0, _INF, open_low=True),
        "disturbance_bounds": _vec(2, "rad", "symmetric bounds on [d_beta, d_alpha] "
                                   "(inf: none)", ("mhe", "disturbance_bounds"), 0, _INF,
                                   open_low=True),
        "eps_abs": _num("", "ProxSuite's absolute tolerance (scaled variables)",
                        ("mhe", "eps_abs"), 0, 1, open_low=True),
        "max_iter": _int("ProxSuite's iteration limit", ("mhe", "max_iter"), 1, 100000),
    },
    "mpc": {
        "horizon": _int("N: prediction horizon [ticks]", ("mpc", "horizon"), 1, 200),
        "q": _vec(6, "1/m^2, s^2/m^2, 1/rad^2",
                  "Q: state weights [x_b, x_b', y_b, y_b', beta, alpha]", ("mpc", "q"), 0, 1e6),
        "r": _vec(2, "s^2/rad^2", "R: input weights [beta', alpha']", ("mpc", "r"), 0, 1e6,
                  open_low=True),
        "terminal": _choice("P: the terminal weight, the discrete Riccati solution or Q",
                            ("mpc", "terminal"), ("dare", "stage")),
        "state_bound": _vec(6, "m, m/s, rad", "symmetric state bounds (inf: none)",
                            ("mpc", "state_bound"), 0, _INF, open_low=True),
        "input_bound": _vec(2, "rad/s", "symmetric bounds on [beta', alpha']",
                            ("mpc", "input_bound"), 0, 100, open_low=True),
        "state_constraints": _bool("impose state_bound", ("mpc", "state_constraints")),
        "soft_state_bounds": _bool("soften the ball-state bounds with slack variables",
                                   ("mpc", "soft_state_bounds")),
        "slack_linear": _num("per m or m/s", "L1 penalty of a ball-state bound's slack",
                             ("mpc", "slack_linear"), 0, 1e9, open_low=True),
        "slack_quadratic": _num("per m^2 or (m/s)^2", "quadratic penalty of that slack",
                                ("mpc", "slack_quadratic"), 0, 1e9, open_low=True),
        "preview": _bool("plan on the whole reference preview (false: its first sample)",
                         ("mpc", "preview")),
        "reference_velocity": _choice("references of the other states",
                                      ("mpc", "reference_velocity"),
                                      ("feedforward", "finite_difference", "zero")),
        "delay_compensation": _bool("the thesis's VI-A delay handling",
                                    ("mpc", "delay_compensation")),
        "solver": _choice("QP backend of mpc and offset-free-mpc", ("mpc", "solver"),
                          SOLVERS),
        "eps_abs": _num("", "QP accuracy", ("mpc", "eps_abs"), 0, 1, open_low=True),
        "max_iter": _int("QP iteration limit per tick", ("mpc", "max_iter"), 1, 100000),
    },
    "obstacle": {
        "centre": _vec(2, "m", "keep-out circle's centre [x, y]", ("obstacle", "centre"),
                       -0.2, 0.2),
        "radius": _num("m", "keep-out radius", ("obstacle", "radius"), 0, 0.2, open_low=True),
        "slack_linear": _num("per m", "linear penalty of the keep-out slack",
                             ("obstacle", "slack_linear"), 0, 1e9, open_low=True),
        "slack_quadratic": _num("per m^2", "quadratic penalty of the keep-out slack",
                                ("obstacle", "slack_quadratic"), 0, 1e9, open_low=True),
        "slack": _choice("the keep-out slack: one per node, or one over the horizon (its "
                         "largest violation)", ("obstacle", "slack"), SLACKS),
        "iterations": _int("linearise-and-solve passes per tick", ("obstacle", "iterations"),
                           1, 10),
        "planner": _choice("how to meet the circle: brake at its edge, or a reference "
                           "round it", ("obstacle", "planner"), PLANNERS),
        "margin": _num("m", "the detour circle's radius beyond the keep-out radius",
                       ("obstacle", "margin"), 0, 0.1),
        "path_speed": _num("m/s", "the detour's highest speed", ("obstacle", "path_speed"),
                           0, 2, open_low=True),
        "path_acceleration": _num("m/s^2", "the detour's acceleration",
                                  ("obstacle", "path_acceleration"), 0, 5, open_low=True),
        "path_smoothing": _num("s", "moving average over the timed detour",
                               ("obstacle", "path_smoothing"), 0, 1),
        "offset_free": _bool("plan with the observer's offset estimate d",
                             ("obstacle", "offset_free")),
        "solver": _choice("QP backend of obstacle-mpc", ("obstacle_solver", ""), SOLVERS),
    },
    "platform_model": {
        # (delay before lag_order: the keys are applied in this order, and an order-0 lag
        # takes no delay)
        "delay": _num("s", "the servos' transport delay (0 with lag_order = 0)",
                      ("platform_model", "lag.delay"), 0, 0.1),
        "lag_order": _int("the servo lag's order: 0 (the plate follows the command at "
                          "once, eq. 21), 1 or 2", ("platform_model", "lag.order"), 0, 2),
        "time_constant": _num("s", "the first-order lag's time constant",
                              ("platform_model", "lag.time_constant"), 1e-4, 1.0),
        "natural_frequency": _num("rad/s", "the second-order lag's natural frequency",
                                  ("platform_model", "lag.natural_frequency"), 1.0, 1e4),
        "damping_ratio": _num("", "the second-order lag's damping ratio",
                              ("platform_model", "lag.damping_ratio"), 0.01, 10.0),
        "transport_height": _num("m", "h + 2/5 r: the pivot's depth below the ball "
                                 "centre plus the rolling lever (0: eq. 21)",
                                 ("platform_model", "transport_height"), 0, 0.5),
        "compliance": _num("rad/m", "the plate's tilt towards the ball per metre of "
                           "ball position (0: rigid)", ("platform_model", "compliance"),
                           0, 1.0),
        "operating_point": _vec(2, "rad", "[beta_0, alpha_0] the gravity terms are "
                                "linearised at", ("platform_model", "operating_point"),
                                -0.5, 0.5),
    },
    "platform_mpc": {
        "q": _vec(6, "1/m^2, s^2/m^2, 1/rad^2", "Q of pmpc and pmpc-of: state weights "
                  "[x_b, x_b', y_b, y_b', beta, alpha]", ("platform_q", ""), 0, 1e6),
    },
    "reference": {
        "kind": _choice("the reference", ("reference", "kind"), REFERENCE_KINDS),
        "point": _vec(2, "m", "set point / move target [x, y]", ("reference", "point"),
                      -0.2, 0.2),
        "start": _vec(2, "m", "the move's start [x, y]", ("reference", "start"), -0.2, 0.2),
        "side": _num("m", "the square's side", ("reference", "side"), 0, 0.18,
                     open_low=True),
        "side_time": _num("s", "the square's time per side", ("reference", "side_time"),
                          0.05, 100),
        "move_time": _num("s", "the move's duration", ("reference", "move_time"), 0.01, 100),
    },
}

#: One line per section for the printed file and the docs.
SECTION_DOCS = {
    "pid": "the pid controller (eqs. 17-18; conditional integration against windup)",
    "kalman": "the Kalman filters kf and ss-kf (and the MHE's weights and arrival cost)",
    "mhe": "the moving horizon estimator mhe",
    "mpc": "mpc, offset-free-mpc, and the base of obstacle-mpc",
    "obstacle": "obstacle-mpc's keep-out circle",
    "platform_model": "the prediction model of pmpc, pmpc-of, pkf and pkf-vi-c1 (servo lag "
                      "and delay, pivot height, compliance, operating point)",
    "platform_mpc": "pmpc and pmpc-of (every other setting is [mpc]'s)",
    "reference": "the reference (stewart hil: the flags --reference, --point, --side, "
                 "--side-time override it)",
}


def _close(name: str, names: list[str]) -> str:
    close = difflib.get_close_matches(name, names, n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def _in_range(value: float, key: Key) -> bool:
    if math.isnan(value):
        return False
    low_ok = value > key.low if key.open_low else value >= key.low
    high_ok = value < key.high if key.open_high else value <= key.high
    return low_ok and high_ok


def _check_value(section: str, name: str, key: Key, value: Any, source: str) -> Any:
    """``value`` as the field takes it; :class:`SettingsError` unless the key accepts it."""
    shown = f"[{section}].{name}"

    def fail(got: Any, where: str = shown, typed: bool = True, hint: str = "") -> SettingsError:
        detail = "; ".join(d for d in (f"got {type_name(got)}" if typed else "", hint,
                                       f"in {source}") if d)
        return SettingsError(where, got, key.allowed(), detail)

    if key.kind == "bool":
        if not isinstance(value, bool):
            raise fail(value)
        return value
    if key.kind == "choice":
        if value not in key.choices:
            raise fail(value, typed=not isinstance(value, str),
                       hint=_close(str(value), list(key.choices)).lstrip("; "))
        return value
    if key.kind == "int":
        if not (is_number(value) and isinstance(value, int)):
            raise fail(value)
        if not _in_range(value, key):
            raise fail(value, typed=False)
        return int(value)
    if key.kind == "vector":
        if not isinstance(value, (list, tuple)) or len(value) != key.size:
            raise fail(value)
        for i, v in enumerate(value):
            if not is_number(v):
                raise fail(v, f"{shown}[{i}]")
            if not _in_range(float(v), key):
                raise fail(v, f"{shown}[{i}]", typed=False)
        return tuple(float(v) for v in value)
    if not is_number(value):
        raise fail(value)
    if not _in_range(float(value), key):
        raise fail(value, typed=False)
    return float(value)


def _set(obj: Any, dotted: str, value: Any) -> Any:
    """``obj`` (a dataclass) with the dotted field set (nested dataclasses replaced)."""
    head, _, rest = dotted.partition(".")
    if rest:
        return replace(obj, **{head: _set(getattr(obj, head), rest, value)})
    return replace(obj, **{head: value})


def settings_from_dict(table: dict[str, Any], source: str = "<memory>") -> ControlSettings:
    """Check a parsed settings file and resolve it over :data:`DEFAULT_SETTINGS`.

    Raises:
        SettingsError: an unknown section or key, a wrong type, a value out of range, or a
            combination the settings refuse (e.g. ``outlier_min_samples`` above
            ``outlier_window``); the message names the key and ``source``.
    """
    sections = list(SCHEMA)
    changes: dict[str, dict[str, Any]] = {}
    for section, body in table.items():
        if section not in SCHEMA:
            if not isinstance(body, dict):
                raise SettingsError(section, body, "keys inside a [section]; the sections: "
                                    + ", ".join(sections), "a key outside any section"
                                    + _close(section, sections) + f"; in {source}")
            raise SettingsError(f"[{section}]", None, "the sections: " + ", ".join(sections),
                                "an unknown section" + _close(section, sections)
                                + f"; in {source}", show_value=False)
        if not isinstance(body, dict):
            raise SettingsError(f"[{section}]", body, f"a [{section}] table",
                                f"got {type_name(body)}; in {source}")
        keys = list(SCHEMA[section])
        for name, value in body.items():
            if name not in SCHEMA[section]:
                raise SettingsError(f"[{section}].{name}", value,
                                    f"the keys of [{section}]: " + ", ".join(keys),
                                    "an unknown key" + _close(name, keys) + f"; in {source}",
                                    show_value=not isinstance(value, dict))
            changes.setdefault(section, {})[name] = _check_value(
                section, name, SCHEMA[section][name], value, source)
    return _resolve(changes, source)


def _resolve(changes: dict[str, dict[str, Any]], source: str) -> ControlSettings:
    values = {f.name: getattr(DEFAULT_SETTINGS, f.name) for f in fields(ControlSettings)}
    for section, body in changes.items():
        if section == "platform_model":        # schema order (its comment)
            body = {name: body[name] for name in SCHEMA[section] if name in body}
        for name, value in body.items():
            attribute, dotted = SCHEMA[section][name].target
            try:
                values[attribute] = (_set(values[attribute], dotted, value) if dotted
                                     else value)
            except InputError as exc:
                raise SettingsError(f"[{section}].{name}", value, SCHEMA[section][name].allowed(),
                                    f"{exc}; in {source}") from None
    values["mhe"] = replace(values["mhe"], kalman=values["kalman"])
    return ControlSettings(**values)


def load_settings(path: str | Path | None) -> ControlSettings:
    """The settings of a TOML file (None: :data:`DEFAULT_SETTINGS`).

    Raises:
        SettingsError: the file cannot be read or parsed, or a key is invalid (see
            :func:`settings_from_dict`).
    """
    if path is None:
        return DEFAULT_SETTINGS
    path = Path(path)
    try:
        table = tomllib.loads(path.read_text())
    except OSError as exc:
        raise SettingsError("settings file", str(path), "a readable TOML file",
                            exc.strerror or str(exc)) from None
    except tomllib.TOMLDecodeError as exc:
        raise SettingsError("settings file", str(path), "valid TOML", str(exc)) from None
    return settings_from_dict(table, str(path))


def _get(settings: ControlSettings, key: Key) -> Any:
    attribute, dotted = key.target
    value: Any = getattr(settings, attribute)
    for part in dotted.split(".") if dotted else ():
        value = getattr(value, part)
    return value


def settings_to_dict(settings: ControlSettings = DEFAULT_SETTINGS) -> dict[str, dict[str, Any]]:
    """Every key of :data:`SCHEMA` with its value in ``settings`` (file units)."""
    return {section: {name: _get(settings, key) for name, key in keys.items()}
            for section, keys in SCHEMA.items()}


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, int):
        return str(value)
    value = float(value)
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return repr(value)


def dump_settings(settings: ControlSettings = DEFAULT_SETTINGS) -> str:
    """A complete settings file, one comment per key (unit, range), that loads back exactly."""
    lines = ["# stewart control settings (stewart settings --print). SI units, angles in rad.",
             "# Every key is optional: a key left out keeps the default shown here.",
             "# Each key: what it is: the values allowed, with the unit. More: docs/settings.md."]
    for section, values in settings_to_dict(settings).items():
        lines += ["", f"# {SECTION_DOCS[section]}", f"[{section}]"]
        for name, value in values.items():
            key = SCHEMA[section][name]
            lines.append(f"# {key.doc}: {key.allowed()}")
            lines.append(f"{name} = {_toml(value)}")
    return "\n".join(lines) + "\n"


def check_keep_out(reference: Reference, obstacle: ObstacleSettings, duration: float,
                   dt: float = 0.005) -> None:
    """Refuse a reference that enters the obstacle MPC's keep-out circle.

    The reference is sampled every ``dt`` over ``[0, duration]`` (at most 10 minutes: the
    references repeat or settle within that).

    Raises:
        InputError: the first sample inside, where, and what to do instead.
    """
    t = np.arange(0.0, min(max(duration, dt), 600.0) + dt / 2, dt)
    p = reference.position(t)
    distance = np.linalg.norm(p - np.asarray(obstacle.centre), axis=1)
    inside = np.flatnonzero(distance < obstacle.radius * (1 - 1e-9))
    if inside.size:
        i = inside[0]
        raise InputError(
            f"the reference enters the obstacle MPC's keep-out circle: at t = {t[i]:g} s it "
            f"is at ({p[i, 0]:g}, {p[i, 1]:g}) m, {distance[i] * 1e3:.1f} mm from the centre "
            f"({obstacle.centre[0]:g}, {obstacle.centre[1]:g}) m, radius "
            f"{obstacle.radius * 1e3:g} mm; choose a reference outside it (e.g. --reference "
            "setpoint --point -0.07,-0.02) or move the circle ([obstacle] of the settings file)")
