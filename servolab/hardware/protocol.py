"""The wire protocol of the turntable (``docs/protocol.md`` is the normative text).

Every frame on the wire is ``COBS(payload + CRC16(payload)) + b"\\x00"``: the payload is a
message-type byte and a fixed-length big-endian body; the CRC is CRC-16/CCITT-FALSE
(poly 0x1021, init 0xFFFF, no reflection, no final XOR), sent big endian. The decoder
raises only :class:`~servolab.hardware.lab_errors.ProtocolError`, never accepts a frame
whose CRC, COBS structure, type or length is wrong, and :class:`FrameReader` counts and
drops such frames.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, fields
from typing import ClassVar

from servolab.hardware.lab_errors import ProtocolError

#: Protocol version exchanged in HELLO / INFO.
PROTOCOL_VERSION = 2
#: Largest payload (type byte and body) of any message [bytes].
MAX_PAYLOAD = 64
#: Largest encoded frame without its delimiter: payload + CRC + one COBS overhead byte.
MAX_ENCODED = MAX_PAYLOAD + 2 + 1
#: Sequence numbers and device time are u32 and wrap.
SEQ_MOD = 1 << 32
#: Watchdog times an ARM may set [ms] (0: the device's default); also at least two periods.
WATCHDOG_MIN_MS = 20
WATCHDOG_MAX_MS = 10000

# status flags of TELEMETRY
FLAG_ARMED = 0x01
FLAG_WATCHDOG_TRIPPED = 0x02
FLAG_SATURATED = 0x04
FLAG_HANDSHAKE = 0x08
FLAG_COMMAND = 0x10  # cmd_seq names the command being applied (version 2)
FLAG_ARM_REJECTED = 0x20  # the last ARM was not accepted (version 2)
FLAG_NAMES = {
    FLAG_ARMED: "armed",
    FLAG_WATCHDOG_TRIPPED: "watchdog-tripped",
    FLAG_SATURATED: "saturated",
    FLAG_HANDSHAKE: "handshake",
    FLAG_COMMAND: "command",
    FLAG_ARM_REJECTED: "arm-rejected",
}


def seq_diff(a: int, b: int) -> int:
    """``a - b`` for wrapping u32 numbers, in -2^31..2^31-1 (``docs/protocol.md`` section 4)."""
    d = (a - b) % SEQ_MOD
    return d - SEQ_MOD if d >= SEQ_MOD // 2 else d


def watchdog_range(period_us: int) -> tuple[int, int]:
    """Smallest and largest watchdog time [ms] an ARM may set on a device of this period."""
    return max(WATCHDOG_MIN_MS, -(-2 * int(period_us) // 1000)), WATCHDOG_MAX_MS


# -- CRC-16/CCITT-FALSE ---------------------------------------------------------------
def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (check value: ``crc16(b"123456789") == 0x29B1``)."""
    crc = 0xFFFF
    table = _CRC_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[((crc >> 8) ^ byte) & 0xFF]
    return crc


# -- COBS -----------------------------------------------------------------------------
def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing (Cheshire and Baker, 1999): no 0x00 in the output."""
    out = bytearray(b"\x00")
    code_at, code = 0, 1
    for byte in data:
        if byte == 0:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
        else:
            out.append(byte)
            code += 1
            if code == 0xFF:
                out[code_at] = code
                code_at, code = len(out), 1
                out.append(0)
    out[code_at] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Strict inverse of :func:`cobs_encode`; raises ``ProtocolError("cobs")`` on bad input."""
    n = len(data)
    if n == 0:
        raise ProtocolError("cobs", "empty frame")
    out = bytearray()
    i = 0
    while i < n:
        code = data[i]
        if code == 0:
            raise ProtocolError("cobs", f"0x00 inside a frame at byte {i}")
        end = i + code
        if end > n:
            raise ProtocolError(
                "cobs", f"block at byte {i} (code {code}) runs past the end of the {n}-byte frame"
            )
        block = data[i + 1 : end]
        if 0 in block:
            raise ProtocolError("cobs", "0x00 inside a block")
        out += block
        i = end
        if i < n and code != 0xFF:
            out.append(0)
    return bytes(out)


