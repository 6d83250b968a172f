"""The test suite's own rules, as pytest hooks (tests/conftest.py uses them).

Test files are named by their file name alone here: no two files of tests/'s folders share
one.

* pytest-xdist runs the suite a file per worker at a time (``--dist loadfile`` in
  pyproject.toml, so that the runs a file caches stay in one process) and hands the files
  out in collection order: the long ones (:data:`SLOW_FILES`) go first, so that no worker
  starts a long file when the others are nearly done.
* Files that share what one process computes run in one worker (:data:`SAME_WORKER`).
* With ``CI`` set nothing may skip: CI installs every tool, so a skip there is a failure.
* Every process the suite starts imports the servolab the tests import
  (:func:`same_package_path`).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

#: Seconds each long test file takes on a quiet 2-core machine with an empty cache (measured
#: with ``python benchmarks/budget.py``; the book's file with the notebooks' tests joined to
#: it, :data:`SAME_WORKER`), by file name.
SLOW_FILES = {
    "test_book.py": 330,
    "test_independent_reference.py": 116,
    "test_troubleshooting.py": 45,  # its first test compiles the fast engine (21 s)
    "test_device_conformance.py": 44,
    "test_engines_agree.py": 40,
    "test_first_use.py": 35,
    "test_paper_claims.py": 28,
    "test_runner.py": 26,
    "test_mutations.py": 22,
    "test_first_lab_run.py": 18,
    "test_rbf_basis.py": 16,
    "test_digital.py": 13,
    "test_derivations.py": 8,
}


#: Files that read what another file's tests compute: each runs in that file's worker (a
#: file and its partner are in one folder). The
#: derivations' rows are computed once per process (``derivations.report.cached_sections``);
#: the notebooks are executed once per session, shared by the notebooks' tests and the book
#: (tests/docs/test_notebooks.py): in one worker, neither file waits for the other to finish a
#: notebook (split between two workers, each waited about a minute for the other).
SAME_WORKER = {
    "test_gaps.py": "test_derivations.py",
    "test_notebooks.py": "test_book.py",
}


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    """``--dist loadfile`` with the files of :data:`SAME_WORKER` joined to their partner."""
    if config.getoption("dist") != "loadfile":
        return None
    from xdist.scheduler import LoadFileScheduling

    class JoinedFiles(LoadFileScheduling):
        def _split_scope(self, nodeid: str) -> str:
            scope = super()._split_scope(nodeid)
            head, _, name = scope.rpartition("/")
            return f"{head}/{SAME_WORKER[name]}" if name in SAME_WORKER else scope

    return JoinedFiles(config, log)


def pytest_collection_modifyitems(session, config, items):
    """Long files first (:data:`SLOW_FILES`), each file's tests in their own order."""
    rank = {item.path.name: -SLOW_FILES.get(item.path.name, 0) for item in items}
    items.sort(key=lambda item: rank[item.path.name])


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """With ``CI`` set nothing may skip: a skip there (a missing tool, a missing package) is
    reported as a failure that names the reason, since CI installs everything."""
    outcome = yield
    report = outcome.get_result()
    if os.environ.get("CI") and report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[-1] if isinstance(report.longrepr, tuple) else report.longrepr
        report.outcome = "failed"
        report.longrepr = f"skipped with CI set ({reason}): in CI nothing may skip"


def same_package_path(package_file: str) -> None:
    """Make every process the suite starts import the package whose ``__init__.py`` is
    ``package_file`` (the servolab the tests import): its folder's parent goes first on
    ``PYTHONPATH``, which subprocesses inherit.

    With a non-editable install (``.ci/run`` runs ``pip install .``) the tests import the
    working tree (``python -m pytest`` puts it first on ``sys.path``), but a process started
    in another folder (the notebooks' kernels in ``notebooks/``, the CLI in a temporary
    folder) would import the installed copy: other files, so numba compiles every kernel
    again for them (its disk cache is keyed by the source file), and the suite would check
    two copies."""
    root = str(Path(package_file).resolve().parents[1])
    paths = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    if root not in paths:
        os.environ["PYTHONPATH"] = os.pathsep.join([root, *paths])
