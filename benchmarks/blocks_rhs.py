"""Blocks engine: where a right-hand-side call's time goes, and seconds per simulated second.

Run ``python benchmarks/blocks_rhs.py [--window 1.0]``. Measured in this one run (timings
are noisy on a shared machine; nothing is asserted):

1. One right-hand-side call of ``blocks.closed_loop(sim-a)`` (``loop._rhs``, what
   ``solve_ivp`` calls): its total, and the part spent in servolab's block functions
   (every ``_out`` and ``_rhs`` of the five blocks, timed by wrapping them); the rest is
   python-control's own interconnect overhead (its static-output passes, index
   bookkeeping, copies).
2. ``sl.simulate(sim-a cut to --window seconds, engine="blocks")`` (RK45 at the
   scenario's tolerances) and the same loop through ``ct.input_output_response`` with
   python-control's default tolerances: wall seconds per simulated second.
"""

from __future__ import annotations

import argparse
import collections
import time

import control as ct
import numpy as np

import servolab as sl
from servolab import blocks


def rhs_split(n: int = 2000) -> tuple[float, float]:
    """(seconds per loop._rhs call, of which in servolab's block functions)."""
    sc = sl.scenarios.get("sim-a")
    loop = blocks.closed_loop(sc)
    x0 = blocks.initial_state(sc)
    u = np.zeros(0)
    loop._update_params(None)
    loop._rhs(0.0, x0, u)
    t0 = time.perf_counter()
    for i in range(n):
        loop._rhs(1e-3 * i / n, x0, u)
    whole = (time.perf_counter() - t0) / n
    spent = collections.Counter()
    for s in loop.syslist:
        for kind in ("_out", "_rhs"):
            f = getattr(s, kind)

            def wrap(*a, _f=f, _k=(s.name, kind)):
                t = time.perf_counter()
                r = _f(*a)
                spent[_k] += time.perf_counter() - t
                return r

            setattr(s, kind, wrap)
    for i in range(n):
        loop._rhs(1e-3 * i / n, x0, u)
    for k, v in sorted(spent.items()):
        print(f"   {k[0]:>10s}.{k[1]:<4s} {v / n * 1e6:7.1f} us per right-hand side")
    return whole, sum(spent.values()) / n


def per_simulated_second(window: float) -> tuple[float, float]:
    """Wall seconds per simulated second: simulate(engine='blocks'), python-control defaults."""
    sc = sl.scenarios.get("sim-a", t_final=window)
    t0 = time.perf_counter()
    sl.simulate(sc, engine="blocks")
    engine = (time.perf_counter() - t0) / window
    t = np.linspace(0.0, window, int(round(window / sc.sample_dt)) + 1)
    t0 = time.perf_counter()
    ct.input_output_response(blocks.closed_loop(sc), t, 0.0, blocks.initial_state(sc))
    default = (time.perf_counter() - t0) / window
    return engine, default


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window", type=float, default=1.0, help="simulated seconds")
    args = parser.parse_args()
    sl.simulate(sl.scenarios.get("sim-a", t_final=0.01), engine="blocks")  # compile/load
    print("1. one right-hand-side call of closed_loop(sim-a):")
    whole, ours = rhs_split()
    print(f"   total {whole * 1e6:.0f} us: servolab's blocks {ours * 1e6:.0f} us, "
          f"python-control {(whole - ours) * 1e6:.0f} us")  # fmt: skip
    engine, default = per_simulated_second(args.window)
    print(
        f"2. sim-a, {args.window:g} s: simulate(engine='blocks') {engine:.1f} s per simulated "
        f"second; input_output_response with python-control's defaults {default:.1f} s"
    )


if __name__ == "__main__":
    main()
