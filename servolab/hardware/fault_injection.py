"""Fault injection on the emulated device's side of the link (tests and demonstrations).

:class:`Faults` says what goes wrong; :class:`FaultInjector` does it to each TELEMETRY
frame on its way out and keeps what the firmware meant, so a test can check that whatever
the host accepts is one of those samples.
"""

from __future__ import annotations

import random
from collections import deque
from dataclasses import dataclass

from servolab.hardware import protocol as pr


@dataclass
class Faults:
    """Fault injection on the emulator's side of the link (all off by default).

    ``mute``: stop sending telemetry (the link stays open). ``corrupt``, ``truncate``,
    ``garbage``: probability per TELEMETRY frame of flipping one bit of it, cutting it
    short, or sending random bytes before it. ``deaf``: ignore every received byte.
    """

    mute: bool = False
    deaf: bool = False
    corrupt: float = 0.0
    truncate: float = 0.0
    garbage: float = 0.0
    seed: int = 0


class FaultInjector:
    """Applies :class:`Faults` to the outgoing TELEMETRY frames.

    Parameters
    ----------
    faults : Faults, optional
        What to inject (default: nothing).
    record : bool
        Keep every TELEMETRY as the firmware meant it in ``sent``.

    Attributes
    ----------
    sent : deque of protocol.Telemetry
        The TELEMETRY as meant (with ``record``; the last 100 000).
    injected : dict
        Faults injected so far, by kind (``corrupt``, ``truncate``, ``garbage``).
    """

    def __init__(self, faults: Faults | None = None, record: bool = False):
        self.faults = faults or Faults()
        self.record = record
        self._rng = random.Random(self.faults.seed)
        self.sent: deque[pr.Telemetry] = deque(maxlen=100_000)
        self.injected = {"corrupt": 0, "truncate": 0, "garbage": 0}

    def outgoing(self, frame: bytes) -> bytes:
        """The bytes that go on the wire for a TELEMETRY frame, after fault injection.

        With ``record``, ``sent`` keeps every TELEMETRY as the firmware meant it (for
        tests: whatever the host accepts must be one of these); ``injected`` counts the
        faults by kind.
        """
        f, rng = self.faults, self._rng
        if self.record:
            self.sent.append(pr.decode(frame[:-1]))
        out = frame
        if f.corrupt and rng.random() < f.corrupt:
            b = bytearray(frame)
            b[rng.randrange(len(b) - 1)] ^= 1 << rng.randrange(8)
            out = bytes(b)
            self.injected["corrupt"] += 1
        if f.truncate and rng.random() < f.truncate:
            out = out[: rng.randrange(1, len(out) - 1)] + b"\x00"
            self.injected["truncate"] += 1
        if f.garbage and rng.random() < f.garbage:
            out = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 12))) + out
            self.injected["garbage"] += 1
        return out
