"""Control error (5), the filters (13), the matrices P1, Q1 (14) and the leakage H1 (15)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from servolab._jit import kernel


class Filters(NamedTuple):
    """The filter bank's array states of (13)-(14), or their rates: as one argument.

    ``psif`` is Psi_f (p,), ``P1`` the (p, p) matrix and ``Q1`` the (p,) vector of (14):
    views of the loop state (:mod:`servolab.data.layout` lays them out) or work arrays of the
    same shapes. The filtered speed x2f is a scalar and is passed on its own.
    """

    psif: np.ndarray
    P1: np.ndarray
    Q1: np.ndarray


@kernel(inline="always")
def control_error(q: float, qdot: float, xd: float, xd_dot: float, lam: float):
    """Tracking errors and the control error s = Lambda e1 + e2, eq. (5).

    Returns
    -------
    tuple of float
        ``(e1, e2, s)`` with e1 = x1 - x_d and e2 = x2 - x_d'.
    """
    e1 = q - xd
    e2 = qdot - xd_dot
    return e1, e2, lam * e1 + e2


@kernel(inline="always")
def lowpass_rate(v: float, vf: float, k: float) -> float:
    """First-order filter k vf' + vf = v of eq. (13): returns vf' = (v - vf) / k."""
    return (v - vf) / k


@kernel(inline="always")
def filter_rates(
    x2: float,
    x2f: float,
    psi: np.ndarray,
    psif: np.ndarray,
    k: float,
    dpsif: np.ndarray,
) -> float:
    """Filtered velocity and regressor, eq. (13): k x2f' + x2f = x2, k Psif' + Psif = Psi.

    Writes Psif' into ``dpsif`` and returns x2f'.
    """
    for i in range(psi.shape[0]):
        dpsif[i] = lowpass_rate(psi[i], psif[i], k)
    return lowpass_rate(x2, x2f, k)


@kernel(inline="always")
def pq_rates(
    f: Filters,
    x2: float,
    x2f: float,
    k: float,
    l: float,  # noqa: E741 - the paper's symbol
    rate: Filters,
) -> None:
    """Intermediate matrix and vector of eq. (14), into ``rate.P1`` and ``rate.Q1``.

    P1' = -l P1 + Psif Psif^T,   Q1' = -l Q1 + Psif (x2 - x2f) / k,
    with Psif, P1, Q1 those of ``f``; ``rate.psif`` is not touched (:func:`filter_rates`).
    """
    psif, P1, Q1, dP1, dQ1 = f.psif, f.P1, f.Q1, rate.P1, rate.Q1
    p = psif.shape[0]
    y = (x2 - x2f) / k
    for i in range(p):
        dQ1[i] = -l * Q1[i] + psif[i] * y
        for j in range(p):
            dP1[i, j] = -l * P1[i, j] + psif[i] * psif[j]


@kernel(inline="always")
def leakage(P1: np.ndarray, Q1: np.ndarray, theta_hat: np.ndarray, out: np.ndarray) -> None:
    """Leakage vector H1 = P1 Theta_hat - Q1 of eq. (15), into ``out``.

    By Lemma 1 (eq. 18), H1 = -P1 Theta_tilde + Delta: it carries the estimation error.
    """
    p = Q1.shape[0]
    for i in range(p):
        acc = -Q1[i]
        for j in range(p):
            acc += P1[i, j] * theta_hat[j]
        out[i] = acc
