"""The tree is ruff clean (the project's lint configuration is in pyproject.toml)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _ruff(*args: str) -> subprocess.CompletedProcess:
    ruff = shutil.which("ruff")
    if ruff is None:
        pytest.fail("ruff is not installed (it is part of the test extra)")
    return subprocess.run([ruff, *args], cwd=ROOT, capture_output=True, text=True)


def test_ruff_is_clean():
    out = _ruff("check", "servolab", "derivations", "tests", "benchmarks")
    assert out.returncode == 0, out.stdout + out.stderr


def test_ruff_format_is_clean():
    """servolab, tests and benchmarks are as ``ruff format`` writes them. (derivations/ is
    not: its long report strings would exceed the line length once re-indented.)"""
    out = _ruff("format", "--check", "servolab", "tests", "benchmarks")
    assert out.returncode == 0, out.stdout + out.stderr
