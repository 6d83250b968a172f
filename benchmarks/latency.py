"""Host latency of the real-time loop against the emulated turntable.

Starts ``servolab emulate`` in its own process (unless ``--device`` names a device),
runs ``servolab.hardware.run`` (the same runner as ``servolab run``, logging every sample
to a CSV file) and prints the host latency per sample (telemetry frame in to command
out), the late commands the device reports and the missed samples.

Targets (issue 13): median host latency below 1 ms, and every late command coincides
with a stall of the machine measured in the same run: the count of late commands NOT so
explained is printed, and its target is 0.

A busy-loop probe per CPU (pinned to it, in the SCHED_IDLE class so that it never
delays the host or the emulator: two ordinary busy loops made the run itself 8 times
later) runs in its own process during the whole run and notes every gap of more than
``STALL_MS`` in its loop: time that CPU was not available (other processes used it, or a
virtual machine's vCPU was preempted by its host).
A late command at sample k+1 (the answer to sample k was not applied at tick k+1) is
*explained* when such a gap overlaps the window from two periods before the host read
sample k to the moment it read sample k+1. For comparison the benchmark also prints how
often a window of that length placed at random in the run overlaps a gap: on a quiet
machine that is small, and an explained late command means something.

Two short probes run first and say what the machine allows: a 100 Hz ``select`` loop
(wake-up lateness) and a busy loop. ``--gc`` keeps the garbage collector enabled in the
armed loop (the runner disables it) and reports its pauses, to measure what that costs.

Usage::

    python benchmarks/latency.py                  # 60 s, exp-1, proposed law
    python benchmarks/latency.py --duration 10 --law pid
    python benchmarks/latency.py --duration 20 --gc     # the collector left on
"""

from __future__ import annotations

import argparse
import os
import re
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _start_emulator(rate_hz: float, watchdog_ms: int) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "servolab.hardware",
            "emulate",
            "--listen",
            "127.0.0.1:0",
            "--rate-hz",
            str(rate_hz),
            "--watchdog-ms",
            str(watchdog_ms),
        ],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    line = proc.stdout.readline()
    m = re.search(r"device URL (socket://\S+)", line)
    if not m:
        proc.kill()
        raise SystemExit(f"the emulator did not start: {line!r}")
    return proc, m.group(1)


def scheduler_jitter(seconds: float = 3.0, period: float = 0.01) -> np.ndarray:
    """How late a plain ``select`` loop at ``period`` wakes up here [ms]: the machine's
    own contribution to late samples, without servolab in the loop."""
    late = []
    t_next = time.perf_counter()
    for _ in range(int(seconds / period)):
        while (wait := t_next - time.perf_counter()) > 0:
            select.select([], [], [], wait)
        late.append(time.perf_counter() - t_next)
        t_next += period
    return np.asarray(late) * 1e3


def cpu_gaps(seconds: float = 3.0) -> np.ndarray:
    """Gaps longer than 1 ms in a busy loop [ms]: time the machine took the CPU away
    from a process that never sleeps (a virtual machine's vCPU preempted by its host).
    No priority or scheduling class inside the machine can win that time back."""
    gaps = []
    t0 = last = time.perf_counter()
    while (now := time.perf_counter()) - t0 < seconds:
        if now - last > 1e-3:
            gaps.append(now - last)
        last = now
    return np.asarray(gaps) * 1e3


#: A gap in the probe's busy loop longer than this is a stall of the machine [ms].
STALL_MS = 5.0


def _probe_main(path: str, seconds: float, cpu: int) -> None:
    """A busy-loop probe process pinned to ``cpu``: append each gap > STALL_MS as "start
    end" (perf_counter seconds, CLOCK_MONOTONIC: the same clock as the host's) to ``path``."""
    if cpu >= 0:
        os.sched_setaffinity(0, {cpu})
    if hasattr(os, "SCHED_IDLE"):  # runs only when nothing else wants the CPU: it never
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))  # delays host/emulator
    limit = STALL_MS * 1e-3
    with open(path, "w", buffering=1) as fh:
        t0 = last = time.perf_counter()
        while (now := time.perf_counter()) - t0 < seconds:
            if now - last > limit:
                fh.write(f"{last!r} {now!r}\n")
            last = now


def _start_probes(seconds: float) -> list[tuple[subprocess.Popen, Path]]:
    """One probe per CPU this process may use (a stall of any of them is seen)."""
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [-1]
    folder = Path(tempfile.mkdtemp(prefix="servolab-probe-"))
    out = []
    for cpu in cpus:
        path = folder / f"gaps-{cpu}.txt"
        cmd = [sys.executable, __file__, "--probe", str(path), str(seconds), str(cpu)]
        out.append((subprocess.Popen(cmd), path))
    return out


