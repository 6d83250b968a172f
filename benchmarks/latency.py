"""Host latency of the real-time loop against the emulated turntable.

Starts ``servolab emulate`` in its own process (unless ``--device`` names a device),
runs ``servolab.hardware.run`` (the same runner as ``servolab run``, logging every sample
to a CSV file) and prints the host latency per sample (telemetry frame in to command
out), the late commands the device reports and the missed samples.

Targets (the turntable issue): median latency below 1 ms, no late command in 60 s.

Two probes run first and say what the machine itself allows: a 100 Hz ``select`` loop
(wake-up lateness) and a busy loop (time the CPU is taken away from a running process).
On a virtual machine whose vCPUs are preempted for tens of milliseconds, no process can
answer every 10 ms sample on time, whatever its priority; the emulator does not add its
own stalls to that (it catches up paced by the host, see ``Emulator._tick_due``).

Usage::

    python benchmarks/latency.py                  # 60 s, exp-1, proposed law
    python benchmarks/latency.py --duration 10 --law pid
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

    from servolab.hardware import HardwareError, read_log, run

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
    if emu_says:
        print(f"emulator: {emu_says.splitlines()[-1]}")
    ok_median = lat.size > 0 and float(np.median(lat)) < 1.0
    ok_late = stats.late_commands == 0 and stats.error is None
    print(
        f"target median < 1 ms: {'met' if ok_median else 'NOT met'}; "
        f"target no late command: {'met' if ok_late else 'NOT met'}"
    )
    return 0 if ok_median and ok_late else 1


if __name__ == "__main__":
    sys.exit(main())
