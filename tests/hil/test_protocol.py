"""Messages: layout, CRC, round trips, the never-raising decoder (fuzzed), the line budget."""

from __future__ import annotations

import math
import struct
from dataclasses import replace
from itertools import pairwise
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stewart.exceptions import InputError
from stewart.hil import protocol as P
from stewart.hil.protocol import (
    ANGLE_SCALE,
    LAYOUT,
    MAX_MESSAGE_SIZE,
    POSITION_SCALE,
    PROTOCOL_VERSION,
    Acknowledgement,
    BallMeasurement,
    Configuration,
    Field,
    MessageDecoder,
    MessageEncoder,
    MessageSpec,
    ServoSetpoints,
    Status,
    check_line_budget,
    crc16,
    crc16_table_driven,
    encode_body,
    encode_message,
    line_budget,
)
from stewart.hil.protocol.slip import SlipDecoder, encode

PROTOCOL_MD = Path(__file__).resolve().parents[2] / "hil" / "PROTOCOL.md"

u8 = st.integers(0, 0xFF)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
i16 = st.integers(-0x8000, 0x7FFF)

# Messages built from wire integers, so that decoding returns them exactly.
measurements = st.builds(
    lambda t, x, y, c, p, e, s: BallMeasurement(
        timestamp_us=t, x=x * POSITION_SCALE, y=y * POSITION_SCALE, contact=c, pressure=p,
        servos_enabled=e, seq=s),
    u32, i16, i16, st.booleans(), u16, st.booleans(), u8)
setpoints = st.builds(
    lambda a, r, f, s: ServoSetpoints(angles=tuple(v * ANGLE_SCALE for v in a), reply_to=r,
                                      reply=f, seq=s),
    st.lists(i16, min_size=6, max_size=6), u8, st.booleans(), u8)
configurations = st.builds(
    Configuration, version=u8, servos_enabled=st.booleans(), streaming=st.booleans(),
    measurement_rate_hz=u16, servo_rate_hz=u16, film_oversampling=u8,
    film_contact_threshold=u16, film_settle_us=u16, watchdog_ms=u16, seq=u8)
acknowledgements = st.builds(
    Acknowledgement, acked_type=u8, acked_seq=u8, status=st.sampled_from(Status), version=u8,
    servos_enabled=st.booleans(), streaming=st.booleans(), rx_errors=u16, timestamp_us=u32,
    seq=u8)
messages = st.one_of(measurements, setpoints, configurations, acknowledgements)


# --- CRC -----------------------------------------------------------------------------------
def test_crc_check_value_and_table():
    assert P.CRC16_CHECK == 0x29B1
    assert crc16_table_driven(b"123456789") == 0x29B1
    assert crc16(b"123456789") == 0x29B1
    assert crc16(b"") == 0xFFFF  # the initial value, no final XOR
    assert P.CRC16_TABLE[:4] == (0x0000, 0x1021, 0x2042, 0x3063)
    assert P.CRC16_TABLE[255] == 0x1EF0 and len(P.CRC16_TABLE) == 256


@given(st.binary(max_size=64))
def test_table_driven_crc_equals_the_fast_one_and_the_residue_is_zero(data):
    crc = crc16_table_driven(data)
    assert crc == crc16(data)
    assert crc16(data + crc.to_bytes(2, "big")) == 0


def test_every_single_byte_error_and_two_byte_burst_is_detected():
    body = encode_body(BallMeasurement(timestamp_us=123456, x=0.01234, y=-0.05, contact=True,
                                       pressure=900, seq=7))
    for i in range(len(body)):
        for v in range(256):
            if v != body[i]:
                assert crc16(body[:i] + bytes([v]) + body[i + 1 :]) != 0
    # Any error confined to two adjacent bytes (a burst of at most 16 bits) is detected.
    for i in range(len(body) - 1):
        for e in range(1, 0x10000):
            pair = (int.from_bytes(body[i : i + 2], "big") ^ e).to_bytes(2, "big")
            assert crc16(body[:i] + pair + body[i + 2 :]) != 0


