"""The real-time loop: a scenario's discrete controller on the rig, paced by its telemetry.

:func:`run` is what ``servolab run`` and the notebooks call. Each telemetry sample is
answered with a command at once; every sample is logged (and flushed) as it goes, so a
Ctrl-C, a crash or a dead link loses nothing that happened before it. Every received
sample is processed in order (the discrete integrators need every step); a sample that
never arrived intact is filled in for the controller by linear interpolation between
its neighbours (it shows as a gap in the log's ``seq``).
"""

from __future__ import annotations

import math
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from servolab import digital, scenarios
from servolab.experiments import controller_overrides
from servolab.hardware.driver import Rig
from servolab.hardware.errors import HardwareError
from servolab.params import Scenario

#: Fixed leading columns of the run log (then ``theta_hat[<name>]`` per parameter).
LOG_COLUMNS = (
    "t",
    "seq",
    "device_time",
    "q",
    "qdot",
    "q_ref",
    "e1",
    "e2",
    "s",
    "u",
    "u_applied",
    "cmd_seq",
    "late",
    "latency_ms",
    "flags",
)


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
    rms_e1_last_3s: float = math.nan
    theta_hat_final: list[float] = field(default_factory=list)
    error: str | None = None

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
            "duration_s": self.duration,
            "wall_time_s": self.wall_time,
            "median_latency_ms": self.median_latency * 1e3,
            "p99_latency_ms": self.p99_latency * 1e3,
            "worst_latency_ms": self.worst_latency * 1e3,
            "host_bad_frames": self.host_bad_frames,
            "device_bad_frames": self.device_bad_frames,
            "rms_e1_last_3s": self.rms_e1_last_3s,
            "theta_hat_final": self.theta_hat_final,
            "error": self.error,
        }

    def report(self) -> str:
        """A few lines for the terminal."""

        def fmt(d: dict[str, int]) -> str:
            return " ".join(f"{k} {v}" for k, v in d.items()) or "-"

        lines = [
            f"servolab run: {self.scenario} law={self.law} on {self.device}",
            f"  samples {self.samples} ({self.duration:.2f} s of device time, "
            f"{self.wall_time:.2f} s wall), late commands {self.late_commands}, "
            f"missed samples {self.missed_samples}, skipped {self.skipped_samples}",
            f"  host latency (telemetry in -> command out): median "
            f"{self.median_latency * 1e3:.3f} ms, p99 {self.p99_latency * 1e3:.3f} ms, "
            f"worst {self.worst_latency * 1e3:.3f} ms",
            f"  bad frames: received by host {fmt(self.host_bad_frames)}; "
            f"by device {fmt(self.device_bad_frames)}",
            f"  RMS e1 over the last 3 s (measured position): {self.rms_e1_last_3s:.3e} rad",
        ]
        if self.log:
            lines.append(f"  log: {self.log}")
        if self.error:
            lines.append(f"  stopped by: {self.error}")
        return "\n".join(lines)


def resolve_scenario(scenario: str | Scenario, law: str | None) -> Scenario:
    """The scenario with ``law`` applied (``"pid"``: the PID controller)."""
    sc = scenarios.get(scenario) if isinstance(scenario, str) else scenario
    if not isinstance(sc, Scenario):
        raise TypeError(f"scenario must be a name or a Scenario, not {type(sc).__name__}")
    return sc.replace(**controller_overrides(law)) if law else sc


def _fmt(v: float) -> str:
    return f"{v:.9g}"


