"""SLIP codec: encoding, the incremental decoder's rules and counters, fuzzing, sliplib."""

from __future__ import annotations

import os
import sys
from itertools import pairwise

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stewart.exceptions import InputError
from stewart.hil.protocol.slip import (
    DEFAULT_MAX_PAYLOAD,
    END,
    ESC,
    ESC_END,
    ESC_ESC,
    SlipDecoder,
    encode,
    framed_size,
)

C0, DB, DC, DD = 0xC0, 0xDB, 0xDC, 0xDD


# --- An independent reference: the RFC's receive loop, one byte at a time, non-incremental ---
def reference_decode(stream: bytes, cap: int) -> list[bytes]:
    """Frames the decoder must return for a whole ``stream`` (RFC 1055 recv_packet + rules)."""
    out: list[bytes] = []
    synced = False
    frame = bytearray()
    bad = False
    escaped = False
    for byte in stream:
        if byte == C0:
            if synced and frame and not bad and not escaped and len(frame) <= cap:
                out.append(bytes(frame))
            synced = True
            frame, bad, escaped = bytearray(), False, False
            continue
        if not synced:
            continue
        if escaped:
            escaped = False
            if byte == DC:
                frame.append(C0)
            elif byte == DD:
                frame.append(DB)
            else:
                bad = True
        elif byte == DB:
            escaped = True  # judged by the next byte; an END next makes the frame bad
        else:
            frame.append(byte)
    return out


def feed_in_chunks(decoder: SlipDecoder, stream: bytes, cuts: list[int]) -> list[bytes]:
    out: list[bytes] = []
    points = sorted({0, len(stream), *(c % (len(stream) + 1) for c in cuts)})
    for a, b in pairwise(points):
        out.extend(decoder.feed(stream[a:b]))
    return out


def feed_bytewise(decoder: SlipDecoder, stream: bytes) -> list[bytes]:
    out: list[bytes] = []
    for i in range(len(stream)):
        out.extend(decoder.feed(stream[i : i + 1]))
    return out


def counts(d: SlipDecoder) -> tuple[int, int, int, int, int]:
    return (d.frames, d.dropped_bad_escape, d.dropped_oversize, d.bytes_discarded, d.pending)


# --- Encoding ------------------------------------------------------------------------------
def test_encode_known_frames():
    assert END == b"\xc0" and ESC == b"\xdb" and ESC_END == b"\xdc" and ESC_ESC == b"\xdd"
    assert encode(b"") == b"\xc0\xc0"
    assert encode(b"abc") == b"\xc0abc\xc0"
    assert encode(b"\xc0") == b"\xc0\xdb\xdc\xc0"
    assert encode(b"\xdb") == b"\xc0\xdb\xdd\xc0"
    # ESC is escaped before END, so END's escape is not escaped again.
    assert encode(b"\xdb\xc0\xdc\xdd") == b"\xc0\xdb\xdd\xdb\xdc\xdc\xdd\xc0"
    assert encode(bytearray(b"x")) == encode(memoryview(b"x")) == b"\xc0x\xc0"


@given(st.binary(max_size=300))
def test_encoded_size_within_framed_bounds(payload):
    n = len(payload)
    frame = encode(payload)
    assert framed_size(n, "none") <= len(frame) <= framed_size(n, "worst")
    assert frame[0] == C0 and frame[-1] == C0 and C0 not in frame[1:-1]


def test_framed_size():
    assert framed_size(15, "worst") == 32
    assert framed_size(15, "typical") == 18
    assert framed_size(128, "typical") == 131
    assert framed_size(129, "typical") == 133
    assert framed_size(15, "none") == 17
    assert len(encode(b"\xc0" * 15)) == framed_size(15, "worst")
    with pytest.raises(InputError, match="escaping"):
        framed_size(3, "best")


# --- Round trips ---------------------------------------------------------------------------
payloads = st.lists(st.binary(min_size=1, max_size=60), max_size=12)


@given(payloads, st.lists(st.integers(min_value=0), max_size=20))
def test_round_trip_any_chunking(items, cuts):
    stream = b"".join(encode(p) for p in items)
    d = SlipDecoder()
    assert feed_in_chunks(d, stream, cuts) == items
    assert d.frames == len(items)
    assert (d.dropped_bad_escape, d.dropped_oversize, d.bytes_discarded, d.pending) == (0,) * 4


def test_back_to_back_and_single_end_frames():
    # Our frames (leading and trailing END) and RFC-minimal ones (trailing END only) both decode.
    stream = encode(b"one") + encode(b"two") + b"three\xc0" + b"\xc0\xc0\xc0" + b"four\xc0"
    d = SlipDecoder()
    assert d.feed(stream) == [b"one", b"two", b"three", b"four"]
    assert d.bytes_discarded == 0


