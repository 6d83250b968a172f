"""Array copies written entry by entry, for compiled loops.

numba compiles an array assignment (``rows[j] = v``, ``dst[:] = src``) with a run-time
shape check whose error message is built from formatted strings: compiling that message
(``str``/``repr`` of integers and tuples, string concatenation) took 5-12 s of CPU in
every process that compiled an engine, a fifth of a configuration's first compile. A
loop over the entries has no such check: the callers guarantee the shapes.
"""

from __future__ import annotations

import numpy as np

from servolab._jit import kernel


@kernel
def store_row(rows: np.ndarray, j: int, v: np.ndarray) -> None:
    """``rows[j, :len(v)] = v``: the caller guarantees ``rows.shape[1] >= len(v)``."""
    for i in range(v.shape[0]):
        rows[j, i] = v[i]


@kernel
def copy_into(dst: np.ndarray, src: np.ndarray) -> None:
    """``dst[:len(src)] = src``: the caller guarantees ``len(dst) >= len(src)``."""
    for i in range(src.shape[0]):
        dst[i] = src[i]
