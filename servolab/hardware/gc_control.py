"""The cyclic garbage collector kept out of the armed loop (:func:`no_gc_pauses`)."""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator


@contextlib.contextmanager
def no_gc_pauses() -> Iterator[None]:
    """Keep the cyclic garbage collector out of the armed loop.

    Moves every object to the permanent generation (``gc.freeze``;
    :func:`~servolab.hardware.runner.run` collects once before connecting, since that
    collection holds the interpreter for a quarter of a second) and disables automatic
    collection; restores both on exit. A gen-2 collection of a process holding the compiled
    kernels took 262 ms here (224 000 tracked objects; 333 ms was seen at a stall, issue
    13), 0.006 ms after the freeze. The loop adds one tracked tuple per sample (the error
    history), so left on, the collector would run a gen-0 pass every 7 s and, after some
    minutes, a gen-2 one; the loop makes no reference cycles.
    """
    was_enabled = gc.isenabled()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was_enabled:
            gc.enable()