def encode_frame(payload: bytes) -> bytes:
    """The wire frame of ``payload``: COBS(payload + CRC big endian) + 0x00."""
    if not 1 <= len(payload) <= MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes; 1..{MAX_PAYLOAD} allowed")
    return cobs_encode(payload + crc16(payload).to_bytes(2, "big")) + b"\x00"


def decode_frame(frame: bytes) -> bytes:
    """The payload of one frame (without its 0x00 delimiter); checks COBS, length and CRC."""
    if len(frame) > MAX_ENCODED:
        raise ProtocolError("cobs", f"frame of {len(frame)} bytes; at most {MAX_ENCODED}")
    raw = cobs_decode(frame)
    if len(raw) < 3:
        raise ProtocolError(
            "cobs", f"frame decodes to {len(raw)} bytes; at least 3 (type and CRC) expected"
        )
    payload, crc = raw[:-2], int.from_bytes(raw[-2:], "big")
    if crc16(payload) != crc:
        raise ProtocolError("crc", f"CRC 0x{crc:04X} received, 0x{crc16(payload):04X} computed")
    return payload


# -- messages -------------------------------------------------------------------------
@dataclass(frozen=True)
class Message:
    """Base of the messages; ``TYPE`` is the first payload byte, ``FORMAT`` the body."""

    TYPE: ClassVar[int] = -1
    FORMAT: ClassVar[str] = ">"

    def payload(self) -> bytes:
        """Type byte and packed body."""
        return bytes([self.TYPE]) + struct.pack(self.FORMAT, *self._fields())

    def frame(self) -> bytes:
        """The complete wire frame (with its 0x00 delimiter)."""
        return encode_frame(self.payload())

    def _fields(self) -> tuple:
        return tuple(getattr(self, f.name) for f in fields(self))

    @classmethod
    def from_body(cls, body: bytes) -> Message:
        """Unpack a body of exactly ``struct.calcsize(FORMAT)`` bytes."""
        return cls(*struct.unpack(cls.FORMAT, body))


@dataclass(frozen=True)
class Hello(Message):
    """Host -> device 0x01: start a session, with the host's protocol version."""

    TYPE: ClassVar[int] = 0x01
    FORMAT: ClassVar[str] = ">B"
    version: int = PROTOCOL_VERSION


@dataclass(frozen=True)
class Arm(Message):
    """Host -> device 0x02: enable the output (clears a trip); watchdog [ms], 0 = default."""

    TYPE: ClassVar[int] = 0x02
    FORMAT: ClassVar[str] = ">H"
    watchdog_ms: int = 0


@dataclass(frozen=True)
class Command(Message):
    """Host -> device 0x03: the voltage [mV] answering telemetry sample ``seq``."""

    TYPE: ClassVar[int] = 0x03
    FORMAT: ClassVar[str] = ">Ih"
    seq: int = 0
    millivolts: int = 0


@dataclass(frozen=True)
class Disarm(Message):
    """Host -> device 0x04: zero output, disarmed (not a fault)."""

    TYPE: ClassVar[int] = 0x04
    FORMAT: ClassVar[str] = ">"


@dataclass(frozen=True)
class Status(Message):
    """Host -> device 0x05: ask for COUNTERS (issue 41; optional in version 2: a device
    without it counts a type error and sends nothing)."""

    TYPE: ClassVar[int] = 0x05
    FORMAT: ClassVar[str] = ">"


@dataclass(frozen=True)
class Info(Message):
    """Device -> host 0x81: the answer to HELLO; the device's version and configuration."""

    TYPE: ClassVar[int] = 0x81
    FORMAT: ClassVar[str] = ">BIIHH16s"
    version: int = PROTOCOL_VERSION
    period_us: int = 10000
    counts_per_rev: int = 10000
    u_limit_mv: int = 10000
    watchdog_ms: int = 50
    name: bytes = b""

    @property
    def device_name(self) -> str:
        """The name as text: the bytes up to the first NUL, or all 16 (no terminator)."""
        return self.name.split(b"\x00", 1)[0].decode("ascii", "replace")


@dataclass(frozen=True)
class Telemetry(Message):
    """Device -> host 0x82: one sample, sent every period whether or not commands arrive."""

    TYPE: ClassVar[int] = 0x82
    FORMAT: ClassVar[str] = ">IIihIBHHH"
    seq: int = 0
    time_us: int = 0
    count: int = 0
    applied_mv: int = 0
    cmd_seq: int = 0  # valid only with FLAG_COMMAND
    flags: int = 0
    bad_cobs: int = 0
    bad_crc: int = 0
    bad_type: int = 0


