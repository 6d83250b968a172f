"""The course notebooks: committed clean, well formed, and each one executes in under 120 s.

Each notebook is executed once per test session. The book build (``tests/test_book.py``) and
this file share one jupyter-cache folder in the session's temporary directory: whichever runs
first executes a notebook and stores the executed copy there, the other reuses it (the cache
matches a notebook by the hash of its code cells). Running this file alone executes every
notebook with nbclient.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path
from unittest import mock

import nbformat
import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK_DIR = ROOT / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
#: wall-clock limit of one notebook [s]
TIMEOUT = 120.0
#: silences servolab's compile notices in the notebooks' kernels, as the book build does
NOTICE = "SERVOLAB_COMPILE_NOTICE"
#: output types and texts that mean a cell failed
ERROR_MARKERS = ("Traceback (most recent call last)",)

#: compiles (and caches on disk) the numba kernels the notebooks use, so that no notebook
#: pays for the first compilation; it runs where the notebooks run, so that it imports
#: servolab the way their kernels do
WARM_UP = """
import servolab as sl
steps = [
    lambda: sl.simulate(sl.scenarios.get("sim-a", t_final=0.01)),
    lambda: sl.simulate(sl.scenarios.get("sim-a", t_final=0.002), engine="blocks"),
]
try:
    from servolab import experiments, hardware
    steps.append(lambda: experiments.simulate_sampled(sl.scenarios.get("exp-1", t_final=0.05)))

    def rig_run():
        with hardware.setup(connected=False) as rig:
            hardware.run("exp-1", "proposed", rig, duration=0.05)

    steps.append(rig_run)
except ImportError:
    pass
for step in steps:
    try:
        step()
    except Exception as exc:  # the notebooks themselves will report real failures
        print("warm-up step failed:", type(exc).__name__, exc)
"""


def warm_up_kernels() -> None:
    """Compile the kernels once, in a subprocess started in ``notebooks/``."""
    subprocess.run(
        [sys.executable, "-c", WARM_UP],
        cwd=NOTEBOOK_DIR,
        check=True,
        capture_output=True,
        timeout=600,
    )


def shared_cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The jupyter-cache folder shared by the notebook tests and the book build."""
    return tmp_path_factory.getbasetemp() / "notebook-cache"


def error_outputs(nb: nbformat.NotebookNode) -> list[str]:
    """Descriptions of the error outputs (and tracebacks in any output) of ``nb``."""
    found = []
    for i, cell in enumerate(nb.cells):
        for out in cell.get("outputs", []):
            if out.get("output_type") == "error":
                found.append(f"cell {i}: {out.get('ename')}: {out.get('evalue')}")
                continue
            text = out.get("text", "") + str(out.get("data", {}).get("text/plain", ""))
            if any(marker in text for marker in ERROR_MARKERS):
                found.append(f"cell {i}: traceback in {out.get('output_type')} output")
    return found


def execute(path: Path, cache_dir: Path) -> tuple[nbformat.NotebookNode, float, str]:
    """The executed notebook, its run time [s] and where it came from.

    A copy executed earlier in this session (by the book build or another test) is taken
    from the shared cache; otherwise the notebook runs here with nbclient, in its own
    folder, and is added to the cache.
    """
    from jupyter_cache import get_cache
    from jupyter_cache.base import CacheBundleIn
    from nbclient import NotebookClient

    cache = get_cache(str(cache_dir))
    nb = nbformat.read(path, as_version=4)
    try:
        record = cache.match_cache_notebook(nb)
    except KeyError:
        record = None
    if record is not None:
        _, executed = cache.merge_match_into_notebook(nb)
        return executed, float(record.data.get("execution_seconds", float("nan"))), "cache"
    client = NotebookClient(
        nb,
        timeout=int(TIMEOUT),
        kernel_name="python3",
        resources={"metadata": {"path": str(path.parent)}},
    )
    start = time.perf_counter()
    with mock.patch.dict(os.environ, {NOTICE: "0"}):  # the kernel inherits it, as in the book
        client.execute()
    seconds = time.perf_counter() - start
    cache.cache_notebook_bundle(
        CacheBundleIn(nb, str(path), data={"execution_seconds": seconds}),
        check_validity=False,
        overwrite=True,
    )
    return nb, seconds, "nbclient"


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    warm_up_kernels()
    return shared_cache_dir(tmp_path_factory)


def test_there_are_eight_notebooks():
    assert [p.name[:2] for p in NOTEBOOKS] == [f"{i:02d}" for i in range(1, 9)], NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_committed_clean_and_well_formed(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    assert nb.metadata.get("kernelspec", {}).get("name") == "python3"
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, "a notebook without code"
    for cell in code:
        assert not cell.outputs and cell.execution_count is None, (
            "commit notebooks without outputs: jupyter nbconvert --clear-output --inplace"
        )
    markdown = [c.source for c in nb.cells if c.cell_type == "markdown"]
    assert markdown and markdown[0].lstrip().startswith("# "), "the first cell is the title"
    assert "Learning goals" in markdown[0], "learning goals at the top"
    assert any(re.search(r"^## Exercises", src, flags=re.M) for src in markdown[-2:]), (
        "exercises at the end"
    )
    sources = "\n".join(c.source for c in code)
    assert 'engine="blocks"' not in sources, "notebooks use the fast engine"


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path, cache_dir):
    executed, seconds, source = execute(path, cache_dir)
    print(f"{path.name}: {seconds:.1f} s ({source})")
    assert not error_outputs(executed), error_outputs(executed)
    assert seconds < TIMEOUT, f"{path.name} took {seconds:.0f} s (limit {TIMEOUT:.0f} s)"
