"""The one place where kernels are compiled: numba's public API only.

Every kernel is a plain function of floats, integers, 1-D/2-D float64 arrays and
NamedTuples of them (named bundles, such as :class:`servolab.data.layout.Model`), compiled
with :func:`numba.njit` in ``nopython`` mode and cached on disk by numba itself
(``cache=True``), so that a second process loads the machine code instead of compiling
again. The engines are module-level functions too: what a scenario chooses (law,
controller, basis, friction, projection, sizes) is an integer argument read as the code
runs, so one compiled function serves every configuration and numba's own cache key
(module, name, argument types) names it. Setting ``NUMBA_DISABLE_JIT=1`` runs the same
functions as plain Python (useful for debugging).

numba's cache checks only the source file of the function it caches, not the files of
the functions it calls: after an edit of ``kernels/laws.py`` the cached engine would
still run the old law. servolab therefore keeps its cache in a folder named by numba's
version and a hash of every servolab source file (``numba.config.CACHE_DIR``, set at
import), so any edit gives a fresh cache. A user's own ``NUMBA_CACHE_DIR`` is respected
as it is.
"""

from __future__ import annotations

import functools
import hashlib
import os
import sys
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TypeVar

import numba
from numba import types
from numba.extending import intrinsic

F = TypeVar("F", bound=Callable)

#: numba's options of every function servolab compiles (beside ``cache=True``): the
#: compiled code releases the GIL (a sweep's threads run side by side).
OPTIONS = {"nogil": True}


def kernel(fn: F | None = None, **options) -> F:
    """Compile ``fn`` as a servolab kernel: :func:`numba.njit`, cached on disk, no fastmath
    (the engines give the same numbers to the bit on every run), with numba's
    ``options`` beside :data:`OPTIONS`.

    How a compiled caller calls it:

    - ``@kernel``: LLVM inlines it into every compiled caller (numba's ``forceinline``).
      numba types and optimises it once, on its own, and caches it; its caller gets a
      copy of its machine code and no call. Called, the kernels' bundles are passed
      through memory at every call and stage: sim-a's 15 s took 0.114 s called and
      0.074 s inlined, for 8 % more compile CPU time (``benchmarks/jit_before_after.py``
      in one run, on a loaded machine).
    - ``@kernel(inline="always")``: numba inlines its IR into the caller's before
      typing (for the small kernels of the inner loops whose array arguments would
      otherwise be reference counted at every call).
    - ``@kernel(inline="never")``: a real call (the laws beyond the paper: a loop that
      does not run them need not optimise their code again).
    """
    if fn is None:
        return lambda f: kernel(f, **options)
    options.setdefault("forceinline", "inline" not in options)
    return numba.njit(cache=True, **OPTIONS, **options)(fn)


def engine_function(fn: F) -> F:
    """Compile ``fn``, an engine's entry point (called from Python), as :func:`kernel`
    compiles a kernel, but as a function of its own (it is not inlined anywhere)."""
    return numba.njit(cache=True, **OPTIONS)(fn)


@intrinsic
def borrow(typingctx, arr):
    """A view of the array ``arr`` that does not own it: no reference count.

    numba counts references to an array's memory atomically at every view, call and
    tuple unpacking: ``perf`` found the fast engine's loop spending about half of its time
    there, and without borrowed views the loop took 2.8 times as long (0.73 s against
    0.26 s for sim-a, measured alternately on a loaded machine).
    A borrowed view has the same data, shape and strides but a null memory-info
    pointer, on which numba's reference counting does nothing, nor on any view of it.
    The caller keeps ``arr`` alive while the view is used: borrow only the arguments of
    a compiled function, inside it (its caller holds them for the call).
    """
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, signature, args):
        view = context.make_array(arr)(context, builder, value=args[0])
        view.meminfo = context.get_constant_null(types.voidptr)
        view.parent = context.get_constant_null(types.pyobject)
        return view._getvalue()

    return arr(arr), codegen


if numba.config.DISABLE_JIT:  # plain Python (NUMBA_DISABLE_JIT=1): the array itself

    def borrow(arr):  # noqa: D103, F811 - the compiled one's docstring says it
        return arr


def plain(fn: F) -> F:
    """The Python function a kernel was made from (numba's ``py_func``): for a Python
    caller of a small kernel whose compiled code it does not need (a layout, a size),
    which would otherwise compile it for Python's argument types at its first call."""
    return getattr(fn, "py_func", fn)


# -- the cache folder ------------------------------------------------------------------
_PACKAGE = Path(__file__).resolve().parent


def hash_sources(package: Path) -> tuple[str, int]:
    """SHA-256 of the Python sources under ``package``, and how many files it covers.

    Over every ``*.py`` file under ``package`` (``__pycache__`` aside), sorted by its
    path relative to ``package`` (``/``-separated): the path, a NUL byte, the file's
    bytes, a NUL byte. The same files give the same hash wherever they are: in a git
    checkout, a wheel or an installed copy (``pip install .``).
    """
    digest = hashlib.sha256()
    files = sorted(
        (f.relative_to(package).as_posix(), f)
        for f in package.rglob("*.py")
        if "__pycache__" not in f.parts
    )
    for rel, path in files:
        digest.update(rel.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest(), len(files)


@functools.cache
def package_sources() -> tuple[str, int]:
    """:func:`hash_sources` of this servolab, computed once per process: it names the
    cache folder and, in every summary, the sources that ran
    (:func:`servolab.reproduction.provenance.run_info`)."""
    return hash_sources(_PACKAGE)


def source_hash(root: Path = _PACKAGE) -> str:
    """The first 16 hex digits of :func:`hash_sources` of ``root`` (all its files may hold
    compiled functions): the cache folder's name."""
    return (package_sources() if root == _PACKAGE else hash_sources(root))[0][:16]


def _cache_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "servolab", f"numba-{numba.__version__}-{source_hash()}")


