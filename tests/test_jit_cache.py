"""The compiled-code cache follows every source file (numba alone would not)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numba

import servolab
from servolab import _jit


def test_cache_dir_is_keyed_by_all_sources():
    if os.environ.get("NUMBA_CACHE_DIR"):
        return  # a user's own cache directory is respected as it is
    assert numba.config.CACHE_DIR.endswith(_jit.source_hash())


def test_editing_a_callee_changes_the_cache_key(tmp_path):
    """Copy the package, change a law kernel only, and the key changes."""
    copy = tmp_path / "servolab"
    shutil.copytree(
        Path(servolab.__file__).resolve().parent, copy, ignore=shutil.ignore_patterns("__pycache__")
    )
    before = _jit.source_hash(copy)
    assert before == _jit.source_hash()
    laws = copy / "kernels" / "laws.py"
    laws.write_text(laws.read_text() + "\n# an edit\n")
    assert _jit.source_hash(copy) != before


def _own_cache(tmp_path: Path) -> dict[str, str]:
    """The environment of a process that compiles into its own cache under ``tmp_path``."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("NUMBA_DISABLE_JIT", None)
    return env


#: A process whose numba lacks one of the private hooks ``_jit`` uses: servolab still
#: imports, warns once, and compiles kernels and per-configuration functions with numba's
#: own pipeline (tiny functions here; building an engine's closures compiles nothing).
WITHOUT_HOOK = """
import sys, warnings
import numba
import numba.core.untyped_passes as up
del up.InlineInlinables  # as a numba release that renamed it
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    import servolab as sl
    from servolab import _jit, digital, engine, model as md, sampled
    ours = [w for w in caught if issubclass(w.category, _jit.CompilerHooksMissing)]
    print(len(ours), issubclass(_jit.CompilerHooksMissing, UserWarning), ours[0].message)
    print(_jit.PruningCompiler is None, digital.exp_euler_gain(0.0, 0.01))
    plain = numba.core.compiler.Compiler
    print(digital.exp_euler_gain._compiler.pipeline_class is plain,
          type(digital.exp_euler_gain._cache) is numba.core.caching.FunctionCache,
          type(digital.exp_euler_gain) is numba.core.registry.CPUDispatcher)
    scale = 3.0
    def probe(x):
        return digital.exp_euler_gain(0.0, x) * scale
    f = _jit.specialised_function(probe, "probe")
    print(f(0.5), f._compiler.pipeline_class is plain)
    config = md.config_of(md.pack(sl.scenarios.get("exp-1")))
    loops = (engine.compiled(config).march, sampled.compiled(config).run)
    print(all(fn._compiler.pipeline_class is plain for fn in loops))
    print(len([w for w in caught if issubclass(w.category, _jit.CompilerHooksMissing)]))
"""


