"""The times the user docs quote, measured in one run and written into the docs.

Run from the repository root::

    python benchmarks/doc_times.py                 # measure and print (about a minute)
    python benchmarks/doc_times.py --write         # ... and rewrite the docs' measured blocks
    python benchmarks/doc_times.py --json F        # ... and keep the measurement in F
    python benchmarks/doc_times.py --write --from F  # rewrite from a kept measurement

Every wall-clock time that docs/quickstart.md, docs/troubleshooting.md (its first heading's
block) and the README's "Numerics" section quote sits in a measured block::

    <!-- measured: NAME -->
    ... text written by this script from one measurement ...
    <!-- /measured -->

where NAME is a key of :data:`BLOCKS`; ``--write`` replaces the text between the markers
and nothing else, and keeps the measurement in ``benchmarks/doc_times.json``
(``tests/docs/test_doc_times.py`` checks that every time in those docs sits in such a block,
that each block is the text of the kept measurement, and that the writer round-trips one).
Each block gives the machine's speed beside its times: the C reference loop
(``benchmarks/c_reference/loop.c``, 15 s of sim-a in C, ``cc -O3 -march=native``), timed
at the start and at the end of the run, and the load average. Measured, on an empty numba
cache of its own (a new ``XDG_CACHE_HOME``, as on a new machine):

- ``compile``: ``servolab simulate sim-a --json`` in a fresh process: its ``seconds.compile``
  (the first short call: numba compiles the fast engine's loop for sim-a, which serves
  every law and controller of section V);
- ``warm``: three more fresh processes, now with the cache: import servolab and run sim-a
  (15 s), wall time from the process's start to its end;
- ``run``: in this process, sim-a with its full Result (``pe_margin`` at every sample),
  alternated with the C reference: medians and the ratio;
- ``redo``: sim-b with the gradient law (where the error control redoes most steps)
  against sim-b with the proposed law, medians of three;
- ``monte_carlo``: 200 runs of sim-b (seeds 0..199) through ``sweep`` (threads).

After a change of the compile machinery, run ``python benchmarks/doc_times.py --write`` and
commit the docs it rewrites.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
C_SOURCE = ROOT / "benchmarks" / "c_reference" / "loop.c"
#: A measured block: its name, its text.
BLOCK = re.compile(r"(<!-- measured: ([\w-]+) -->\n)(.*?)(<!-- /measured -->)", re.S)
WIDTH = 95
#: The measurement the docs were last written from (``--write`` keeps it; the tests read it).
KEPT = ROOT / "benchmarks" / "doc_times.json"

WARM = """
import servolab as sl
sl.simulate(sl.scenarios.get("sim-a"))
"""


def build_c(out_dir: str) -> str | None:
    """The C reference loop compiled into ``out_dir``; None where there is no C compiler."""
    exe = os.path.join(out_dir, "loop")
    cmd = [os.environ.get("CC", "cc"), "-O3", "-march=native", str(C_SOURCE), "-o", exe, "-lm"]
    try:
        subprocess.run(cmd, check=True, capture_output=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return exe


def time_c(exe: str | None, repeats: int = 5) -> float | None:
    """Median seconds of one 15 s run of the C reference loop (None: no compiler)."""
    if exe is None:
        return None
    out = subprocess.run([exe, str(repeats)], capture_output=True, text=True, check=True)
    return float(out.stdout.split()[1])


def _env(cache: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env |= {"XDG_CACHE_HOME": cache, "SERVOLAB_COMPILE_NOTICE": "0", "MPLBACKEND": "Agg"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def _median_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def measure(say: Callable[[str], None] = print) -> dict:
    """Every number the blocks quote (seconds), measured now on an empty cache of its own."""
    tmp = tempfile.TemporaryDirectory()
    exe = build_c(tmp.name)
    values: dict = {"cores": os.cpu_count(), "load": [round(os.getloadavg()[0], 1)]}
    values["date"] = time.strftime("%Y-%m-%d", time.gmtime())
    values["c_reference"] = [time_c(exe)]
    say(f"C reference loop: {values['c_reference'][0]} s")
    cache = os.path.join(tmp.name, "cache")
    env = _env(cache)
    summary = Path(tmp.name) / "summary.json"
    cmd = [sys.executable, "-m", "servolab.cli", "simulate", "sim-a", "--json", str(summary)]
    subprocess.run(cmd, env=env, check=True, capture_output=True, cwd=ROOT)
    values["compile"] = json.loads(summary.read_text())["seconds"]["compile"]
    say(f"compile: {values['compile']} s (the fast engine's loop for sim-a, empty cache)")
    warm = []
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", WARM], env=env, check=True, cwd=ROOT)
        warm.append(time.perf_counter() - t0)
    values["warm"] = warm
    say(f"warm: {', '.join(f'{w:.2f}' for w in warm)} s (new process, import + sim-a)")
    os.environ.update(env)  # this process uses the same cache, set before servolab loads
    sys.path.insert(0, str(ROOT))
    import servolab as sl

    sc = sl.scenarios.get("sim-a")

    def full_run():
        sl.simulate(sc).pe_margin  # noqa: B018 - lambda_min(P1) at every sample

    full_run()
    runs, ratios = [], []
    for _ in range(5):  # alternately, so that both see the same load
        c = time_c(exe, 1)
        runs.append(_median_time(full_run, 1))
        if c is not None:
            ratios.append(runs[-1] / c)
    values["run"] = [statistics.median(runs)]
    values["run_ratio"] = [min(ratios), max(ratios)] if ratios else [None]
    say(f"run: median {values['run'][0]:.3f} s, {span(values['run_ratio'], '.1f')}x C")
    for law in ("gradient", "proposed"):
        b = sl.scenarios.get("sim-b", law=law)
        sl.simulate(b.replace(t_final=0.01))
        values[f"sim_b_{law}"] = [_median_time(lambda b=b: sl.simulate(b), 3)]
    say(f"sim-b: gradient {values['sim_b_gradient'][0]:.3f} s, proposed "
        f"{values['sim_b_proposed'][0]:.3f} s")  # fmt: skip
    scs = [sl.scenarios.get("sim-b", seed=i) for i in range(200)]
    values["monte_carlo"] = [_median_time(lambda: sl.sweep(scs, progress=False), 1)]
    say(f"monte carlo: {values['monte_carlo'][0]:.1f} s (200 runs of sim-b)")
    values["c_reference"].append(time_c(exe))
    values["load"].append(round(os.getloadavg()[0], 1))
    say(f"C reference loop after: {values['c_reference'][1]} s")
    tmp.cleanup()
    return values


def span(values: list[float | None], fmt: str) -> str:
    """``values`` as one number or a range ``low-high`` in the format ``fmt``."""
    found = [v for v in values if v is not None]
    if not found:
        return "(not measured)"
    low, high = format(min(found), fmt), format(max(found), fmt)
    return low if low == high else f"{low}-{high}"


def machine(v: dict) -> str:
    """The machine's speed beside the times: the C reference and the load average."""
    return (
        f"on a {v['cores']}-core machine whose C reference loop took "
        f"{span(v['c_reference'], '.3f')} s (`benchmarks/c_reference/loop.c`, timed before "
        f"and after), load average {span(v['load'], '.1f')}, {v['date']}"
    )


