"""The first ``simulate`` on an empty cache says, once, that it compiles; later ones do not.

Runs the fast engine in fresh processes with their own (empty) cache folder: the first
compiles (tens of seconds here) and prints one line on stderr, the second loads the cache
and prints nothing.
"""

from __future__ import annotations

import os
import subprocess
import sys

RUN = """
import servolab as sl
sc = sl.scenarios.get("sim-a", t_final=0.01)
sl.simulate(sc)
sl.simulate(sc.replace(law="gradient"))
print("ran")
"""

MESSAGE = "servolab: compiling the fast engine"


def _run(tmp_path) -> str:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "NUMBA_DISABLE_JIT")}
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    proc = subprocess.run(
        [sys.executable, "-c", RUN], env=env, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0 and proc.stdout.strip() == "ran", proc.stderr[-3000:]
    return proc.stderr


def test_compile_message_once_on_first_use_and_never_after(tmp_path):
    first = _run(tmp_path)
    assert first.count(MESSAGE) == 1, first
    line = next(s for s in first.splitlines() if MESSAGE in s)
    assert "once" in line and " s " in line and str(tmp_path / "cache") in line
    second = _run(tmp_path)
    assert MESSAGE not in second, second