def test_accepts_bytearray_and_memoryview():
    frame = encode(b"\x01\xc0\x02")
    assert SlipDecoder().feed(bytearray(frame)) == [b"\x01\xc0\x02"]
    assert SlipDecoder().feed(memoryview(frame)) == [b"\x01\xc0\x02"]
    assert all(type(p) is bytes for p in SlipDecoder().feed(bytearray(frame + frame)))


# --- The receiver's rules ------------------------------------------------------------------
def test_garbage_before_the_first_end_is_dropped_and_counted():
    d = SlipDecoder()
    assert d.feed(b"noise without the delimiter") == []
    assert not d.synced and d.bytes_discarded == 27
    # Switched on mid-frame: the tail of a frame and its END are dropped, the next is whole.
    tail_of_frame = b"\x10\x20\xdb\xdc\x30"
    assert d.feed(tail_of_frame + encode(b"hello")) == [b"hello"]
    assert d.synced and d.bytes_discarded == 27 + len(tail_of_frame)
    assert d.frames == 1


@given(st.binary(max_size=50).filter(lambda b: C0 not in b), payloads)
def test_garbage_without_end_before_frames(garbage, items):
    d = SlipDecoder()
    stream = garbage + b"".join(encode(p) for p in items)
    assert feed_bytewise(d, stream) == items
    assert d.bytes_discarded == len(garbage)


def test_bad_escapes_are_counted_and_dropped():
    d = SlipDecoder()
    good = encode(b"ok")
    bad_frames = [
        b"\xc0a\xdbxb\xc0",  # ESC followed by an ordinary byte
        b"\xc0a\xdb\xdb\xdc\xc0",  # ESC ESC
        b"\xc0ab\xdb\xc0",  # ESC as the last byte: the END still ends the frame
        b"\xc0\xdb\xc0",  # a lone ESC
    ]
    stream = good + b"".join(f + good for f in bad_frames)
    assert d.feed(stream) == [b"ok"] * 5
    assert d.dropped_bad_escape == 4
    assert d.bytes_discarded == sum(len(f) - 2 for f in bad_frames)
    # The same byte by byte.
    d2 = SlipDecoder()
    assert feed_bytewise(d2, stream) == [b"ok"] * 5
    assert counts(d2) == counts(d)


def test_the_tricky_escape_order_is_rejected():
    # ESC ESC ESC_END ESC_ESC: naive "remove valid pairs, then look for ESC" would accept it.
    d = SlipDecoder()
    assert d.feed(b"\xc0\xdb\xdb\xdc\xdd\xc0") == []
    assert d.dropped_bad_escape == 1
    # ESC_ESC followed by a literal DC: must decode to DB DC, not to C0.
    assert d.feed(encode(b"\xdb\xdc")) == [b"\xdb\xdc"]


def test_oversize_frames_are_counted_dropped_and_never_buffered():
    cap = 16
    d = SlipDecoder(max_payload=cap)
    assert d.feed(encode(b"x" * cap)) == [b"x" * cap]  # exactly the cap: accepted
    assert d.feed(encode(b"\xc0" * cap)) == [b"\xc0" * cap]  # 2 cap escaped bytes: accepted
    assert d.feed(encode(b"x" * (cap + 1))) == []  # decoded length over the cap
    assert d.dropped_oversize == 1
    # A huge frame fed in pieces: memory stays bounded, it is counted once.
    d.feed(b"\xc0")
    for _ in range(1000):
        assert d.feed(b"y" * 7) == []
        assert d.pending <= 2 * cap
    assert d.dropped_oversize == 2
    assert d.feed(b"\xc0" + encode(b"after")) == [b"after"]
    assert d.dropped_oversize == 2
    assert d.bytes_discarded == (cap + 1) + 7000
    assert d.frames == 3


def test_truncated_frame_costs_only_itself():
    # A frame that lost its end (and its trailing END) is ended by the next frame's leading
    # END: SLIP delivers the shorter piece (the message layer rejects it) and the next frame.
    first, second = encode(b"first frame"), encode(b"second")
    d = SlipDecoder()
    assert d.feed(first[:6] + second) == [b"first", b"second"]
    # Losing only the trailing END loses nothing, thanks to the leading END.
    d = SlipDecoder()
    assert d.feed(first[:-1] + second) == [b"first frame", b"second"]


def test_partial_frame_is_kept_until_its_end():
    d = SlipDecoder()
    frame = encode(b"\x01\x02\xdb\x03")
    assert d.feed(frame[:4]) == []
    assert d.pending == 3
    assert d.feed(frame[4:]) == [b"\x01\x02\xdb\x03"]
    assert d.pending == 0


