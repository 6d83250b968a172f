"""What the turntable sends, in SI units: :class:`Sample`, and the session's
:class:`TelemetryStream` that makes one of each TELEMETRY (``seq`` and the device time
unwrapped, Levant's differentiator of the position, duplicates dropped, a restarted device
detected: ``docs/protocol.md`` section 10).
"""

from __future__ import annotations

from dataclasses import dataclass

from servolab.engines import digital
from servolab.hardware import protocol as pr
from servolab.hardware.gap_fill import fill_gap
from servolab.hardware.lab_errors import DeviceRestarted


@dataclass(frozen=True)
class Sample:
    """One telemetry sample in SI units.

    Attributes
    ----------
    seq : int
        The device's sample number, unwrapped (``seq mod 2^32`` is the wire value).
    t : float
        Device time [s] since the first sample this driver received (unwrapped).
    q : float
        Position [rad] (encoder count times rad/count).
    qdot : float
        Speed [rad/s], Levant's differentiator of ``q`` at the device's period.
    u_applied : float
        The voltage the device applies from this sample on [V].
    cmd_seq : int or None
        The sample the applied command answered, unwrapped like ``seq`` (None: the
        ``COMMAND`` flag is clear, no command is applied).
    flags : int
        Status flags (``protocol.FLAG_*``).
    count : int
        Raw encoder count.
    received : float
        ``time.perf_counter()`` on the host when the frame was read.
    device_errors : dict
        The device's counts of bad frames it received: ``cobs``, ``crc``, ``type``.
    t_us : int
        ``t`` in microseconds, exact (differences of it are the device's own).
    time_us : int
        The raw ``time_us`` field of the frame (device clock, wraps at 2^32 us).
    """

    seq: int
    t: float
    q: float
    qdot: float
    u_applied: float
    cmd_seq: int | None
    flags: int
    count: int
    received: float
    device_errors: dict[str, int]
    t_us: int = 0
    time_us: int = 0

    @property
    def armed(self) -> bool:
        """The device is armed (it applies commands)."""
        return bool(self.flags & pr.FLAG_ARMED)

    @property
    def tripped(self) -> bool:
        """The device's watchdog tripped (zero output until re-armed)."""
        return bool(self.flags & pr.FLAG_WATCHDOG_TRIPPED)

    @property
    def saturated(self) -> bool:
        """The applied command was clamped to the device's limit."""
        return bool(self.flags & pr.FLAG_SATURATED)

    @property
    def arm_rejected(self) -> bool:
        """The device did not accept the last ARM."""
        return bool(self.flags & pr.FLAG_ARM_REJECTED)


class TelemetryStream:
    """The samples of one session (from the INFO on), one TELEMETRY at a time.

    Parameters
    ----------
    rad_per_count : float
        Encoder resolution [rad/count].
    diff : digital.Differentiator
        The speed differentiator, at the device's period, fresh.
    url : str
        The device's URL (for the messages).

    Attributes
    ----------
    missed : int
        Gaps in ``seq`` (samples the device sent that never arrived intact).
    duplicates : int
        TELEMETRY dropped as a duplicate or older than the last sample.
    """

    def __init__(self, rad_per_count: float, diff: digital.Differentiator, url: str):
        self.rad_per_count = float(rad_per_count)
        self.diff = diff
        self.url = url
        self.missed = 0
        self.duplicates = 0
        self._last_seq: int | None = None
        self._seq_full = 0
        self._last_full: int | None = None
        self._last_q = 0.0
        self._last_time_us: int | None = None
        self._t_us = 0  # device time since the first sample, unwrapped [us]
        self._older = 0  # samples in a row older than the last one (a restart: 2)
        self._handshake_seen = False  # a sample of this session showed HANDSHAKE

    def sample(self, m: pr.Telemetry, received: float) -> Sample | None:
        """The sample of a TELEMETRY, unwrapped; None for a duplicate or an older one.

        Raises :class:`DeviceRestarted` (section 10) for a sample without ``HANDSHAKE``
        after this session's samples had it, or the second sample in a row older than
        the last one (the link is in order: only a device whose ``seq`` started again
        sends those).
        """
        if self._handshake_seen and not m.flags & pr.FLAG_HANDSHAKE:
            raise self._restarted(m, "its sample has no HANDSHAKE flag")
        if self._last_seq is None:
            seq = m.seq
        else:
            step = pr.seq_diff(m.seq, self._last_seq)
            if step <= 0:  # a duplicate or older than the last one: not a new sample
                self.duplicates += 1
                self._older = self._older + 1 if step < 0 else 0
                if self._older >= 2:
                    raise self._restarted(m, f"seq went back from {self._last_seq} to {m.seq}")
                return None
            seq = self._seq_full + step
            self.missed += step - 1
        self._older = 0
        if m.flags & pr.FLAG_HANDSHAKE:
            self._handshake_seen = True
        if self._last_time_us is not None:
            self._t_us += (m.time_us - self._last_time_us) % pr.SEQ_MOD
        self._last_seq, self._seq_full, self._last_time_us = m.seq, seq, m.time_us
        q = m.count * self.rad_per_count
        if self._last_full is not None:  # missed samples: fill in for the differentiator
            for (qj,) in fill_gap((self._last_q,), (q,), seq - self._last_full):
                self.diff.update(qj)
        self._last_full, self._last_q = seq, q
        qdot = self.diff.update(q)
        has_cmd = bool(m.flags & pr.FLAG_COMMAND)
        return Sample(
            seq=seq,
            t=self._t_us * 1e-6,
            t_us=self._t_us,
            time_us=m.time_us,
            q=q,
            qdot=qdot,
            u_applied=m.applied_mv / 1000.0,
            # signed (section 10): a cmd_seq after seq (a host that sent a seq it never
            # received) unwraps to after seq, not to 2^32 samples before it
            cmd_seq=seq - pr.seq_diff(m.seq, m.cmd_seq) if has_cmd else None,
            flags=m.flags,
            count=m.count,
            received=received,
            device_errors={"cobs": m.bad_cobs, "crc": m.bad_crc, "type": m.bad_type},
        )

    def _restarted(self, m: pr.Telemetry, why: str) -> DeviceRestarted:
        return DeviceRestarted(
            f"device restarted: {why} (sample seq {m.seq}, flags 0x{m.flags:02X}); the "
            f"device at {self.url} is disarmed at 0 V (power, brown-out or reset: check "
            "the supply and the wiring before running again)"
        )
