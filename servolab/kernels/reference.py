"""Desired trajectories x_d(t) with their first two derivatives."""

from __future__ import annotations

import math
from typing import NamedTuple

from servolab._jit import kernel


class Reference(NamedTuple):
    """The desired trajectory at one time: x_d and its first two derivatives."""

    xd: float
    xd_dot: float
    xd_ddot: float


@kernel(inline="always")
def sine_reference(t: float, amplitude: float, omega: float, offset: float) -> Reference:
    """Sinusoidal reference x_d = offset + A sin(omega t) of sections V and VI.

    Section V uses x_d = 0.1 sin(2 pi t); section VI uses 0.4 sin(0.5 pi t),
    0.6 sin(0.4 pi t) and 0.8 sin(0.36 pi t). ``amplitude = 0`` gives a constant
    reference (regulation to ``offset``).

    Returns
    -------
    Reference
        ``(x_d, dx_d/dt, d2x_d/dt2)``.
    """
    sn = math.sin(omega * t)
    cs = math.cos(omega * t)
    return Reference(
        offset + amplitude * sn,
        amplitude * omega * cs,
        -amplitude * omega * omega * sn,
    )