def run(
    scenario: str | Scenario,
    law: str | None,
    device: str | Rig,
    duration: float | None = None,
    log: str | Path | None = None,
    *,
    progress: bool = False,
    watchdog_ms: int | None = None,
    link_timeout: float | None = None,
    diff_gain: float = digital.DEFAULT_DIFF_GAIN,
) -> LoopStats:
    """Run ``scenario`` with ``law`` on the rig at ``device`` for ``duration`` seconds.

    Parameters
    ----------
    scenario : str or Scenario
        E.g. ``"exp-1"``; its gains, law and Theta_hat(0) (the reference starts at the
        first sample, the position is measured from where the table is then).
    law : str or None
        ``"proposed"``, ``"sigma"``, ... or ``"pid"`` (the PID controller); None keeps
        the scenario's.
    device : str or Rig
        A pyserial URL (opened and closed here) or an open :class:`Rig` (e.g. from
        :func:`servolab.hardware.setup`; left open, at zero output and disarmed).
    duration : float, optional
        Seconds of device time (default the scenario's ``t_final``).
    log : path, optional
        CSV file: one row a sample (``LOG_COLUMNS`` then the estimates), flushed per row.
    progress : bool
        A line on stderr every second.
    watchdog_ms : int, optional
        Watchdog time to arm the device with (default: the device's).
    link_timeout : float, optional
        Seconds without telemetry before :class:`LinkLost` (URL devices only).
    diff_gain : float
        L of the speed differentiator (URL devices only).

    Returns
    -------
    LoopStats

    Raises
    ------
    LinkLost, WatchdogTripped, DeviceError
        After the safe stop and with the log closed; the exception's ``stats`` attribute
        holds the :class:`LoopStats` up to the fault.
    """
    sc = resolve_scenario(scenario, law)
    duration = sc.t_final if duration is None else float(duration)
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration={duration!r} must be a finite number of seconds > 0")
    own = isinstance(device, str)
    rig = Rig(device, link_timeout=link_timeout, diff_gain=diff_gain) if own else device
    law_name = "pid" if sc.controller_name == "pid" else sc.law
    stats = LoopStats(
        scenario=sc.name, law=law_name, device=rig.url, log=None if log is None else str(log)
    )
    names = sc.param_names
    base: dict[str, int] = {}
    fh = None
    wall0 = time.perf_counter()
    errors: list[tuple[float, float]] = []  # (t, e1)
    try:
        if log is not None:
            fh = open(log, "w", buffering=1, encoding="ascii")  # noqa: SIM115 - closed below
            fh.write(",".join(LOG_COLUMNS + tuple(f"theta_hat[{n}]" for n in names)) + "\n")
            fh.flush()
        if own:
            rig.open()
        else:
            rig.handshake()  # a fresh session (the emulator homes its table)
        ctl = digital.DiscreteController(sc, rig.period)
        ctl.warm_up()  # the JIT must not eat the first samples
        p_ulim = rig.u_limit
        rig.arm(watchdog_ms)
        base = rig.counters()  # the statistics are of the armed run
        first = rig.read(latest=False)
        t0, q_zero = first.t, first.q
        prev = (first.seq - 1, 0.0, 0.0, first.qdot, first.u_applied)
        answered: int | None = None
        next_progress = 1.0
        smp = first
        while True:
            t = smp.t - t0
            if t > duration + 0.5 * rig.period:
                break
            q = smp.q - q_zero
            gap = smp.seq - prev[0]
            for j in range(1, min(gap, 1000)):  # samples that never arrived: fill in
                f = j / gap
                ctl.step(
                    prev[1] + f * (t - prev[1]),
                    prev[2] + f * (q - prev[2]),
                    prev[3] + f * (smp.qdot - prev[3]),
                    prev[4],
                )
            prev = (smp.seq, t, q, smp.qdot, smp.u_applied)
            u = ctl.step(t, q, smp.qdot, smp.u_applied)
            u_sent = rig.write(u, smp.seq)
            latency = time.perf_counter() - smp.received
            late = answered is not None and smp.cmd_seq != answered
            answered = smp.seq
            stats.samples += 1
            stats.late_commands += late
            stats.latencies.append(latency)
            sig = ctl.last()
            e1 = q - sig["q_ref"]
            errors.append((t, e1))
            if fh is not None:
                row = (
                    t,
                    smp.seq,
                    smp.t,
                    q,
                    smp.qdot,
                    sig["q_ref"],
                    e1,
                    sig["e2"],
                    sig["s"],
                    u_sent,
                    smp.u_applied,
                    -1 if smp.cmd_seq is None else smp.cmd_seq,
                    int(late),
                    latency * 1e3,
                    smp.flags,
                )
                fh.write(",".join(map(_fmt, row)) + "," + ",".join(map(_fmt, ctl.theta_hat)) + "\n")
                fh.flush()
            if progress and t >= next_progress:
                print(
                    f"  t = {t:5.1f} s  e1 = {e1:+.4f} rad  u = {u_sent:+.3f} V "
                    f"(limit {p_ulim:g} V)",
                    file=sys.stderr,
                    flush=True,
                )
                next_progress += 1.0
            smp = rig.read(latest=False)
        stats.theta_hat_final = ctl.theta_hat.tolist()
    except HardwareError as exc:
        stats.error = str(exc)
        exc.stats = stats
        raise
    except KeyboardInterrupt as exc:
        stats.error = "interrupted (Ctrl-C)"
        exc.stats = stats
        raise
    finally:
        if own:
            rig.stop()
        elif rig.is_open:
            try:
                rig.write(0.0)
                rig.disarm()
            except HardwareError:
                pass
        if fh is not None:
            fh.close()
        stats.wall_time = time.perf_counter() - wall0
        c = rig.counters()
        c = {k: v - base.get(k, 0) for k, v in c.items()}
        stats.missed_samples, stats.skipped_samples = c["missed"], c["skipped"]
        stats.host_bad_frames = {k[4:]: v for k, v in c.items() if k.startswith("bad_")}
        if rig.last is not None:
            stats.device_bad_frames = dict(rig.last.device_errors)
        if errors:
            stats.duration = errors[-1][0]
            tail = [e for tt, e in errors if tt >= errors[-1][0] - 3.0 - 1e-6]
            stats.rms_e1_last_3s = math.sqrt(sum(e * e for e in tail) / len(tail))
    return stats


def read_log(path: str | Path):
    """A run log as a ``pandas.DataFrame`` indexed by ``t``."""
    import pandas as pd

    return pd.read_csv(path, index_col="t")
