"""The emulated device's firmware: the protocol state machine of ``docs/protocol.md``.

:class:`Firmware` has explicit times (no clock, no I/O): frames in, INFO replies and
TELEMETRY frames out, the watchdog. :class:`~servolab.hardware.emulator.Emulator` serves it
in real time, :class:`~servolab.hardware.virtual_port.VirtualPort` in device time.
"""

from __future__ import annotations

import math

from servolab.hardware import protocol as pr
from servolab.kernels import controllers

#: Name the emulator reports in INFO.
DEVICE_NAME = "servolab-emu"
#: Largest voltage the protocol's millivolt field can carry [V].
MAX_VOLTS = 32.767
#: The default watchdog time [ms] at rates where two periods are shorter.
DEFAULT_WATCHDOG_MS = 50


def default_watchdog_ms(period_us: int) -> int:
    """The default watchdog of a device of this period [ms]: 50, or two periods rounded
    up where that is longer (30 Hz: 67 ms; ``docs/protocol.md`` section 13)."""
    return max(DEFAULT_WATCHDOG_MS, pr.watchdog_range(period_us)[0])


class Firmware:
    """The device side of protocol version 2, driven by explicit times ``now`` [s].

    Section 6 of ``docs/protocol.md`` (what power-on, HELLO, ARM, DISARM and a trip
    change) is :meth:`power_on`, :meth:`receive` and :meth:`tick`.

    Parameters
    ----------
    period : float
        Sampling period [s] (the device is the clock: one TELEMETRY per :meth:`tick`).
    counts_per_rev : int
        Encoder counts per revolution.
    u_limit : float
        Output voltage limit [V]; commands are clamped to it.
    watchdog_ms : int, optional
        Default watchdog time [ms] (HELLO restores it; an ARM may set another); default
        :func:`default_watchdog_ms` of the period.
    name : str
        Reported in INFO (at most 16 ASCII bytes).
    seq_start : int
        ``seq`` of the first tick after power-on (any u32; tests start near the wrap).
    """

    def __init__(
        self,
        period: float = 0.01,
        counts_per_rev: int = 10000,
        u_limit: float = 10.0,
        watchdog_ms: int | None = None,
        name: str = DEVICE_NAME,
        seq_start: int = 0,
    ):
        if not (math.isfinite(period) and 1e-3 <= period <= 1.0):
            raise ValueError(f"period={period!r} s must be in 0.001..1 (1..1000 Hz)")
        self.period = float(period)
        self.period_us = int(round(self.period * 1e6))
        if watchdog_ms is None:
            watchdog_ms = default_watchdog_ms(self.period_us)
        lo, hi = pr.watchdog_range(self.period_us)
        if not (isinstance(watchdog_ms, int) and lo <= watchdog_ms <= hi):
            raise ValueError(
                f"watchdog_ms={watchdog_ms!r} must be an integer in {lo}..{hi} "
                f"(at least 20 ms and two periods of {self.period * 1e3:g} ms)"
            )
        if not (isinstance(seq_start, int) and 0 <= seq_start < pr.SEQ_MOD):
            raise ValueError(f"seq_start={seq_start!r} must be an integer in 0..{pr.SEQ_MOD - 1}")
        self.counts_per_rev = int(counts_per_rev)
        self.u_limit_mv = int(round(min(u_limit, MAX_VOLTS) * 1000))
        self.default_watchdog_ms = int(watchdog_ms)
        self.name = name.encode("ascii")[:16].ljust(16, b"\x00")
        self.seq_start = int(seq_start)
        self.on_hello = None  # called on every HELLO (the emulator homes its plant)
        self.arms = 0  # ARMs accepted since this object was made (tests)
        self.power_on()

    def power_on(self) -> None:
        """Power-on state: disarmed, zero output, no handshake, counters zero,
        ``seq`` at ``seq_start``."""
        self.reader = pr.FrameReader(pr.HOST_TO_DEVICE)
        self.seq = self.seq_start
        self.handshake = False
        self.tripped = False
        self.arm_rejected = False
        self.watchdog_ms = self.default_watchdog_ms
        self._zero()
        self.last_command = -math.inf
        self.trip_time: float | None = None
        self._reset_counts()

    def _reset_counts(self) -> None:
        """COUNTERS since this power-on or HELLO (the emulator adds its own: bytes it
        could not send, ticks it ran more than a period late)."""
        self.counts = dict.fromkeys(
            ("encoder_errors", "rx_dropped", "tx_dropped", "tick_overruns", "watchdog_trips"), 0
        )

    @property
    def output(self) -> float:
        """The output voltage applied now [V]."""
        return self.output_mv / 1000.0

    @property
    def has_command(self) -> bool:
        """A command is being applied (``cmd_seq`` names it)."""
        return self.cmd_seq is not None

    def info(self) -> pr.Info:
        """The INFO message this device sends in answer to HELLO."""
        return pr.Info(
            pr.PROTOCOL_VERSION,
            self.period_us,
            self.counts_per_rev,
            self.u_limit_mv,
            self.default_watchdog_ms,
            self.name,
        )

    def _zero(self) -> None:
        """Disarmed, zero output, no command, nothing pending, not saturated."""
        self.armed = False
        self.output_mv = 0
        self.cmd_seq: int | None = None
        self.saturated = False
        self.pending: tuple[int, int] | None = None

    def _hello(self, msg: pr.Hello) -> bytes:
        self._zero()
        self._reset_counts()
        self.tripped = self.arm_rejected = False
        self.watchdog_ms = self.default_watchdog_ms
        self.handshake = msg.version == pr.PROTOCOL_VERSION
        if self.on_hello is not None:
            self.on_hello()
        return self.info().frame()

    def _arm(self, msg: pr.Arm, now: float) -> None:
        lo, hi = pr.watchdog_range(self.period_us)
        w = msg.watchdog_ms
        if not self.handshake or (w != 0 and not lo <= w <= hi):
            self.arm_rejected = True
            return
        self._zero()
        self.watchdog_ms = w or self.default_watchdog_ms
        self.armed, self.tripped, self.arm_rejected, self.trip_time = True, False, False, None
        self.last_command = now
        self.arms += 1

    def _messages(self, data: bytes):
        """The valid messages of ``data``, one frame at a time (so that the counters a
        HELLO resets count exactly the frames after it)."""
        parts = data.split(b"\x00")
        for i, part in enumerate(parts):
            yield from self.reader.feed(part if i == len(parts) - 1 else part + b"\x00")

    def receive(self, data: bytes, now: float) -> list[bytes]:
        """Bytes from the host at time ``now``; returns frames to send back at once (INFO)."""
        replies = []
        for msg in self._messages(data):
            if isinstance(msg, pr.Hello):
                replies.append(self._hello(msg))
                self.reader.errors = dict.fromkeys(self.reader.errors, 0)  # counted per session
            elif isinstance(msg, pr.Arm):
                self._arm(msg, now)
            elif isinstance(msg, pr.Command):
                if self.armed:
                    self.pending = (msg.seq, msg.millivolts)
                    self.last_command = now
            elif isinstance(msg, pr.Disarm):
                self._zero()  # a trip stays visible
            elif isinstance(msg, pr.Status):
                replies.append(
                    pr.Counters(**{k: v & 0xFFFF for k, v in self.counts.items()}).frame()
                )
        return replies

    def flags(self) -> int:
        """The TELEMETRY flags of the present state."""
        return (
            (pr.FLAG_ARMED if self.armed else 0)
            | (pr.FLAG_WATCHDOG_TRIPPED if self.tripped else 0)
            | (pr.FLAG_SATURATED if self.saturated else 0)
            | (pr.FLAG_HANDSHAKE if self.handshake else 0)
            | (pr.FLAG_COMMAND if self.cmd_seq is not None else 0)
            | (pr.FLAG_ARM_REJECTED if self.arm_rejected else 0)
        )

    def tick(self, now: float, count: int, watchdog_now: float | None = None) -> bytes:
        """Sample at time ``now``: watchdog, apply the latest command, TELEMETRY frame.

        ``watchdog_now`` is the time on the clock :meth:`receive` was given (default
        ``now``; on a real device both are the one clock).
        """
        wd_now = now if watchdog_now is None else watchdog_now
        if self.armed and (wd_now - self.last_command) * 1000.0 > self.watchdog_ms:
            self._zero()
            self.tripped = True
            self.trip_time = now
            self.counts["watchdog_trips"] += 1
        if self.armed and self.pending is not None:
            seq, mv = self.pending
            self.pending = None
            limit = self.u_limit_mv
            self.output_mv = int(controllers.saturate(float(mv), float(limit)))
            self.saturated = self.output_mv != mv
            self.cmd_seq = seq
        e = self.reader.errors
        frame = pr.Telemetry(
            self.seq,
            int(round(now * 1e6)) % pr.SEQ_MOD,
            int(count),
            self.output_mv,
            0 if self.cmd_seq is None else self.cmd_seq,
            self.flags(),
            e["cobs"] & 0xFFFF,
            e["crc"] & 0xFFFF,
            e["type"] & 0xFFFF,
        ).frame()
        self.seq = (self.seq + 1) % pr.SEQ_MOD
        return frame
