"""Shared fixtures: runs are cached per session so several tests can read one simulation."""

from __future__ import annotations

import functools
import os
import shutil
import tempfile

import matplotlib
import pytest

matplotlib.use("Agg")

import servolab as sl  # noqa: E402

pytest_plugins = ["pytester"]

# the suite's own rules: long files first, no skip in CI
from tests.support.suite_rules import (  # noqa: E402, F401
    pytest_collection_modifyitems,
    pytest_runtest_makereport,
    pytest_xdist_make_scheduler,
    same_package_path,
)


@functools.cache
def run(name: str, engine: str = "fast", **overrides):
    """One cached simulation of preset ``name`` with keyword overrides."""
    return sl.simulate(sl.scenarios.get(name, **overrides), engine=engine)


@pytest.fixture(scope="session")
def cached_run():
    """The cached :func:`run` helper."""
    return run


def pytest_configure(config):
    """Every process of the session imports the tests' servolab
    (``suite_rules.same_package_path``), and one derivations run serves the whole session:
    every process (the xdist workers, the notebooks' kernels, the book's build) reads the
    sections that one of them computed (``derivations.report.CACHE_VARIABLE``). Set before
    the workers start, so that they inherit it; a folder of the user's own is kept."""
    from derivations.report import CACHE_VARIABLE

    same_package_path(sl.__file__)
    if hasattr(config, "workerinput") or os.environ.get(CACHE_VARIABLE):
        return
    folder = tempfile.mkdtemp(prefix="servolab-derivations-")
    os.environ[CACHE_VARIABLE] = folder
    config.add_cleanup(lambda: shutil.rmtree(folder, ignore_errors=True))
