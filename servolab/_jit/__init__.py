"""The one place where kernels are compiled.

Every kernel is a plain function of floats, 1-D/2-D float64 arrays and NamedTuples of
them (named bundles, such as :class:`servolab.model.Model`), compiled with numba in
``nopython`` mode and cached on disk (``cache=True``), so a second process loads the
machine code instead of compiling again. Setting the environment variable
``NUMBA_DISABLE_JIT=1`` runs the same functions as plain Python (useful for debugging).

Its parts, by job: :mod:`~servolab._jit.cache` (the disk cache keyed by the sources,
the first-use notice), :mod:`~servolab._jit.views` (borrowed views for the fast
engine's loop), :mod:`~servolab._jit.inlining` (which kernel is inlined where),
:mod:`~servolab._jit.pruning` (the compiler that prunes dead branches before it
inlines), :mod:`~servolab._jit.linking` (a kernel's machine code called by the
functions that do not inline it, not compiled again into each),
:mod:`~servolab._jit.calls` (a kernel compiled without the wrapper Python calls go
through; a twin with it for calls from Python), :mod:`~servolab._jit.collector`
(Python's garbage collector paused while numba compiles), :mod:`~servolab._jit.locks`
(what processes sharing the cache compile once between them: each configuration, each
kernel) and :mod:`~servolab._jit.ahead` (a helper process that compiles part of a first
use meanwhile). Their public names are importable from here, with the decorators and
:func:`first_call` (a configuration compiled once by processes that share the cache).
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable
from typing import TypeVar

import numba

from servolab._jit.cache import (
    COMPILE_SECONDS,
    NOTICE_VARIABLE,
    SharedCodeCache,
    _KeyedCache,
    announce_first_use,
    in_disk_cache,
    source_hash,
)
from servolab._jit.calls import NO_WRAPPER, Kernel, python_twin
from servolab._jit.collector import collector_paused
from servolab._jit.inlining import (
    BUNDLERS,
    CALLED_NOT_INLINED,
    DISPATCHERS,
    FLATTENED,
    INLINE_DISPATCHERS_INTO,
    INLINE_KERNELS_INTO,
    _into_the_engine,
)
from servolab._jit.locks import held, lock_path
from servolab._jit.pruning import (
    MISSING_HOOKS,
    PRIVATE_HOOKS,
    CompilerHooksMissing,
    PruningCompiler,
    missing_hooks,
)
from servolab._jit.views import borrow, fixed, square

__all__ = [
    "BUNDLERS",
    "CALLED_NOT_INLINED",
    "COMPILE_SECONDS",
    "DISPATCHERS",
    "FLATTENED",
    "INLINE_DISPATCHERS_INTO",
    "INLINE_KERNELS_INTO",
    "MISSING_HOOKS",
    "NOTICE_VARIABLE",
    "PRIVATE_HOOKS",
    "CompilerHooksMissing",
    "Kernel",
    "PruningCompiler",
    "announce_first_use",
    "borrow",
    "collector_paused",
    "compiled_kernel",
    "engine_function",
    "first_call",
    "fixed",
    "in_disk_cache",
    "inlined_engine_function",
    "kernel",
    "made_once",
    "missing_hooks",
    "plain",
    "python_twin",
    "source_hash",
    "specialised_function",
    "square",
]

F = TypeVar("F", bound=Callable)


#: numba's options for every function servolab compiles: no C-callable wrapper (``cfunc``
#: style, what a compiled function passed as a first-class function value is called
#: through; servolab passes none), an LLVM module more per compiled function otherwise.
#: Without it the sampled-data engine's first use compiled 0.3-2.7 s longer and a fast
#: engine loop 0.2-0.6 s longer, in alternating fresh processes on an empty cache (the
#: first uses that section 2 of ``benchmarks/engines.py`` times).
OPTIONS = {"nogil": True, "no_cfunc_wrapper": True}


def _pipeline() -> dict:
    """The compiler options of every kernel and engine function: :data:`OPTIONS` and
    :class:`PruningCompiler` (:mod:`~servolab._jit.pruning`), or numba's own where numba
    lacks its hooks (:data:`MISSING_HOOKS`)."""
    return OPTIONS if PruningCompiler is None else {**OPTIONS, "pipeline_class": PruningCompiler}


def kernel(fn: F) -> F:
    """Compile ``fn`` as a servolab kernel (numba ``njit``, cached, no fastmath).

    Inlined at numba-IR level into the fast engine (:data:`INLINE_KERNELS_INTO`), the
    dispatching kernels into the sampled-data engine (:data:`DISPATCHERS`), every kernel
    into a :data:`FLATTENED` one, and into nothing else. A call between compiled
    functions reference-counts each array argument (about sixty per right-hand side);
    inlining halves the fast engine's time. Everywhere else (the blocks, the
    discrete-time controller, the emulator) a kernel stays a plain call, so their first
    compile is not lengthened by it; from servolab's own compiled functions, a call of the
    kernel's machine code, compiled once (:mod:`~servolab._jit.linking`). Compiled by
    :class:`PruningCompiler` (which decides on inlining without translating every callee)
    where numba has its hooks, and then without the wrapper that Python calls go through:
    a call from Python runs the kernel's :func:`python_twin` (:mod:`~servolab._jit.calls`).
    """
    if numba.config.DISABLE_JIT:
        return fn
    if Kernel is None:  # numba without servolab's hooks: numba's own dispatcher
        return compiled_kernel(fn)
    dispatcher = compiled_kernel(fn, NO_WRAPPER)
    dispatcher.__class__ = Kernel
    return dispatcher


def compiled_kernel(fn: F, options: dict | None = None) -> F:
    """``fn`` compiled as a kernel is (:func:`kernel`), with numba's ``options`` beside
    :data:`OPTIONS`, cached on disk; called from Python as any numba dispatcher."""
    options = {"inline": _into_the_engine, **(options or {}), **_pipeline()}
    dispatcher = numba.njit(cache=True, **options)(fn)
    if SharedCodeCache is not None:
        dispatcher._cache = SharedCodeCache(fn)
    return dispatcher


def engine_function(fn: F) -> F:
    """Compile an engine-level function (numba ``njit``, cached, not inlined).

    For helpers of the fast engine that are the same for every configuration.
    """
    return numba.njit(cache=True, **OPTIONS)(fn)


def inlined_engine_function(fn: F) -> F:
    """Compile an engine-level function that is inlined (numba IR) into its callers.

    For the fast engine's closed-loop right-hand side and RK4 step, each with one call
    site: a call of a compiled function reference-counts each array argument, and the
    right-hand side takes about twenty of them four times a step. They are closures of
    one configuration (:mod:`servolab.engine`), never compiled on their own.
    """
    return numba.njit(inline="always", **OPTIONS)(fn)


def specialised_function(fn: F, name: str) -> F:
    """Compile a closure made for one configuration (numba ``njit``), cached under ``name``.

    ``name`` must describe the configuration completely: it names the cache files (one
    index per configuration) and keys the cache entry (:class:`_KeyedCache`). Call it
    the first time through :func:`first_call`, so that processes sharing the cache
    compile it once between them.
    """
    fn.__qualname__ = f"{fn.__qualname__.split('.<locals>')[0]}.{name}"
    dispatcher = numba.njit(**_pipeline())(fn)
    dispatcher.servolab_name = name
    if _KeyedCache is not None:
        dispatcher._cache = _KeyedCache(fn, name)
    return dispatcher


def plain(fn: F) -> F:
    """The Python function a kernel was made from: for a Python caller of a small kernel
    whose compiled code it does not need (a layout, a size), which would otherwise be
    compiled once more, for Python's argument types, at its first call."""
    return getattr(fn, "py_func", fn)


