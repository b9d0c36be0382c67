"""Calibration experiments: what was commanded and what was measured, read from CSV or NPZ.

One experiment per row. Every row has a ``kind``:

``pose``
    The full plate pose from an external tracker, in the base frame (the tracker's frame
    registered to markers on the base): ``x, y, z`` [m] and ``alpha_deg, beta_deg,
    gamma_deg`` (``R = Rz(gamma) Ry(beta) Rx(alpha)``, eq. 3).
``tilt``
    The plate's two tilt angles from an inclinometer or IMU on the plate, relative to
    gravity: ``alpha_deg, beta_deg`` are the eq. 3 angles of the plate's orientation in
    the (level) world, which fix the gravity direction in the plate frame.
``level``
    Servo angles found by the ball-equilibrium search: with them the ball does not roll,
    so the plate is level in the world. No measurement columns.
``film``
    The touch film's reading ``film_x, film_y`` [m] of a ball placed at the known plate
    position ``ball_x, ball_y`` [m]. No servo angles needed.

``pose``, ``tilt`` and ``level`` rows need the six commanded servo angles ``q1_deg`` ..
``q6_deg`` (project convention, as sent to the servos: the calibration finds each servo's
zero offset). Columns a row does not use are left empty. Lines starting with ``#`` are
comments. The NPZ form holds one array per column (``kind`` as strings, NaN for empty).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

import numpy as np

from stewart.exceptions import InputError
from stewart.params import N_LEGS, PlatformParams


class Kind(StrEnum):
    """The kinds of calibration experiment."""

    POSE = "pose"      #: full plate pose from a tracker (base frame)
    TILT = "tilt"      #: two tilt angles from an inclinometer on the plate (world frame)
    LEVEL = "level"    #: ball equilibrium: the plate is level in the world
    FILM = "film"      #: touch-film reading of a ball at a known position


SERVO_COLUMNS = tuple(f"q{i}_deg" for i in range(1, N_LEGS + 1))
POSE_COLUMNS = ("x", "y", "z", "alpha_deg", "beta_deg", "gamma_deg")
FILM_COLUMNS = ("ball_x", "ball_y", "film_x", "film_y")
#: Every column, in the order :func:`write_calibration_csv` writes them.
COLUMNS = ("kind", *SERVO_COLUMNS, *POSE_COLUMNS, *FILM_COLUMNS)
#: The columns each kind of row must fill (finite numbers).
REQUIRED = {
    Kind.POSE: (*SERVO_COLUMNS, *POSE_COLUMNS),
    Kind.TILT: (*SERVO_COLUMNS, "alpha_deg", "beta_deg"),
    Kind.LEVEL: SERVO_COLUMNS,
    Kind.FILM: FILM_COLUMNS,
}
#: What each column holds, for documentation and ``--help``.
COLUMN_DOC = {
    "kind": "pose | tilt | level | film",
    **{c: f"commanded angle of servo {c[1]} [deg]" for c in SERVO_COLUMNS},
    "x": "tracked plate position x in the base frame [m] (pose)",
    "y": "tracked plate position y [m] (pose)",
    "z": "tracked plate position z [m] (pose)",
    "alpha_deg": "plate angle alpha [deg]: base frame (pose) or world (tilt)",
    "beta_deg": "plate angle beta [deg]: base frame (pose) or world (tilt)",
    "gamma_deg": "plate angle gamma in the base frame [deg] (pose)",
    "ball_x": "known ball position x on the plate [m] (film)",
    "ball_y": "known ball position y on the plate [m] (film)",
    "film_x": "touch-film reading x [m] (film)",
    "film_y": "touch-film reading y [m] (film)",
}


@dataclass(frozen=True)
class CalibrationData:
    """N experiments, SI units and radians inside.

    Attributes:
        kinds: the kind of each row, shape (N,) (strings, see :class:`Kind`).
        commanded: commanded servo angles [rad], shape (N, 6); NaN for film rows.
        pose: tracked pose ``[x, y, z, alpha, beta, gamma]`` [m, rad], shape (N, 6); the
            first two angles also hold the inclinometer's tilt for tilt rows; NaN elsewhere.
        ball: known ball positions on the plate [m], shape (N, 2) (film rows).
        film: touch-film readings [m], shape (N, 2) (film rows).
        labels: where each row came from, for messages (``"data.csv line 12"``), (N,).
        source: the file name (or ``"<memory>"``).
    """

    kinds: np.ndarray
    commanded: np.ndarray
    pose: np.ndarray
    ball: np.ndarray
    film: np.ndarray
    labels: tuple[str, ...]
    source: str = "<memory>"

    def __len__(self) -> int:
        return int(self.kinds.size)

    def mask(self, kind: Kind | str) -> np.ndarray:
        """Boolean mask of the rows of one kind, shape (N,)."""
        return self.kinds == str(kind)

    def count(self, kind: Kind | str) -> int:
        """Number of rows of one kind."""
        return int(np.count_nonzero(self.mask(kind)))

    def counts(self) -> dict[str, int]:
        """Rows per kind."""
        return {k.value: self.count(k) for k in Kind}

    @property
    def kinematic(self) -> np.ndarray:
        """Mask of the rows that need forward kinematics (pose, tilt, level), (N,)."""
        return ~self.mask(Kind.FILM)

    def subset(self, rows: np.ndarray) -> CalibrationData:
        """The rows selected by an index or mask array."""
        idx = np.flatnonzero(rows) if np.asarray(rows).dtype == bool else np.asarray(rows)
        return CalibrationData(self.kinds[idx], self.commanded[idx], self.pose[idx],
                               self.ball[idx], self.film[idx],
                               tuple(self.labels[i] for i in idx), self.source)


def from_columns(columns: dict[str, np.ndarray | list], source: str = "<memory>",
                 labels: list[str] | None = None) -> CalibrationData:
    """Validate columns (CSV names and units, degrees under ``_deg``) into data.

    Raises:
        InputError: an unknown column, an unknown kind, a missing or non-finite value a
            row's kind needs, or a servo angle outside [-180, 180] deg; the message names
            the row and the column.
    """
    unknown = [c for c in columns if c not in COLUMNS]
    if unknown:
        raise InputError(f"{source}: unknown column {unknown[0]!r}; allowed columns: "
                         + ", ".join(COLUMNS))
    if "kind" not in columns:
        raise InputError(f"{source}: the column 'kind' is missing (one of "
                         f"{', '.join(k.value for k in Kind)} per row)")
    kinds = np.array([str(k).strip().lower() for k in columns["kind"]], dtype=object)
    n = kinds.size
    labels = labels or [f"{source} row {i + 1}" for i in range(n)]
    if n == 0:
        raise InputError(f"{source} holds no experiments")
    allowed = {k.value for k in Kind}
    for i, kind in enumerate(kinds):
        if kind not in allowed:
            raise InputError(f"{labels[i]}: kind {kind!r} is not one of "
                             f"{', '.join(sorted(allowed))}")
    values = {}
    for c in COLUMNS[1:]:
        raw = columns.get(c)
        values[c] = (np.full(n, np.nan) if raw is None
                     else _numbers(raw, c, labels))
        if values[c].shape != (n,):
            raise InputError(f"{source}: column {c!r} has {values[c].size} entries for "
                             f"{n} rows")
    for i, kind in enumerate(kinds):
        for c in REQUIRED[Kind(kind)]:
            if c not in columns:
                raise InputError(f"{labels[i]}: a {kind} row needs the column {c!r}, which "
                                 f"the file does not have")
            if not math.isfinite(values[c][i]):
                raise InputError(f"{labels[i]}: column {c!r} is {float(values[c][i])!r} "
                                 f"(missing or NaN); a {kind} row needs a finite number")
    servo = np.stack([values[c] for c in SERVO_COLUMNS], axis=1)
    bad = np.abs(servo) > 180.0
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise InputError(f"{labels[row]}: column {SERVO_COLUMNS[col]!r} = "
                         f"{servo[row, col]:g} deg: allowed [-180, 180] deg")
    pose = np.stack([values[c] for c in POSE_COLUMNS], axis=1)
    pose[:, 3:] = np.radians(pose[:, 3:])
    big = np.abs(pose[:, 3:]) >= np.pi / 2
    if big.any():
        row, col = np.argwhere(big)[0]
        raise InputError(f"{labels[row]}: column {POSE_COLUMNS[3 + col]!r} = "
                         f"{math.degrees(pose[row, 3 + col]):g} deg: allowed (-90, 90) deg")
    film_rows = kinds == Kind.FILM.value
    commanded = np.radians(servo)
    commanded[film_rows] = np.nan
    return CalibrationData(
        kinds=kinds.astype(str), commanded=commanded, pose=pose,
        ball=np.stack([values["ball_x"], values["ball_y"]], axis=1),
        film=np.stack([values["film_x"], values["film_y"]], axis=1),
        labels=tuple(labels), source=source)


def _numbers(raw: np.ndarray | list, column: str, labels: list[str]) -> np.ndarray:
    out = np.empty(len(raw))
    for i, v in enumerate(raw):
        if v is None or (isinstance(v, str) and not v.strip()):
            out[i] = np.nan
            continue
        try:
            out[i] = float(v)
        except (TypeError, ValueError):
            raise InputError(f"{labels[i]}: column {column!r} is {v!r}, not a number"
                             ) from None
    return out


def read_calibration_csv(path: str | Path) -> CalibrationData:
    """Read a calibration CSV (header line of column names, ``#`` comments)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror}") from None
    numbered = [(n, line) for n, line in enumerate(text.splitlines(), start=1)
                if line.strip() and not line.lstrip().startswith("#")]
    if not numbered:
        raise InputError(f"{path} holds no header line and no experiments")
    reader = csv.reader(io.StringIO("\n".join(line for _, line in numbered)))
    rows = list(reader)
    header = [h.strip() for h in rows[0]]
    if len(set(header)) != len(header):
        dup = next(h for h in header if header.count(h) > 1)
        raise InputError(f"{path} line {numbered[0][0]}: column {dup!r} appears twice")
    columns: dict[str, list] = {h: [] for h in header}
    labels = []
    for (number, _), row in zip(numbered[1:], rows[1:], strict=True):
        if len(row) != len(header):
            raise InputError(f"{path} line {number}: {len(row)} fields for the "
                             f"{len(header)} columns of the header")
        for h, v in zip(header, row, strict=True):
            columns[h].append(v.strip())
        labels.append(f"{path.name} line {number}")
    return from_columns(columns, source=path.name, labels=labels)


def read_calibration_npz(path: str | Path) -> CalibrationData:
    """Read a calibration NPZ: one array per column, ``kind`` as strings."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            columns = {k: archive[k].tolist() for k in archive.files}
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read {path} as NPZ: {exc}") from None
    n = len(columns.get("kind", []))
    return from_columns(columns, source=path.name,
                        labels=[f"{path.name} row {i}" for i in range(n)])


def load_calibration_data(path: str | Path) -> CalibrationData:
    """Read a ``.csv`` or ``.npz`` calibration file."""
    if str(path).lower().endswith(".npz"):
        return read_calibration_npz(path)
    return read_calibration_csv(path)


def to_columns(data: CalibrationData) -> dict[str, np.ndarray]:
    """The columns of :func:`from_columns` (degrees under ``_deg``, NaN for empty)."""
    out: dict[str, np.ndarray] = {"kind": np.asarray(data.kinds, dtype=str)}
    for k, c in enumerate(SERVO_COLUMNS):
        out[c] = np.degrees(data.commanded[:, k])
    for k, c in enumerate(POSE_COLUMNS):
        out[c] = np.degrees(data.pose[:, k]) if k >= 3 else data.pose[:, k].copy()
    for k, c in enumerate(FILM_COLUMNS):
        out[c] = (data.ball if k < 2 else data.film)[:, k % 2].copy()
    return out


def write_calibration_csv(data: CalibrationData, path: str | Path, comment: str = "") -> Path:
    """Write data as CSV (unused cells empty), with ``comment`` lines as a ``#`` header."""
    columns = to_columns(data)
    lines = [f"# {line}".rstrip() for line in comment.splitlines()] if comment else []
    lines.append(",".join(COLUMNS))
    for i in range(len(data)):
        cells = [columns["kind"][i]]
        for c in COLUMNS[1:]:
            v = float(columns[c][i])
            cells.append("" if not math.isfinite(v) else f"{v:.10g}")
        lines.append(",".join(cells))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def check_servo_limits(data: CalibrationData, params: PlatformParams) -> None:
    """Every commanded angle plus its zero offset within the servo limits, else an error."""
    physical = data.commanded + params.servo_zero_offsets_array
    low, high = params.servo.angle_min, params.servo.angle_max
    with np.errstate(invalid="ignore"):
        bad = data.kinematic[:, None] & ((physical < low) | (physical > high))
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise InputError(f"{data.labels[row]}: {SERVO_COLUMNS[col]} = "
                         f"{math.degrees(data.commanded[row, col]):.3f} deg is outside the "
                         f"servo limits [{math.degrees(low):g}, {math.degrees(high):g}] deg")
