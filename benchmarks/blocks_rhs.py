"""Blocks engine: seconds per simulated second, this tree against another, in one run.

Run ``python benchmarks/blocks_rhs.py [--window 0.3] [--base /tmp/base39]``. Measured in
this one run (timings are noisy on a shared machine; nothing is asserted):

1. One right-hand side of ``blocks.closed_loop(sim-a)`` through python-control's public
   ``dynamics``: the interconnect as python-control evaluates it (its passes over every
   block until the signals settle) and ``blocks.one_pass`` of it (each block once, the
   blocks engine's), CPU microseconds per call.
2. ``sl.simulate(sim-a cut to --window seconds, engine="blocks")``: CPU seconds per
   simulated second, best of ``--repeat``, here and, with ``--base DIR``, in a subprocess
   importing servolab from ``DIR`` (a checkout of another commit, e.g. ``git worktree add
   /tmp/base39 e7c858c``); their ratio.
3. The machine's C reference time (``benchmarks/c_reference/loop.c``, compiled with
   ``cc -O3 -march=native``), to quote beside the times.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import subprocess
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent

#: Run in this process and in the subprocess of ``--base``: CPU s per simulated second.
PER_SIMULATED_SECOND = """
import sys, time
import servolab as sl
window, repeat = float(sys.argv[1]), int(sys.argv[2])
sl.simulate(sl.scenarios.get("sim-a", t_final=0.01), engine="blocks")  # compile / load
sc = sl.scenarios.get("sim-a", t_final=window)
best = float("inf")
for _ in range(repeat):
    t0 = time.process_time()
    sl.simulate(sc, engine="blocks", progress=False)
    best = min(best, time.process_time() - t0)
print(best / window)
"""


def per_call(n: int = 2000) -> tuple[float, float]:
    """CPU seconds per ``dynamics`` call: python-control's interconnect, one_pass of it."""
    import numpy as np

    import servolab as sl
    from servolab import blocks

    sc = sl.scenarios.get("sim-a")
    loop = blocks.closed_loop(sc)
    x0, u = blocks.initial_state(sc), np.zeros(0)
    out = []
    for system in (loop, blocks.one_pass(loop)):
        system.dynamics(0.0, x0, u)
        t0 = time.process_time()
        for i in range(n):
            system.dynamics(1e-3 * i / n, x0, u)
        out.append((time.process_time() - t0) / n)
    return out[0], out[1]


def per_simulated_second(window: float, repeat: int, base: str | None = None) -> float:
    """CPU seconds per simulated second of simulate(engine='blocks') (of ``base``'s code)."""
    env = dict(os.environ, PYTHONPATH=base or str(HERE.parent))
    proc = subprocess.run(
        [sys.executable, "-c", PER_SIMULATED_SECOND, str(window), str(repeat)],
        capture_output=True, text=True, env=env, cwd=tempfile.gettempdir(), check=True,
    )  # fmt: skip
    return float(proc.stdout.split()[-1])


def c_reference() -> str:
    """The C reference's own report (``cc -O3 -march=native``, argument 3)."""
    exe = pathlib.Path(tempfile.gettempdir()) / "servolab_cref"
    subprocess.run(["cc", "-O3", "-march=native", str(HERE / "c_reference" / "loop.c"), "-o",
                    str(exe), "-lm"], check=True)  # fmt: skip
    return subprocess.run([str(exe), "3"], capture_output=True, text=True, check=True).stdout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window", type=float, default=0.3, help="simulated seconds")
    parser.add_argument("--repeat", type=int, default=3, help="runs per measurement (best)")
    parser.add_argument("--base", help="a checkout whose servolab to compare against")
    args = parser.parse_args()
    whole, one = per_call()
    print(f"1. one right-hand side of closed_loop(sim-a): interconnect {whole * 1e6:.0f} us, "
          f"one_pass {one * 1e6:.0f} us (CPU)")  # fmt: skip
    here = per_simulated_second(args.window, args.repeat)
    line = (
        f"2. simulate(sim-a, engine='blocks'), {args.window:g} s: {here:.2f} CPU s per simulated s"
    )
    if args.base:
        base = per_simulated_second(args.window, args.repeat, args.base)
        line += f"; {args.base}: {base:.2f}; ratio {here / base:.2f}"
    print(line)
    print("3. C reference (cc -O3 -march=native benchmarks/c_reference/loop.c, 3):")
    print("   " + c_reference().strip().replace("\n", "\n   "))


if __name__ == "__main__":
    main()