# --- Layout --------------------------------------------------------------------------------
def test_message_sizes_and_type_bytes():
    sizes = {spec.name: (spec.type_id, spec.size) for spec in LAYOUT}
    assert sizes == {
        "BallMeasurement": (0x4D, 15),
        "ServoSetpoints": (0x53, 18),
        "Configuration": (0x43, 17),
        "Acknowledgement": (0x41, 15),
    }
    assert MAX_MESSAGE_SIZE == 18
    assert P.message_size(BallMeasurement) == 15
    for spec in LAYOUT:
        assert spec.packer.format.startswith("<BB")
        assert all(c not in spec.packer.format for c in "efd")  # no floats on the wire


def test_golden_bytes_of_a_measurement():
    m = BallMeasurement(timestamp_us=123456, x=0.01234, y=-0.05, contact=True, pressure=900,
                        seq=7)
    frame = encode_message(m)
    # END, 'M', seq 7, t = 123456 LE, x = 1234 LE, y = -5000 LE, pressure 900 LE, flags 1,
    # CRC 0xBEEB high byte first, END.
    assert frame.hex(" ") == "c0 4d 07 40 e2 01 00 d2 04 78 ec 84 03 01 be eb c0"
    assert MessageDecoder().feed(frame) == [m]


def test_golden_bytes_of_setpoints_and_scales():
    s = ServoSetpoints(angles=(math.radians(30), -math.radians(30), 0, 0, math.radians(70),
                               -math.radians(70)), reply_to=7, reply=True, seq=8)
    body = encode_body(s)
    assert body[:4] == b"\x53\x08\x07\x01"
    assert struct.unpack("<6h", body[4:16]) == (3000, -3000, 0, 0, 7000, -7000)
    assert POSITION_SCALE == 1e-5 and ANGLE_SCALE == pytest.approx(math.radians(0.01))


DOC_EXAMPLES = [
    (BallMeasurement(seq=7, timestamp_us=123456, x=0.01234, y=-0.05, pressure=900,
                     contact=True),
     "c0 4d 07 40 e2 01 00 d2 04 78 ec 84 03 01 be eb c0"),
    (ServoSetpoints(seq=8, reply_to=7, reply=True, angles=tuple(math.radians(a) for a in
                                                                (30, -30, 0, 0, 70, -70))),
     "c0 53 08 07 01 b8 0b 48 f4 00 00 00 00 58 1b a8 e4 d7 08 c0"),
    (Configuration(seq=0, servos_enabled=True),
     "c0 43 00 02 03 c8 00 c8 00 04 c8 00 c8 00 fa 00 16 0a c0"),
    (Acknowledgement(seq=0, acked_type=0x43, acked_seq=0, servos_enabled=True, streaming=True,
                     timestamp_us=1000),
     "c0 41 00 02 43 00 00 03 00 00 e8 03 00 00 d4 22 c0"),
]


@pytest.mark.parametrize(("message", "wire"), DOC_EXAMPLES)
def test_the_example_frames_of_protocol_md(message, wire):
    assert encode_message(message).hex(" ") == wire
    assert f"`{wire}`" in PROTOCOL_MD.read_text(encoding="utf-8")
    decoded = MessageDecoder().feed(bytes.fromhex(wire))
    assert len(decoded) == 1 and encode_message(decoded[0]).hex(" ") == wire


@settings(max_examples=300)
@given(messages)
def test_round_trip_every_message_type(message):
    frame = encode_message(message)
    d = MessageDecoder()
    assert d.feed(frame) == [message]
    assert d.counters.messages == 1
    assert encode_message(d.feed(frame)[0]) == frame


@given(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.lists(st.floats(-5.7, 5.7), min_size=6,
                                                            max_size=6))
def test_si_values_are_rounded_to_the_nearest_count(x, y, angles):
    m = MessageDecoder().feed(encode_message(BallMeasurement(timestamp_us=0, x=x, y=y,
                                                             contact=True)))[0]
    assert abs(m.x - x) <= POSITION_SCALE / 2 + 1e-12
    assert abs(m.y - y) <= POSITION_SCALE / 2 + 1e-12
    s = MessageDecoder().feed(encode_message(ServoSetpoints(angles=angles)))[0]
    assert all(abs(a - b) <= ANGLE_SCALE / 2 + 1e-12 for a, b in zip(s.angles, angles,
                                                                        strict=True))


