"""Control laws: the adaptive control (10), the finite-time control (30) and a PID."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from servolab._jit import kernel

ADAPTIVE = 0
FINITE_TIME = 1
PID = 2
CODES = {"adaptive": ADAPTIVE, "finite-time": FINITE_TIME, "pid": PID}
#: The controllers that use Theta_hat, (10) and (30).
ADAPTIVE_TYPE_CONTROLLERS = (ADAPTIVE, FINITE_TIME)


class Gains(NamedTuple):
    """The gains of the controls (10) and (30), as one argument.

    ``k1`` of (10)/(30), ``lam`` the Lambda of (5), ``k2`` and the switching ``width``
    of (30) (Remark 5), and the ``floor`` that keeps the divisor theta_hat away from 0
    (:func:`safe_divisor`).
    """

    k1: float
    lam: float
    k2: float
    width: float
    floor: float


@kernel(inline="always")
def switching(s: float, width: float) -> float:
    """sgn(s) of (30) when ``width == 0``; the saturation sat(s / width) of Remark 5 otherwise."""
    if width > 0.0:
        return min(1.0, max(-1.0, s / width))
    if s > 0.0:
        return 1.0
    if s < 0.0:
        return -1.0
    return 0.0


@kernel(inline="always")
def safe_divisor(theta_hat: float, floor: float) -> float:
    """theta_hat kept at least ``floor`` away from zero (sign preserved).

    (10) and (30) divide by theta_hat. With the projection of :mod:`.laws` the estimate
    never gets that close in a run; this guard covers the evaluations python-control's
    ``interconnect`` makes with all inputs at zero while it settles static signals.
    """
    if abs(theta_hat) >= floor:
        return theta_hat
    return floor if theta_hat >= 0.0 else -floor


@kernel(inline="always")
def adaptive_control(
    s: float,
    e2: float,
    xd_ddot: float,
    psi_w: np.ndarray,
    theta_hat: np.ndarray,
    gains: Gains,
    robust: float,
) -> float:
    """Adaptive control, eq. (10): u = [-k1 s - W1^T phi1 + W2^T phi2 - Lambda e2 + xd''] / theta.

    ``psi_w`` is Psi (12) evaluated with u = 0, so that
    ``theta_hat[:-1] @ psi_w[:-1] = W1_hat^T phi1 - W2_hat^T phi2``; the last entry of
    ``theta_hat`` is theta_hat. ``robust`` is added inside the bracket (0 for (10);
    -k2 sgn(s) for (30)). ``gains`` gives k1, Lambda and the floor of theta_hat.
    """
    p = theta_hat.shape[0]
    acc = 0.0
    for i in range(p - 1):
        acc += theta_hat[i] * psi_w[i]
    divisor = safe_divisor(theta_hat[p - 1], gains.floor)
    return (-gains.k1 * s - acc - gains.lam * e2 + xd_ddot + robust) / divisor


@kernel(inline="always")
def finite_time_control(
    s: float, e2: float, xd_ddot: float, psi_w: np.ndarray, theta_hat: np.ndarray, gains: Gains
) -> float:
    """Finite-time control, eq. (30): (10) with -k2 sgn(s) (or sat) inside the bracket."""
    robust = -gains.k2 * switching(s, gains.width)
    return adaptive_control(s, e2, xd_ddot, psi_w, theta_hat, gains, robust)


@kernel(inline="always")
def pid_control(e: float, e_int: float, e_dot: float, kp: float, ki: float, kd: float) -> float:
    """PID of section VI-C: u = Kp e + Ki int(e) + Kd e', with e = x_d - x1."""
    return kp * e + ki * e_int + kd * e_dot


@kernel(inline="always")
def saturate(u: float, limit: float) -> float:
    """Voltage limit |u| <= limit (``limit`` = inf: no limit)."""
    if math.isinf(limit):
        return u
    return min(limit, max(-limit, u))
