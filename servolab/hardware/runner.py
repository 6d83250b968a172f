"""The real-time loop: a scenario's discrete controller on the rig, paced by its telemetry.

:func:`run` is what ``servolab run`` and the notebooks call. It reads as the loop; its
pieces are :class:`RunLog` (the CSV, flushed per row, so a Ctrl-C, a crash or a dead
link loses nothing that happened before it), :class:`LoopStats` (what the run did),
:func:`safe_stop` and :func:`servolab.hardware.gaps.fill_gap` (samples that never
arrived). The order of a safe first run (``docs/protocol.md`` section 7.2): compile
before connecting, arm, answer the newest armed sample first, keep the garbage
collector out of the armed loop.
"""

from __future__ import annotations

import contextlib
import gc
import math
import statistics
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from servolab import scenarios
from servolab.data import scenario as params
from servolab.data.scenario import Scenario
from servolab.engines import digital
from servolab.hardware import checks
from servolab.hardware.driver import Rig, Sample
from servolab.hardware.errors import (
    ControllerFailed,
    DeviceError,
    HardwareError,
    RunawayTripped,
    WatchdogTripped,
)
from servolab.hardware.gaps import fill_gap
from servolab.hardware.guard import Guard, Limits
from servolab.hardware.signals import SignalStop

#: Fixed leading columns of the run log (then ``theta_hat[<name>]`` per parameter).
LOG_COLUMNS = (
    "t",
    "seq",
    "device_time",
    "time_us",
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
    "answered",
)
#: How the report names the device's counters (``protocol.Counters``).
COUNTER_NAMES = {
    "encoder_errors": "lost encoder steps",
    "rx_dropped": "UART bytes dropped in",
    "tx_dropped": "out",
    "tick_overruns": "tick overruns",
    "watchdog_trips": "watchdog trips",
}
#: Log columns that hold integers (written and read as integers; ``cmd_seq`` is empty
#: when no command was applied, ``u`` and ``latency_ms`` when the sample was not answered).
INT_COLUMNS = ("seq", "time_us", "cmd_seq", "late", "flags", "answered")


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


def resolve_scenario(scenario: str | Scenario, law: str | None) -> Scenario:
    """The scenario with ``law`` applied (``"pid"``: the PID controller)."""
    sc = scenarios.get(scenario) if isinstance(scenario, str) else scenario
    if not isinstance(sc, Scenario):
        raise TypeError(f"scenario must be a name or a Scenario, not {type(sc).__name__}")
    return sc.replace(**params.law_overrides(checks.law(law))) if law else sc


def _fmt(v: float | int | None) -> str:
    if v is None:
        return ""
    if isinstance(v, int):
        return str(v)
    return f"{v:.9g}"


class RunLog:
    """The CSV log of a run: a header, then one row a sample, flushed per row.

    Parameters
    ----------
    path : path
        The file (checked by :func:`servolab.hardware.checks.log_path`).
    param_names : list of str
        Names of the estimates (``theta_hat[<name>]`` columns).
    """

    def __init__(self, path: str | Path, param_names: list[str]):
        self.path = Path(path)
        self._fh = open(self.path, "w", buffering=1, encoding="ascii")  # noqa: SIM115
        self._fh.write(",".join(LOG_COLUMNS + tuple(f"theta_hat[{n}]" for n in param_names)))
        self._fh.write("\n")
        self._fh.flush()

    def write(self, row: tuple, theta_hat) -> None:
        """One sample: ``row`` in ``LOG_COLUMNS`` order (ints for ``INT_COLUMNS``)."""
        self._fh.write(",".join(map(_fmt, row)) + "," + ",".join(map(_fmt, theta_hat)) + "\n")
        self._fh.flush()

    def close(self) -> None:
        """Close the file (safe to call twice)."""
        self._fh.close()


def safe_stop(rig: Rig, own: bool, stats: LoopStats | None = None) -> None:
    """Zero command and DISARM; then (``stats``) the device's counters into it; close the
    link if this run opened it. Never raises."""
    if stats is not None and rig.is_open and rig.info is not None:
        try:
            rig.write(0.0)
            rig.disarm()
        except HardwareError:
            pass
        stats.device_counters = rig.device_counters()
    if own:
        rig.stop()
    elif rig.is_open:
        try:
            rig.write(0.0)
            rig.disarm()
        except HardwareError:
            pass