def test_encoding_refuses_what_cannot_go_on_the_wire():
    ok = ServoSetpoints(angles=(0.0,) * 6)
    for bad, match in [
        ((0, math.nan, 0, 0, 0, 0), r"angles\[1\] = nan is not finite"),
        ((0, 0, math.inf, 0, 0, 0), r"angles\[2\] = inf"),
        ((0, 0, 0, 6.0, 0, 0), r"angles\[3\] = 6 rad is outside the wire range"),
    ]:
        with pytest.raises(InputError, match=match):
            encode_message(replace(ok, angles=bad))
    with pytest.raises(InputError, match="6 angles"):
        ServoSetpoints(angles=(0.0,) * 5)
    with pytest.raises(InputError, match="seq = 256"):
        encode_message(replace(ok, seq=256))
    with pytest.raises(InputError, match=r"x = 0\.4 m"):
        encode_message(BallMeasurement(timestamp_us=0, x=0.4, y=0.0, contact=True))
    with pytest.raises(InputError, match="timestamp_us = -1"):
        encode_message(BallMeasurement(timestamp_us=-1, x=0.0, y=0.0, contact=True))
    with pytest.raises(InputError, match="not an integer"):
        encode_message(Configuration(measurement_rate_hz=200.5))
    with pytest.raises(InputError, match="not a message type"):
        encode_message(object())  # type: ignore[arg-type]


def test_layout_rows_are_checked():
    with pytest.raises(InputError, match="no floats"):
        MessageSpec(0x01, BallMeasurement, "platform->pc", True, (Field("x", "f", "x"),))
    with pytest.raises(InputError, match="do not match"):
        MessageSpec(0x01, BallMeasurement, "platform->pc", True, (Field("x", "h", "x"),))


def test_message_encoder_stamps_and_wraps_sequence_numbers():
    enc = MessageEncoder(first_seq=254)
    d = MessageDecoder()
    out = d.feed(b"".join(enc.encode(ServoSetpoints(angles=(0.0,) * 6)) for _ in range(4)))
    assert [m.seq for m in out] == [254, 255, 0, 1]
    assert d.counters.missing == 0 and d.counters.seq_jumps == 0


def test_configuration_defaults_carry_the_version():
    assert Configuration().version == PROTOCOL_VERSION == 2
    assert Acknowledgement(acked_type=0x43, acked_seq=0).version == PROTOCOL_VERSION


# --- Decoder counters ----------------------------------------------------------------------
def _framed_body(body: bytes) -> bytes:
    """A frame with a correct CRC around arbitrary header and payload bytes."""
    return encode(body + crc16(body).to_bytes(2, "big"))


def test_decoder_counts_each_kind_of_bad_frame():
    good = encode_message(BallMeasurement(timestamp_us=1, x=0.0, y=0.0, contact=True))
    body = encode_body(BallMeasurement(timestamp_us=1, x=0.0, y=0.0, contact=True))
    flipped = bytearray(body)
    flipped[5] ^= 0x10
    bad = {
        "crc_errors": encode(bytes(flipped)),
        "unknown_type": _framed_body(b"\x00" + body[1:-2]),
        "bad_length": _framed_body(body[:-3]),  # valid CRC, one payload byte short
        "bad_value": _framed_body(body[:-3] + b"\x04"),  # reserved flag bit 2
    }
    ack = encode_body(Acknowledgement(acked_type=0x43, acked_seq=0))
    bad_status = _framed_body(ack[:5] + b"\x09" + ack[6:-2])  # status 9 is not a Status
    short = encode(b"\x4d\x00\x01")
    d = MessageDecoder()
    stream = good + b"".join(f + good for f in bad.values()) + bad_status + good + short + good
    out = d.feed(stream)
    assert len(out) == 7 and all(m == out[0] for m in out)
    c = d.counters
    assert (c.crc_errors, c.unknown_type, c.bad_length, c.bad_value) == (1, 1, 2, 2)
    assert c.messages == 7
    summary = d.summary()
    assert summary["frames"] == 13 and summary["messages"] == 7 and summary["bad_length"] == 2


def test_oversize_and_bad_escape_frames_are_dropped_at_the_slip_layer():
    good = encode_message(BallMeasurement(timestamp_us=1, x=0.0, y=0.0, contact=True))
    d = MessageDecoder()
    out = d.feed(good + encode(b"\x4d" * (MAX_MESSAGE_SIZE + 1)) + b"\xc0\x4d\xdb\x00\xc0" + good)
    assert len(out) == 2
    assert d.slip.dropped_oversize == 1 and d.slip.dropped_bad_escape == 1


