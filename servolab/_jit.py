"""The one place where kernels are compiled.

Every kernel is a plain function of floats and 1-D/2-D float64 arrays, compiled with
numba in ``nopython`` mode and cached on disk (``cache=True``), so a second process
loads the machine code instead of compiling again. Setting the environment variable
``NUMBA_DISABLE_JIT=1`` runs the same functions as plain Python (useful for debugging).

numba's cache checks only the source file of the cached function, not the files of the
functions it calls: after an edit of ``kernels/laws.py`` the cached ``engine.integrate``
would still run the old law. servolab therefore keeps its cache in a directory named by
a hash of every compiled source file, so any edit gives a fresh cache. A user's own
``NUMBA_CACHE_DIR`` is respected as it is.
"""

from __future__ import annotations

import hashlib
import os
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numba
from numba.core import cgutils
from numba.extending import intrinsic

F = TypeVar("F", bound=Callable)
_PACKAGE = Path(__file__).resolve().parent


def source_hash(root: Path = _PACKAGE) -> str:
    """Hash of every source file below ``root`` (all may hold compiled functions)."""
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _cache_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "servolab", f"numba-{numba.__version__}-{source_hash()}")


if not os.environ.get("NUMBA_CACHE_DIR"):
    numba.config.CACHE_DIR = _cache_dir()


#: Rough first-compile time [s] of each engine, measured by ``benchmarks/engines.py``
#: (2 loaded cores); the first-use message quotes it.
COMPILE_SECONDS = {"fast": 20, "sampled": 15}
_announced: set[str] = set()
_announce_lock = threading.Lock()


def in_disk_cache(fn) -> bool:
    """Whether numba's disk cache holds compiled code of the dispatcher ``fn``."""
    cache = getattr(fn, "_cache", None)
    index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
    return bool(fn.signatures) or (index is not None and os.path.exists(index))


def announce_first_use(engine: str, functions) -> bool:
    """Say on stderr, once per process, that ``engine`` is about to be compiled.

    Nothing is printed when every one of ``functions`` (the engine's compiled entry
    points) is already in this process or in the disk cache, or when numba is
    disabled. Returns whether the line was printed.
    """
    if numba.config.DISABLE_JIT:
        return False
    with _announce_lock:
        if engine in _announced:
            return False
        _announced.add(engine)
        if all(in_disk_cache(fn) for fn in functions):
            return False
        seconds = COMPILE_SECONDS.get(engine, 30)
        print(
            f"servolab: compiling the {engine} engine with numba (about {seconds} s on a "
            f"2-core machine); this happens once, later runs load it from "
            f"{numba.config.CACHE_DIR}",
            file=sys.stderr,
            flush=True,
        )
        return True


#: Modules whose compiled functions get the kernels inlined (see :func:`kernel`).
INLINE_KERNELS_INTO = frozenset({"servolab.engine"})


#: Kernels called, not inlined, even in the fast engine: the laws beyond the paper's
#: common ones and the general (non-diagonal) gain, whose code (allocations, BLAS calls)
#: would multiply the engine's compile time for runs that do not use them. Their array
#: arguments are borrowed in the engine's loop, so a call costs little.
CALLED_NOT_INLINED = frozenset({"drem_law", "composite_law", "finite_time_law", "_apply_gain"})


def _into_the_engine(expr, caller_ir, callee_ir) -> bool:
    """numba inlining cost model: inline a kernel only into the fast engine."""
    return (
        caller_ir.func_id.modname in INLINE_KERNELS_INTO
        and callee_ir.func_id.func_name not in CALLED_NOT_INLINED
    )


def kernel(fn: F) -> F:
    """Compile ``fn`` as a servolab kernel (numba ``njit``, cached, no fastmath).

    Inlined at numba-IR level into the fast engine (:data:`INLINE_KERNELS_INTO`), and
    into nothing else. A call between compiled functions reference-counts each array
    argument (about sixty per right-hand side); inlining halves the fast engine's time.
    Everywhere else (the blocks, the discrete-time controller, the emulator) a kernel
    stays a plain call, so their first compile is not lengthened by it. The fast
    engine's own composition ``engine.loop_signals`` (five calls per RK4 step) is
    compiled with this decorator too, so it is inlined into the engine's callers alike.
    """
    return numba.njit(cache=True, nogil=True, inline=_into_the_engine)(fn)


def engine_function(fn: F) -> F:
    """Compile an engine-level function (numba ``njit``, cached, not inlined).

    Used for the right-hand side and the integrator, which are called several times per
    step: inlining them would multiply the compile time for no gain.
    """
    return numba.njit(cache=True, nogil=True)(fn)


def inlined_engine_function(fn: F) -> F:
    """Compile an engine-level function that is inlined (numba IR) into its callers.

    For the closed-loop right-hand side, which has one call site (the stage loop of the
    RK4 step): a call of a compiled function reference-counts each array argument, and
    the right-hand side takes about twenty of them four times a step.
    """
    return numba.njit(cache=True, nogil=True, inline="always")(fn)


@intrinsic
def borrow(typingctx, arr):
    """A view of the array ``arr`` that does not own it (no reference count).

    numba counts references to an array's memory atomically at every view, tuple
    unpacking and call boundary: in the fast engine's loop that was about 80 % of the
    run time (``perf``). A borrowed view has the same data, shape and strides but no
    memory-info pointer, so reference counting is a no-op on it and on every view of
    it. The caller must keep ``arr`` alive while the view is used: borrow only the
    arguments of a compiled function, inside it (the caller holds them for the call).
    """
    if not isinstance(arr, numba.types.Array):
        return None

    def codegen(context, builder, signature, args):
        src = context.make_array(arr)(context, builder, value=args[0])
        out = context.make_array(arr)(context, builder)
        out.meminfo = cgutils.get_null_value(out.meminfo.type)
        out.parent = cgutils.get_null_value(out.parent.type)
        out.nitems = src.nitems
        out.itemsize = src.itemsize
        out.data = src.data
        out.shape = src.shape
        out.strides = src.strides
        return out._getvalue()

    return arr(arr), codegen