@contextlib.contextmanager
def no_gc_pauses() -> Iterator[None]:
    """Keep the cyclic garbage collector out of the armed loop.

    Moves every object to the permanent generation (``gc.freeze``; :func:`run` collects
    once before connecting, since that collection holds the interpreter for a quarter
    of a second) and disables automatic collection; restores both on exit. A gen-2
    collection of a process holding the compiled kernels took 262 ms here (224 000
    tracked objects; 333 ms was seen at a stall, issue 13), 0.006 ms after the freeze.
    The loop adds one tracked tuple per sample (the error history), so left on, the
    collector would run a gen-0 pass every 7 s and, after some minutes, a gen-2 one; the
    loop makes no reference cycles.
    """
    was_enabled = gc.isenabled()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was_enabled:
            gc.enable()


def check_period(rig: Rig, ctl: digital.DiscreteController, sc: Scenario) -> None:
    """The device must sample at the period the controller was built for."""
    if abs(rig.period - ctl.period) > 0.5e-6:
        raise DeviceError(
            f"device samples every {rig.period * 1e3:g} ms; scenario {sc.name} is built for "
            f"{ctl.period * 1e3:g} ms (its gains and discretisation are for that period)"
        )


def is_lab_scenario(sc: Scenario) -> bool:
    """A scenario built for the rig: a sampled-data controller (``sample_period > 0``)
    and a finite voltage limit (section VI's exp-1..3; section V's sim-a and sim-b are
    continuous-time simulations)."""
    return sc.sample_period > 0 and math.isfinite(sc.u_limit)


