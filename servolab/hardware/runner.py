"""The real-time loop: a scenario's discrete controller on the rig, paced by its telemetry.

:func:`run` is what ``servolab run`` and the notebooks call. It reads as the loop; its
pieces are :class:`~servolab.hardware.run_log.RunLog` (the CSV, flushed per row, so a
Ctrl-C, a crash or a dead link loses nothing that happened before it),
:class:`~servolab.hardware.loop_stats.LoopStats` (what the run did), :func:`safe_stop`,
:func:`servolab.hardware.gap_fill.fill_gap` (samples that never arrived) and
:mod:`servolab.hardware.lab_scenarios` (what runs on the rig). The order of a safe first
run (``docs/protocol.md`` section 7.2): compile before connecting, arm, answer the newest
armed sample first, keep the garbage collector out of the armed loop
(:func:`servolab.hardware.gc_control.no_gc_pauses`).
"""

from __future__ import annotations

import contextlib
import gc
import math
import sys
import time
from pathlib import Path

from servolab.data.scenario import Scenario
from servolab.engines import digital
from servolab.hardware import arg_checks
from servolab.hardware.driver import Rig
from servolab.hardware.gap_fill import fill_gap
from servolab.hardware.gc_control import no_gc_pauses
from servolab.hardware.guard import Guard, Limits
from servolab.hardware.lab_errors import (
    ControllerFailed,
    DeviceError,
    HardwareError,
    RunawayTripped,
    WatchdogTripped,
)
from servolab.hardware.lab_scenarios import check_lab_scenario, check_period, resolve_scenario
from servolab.hardware.loop_stats import LoopStats
from servolab.hardware.run_log import RunLog
from servolab.hardware.signal_stop import SignalStop
from servolab.hardware.telemetry import Sample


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
        It must be a lab scenario
        (:func:`~servolab.hardware.lab_scenarios.is_lab_scenario`) unless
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
        most ``arg_checks.WATCHDOG_CAP_MS`` (also the device's default) unless
        ``allow_long_watchdog``.
    link_timeout : float, optional
        Seconds without telemetry before :class:`LinkLost` (URL devices only); at least
        ``arg_checks.MIN_LINK_TIMEOUT_S`` and two of the device's periods.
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
        Arm with a watchdog over the cap (``arg_checks.WATCHDOG_RISK``).
    baudrate : int, optional
        Of a serial port (URL devices only; default the driver's 1 000 000).
    boot_wait : float, optional
        Seconds to wait for a board that resets on open (URL devices only; default
        ``serial_link.default_boot_wait``).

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
    duration = arg_checks.duration(sc.t_final if duration is None else duration)
    if watchdog_ms is not None:
        watchdog_ms = arg_checks.watchdog_ms(watchdog_ms, allow_long=allow_long_watchdog)
    baudrate = None if baudrate is None else arg_checks.baud(baudrate)
    boot_wait = None if boot_wait is None else arg_checks.boot_wait(boot_wait)
    link_timeout = None if link_timeout is None else arg_checks.link_timeout(link_timeout)
    log = arg_checks.log_path(log)
    own = isinstance(device, str)
    if own:
        arg_checks.device_url(device)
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
            arg_checks.watchdog_cap(rig.watchdog_ms, rig.info.period_us, "device default watchdog")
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
