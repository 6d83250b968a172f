"""The first ``simulate`` on an empty cache says that it compiles; later ones do not.

Runs the fast engine in fresh processes with their own (empty) cache folder: the first
compiles two configurations (the gradient-type laws' loop, which serves the proposed, the
gradient and the finite-time law with their controllers, and DREM's; 6-9 s each here) and
prints one line on stderr for each, the second loads the cache and prints
nothing. The sampled-data engine, compiled per configuration too, is run alike (one
configuration, a few samples).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys

import servolab as sl

RUN = """
import os
import servolab as sl
from servolab import engine, model as md, sampled
sc = sl.scenarios.get("sim-a", t_final=0.01)
sl.simulate(sc)
sl.simulate(sc)
sl.simulate(sc.replace(law="gradient"))  # the proposed law's loop: no second line
sl.simulate(sc.replace(law="finite-time"))  # (31) with (30): the same loop
sl.simulate(sc.replace(law="drem"))  # a configuration of its own
loops = {law: engine.compiled(md.config_of(md.pack(sc.replace(law=law))))
         for law in ("proposed", "gradient", "finite-time", "drem")}
print("shared", loops["proposed"] is loops["gradient"] is loops["finite-time"],
      loops["proposed"] is loops["drem"])
for law in ("proposed", "drem"):  # compiled here (not loaded): the typed code is known
    cres = next(iter(loops[law].march.overloads.values()))
    if hasattr(cres.type_annotation, "typemap"):
        types = " ".join(str(t) for t in cres.type_annotation.typemap.values())
        names = ("drem_law", "composite_law", "finite_time_law", "gradient_law", "sigma_law",
                 "emod_law", "proposed_law", "_general_gain", "adaptive_control",
                 "finite_time_control", "pid_control")
        print(law, *(k in types for k in names))
if os.environ.get("WITH_SAMPLED"):  # the sampled-data engine: one configuration, twice
    from servolab._jit import ahead
    ahead._cores = lambda: 2  # a helper compiles the controller's kernels, as on 2 cores
    exp = sl.scenarios.get("exp-1", t_final=0.05)
    first_sampled = sl.simulate(exp, "sampled")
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
    import importlib
    from servolab._jit import linking
    from servolab._jit.calls import has_python_wrapper
    cres = next(iter(run.overloads.values()))  # the sampled loop and the kernels it calls
    called = [getattr(importlib.import_module(module), name).overloads[tuple(args)]
              for module, name, args in getattr(cres.library, linking.DEPENDENCIES, ())]
    print("wrappers", has_python_wrapper(cres), len(called), sum(map(has_python_wrapper, called)))
    import hashlib
    from servolab import digital
    from servolab._jit import in_disk_cache
    from servolab.kernels import plant
    codes = [p.wait(timeout=300) for p in ahead.helpers()]
    arrays = (first_sampled.u, first_sampled.theta_hat, first_sampled.q)
    digest = hashlib.sha256(b"".join(a.tobytes() for a in arrays)).hexdigest()
    step = digital.compiled_step(md.config_of(md.pack(exp)))
    print("helper", *codes, len(plant.zoh_step.signatures), in_disk_cache(step), digest)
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
    # the five gradient-type laws and the controllers (10) and (30) share one loop, which
    # picks them as it runs; each configuration compiles only its own laws and controllers:
    # the other branches are gone (DREM and composite, or the gradient-type laws; the PID);
    # the general-gain branch, which depends on Gamma's values, stays in the first
    out = typed.split("\n")
    assert out[0] == "shared True False", typed
    assert out[1] == "proposed " + " ".join(map(str, [False] * 2 + [True] * 8 + [False])), typed
    # (DREM's law is called, not inlined: the general gain is its code's, not the loop's;
    # its loop has its own controller only)
    assert out[2] == "drem " + " ".join(map(str, [True] + [False] * 7 + [True] + [False] * 2))
    lines = [s for s in first.splitlines() if MESSAGE in s]
    assert len(lines) == 2, first
    assert ("law gradient-type (gradient, sigma, emod, proposed, finite-time), "
            "controller adaptive-type (adaptive, finite-time)," in lines[0]), lines  # fmt: skip
    assert "law drem, controller adaptive," in lines[1], lines
    from servolab import _jit

    low, high = _jit.COMPILE_SECONDS["fast"]  # the range over the machines met, not one time
    for line in lines:
        assert "once" in line and f"({low}-{high} s " in line and str(tmp_path / "cache") in line
    # the sampled-data engine: its controller and law are called from the loop itself
    # (the dispatching kernels inlined), no other controller or law is typed; announced
    # once, with its configuration
    assert out[3] == "sampled True True False False False", typed
    # the lab's discrete controller (exp-1 with its PID): only the PID's code is compiled
    assert out[4] == "digital True False False", typed
    # the loop, called from Python, has numba's Python wrapper; the 20-odd kernels it calls
    # have none (servolab._jit.calls): nothing but compiled code calls them there
    flag, n_called, n_wrapped = out[5].split()[1:]
    assert flag == "True" and int(n_called) >= 20 and n_wrapped == "0", typed
    (line,) = [s for s in first.splitlines() if SAMPLED in s]
    assert "law proposed, controller adaptive, basis reduced" in line and "once" in line
    low, high = _jit.COMPILE_SECONDS["sampled"]
    assert f"({low}-{high} s " in line, line
    # a helper process compiled the controller's step and kernels meanwhile, and exited 0
    # (servolab._jit.ahead); this process compiled the plant's step before the loop for
    # the loop's own types (one signature: else the loop compiled it again); the numbers
    # are this process's own (compiled with or without a helper, as the suite met it)
    helper = out[6].split()
    exp = sl.scenarios.get("exp-1", t_final=0.05)
    here = sl.simulate(exp, "sampled")
    arrays = (here.u, here.theta_hat, here.q)
    digest = hashlib.sha256(b"".join(a.tobytes() for a in arrays)).hexdigest()
    assert helper == ["helper", "0", "1", "True", digest], typed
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