def _quickstart(v: dict) -> str:
    return (
        "Everything works offline once installed. The kernels are compiled by numba the "
        "first time they are used, a line on stderr says so, and cached on disk. The fast "
        "engine is compiled once for every configuration (the law, controller, basis, "
        "friction and sizes are read as it runs): "
        f"{span([v['compile']], '.1f')} s at sim-a's first run. A new process then imports "
        f"servolab and runs a 15 s simulation of sim-a in {span(v['warm'], '.2f')} s, of which the "
        f"run itself takes {span(v['run'], '.3f')} s. Measured by `python "
        f"benchmarks/doc_times.py` {machine(v)}."
    )


def _troubleshooting(v: dict) -> str:
    return (
        f"On an empty cache, the fast engine's loop for sim-a compiled in "
        f"{span([v['compile']], '.1f')} s, and a new process with the cache then imported "
        f"servolab and ran sim-a in {span(v['warm'], '.2f')} s, {machine(v)} (`python "
        "benchmarks/doc_times.py`; a loaded or slower machine takes longer in proportion)."
    )


def _readme(v: dict) -> str:
    return (
        f"`python benchmarks/doc_times.py` measured, {machine(v)}: sim-a, 15 s, with its "
        "full Result (λmin(P1) at every sample) in a median "
        f"{span(v['run'], '.3f')} s, {span(v['run_ratio'], '.1f')} times the C reference "
        "loop's time, alternated with it (the same loop in C, "
        "`benchmarks/c_reference/loop.c`); sim-b with the gradient law, where the error "
        f"control redoes most steps, in {span(v['sim_b_gradient'], '.2f')} s against "
        f"{span(v['sim_b_proposed'], '.3f')} s with the proposed law; a 200-run sim-b Monte "
        f"Carlo through `sweep` (threads, one per core) in {span(v['monte_carlo'], '.1f')} s; "
        "the first compile of the fast engine's loop for sim-a (on an empty cache; it then "
        "runs every law, controller and basis, and says so on stderr) "
        f"{span([v['compile']], '.1f')} s, after which a new process imports servolab and "
        f"runs sim-a in {span(v['warm'], '.2f')} s."
    )


