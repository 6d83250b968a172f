"""The first ``simulate`` on an empty cache says that it compiles; a second process loads
numba's own disk cache, compiles nothing and gives the same numbers to the bit.

Runs the fast and the sampled-data engines and the lab's discrete controller in fresh
processes with their own (empty) cache folder. One compiled function per engine serves
every configuration: the first process compiles the fast engine once for three laws and
two controllers and prints one line for each engine; the second prints nothing and
numba's dispatchers report cache hits and no cache miss (their public ``stats``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

RUN = """
import hashlib, json
import servolab as sl
from servolab.engines import digital
from servolab.engines import fast as engine
from servolab.engines import sampled
sc = sl.scenarios.get("sim-a", t_final=0.01)
runs = [sl.simulate(sc), sl.simulate(sc)]
runs += [sl.simulate(sc.replace(law=law)) for law in ("gradient", "finite-time", "drem")]
runs.append(sl.simulate(sc.replace(controller="pid", law="gradient")))
exp = sl.scenarios.get("exp-1", t_final=0.05)
runs += [sl.simulate(exp, "sampled"), sl.simulate(exp.replace(law="sigma"), "sampled")]
ctl = digital.DiscreteController(sl.scenarios.get("exp-1", controller="pid"))
u = [ctl.step(0.01 * k, 0.01 * k, 0.1) for k in range(5)]
digest = hashlib.sha256(b"".join(a.tobytes() for r in runs for a in (r.u, r.theta_hat, r.q)))
digest.update(repr(u).encode())
out = {"digest": digest.hexdigest()}
for name, fn in (("march", engine.march), ("run", sampled.run), ("step", digital.sample_step)):
    out[name] = [len(fn.signatures), sum(fn.stats.cache_hits.values()),
                 sum(fn.stats.cache_misses.values())]
print(json.dumps(out))
"""

MESSAGE = "servolab: compiling the fast engine"
SAMPLED = "servolab: compiling the sampled engine"


def _run(tmp_path, **set_vars: str) -> tuple[dict, str]:
    drop = ("NUMBA_CACHE_DIR", "NUMBA_DISABLE_JIT", "SERVOLAB_COMPILE_NOTICE")
    env = {k: v for k, v in os.environ.items() if k not in drop} | set_vars
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    proc = subprocess.run(
        [sys.executable, "-c", RUN], env=env, capture_output=True, text=True, timeout=900
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1]), proc.stderr


def test_compiled_once_announced_once_and_loaded_by_the_next_process(tmp_path):
    first, err = _run(tmp_path)
    # one compiled signature per engine serves every law, controller and configuration
    assert [first[k][0] for k in ("march", "run", "step")] == [1, 1, 1], first
    assert first["march"][2] == 1 and first["march"][1] == 0, first  # compiled here
    lines = [s for s in err.splitlines() if MESSAGE in s]
    (sampled_line,) = [s for s in err.splitlines() if SAMPLED in s]
    assert len(lines) == 1, err
    for line in (lines[0], sampled_line):
        assert "this happens once" in line and str(tmp_path / "cache") in line, line
    second, err = _run(tmp_path)
    assert MESSAGE not in err and SAMPLED not in err, err
    for name in ("march", "run", "step"):  # numba's own cache: hits, no compile
        signatures, hits, misses = second[name]
        assert signatures == 1 and hits >= 1 and misses == 0, second
    assert second["digest"] == first["digest"]  # the same numbers to the bit


def test_compile_notice_can_be_silenced(monkeypatch, capsys):
    """``SERVOLAB_COMPILE_NOTICE=0`` (set by the book build) silences the line that an
    engine not compiled yet (here, nor in the cache) would get; unset, it is printed.
    (In-process: the line on a real first compile is the test above.)"""
    import numba

    from servolab import _jit

    if numba.config.DISABLE_JIT:
        return
    monkeypatch.setattr(_jit, "_announced", set())
    monkeypatch.setattr(_jit, "in_disk_cache", lambda engine: False)
    monkeypatch.setenv(_jit.NOTICE_VARIABLE, "0")
    assert not _jit.announce_first_use("fast")
    assert capsys.readouterr().err == ""
    monkeypatch.delenv(_jit.NOTICE_VARIABLE)
    assert _jit.announce_first_use("fast")
    assert MESSAGE in capsys.readouterr().err
