"""The online persistent-excitation test of Lemma 2."""

from __future__ import annotations

import numpy as np

from servolab._jit import kernel


@kernel
def pe_margin(P1: np.ndarray) -> float:
    """lambda_min(P1), the excitation margin of Lemma 2.

    Lemma 2: Psi is PE if and only if P1 is positive definite, i.e.
    lambda_min(P1) > sigma_1 > 0. ``P1`` is symmetrised before the eigenvalue
    computation so that round-off cannot produce complex pairs.
    """
    S = 0.5 * (P1 + P1.T)
    return np.linalg.eigvalsh(S)[0]


def pe_margins(P1: np.ndarray) -> np.ndarray:
    """:func:`pe_margin` of each matrix of a (n, p, p) stack, in one batched call.

    Not compiled: one ``np.linalg.eigvalsh`` on the whole stack (LAPACK per matrix, no
    Python loop) is what a sampled run needs, and it keeps the compiled engines small.
    """
    S = 0.5 * (P1 + np.swapaxes(P1, -1, -2))
    return np.linalg.eigvalsh(S)[..., 0]
