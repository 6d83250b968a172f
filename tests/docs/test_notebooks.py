"""The course notebooks: committed clean, well formed, and each one executes in under 120 s.

Each notebook is executed once per test session. The book build (``tests/docs/test_book.py``) and
this file share one jupyter-cache folder in the session's temporary directory (the parent of
the pytest-xdist workers' own): whichever process comes first executes a notebook, holding a
lock on it, and stores the executed copy there; the others wait for the lock and reuse it (the
cache matches a notebook by the hash of its code cells). Running this file alone executes
every notebook with nbclient.
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from unittest import mock

import nbformat
import pytest

ROOT = Path(__file__).resolve().parents[2]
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
    from servolab import hardware
    from servolab.reproduction import experiments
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


def session_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder of this test session that every pytest-xdist worker shares: the session's
    base temporary folder (a worker's own is a folder in it, named for the worker)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@contextlib.contextmanager
def locked(path: Path, *, wait: bool = True):
    """Hold an exclusive lock on the file ``path`` (made if missing) across processes;
    yields whether it is held (``wait=False``: False at once if another process holds it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def warm_up_kernels(shared: Path | None = None) -> None:
    """Compile the kernels once, in a subprocess started in ``notebooks/``; with ``shared``
    (:func:`session_dir`), once per test session whatever the number of workers."""
    marker = None if shared is None else shared / "kernels-warm"
    with contextlib.ExitStack() as stack:
        if marker is not None:
            stack.enter_context(locked(shared / "kernels-warm.lock"))
            if marker.exists():
                return
        subprocess.run(
            [sys.executable, "-c", WARM_UP],
            cwd=NOTEBOOK_DIR,
            check=True,
            capture_output=True,
            timeout=600,
        )
        if marker is not None:
            marker.touch()


#: computes every derivations section into the session's shared folder (the notebooks'
#: kernels and the book's report page read them from there)
DERIVATIONS = "from derivations.report import run_all; run_all(include_numeric=True)"


def start_derivations(shared: Path) -> None:
    """Start computing the derivations once per session, in the background, so that the
    notebook and the book page that show them read them instead of waiting for a worker
    whose turn for tests/derivations/test_derivations.py comes later (one lock guards the shared
    folder: a reader waits for the run, it does not compute the sections again). Only when
    the session shares a folder (tests/conftest.py sets it); the process ends with the run,
    or with this worker."""
    from derivations.report import CACHE_VARIABLE

    if not os.environ.get(CACHE_VARIABLE):
        return
    with locked(shared / "derivations-started.lock"):
        marker = shared / "derivations-started"
        if marker.exists():
            return
        proc = subprocess.Popen(
            [sys.executable, "-c", DERIVATIONS],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        atexit.register(proc.kill)
        marker.touch()


def shared_cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The jupyter-cache folder shared by the notebook tests and the book build."""
    return session_dir(tmp_path_factory) / "notebook-cache"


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


def _lock_file(path: Path, cache_dir: Path) -> Path:
    return cache_dir.parent / "notebook-locks" / f"{path.stem}.lock"


def execute(path: Path, cache_dir: Path) -> tuple[nbformat.NotebookNode, float, str]:
    """The executed notebook, its run time [s] and where it came from.

    A copy executed earlier in this session (by the book build or another test, in this
    process or another) is taken from the shared cache; otherwise the notebook runs here with
    nbclient, in its own folder, and is added to the cache. A lock per notebook makes a
    second process wait for the first one's copy instead of executing it again.
    """
    with locked(_lock_file(path, cache_dir)):
        return _execute(path, cache_dir)


def execute_all(paths: list[Path], cache_dir: Path) -> None:
    """Make sure every notebook of ``paths`` is in the shared cache: first those that no
    other process is executing now, then (waiting for them) the rest."""
    pending = list(paths)
    for path in list(pending):
        with locked(_lock_file(path, cache_dir), wait=False) as held:
            if held:
                _execute(path, cache_dir)
                pending.remove(path)
    for path in pending:
        execute(path, cache_dir)


def _execute(path: Path, cache_dir: Path) -> tuple[nbformat.NotebookNode, float, str]:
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
    # nbclient stamps each cell's metadata with its execution times; jupyter-cache hashes the
    # cells' metadata, so a copy stored with them would never match the notebook again
    for cell in nb.cells:
        cell.metadata.pop("execution", None)
    cache.cache_notebook_bundle(
        CacheBundleIn(nb, str(path), data={"execution_seconds": seconds}),
        check_validity=False,
        overwrite=True,
    )
    return nb, seconds, "nbclient"


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    start_derivations(session_dir(tmp_path_factory))
    warm_up_kernels(session_dir(tmp_path_factory))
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


# ------------------------------------------------------------------ the course's lesson text


def _cell(nb: nbformat.NotebookNode, cell_id: str) -> nbformat.NotebookNode:
    return next(c for c in nb.cells if c.get("id") == cell_id)


def _quoted(text: str) -> list[float]:
    """The numbers a Markdown cell quotes, in order: ``3.4\\times10^{-2}`` and ``$0.41$``."""
    found = re.findall(r"([\d.]+)\\times10\^\{(-?\d+)\}|\$(\d+\.\d+)\$", text)
    return [float(f"{m}e{e}") if m else float(plain) for m, e, plain in found]


@pytest.mark.slow
def test_notebook_2_says_what_its_plot_shows(cache_dir):
    """Issue 40, item 8: section 3 said the gradient law stops learning, which its own plot
    contradicts, and exercise 3 claimed e1 of 1e-4 rad or less for every law. Every number
    the text quotes is the one the cell before it prints (to its two digits)."""
    path = NOTEBOOK_DIR / "02_adaptive_laws.ipynb"
    executed, _, _ = execute(path, cache_dir)
    printed = "".join(
        o.get("data", {}).get("text/plain", "") for o in _cell(executed, "02-011b").outputs
    )
    table: dict[str, list[float]] = {}  # pandas may wrap the columns: the rows in blocks
    for line in printed.splitlines():
        words = line.split()
        if words and words[0] in ("proposed", "finite-time", "gradient", "sigma", "emod"):
            table.setdefault(words[0], []).extend(float(x) for x in words[1:])
    s, rate, e1 = ({law: row[i] for law, row in table.items()} for i in range(3))
    text = _cell(executed, "02-011c").source
    assert _quoted(text) == [s["gradient"], rate["gradient"], e1["gradient"], s["proposed"],
                             e1["proposed"], rate["proposed"]]  # fmt: skip
    assert "stops learning" not in _cell(executed, "02-010").source
    assert s["gradient"] > 100 * s["proposed"] and rate["gradient"] > 10 * rate["proposed"]
    exercise = _cell(executed, "02-020").source
    assert "of the order of $10^{-4}$ rad or less" not in exercise
    assert max(e1["proposed"], e1["finite-time"]) < 1e-6
    for law in ("gradient", "sigma", "emod"):
        assert 6e-4 <= e1[law] <= 8e-4, (law, e1[law])  # "about 7e-4 rad"


def test_every_notebook_has_its_open_exercise_list_before_the_checked_ones():
    """Issue 40, item 7: the open-exercise list that the checked exercises refer to. In
    notebooks 03 and 05 it is a cell of its own, as in the others (07's sits at the end of a
    cell of the proofs' text, left as it is)."""
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        start = next(i for i, c in enumerate(nb.cells) if c.source.startswith("## Exercises with"))
        before = nb.cells[start - 1].source
        if path.name.startswith("07"):
            before = before[before.index("## Exercises") :]
        assert before.startswith("## Exercises\n"), path.name
        assert len(re.findall(r"^\d\. \*\*", before, flags=re.M)) >= 3, path.name


@pytest.mark.slow
def test_notebook_8_rms_table_is_a_plain_table(cache_dir):
    """Issue 40, item 9: the RMS table was a pandas Styler, whose HTML the book renders
    without column spacing; a plain DataFrame has the table class the theme spaces."""
    executed, _, _ = execute(NOTEBOOK_DIR / "08_turntable_lab.ipynb", cache_dir)
    html = "".join(
        o.get("data", {}).get("text/html", "") for o in _cell(executed, "08-011").outputs
    )
    assert 'class="dataframe' in html and "RMS e1, last 3 s [rad]" in html, html[:300]
