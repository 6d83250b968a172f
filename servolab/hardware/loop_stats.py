"""What a run on the rig did: :class:`LoopStats` (samples, late commands, host latency,
link and device counters, the tracking error, what stopped it) and its report.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, field
from typing import Any

from servolab.hardware.driver import Rig

#: How the report names the device's counters (``protocol.Counters``).
COUNTER_NAMES = {
    "encoder_errors": "lost encoder steps",
    "rx_dropped": "UART bytes dropped in",
    "tx_dropped": "out",
    "tick_overruns": "tick overruns",
    "watchdog_trips": "watchdog trips",
}


@dataclass
class LoopStats:
    """What a run did: samples, late commands, host latency, link counters, the error.

    ``latency`` is the host's time from a telemetry frame in to its command out [s].
    A command is *late* when the device did not apply it at the next sample (it arrived
    after that sample, or never: the telemetry's ``cmd_seq`` names another sample).
    """

    scenario: str
    law: str
    device: str
    log: str | None = None
    samples: int = 0
    late_commands: int = 0
    missed_samples: int = 0
    skipped_samples: int = 0
    duration: float = 0.0
    wall_time: float = 0.0
    latencies: list[float] = field(default_factory=list, repr=False)
    host_bad_frames: dict[str, int] = field(default_factory=dict)
    device_bad_frames: dict[str, int] = field(default_factory=dict)
    device_counters: dict[str, int] | None = None
    rms_e1_last_3s: float = math.nan
    theta_hat_final: list[float] = field(default_factory=list)
    error: str | None = None
    unanswered: int = 0
    compile_time: float = math.nan
    received_at: list[float] = field(default_factory=list, repr=False)
    _errors: list[tuple[float, float]] = field(default_factory=list, repr=False)

    def record(
        self, t: float, e1: float | None, latency: float | None, late: bool, received: float
    ) -> None:
        """One sample stepped at device time ``t``: its error (None: the controller
        failed on it), whether it was answered (``latency`` None: it was stale, or the run
        stopped on it), whether the previous answer was late, and when the host read it
        (``time.perf_counter()``; ``received_at``, one per log row)."""
        self.samples += 1
        self.received_at.append(received)
        self.late_commands += late
        if latency is None:
            self.unanswered += 1
        else:
            self.latencies.append(latency)
        if e1 is not None:
            self._errors.append((t, e1))

    def finish(self, rig: Rig, base: dict[str, int], wall_time: float) -> None:
        """Link counters since ``base`` (the armed start), the RMS error, the wall time."""
        self.wall_time = wall_time
        c = {k: v - base.get(k, 0) for k, v in rig.counters().items()}
        self.missed_samples, self.skipped_samples = c["missed"], c["skipped"]
        self.host_bad_frames = {k[4:]: v for k, v in c.items() if k.startswith("bad_")}
        if rig.last is not None:
            self.device_bad_frames = dict(rig.last.device_errors)
        if self._errors:
            self.duration = self._errors[-1][0]
            tail = [e for tt, e in self._errors if tt >= self.duration - 3.0 - 1e-6]
            self.rms_e1_last_3s = math.sqrt(sum(e * e for e in tail) / len(tail))

    @property
    def median_latency(self) -> float:
        """Median host latency [s]."""
        return statistics.median(self.latencies) if self.latencies else math.nan

    @property
    def worst_latency(self) -> float:
        """Largest host latency [s]."""
        return max(self.latencies) if self.latencies else math.nan

    @property
    def p99_latency(self) -> float:
        """99th percentile of the host latency [s]."""
        if not self.latencies:
            return math.nan
        xs = sorted(self.latencies)
        return xs[min(len(xs) - 1, int(0.99 * len(xs)))]

    def summary(self) -> dict[str, Any]:
        """The statistics as a JSON-able dict (latencies in ms)."""
        return {
            "scenario": self.scenario,
            "law": self.law,
            "device": self.device,
            "log": self.log,
            "samples": self.samples,
            "late_commands": self.late_commands,
            "missed_samples": self.missed_samples,
            "skipped_samples": self.skipped_samples,
            "unanswered_samples": self.unanswered,
            "duration_s": self.duration,
            "wall_time_s": self.wall_time,
            "compile_s": self.compile_time,
            "median_latency_ms": self.median_latency * 1e3,
            "p99_latency_ms": self.p99_latency * 1e3,
            "worst_latency_ms": self.worst_latency * 1e3,
            "host_bad_frames": self.host_bad_frames,
            "device_bad_frames": self.device_bad_frames,
            "device_counters": self.device_counters,
            "rms_e1_last_3s": self.rms_e1_last_3s,
            "theta_hat_final": self.theta_hat_final,
            "error": self.error,
        }

    def report(self, error: bool = True) -> str:
        """A few lines for the terminal (``error`` False: without the line naming what
        stopped the run, which ``servolab run`` prints on stderr)."""

        def fmt(d: dict[str, int]) -> str:
            return " ".join(f"{k} {v}" for k, v in d.items()) or "-"

        lines = [
            f"servolab run: {self.scenario} law={self.law} on {self.device}",
            f"  samples {self.samples} ({self.duration:.2f} s of device time, "
            f"{self.wall_time:.2f} s wall from the armed start), "
            f"late commands {self.late_commands}, "
            f"missed samples {self.missed_samples}, stale (not answered) {self.unanswered}",
            f"  host latency (telemetry in -> command out): median "
            f"{self.median_latency * 1e3:.3f} ms, p99 {self.p99_latency * 1e3:.3f} ms, "
            f"worst {self.worst_latency * 1e3:.3f} ms",
            f"  bad frames: received by host {fmt(self.host_bad_frames)}; "
            f"by device {fmt(self.device_bad_frames)}",
            "  device counters (since the HELLO): "
            + (
                "not reported (the device does not answer STATUS)"
                if self.device_counters is None
                else ", ".join(
                    f"{COUNTER_NAMES.get(k, k)} {v}" for k, v in self.device_counters.items()
                )
            ),
            f"  RMS e1 over the last 3 s (measured position): {self.rms_e1_last_3s:.3e} rad",
        ]
        if self.log:
            lines.append(f"  log: {self.log}")
        if self.error and error:
            lines.append(f"  stopped by: {self.error}")
        return "\n".join(lines)