@dataclass(frozen=True)
class Counters(Message):
    """Device -> host 0x83: the answer to STATUS, the device's error counts since the
    last HELLO (u16, wrapping): encoder steps lost, received and sent bytes dropped by a
    full buffer, ticks that came before the previous one was handled, watchdog trips."""

    TYPE: ClassVar[int] = 0x83
    FORMAT: ClassVar[str] = ">HHHHH"
    encoder_errors: int = 0
    rx_dropped: int = 0
    tx_dropped: int = 0
    tick_overruns: int = 0
    watchdog_trips: int = 0

    def as_dict(self) -> dict[str, int]:
        """The counts by name."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


HOST_TO_DEVICE = {m.TYPE: m for m in (Hello, Arm, Command, Disarm, Status)}
DEVICE_TO_HOST = {m.TYPE: m for m in (Info, Telemetry, Counters)}
ALL_MESSAGES = HOST_TO_DEVICE | DEVICE_TO_HOST
assert max(1 + struct.calcsize(m.FORMAT) for m in ALL_MESSAGES.values()) <= MAX_PAYLOAD


def parse_payload(payload: bytes, accept: dict[int, type[Message]] = ALL_MESSAGES) -> Message:
    """The message of a payload whose CRC was checked; ``ProtocolError("type")`` otherwise."""
    cls = accept.get(payload[0]) if payload else None
    if cls is None:
        what = f"0x{payload[0]:02X}" if payload else "none"
        raise ProtocolError("type", f"unknown message type {what}")
    size = struct.calcsize(cls.FORMAT)
    if len(payload) - 1 != size:
        raise ProtocolError(
            "type", f"{cls.__name__} body of {len(payload) - 1} bytes; {size} expected"
        )
    return cls.from_body(bytes(payload[1:]))


def decode(frame: bytes, accept: dict[int, type[Message]] = ALL_MESSAGES) -> Message:
    """Decode one frame (without its delimiter) into a message; raises ``ProtocolError``."""
    return parse_payload(decode_frame(frame), accept)


class FrameReader:
    """Split a byte stream at 0x00, decode the frames, count and drop the bad ones.

    Parameters
    ----------
    accept : dict
        Message types this end understands (others count as ``"type"`` errors).

    Attributes
    ----------
    errors : dict
        Counts of dropped frames by kind: ``"cobs"``, ``"crc"``, ``"type"``.
    """

    def __init__(self, accept: dict[int, type[Message]] = ALL_MESSAGES):
        self.accept = accept
        self.errors = {kind: 0 for kind in ProtocolError.KINDS}
        self.frames = 0
        self._buf = bytearray()
        self._skip = False  # dropping bytes up to the next 0x00
        self._count_skip = False  # ... and counting them as one framing error

    def resync(self) -> None:
        """Drop any partial frame; the next frame is not counted if it is bad.

        For a link opened in the middle of a stream (a serial line), where the first
        bytes may be the tail of a frame.
        """
        self._buf.clear()
        self._skip, self._count_skip = True, False

    def feed(self, data: bytes) -> list[Message]:
        """Add received bytes; return the messages of the frames they complete, in order."""
        out: list[Message] = []
        buf = self._buf
        buf += data
        while True:
            i = buf.find(0)
            if i < 0:
                break
            frame = bytes(buf[:i])
            del buf[: i + 1]
            if self._skip:  # the tail of an overlong frame, or the first frame after resync
                self._skip = False
                if not self._count_skip and frame:
                    try:  # after a resync the first frame may be whole: keep it if valid
                        out.append(decode(frame, self.accept))
                        self.frames += 1
                    except ProtocolError:
                        pass
                elif frame:
                    self.errors["cobs"] += 1
                continue
            if not frame:  # an empty frame (two delimiters) is padding, not an error
                continue
            try:
                out.append(decode(frame, self.accept))
                self.frames += 1
            except ProtocolError as exc:
                self.errors[exc.kind] += 1
        if len(buf) > MAX_ENCODED:  # no delimiter in sight: drop, resynchronise
            buf.clear()
            if not self._skip:
                self._skip, self._count_skip = True, True
        return out
