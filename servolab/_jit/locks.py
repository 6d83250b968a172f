"""Locks in the cache folder: what processes sharing the cache compile once between them.

A compile holds an exclusive lock on a file named for what it compiles, in numba's cache
folder: a process that meets the same function meanwhile waits, then loads the code the
first one saved instead of compiling it again. :func:`servolab._jit.first_call` takes one
for a configuration's function, :class:`~servolab._jit.calls.Kernel` one for each kernel
it compiles (inside numba's compiler lock, so that the threads of one process never wait
for each other here). A lock this process holds already is not taken again; none is
taken where none can be (no ``fcntl``: Windows; a folder that cannot be written).
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import IO

try:
    import fcntl
except ImportError:  # not on Windows: compiles there take no lock
    fcntl = None

import numba

#: The lock files held by this process (their paths), so that a nested compile of the
#: same name does not wait for itself.
_HELD: set[str] = set()
_guard = threading.Lock()


def lock_path(name: str) -> Path:
    """The lock file of ``name`` (a configuration's function, a kernel) in the cache folder."""
    return Path(numba.config.CACHE_DIR) / f"{name}.lock"


def lock_file(path: Path) -> IO | None:
    """The lock file ``path`` opened (its folder made), to ``flock``; None where locks cannot
    be taken (no ``fcntl``, a folder that cannot be written)."""
    if fcntl is None:
        return None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return open(path, "a")
    except OSError:
        return None


@contextlib.contextmanager
def held(path: Path) -> Iterator[None]:
    """An exclusive lock on the file ``path`` while inside (released when it is closed, or
    when the process ends), or none where it cannot be taken or this process holds it."""
    key = os.fspath(path)
    with _guard:
        mine = key in _HELD
    handle = None if mine else lock_file(path)
    if handle is None:
        yield
        return
    with handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        with _guard:
            _HELD.add(key)
        try:
            yield
        finally:
            with _guard:
                _HELD.discard(key)


__all__ = ["held", "lock_file", "lock_path"]
