"""The turntable servo, eqs. (1)-(3).

Physical parameters are passed as one array ``pp`` with the layout given by the
index constants below (SI units)::

    pp = [J, KE, KT, Ra, La, Tl, Td, ripple_amplitude, ripple_periods]

The unknown dynamics f(q, q_dot) of (1) are modelled as a position-dependent ripple
torque ``ripple_amplitude * sin(ripple_periods * q)`` (zero in the paper's simulations).
"""

from __future__ import annotations

import math

import numpy as np

from servolab._jit import kernel
from servolab.kernels.friction import friction_torque
from servolab.kernels.rk4 import Stages, rk4_stage

J, KE, KT, RA, LA, TL, TD, RIPPLE_AMPLITUDE, RIPPLE_PERIODS = range(9)
N_PLANT_PARAMS = 9


@kernel(inline="always")
def ripple_torque(q: float, pp: np.ndarray) -> float:
    """Unknown torque f(q, q_dot) of (1): a position ripple A sin(n q) [N m]."""
    return pp[RIPPLE_AMPLITUDE] * math.sin(pp[RIPPLE_PERIODS] * q)


@kernel(inline="always")
def reduced_rate(q: float, qdot: float, u: float, pp: np.ndarray, tf: float):
    """State equations (3) of the reduced model (2) (armature inductance neglected).

    x1' = x2,  x2' = (K1 u - K2 x2 - f - Tl - Td - Tf) / J  with K1 = KT/Ra and
    K2 = KT KE / Ra; ``tf`` is the friction torque T_f at ``qdot``.

    Returns
    -------
    tuple of float
        ``(dq/dt, dqdot/dt)``.
    """
    k1 = pp[KT] / pp[RA]
    k2 = pp[KT] * pp[KE] / pp[RA]
    f = ripple_torque(q, pp)
    return qdot, (k1 * u - k2 * qdot - f - pp[TL] - pp[TD] - tf) / pp[J]


@kernel(inline="always")
def armature_rate(q: float, qdot: float, ia: float, u: float, pp: np.ndarray, tf: float):
    """Full model (1) with armature dynamics.

    J q'' + f + Tf + Tl + Td = KT Ia,   La dIa/dt = u - KE q' - Ra Ia.

    Returns
    -------
    tuple of float
        ``(dq/dt, dqdot/dt, dIa/dt)``.
    """
    f = ripple_torque(q, pp)
    qddot = (pp[KT] * ia - f - tf - pp[TL] - pp[TD]) / pp[J]
    return qdot, qddot, (u - pp[KE] * qdot - pp[RA] * ia) / pp[LA]


@kernel
def plant_rate(
    x: np.ndarray, u: float, pp: np.ndarray, fcode: int, fp: np.ndarray, out: np.ndarray
) -> None:
    """Write the plant state derivative into ``out``: (3) for 2 states, (1) for 3.

    ``x = [q, qdot]`` uses the reduced model (2)-(3); ``x = [q, qdot, Ia]`` the full
    model (1). ``fcode``/``fp`` select the plant friction (:mod:`.friction`).
    """
    tf = friction_torque(fcode, x[1], fp)
    if x.shape[0] == 3:
        out[0], out[1], out[2] = armature_rate(x[0], x[1], x[2], u, pp, tf)
    else:
        out[0], out[1] = reduced_rate(x[0], x[1], u, pp, tf)


@kernel(inline="always")
def held_sample(t: float, samples: np.ndarray, period: float) -> float:
    """Zero-order hold of a sequence sampled every ``period`` seconds (0 if empty).

    Used for the measurement noise of sim-b: sample ``i`` holds on [i T, (i+1) T).
    """
    n = samples.shape[0]
    if n == 0:
        return 0.0
    i = int(math.floor(t / period + 1e-9))
    if i < 0:
        i = 0
    if i >= n:
        i = n - 1
    return samples[i]


@kernel
def encoder_count(q: float, resolution: float) -> int:
    """The count of an incremental encoder of ``resolution`` [rad/count] at ``q``: the nearest.

    Rounding to the nearest count (the zero of the count sits in the middle of a count)
    makes the quantisation error zero-mean, within +-resolution/2.
    """
    return int(math.floor(q / resolution + 0.5))


@kernel
def encoder_position(q: float, resolution: float) -> float:
    """The rig's encoder reading of ``q`` [rad]: :func:`encoder_count` times ``resolution``.

    ``resolution = 0`` is an exact sensor.
    """
    if resolution <= 0.0:
        return q
    return encoder_count(q, resolution) * resolution


@kernel
def zoh_step(x: np.ndarray, u: float, T: float, n_sub: int, pp: np.ndarray, fcode: int,
             fp: np.ndarray, work: Stages) -> None:  # fmt: skip
    """Advance the plant over one sample of length ``T`` with ``u`` held (ZOH), in place.

    ``n_sub`` classical RK4 steps (:mod:`servolab.kernels.rk4`) of :func:`plant_rate`
    with the plant ``pp`` and friction ``fcode``/``fp``; ``work`` holds the RK4 work
    arrays of the plant's size.
    """
    k, xs = work.k, work.xs
    h = T / n_sub
    for _ in range(n_sub):
        for stage in range(4):
            plant_rate(x if stage == 0 else xs, u, pp, fcode, fp, k[stage])
            rk4_stage(stage, x, h, k, xs, x)