def test_sequence_gaps_are_counted():
    d = MessageDecoder()
    m = BallMeasurement(timestamp_us=0, x=0.0, y=0.0, contact=True)
    seqs = [10, 11, 14, 15, 15, 200, 201, 0]  # 2 lost, a duplicate, a restart, 54 lost
    d.feed(b"".join(encode_message(replace(m, seq=s)) for s in seqs))
    assert d.counters.missing == 2 + 54
    assert d.counters.seq_jumps == 2


# --- Fuzzing -------------------------------------------------------------------------------
special = st.sampled_from([b"\xc0", b"\xdb", b"\xdc", b"\xdd", b"\x4d", b"\x53"])
noise = st.lists(st.one_of(st.binary(max_size=10), special), max_size=6).map(b"".join)


def _valid_frames(stream: bytes) -> list[bytes]:
    """The CRC-valid SLIP payloads of a stream (an independent look at what it holds)."""
    return [f for f in SlipDecoder(MAX_MESSAGE_SIZE).feed(stream) if len(f) >= 4
            and crc16(f) == 0]


@settings(max_examples=400)
@given(st.one_of(st.binary(max_size=300),
                 st.lists(st.one_of(noise, messages.map(encode_message)),
                          max_size=12).map(b"".join)))
def test_fuzz_arbitrary_streams_never_raise_nor_return_a_bad_message(stream):
    d = MessageDecoder()
    out = d.feed(stream)
    valid = _valid_frames(stream)
    bodies = [encode_body(m) for m in out]
    # Every returned message is, byte for byte, a frame of the stream whose CRC checks.
    it = iter(valid)
    assert all(any(b == f for f in it) for b in bodies)
    c = d.counters
    assert c.messages == len(out)
    assert d.slip.frames == c.messages + c.crc_errors + c.unknown_type + c.bad_length + \
        c.bad_value


@settings(max_examples=300)
@given(st.lists(st.tuples(noise, messages), max_size=8), noise,
       st.lists(st.integers(min_value=0), max_size=20))
def test_fuzz_every_valid_frame_in_noise_is_recovered(pairs, trailing, cuts):
    # Noise between frames, END bytes or not, never costs a frame (each frame carries its own
    # leading and trailing END). Noise pieces that happen to pass the CRC (2**-16 per piece
    # of the right type and length) would be extra messages; they must be in the stream.
    stream = b"".join(n + encode_message(m) for n, m in pairs) + trailing
    expected = [m for _, m in pairs]
    whole = MessageDecoder().feed(stream)
    it = iter(whole)
    assert all(any(m == q for q in it) for m in expected)
    extras = list(whole)
    for m in expected:
        extras.remove(m)
    assert all(encode_message(m)[1:-1] in stream for m in extras)
    # Same result whatever the chunking, byte by byte included.
    chunked, bytewise = MessageDecoder(), MessageDecoder()
    points = sorted({0, len(stream), *(c % (len(stream) + 1) for c in cuts)})
    out_chunked = [m for a, b in pairwise(points)
                   for m in chunked.feed(stream[a:b])]
    out_bytewise = [m for i in range(len(stream)) for m in bytewise.feed(stream[i : i + 1])]
    assert out_chunked == out_bytewise == whole
    assert chunked.summary() == bytewise.summary()


@settings(max_examples=300)
@given(st.lists(messages, min_size=1, max_size=6), st.data())
def test_fuzz_a_corrupted_frame_costs_only_itself(items, data):
    frames = [encode_message(m) for m in items]
    k = data.draw(st.integers(0, len(frames) - 1))
    raw = bytearray(frames[k])
    i = data.draw(st.integers(1, len(raw) - 2))  # a byte between the frame's ENDs
    raw[i] = data.draw(st.integers(0, 255).filter(lambda v: v != raw[i]))
    corrupted = b"".join(frames[:k]) + bytes(raw) + b"".join(frames[k + 1 :])
    out = MessageDecoder().feed(corrupted)
    intact = items[:k] + items[k + 1 :]
    it = iter(out)
    assert all(any(m == q for q in it) for m in intact)
    # The corrupted frame never decodes to its original message; anything else returned is a
    # CRC-valid frame that is really in the corrupted stream.
    extras = list(out)
    for m in intact:
        extras.remove(m)
    assert items[k] not in extras or items.count(items[k]) > 1
    assert all(encode_message(m)[1:-1] in corrupted for m in extras)


