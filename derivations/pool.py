"""The processes that run the sections side by side (:func:`derivations.report.run_sections`).

Nothing here imports SymPy: ``python -m derivations`` starts the server of the pool
(:func:`start`) before it imports the checks, so that both imports run at once.
"""

from __future__ import annotations

import multiprocessing
from multiprocessing.context import BaseContext

#: what the server process imports once, before it forks the workers
#: (this package's own name: ``derivations`` in a checkout, ``servolab_derivations`` installed)
PRELOAD = [f"{__package__}.report"]


def context() -> BaseContext:
    """Fresh processes for the pool: forked from a server process that has imported
    :data:`PRELOAD` once and nothing else (``forkserver``: nothing of the calling process's
    state, threads or caches is shared, and no worker pays the 1-2 s of importing SymPy,
    NumPy and the checks again); spawned where there is no ``forkserver``."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    return ctx


def start() -> None:
    """Start the server of :func:`context` now (it imports :data:`PRELOAD` while the caller
    goes on); a no-op where processes are spawned, or where the server cannot start (the
    pool then finds out itself and the sections run in this process)."""
    if context().get_start_method() == "forkserver":
        from multiprocessing import forkserver

        try:
            forkserver.ensure_running()
        except OSError:
            pass


__all__ = ["PRELOAD", "context", "start"]
