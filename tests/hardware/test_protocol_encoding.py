"""The wire protocol: CRC, COBS, messages, the stream reader, and the fuzzed decoder."""

from __future__ import annotations

import re
import struct
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from servolab.hardware import protocol as pr
from servolab.hardware.lab_errors import ProtocolError

DOC = Path(__file__).resolve().parents[2] / "docs" / "protocol.md"

# Hypothesis: fixed seed, so that the (rare, by design 2^-16) CRC collision a random
# mutation of a COBS code byte could produce cannot make the suite flaky; see
# test_mutated_frames_are_rejected.
FUZZ = settings(
    max_examples=400, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)

u8, u16, u32 = (st.integers(0, 2**b - 1) for b in (8, 16, 32))
i16, i32 = st.integers(-(2**15), 2**15 - 1), st.integers(-(2**31), 2**31 - 1)
messages = st.one_of(
    st.builds(pr.Hello, u8),
    st.builds(pr.Arm, u16),
    st.builds(pr.Command, u32, i16),
    st.just(pr.Disarm()),
    st.builds(pr.Info, u8, u32, u32, u16, u16, st.binary(min_size=16, max_size=16)),
    st.builds(pr.Telemetry, u32, u32, i32, i16, u32, u8, u16, u16, u16),
)


# -- CRC and COBS ---------------------------------------------------------------------
def test_crc_check_value():
    assert pr.crc16(b"123456789") == 0x29B1
    assert pr.crc16(b"") == 0xFFFF


def _crc_bitwise(data: bytes) -> int:
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


@given(st.binary(max_size=80))
def test_crc_table_matches_the_bitwise_definition(data):
    assert pr.crc16(data) == _crc_bitwise(data)


