"""Python's cyclic garbage collector paused while numba compiles.

A compile makes millions of short-lived objects, and each full collection walks every
object the process holds (numba's own, the typed IR that compiled functions keep): five
generation-2 collections took 0.5-0.7 s of the sampled-data engine's 6-8 s first use,
more after other compiles had grown the heap. The collector is off during every numba
compile (:data:`LISTENER`, on numba's ``numba:compile`` event) and during the whole first
call of a configuration (:func:`collector_paused` in :func:`servolab._jit.first_call`,
which also covers numba's start-up and the disk-cache lookups before it compiles). The
cyclic garbage a compile leaves (about 15-30 MB) is freed by the first collection after.
"""

from __future__ import annotations

import contextlib
import gc
import threading

from numba.core import event

_lock = threading.Lock()
_depth = 0
_was_on = False


def pause() -> None:
    """Turn the collector off (the first of overlapping pauses, in any thread, notes
    whether it was on)."""
    global _depth, _was_on
    with _lock:
        if _depth == 0:
            _was_on = gc.isenabled()
            gc.disable()
        _depth += 1


def resume() -> None:
    """End one pause: the last to end turns the collector on again if it was on."""
    global _depth
    with _lock:
        _depth -= 1
        if _depth == 0 and _was_on:
            gc.enable()


@contextlib.contextmanager
def collector_paused():
    """The collector off while inside (:func:`pause`, :func:`resume`)."""
    pause()
    try:
        yield
    finally:
        resume()


class _Paused(event.Listener):
    """numba event listener: the collector off from the start of a compile to its end."""

    def on_start(self, ev) -> None:
        pause()

    def on_end(self, ev) -> None:
        resume()


#: The listener registered for numba's ``numba:compile`` event.
LISTENER = _Paused()
event.register("numba:compile", LISTENER)

__all__ = ["LISTENER", "collector_paused", "pause", "resume"]
