"""Shared fixtures: runs are cached per session so several tests can read one simulation."""

from __future__ import annotations

import functools

import matplotlib
import pytest

matplotlib.use("Agg")

import servolab as sl  # noqa: E402


@functools.cache
def run(name: str, engine: str = "fast", **overrides):
    """One cached simulation of preset ``name`` with keyword overrides."""
    return sl.simulate(sl.scenarios.get(name, **overrides), engine=engine)


@pytest.fixture(scope="session")
def cached_run():
    """The cached :func:`run` helper."""
    return run
