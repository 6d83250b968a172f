"""Shared fixtures: runs are cached per session so several tests can read one simulation."""

from __future__ import annotations

import functools

import matplotlib
import pytest

matplotlib.use("Agg")

import servolab as sl  # noqa: E402

pytest_plugins = ["pytester"]

# the suite's own rules: long files first, no skip in CI
from suite_rules import (  # noqa: E402, F401
    pytest_collection_modifyitems,
    pytest_runtest_makereport,
    pytest_xdist_make_scheduler,
)


@functools.cache
def run(name: str, engine: str = "fast", **overrides):
    """One cached simulation of preset ``name`` with keyword overrides."""
    return sl.simulate(sl.scenarios.get(name, **overrides), engine=engine)


@pytest.fixture(scope="session")
def cached_run():
    """The cached :func:`run` helper."""
    return run