def check_lab_scenario(sc: Scenario, allow_simulation: bool) -> None:
    """Refuse (``ValueError``, one line) a scenario that is not a lab scenario unless
    ``allow_simulation``."""
    if allow_simulation or is_lab_scenario(sc):
        return
    labs = [n for n in scenarios.names() if is_lab_scenario(scenarios.get(n))]
    raise ValueError(
        f"scenario {sc.name!r} is not a lab scenario (it has no sampled-data controller "
        f"and voltage limit: a section V simulation); lab scenarios: {', '.join(labs)} "
        "(--allow-simulation-scenario runs it anyway, under the runaway guard)"
    )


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
    limits: Limits | None = None,
    guard: bool = True,
    allow_simulation_scenario: bool = False,
    stop: SignalStop | None = None,
    allow_long_watchdog: bool = False,
    baudrate: int | None = None,
    boot_wait: float | None = None,
) -> LoopStats:
    """Run ``scenario`` with ``law`` on the rig at ``device`` for ``duration`` seconds.

    Every way the run ends (done, a signal, a lost link, a trip, the runaway guard, an
    exception of the controller) goes through one safe stop: 0 V, DISARM (and the link
    closed if this call opened it), every received sample logged (the one that showed
    the trip included), the statistics finished.

    Parameters
    ----------
    scenario : str or Scenario
        E.g. ``"exp-1"``; its gains, law and Theta_hat(0) (the reference starts at the
        first armed sample, the position is measured from where the table is then).
        It must be a lab scenario (:func:`is_lab_scenario`) unless
        ``allow_simulation_scenario``.
    law : str or None
        One of ``commands.LAWS`` (``"proposed"``, ``"sigma"``, ... or ``"pid"``, the PID
        controller); None keeps the scenario's.
    device : str or Rig
        A pyserial URL (opened and closed here) or an open :class:`Rig` (e.g. from
        :func:`servolab.hardware.setup`, real time or faster; left open, at zero output
        and disarmed).
    duration : float, optional
        Seconds of device time (default the scenario's ``t_final``).
    log : path, optional
        CSV file: one row a sample (``LOG_COLUMNS`` then the estimates), flushed per row.
    progress : bool
        A line on stderr every second.
    watchdog_ms : int, optional
        Watchdog time to arm the device with, 20..10000 ms (default: the device's); at
        most ``checks.WATCHDOG_CAP_MS`` (also the device's default) unless
        ``allow_long_watchdog``.
    link_timeout : float, optional
        Seconds without telemetry before :class:`LinkLost` (URL devices only); at least
        ``checks.MIN_LINK_TIMEOUT_S`` and two of the device's periods.
    diff_gain : float
        L of the speed differentiator (URL devices only).
    limits : Limits, optional
        Bounds of the runaway guard (default ``Limits.for_scenario``).
    guard : bool
        False: no runaway guard (the device's clamp and watchdog still hold).
    allow_simulation_scenario : bool
        Run a scenario that is not a lab scenario.
    stop : SignalStop, optional
        Signal handlers in force (``servolab run``): a signal in the armed loop stops it
        at the next sample, or within a period when no new sample comes.
    allow_long_watchdog : bool
        Arm with a watchdog over the cap (``checks.WATCHDOG_RISK``).
    baudrate : int, optional
        Of a serial port (URL devices only; default the driver's 1 000 000).
    boot_wait : float, optional
        Seconds to wait for a board that resets on open (URL devices only; default
        ``driver.default_boot_wait``).

    Returns
    -------
    LoopStats

    Raises
    ------
    ValueError
        A bad argument (one line naming it), before anything connects (a link timeout
        shorter than two periods: after the handshake, before arming).
    LinkLost, WatchdogTripped, DeviceError, RunawayTripped, ControllerFailed, RunStopped
        After the safe stop and with the log closed; the exception's ``stats`` attribute
        holds the :class:`LoopStats` up to the fault.
    """
    sc = resolve_scenario(scenario, law)
    check_lab_scenario(sc, allow_simulation_scenario)
    duration = checks.duration(sc.t_final if duration is None else duration)
    if watchdog_ms is not None:
        watchdog_ms = checks.watchdog_ms(watchdog_ms, allow_long=allow_long_watchdog)
    baudrate = None if baudrate is None else checks.baud(baudrate)
    boot_wait = None if boot_wait is None else checks.boot_wait(boot_wait)
    link_timeout = None if link_timeout is None else checks.link_timeout(link_timeout)
    log = checks.log_path(log)
    own = isinstance(device, str)
    if own:
        checks.device_url(device)
    elif not isinstance(device, Rig):
        raise TypeError(f"device must be a URL or a Rig, not {type(device).__name__}")
    limits = Limits.for_scenario(sc) if limits is None else limits
    compile0 = time.perf_counter()
    ctl = digital.DiscreteController(sc)
    ctl.warm_up()  # compile (or load) before connecting: nothing waits on the JIT
    link = {"baudrate": baudrate} if baudrate is not None else {}
    rig = (
        Rig(device, link_timeout=link_timeout, diff_gain=diff_gain, boot_wait=boot_wait, **link)
        if own
        else device
    )
    rig.warm_up()  # ... nor on the driver's kernels
    gc.collect()  # ... nor on a full collection (no_gc_pauses keeps them out after it)
    law_name = "pid" if sc.controller_name == "pid" else sc.law
    stats = LoopStats(
        scenario=sc.name, law=law_name, device=rig.url, log=None if log is None else str(log)
    )
    stats.compile_time = time.perf_counter() - compile0
    out: RunLog | None = None  # opened once connected: a failed connect keeps an old log
    base: dict[str, int] = {}
    wall0: float | None = None
    loop = None
    try:
        if own:
            rig.open()
        else:
            rig.handshake()  # a fresh session (the emulator homes its table)
        check_period(rig, ctl, sc)
        if link_timeout is not None and link_timeout < 2 * rig.period:
            raise ValueError(
                f"link_timeout={link_timeout:g} s is shorter than two periods of this "
                f"device ({rig.period * 1e3:g} ms); give at least {2 * rig.period:g} s"
            )
        if watchdog_ms is None and not allow_long_watchdog:
            checks.watchdog_cap(rig.watchdog_ms, rig.info.period_us, "device default watchdog")
        out = RunLog(log, sc.param_names) if log is not None else None
        if stop is not None:
            rig.interrupt = stop.check  # a signal is seen within a period, link or not
        with no_gc_pauses(), stop.deferred() if stop is not None else contextlib.nullcontext():
            first = rig.arm(watchdog_ms)  # the newest armed sample: nothing stale
            wall0 = time.perf_counter()  # the run's wall time: from the armed start
            base = rig.counters()  # the statistics are of the armed run
            loop = _Loop(rig, ctl, first, duration, stats, out, progress=progress, stop=stop)
            loop.guard = Guard(limits, rig.period) if guard else None
            loop.run()
        stats.theta_hat_final = ctl.theta_hat.tolist()
    except (HardwareError, KeyboardInterrupt) as exc:
        stats.error = "interrupted (Ctrl-C)" if isinstance(exc, KeyboardInterrupt) else str(exc)
        exc.stats = stats
        raise
    finally:
        rig.interrupt = None
        safe_stop(rig, own, stats if wall0 is not None else None)
        if out is not None:
            out.close()
        end = time.perf_counter()
        stats.finish(rig, base, 0.0 if wall0 is None else end - wall0)
    return stats