def test_reset_waits_for_a_new_end():
    d = SlipDecoder()
    d.feed(b"\xc0abc")
    d.reset()
    assert d.feed(b"def\xc0" + encode(b"g")) == [b"g"]
    assert d.bytes_discarded == 6  # "abc" dropped by the reset, "def" before the new END
    d.reset_counters()
    assert counts(d) == (0, 0, 0, 0, 0)


def test_bad_max_payload():
    with pytest.raises(InputError):
        SlipDecoder(max_payload=0)
    assert SlipDecoder().max_payload == DEFAULT_MAX_PAYLOAD == 1006


# --- Fuzzing -------------------------------------------------------------------------------
# Streams biased towards the special bytes, so escapes and delimiters appear often.
special = st.sampled_from([b"\xc0", b"\xdb", b"\xdc", b"\xdd", b"\xdb\xdc", b"\xdb\xdd"])
streams = st.lists(st.one_of(st.binary(max_size=12), special), max_size=40).map(b"".join)


@settings(max_examples=300)
@given(st.one_of(streams, st.binary(max_size=400)), st.lists(st.integers(min_value=0),
                                                               max_size=30),
       st.integers(min_value=1, max_value=24))
def test_fuzz_matches_the_reference_for_any_chunking(stream, cuts, cap):
    whole = SlipDecoder(max_payload=cap)
    out_whole = whole.feed(stream)
    assert out_whole == reference_decode(stream, cap)
    chunked = SlipDecoder(max_payload=cap)
    assert feed_in_chunks(chunked, stream, cuts) == out_whole
    bytewise = SlipDecoder(max_payload=cap)
    assert feed_bytewise(bytewise, stream) == out_whole
    assert counts(whole) == counts(chunked) == counts(bytewise)
    # Accounting: every non-END byte was delivered (escaped), discarded or is pending.
    delivered = sum(len(encode(p)) - 2 for p in out_whole)
    non_end = len(stream) - stream.count(b"\xc0")
    assert non_end == delivered + whole.bytes_discarded + whole.pending
    assert all(len(p) <= cap for p in out_whole)


noise = st.lists(st.one_of(st.binary(max_size=10), special), max_size=5).map(b"".join)


@settings(max_examples=200)
@given(st.lists(st.tuples(noise, st.binary(min_size=1, max_size=40)), max_size=8), noise)
def test_frames_in_noise_are_all_recovered(pairs, trailing):
    # Noise between frames, END bytes included, never costs a frame: each frame brings its
    # own leading and trailing END. Noise pieces come out as extra frames (or are dropped);
    # the message layer's CRC rejects them.
    stream = b"".join(n + encode(p) for n, p in pairs) + trailing
    out = SlipDecoder().feed(stream)
    it = iter(out)
    assert all(any(p == q for q in it) for _, p in pairs)  # the frames, as a subsequence


def test_reference_agrees_on_examples():
    assert reference_decode(b"x\xc0a\xdb\xdcb\xc0\xc0\xdbq\xc0", 10) == [b"a\xc0b"]
    assert reference_decode(b"\xc0abc", 10) == []


# --- Cross-check against sliplib (installed by hand, not a dependency) ---------------------
_SLIPLIB_PATH = os.environ.get("STEWART_SLIPLIB_PATH", "/tmp/sliplib")
if os.path.isdir(_SLIPLIB_PATH) and _SLIPLIB_PATH not in sys.path:
    sys.path.append(_SLIPLIB_PATH)
try:
    import sliplib
except ImportError:  # pragma: no cover - depends on the machine
    sliplib = None

needs_sliplib = pytest.mark.skipif(sliplib is None, reason="sliplib is not importable "
                                   "(pip install --target /tmp/sliplib sliplib)")


@needs_sliplib
@given(st.binary(max_size=200))
def test_encoding_matches_sliplib(payload):
    assert encode(payload) == b"\xc0" + sliplib.encode(payload) + b"\xc0"
    assert sliplib.decode(encode(payload)[1:-1]) == payload


@needs_sliplib
@given(st.lists(st.binary(min_size=1, max_size=60), max_size=10))
def test_decoding_valid_streams_matches_sliplib(items):
    stream = b"".join(encode(p) for p in items)
    driver = sliplib.Driver()
    driver.receive(stream + b"x")  # not empty: sliplib takes b"" as the end of the stream
    theirs = []
    while msg := driver.get(block=False):  # None: no more packets
        theirs.append(msg)
    assert SlipDecoder().feed(stream) == theirs == items
