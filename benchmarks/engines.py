"""Engine benchmark: speed ratios, accuracy, compile/cache start-up, Monte Carlo, memory.

Run ``python benchmarks/engines.py`` (add ``--quick`` to skip the slow agreement table).
Everything is measured in this one run on this machine and printed as ratios; nothing
here is asserted (timings are noisy).

Measured:

0. sim-a (15 s, proposed) through ``sl.simulate`` returning its full Result including
   ``res.pe_margin`` (lambda_min(P1) at every sample) against a C program of the same
   fused loop (``benchmarks/c_reference/loop.c``, compiled here with ``cc -O3
   -march=native``; skipped with a message where there is no C compiler): both
   alternately, several repeats, medians; the ratio is the target (at most 2x).
1. sim-a (15 s, proposed) through a plain python-control interconnect as a new user
   would write it (``input_output_response`` with its default RK45 tolerances), the
   ``blocks`` engine (RK45 at the scenario's tolerances) and the ``fast`` engine; each
   one's largest estimate error at t = 15 s against a tightly converged run (fast engine,
   step / 4).
2. Compile time on first use (fresh numba cache): the first process (import, compile of
   the fast engine, one function for every configuration, and sim-a's 15 s run), the
   first simulate of each further engine and law (each compiles nothing new but what a
   new engine needs), and the start of a second process with the cache (import + first
   15 s run); the sampled-data engine's first use as the first compile of a fresh
   process (numba's start-up included); the median time of one
   ``DiscreteController.step`` (the 100 Hz controller). ``benchmarks/jit_before_after.py``
   compares these with servolab before issue 38.
3. A 200-run Monte Carlo of sim-b (noise seeds 0..199) through ``sweep`` on the local cores.
4. Memory: peak Python allocation of a run against the bytes its Result returns, for two
   solver steps (no growth with the number of steps).
5. (unless --quick) fast vs blocks at t = 15 s for every law of sim-a and sim-b
   (``--jobs 2`` runs them on two processes; ``--agreement sim-b`` runs only this table,
   for one scenario).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tracemalloc
from concurrent.futures import ProcessPoolExecutor

import control as ct
import numpy as np

import servolab as sl

HERE = os.path.dirname(os.path.abspath(__file__))
C_SOURCE = os.path.join(HERE, "c_reference", "loop.c")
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


def build_c(out_dir: str) -> str | None:
    """Compile the C reference; None (and a message) if there is no C compiler."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        print("   no C compiler (cc) found: the C reference is skipped")
        return None
    exe = os.path.join(out_dir, "loop")
    cmd = [cc, "-O3", "-march=native", C_SOURCE, "-o", exe, "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode:
        print(f"   {' '.join(cmd)} failed: the C reference is skipped\n{proc.stderr}")
        return None
    return exe


def run_c(exe: str, repeats: int = 3) -> tuple[float, np.ndarray]:
    """Median seconds of one 15 s run of the C reference, and its Theta_hat(15)."""
    out = subprocess.run([exe, str(repeats)], capture_output=True, text=True, check=True)
    words = out.stdout.split()
    return float(words[1]), np.array([float(w) for w in words[words.index("theta") + 1 :]])


def versus_c(sc, repeats: int = 7) -> None:
    """Section 0: the fast engine (full Result and pe_margin) against the C reference."""

    def full_run():
        res = sl.simulate(sc)
        res.pe_margin  # noqa: B018 - lambda_min(P1) at every sample, computed here
        return res

    with tempfile.TemporaryDirectory() as tmp:
        exe = build_c(tmp)
        if exe is None:
            return
        full_run()
        t_c, t_py, ratios = [], [], []
        for _ in range(repeats):  # alternate, so that both see the same load
            c, theta_c = run_c(exe)
            res, f = timed(full_run)
            t_c.append(c)
            t_py.append(f)
            ratios.append(f / c)
    print(
        f"   C reference (cc -O3 -march=native): median {np.median(t_c):.4f} s "
        f"(min {min(t_c):.4f})\n"
        f"   fast engine, sl.simulate + pe_margin: median {np.median(t_py):.4f} s "
        f"(min {min(t_py):.4f})\n"
        f"   ratio fast/C: median {np.median(ratios):.2f}x over {repeats} alternating "
        f"pairs (target <= 2x); |Theta_hat(15) C - fast| = "
        f"{np.max(np.abs(theta_c - res.theta_hat[-1])):.1e}\n"
    )


#: Run in a fresh process on an empty cache: the first-call time of each compiled
#: function, callees first (so that each time is that function's own compile).
COMPILE_PROBE = """
import json, time
import numpy as np
t0 = time.perf_counter()
import servolab as sl
from servolab.data import layout as md
from servolab.engines import fast
from servolab.engines import digital
times = {"import servolab": time.perf_counter() - t0}
sc = sl.scenarios.get("sim-a", t_final=0.01)
t = time.perf_counter(); sl.simulate(sc); times["first simulate (fast): the engine's compile"] = (
    time.perf_counter() - t)
t = time.perf_counter(); sl.simulate(sc.replace(law="finite-time"))
times["first simulate of (31) with (30): the same loop"] = (
    time.perf_counter() - t)
t = time.perf_counter(); sl.simulate(sc.replace(law="drem"))
times["first simulate of law drem: the same loop"] = (
    time.perf_counter() - t)
t = time.perf_counter(); sl.simulate(sc).pe_margin
times["Result.pe_margin (kernels.excitation.warm_margins), first call"] = (
    time.perf_counter() - t)
exp = sl.scenarios.get("exp-1", t_final=0.05)
t = time.perf_counter(); sl.simulate(exp, "sampled")
times["sampled engine, first simulate (exp-1)"] = (
    time.perf_counter() - t)
t = time.perf_counter(); sl.simulate(exp.replace(law="sigma"), "sampled")
times["sampled engine, first simulate of a second law (sigma): the same loop"] = (
    time.perf_counter() - t)
t = time.perf_counter(); digital.DiscreteController(sl.scenarios.get("exp-1")).warm_up()
times["DiscreteController.step, first call"] = time.perf_counter() - t
print(json.dumps(times))
"""


def compile_times(cache_dir: str) -> dict[str, float]:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run(
        [sys.executable, "-c", COMPILE_PROBE], env=env, check=True, capture_output=True, text=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def step_median_us(n: int = 20000) -> float:
    """Median time of one DiscreteController.step [us] (exp-1, the 100 Hz loop)."""
    ctl = sl.digital.DiscreteController(sl.scenarios.get("exp-1"))
    ctl.warm_up()
    times = np.empty(n)
    clock = time.perf_counter
    for k in range(n):
        t0 = clock()
        ctl.step(k * 0.01, 0.1 * math.sin(k * 0.01), 0.1 * math.cos(k * 0.01))
        times[k] = clock() - t0
    return float(np.median(times) * 1e6)


def _fresh_process(code: str, cache_dir: str, **set_vars: str) -> float:
    """The number the last line of ``code``, run in a fresh process on ``cache_dir`` (with
    the environment variables ``set_vars``), prints."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, **set_vars)
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True
    )
    return float(out.stdout.strip().splitlines()[-1])


def startup(cache_dir: str) -> float:
    """Import servolab and run sim-a (15 s) in a fresh process [s]."""
    code = (
        "import time; t0 = time.perf_counter(); import servolab as sl; "
        "sl.simulate(sl.scenarios.get('sim-a')); print(time.perf_counter() - t0)"
    )
    return _fresh_process(code, cache_dir)


def sampled_first_use(cache_dir: str) -> float:
    """The sampled-data engine's first simulate (exp-1, 0.05 s) as the first compile of a
    fresh process (numba's own start-up included; the import is not) [s]."""
    code = (
        "import time, servolab as sl; exp = sl.scenarios.get('exp-1', t_final=0.05); "
        "t0 = time.perf_counter(); sl.simulate(exp, 'sampled'); print(time.perf_counter() - t0)"
    )
    return _fresh_process(code, cache_dir)


def result_bytes(res) -> int:
    return sum(v.nbytes for v in vars(res).values() if isinstance(v, np.ndarray))


def blocks_vs_fast(sc) -> None:
    """Section 1: python-control as a user writes it, the blocks engine, the fast engine."""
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the agreement table (5.)")
    ap.add_argument(
        "--no-blocks", action="store_true", help="skip 1. (the blocks and python-control runs)"
    )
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

    print("0. sim-a, 15 s, proposed law: fast engine vs a C reference of the same loop")
    versus_c(sc)

    if not args.no_blocks:
        blocks_vs_fast(sc)
    print("2. compile and start-up")
    with tempfile.TemporaryDirectory() as cache:
        first = startup(cache)
        second = startup(cache)
    with tempfile.TemporaryDirectory() as cache:
        per_function = compile_times(cache)
    with tempfile.TemporaryDirectory() as cache:
        sampled_first = sampled_first_use(cache)
    print(
        f"   first process, empty numba cache: {first:.1f} s (import + compile + sim-a; "
        "target: <= 12 s)"
    )
    print(f"   second process, with the cache:  {second:.2f} s (target < 1 s)")
    print("   first call of each compiled function on an empty cache (callees first):")
    for name, secs in per_function.items():
        print(f"     {name:66s} {secs:6.2f} s")
    print(
        f"   sampled engine, first simulate as a fresh process's first compile: "
        f"{sampled_first:.2f} s (target <= 10 s)"
    )
    print(f"   DiscreteController.step: median {step_median_us():.1f} us (target: near 3 us)\n")

    print(f"3. Monte Carlo: {args.runs} runs of sim-b (seeds 0..{args.runs - 1}) via sweep")
    scs = [sl.scenarios.get("sim-b", seed=i) for i in range(args.runs)]
    table, t_mc = timed(sl.sweep, scs, progress=False)
    th = table["theta_hat[theta]"]
    print(
        f"   {t_mc:.1f} s on {os.cpu_count()} cores (target <= 8 s); "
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
