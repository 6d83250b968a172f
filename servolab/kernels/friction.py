"""Friction torques: the plant's models and the paper's smooth model (4) with regressor (8).

Codes used by the plant dispatcher :func:`friction_torque` (parameters in ``fp``):

0. ``coulomb-viscous``: ``fp = [Tc, B, width]``, Tc sgn(v) + B v (section V);
   ``width > 0`` replaces sgn(v) by tanh(v / width) (a differentiable plant for
   linearisation).
1. ``smooth``: ``fp = [a1, a2, a3, b1, b2, b3]``, the model (4) itself.
2. ``stribeck``: ``fp = [Tc, Ts, vs, B, width]``, the exponential Stribeck model
   (Tc + (Ts - Tc) exp(-(v/vs)^2)) sgn(v) + B v, a realistic plant.
"""

from __future__ import annotations

import math

import numpy as np

from servolab._jit import kernel

COULOMB_VISCOUS = 0
SMOOTH = 1
STRIBECK = 2
CODES = {"coulomb-viscous": COULOMB_VISCOUS, "smooth": SMOOTH, "stribeck": STRIBECK}


@kernel(inline="always")
def signum(v: float, width: float) -> float:
    """sgn(v) when ``width == 0``, else the smooth tanh(v / width)."""
    if width > 0.0:
        return math.tanh(v / width)
    if v > 0.0:
        return 1.0
    if v < 0.0:
        return -1.0
    return 0.0


@kernel(inline="always")
def coulomb_viscous(v: float, tc: float, b: float, width: float) -> float:
    """Coulomb plus viscous friction T_f = Tc sgn(q_dot) + B q_dot (section V)."""
    return tc * signum(v, width) + b * v


@kernel(inline="always")
def smooth_friction(
    v: float, a1: float, a2: float, a3: float, b1: float, b2: float, b3: float
) -> float:
    """Continuously differentiable friction model, eq. (4).

    T_f = a1 (tanh(b1 v) - tanh(b2 v)) + a2 tanh(b3 v) + a3 v.
    """
    return a1 * (math.tanh(b1 * v) - math.tanh(b2 * v)) + a2 * math.tanh(b3 * v) + a3 * v


@kernel(inline="always")
def stribeck(v: float, tc: float, ts: float, vs: float, b: float, width: float) -> float:
    """Exponential Stribeck friction (Tc + (Ts - Tc) exp(-(v/vs)^2)) sgn(v) + B v."""
    r = v / vs
    return (tc + (ts - tc) * math.exp(-r * r)) * signum(v, width) + b * v


@kernel(inline="always")
def friction_regressor(v: float, b1: float, b2: float, b3: float, out: np.ndarray) -> None:
    """Regressor phi_2 of the smooth friction model, eq. (8).

    phi_2 = [tanh(b1 v) - tanh(b2 v), tanh(b3 v), v], written into ``out[0:3]``, so
    that T_f / J = W_2^T phi_2 with W_2 = [a1, a2, a3] / J.
    """
    out[0] = math.tanh(b1 * v) - math.tanh(b2 * v)
    out[1] = math.tanh(b3 * v)
    out[2] = v


@kernel
def friction_torque(code: int, v: float, fp: np.ndarray) -> float:
    """Plant friction torque T_f [N m] for the model ``code`` (see module docstring)."""
    if code == COULOMB_VISCOUS:
        return coulomb_viscous(v, fp[0], fp[1], fp[2])
    if code == SMOOTH:
        return smooth_friction(v, fp[0], fp[1], fp[2], fp[3], fp[4], fp[5])
    return stribeck(v, fp[0], fp[1], fp[2], fp[3], fp[4])
