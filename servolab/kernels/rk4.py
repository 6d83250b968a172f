"""The classical fourth-order Runge-Kutta step, written once for every engine.

An engine evaluates its own right-hand side at the four stages and hands each rate to
:func:`rk4_stage`, which forms the next stage's point or, after the fourth, the step::

    xs = x
    for stage in range(4):
        rate(rk4_time(t, h, stage), xs, k[stage])
        rk4_stage(stage, x, h, k, xs, xnew)

``k`` is a (4, n) array of the stage rates. The fast engine steps the whole closed loop
with it, the sampled-data engine and the emulator the plant between samples.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from servolab._jit import kernel


class Stages(NamedTuple):
    """The work arrays of a step, as one argument: ``k`` (4, n) the stage rates and
    ``xs`` (n,) the next stage's point."""

    k: np.ndarray
    xs: np.ndarray


@kernel(inline="always")
def rk4_time(t: float, h: float, stage: int) -> float:
    """Time of stage ``stage`` (0..3) of the step from ``t`` of length ``h``."""
    if stage == 0:
        return t
    if stage == 3:
        return t + h
    return t + 0.5 * h


@kernel(inline="always")
def rk4_stage(
    stage: int, x: np.ndarray, h: float, k: np.ndarray, xs: np.ndarray, xnew: np.ndarray
) -> None:
    """Use the rate ``k[stage]``: write the next stage's point into ``xs``, or the step.

    Stages 0-2 write ``xs = x + c h k[stage]`` (c = 1/2, 1/2, 1); stage 3 writes
    ``xnew = x + h/6 (k0 + 2 k1 + 2 k2 + k3)``. ``xnew`` may be ``x`` itself.
    """
    n = x.shape[0]
    if stage < 2:
        for i in range(n):
            xs[i] = x[i] + 0.5 * h * k[stage, i]
    elif stage == 2:
        for i in range(n):
            xs[i] = x[i] + h * k[2, i]
    else:
        for i in range(n):
            xnew[i] = x[i] + h / 6.0 * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])


@kernel(inline="always")
def rk4_error(x: np.ndarray, h: float, k: np.ndarray, i: int) -> float:
    """Estimate of the local error of entry ``i`` of the step, relative to ``1 + |x_i|``.

    Free of charge: the midpoint solution ``x + h k[1]`` shares the stages and is
    second order, so ``h/6 (k0 - 4 k1 + 2 k2 + k3)`` (RK4 minus midpoint) is its local
    error, O(h^3). It is conservative: RK4's own error is smaller by a factor O(h).
    """
    return h / 6.0 * (abs(k[0, i] - 4.0 * k[1, i] + 2.0 * k[2, i] + k[3, i]) / (1.0 + abs(x[i])))
