"""The checks' budget: the test suite, ``python -m derivations`` and the book, timed.

Run from the repository root::

    python benchmarks/budget.py                # suite, derivations, book, cells (~15 min)
    python benchmarks/budget.py --only suite   # or derivations, book, cells; --hog: a CPU hog

Every part runs in a fresh process on an EMPTY numba cache (a new ``XDG_CACHE_HOME``), as
on a new machine: the suite as the README's test command runs it (``python -m pytest``,
with its default options from ``pyproject.toml``), ``python -m derivations`` as a user
types it, and the book as ``jupyter-book build book`` with a new execution cache (every
notebook executed). The machine's speed is printed first, as the time of the C reference
loop (``benchmarks/c_reference/loop.c``, 15 s of sim-a; 0.037-0.13 s on the machines met so
far), so that times from different machines can be compared. Budgets (issue on the checks'
budget, quiet 2-core machine): suite <= 8 min, derivations <= 20 s, book <= 3 min, and no
notebook cell over a quarter of the book's cell timeout ("cells": the slowest cell, from an
execution of every notebook and of the book's pages with code cells, one after another, with
nbclient's cell timings on an empty numba cache; ``--only book`` also prints each page's
slowest cell as the build ran it, beside the other pages).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from engines import build_c, run_c  # noqa: E402

#: budgets on a quiet 2-core machine [s]
BUDGET = {"suite": 8 * 60, "derivations": 20, "book": 3 * 60, "cells": 30}
PARTS = ("suite", "derivations", "book", "cells")
#: the book's execution timeout per cell [s]
CELL_TIMEOUT = yaml.safe_load((ROOT / "book" / "_config.yml").read_text())["execute"]["timeout"]


def fresh_env(tmp: str) -> dict[str, str]:
    """The environment with an empty numba cache (and no user override of it)."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = os.path.join(tmp, "xdg")
    env.setdefault("MPLBACKEND", "Agg")
    return env


def timed_run(cmd: list[str], env: dict[str, str], log: Path) -> tuple[float, int]:
    """Run ``cmd`` from the repository root, output to ``log``; (seconds, exit code)."""
    start = time.perf_counter()
    with open(log, "w") as out:
        proc = subprocess.run(cmd, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)
    return time.perf_counter() - start, proc.returncode


def machine_speed() -> str:
    """The C reference's median time on this machine, or why there is none."""
    with tempfile.TemporaryDirectory() as tmp:
        exe = build_c(tmp)
        if exe is None:
            return "no C reference (no C compiler)"
        seconds, _ = run_c(exe, repeats=5)
    return f"C reference loop (15 s of sim-a): {seconds:.3f} s"


def slowest(junit: Path, n: int = 20) -> tuple[list[tuple[str, float]], dict[str, float]]:
    """The ``n`` slowest tests (setup, call and teardown) and the seconds of every file."""
    cases = []
    for case in ET.parse(junit).getroot().iter("testcase"):
        # tests.<folder>.test_<name>[.<Class>]: the file is the parts up to test_<name>
        module = case.get("classname", "").split(".")
        last = next((i for i, p in enumerate(module) if p.startswith("test_")), len(module) - 1)
        file = "/".join(module[: last + 1]) + ".py"
        cases.append((file, f"{file}::{case.get('name')}", float(case.get("time", 0))))
    per_file: dict[str, float] = defaultdict(float)
    for file, _, seconds in cases:
        per_file[file] += seconds
    top = sorted(cases, key=lambda c: -c[2])[:n]
    return [(name, seconds) for _, name, seconds in top], dict(per_file)


def suite(tmp: str, extra: list[str]) -> float:
    junit = Path(tmp) / "junit.xml"
    log = Path(tmp) / "pytest.log"
    cmd = [sys.executable, "-m", "pytest", "-q", f"--junitxml={junit}", *extra]
    seconds, code = timed_run(cmd, fresh_env(tmp), log)
    tail = log.read_text(errors="replace").strip().splitlines()[-1:]
    print(f"suite: {seconds:.0f} s wall (exit {code}; {' '.join(tail)})")
    if junit.exists():
        top, per_file = slowest(junit)
        by_file: dict[str, list[tuple[str, float]]] = defaultdict(list)
        for name, s in top:
            by_file[name.split("::")[0]].append((name.split("::", 1)[1], s))
        print("  the 20 slowest tests, by file (seconds of the test's worker):")
        for file, tests in sorted(by_file.items(), key=lambda kv: -per_file[kv[0]]):
            print(f"  {file} (all its tests: {per_file[file]:.0f} s)")
            for name, s in tests:
                print(f"      {s:7.1f}  {name}")
        total = sum(per_file.values())
        print(f"  sum over all tests: {total:.0f} s (workers in parallel: wall < sum)")
    return seconds