def test_numba_without_its_private_hooks_compiles_plainly_with_one_warning(tmp_path):
    env = _own_cache(tmp_path)
    script = tmp_path / "without_hook.py"  # a file: numba caches functions of files only
    script.write_text(WITHOUT_HOOK)
    proc = subprocess.run(
        [sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("1 True numba "), lines
    assert "numba.core.untyped_passes.InlineInlinables" in lines[0], lines
    assert lines[1:] == ["True 0.01", "True True True", "1.5 True", "True", "1"], lines


def test_this_numba_has_every_hook():
    """The numba installed (within pyproject's bound) has what the pruning compiler uses."""
    assert _jit.MISSING_HOOKS == [] and _jit.PruningCompiler is not None
    assert _jit.kernel(_twice)._compiler.pipeline_class is _jit.PruningCompiler


def _twice(x):
    return 2.0 * x


#: A process that compiles a configuration's function (a tiny one) through ``first_call``
#: once the other process is ready too; its compile is made 1 s slower, inside the lock.
SHARED_FIRST_CALL = """
import sys, time
from pathlib import Path
from servolab import _jit

def probe(x):
    return 2.0 * x + 1.0

f = _jit.specialised_function(probe, "probe_shared")
real = f.compile

def slow(signature):
    time.sleep(1.0)  # the other process reaches first_call meanwhile
    return real(signature)

f.compile = slow
folder = Path(sys.argv[1])
(folder / sys.argv[2]).touch()
deadline = time.monotonic() + 60
while len(list(folder.glob("ready-*"))) < 2 and time.monotonic() < deadline:
    time.sleep(0.01)
_jit.first_call(f, 0.5)
print(f(0.5), sum(f._cache_misses.values()), sum(f._cache_hits.values()))
"""


def test_processes_that_meet_a_configuration_together_compile_it_once(tmp_path):
    """Two processes sharing a cache: the first compiles (and saves) under the lock, the
    second waits and loads it. Without the lock both compile (two cache misses)."""
    results = _side_by_side(tmp_path, SHARED_FIRST_CALL)
    assert results == [["2.0", "0", "1"], ["2.0", "1", "0"]], results


def _side_by_side(tmp_path, code: str) -> list[list[str]]:
    """Run ``code`` in two processes started together on one cache (their own, under
    ``tmp_path``); the words each printed, sorted."""
    env = _own_cache(tmp_path)
    script = tmp_path / "side_by_side.py"  # a file: numba caches functions of files only
    script.write_text(code)
    procs = [
        subprocess.Popen(
            [sys.executable, str(script), str(tmp_path), f"ready-{i}"],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), [err[-2000:] for _, err in outs]
    return sorted(out.split() for out, _ in outs)


SHARED_KERNEL = """
import sys, time
from pathlib import Path
import numba
from servolab import _jit

@_jit.kernel
def halved(x):
    return 0.5 * x

real = halved._cache.load_overload

def slow(signature, context):
    time.sleep(1.0)  # the other process reaches the kernel meanwhile
    return real(signature, context)

halved._cache.load_overload = slow
folder = Path(sys.argv[1])
(folder / sys.argv[2]).touch()
deadline = time.monotonic() + 60
while len(list(folder.glob("ready-*"))) < 2 and time.monotonic() < deadline:
    time.sleep(0.01)
halved.compile((numba.float64,))
print(sum(halved._cache_misses.values()), sum(halved._cache_hits.values()))
"""


def test_processes_that_meet_a_kernel_together_compile_it_once(tmp_path):
    """A kernel (``_jit.calls.Kernel``) is compiled under its lock in the cache folder, as a
    configuration's function is: of two processes that meet it together one compiles it,
    the other waits and loads it (what lets a helper process compile kernels for another,
    ``_jit.ahead``). Without the lock both compile (two cache misses)."""
    results = _side_by_side(tmp_path, SHARED_KERNEL)
    assert results == [["0", "1"], ["1", "0"]], results


#: A kernel and a configuration's function that calls it (servolab._jit.linking): run with
#: the same cache three times; the third time with the kernel's cache entry deleted and
#: another function compiled first, so the kernel is compiled again under a new symbol.
SHARED_CODE = """
import json, sys
import numba
from servolab import _jit
from servolab._jit import linking

@_jit.kernel
def tripled(x):
    return 3.0 * x

def caller(x):
    return tripled(x) + 1.0

if sys.argv[1] != "first":  # moves numba's counter of compiled functions on
    [numba.njit(lambda x: x)(1.0) for _ in range(3)]
if sys.argv[1] == "renamed":  # as a callee named by another rule would be (older code)
    linking.stable_uid = lambda module, qualname: 12345
f = _jit.specialised_function(caller, "shared_code_probe")
value = _jit.first_call(f, 2.0)
(cres,) = f.overloads.values()
(callee,) = tripled.overloads.values()
symbol = callee.fndesc.mangled_name
lines = [] if sum(f._cache_hits.values()) else cres.library.get_llvm_str().splitlines()
print(json.dumps({
    "value": value,
    "symbol": symbol,
    "declared": any(ln.startswith("declare") and symbol in ln for ln in lines),
    "defined": any(ln.startswith("define") and symbol in ln for ln in lines),
    "dependencies": [[m, q, [str(a) for a in args]]
                     for m, q, args in getattr(cres.library, linking.DEPENDENCIES, ())],
    "hits": [sum(f._cache_hits.values()), sum(tripled._cache_hits.values())],
}))
"""


def test_a_kernel_is_called_not_compiled_into_its_caller_and_cached_safely(tmp_path):
    """The caller's machine code calls the kernel's (declared, not defined in its module);
    a second process loads both from the cache, the caller's dependency first. A process
    that compiles the kernel itself (its cache entry gone, as when two processes meet an
    empty cache) names it as every process does, so it loads the cached caller; one whose
    kernel has another name compiles the caller again instead of loading it. Without the
    stable name (``linking.stable_uid``, a repr of the inline cost model without an
    address) the third process compiles the caller again; without the symbols checked
    (``resolved``) the fourth dies (signal 11: the JIT calls a symbol it could not
    resolve); without the dependency loaded first, the second compiles the caller again."""
    import json

    env = _own_cache(tmp_path)
    script = tmp_path / "shared_code.py"  # a file: numba caches functions of files only
    script.write_text(SHARED_CODE)

    def run(phase):
        proc = subprocess.run(
            [sys.executable, str(script), phase], env=env, capture_output=True, text=True,
            timeout=120,
        )  # fmt: skip
        assert proc.returncode == 0, (phase, proc.stderr[-3000:])
        return json.loads(proc.stdout.splitlines()[-1])

    def forget_the_kernel():
        for path in (tmp_path / "cache").rglob("*tripled*"):
            path.unlink()

    first = run("first")
    assert first["value"] == 7.0 and first["hits"] == [0, 0]
    assert first["declared"] and not first["defined"], first
    assert first["dependencies"] == [["__main__", "tripled", ["float64"]]]
    loaded = run("loaded")
    assert loaded["value"] == 7.0 and loaded["hits"] == [1, 1]
    assert loaded["symbol"] == first["symbol"]
    forget_the_kernel()
    again = run("recompiled")
    assert again["symbol"] == first["symbol"]
    assert again["value"] == 7.0 and again["hits"] == [1, 0]  # the kernel compiled here
    forget_the_kernel()
    renamed = run("renamed")
    assert renamed["symbol"] != first["symbol"]  # the case the check of symbols is for
    assert renamed["value"] == 7.0 and renamed["hits"] == [0, 0]
    assert renamed["declared"] and not renamed["defined"]


def test_only_a_modules_own_first_function_of_a_name_gets_the_stable_name(monkeypatch):
    """A kernel's machine-code name is the same in every process only for the function its
    module holds, and the first of that name: a reloaded module's function keeps numba's
    counter, so that two functions never share a name in the JIT."""
    from types import FunctionType, SimpleNamespace

    from servolab._jit import linking
    from servolab.kernels import laws

    def identity(func):
        return SimpleNamespace(modname=laws.__name__, func_qualname="_gain", func=func)

    assert linking._canonical(identity(laws._gain.py_func))
    assert not linking._canonical(identity(laws.project_lower.py_func))  # not its _gain
    own = laws._gain.py_func
    reloaded = FunctionType(own.__code__, own.__globals__, own.__name__)  # as reload makes
    monkeypatch.setattr(laws, "_gain", SimpleNamespace(py_func=reloaded))
    assert not linking._canonical(identity(reloaded))


def test_an_entry_numba_wrote_itself_is_compiled_again_not_misread():
    """A ``NUMBA_CACHE_DIR`` may hold an entry numba's own cache wrote for the same source
    (a CompileResult's ten fields, no list of callees): it is a miss, not an error."""
    impl = _jit.SharedCodeCache._impl_class(_twice)
    assert impl.rebuild(None, tuple(range(10))) is None


def _thrice(x):
    return 3.0 * x


def test_a_kernel_has_no_python_wrapper_and_a_python_call_runs_its_twin():
    """servolab._jit.calls: compiled callers call a kernel's machine code, which has no
    Python wrapper; a call from Python compiles and runs the kernel's twin, which has it,
    and gives the same number."""
    from servolab._jit.calls import has_python_wrapper

    k = _jit.kernel(_thrice)

    def caller(x):
        return k(x) + 1.0

    f = _jit.specialised_function(caller, f"twin_probe_{os.getpid()}")
    assert f(2.0) == 7.0
    (cres,) = k.overloads.values()  # compiled for the caller
    assert not has_python_wrapper(cres)
    assert has_python_wrapper(next(iter(f.overloads.values())))  # (the check can say yes)
    assert k(2.0) == 6.0  # from Python
    twin = _jit.python_twin(k)
    assert twin is not k and twin.py_func.__code__ is _thrice.__code__
    (tres,) = twin.overloads.values()
    assert has_python_wrapper(tres) and len(k.overloads) == 1
    assert _jit.python_twin(k) is twin and twin.py_func.__qualname__ == "_thrice.python"
    # a kernel of the paper's with float arithmetic and powers: the same bits both ways
    from servolab.kernels import friction

    def stribeck_of(v):
        return friction.stribeck(v, 0.07, 0.1, 0.05, 0.08, 0.3)

    g = _jit.specialised_function(stribeck_of, f"twin_stribeck_{os.getpid()}")
    for v in (-0.37, 1e-3, 0.05, 2.9):
        assert g(v) == stribeck_of(v) and g(v) != 0.0, v


def test_compiles_run_with_the_collector_paused_and_restore_it(monkeypatch):
    """servolab._jit.collector: the cyclic garbage collector is off while a configuration
    compiles (first_call) and while numba compiles anything, on again after, off still
    where it was off, and on only when the last of two overlapping pauses ends."""
    import gc

    def probe(x):
        return 2.0 * x - 1.0

    f = _jit.specialised_function(probe, f"collector_probe_{os.getpid()}")
    real, seen = f.compile, []
    monkeypatch.setattr(f, "compile", lambda sig: (seen.append(gc.isenabled()), real(sig))[1])
    assert gc.isenabled()
    assert _jit.first_call(f, 2.0) == 3.0
    assert seen == [False] and gc.isenabled()
    g = numba.njit(lambda x: x - 1.0)  # any compile (numba's "numba:compile" event)
    real_compile, inside = g._compiler.compile, []
    monkeypatch.setattr(
        g._compiler, "compile", lambda *a: (inside.append(gc.isenabled()), real_compile(*a))[1]
    )
    assert g(2.0) == 1.0 and inside == [False] and gc.isenabled()
    gc.disable()
    try:
        with _jit.collector_paused():
            assert not gc.isenabled()
        assert not gc.isenabled()  # it was off: left off
    finally:
        gc.enable()
    outer = _jit.collector_paused()
    outer.__enter__()
    with _jit.collector_paused():
        pass
    assert not gc.isenabled()  # the outer pause is still on
    outer.__exit__(None, None, None)
    assert gc.isenabled()
