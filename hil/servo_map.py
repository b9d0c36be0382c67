"""The per-servo mapping between physical crank angles and the firmware's servo angles.

DESIGN.md: servo angles inside the project are physical crank angles (0 with the arm
horizontal, positive lifting the tip; :mod:`stewart.geometry`); the firmware has its
own sign, zero and scale per servo. The mapping, per servo ``i``::

    firmware_i = zero_i + sign_i * scale_i * (q_i - offset_i)

where ``offset_i`` is the platform parameters' ``servo_zero_offsets`` (the crank sits at
``command + offset``, from a calibration; zeros when absent). The file format is TOML
(``hil/firmware_default.toml`` is the bundled default): one ``[[servo]]`` table per servo
with ``sign`` (+1 or -1), ``zero_deg``, ``scale`` and the firmware limits ``min_deg`` /
``max_deg`` in the firmware's own angles.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from stewart.exceptions import InputError, plain
from stewart.params import PlatformParams

DEFAULT_MAP_PATH = Path(__file__).with_name("firmware_default.toml")


@dataclass(frozen=True)
class ServoChannel:
    """One servo's mapping.

    Attributes:
        sign: +1 or -1, the firmware angle's direction relative to the crank angle.
        zero: firmware angle of the crank at 0 [rad] (firmware units).
        scale: firmware angle per crank angle [-], in (0.5, 2).
        fw_min: lowest firmware command [rad]; fw_max: highest [rad].
    """

    sign: int
    zero: float
    scale: float
    fw_min: float
    fw_max: float

    def __post_init__(self) -> None:
        if self.sign not in (1, -1):
            raise InputError(f"servo sign = {plain(self.sign)}: allowed +1 or -1")
        if not 0.5 < self.scale < 2.0:
            raise InputError(f"servo scale = {plain(self.scale)}: allowed (0.5, 2)")
        if not abs(self.zero) < math.pi / 2:
            raise InputError(f"servo zero = {math.degrees(self.zero):.4g} deg: allowed "
                             "(-90, 90) deg")
        if not -math.pi < self.fw_min < self.fw_max < math.pi:
            raise InputError(f"servo firmware limits [{math.degrees(self.fw_min):.4g}, "
                             f"{math.degrees(self.fw_max):.4g}] deg: need -180 < min < max "
                             "< 180 deg")


@dataclass(frozen=True)
class ServoMap:
    """The six channels, servos 1-6 in Table II order.

    Attributes:
        channels: six :class:`ServoChannel`.
        name: a label (from the file's ``[meta] name``).
    """

    channels: tuple[ServoChannel, ...]
    name: str = "unnamed"

    def __post_init__(self) -> None:
        if len(self.channels) != 6:
            raise InputError(f"a servo map needs 6 servos; got {len(self.channels)}")

    @cached_property
    def _arrays_cached(self) -> tuple[np.ndarray, ...]:
        c = self.channels
        return (np.array([x.sign for x in c], float), np.array([x.zero for x in c]),
                np.array([x.scale for x in c]), np.array([x.fw_min for x in c]),
                np.array([x.fw_max for x in c]))

    def _arrays(self) -> tuple[np.ndarray, ...]:
        """sign, zero, scale, fw_min, fw_max, (6,) each (cached: read-only views)."""
        return self._arrays_cached

    def to_firmware(self, crank: np.ndarray, offsets: np.ndarray | None = None) -> np.ndarray:
        """Firmware angles [rad], (6,), for physical crank angles ``crank`` [rad], (6,)."""
        sign, zero, scale, _, _ = self._arrays()
        off = np.zeros(6) if offsets is None else offsets
        return zero + sign * scale * (np.asarray(crank, float) - off)

    def to_physical(self, firmware: np.ndarray, offsets: np.ndarray | None = None
                    ) -> np.ndarray:
        """Crank angles [rad], (6,), that firmware angles ``firmware`` (6,) produce."""
        sign, zero, scale, _, _ = self._arrays()
        off = np.zeros(6) if offsets is None else offsets
        return (np.asarray(firmware, float) - zero) / (sign * scale) + off

    def crank_limits(self, params: PlatformParams, offsets: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Per-servo crank limits [rad], (6,) each: the platform's and the firmware's."""
        _, _, _, fw_min, fw_max = self._arrays()
        a = self.to_physical(fw_min, offsets)
        b = self.to_physical(fw_max, offsets)
        low = np.maximum(np.minimum(a, b), params.servo.angle_min)
        high = np.minimum(np.maximum(a, b), params.servo.angle_max)
        if np.any(low >= high):
            raise InputError(f"servo map {plain(self.name)}: firmware limits and crank limits do "
                             f"not overlap (low {np.degrees(low).round(2).tolist()} deg, "
                             f"high {np.degrees(high).round(2).tolist()} deg)")
        return low, high


#: The keys a servo map file may hold: ``[meta]`` and one ``[[servo]]`` table per servo.
MAP_KEYS = {"meta": ("name",), "servo": ("sign", "zero_deg", "scale", "min_deg", "max_deg")}
#: Keys a ``[[servo]]`` table may leave out (with their defaults).
_OPTIONAL_SERVO_KEYS = {"sign": 1, "zero_deg": 0.0, "scale": 1.0}


def _unknown_key(where: str, key: str, allowed: tuple[str, ...]) -> str:
    close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
    return (f"{where}: unknown key {plain(key)}; allowed: {', '.join(allowed)}"
            + (f" (did you mean {plain(close[0])}?)" if close else ""))


def _number(where: str, key: str, value: object) -> float:
    """A TOML number (not a bool, not a string) as float, else :class:`InputError`."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        kind = "a boolean" if isinstance(value, bool) else f"a {type(value).__name__}"
        raise InputError(f"{where}: {key} = {plain(value)} is {kind}; allowed a number")
    if not math.isfinite(value):
        raise InputError(f"{where}: {key} = {plain(value)}: allowed a finite number")
    return float(value)


def load_servo_map(path: str | Path | None = None) -> ServoMap:
    """Read a servo map TOML file (default: the bundled ``firmware_default.toml``).

    Unknown sections and keys are errors (a misspelt ``min_dg`` would otherwise leave the
    limit out), and so are values of the wrong type.
    """
    path = Path(path) if path is not None else DEFAULT_MAP_PATH
    try:
        table = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"cannot read servo map {path}: {exc}") from None
    for key in table:
        if key not in MAP_KEYS:
            raise InputError(_unknown_key(f"servo map {path}", key, tuple(MAP_KEYS)))
    meta = table.get("meta", {})
    if not isinstance(meta, dict):
        raise InputError(f"servo map {path}: [meta] must be a table")
    for key in meta:
        if key not in MAP_KEYS["meta"]:
            raise InputError(_unknown_key(f"servo map {path} [meta]", key, MAP_KEYS["meta"]))
    rows = table.get("servo")
    if not isinstance(rows, list) or len(rows) != 6:
        raise InputError(f"servo map {path}: needs six [[servo]] tables; got "
                         f"{len(rows) if isinstance(rows, list) else 0}")
    channels = []
    for i, row in enumerate(rows, start=1):
        where = f"servo map {path}: servo {i}"
        if not isinstance(row, dict):
            raise InputError(f"{where}: must be a [[servo]] table")
        for key in row:
            if key not in MAP_KEYS["servo"]:
                raise InputError(_unknown_key(where, key, MAP_KEYS["servo"]))
        values = {}
        for key in MAP_KEYS["servo"]:
            if key not in row and key not in _OPTIONAL_SERVO_KEYS:
                raise InputError(f"servo map {path}: servo {i} lacks {plain(key)}")
            values[key] = _number(where, key, row.get(key, _OPTIONAL_SERVO_KEYS.get(key)))
        if values["sign"] not in (1.0, -1.0):
            raise InputError(f"{where}: sign = {plain(row['sign'])}: allowed +1 or -1")
        try:
            channels.append(ServoChannel(
                sign=int(values["sign"]), zero=math.radians(values["zero_deg"]),
                scale=values["scale"], fw_min=math.radians(values["min_deg"]),
                fw_max=math.radians(values["max_deg"])))
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
    name = meta.get("name", path.stem)
    if not isinstance(name, str):
        raise InputError(f"servo map {path}: [meta] name = {plain(name)}: allowed a string")
    return ServoMap(tuple(channels), name=name)
