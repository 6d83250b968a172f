"""Signals that end ``servolab run`` and ``servolab emulate``, handled explicitly.

A process started in the background by a non-interactive shell (``servolab run ... &``
in a script) inherits SIGINT *ignored*, and Python then installs no KeyboardInterrupt
handler; SIGTERM and SIGHUP end a Python process at once by default, skipping every
``finally``. :class:`SignalStop` installs its own handlers for :data:`STOP_SIGNALS`
whatever was inherited, so every start behaves alike:

* outside the armed loop (compiling, connecting, arming) a signal raises
  :class:`~servolab.hardware.lab_errors.RunStopped` at once;
* inside it (:meth:`SignalStop.deferred`) the signal is only noted, and the loop stops
  at the next sample boundary (:meth:`SignalStop.check`): the sample in hand is
  logged whole, then the safe stop runs; a second signal during the stop is noted, not
  acted on.

SIGKILL and SIGSTOP cannot be caught: after SIGKILL the device's watchdog (and, over
TCP, the closed connection) stops the rig; after SIGSTOP the watchdog trips, and on
SIGCONT the host finds the trip and stops (exit 4) with its log complete.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

from servolab.hardware.lab_errors import RunStopped

#: The signals that stop a run through the safe stop (exit status 128 + the number).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def stopped(signum: int) -> RunStopped:
    """The error of a run stopped by ``signum``."""
    what = {signal.SIGINT: " (Ctrl-C)"}.get(signum, "")
    return RunStopped(signum, f"stopped by {_name(signum)}{what}")


class SignalStop:
    """Handlers of :data:`STOP_SIGNALS` for a ``with`` block (main thread only; in any
    other thread nothing is installed and ``installed`` is False).

    Attributes
    ----------
    signum : int or None
        The first stop signal received.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self.installed = False
        self._defer = False
        self._previous: dict[int, object] = {}

    def _handle(self, signum: int, frame) -> None:
        if self.signum is None:
            self.signum = signum
        if not self._defer:
            self._defer = True  # one raise: a second signal while stopping is only noted
            raise stopped(signum)

    def __enter__(self) -> SignalStop:
        if threading.current_thread() is threading.main_thread():
            for s in STOP_SIGNALS:
                self._previous[s] = signal.signal(s, self._handle)
            self.installed = True
        return self

    def __exit__(self, *exc) -> None:
        for s, h in self._previous.items():
            signal.signal(s, h)
        self._previous.clear()
        self.installed = False

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """Within: a signal is noted for :meth:`check`; after: no signal raises (the
        caller is stopping)."""
        self._defer = True
        try:
            yield
        finally:
            self._defer = True

    def check(self) -> None:
        """Raise :class:`RunStopped` if a stop signal was received."""
        if self.signum is not None:
            raise stopped(self.signum)
