"""The three compositions every engine shares: control output, filter bank, estimator.

These are not new equations: each chains the equation kernels in the order the paper
uses them. The python-control blocks, the fast engine and the discrete-time
controller call these functions, so the order of operations is also written once.

Controller settings ``cpar`` (indices ``C_*``)::

    [Lambda, k1, k2, switch_width, theta_floor, kp, ki, kd, u_limit]
"""

from __future__ import annotations

import numpy as np

from servolab._jit import kernel
from servolab.kernels import controllers as ck
from servolab.kernels import filters as fk
from servolab.kernels import laws as lk
from servolab.kernels import regressor as xk
from servolab.kernels.controllers import ADAPTIVE, PID  # bare: see control_output

C_LAMBDA, C_K1, C_K2, C_WIDTH, C_FLOOR, C_KP, C_KI, C_KD, C_ULIM = range(9)
N_CPAR = 9


@kernel
def control_output(
    ctrl: int,
    q: float,
    qdot: float,
    xd: float,
    xd_dot: float,
    xd_ddot: float,
    theta_hat: np.ndarray,
    e_int: float,
    basis: int,
    beta: np.ndarray,
    centers: np.ndarray,
    widths: np.ndarray,
    cpar: np.ndarray,
    psi: np.ndarray,
):
    """Control error (5), then (10), (30) or the PID, then the voltage limit.

    ``q``, ``qdot`` are the measured signals. Fills ``psi`` with the regressor (12) at
    the applied input and returns ``(e1, e2, s, u)``. The controller codes are compared
    as bare names (``PID``, not ``ck.PID``): where ``ctrl`` is a compile-time constant
    (the fast engine, :mod:`servolab.engine`) numba then drops the other controllers'
    branches before it compiles them.
    """
    e1, e2, s = fk.control_error(q, qdot, xd, xd_dot, cpar[C_LAMBDA])
    if ctrl == PID:
        u = ck.pid_control(-e1, e_int, -e2, cpar[C_KP], cpar[C_KI], cpar[C_KD])
    else:
        xk.regressor(q, qdot, 0.0, basis, beta, centers, widths, psi)
        if ctrl == ADAPTIVE:
            u = ck.adaptive_control(
                s, e2, xd_ddot, psi, theta_hat, cpar[C_K1], cpar[C_LAMBDA], 0.0, cpar[C_FLOOR]
            )
        else:
            u = ck.finite_time_control(
                s,
                e2,
                xd_ddot,
                psi,
                theta_hat,
                cpar[C_K1],
                cpar[C_K2],
                cpar[C_LAMBDA],
                cpar[C_WIDTH],
                cpar[C_FLOOR],
            )
    u = ck.saturate(u, cpar[C_ULIM])
    if ctrl == PID:
        xk.regressor(q, qdot, u, basis, beta, centers, widths, psi)
    else:  # Psi at u = 0 is already there: only its input entry changes
        xk.set_input(psi, u)
    return e1, e2, s, u


@kernel
def filter_bank_rates(
    qdot: float,
    psi: np.ndarray,
    x2f: float,
    psif: np.ndarray,
    P1: np.ndarray,
    Q1: np.ndarray,
    k: float,
    l: float,  # noqa: E741 - the paper's symbol
    dpsif: np.ndarray,
    dP1: np.ndarray,
    dQ1: np.ndarray,
) -> float:
    """Filters (13) and the matrices (14); writes the rates, returns x2f'."""
    dx2f = fk.filter_rates(qdot, x2f, psi, psif, k, dpsif)
    fk.pq_rates(P1, Q1, psif, qdot, x2f, k, l, dP1, dQ1)
    return dx2f


@kernel
def estimator_rate(
    law: int,
    gamma: np.ndarray,
    psi: np.ndarray,
    s: float,
    kappa: float,
    theta_hat: np.ndarray,
    target: np.ndarray,
    P1: np.ndarray,
    Q1: np.ndarray,
    psif: np.ndarray,
    yf: float,
    delta: float,
    projection: bool,
    theta_min: float,
    H1: np.ndarray,
    out: np.ndarray,
) -> None:
    """Leakage (15), the selected law, then the projection of theta_hat; into ``out``."""
    fk.leakage(P1, Q1, theta_hat, H1)
    lk.adaptation_rate(
        law, gamma, psi, s, kappa, theta_hat, target, P1, Q1, H1, psif, yf, delta, out
    )
    if projection:
        lk.project_lower(theta_hat, out, theta_hat.shape[0] - 1, theta_min)