class _Loop:
    """The armed loop: answer every newest sample at once; step the controller through
    every sample; log each; stop at the duration, a signal, a fault or the guard."""

    def __init__(
        self,
        rig: Rig,
        ctl: digital.DiscreteController,
        first: Sample,
        duration: float,
        stats: LoopStats,
        out: RunLog | None,
        *,
        progress: bool,
        stop: SignalStop | None,
    ):
        self.rig, self.ctl, self.first, self.stats, self.out = rig, ctl, first, stats, out
        self.progress, self.stop = progress, stop
        self.t0_us, self.q_zero = first.t_us, first.q
        self.end = duration - 0.5 * rig.period  # the sample at the duration is the last
        self.prev: tuple | None = None  # (seq, t, q, qdot, u_applied) of the last stepped
        self.next_progress = 1.0
        self.guard: Guard | None = None

    def run(self) -> None:
        """Until the duration (returns, nothing read after the last sample stepped) or a
        fault (raises, the batch in hand logged)."""
        batch = [self.first]
        while True:
            if not self.take(batch, answer=True):
                return
            if self.stop is not None:
                self.stop.check()
            try:
                batch = self.rig.read_all()
            except (WatchdogTripped, DeviceError) as exc:
                # the batch that showed the fault (the TRIPPED sample last) is logged,
                # not answered: the device is already at zero
                self.take(getattr(exc, "samples", []), answer=False)
                raise

    def _step(self, t: float, q: float, qdot: float, u_applied: float) -> float:
        try:
            return self.ctl.step(t, q, qdot, u_applied)
        except Exception as exc:  # noqa: BLE001 - any failure of the controller stops safely
            raise ControllerFailed(
                f"the controller raised {type(exc).__name__} at t = {t:.3f} s: {exc}"
            ) from exc

    def take(self, batch: list[Sample], answer: bool) -> bool:
        """Step, answer (the newest, if ``answer``) and log every sample of ``batch``;
        False when it reached the duration."""
        rig, ctl, stats = self.rig, self.ctl, self.stats
        more = True
        for i, smp in enumerate(batch):
            t, q = (smp.t_us - self.t0_us) * 1e-6, smp.q - self.q_zero  # exact device time
            more = more and t < self.end
            prev = self.prev
            newest = answer and i == len(batch) - 1  # an older one is stale: never answered
            failure: HardwareError | None = None
            try:
                if prev is not None:  # samples that never arrived: filled in for the integrators
                    for tj, qj, qdj in fill_gap(prev[1:4], (t, q, smp.qdot), smp.seq - prev[0]):
                        self._step(tj, qj, qdj, prev[4])
                u = self._step(t, q, smp.qdot, smp.u_applied)
                sig = ctl.last()
                e1 = q - sig["q_ref"]
                if self.guard is not None and answer:
                    self.guard.check(t, e1, smp.qdot, ctl.theta_hat, u, smp.saturated)
                if not math.isfinite(u):  # no guard: still never sent, the run ends
                    raise _NonFinite(
                        f"the controller returned a non-finite command u = {u!r} V at "
                        f"t = {t:.3f} s (not sent; the runaway guard is off)"
                    )
            except (ControllerFailed, RunawayTripped) as exc:
                failure, newest = exc, False
                sig = (
                    {"q_ref": None, "e2": None, "s": None}
                    if isinstance(exc, ControllerFailed) and not isinstance(exc, _NonFinite)
                    else sig
                )
                e1 = None if sig["q_ref"] is None else q - sig["q_ref"]
            u_sent = rig.write(u, smp.seq) if newest else None
            latency = time.perf_counter() - smp.received if newest else None
            late = prev is not None and smp.cmd_seq != prev[0]
            self.prev = (smp.seq, t, q, smp.qdot, smp.u_applied)
            stats.record(t, e1, latency, late, smp.received)
            if self.out is not None:
                self.out.write(
                    (t, smp.seq, smp.t, smp.time_us, q, smp.qdot, sig["q_ref"], e1, sig["e2"],
                     sig["s"], u_sent, smp.u_applied, smp.cmd_seq, int(late),
                     None if latency is None else latency * 1e3, smp.flags, int(newest)),
                    ctl.theta_hat,
                )  # fmt: skip
            if failure is not None:
                raise failure
            if self.progress and t >= self.next_progress:
                print(
                    f"  t = {t:5.1f} s  e1 = {e1:+.4f} rad  u = {u:+.3f} V "
                    f"(limit {rig.u_limit:g} V)",
                    file=sys.stderr,
                    flush=True,
                )
                self.next_progress += 1.0
        return more


class _NonFinite(ControllerFailed):
    """The controller returned a NaN or infinite command (``servolab run`` exit 7)."""


def read_log(path: str | Path):
    """A run log as a ``pandas.DataFrame`` indexed by ``t`` (integer columns as integers;
    ``cmd_seq`` is a nullable integer, empty where no command was applied)."""
    import pandas as pd

    frame = pd.read_csv(path, index_col="t", dtype={c: "Int64" for c in INT_COLUMNS})
    for c in INT_COLUMNS:
        if c in frame and not frame[c].isna().any():
            frame[c] = frame[c].astype("int64")
    return frame
