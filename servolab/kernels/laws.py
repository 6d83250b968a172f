"""Adaptive laws for Theta_hat: gradient (25), sigma-modification (27), e-modification,
the proposed law (21) and its finite-time form (31), plus a lower-bound projection.

Each law writes d(Theta_hat)/dt into ``out``. ``gamma`` is the (p, p) learning gain
Gamma (positive definite), ``psi`` the regressor (12), ``s`` the control error (5).
"""

from __future__ import annotations

import math

import numpy as np

from servolab._jit import kernel

GRADIENT = 0
SIGMA = 1
EMOD = 2
PROPOSED = 3
FINITE_TIME = 4
CODES = {
    "gradient": GRADIENT,
    "sigma": SIGMA,
    "emod": EMOD,
    "proposed": PROPOSED,
    "finite-time": FINITE_TIME,
}


@kernel
def _gain(gamma: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    """out = Gamma v (``v`` and ``out`` distinct)."""
    p = v.shape[0]
    for i in range(p):
        acc = 0.0
        for j in range(p):
            acc += gamma[i, j] * v[j]
        out[i] = acc


@kernel
def _apply_gain(gamma: np.ndarray, out: np.ndarray) -> None:
    """out <- Gamma out, the common last step of every law.

    Elementwise when Gamma is diagonal (the paper's choice: no temporary array in the
    right-hand side), a matrix product otherwise.
    """
    p = out.shape[0]
    for i in range(p):
        for j in range(p):
            if i != j and gamma[i, j] != 0.0:
                out[:] = gamma @ out.copy()
                return
    for i in range(p):
        out[i] *= gamma[i, i]


@kernel
def gradient_law(gamma: np.ndarray, psi: np.ndarray, s: float, out: np.ndarray) -> None:
    """Gradient law, eq. (25): Theta_hat' = Gamma Psi s."""
    for i in range(psi.shape[0]):
        out[i] = psi[i] * s
    _apply_gain(gamma, out)


@kernel
def sigma_law(
    gamma: np.ndarray,
    psi: np.ndarray,
    s: float,
    kappa: float,
    theta_hat: np.ndarray,
    target: np.ndarray,
    out: np.ndarray,
) -> None:
    """sigma-modification, eq. (27): Theta_hat' = Gamma (Psi s - kappa (Theta_hat - target)).

    ``target = 0`` is (27) as printed; ``target = Theta_hat(0)`` leaks towards the
    preset values, the behaviour the paper's text describes.
    """
    for i in range(psi.shape[0]):
        out[i] = psi[i] * s - kappa * (theta_hat[i] - target[i])
    _apply_gain(gamma, out)


@kernel
def emod_law(
    gamma: np.ndarray,
    psi: np.ndarray,
    s: float,
    kappa: float,
    theta_hat: np.ndarray,
    target: np.ndarray,
    out: np.ndarray,
) -> None:
    """e-modification (Narendra and Annaswamy, 1987), cited in Remark 1.

    Theta_hat' = Gamma (Psi s - kappa |s| (Theta_hat - target)).
    """
    leak = kappa * abs(s)
    for i in range(psi.shape[0]):
        out[i] = psi[i] * s - leak * (theta_hat[i] - target[i])
    _apply_gain(gamma, out)


@kernel
def proposed_law(
    gamma: np.ndarray, psi: np.ndarray, s: float, kappa: float, H1: np.ndarray, out: np.ndarray
) -> None:
    """The estimation-error leakage law, eq. (21): Theta_hat' = Gamma (Psi s - kappa H1)."""
    for i in range(psi.shape[0]):
        out[i] = psi[i] * s - kappa * H1[i]
    _apply_gain(gamma, out)


@kernel
def finite_time_law(
    gamma: np.ndarray,
    psi: np.ndarray,
    s: float,
    kappa: float,
    P1: np.ndarray,
    H1: np.ndarray,
    delta: float,
    out: np.ndarray,
) -> None:
    """Finite-time law, eq. (31): Theta_hat' = Gamma (Psi s - kappa P1^T H1 / ||H1||).

    Regularisation: ||H1|| is replaced by sqrt(||H1||^2 + delta^2). For ``delta = 0``
    this is (31) exactly (with 0/0 taken as 0); ``delta > 0`` turns the unit vector
    into a smooth saturation that is linear for ||H1|| << delta, which removes the
    discontinuity at H1 = 0 that a numerical integrator cannot follow.
    """
    p = psi.shape[0]
    norm = math.sqrt(np.dot(H1, H1) + delta * delta)
    c = kappa / norm if norm > 0.0 else 0.0
    for j in range(p):
        acc = 0.0
        for k in range(p):
            acc += P1[k, j] * H1[k]
        out[j] = psi[j] * s - c * acc
    _apply_gain(gamma, out)


@kernel
def project_lower(theta_hat: np.ndarray, rate: np.ndarray, index: int, bound: float) -> None:
    """Projection keeping ``theta_hat[index] >= bound`` (Ioannou and Sun, sec. 4.11).

    Where the estimate is at or below the bound and the law pushes it further down,
    the rate of that component is set to zero. This keeps theta_hat away from zero
    so that the division in (10) and (30) is safe.
    """
    if theta_hat[index] <= bound and rate[index] < 0.0:
        rate[index] = 0.0


@kernel
def adaptation_rate(
    law: int,
    gamma: np.ndarray,
    psi: np.ndarray,
    s: float,
    kappa: float,
    theta_hat: np.ndarray,
    target: np.ndarray,
    P1: np.ndarray,
    Q1: np.ndarray,
    H1: np.ndarray,
    psif: np.ndarray,
    yf: float,
    delta: float,
    out: np.ndarray,
) -> None:
    """Dispatch to the law with code ``law`` (see ``CODES``); writes into ``out``.

    Every law sees the same signals: ``psi`` (12), ``s`` (5), the filtered regression
    ``psif`` = Psi_f and ``yf`` = (x2 - x2f)/k = x2f' of (13), ``P1``, ``Q1`` (14) and
    ``H1`` (15), so that a new law needs no change to any engine.
    """
    if law == GRADIENT:
        gradient_law(gamma, psi, s, out)
    elif law == SIGMA:
        sigma_law(gamma, psi, s, kappa, theta_hat, target, out)
    elif law == EMOD:
        emod_law(gamma, psi, s, kappa, theta_hat, target, out)
    elif law == PROPOSED:
        proposed_law(gamma, psi, s, kappa, H1, out)
    else:
        finite_time_law(gamma, psi, s, kappa, P1, H1, delta, out)
