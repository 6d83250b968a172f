"""Compiling ahead: a helper process compiles part of what this one is about to compile.

numba compiles on one core. On an empty cache the sampled-data engine's first use compiles
about thirty kernels and its loop; the controller's kernels among them are the ones the
discrete controller's step compiles too. :func:`compile_ahead` starts a helper process
(this interpreter, the same ``sys.path`` and cache folder) that compiles such a part
while this process compiles the rest; the two share the disk cache, and the kernels'
locks (:mod:`~servolab._jit.locks`) make each kernel compiled once between them: a
kernel the helper has compiled is loaded here, one it is compiling is waited for, one it
has not reached yet is compiled here (the helper then loads it). So the results are the
same whether or not a helper ran, or finished.

A helper is started only where it can help: numba enabled and servolab's hooks present
(the kernels' locks), two cores or more for this process, no other helper running on
this cache folder, and ``SERVOLAB_COMPILE_HELPER`` not ``0``. It prints nothing, runs
at most :data:`HELPER_SECONDS`, and is stopped when this process exits.
"""

from __future__ import annotations

import atexit
import os
import pickle
import subprocess
import sys
import threading

import numba

from servolab._jit.cache import NOTICE_VARIABLE
from servolab._jit.locks import fcntl, lock_file, lock_path
from servolab._jit.pruning import MISSING_HOOKS

#: The environment variable that stops helpers from being started when it is ``0``.
HELPER_VARIABLE = "SERVOLAB_COMPILE_HELPER"
#: A helper still running after this many seconds is stopped (a hung import, say).
HELPER_SECONDS = 300.0
#: The lock a running helper holds (one per cache folder at a time).
HELPER_LOCK = "compile-ahead"

_started: list[subprocess.Popen] = []
_lock = threading.Lock()


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def helper_wanted() -> bool:
    """Whether :func:`compile_ahead` would start a helper (before the helper lock)."""
    return not (
        numba.config.DISABLE_JIT
        or MISSING_HOOKS
        or fcntl is None
        or os.environ.get(HELPER_VARIABLE) == "0"
        or _cores() < 2
    )


def compile_ahead(target: str, *args) -> subprocess.Popen | None:
    """Start a helper process that calls ``target(*args)`` and exits; None if none started.

    ``target`` is ``"module:function"``, a function that compiles (or loads) what this
    process will need, such as :func:`servolab.digital.compile_controller`; ``args`` are
    pickled to it. Nothing is started where a helper cannot help (module docstring), or
    while another helper runs on this cache folder (it holds :data:`HELPER_LOCK`, and
    keeps holding it until it exits). Its output is discarded: a helper that fails costs
    this process nothing but the compile it would have done anyway.
    """
    if not (helper_wanted() and sys.executable):
        return None
    try:
        payload = pickle.dumps((target, args))
    except Exception:  # an argument that does not pickle: no helper, nothing else changes
        return None
    handle = lock_file(lock_path(HELPER_LOCK))
    if handle is None:
        return None
    with handle:
        try:  # the helper inherits the locked file and holds it until it exits
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return None  # another helper is at work on this cache folder
        env = dict(os.environ, NUMBA_CACHE_DIR=numba.config.CACHE_DIR)
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        env[NOTICE_VARIABLE] = "0"
        env[HELPER_VARIABLE] = "0"  # a helper starts none itself
        try:
            proc = subprocess.Popen(
                [sys.executable, "-c", "from servolab._jit.ahead import _main; _main()"],
                stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                env=env, pass_fds=(handle.fileno(),),
            )  # fmt: skip
        except OSError:
            return None
    try:
        proc.stdin.write(payload)
        proc.stdin.close()
    except OSError:  # it died at once; nothing lost
        pass
    with _lock:
        _started.append(proc)
    threading.Thread(target=_reap, args=(proc,), daemon=True).start()
    return proc


def _reap(proc: subprocess.Popen) -> None:
    """Wait for the helper (no zombie), stopping it after :data:`HELPER_SECONDS`."""
    try:
        proc.wait(timeout=HELPER_SECONDS)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@atexit.register
def _stop_helpers() -> None:
    """Stop the helpers still running when this process exits (numba writes each cache
    entry to a temporary file and renames it: a stopped helper leaves none half written)."""
    for proc in helpers():
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def helpers() -> list[subprocess.Popen]:
    """The helpers this process has started, running or not (``returncode`` None while
    running, 0 for one that did its work)."""
    with _lock:
        return list(_started)


def _main() -> None:
    """The helper: call the pickled ``(target, args)`` read from stdin, collector paused."""
    import importlib

    from servolab._jit.collector import collector_paused

    target, args = pickle.load(sys.stdin.buffer)
    module, name = target.split(":")
    with collector_paused():
        getattr(importlib.import_module(module), name)(*args)


__all__ = [
    "HELPER_LOCK",
    "HELPER_SECONDS",
    "HELPER_VARIABLE",
    "compile_ahead",
    "helper_wanted",
    "helpers",
]