@pytest.mark.parametrize(
    ("raw", "enc"),
    [
        (b"", b"\x01"),
        (b"\x00", b"\x01\x01"),
        (b"\x00\x00", b"\x01\x01\x01"),
        (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
        (b"\x11\x00", b"\x02\x11\x01"),
    ],
)
def test_cobs_examples(raw, enc):
    assert pr.cobs_encode(raw) == enc
    assert pr.cobs_decode(enc) == raw


@given(st.binary(max_size=600))
def test_cobs_round_trip_and_no_zero(data):
    enc = pr.cobs_encode(data)
    assert 0 not in enc
    assert pr.cobs_decode(enc) == data
    assert len(enc) <= len(data) + 1 + len(data) // 254


@pytest.mark.parametrize("bad", [b"", b"\x05\x01", b"\x02\x00", b"\x03\x11"])
def test_cobs_rejects_malformed(bad):
    with pytest.raises(ProtocolError) as info:
        pr.cobs_decode(bad)
    assert info.value.kind == "cobs"


# -- messages -------------------------------------------------------------------------
@given(messages)
def test_message_round_trip(msg):
    frame = msg.frame()
    assert frame.endswith(b"\x00") and 0 not in frame[:-1]
    assert len(frame) <= pr.MAX_ENCODED + 1
    assert pr.decode(frame[:-1]) == msg


def test_message_sizes_are_the_documented_ones():
    sizes = {cls.__name__: struct.calcsize(cls.FORMAT) for cls in pr.ALL_MESSAGES.values()}
    assert sizes == {
        "Hello": 1, "Arm": 2, "Command": 6, "Disarm": 0, "Status": 0,
        "Info": 29, "Telemetry": 25, "Counters": 10,
    }  # fmt: skip
    assert len(pr.Telemetry().frame()) == 30  # what docs/protocol.md quotes for the UART


def test_documented_conformance_vectors():
    """The table of docs/protocol.md section 11: payload, CRC and wire bytes agree."""
    rows = re.findall(
        r"^\| [A-Z][^|]*\| `([0-9a-f ]+)` \| `([0-9A-F]{4})` \| `([0-9a-f ]+)` \|$",
        DOC.read_text(),
        flags=re.MULTILINE,
    )
    assert len(rows) == 12
    seen = set()
    for payload_hex, crc_hex, wire_hex in rows:
        payload, wire = bytes.fromhex(payload_hex), bytes.fromhex(wire_hex)
        assert pr.crc16(payload) == int(crc_hex, 16)
        assert pr.encode_frame(payload) == wire
        msg = pr.decode(wire[:-1])
        assert msg.payload() == payload
        seen.add(type(msg))
    assert seen == set(pr.ALL_MESSAGES.values())


def test_telemetry_vector_fields():
    m = pr.decode(
        bytes.fromhex(
            "02 82 01 03 04 d3 0a bc 72 30 ff ff ef 1f f6 3c 01 04 04 d2 19 01 01 02 01 01 03 28 ee"
        )
    )
    assert m == pr.Telemetry(
        seq=1235,
        time_us=12_350_000,
        count=-4321,
        applied_mv=-2500,
        cmd_seq=1234,
        flags=pr.FLAG_ARMED | pr.FLAG_HANDSHAKE | pr.FLAG_COMMAND,
        bad_crc=1,
    )


def test_version_and_flag_bits_are_the_documented_ones():
    """Protocol 2's version byte and the six flag bits of section 5."""
    assert pr.PROTOCOL_VERSION == 2
    bits = [pr.FLAG_ARMED, pr.FLAG_WATCHDOG_TRIPPED, pr.FLAG_SATURATED, pr.FLAG_HANDSHAKE]
    bits += [pr.FLAG_COMMAND, pr.FLAG_ARM_REJECTED]
    assert bits == [1 << i for i in range(6)]
    assert pr.watchdog_range(10_000) == (20, 10_000)
    assert pr.watchdog_range(20_000) == (40, 10_000)  # two periods of 20 ms
    assert pr.watchdog_range(10_500) == (21, 10_000)  # rounded up


@given(st.integers(0, 2**32 - 1), st.integers(-(2**31), 2**31 - 1))
def test_seq_diff_is_the_modular_difference(b, d):
    a = (b + d) % 2**32
    assert pr.seq_diff(a, b) == d


def test_a_16_character_name_has_no_terminator():
    full = pr.Info(name=b"0123456789abcdef")
    assert pr.decode(full.frame()[:-1]).device_name == "0123456789abcdef"
    assert pr.Info(name=b"emu".ljust(16, b"\0")).device_name == "emu"


def test_decode_errors_have_the_right_kind():
    good = pr.Command(7, 1000).frame()[:-1]
    cases = {
        "crc": pr.cobs_encode(pr.Command(7, 1000).payload() + b"\x00\x00"),
        "type": pr.encode_frame(b"\x7f\x01")[:-1],  # unknown type, valid CRC
        "cobs": good[:-1],  # cut short
    }
    wrong_len = pr.encode_frame(pr.Command(7, 1).payload() + b"\x00")[:-1]
    for kind, frame in [*cases.items(), ("type", wrong_len)]:
        with pytest.raises(ProtocolError) as info:
            pr.decode(frame)
        assert info.value.kind == kind, frame
    with pytest.raises(ProtocolError, match="unknown"):
        pr.decode(pr.Telemetry().frame()[:-1], accept=pr.HOST_TO_DEVICE)


def test_payload_size_is_checked():
    with pytest.raises(ValueError):
        pr.encode_frame(b"")
    with pytest.raises(ValueError):
        pr.encode_frame(bytes(pr.MAX_PAYLOAD + 1))
    with pytest.raises(ProtocolError):
        pr.decode_frame(b"\x01" * (pr.MAX_ENCODED + 1))


# -- the stream reader ----------------------------------------------------------------
@given(st.lists(messages, min_size=1, max_size=12), st.data())
def test_reader_reassembles_frames_across_any_chunking(msgs, data):
    stream = b"".join(m.frame() for m in msgs)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=10)))
    reader, out, last = pr.FrameReader(), [], 0
    for c in [*cuts, len(stream)]:
        out += reader.feed(stream[last:c])
        last = c
    assert out == msgs
    assert reader.errors == {"cobs": 0, "crc": 0, "type": 0}


def test_reader_counts_and_drops_bad_frames():
    reader = pr.FrameReader(pr.HOST_TO_DEVICE)
    good = pr.Command(1, 500).frame()
    payload = pr.Command(1, 500).payload()
    bad_crc = pr.cobs_encode(payload + ((pr.crc16(payload) ^ 1).to_bytes(2, "big"))) + b"\x00"
    stream = (
        b"\x00\x00"
        + good
        + bad_crc
        + b"\x02\x11\x22\x00"  # COBS runs past end
        + pr.encode_frame(b"\x55")
        + pr.Telemetry().frame()  # unknown types here
        + b"\xaa" * 200
        + b"\x00"
        + good
    )
    out = reader.feed(stream)
    assert out == [pr.Command(1, 500)] * 2
    assert reader.errors == {"cobs": 2, "crc": 1, "type": 2}
    assert reader.frames == 2


def test_reader_resync_drops_a_partial_first_frame_quietly():
    reader = pr.FrameReader()
    frame = pr.Hello().frame()
    reader.resync()
    assert reader.feed(frame[2:] + frame) == [pr.Hello()]
    assert reader.errors == {"cobs": 0, "crc": 0, "type": 0}
    reader.resync()
    assert reader.feed(frame) == [pr.Hello()]  # a whole first frame is kept


# -- fuzzing the decoder --------------------------------------------------------------
@FUZZ
@given(st.binary(max_size=120))
def test_decoder_raises_only_protocol_errors(data):
    for frame in (data, data.replace(b"\x00", b"")):
        try:
            msg = pr.decode(frame)
        except ProtocolError as exc:
            assert exc.kind in ProtocolError.KINDS
        else:  # accepted only if it is exactly a valid encoding of that message
            assert msg.frame()[:-1] == frame


