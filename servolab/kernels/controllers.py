"""Control laws: the adaptive control (10), the finite-time control (30) and a PID."""

from __future__ import annotations

import math

import numpy as np

from servolab._jit import kernel

ADAPTIVE = 0
FINITE_TIME = 1
PID = 2
CODES = {"adaptive": ADAPTIVE, "finite-time": FINITE_TIME, "pid": PID}


@kernel
def switching(s: float, width: float) -> float:
    """sgn(s) of (30) when ``width == 0``; the saturation sat(s / width) of Remark 5 otherwise."""
    if width > 0.0:
        return min(1.0, max(-1.0, s / width))
    if s > 0.0:
        return 1.0
    if s < 0.0:
        return -1.0
    return 0.0


@kernel
def safe_divisor(theta_hat: float, floor: float) -> float:
    """theta_hat kept at least ``floor`` away from zero (sign preserved).

    (10) and (30) divide by theta_hat. With the projection of :mod:`.laws` the estimate
    never gets that close in a run; this guard covers the evaluations python-control's
    ``interconnect`` makes with all inputs at zero while it settles static signals.
    """
    if abs(theta_hat) >= floor:
        return theta_hat
    return floor if theta_hat >= 0.0 else -floor


@kernel
def adaptive_control(
    s: float,
    e2: float,
    xd_ddot: float,
    psi_w: np.ndarray,
    theta_hat: np.ndarray,
    k1: float,
    lam: float,
    robust: float,
    floor: float,
) -> float:
    """Adaptive control, eq. (10): u = [-k1 s - W1^T phi1 + W2^T phi2 - Lambda e2 + xd''] / theta.

    ``psi_w`` is Psi (12) evaluated with u = 0, so that
    ``theta_hat[:-1] @ psi_w[:-1] = W1_hat^T phi1 - W2_hat^T phi2``; the last entry of
    ``theta_hat`` is theta_hat. ``robust`` is added inside the bracket (0 for (10);
    -k2 sgn(s) for (30)).
    """
    p = theta_hat.shape[0]
    acc = 0.0
    for i in range(p - 1):
        acc += theta_hat[i] * psi_w[i]
    return (-k1 * s - acc - lam * e2 + xd_ddot + robust) / safe_divisor(theta_hat[p - 1], floor)


@kernel
def finite_time_control(
    s: float,
    e2: float,
    xd_ddot: float,
    psi_w: np.ndarray,
    theta_hat: np.ndarray,
    k1: float,
    k2: float,
    lam: float,
    width: float,
    floor: float,
) -> float:
    """Finite-time control, eq. (30): (10) with -k2 sgn(s) (or sat) inside the bracket."""
    return adaptive_control(
        s, e2, xd_ddot, psi_w, theta_hat, k1, lam, -k2 * switching(s, width), floor
    )


@kernel
def pid_control(e: float, e_int: float, e_dot: float, kp: float, ki: float, kd: float) -> float:
    """PID of section VI-C: u = Kp e + Ki int(e) + Kd e', with e = x_d - x1."""
    return kp * e + ki * e_int + kd * e_dot


@kernel
def saturate(u: float, limit: float) -> float:
    """Voltage limit |u| <= limit (``limit`` = inf: no limit)."""
    if math.isinf(limit):
        return u
    return min(limit, max(-limit, u))