#: name -> (file, text of the block from a measurement)
BLOCKS: dict[str, tuple[str, Callable[[dict], str]]] = {
    "first-use": ("docs/quickstart.md", _quickstart),
    "first-compile": ("docs/troubleshooting.md", _troubleshooting),
    "engine-speed": ("README.md", _readme),
}


def rewrite(text: str, values: dict) -> str:
    """``text`` with the body of every measured block written from ``values``.

    Raises
    ------
    KeyError
        For a block whose name is not in :data:`BLOCKS`.
    """

    def body(match: re.Match) -> str:
        name = match.group(2)
        _, render = BLOCKS[name]
        return match.group(1) + textwrap.fill(render(values), WIDTH) + "\n" + match.group(4)

    return BLOCK.sub(body, text)


def write(values: dict, root: Path = ROOT) -> list[str]:
    """Rewrite the measured blocks of every file of :data:`BLOCKS` under ``root``.

    Returns the files changed. Each block of :data:`BLOCKS` must be in its file once.
    """
    changed = []
    for file in sorted({f for f, _ in BLOCKS.values()}):
        path = root / file
        text = path.read_text()
        names = [m.group(2) for m in BLOCK.finditer(text)]
        wanted = sorted(n for n, (f, _) in BLOCKS.items() if f == file)
        if sorted(names) != wanted:
            raise SystemExit(f"{file}: measured blocks {names}, expected {wanted}")
        new = rewrite(text, values)
        if new != text:
            path.write_text(new)
            changed.append(file)
    return changed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help="rewrite the docs' measured blocks")
    ap.add_argument("--json", metavar="FILE", help="also write the measurement to FILE")
    ap.add_argument("--from", dest="source", metavar="FILE", help="a kept measurement")
    args = ap.parse_args(argv)
    values = json.loads(Path(args.source).read_text()) if args.source else measure()
    if args.json:
        Path(args.json).write_text(json.dumps(values, indent=2) + "\n")
    for name, (file, render) in BLOCKS.items():
        print(f"\n[{name}] {file}:\n{textwrap.fill(render(values), WIDTH)}")
    if args.write:
        KEPT.write_text(json.dumps(values, indent=2) + "\n")
        changed = write(values)
        print(f"\nrewrote {', '.join(changed) if changed else 'nothing (no change)'} and kept "
              f"the measurement in {KEPT.relative_to(ROOT)}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