@FUZZ
@given(st.binary(max_size=300), st.integers(0, 40))
def test_reader_raises_nothing_on_garbage(data, split):
    reader = pr.FrameReader()
    for m in reader.feed(data[:split]) + reader.feed(data[split:]):
        assert isinstance(m, pr.Message)


def _mutations(frame: bytes):
    """Wire-level corruptions of an encoded frame (delimiter stripped)."""
    return st.one_of(
        st.tuples(st.just("flip"), st.integers(0, len(frame) - 1), st.integers(0, 7)),
        st.tuples(st.just("set"), st.integers(0, len(frame) - 1), st.integers(0, 255)),
        st.tuples(st.just("cut"), st.integers(0, len(frame) - 1), st.just(0)),
        st.tuples(st.just("drop"), st.integers(0, len(frame) - 1), st.just(0)),
        st.tuples(st.just("insert"), st.integers(0, len(frame)), st.integers(1, 255)),
        st.tuples(st.just("head"), st.integers(1, len(frame) - 1), st.just(0)),
    )


def _apply(frame: bytes, how: str, i: int, v: int) -> bytes:
    b = bytearray(frame)
    if how == "flip":
        b[i] ^= 1 << v
    elif how == "set":
        b[i] = v
    elif how == "cut":
        del b[i:]
    elif how == "drop":
        del b[i]
    elif how == "insert":
        b.insert(i, v)
    else:
        del b[:i]
    return bytes(b)


@FUZZ
@given(messages, st.data())
def test_mutated_frames_are_rejected(msg, data):
    """Any single corruption of a frame on the wire is rejected (never decoded to another
    message). Changes of a COBS code byte move the decoded zeros; those are caught by the
    CRC except with probability 2^-16 (docs/protocol.md section 11): hence the fixed seed."""
    frame = msg.frame()[:-1]
    how, i, v = data.draw(_mutations(frame))
    bad = _apply(frame, how, i, v)
    if bad == frame:
        return
    for part in bad.split(b"\x00"):  # a 0x00 written into a frame splits it
        if not part:
            continue
        try:
            got = pr.decode(part)
        except ProtocolError:
            continue
        pytest.fail(f"{how}@{i}={v}: {bad.hex()} accepted as {got}")


@given(messages, st.data())
def test_errors_the_crc_guarantees_to_catch(msg, data):
    """Without any seed: 1 to 3 flipped bits, or a burst of up to 16 bits, in the decoded
    payload+CRC (re-framed correctly, so only the CRC can catch them), and any data byte
    on the wire replaced by another non-zero value."""
    raw = bytearray(msg.payload() + pr.crc16(msg.payload()).to_bytes(2, "big"))
    nbits = 8 * len(raw)
    kind = data.draw(st.sampled_from(["bits", "burst", "wire"]))
    if kind == "bits":
        for bit in data.draw(st.sets(st.integers(0, nbits - 1), min_size=1, max_size=3)):
            raw[bit // 8] ^= 0x80 >> (bit % 8)
        bad = pr.cobs_encode(bytes(raw))
    elif kind == "burst":
        start = data.draw(st.integers(0, nbits - 1))
        length = data.draw(st.integers(1, min(16, nbits - start)))
        pattern = data.draw(st.integers(0, 2**length - 1)) | 1 | (1 << (length - 1))
        value = int.from_bytes(raw, "big") ^ (pattern << (nbits - start - length))
        bad = pr.cobs_encode(value.to_bytes(len(raw), "big"))
    else:
        enc = bytearray(msg.frame()[:-1])
        codes, j = set(), 0
        while j < len(enc):
            codes.add(j)
            j += enc[j]
        positions = [j for j in range(len(enc)) if j not in codes]
        if not positions:
            return
        j = data.draw(st.sampled_from(positions))
        enc[j] = data.draw(st.integers(1, 255).filter(lambda x: x != enc[j]))
        bad = bytes(enc)
    with pytest.raises(ProtocolError):
        pr.decode(bad)


@FUZZ
@given(
    st.lists(messages, min_size=1, max_size=8),
    st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), max_size=6),
)
def test_reader_never_yields_a_message_that_was_not_sent(msgs, hits):
    stream = bytearray(b"".join(m.frame() for m in msgs))
    for pos, val in hits:
        stream[pos % len(stream)] = val
    out = pr.FrameReader().feed(bytes(stream))
    assert all(m in msgs for m in out)


def test_reader_resynchronises_after_an_overlong_frame():
    reader = pr.FrameReader()
    for _ in range(10):  # 300 bytes and no delimiter, in pieces
        assert reader.feed(b"\x07" * 30) == []
    assert reader.feed(b"\x07\x00" + pr.Disarm().frame()) == [pr.Disarm()]
    assert reader.errors["cobs"] == 1
