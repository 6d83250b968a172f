"""A helper process compiles ahead (``servolab._jit.ahead``, docs/troubleshooting.md): it
runs its target, one at a time per cache folder, none on one core or when switched off, and
never outlives the process that started it. (The sampled-data engine's first use with a
helper, the same numbers to the bit: ``tests/test_first_use.py``.)"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numba
import pytest

from servolab._jit import ahead


@pytest.fixture
def own_cache(tmp_path, monkeypatch):
    """This test's own cache folder (the suite's workers start helpers on theirs) and a
    machine of two cores (a helper starts on no fewer)."""
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(ahead, "_cores", lambda: 2)
    monkeypatch.delenv(ahead.HELPER_VARIABLE, raising=False)
    return tmp_path


def test_a_helper_runs_its_target_one_at_a_time_and_none_when_switched_off(own_cache, monkeypatch):
    busy = ahead.compile_ahead("time:sleep", 1.0)
    assert busy is not None and busy in ahead.helpers()
    assert ahead.compile_ahead("os:mkdir", str(own_cache / "second")) is None  # busy has it
    assert busy.wait(timeout=60) == 0
    made = ahead.compile_ahead("os:mkdir", str(own_cache / "made"))
    assert made is not None and made.wait(timeout=60) == 0
    assert (own_cache / "made").is_dir() and not (own_cache / "second").exists()
    failing = ahead.compile_ahead("os:mkdir", str(own_cache / "no" / "such" / "folder"))
    assert failing is not None and failing.wait(timeout=60) == 1  # silently: output discarded
    assert ahead.compile_ahead("os:mkdir", lambda: 0) is None  # arguments that do not pickle
    monkeypatch.setenv(ahead.HELPER_VARIABLE, "0")
    assert ahead.compile_ahead("os:mkdir", str(own_cache / "off")) is None
    monkeypatch.delenv(ahead.HELPER_VARIABLE)
    monkeypatch.setattr(ahead, "_cores", lambda: 1)  # on one core a helper only slows it
    assert ahead.compile_ahead("os:mkdir", str(own_cache / "one core")) is None
    assert not (own_cache / "off").exists()


#: Start a helper that would run a minute, print its pid and exit.
LEAVES = """
import numba, sys
from servolab._jit import ahead
numba.config.CACHE_DIR = sys.argv[1]
ahead._cores = lambda: 2
print(ahead.compile_ahead("time:sleep", 60).pid, flush=True)
"""


def test_a_helper_is_stopped_when_its_process_exits(own_cache):
    env = {k: v for k, v in os.environ.items() if k != ahead.HELPER_VARIABLE}
    proc = subprocess.run(
        [sys.executable, "-c", LEAVES, str(own_cache / "cache")], env=env,
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    pid = int(proc.stdout.split()[-1])
    time.sleep(0.2)
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)  # stopped and reaped by its parent's exit, not a minute later