def derivations(tmp: str) -> float:
    seconds, code = timed_run(
        [sys.executable, "-m", "derivations"], fresh_env(tmp), Path(tmp) / "derivations.log"
    )
    print(f"derivations: {seconds:.1f} s (exit {code})")
    return seconds


CELLS = """
import json, sys
from pathlib import Path
from nbclient import NotebookClient
from myst_nb.core.config import NbParserConfig
from myst_nb.core.read import create_nb_reader
from myst_parser.config.main import MdParserConfig
sys.path.insert(0, "book/_ext")
from execute_ahead import _cell_seconds  # a cell's time from nbclient's stamps
found = []
pages = [p for p in sorted(Path("book").glob("*.md")) if "{code-cell}" in p.read_text()]
for path in sorted(Path("notebooks").glob("*.ipynb")) + pages:
    text = path.read_text()
    nb = create_nb_reader(str(path), MdParserConfig(), NbParserConfig(), text).read(text)
    NotebookClient(nb, timeout=600, kernel_name="python3", record_timing=True,
                   resources={"metadata": {"path": str(path.parent)}}).execute()
    found += [(_cell_seconds(cell), f"{path.name} cell {i}") for i, cell in enumerate(nb.cells)]
json.dump(sorted(found, reverse=True), sys.stdout)
"""


#: the line book/_ext/execute_ahead.py logs for each page it executed
AHEAD = re.compile(r"execute_ahead: (\S+) executed in ([\d.]+) s \(slowest cell ([\d.]+) s\)")


def book(tmp: str) -> float:
    """The book built from nothing (no jupyter cache, empty numba cache); with each page's
    time and slowest cell as the build ran them, side by side."""
    out, log = Path(tmp) / "book", Path(tmp) / "book.log"
    cmd = ["jupyter-book", "build", "book", "--path-output", str(out), "-W", "-n", "--keep-going"]
    seconds, code = timed_run(cmd, fresh_env(tmp), log)
    print(f"book: {seconds:.0f} s (exit {code}; every notebook executed, empty caches)")
    pages = sorted(AHEAD.findall(log.read_text()), key=lambda m: -float(m[2]))
    for name, page_s, cell_s in pages:
        print(f"      {name}: {float(page_s):6.1f} s, slowest cell {float(cell_s):5.1f} s")
    return seconds


def cells(tmp: str) -> float:
    """Every notebook executed once more, on an empty numba cache, as the book executes it:
    the slowest cells against a quarter of the book's cell timeout."""
    env = fresh_env(tmp) | {"SERVOLAB_COMPILE_NOTICE": "0"}
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", CELLS], cwd=ROOT, env=env, capture_output=True, text=True
    )
    seconds = time.perf_counter() - start
    if proc.returncode:
        print(f"cells: the notebooks failed to execute\n{proc.stderr[-3000:]}")
        return seconds
    found = json.loads(proc.stdout)
    limit = CELL_TIMEOUT / 4
    print(
        f"cells: every notebook and executed page in {seconds:.0f} s; the slowest cells "
        f"(limit: a quarter of the {CELL_TIMEOUT} s cell timeout, {limit:g} s):"
    )
    for s, where in found[:6]:
        print(f"      {s:7.1f}  {where}{'  OVER' if s > limit else ''}")
    return max(s for s, _ in found)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", choices=PARTS, action="append", help="time only this part")
    ap.add_argument("--hog", action="store_true", help="a CPU-bound process runs beside")
    ap.add_argument("--pytest-args", default="", help="extra pytest arguments (one string)")
    args = ap.parse_args(argv)
    print(machine_speed())
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if args.hog else None
    times = {}
    try:
        for part in args.only or PARTS:
            with tempfile.TemporaryDirectory() as tmp:
                if part == "suite":
                    times[part] = suite(tmp, args.pytest_args.split())
                elif part == "derivations":
                    times[part] = derivations(tmp)
                elif part == "book":
                    times[part] = book(tmp)
                else:
                    times[part] = cells(tmp)
    finally:
        if hog is not None:
            hog.kill()
    print("budget (quiet 2-core machine):")
    for part, seconds in times.items():
        print(f"  {part}: {seconds:.0f} s of {BUDGET[part]} s ({seconds / BUDGET[part]:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