def made_once(build: F) -> F:
    """``build`` memoised by its arguments for this process, under a lock: the functions of
    each configuration are made once (numba compiles them on their first call, or loads
    them from the disk cache), however many threads ask for them at once."""
    made: dict = {}
    lock = threading.Lock()

    @functools.wraps(build)
    def get(*key):
        with lock:
            if key not in made:
                made[key] = build(*key)
            return made[key]

    return get


def first_call(dispatcher, *args):
    """``dispatcher(*args)`` (a :func:`specialised_function`); its first call in this
    process compiles it, or loads it from the disk cache, holding a lock on its name in
    the cache folder.

    Processes that share the cache (the test suite's workers, the notebooks' kernels,
    a sweep's processes) and meet a configuration at the same time would otherwise
    each compile it; with the lock, the first compiles and saves it, the others wait and
    then load it. No lock is taken when this process has it compiled already or numba
    is disabled, and none where it cannot be (no ``fcntl``, a folder that cannot be
    written): it is compiled without. The first call runs with Python's garbage
    collector paused (:mod:`~servolab._jit.collector`).
    """
    if not (numba.config.DISABLE_JIT or dispatcher.signatures):
        signature = tuple(dispatcher.typeof_pyval(a) for a in args)
        with held(lock_path(dispatcher.servolab_name)), collector_paused():
            dispatcher.compile(signature)
    return dispatcher(*args)
