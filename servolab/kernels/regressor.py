"""The augmented regressor Psi of eq. (12) with a choice of NN basis phi_1 (eq. 7).

Basis codes:

0. ``linear``: section V, phi_1 = [-x2, -1], Psi = [phi_1, -phi_2, u] (p = 6).
1. ``reduced``: section VI, Psi = [-x2, -1, -(tanh b1x2 - tanh b2x2), -tanh b3x2, u]
   (p = 5): the viscous column of phi_2 is dropped because it equals phi_1's -x2.
2. ``rbf``: Gaussian radial-basis nodes over (x1, x2) as phi_1 (the "neural network"
   of the title), Psi = [phi_1, -phi_2, u] (p = L + 4).
"""

from __future__ import annotations

import math

import numpy as np

from servolab._jit import kernel
from servolab.kernels.friction import friction_regressor

LINEAR = 0
REDUCED = 1
RBF = 2
CODES = {"linear": LINEAR, "reduced": REDUCED, "rbf": RBF}


@kernel(inline="always")
def linear_basis(x2: float, out: np.ndarray) -> None:
    """NN basis of section V, phi_1 = [-x2, -1] (W_1 = [K2/J, Tl/J]), into ``out[0:2]``."""
    out[0] = -x2
    out[1] = -1.0


@kernel(inline="always")
def rbf_basis(
    x1: float, x2: float, centers: np.ndarray, widths: np.ndarray, out: np.ndarray
) -> None:
    """Gaussian RBF nodes phi_1i = exp(-((x1-c_i1)/w1)^2 - ((x2-c_i2)/w2)^2), eq. (7)."""
    for i in range(centers.shape[0]):
        a = (x1 - centers[i, 0]) / widths[0]
        b = (x2 - centers[i, 1]) / widths[1]
        out[i] = math.exp(-a * a - b * b)


@kernel
def n_params(basis: int, n_centers: int) -> int:
    """Length p of Psi (and of Theta) for a basis."""
    if basis == LINEAR:
        return 6
    if basis == REDUCED:
        return 5
    return n_centers + 4


@kernel(inline="always")
def set_input(psi: np.ndarray, u: float) -> None:
    """Put the control input into Psi (12): its last entry is u (the theta column)."""
    psi[psi.shape[0] - 1] = u


@kernel
def regressor(
    x1: float,
    x2: float,
    u: float,
    basis: int,
    beta: np.ndarray,
    centers: np.ndarray,
    widths: np.ndarray,
    out: np.ndarray,
) -> None:
    """Augmented regressor Psi = [phi_1, -phi_2, u] of eq. (12), written into ``out``.

    With it x2' = Theta^T Psi + eps, Theta = [W_1, W_2, theta] (eq. 11-12).
    ``beta = [b1, b2, b3]`` are the fixed friction-model shape constants of (4).
    """
    if basis == RBF:
        n1 = centers.shape[0]
        rbf_basis(x1, x2, centers, widths, out)
    else:
        n1 = 2
        linear_basis(x2, out)
    # phi_2 (8) is written in place (a view, no allocation); the reduced basis keeps
    # its first two entries and u overwrites the third.
    friction_regressor(x2, beta[0], beta[1], beta[2], out[n1 : n1 + 3])
    n2 = 2 if basis == REDUCED else 3
    for j in range(n2):
        out[n1 + j] = -out[n1 + j]
    set_input(out, u)
