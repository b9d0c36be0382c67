"""The messages between the PC and the firmware, in SI units at the API edge.

One frozen dataclass per message type (:class:`BallMeasurement`, :class:`ServoSetpoints`,
:class:`Configuration`, :class:`Acknowledgement`), each docstring with its payload's bytes;
their layout on the wire is :data:`stewart.hil.protocol.layout.LAYOUT`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from stewart.exceptions import InputError

#: Version of the wire layout (:data:`stewart.hil.protocol.layout.LAYOUT`); sent in
#: :class:`Configuration` and :class:`Acknowledgement`.
PROTOCOL_VERSION = 2


class Status(IntEnum):
    """The status byte of an :class:`Acknowledgement`."""

    OK = 0  #: the acknowledged message was applied
    BAD_VERSION = 1  #: the configuration's protocol version is not the firmware's
    BAD_VALUE = 2  #: a value was out of the firmware's range; nothing was applied
    NOT_READY = 3  #: the firmware cannot act on it yet (e.g. servos still powering up)
    FAULT = 4  #: the firmware is in a fault state (servo power, film, watchdog)


@dataclass(frozen=True, kw_only=True)
class BallMeasurement:
    """One touch-film reading, platform -> PC, one per tick (type 0x4D 'M', 15 bytes).

    Payload (offsets from the start of the message)::

        2  uint32  timestamp_us    firmware clock at sampling [µs], wraps every 71.6 min
        6  int16   x               ball x in the plate frame [10 µm counts]
        8  int16   y               ball y in the plate frame [10 µm counts]
        10 uint16  pressure        raw film pressure reading (firmware units; 0 = none)
        12 uint8   flags           bit 0 contact, bit 1 servos_enabled, others 0

    Attributes:
        timestamp_us: firmware time stamp of the sample [µs], 0 .. 2**32 - 1.
        x: ball position along the plate's x axis [m] (multiple of
            :data:`~stewart.hil.protocol.layout.POSITION_SCALE`).
        y: ball position along the plate's y axis [m].
        contact: the film reports enough pressure for a valid position.
        pressure: the film's raw pressure reading, 0 .. 65535 (firmware units).
        servos_enabled: the firmware is driving the servos.
        seq: sequence number, 0 .. 255.
    """

    timestamp_us: int
    x: float
    y: float
    contact: bool
    pressure: int = 0
    servos_enabled: bool = False
    seq: int = 0


@dataclass(frozen=True, kw_only=True)
class ServoSetpoints:
    """Six servo angle commands, PC -> platform, one per tick (type 0x53 'S', 18 bytes).

    Payload::

        2  uint8     reply_to   seq of the measurement this command answers (if ``reply``)
        3  uint8     flags      bit 0 reply, others 0
        4  int16[6]  angles     servo 1..6 angles in the firmware's convention [0.01° counts]

    Attributes:
        angles: six angles [rad], servos 1-6 in Table II order, in the firmware's own sign
            and zero (the calibration maps our physical crank angles to these).
        reply_to: sequence number of the measurement that started the tick, 0 .. 255 (lets
            the firmware or the emulator measure the PC's latency); meaningful only when
            ``reply`` is set, sent as 0 otherwise.
        reply: this setpoint answers the measurement ``reply_to`` (a control tick); False for
            setpoints that answer no measurement (the enable setpoint, hold repeats of the
            PC's watchdog, the exit ramp), whose ``reply_to`` must be ignored.
        seq: sequence number, 0 .. 255.
    """

    angles: tuple[float, ...]
    reply_to: int = 0
    reply: bool = False
    seq: int = 0

    def __post_init__(self) -> None:
        angles = tuple(float(a) for a in self.angles)
        if len(angles) != 6:
            raise InputError(f"ServoSetpoints needs 6 angles; got {len(angles)}")
        object.__setattr__(self, "angles", angles)


@dataclass(frozen=True, kw_only=True)
class Configuration:
    """Firmware settings, PC -> platform, on demand (type 0x43 'C', 17 bytes).

    The firmware answers with an :class:`Acknowledgement`. Payload::

        2  uint8   version                 PROTOCOL_VERSION
        3  uint8   flags                   bit 0 servos_enabled, bit 1 streaming, others 0
        4  uint16  measurement_rate_hz     measurement messages per second
        6  uint16  servo_rate_hz           servo pulse (update) rate
        8  uint8   film_oversampling       ADC samples averaged per axis per measurement
        9  uint16  film_contact_threshold  raw pressure at or above which contact = 1
        11 uint16  film_settle_us          settling time after switching film axes [µs]
        13 uint16  watchdog_ms             the firmware's own watchdog: no setpoint for this
                                           long while enabled -> level, disable, FAULT [ms]

    Attributes:
        version: protocol version of the sender.
        servos_enabled: power the servos and follow setpoints (False: servos limp/held).
        streaming: send :class:`BallMeasurement` messages.
        measurement_rate_hz: measurement rate [Hz], 1 .. 65535 (200 for the thesis's loop).
        servo_rate_hz: servo pulse rate [Hz], e.g. 50 (analog) to 333 (digital servos).
        film_oversampling: touch-film ADC samples averaged per axis, 1 .. 255.
        film_contact_threshold: raw pressure for contact, 0 .. 65535 (firmware units).
        film_settle_us: touch-film settling time per axis switch [µs], 0 .. 65535.
        watchdog_ms: the firmware's own watchdog [ms]: with the servos enabled and no
            valid :class:`ServoSetpoints` for this long, the firmware slews to its safe pose,
            disables the servos and reports FAULT (``hil/PROTOCOL.md``, section 9.7).
        seq: sequence number, 0 .. 255.
    """

    version: int = PROTOCOL_VERSION
    servos_enabled: bool = False
    streaming: bool = True
    measurement_rate_hz: int = 200
    servo_rate_hz: int = 200
    film_oversampling: int = 4
    film_contact_threshold: int = 200
    film_settle_us: int = 200
    watchdog_ms: int = 250
    seq: int = 0


@dataclass(frozen=True, kw_only=True)
class Acknowledgement:
    """Answer to a configuration, or an unsolicited status (type 0x41 'A', 15 bytes).

    Payload::

        2  uint8   version       firmware's PROTOCOL_VERSION
        3  uint8   acked_type    type byte of the acknowledged message (0: unsolicited)
        4  uint8   acked_seq     seq of the acknowledged message
        5  uint8   status        a :class:`Status` value
        6  uint8   flags         bit 0 servos_enabled, bit 1 streaming, others 0
        7  uint16  rx_errors     frames the firmware rejected so far (saturates at 65535)
        9  uint32  timestamp_us  firmware clock [µs]

    Attributes:
        acked_type: type byte of the acknowledged message, 0 for a status report.
        acked_seq: its sequence number.
        status: the outcome.
        version: the firmware's protocol version.
        servos_enabled, streaming: the firmware's state after applying the message.
        rx_errors: the firmware's count of bad frames received (CRC, length, escape).
        timestamp_us: firmware clock [µs], 0 .. 2**32 - 1.
        seq: sequence number, 0 .. 255.
    """

    acked_type: int
    acked_seq: int
    status: Status = Status.OK
    version: int = PROTOCOL_VERSION
    servos_enabled: bool = False
    streaming: bool = False
    rx_errors: int = 0
    timestamp_us: int = 0
    seq: int = 0


Message = BallMeasurement | ServoSetpoints | Configuration | Acknowledgement
