"""The three compositions every engine shares: control output, filter bank, estimator.

These are not new equations: each chains the equation kernels in the order the paper
uses them. The python-control blocks, the fast engine and the discrete-time
controller call these functions, so the order of operations is also written once.

Controller settings ``cpar`` (indices ``C_*``)::

    [Lambda, k1, k2, switch_width, theta_floor, kp, ki, kd, u_limit]
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from servolab._jit import kernel
from servolab.kernels import controllers as ck
from servolab.kernels import filters as fk
from servolab.kernels import laws as lk
from servolab.kernels import regressor as xk
from servolab.kernels.filters import Filters
from servolab.kernels.laws import LawGains, LawSignals
from servolab.kernels.reference import Reference

C_LAMBDA, C_K1, C_K2, C_WIDTH, C_FLOOR, C_KP, C_KI, C_KD, C_ULIM = range(9)
N_CPAR = 9


class Measured(NamedTuple):
    """What the controller measures: the position ``q`` [rad] and the speed ``qdot`` [rad/s]."""

    q: float
    qdot: float


class ControllerStates(NamedTuple):
    """The controller's states: the estimate ``theta_hat`` (p,) and the PID's integral
    ``e_int`` of -e1."""

    theta_hat: np.ndarray
    e_int: float


class ControlSettings(NamedTuple):
    """The control output's constants, as one argument: the gains ``cpar`` (``C_*``)
    and the regressor's ``beta``, RBF ``centers`` and ``widths``
    (:func:`servolab.kernels.regressor.regressor`)."""

    cpar: np.ndarray
    beta: np.ndarray
    centers: np.ndarray
    widths: np.ndarray


@kernel
def control_output(
    ctrl: int,
    basis: int,
    y: Measured,
    ref: Reference,
    states: ControllerStates,
    settings: ControlSettings,
    psi: np.ndarray,
):
    """Control error (5), then (10), (30) or the PID, then the voltage limit.

    ``y`` holds the measured signals, ``ref`` the reference at this time, ``states`` the
    controller's (theta_hat and the PID's integral). Fills ``psi`` with the regressor (12) of
    ``basis`` at the applied input and returns ``(e1, e2, s, u)``. ``ctrl`` is the
    controller's code (``servolab.kernels.controllers.CODES``).
    """
    q, qdot = y.q, y.qdot
    theta_hat, e_int = states.theta_hat, states.e_int
    cpar, beta, centers, widths = settings.cpar, settings.beta, settings.centers, settings.widths
    e1, e2, s = fk.control_error(q, qdot, ref.xd, ref.xd_dot, cpar[C_LAMBDA])
    if ctrl == ck.PID:
        u = ck.pid_control(-e1, e_int, -e2, cpar[C_KP], cpar[C_KI], cpar[C_KD])
    else:
        xk.regressor(q, qdot, 0.0, basis, beta, centers, widths, psi)
        gains = ck.Gains(cpar[C_K1], cpar[C_LAMBDA], cpar[C_K2], cpar[C_WIDTH], cpar[C_FLOOR])
        if ctrl == ck.ADAPTIVE:
            u = ck.adaptive_control(s, e2, ref.xd_ddot, psi, theta_hat, gains, 0.0)
        else:
            u = ck.finite_time_control(s, e2, ref.xd_ddot, psi, theta_hat, gains)
    u = ck.saturate(u, cpar[C_ULIM])
    if ctrl == ck.PID:
        xk.regressor(q, qdot, u, basis, beta, centers, widths, psi)
    else:  # Psi at u = 0 is already there: only its input entry changes
        xk.set_input(psi, u)
    return e1, e2, s, u


@kernel
def filter_bank_rates(
    qdot: float,
    psi: np.ndarray,
    x2f: float,
    f: Filters,
    k: float,
    l: float,  # noqa: E741 - the paper's symbol
    rate: Filters,
) -> float:
    """Filters (13) and the matrices (14) of the bank ``f``; writes ``rate``, returns x2f'."""
    dx2f = fk.filter_rates(qdot, x2f, psi, f.psif, k, rate.psif)
    fk.pq_rates(f, qdot, x2f, k, l, rate)
    return dx2f


@kernel
def estimator_rate(
    law: int,
    projection: bool,
    gains: LawGains,
    sig: LawSignals,
    theta_hat: np.ndarray,
    out: np.ndarray,
) -> None:
    """Leakage (15) into ``sig.H1``, the selected law, then the projection of theta_hat;
    into ``out``. ``law`` is the law's code (``servolab.kernels.laws.CODES``)."""
    f = sig.filters
    fk.leakage(f.P1, f.Q1, theta_hat, sig.H1)
    lk.adaptation_rate(law, gains, sig, theta_hat, out)
    if projection:
        lk.project_lower(theta_hat, out, theta_hat.shape[0] - 1, gains.theta_min)
