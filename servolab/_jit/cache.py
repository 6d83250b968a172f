"""The disk cache of compiled code, keyed by the sources, and the first-use notice.

numba's cache checks only the source file of the cached function, not the files of the
functions it calls: after an edit of ``kernels/laws.py`` the cached ``engine.integrate``
would still run the old law. servolab therefore keeps its cache in a directory named by
a hash of every compiled source file, so any edit gives a fresh cache. A user's own
``NUMBA_CACHE_DIR`` is respected as it is. A per-configuration function is cached under
a key that names its configuration (:class:`_KeyedCache`).
"""

from __future__ import annotations

import hashlib
import os
import sys
import threading
from pathlib import Path

import numba

from servolab._jit.linking import shared_code
from servolab._jit.pruning import MISSING_HOOKS

_PACKAGE = Path(__file__).resolve().parent.parent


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


#: First-compile time [s] of a configuration of each engine, as a range over the machines
#: met (the first-use message quotes it): 5.5-8.8 s (fast: 8.4-8.8 s for sim-a's loop,
#: which serves the paper's five laws and two adaptive controllers, 5.5-5.7 s for a loop of
#: one law, ``loop="own"``) and 3.6-4.0 s (sampled, exp-1, as a process's first compile,
#: with the helper process of :mod:`~servolab._jit.ahead`; 4.7 s without, as on one core)
#: on a 2-core machine whose C reference loop takes 0.043-0.047 s (``benchmarks/engines.py``,
#: ``benchmarks/budget.py``), scaled up to one where it takes 0.13 s, the slowest met. The
#: sampled-data engine's first configuration also compiles the kernels all of them share
#: (later ones take 1.9-2.2 s there).
COMPILE_SECONDS = {"fast": (5, 25), "sampled": (4, 15)}
_announced: set[tuple[str, str]] = set()
#: The environment variable that silences the first-use line when it is ``0``.
NOTICE_VARIABLE = "SERVOLAB_COMPILE_NOTICE"
_announce_lock = threading.Lock()


def in_disk_cache(fn) -> bool:
    """Whether numba's disk cache holds compiled code of the dispatcher ``fn``."""
    cache = getattr(fn, "_cache", None)
    index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
    return bool(fn.signatures) or (index is not None and os.path.exists(index))


def announce_first_use(engine: str, functions, what: str = "") -> bool:
    """Say on stderr, once per process, that ``engine`` (for ``what``) is to be compiled.

    ``what`` names a configuration of an engine that is compiled per configuration (the
    fast engine: :func:`servolab.engine.compiled`); each is announced once. Nothing is
    printed when every one of ``functions`` (the compiled entry points) is already in
    this process or in the disk cache, or when numba is disabled. Returns whether the
    line was printed. ``SERVOLAB_COMPILE_NOTICE=0`` in the environment silences it (the
    book build sets it: a page should not show its build machine's compiles).
    """
    if numba.config.DISABLE_JIT or os.environ.get(NOTICE_VARIABLE) == "0":
        return False
    with _announce_lock:
        if (engine, what) in _announced:
            return False
        _announced.add((engine, what))
        if all(in_disk_cache(fn) for fn in functions):
            return False
        low, high = COMPILE_SECONDS.get(engine, (5, 30))
        took = f"{low}-{high} s by the machine's speed"
        scope = (
            f" for {what} with numba ({took}); each configuration is compiled once"
            if what
            else f" with numba ({took}); this happens once"
        )
        print(
            f"servolab: compiling the {engine} engine{scope}, later runs load it from "
            f"{numba.config.CACHE_DIR}",
            file=sys.stderr,
            flush=True,
        )
        return True


def _define_keyed_cache():
    """Define :class:`_KeyedCache` (numba has the hooks it needs) and return it."""

    class _KeyedCache(SharedCodeCache):
        """servolab's disk cache of a function (:class:`~servolab._jit.linking.shared_code`),
        keyed by ``key`` instead of its closure variables.

        numba keys a closure's cache entry by a pickle of its closure variables; the
        compiled functions a specialised engine's closure calls pickle with a random id, so
        that key would change in every process. ``key`` (a description of everything the
        closure variables are made from) is stable.
        """

        def __init__(self, py_func, key: str):
            super().__init__(py_func)
            self._key = key

        def _index_key(self, sig, codegen):
            code = hashlib.sha256(self._py_func.__code__.co_code).hexdigest()
            return (sig, codegen.magic_tuple(), (code, self._key))

    return _KeyedCache


#: The disk cache of a kernel (its callees' machine code shared: :mod:`servolab._jit.linking`),
#: None where numba lacks a hook (numba's own cache is used).
SharedCodeCache = None if MISSING_HOOKS else shared_code().cache
_KeyedCache = None if MISSING_HOOKS else _define_keyed_cache()