def _read_gaps(path: Path) -> np.ndarray:
    try:
        rows = [tuple(map(float, ln.split())) for ln in path.read_text().splitlines() if ln]
    except FileNotFoundError:
        rows = []
    return np.asarray(rows, dtype=float).reshape(-1, 2)


def explain_late(
    late_rows: np.ndarray, received: np.ndarray, gaps: np.ndarray, period: float
) -> tuple[list[int], float]:
    """Late commands not explained by a probe gap, and the chance that a window of the
    same length at a random place of the run overlaps a gap (the baseline).

    ``late_rows`` are log rows j whose telemetry showed the answer to row j-1 not
    applied; the window is [received[j-1] - 2 periods, received[j]].
    """

    def overlaps(lo: float, hi: float) -> bool:
        return bool(np.any((gaps[:, 0] < hi) & (gaps[:, 1] > lo))) if gaps.size else False

    unexplained = []
    widths = []
    for j in late_rows:
        lo, hi = received[j - 1] - 2 * period, received[j]
        widths.append(hi - lo)
        if not overlaps(lo, hi):
            unexplained.append(int(j))
    if received.size < 2:
        return unexplained, float("nan")
    width = float(np.median(widths)) if widths else 3 * period
    rng = np.random.default_rng(0)
    starts = rng.uniform(received[0], received[-1] - width, 2000)
    chance = float(np.mean([overlaps(a, a + width) for a in starts]))
    return unexplained, chance


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns 0 when both targets are met, 1 otherwise."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds (default 60)")
    ap.add_argument("--scenario", default="exp-1")
    ap.add_argument("--law", default="proposed")
    ap.add_argument("--device", help="an existing device URL instead of a fresh emulator")
    ap.add_argument("--rate-hz", type=float, default=100.0, help="emulator rate (default 100)")
    ap.add_argument("--watchdog-ms", type=int, default=50)
    ap.add_argument(
        "--no-probe", action="store_true", help="skip the 3 s scheduler-jitter probe before the run"
    )
    ap.add_argument("--gc", action="store_true", help="keep the garbage collector on (measure)")
    args = ap.parse_args(argv)
    if not args.no_probe:
        j = scheduler_jitter()
        print(
            f"scheduler probe (plain 100 Hz select loop, 3 s): wake-up lateness median "
            f"{np.median(j):.3f} ms, p99 {np.percentile(j, 99):.3f} ms, max {j.max():.3f} ms, "
            f"{int((j > 10).sum())} of {j.size} more than 10 ms late",
            flush=True,
        )
        g = cpu_gaps()
        print(
            f"CPU probe (a busy loop, 3 s): {g.size} gaps > 1 ms, {int((g > 10).sum())} "
            f"> 10 ms, longest {g.max() if g.size else 0:.1f} ms, "
            f"{g.sum() / 30:.1f} % of the time lost",
            flush=True,
        )

    import contextlib
    import gc

    from servolab.engines.digital import DiscreteController
    from servolab.hardware import HardwareError, read_log, run
    from servolab.hardware import runner as runner_mod

    DiscreteController(runner_mod.resolve_scenario(args.scenario, args.law)).warm_up()
    gc_pauses: list[float] = []
    if args.gc:  # leave the collector on, and time each of its passes
        runner_mod.no_gc_pauses = contextlib.nullcontext
        started = {}

        def _timer(phase, info):
            if phase == "start":
                started["t"] = time.perf_counter()
            else:
                gc_pauses.append((time.perf_counter() - started.get("t", 0.0)) * 1e3)

        gc.callbacks.append(_timer)
    probes = _start_probes(args.duration + 120.0)
    emu = None
    url = args.device
    if url is None:
        emu, url = _start_emulator(args.rate_hz, args.watchdog_ms)
    log = Path(tempfile.mkdtemp(prefix="servolab-latency-")) / "run.csv"
    print(
        f"latency benchmark: {args.scenario} law={args.law} on {url}, "
        f"{args.duration:g} s, log {log}",
        flush=True,
    )
    try:
        load0 = os.getloadavg()
        t0 = time.perf_counter()
        try:
            stats = run(args.scenario, args.law, url, args.duration, log)
        except HardwareError as exc:
            stats = exc.stats
            print(f"stopped by: {exc}")
        wall = time.perf_counter() - t0
    finally:
        for probe, _ in probes:
            probe.kill()
            probe.wait()
        emu_says = ""
        if emu is not None:
            emu.terminate()
            emu_says = emu.communicate(timeout=10)[0].strip()
    lat = np.asarray(stats.latencies) * 1e3
    frame = read_log(log)
    late_at = frame.index[frame["late"] == 1].tolist()
    print(stats.report())
    print(
        f"samples {lat.size} in {wall:.1f} s wall; load average before "
        f"{load0[0]:.2f}, after {os.getloadavg()[0]:.2f} ({os.cpu_count()} CPUs)"
    )
    if lat.size:
        q = np.percentile(lat, [50, 90, 99, 99.9])
        print(
            f"host latency [ms]: median {q[0]:.3f}, p90 {q[1]:.3f}, p99 {q[2]:.3f}, "
            f"p99.9 {q[3]:.3f}, max {lat.max():.3f}, mean {lat.mean():.3f}"
        )
        edges = [0, 0.25, 0.5, 1, 2, 5, 10, np.inf]
        counts, _ = np.histogram(lat, bins=edges)
        print(
            "histogram [ms]: "
            + ", ".join(
                f"{lo:g}-{hi:g}: {c}"
                for lo, hi, c in zip(edges[:-1], edges[1:], counts, strict=True)
            )
        )
    print(
        f"late commands {stats.late_commands}"
        + (f" at t = {[round(t, 2) for t in late_at[:20]]}" if late_at else "")
        + f"; missed samples {stats.missed_samples}"
    )
    if late_at:
        answered = frame["latency_ms"].shift(1)[frame["late"] == 1]  # of the sample answered
        quick = int((answered < 1.0).sum())
        print(
            f"  of which {quick} answered within 1 ms of reading the sample: those samples "
            f"waited for the host process to run, or the answer waited for the device"
        )
    gaps = np.concatenate([_read_gaps(path) for _, path in probes])
    received = np.asarray(stats.received_at)
    late_rows = np.flatnonzero(frame["late"].to_numpy() == 1)
    period = float(np.median(np.diff(frame.index))) if len(frame) > 1 else 0.01
    unexplained, chance = explain_late(late_rows, received, gaps, period)
    in_run = (
        gaps[(gaps[:, 1] > received[0]) & (gaps[:, 0] < received[-1])] if received.size else gaps
    )
    g_ms = (in_run[:, 1] - in_run[:, 0]) * 1e3 if in_run.size else np.zeros(0)
    print(
        f"busy-loop probes during the run ({len(probes)}, one per CPU): {g_ms.size} stalls > "
        f"{STALL_MS:g} ms, longest {g_ms.max() if g_ms.size else 0:.1f} ms, "
        f"{g_ms.sum() / 10 / max(wall, 1e-9) / len(probes):.1f} % of the time; a random "
        f"window of a late command's length overlaps one "
        f"{100 * chance:.1f} % of the time"
    )
    print(
        f"late commands not explained by a stall of the machine: {len(unexplained)} "
        f"(of {late_rows.size})"
    )
    if chance > 0.5:
        print(
            "  (the CPUs are busy most of the time here: a late command that meets a stall "
            "says little; on a quiet machine any late command is unexplained and worth a look)"
        )
    if unexplained:  # when the host read the sample answered late, against the device clock
        offset = received - frame.index.to_numpy()
        base = float(np.median(offset))
        for j in unexplained[:10]:
            print(
                f"  t = {frame.index[j]:.2f} s: the answered sample was read "
                f"{(offset[j - 1] - base) * 1e3:+.1f} ms from the usual, answered in "
                f"{frame['latency_ms'].iloc[j - 1]:.2f} ms"
            )
    if args.gc:
        p = np.asarray(gc_pauses)
        print(
            f"garbage collector left on: {p.size} passes, longest "
            f"{p.max() if p.size else 0:.3f} ms, total {p.sum():.1f} ms"
        )
    if emu_says:
        print(f"emulator: {emu_says.splitlines()[-1]}")
    ok_median = lat.size > 0 and float(np.median(lat)) < 1.0
    ok_late = not unexplained and stats.error is None
    print(
        f"target median < 1 ms: {'met' if ok_median else 'NOT met'}; "
        f"target every late command explained by a measured stall: "
        f"{'met' if ok_late else 'NOT met'}"
    )
    return 0 if ok_median and ok_late else 1


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--probe":
        _probe_main(sys.argv[2], float(sys.argv[3]), int(sys.argv[4]))
    else:
        sys.exit(main())