if not os.environ.get("NUMBA_CACHE_DIR"):
    numba.config.CACHE_DIR = _cache_dir()


# -- the first-use notice --------------------------------------------------------------
#: First-use time [s] of each engine on the reference machine (the 2-core machine of
#: ``benchmarks/jit_before_after.py``, quiet: its C reference loop took 0.032-0.051 s, its
#: :func:`machine_speed` loop :data:`REFERENCE_LOOP_SECONDS`), over alternating fresh
#: processes on empty caches: the fast engine's first ``simulate(sim-a)``, import
#: included (18.2-20.5 s; one compile for every configuration), the sampled engine's
#: first use as a process's first compile (20.1-21.3 s). The notice scales the range by
#: the speed of the machine it runs on (:func:`scaled_range`).
COMPILE_SECONDS = {"fast": (18, 21), "sampled": (20, 22)}
#: Seconds of :func:`machine_speed`'s loop on the reference machine of COMPILE_SECONDS.
REFERENCE_LOOP_SECONDS = 0.0056
#: The environment variable that silences the first-use line when it is ``0``.
NOTICE_VARIABLE = "SERVOLAB_COMPILE_NOTICE"
_announced: set[str] = set()
_announce_lock = threading.Lock()


def machine_speed(repeats: int = 3) -> float:
    """Seconds of a fixed pure-Python loop (about 5 ms on the reference machine): the
    best of ``repeats``, a measure of how fast this machine compiles (numba's compiler
    is mostly Python)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        acc = 0
        for i in range(100_000):
            acc = (acc + 3 * i) % 1009
        best = min(best, time.perf_counter() - t0)
    return best


def scaled_range(seconds: tuple[float, float], loop_seconds: float) -> tuple[int, int]:
    """``seconds`` (measured on the reference machine) scaled to a machine whose
    :func:`machine_speed` loop takes ``loop_seconds``: never below the reference's
    (a faster interpreter does not make LLVM faster in proportion), whole seconds."""
    factor = max(1.0, loop_seconds / REFERENCE_LOOP_SECONDS)
    low, high = seconds
    return round(low * factor), max(round(low * factor) + 1, round(high * factor + 0.499))


def _marker(engine: str) -> Path:
    """The file that says ``engine`` was compiled into numba's cache folder (written by
    :func:`mark_compiled` next to numba's own files, so that clearing the folder clears it)."""
    return Path(numba.config.CACHE_DIR) / f"servolab-{engine}.compiled"


def mark_compiled(engine: str) -> None:
    """Record that ``engine`` ran compiled here (its functions are in numba's cache now)."""
    if numba.config.DISABLE_JIT or _marker(engine).exists():
        return
    try:
        _marker(engine).parent.mkdir(parents=True, exist_ok=True)
        _marker(engine).touch()
    except OSError:  # a cache folder that cannot be written: numba does not cache there either
        pass


def in_disk_cache(engine: str) -> bool:
    """Whether ``engine`` was compiled into the cache folder before (:func:`mark_compiled`)."""
    return _marker(engine).exists()


def announce_first_use(engine: str, functions: Iterable = (), what: str = "") -> bool:
    """Say on stderr, once per process, that ``engine`` (for ``what``) is to be compiled.

    Nothing is printed when the engine was compiled into the cache folder before
    (:func:`in_disk_cache`), when every one of ``functions`` (its compiled entry points)
    is compiled in this process already, or when numba is disabled. The time quoted is
    :data:`COMPILE_SECONDS` scaled by this machine's speed (:func:`scaled_range`).
    ``SERVOLAB_COMPILE_NOTICE=0`` in the environment silences it (the book build sets
    it: a page should not show its build machine's compiles). Returns whether the line
    was printed.
    """
    if numba.config.DISABLE_JIT or os.environ.get(NOTICE_VARIABLE) == "0":
        return False
    with _announce_lock:
        if engine in _announced:
            return False
        _announced.add(engine)
        functions = list(functions)
        if in_disk_cache(engine) or (functions and all(f.signatures for f in functions)):
            return False
        low, high = scaled_range(COMPILE_SECONDS.get(engine, (10, 30)), machine_speed())
        scope = f" ({what})" if what else ""
        print(
            f"servolab: compiling the {engine} engine{scope} with numba (about {low}-{high} s "
            f"on this machine); this happens once, later runs load it from "
            f"{numba.config.CACHE_DIR}",
            file=sys.stderr,
            flush=True,
        )
        return True


__all__ = [
    "COMPILE_SECONDS",
    "NOTICE_VARIABLE",
    "OPTIONS",
    "REFERENCE_LOOP_SECONDS",
    "announce_first_use",
    "borrow",
    "engine_function",
    "hash_sources",
    "in_disk_cache",
    "kernel",
    "machine_speed",
    "mark_compiled",
    "package_sources",
    "plain",
    "scaled_range",
    "source_hash",
]
