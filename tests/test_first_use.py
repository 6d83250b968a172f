"""The first ``simulate`` on an empty cache says that it compiles; later ones do not.

Runs the fast engine in fresh processes with their own (empty) cache folder: the first
compiles two configurations (the proposed and the gradient law, 5-6 s each
here) and prints one line on stderr for each, the second loads the cache and prints
nothing. The sampled-data engine, compiled per configuration too, is run alike (one
configuration, a few samples).
"""

from __future__ import annotations

import os
import subprocess
import sys

RUN = """
import os
import servolab as sl
from servolab import engine, model as md, sampled
sc = sl.scenarios.get("sim-a", t_final=0.01)
sl.simulate(sc)
sl.simulate(sc)
sl.simulate(sc.replace(law="gradient"))
for law in ("proposed", "gradient"):  # compiled here (not loaded): the typed code is known
    loop = engine.compiled(md.config_of(md.pack(sc.replace(law=law))))
    cres = next(iter(loop.march.overloads.values()))
    if hasattr(cres.type_annotation, "typemap"):
        types = " ".join(str(t) for t in cres.type_annotation.typemap.values())
        print(law, "drem_law" in types, "composite_law" in types, "_general_gain" in types)
if os.environ.get("WITH_SAMPLED"):  # the sampled-data engine: one configuration, twice
    exp = sl.scenarios.get("exp-1", t_final=0.05)
    sl.simulate(exp, "sampled")
    sl.simulate(exp, "sampled")
    run = sampled.compiled(md.config_of(md.pack(exp))).run
    cres = next(iter(run.overloads.values()))
    if hasattr(cres.type_annotation, "typemap"):
        types = " ".join(str(t) for t in cres.type_annotation.typemap.values())
        used, unused = ("adaptive_control", "proposed_law"), ("pid_control", "sigma_law")
        print("sampled", *(k in types for k in used + unused + ("finite_time_control",)))
    from servolab.digital import DiscreteController  # the lab's controller: likewise
    ctl = DiscreteController(sl.scenarios.get("exp-1", controller="pid"))
    ctl.step(0.0, 0.0, 0.0)
    cres = next(iter(ctl._step.overloads.values()))
    if hasattr(cres.type_annotation, "typemap"):
        types = " ".join(str(t) for t in cres.type_annotation.typemap.values())
        print("digital", *(k in types for k in ("pid_control", "adaptive_control", "sigma_law")))
print("ran")
"""

MESSAGE = "servolab: compiling the fast engine"
SAMPLED = "servolab: compiling the sampled engine"


def _run(tmp_path, **set_vars: str) -> tuple[str, str]:
    drop = ("NUMBA_CACHE_DIR", "NUMBA_DISABLE_JIT", "SERVOLAB_COMPILE_NOTICE")
    env = {k: v for k, v in os.environ.items() if k not in drop} | set_vars
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    proc = subprocess.run(
        [sys.executable, "-c", RUN], env=env, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0 and proc.stdout.strip().endswith("ran"), proc.stderr[-3000:]
    return proc.stdout, proc.stderr


def test_compile_message_once_per_configuration_and_never_after(tmp_path):
    typed, first = _run(tmp_path, WITH_SAMPLED="1")
    # each configuration compiles only its own law: the other laws' branches (here the
    # two laws the engine calls rather than inlines) are gone; the general-gain branch,
    # which depends on Gamma's values, stays
    assert typed.split("\n")[:2] == ["proposed False False True", "gradient False False True"]
    lines = [s for s in first.splitlines() if MESSAGE in s]
    assert len(lines) == 2, first
    assert "law proposed" in lines[0] and "law gradient" in lines[1], lines
    from servolab import _jit

    low, high = _jit.COMPILE_SECONDS["fast"]  # the range over the machines met, not one time
    for line in lines:
        assert "once" in line and f"({low}-{high} s " in line and str(tmp_path / "cache") in line
    # the sampled-data engine: its controller and law are called from the loop itself
    # (the dispatching kernels inlined), no other controller or law is typed; announced
    # once, with its configuration
    assert typed.split("\n")[2] == "sampled True True False False False", typed
    # the lab's discrete controller (exp-1 with its PID): only the PID's code is compiled
    assert typed.split("\n")[3] == "digital True False False", typed
    (line,) = [s for s in first.splitlines() if SAMPLED in s]
    assert "law proposed, controller adaptive, basis reduced" in line and "once" in line
    second = _run(tmp_path, WITH_SAMPLED="1")[1]
    assert MESSAGE not in second and SAMPLED not in second, second


def test_compile_notice_can_be_silenced(monkeypatch, capsys):
    """``SERVOLAB_COMPILE_NOTICE=0`` (set by the book build) silences the line that a
    function not yet compiled (here, nor in the cache) would get; unset, it is printed.
    (In-process: the line's text on a real first compile is the test above.)"""
    from servolab import _jit
    from servolab._jit import cache

    monkeypatch.delenv("NUMBA_DISABLE_JIT", raising=False)
    fresh = _jit.specialised_function(lambda x: x, f"notice_probe_{os.getpid()}")
    monkeypatch.setattr(cache, "_announced", set())
    monkeypatch.setenv(_jit.NOTICE_VARIABLE, "0")
    assert not _jit.announce_first_use("fast", [fresh], "law probe")
    assert capsys.readouterr().err == ""
    monkeypatch.delenv(_jit.NOTICE_VARIABLE)
    assert _jit.announce_first_use("fast", [fresh], "law probe")
    assert MESSAGE in capsys.readouterr().err
