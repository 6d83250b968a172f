"""The one place where kernels are compiled.

Every kernel is a plain function of floats and 1-D/2-D float64 arrays, compiled with
numba in ``nopython`` mode and cached on disk (``cache=True``), so a second process
loads the machine code instead of compiling again. Setting the environment variable
``NUMBA_DISABLE_JIT=1`` runs the same functions as plain Python (useful for debugging).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import numba

F = TypeVar("F", bound=Callable)


def kernel(fn: F) -> F:
    """Compile ``fn`` as a servolab kernel (numba ``njit``, cached, no fastmath)."""
    return numba.njit(cache=True, nogil=True)(fn)


def engine_function(fn: F) -> F:
    """Compile an engine-level function that composes kernels (numba ``njit``, cached)."""
    return numba.njit(cache=True, nogil=True)(fn)
