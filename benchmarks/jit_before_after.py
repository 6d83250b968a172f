"""Before and after issue 38 (servolab's own numba compiler replaced by numba's public API),
measured in one run, alternating fresh processes, printed as ratios after/before.

    git worktree add /tmp/base e7c858c      # servolab before (main at e7c858c)
    python benchmarks/jit_before_after.py --base /tmp/base [--repeats 3] [--quick]

Each measurement runs in a fresh Python process, the servolab "before" from ``--base``
(``PYTHONPATH``), "after" this checkout, each with its own numba cache folder
(``NUMBA_CACHE_DIR``), before and after alternately, ``--repeats`` times:

1. cold: import and the first ``simulate(sim-a)`` on an empty cache [s wall, s CPU];
2. warm: import and ``simulate(sim-a)`` (15 s) in a second process on that cache [s];
3. sampled: the sampled engine's first ``simulate(exp-1)`` as the first compile of a
   fresh process on an empty cache [s wall];
4. run: the fast engine's 15 s of sim-a (``engine.integrate``, the best of 7, thread CPU
   time: the machine may be shared) beside the C reference loop
   (``benchmarks/c_reference/loop.c``, ``cc -O3 -march=native``), their ratio;
   ``DiscreteController.step`` [us, median of 20000]; and (unless ``--quick``) the
   200-run Monte Carlo of sim-b through ``sweep`` [s wall].

Nothing is asserted: timings are noisy; the ratios are the result.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
AFTER = HERE.parent

COLD = """
import json, resource, time
t0 = time.perf_counter()
import servolab as sl
sl.simulate(sl.scenarios.get("sim-a", t_final=0.01))
wall = time.perf_counter() - t0
use = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"wall": wall, "cpu": use.ru_utime + use.ru_stime}))
"""

WARM = """
import json, time
t0 = time.perf_counter()
import servolab as sl
sl.simulate(sl.scenarios.get("sim-a"))
print(json.dumps({"wall": time.perf_counter() - t0}))
"""

SAMPLED = """
import json, time
import servolab as sl
exp = sl.scenarios.get("exp-1", t_final=0.05)
t0 = time.perf_counter()
sl.simulate(exp, "sampled")
print(json.dumps({"wall": time.perf_counter() - t0}))
"""

RUN = """
import json, math, sys, time
import numpy as np
import servolab as sl
from servolab import engine, model as md  # the short names both trees resolve
sc = sl.scenarios.get("sim-a")
m, x0, st = md.pack(sc), md.initial_state(sc), md.fast_settings(sc)
engine.integrate(x0, sc.t_final, st, m)
ts = []
for _ in range(7):
    t0 = time.thread_time(); engine.integrate(x0, sc.t_final, st, m)
    ts.append(time.thread_time() - t0)
ctl = sl.digital.DiscreteController(sl.scenarios.get("exp-1"))
ctl.warm_up()
steps = np.empty(20000)
for k in range(steps.size):
    t0 = time.perf_counter()
    ctl.step(k * 0.01, 0.1 * math.sin(k * 0.01), 0.1 * math.cos(k * 0.01))
    steps[k] = time.perf_counter() - t0
out = {"fast": min(ts), "step_us": float(np.median(steps) * 1e6)}
if sys.argv[1] == "mc":
    base = sl.scenarios.get("sim-b")
    t0 = time.perf_counter()
    sl.sweep([base.replace(seed=s) for s in range(200)], progress=False)
    out["mc"] = time.perf_counter() - t0
print(json.dumps(out))
"""


def fresh(code: str, root: str, cache: str, *args: str) -> dict:
    """Run ``code`` in a fresh process importing servolab from ``root`` with numba's cache
    in ``cache``; its last line's JSON."""
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_DISABLE_JIT",)}
    env.update(PYTHONPATH=root, NUMBA_CACHE_DIR=cache, SERVOLAB_COMPILE_NOTICE="0")
    env["MPLBACKEND"] = "Agg"
    out = subprocess.run(
        [sys.executable, "-c", code, *args], env=env, cwd=tempfile.gettempdir(),
        capture_output=True, text=True, timeout=3600,
    )  # fmt: skip
    if out.returncode:
        raise RuntimeError(f"{root}: {out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def c_reference(tmp: str) -> float | None:
    """Median seconds of one 15 s run of the C reference loop (None without a compiler)."""
    exe = os.path.join(tmp, "cref")
    src = HERE / "c_reference" / "loop.c"
    try:
        subprocess.run(["cc", "-O3", "-march=native", str(src), "-o", exe, "-lm"], check=True)
        out = subprocess.run([exe, "3"], capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return float(out.stdout.split()[1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="/tmp/base", help="a checkout of servolab before")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="no Monte Carlo")
    args = ap.parse_args()
    roots = {"before": str(Path(args.base).resolve()), "after": str(AFTER)}
    rows: dict[str, dict[str, list[float]]] = {k: {} for k in roots}
    c_times = []
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.repeats):
            for side, root in roots.items():  # alternate, so both see the same load
                cache = os.path.join(tmp, f"{side}-{rep}")
                add = rows[side].setdefault
                cold = fresh(COLD, root, cache)
                add("cold wall [s]", []).append(cold["wall"])
                add("cold CPU [s]", []).append(cold["cpu"])
                add("warm 2nd process [s]", []).append(fresh(WARM, root, cache)["wall"])
                run = fresh(RUN, root, cache, "mc" if not args.quick and rep == 0 else "-")
                add("fast run, sim-a 15 s [s CPU]", []).append(run["fast"])
                add("DiscreteController.step [us]", []).append(run["step_us"])
                if "mc" in run:
                    add("Monte Carlo sim-b 200 runs [s]", []).append(run["mc"])
                wall = fresh(SAMPLED, root, os.path.join(tmp, f"{side}-{rep}-s"))["wall"]
                add("sampled first use [s]", []).append(wall)
                c_times.append(c_reference(tmp) or float("nan"))
                print(f"repeat {rep + 1} {side}: done", file=sys.stderr, flush=True)
    c = float(np.nanmedian(c_times)) if c_times else float("nan")
    print(f"C reference loop (cc -O3 -march=native), median: {c:.4f} s "
          f"(range {np.nanmin(c_times):.4f}-{np.nanmax(c_times):.4f} s)")  # fmt: skip
    print(f"{'':34s} {'before':>18s} {'after':>18s}  after/before")
    for key in rows["after"]:
        b, a = np.array(rows["before"][key]), np.array(rows["after"][key])
        rng = lambda v: f"{np.median(v):7.3f} ({v.min():.3f}-{v.max():.3f})"  # noqa: E731
        print(f"{key:34s} {rng(b):>18s} {rng(a):>18s}  {np.median(a) / np.median(b):.2f}x")
    fb, fa = (np.median(rows[s]["fast run, sim-a 15 s [s CPU]"]) for s in ("before", "after"))
    print(f"fast/C: before {fb / c:.2f}x, after {fa / c:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
