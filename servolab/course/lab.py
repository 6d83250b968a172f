"""Run a student's controller on a rig (emulated or physical) for the lab exercises.

The loop is the hand-written one of notebook 8, section 2: read a sample, answer it with a
voltage, leave the ``with`` block of :func:`servolab.hardware.setup` to stop safely (0 V,
disarmed). The same call runs on the emulated rig (``speedup``) and on a physical one.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from servolab.hardware import Rig


@dataclass(frozen=True)
class Track:
    """The samples of one tracking run (SI units, position from where the run started).

    Attributes
    ----------
    t, q, x_d, u : numpy.ndarray
        Device time [s], position [rad], reference [rad], the voltage sent [V].
    """

    t: np.ndarray
    q: np.ndarray
    x_d: np.ndarray
    u: np.ndarray

    def rms_error(self, last: float) -> float:
        """RMS of q - x_d over the last ``last`` seconds [rad]."""
        keep = self.t >= self.t[-1] - last
        return float(np.sqrt(np.mean((self.q[keep] - self.x_d[keep]) ** 2)))


def track(
    controller: Callable[..., float],
    rig: Rig,
    amplitude: float,
    omega: float,
    duration: float,
) -> Track:
    """Track ``x_d = amplitude sin(omega t)`` with ``controller`` on an open ``rig``.

    Parameters
    ----------
    controller : callable
        ``controller(t, q, qdot, xd, xd_dot, xd_ddot) -> u`` [V], called once a sample.
    rig : servolab.hardware.Rig
        Open (``with hardware.setup(...) as rig``); armed here, left for its ``with`` block
        to disarm and close.
    amplitude, omega, duration : float
        The reference [rad], [rad/s] and the run's length in device time [s].
    """
    n = max(1, math.ceil(duration / rig.period))
    rows = []
    rig.arm()
    start_q = start_t = None
    for _ in range(n):
        s = rig.read()
        if start_q is None:
            start_q, start_t = s.q, s.t
        t, q = s.t - start_t, s.q - start_q
        xd = amplitude * math.sin(omega * t)
        xd_dot = amplitude * omega * math.cos(omega * t)
        xd_ddot = -amplitude * omega**2 * math.sin(omega * t)
        u = float(controller(t, q, s.qdot, xd, xd_dot, xd_ddot))
        if not math.isfinite(u):
            u = 0.0  # a non-finite command is never sent; the run records it as 0 V
        u = max(-rig.u_limit, min(rig.u_limit, u))
        rig.write(u, s.seq)
        rows.append((t, q, xd, u))
    t, q, xd, u = (np.array(col) for col in zip(*rows, strict=True))
    return Track(t, q, xd, u)