# --- Line budget ---------------------------------------------------------------------------
# The same content with floats: time stamp, x and y as float64 (float32) and a flags byte;
# six float64 (float32) angles; both with the 2-byte header and the CRC.
FLOAT64 = {"from": struct.calcsize("<BBdddB") + 2, "to": struct.calcsize("<BB6d") + 2}
FLOAT32 = {"from": struct.calcsize("<BBfffB") + 2, "to": struct.calcsize("<BB6f") + 2}


def test_floats_both_ways_at_115200_exceed_the_tick():
    assert (FLOAT64["from"], FLOAT64["to"], FLOAT32["from"], FLOAT32["to"]) == (29, 52, 17, 28)
    b = line_budget(115200, from_platform=[FLOAT64["from"]], to_platform=[FLOAT64["to"]],
                    escaping="typical")
    assert b.line_time == pytest.approx((32 + 55) * 10 / 115200)  # 7.55 ms
    assert b.line_time > 5e-3 and not b.fits
    with pytest.raises(InputError, match=r"7\.552 ms.*needs at least 174000 baud "
                                          r"\(e\.g\. 230400\)"):
        check_line_budget(115200, from_platform=[FLOAT64["from"]], to_platform=[FLOAT64["to"]],
                          escaping="typical")
    # float32 only fits when nothing is escaped; its worst case takes 8.16 ms.
    b32 = line_budget(115200, from_platform=[FLOAT32["from"]], to_platform=[FLOAT32["to"]])
    assert b32.line_time == pytest.approx(94 * 10 / 115200) and b32.line_time > 5e-3


def test_the_integer_layout_fits():
    typical = check_line_budget(115200, escaping="typical")
    assert (typical.from_platform_bytes, typical.to_platform_bytes) == (18, 21)
    assert typical.line_time == pytest.approx(39 * 10 / 115200)  # 3.39 ms
    assert typical.spare == pytest.approx(5e-3 - 39 * 10 / 115200)
    # The worst case (every byte escaped: 32 + 38 bytes = 6.08 ms) does not fit at 115200 ...
    with pytest.raises(InputError) as err:
        check_line_budget(115200)
    text = str(err.value)
    for piece in ("115200 baud", "200 Hz", "5.000 ms per tick", "platform->PC 32 B = 2.778 ms",
                  "PC->platform 38 B = 3.299 ms", "line 6.076 ms", "needs at least 140000 baud",
                  "230400"):
        assert piece in text
    # ... and fits from 230400 baud on, with almost 2 ms to spare.
    worst = check_line_budget(230400)
    assert worst.line_time == pytest.approx(70 * 10 / 230400) and worst.spare > 1.9e-3
    assert line_budget(115200).min_baud == pytest.approx(140000)


def test_line_budget_reserve_rate_and_bad_input():
    # A 2 ms computation reserve: typical 115200 no longer fits.
    with pytest.raises(InputError, match=r"reserve 2\.000 ms"):
        check_line_budget(115200, escaping="typical", reserve=2e-3)
    check_line_budget(460800, reserve=3.4e-3)
    with pytest.raises(InputError, match="reserve alone"):
        check_line_budget(1000000, reserve=6e-3)
    # 500 Hz at 230400 is too fast even without escapes.
    with pytest.raises(InputError, match="500 Hz"):
        check_line_budget(230400, rate_hz=500.0)
    assert line_budget(115200, escaping="none").line_time == pytest.approx(37 * 10 / 115200)
    for kwargs in ({"baud": 0}, {"baud": 9600.5}, {"baud": 9600, "rate_hz": 0.0},
                   {"baud": 9600, "reserve": -1.0}, {"baud": 9600, "to_platform": [-3]},
                   {"baud": 9600, "escaping": "random"}):
        with pytest.raises(InputError):
            line_budget(**kwargs)


# --- Documentation -------------------------------------------------------------------------
def test_protocol_md_has_the_generated_tables():
    text = PROTOCOL_MD.read_text(encoding="utf-8")
    assert P.layout_markdown() in text, "regenerate with: python -m stewart.hil.protocol"
    assert P.budget_markdown() in text, "regenerate with: python -m stewart.hil.protocol"
    assert "0x29B1" in text and "0x1021" in text
    assert "c0 4d 07 40 e2 01 00 d2 04 78 ec 84 03 01 be eb c0" in text
