"""The firmware's codec against the PC's: the same random messages, byte for byte, both ways.

``fw_codec`` runs the core's encoder and decoder (``hil/firmware/core``) on stdin/stdout;
hypothesis draws messages and byte streams, ``hil/protocol/`` is the independent truth.
"""

from __future__ import annotations

import subprocess

import pytest
from fw_project import (
    ANGLE_SCALE,
    POSITION_SCALE,
    Acknowledgement,
    BallMeasurement,
    Configuration,
    MessageDecoder,
    ServoSetpoints,
    Status,
    encode_body,
    encode_message,
)
from hypothesis import given
from hypothesis import strategies as st


class Codec:
    def __init__(self, path) -> None:
        self.proc = subprocess.Popen([str(path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     text=True, bufsize=1)

    def ask(self, line: str) -> list[str]:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        out = []
        while (got := self.proc.stdout.readline().rstrip("\n")) != ".":
            assert got and not got.startswith("ERROR"), got
            out.append(got)
        return out

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(5)


@pytest.fixture(scope="module")
def codec(firmware_host):
    c = Codec(firmware_host / "fw_codec")
    yield c
    c.close()


u8, u16, u32 = st.integers(0, 0xFF), st.integers(0, 0xFFFF), st.integers(0, 0xFFFFFFFF)
i16 = st.integers(-0x8000, 0x7FFF)

# Wire integers of each message: (type letter, fields in fw_codec's order).
measurements = st.tuples(st.just("M"), u8, u32, i16, i16, u16, st.integers(0, 3))
setpoints = st.tuples(st.just("S"), u8, u8, st.integers(0, 1), *[i16] * 6)
configurations = st.tuples(st.just("C"), u8, u8, st.integers(0, 3), u16, u16, u8, u16, u16, u16)
acks = st.tuples(st.just("A"), u8, u8, u8, u8, st.sampled_from([int(s) for s in Status]),
                 st.integers(0, 3), u16, u32)
messages = st.one_of(measurements, setpoints, configurations, acks)


def to_python(w: tuple):
    """The PC's message for wire integers ``w``."""
    kind, seq = w[0], w[1]
    if kind == "M":
        _, _, ts, x, y, p, fl = w
        return BallMeasurement(seq=seq, timestamp_us=ts, x=x * POSITION_SCALE,
                               y=y * POSITION_SCALE, pressure=p, contact=bool(fl & 1),
                               servos_enabled=bool(fl & 2))
    if kind == "S":
        return ServoSetpoints(seq=seq, reply_to=w[2], reply=bool(w[3]),
                              angles=tuple(a * ANGLE_SCALE for a in w[4:]))
    if kind == "C":
        _, _, ver, fl, rate, srate, os_, th, settle, wd = w
        return Configuration(seq=seq, version=ver, servos_enabled=bool(fl & 1),
                             streaming=bool(fl & 2), measurement_rate_hz=rate,
                             servo_rate_hz=srate, film_oversampling=os_,
                             film_contact_threshold=th, film_settle_us=settle, watchdog_ms=wd)
    _, _, ver, at, aseq, status, fl, rx, ts = w
    return Acknowledgement(seq=seq, version=ver, acked_type=at, acked_seq=aseq,
                           status=Status(status), servos_enabled=bool(fl & 1),
                           streaming=bool(fl & 2), rx_errors=rx, timestamp_us=ts)


def to_wire(m) -> tuple:
    """Wire integers of a decoded PC message (the inverse of :func:`to_python`)."""
    if isinstance(m, BallMeasurement):
        return ("M", m.seq, m.timestamp_us, round(m.x / POSITION_SCALE),
                round(m.y / POSITION_SCALE), m.pressure,
                int(m.contact) | int(m.servos_enabled) << 1)
    if isinstance(m, ServoSetpoints):
        return ("S", m.seq, m.reply_to, int(m.reply),
                *(round(a / ANGLE_SCALE) for a in m.angles))
    if isinstance(m, Configuration):
        return ("C", m.seq, m.version, int(m.servos_enabled) | int(m.streaming) << 1,
                m.measurement_rate_hz, m.servo_rate_hz, m.film_oversampling,
                m.film_contact_threshold, m.film_settle_us, m.watchdog_ms)
    return ("A", m.seq, m.version, m.acked_type, m.acked_seq, int(m.status),
            int(m.servos_enabled) | int(m.streaming) << 1, m.rx_errors, m.timestamp_us)


def parse(line: str) -> tuple:
    kind, *fields = line.split()
    return (kind, *(int(f) for f in fields))


@given(w=messages)
def test_every_message_encodes_to_the_same_bytes(codec, w):
    (frame,) = codec.ask("E " + " ".join(str(v) for v in w))
    assert frame.split()[1] == encode_message(to_python(w)).hex()


def _chunk(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts}) if data else []
    out, last = [], 0
    for p in [*points, len(data)]:
        out.append(data[last:p])
        last = p
    return [c for c in out if c]


# A received stream: whole frames of random messages, and the damage a line does to them.
pieces = st.one_of(
    messages.map(lambda w: ("frame", w)),
    st.tuples(messages, st.integers(0, 200), st.integers(0, 7)).map(lambda t: ("flip", t)),
    st.binary(min_size=1, max_size=40).map(lambda b: ("junk", b)),
    st.sampled_from([b"\xc0", b"\xdb", b"\xc0\xc0", b"\xdb\xdc", b"\xdb\x01\xc0"]).map(
        lambda b: ("junk", b)),
    st.integers(19, 60).map(lambda n: ("long", n)),
    messages.map(lambda w: ("truncated", w)),
)


def build(stream: list) -> bytes:
    out = bytearray()
    for kind, v in stream:
        if kind == "frame":
            out += encode_message(to_python(v))
        elif kind == "flip":
            w, i, bit = v
            frame = bytearray(encode_message(to_python(w)))
            frame[1 + i % (len(frame) - 2)] ^= 1 << bit
            out += frame
        elif kind == "junk":
            out += v
        elif kind == "long":  # a frame longer than any message: dropped as oversize
            out += b"\xc0" + bytes(range(1, v + 1)) + b"\xc0"
        else:  # a frame that lost its last bytes
            frame = encode_message(to_python(v))
            out += frame[: len(frame) // 2] + b"\xc0"
    return bytes(out)


@given(stream=st.lists(pieces, min_size=1, max_size=25),
       cuts=st.lists(st.integers(0, 10_000), max_size=8))
def test_decoders_agree_on_any_stream(codec, stream, cuts):
    data = build(stream)
    py = MessageDecoder()
    expected = [to_wire(m) for m in py.feed(data)]
    codec.ask("R")
    got = []
    for part in _chunk(data, cuts):  # the C decoder gets the stream in other pieces
        got += [parse(line) for line in codec.ask("D " + part.hex())]
    assert got == expected
    (counters,) = codec.ask("K")
    s = py.summary()
    names = ["frames", "dropped_bad_escape", "dropped_oversize", "bytes_discarded",
             "messages", "crc_errors", "unknown_type", "bad_length", "bad_value", "missing",
             "seq_jumps"]
    assert dict(zip(names, parse(counters)[1:], strict=True)) == {n: s[n] for n in names}


def test_protocol_md_example_frames(codec):
    """The four example frames of PROTOCOL.md, decoded by the firmware."""
    from fw_project import HIL_DIR

    text = (HIL_DIR / "PROTOCOL.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith("| `") and "| `c0" in line]
    assert len(rows) == 4
    codec.ask("R")
    for row in rows:
        frame = bytes.fromhex(row.split("| `")[2].strip(" `|").replace(" ", ""))
        (line,) = codec.ask("D " + frame.hex())
        assert encode_body(to_python(parse(line))) == frame[1:-1]
