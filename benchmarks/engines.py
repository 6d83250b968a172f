"""Engine benchmark: speed ratios, accuracy, compile/cache start-up, Monte Carlo, memory.

Run ``python benchmarks/engines.py`` (add ``--quick`` to skip the slow agreement table).
Everything is measured in this one run on this machine and printed as ratios; nothing
here is asserted (timings are noisy).

Measured:

1. sim-a (15 s, proposed) through a plain python-control interconnect as a new user
   would write it (``input_output_response`` with its default RK45 tolerances), the
   ``blocks`` engine (RK45 at the scenario's tolerances) and the ``fast`` engine; each
   one's largest estimate error at t = 15 s against a tightly converged run (fast engine,
   step / 4).
2. Compile time on first use (fresh numba cache) and the start of a second process with
   the cache (import + first 15 s run).
3. A 200-run Monte Carlo of sim-b (noise seeds 0..199) through ``sweep`` on the local cores.
4. Memory: peak Python allocation of a run against the bytes its Result returns, for two
   solver steps (no growth with the number of steps).
5. (unless --quick) fast vs blocks at t = 15 s for every law of sim-a and sim-b
   (``--jobs 2`` runs them on two processes; ``--agreement sim-b`` runs only this table,
   for one scenario).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import tracemalloc
from concurrent.futures import ProcessPoolExecutor

import control as ct
import numpy as np

import servolab as sl

LAWS = ["gradient", "sigma", "emod", "proposed", "finite-time"]


def timed(fn, *args, **kw):
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0


def naive_interconnect(sc):
    """What a new user writes: the blocks, interconnect, default solver settings."""
    sys_ = sl.blocks.closed_loop(sc)
    t = np.linspace(0.0, sc.t_final, int(round(sc.t_final / sc.sample_dt)) + 1)
    resp = ct.input_output_response(sys_, t, 0.0, sl.blocks.initial_state(sc))
    return resp.outputs[-sc.n_params :, -1]


def startup(cache_dir: str) -> float:
    code = (
        "import time; t0 = time.perf_counter(); import servolab as sl; "
        "sl.simulate(sl.scenarios.get('sim-a')); print(time.perf_counter() - t0)"
    )
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True
    )
    return float(out.stdout.strip().splitlines()[-1])


def result_bytes(res) -> int:
    return sum(v.nbytes for v in vars(res).values() if isinstance(v, np.ndarray))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the agreement table (5.)")
    ap.add_argument("--runs", type=int, default=200, help="Monte Carlo runs (default 200)")
    ap.add_argument("--jobs", type=int, default=1, help="processes for table 5 (default 1)")
    ap.add_argument(
        "--agreement", choices=["sim-a", "sim-b"], help="only table 5, for this scenario"
    )
    args = ap.parse_args()
    if args.agreement:
        agreement(args.jobs, (args.agreement,))
        return
    sc = sl.scenarios.get("sim-a", law="proposed")
    print(f"servolab {sl.__version__}, python-control {ct.__version__}, {os.cpu_count()} cores\n")

    print("1. sim-a, 15 s, proposed law")
    sl.simulate(sc.replace(t_final=0.01))  # compile both engines outside the timing
    sl.simulate(sc.replace(t_final=0.01), "blocks")
    ref = sl.simulate(sc.replace(rk4_step=sc.rk4_step / 4)).theta_hat[-1]
    fast, t_fast = timed(sl.simulate, sc)
    fast_times = [timed(sl.simulate, sc)[1] for _ in range(3)]
    t_fast = min([t_fast, *fast_times])
    blocks, t_blocks = timed(sl.simulate, sc, "blocks")
    naive, t_naive = timed(naive_interconnect, sc)
    rows = [
        ("python-control, default RK45", t_naive, naive),
        (
            f"blocks engine (RK45 rtol={sc.rtol:g}, max_step={sc.max_step:g})",
            t_blocks,
            blocks.theta_hat[-1],
        ),
        (f"fast engine (RK4, h={sc.rk4_step:g})", t_fast, fast.theta_hat[-1]),
    ]
    print(f"   {'engine':44s} {'time [s]':>9s} {'vs fast':>8s} {'max |err| at 15 s':>18s}")
    for name, secs, est in rows:
        print(f"   {name:44s} {secs:9.2f} {secs / t_fast:7.1f}x {np.max(np.abs(est - ref)):18.2e}")
    print(f"   ratio blocks/fast = {t_blocks / t_fast:.1f}x (target >= 50x)\n")

    print("2. compile and start-up")
    with tempfile.TemporaryDirectory() as cache:
        first = startup(cache)
        second = startup(cache)
    print(f"   first process, empty numba cache: {first:.1f} s (compiles the kernels)")
    print(f"   second process, with the cache:  {second:.2f} s (target < 2 s)\n")

    print(f"3. Monte Carlo: {args.runs} runs of sim-b (seeds 0..{args.runs - 1}) via sweep")
    scs = [sl.scenarios.get("sim-b", seed=i) for i in range(args.runs)]
    table, t_mc = timed(sl.sweep, scs, progress=False)
    th = table["theta_hat[theta]"]
    print(
        f"   {t_mc:.1f} s on {os.cpu_count()} cores (target < 40 s); "
        f"{int(table['diverged'].sum())} diverged; theta_hat(15) = {th.mean():.4f} "
        f"+- {th.std():.4f} (true 8)\n"
    )

    print("4. memory: peak allocation of one run vs what its Result holds")
    for h in (sc.rk4_step, sc.rk4_step / 2):
        tracemalloc.start()
        res = sl.simulate(sc.replace(rk4_step=h))
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        print(
            f"   step {h:.1e} s ({int(round(sc.t_final / h))} steps): peak "
            f"{peak / 1e6:.1f} MB, Result {result_bytes(res) / 1e6:.1f} MB, "
            f"ratio {peak / result_bytes(res):.2f}"
        )
    print()

    if args.quick:
        return
    agreement(args.jobs)


def agree(name: str, law: str) -> str:
    """One row of table 5: fast against blocks at t = 15 s, same scenario and noise."""
    s = sl.scenarios.get(name, law=law)
    try:
        f, tf = timed(sl.simulate, s)
        b, tb = timed(sl.simulate, s, "blocks")
    except sl.SimulationDiverged as exc:
        return f"   {name} {law:12s} diverged: {exc}"
    diff = np.max(np.abs(f.theta_hat[-1] - b.theta_hat[-1]))
    return (
        f"   {name} {law:12s} {diff:9.2e}   (fast {tf:.2f} s, blocks {tb:.1f} s, "
        f"{tb / tf:.0f}x; fast redid {f.extra['steps_redone']} steps for their error)"
    )


def agreement(jobs: int, names: tuple[str, ...] = ("sim-a", "sim-b")) -> None:
    """Table 5 (each sim-b blocks run takes minutes: held noise restarts RK45 every ms)."""
    print("5. fast vs blocks, max |theta_hat_fast - theta_hat_blocks| at t = 15 s (target 1e-3)")
    cases = [(name, law) for name in names for law in LAWS]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for row in pool.map(agree, *zip(*cases, strict=True)):
            print(row, flush=True)


if __name__ == "__main__":
    main()
