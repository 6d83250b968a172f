"""The online persistent-excitation test of Lemma 2."""

from __future__ import annotations

import math

import numpy as np

from servolab._jit import kernel
from servolab.kernels.laws import cholesky_lower

#: Shift of the inverse iteration of :func:`warm_margins`, relative to trace(P1): P1 +
#: shift I is positive definite even where P1 is singular up to round-off.
SHIFT = 1e-10
#: A sample's lambda_min is certified to within this times trace(P1) (about 64 round-offs).
CERTIFY = 64 * np.finfo(float).eps
#: Inverse iterations per sample before :func:`pe_margins` computes it with LAPACK.
MAX_ITERATIONS = 6


@kernel
def pe_margin(P1: np.ndarray) -> float:
    """lambda_min(P1), the excitation margin of Lemma 2.

    Lemma 2: Psi is PE if and only if P1 is positive definite, i.e.
    lambda_min(P1) > sigma_1 > 0. ``P1`` is symmetrised before the eigenvalue
    computation so that round-off cannot produce complex pairs.
    """
    S = 0.5 * (P1 + P1.T)
    return np.linalg.eigvalsh(S)[0]


@kernel
def warm_margins(P1: np.ndarray, out: np.ndarray, ok: np.ndarray) -> None:
    """lambda_min of each symmetrised P1[s] of a (n, p, p) stack, where it can be certified.

    A numerical method for the test of Lemma 2 along a run, not an equation: inverse
    iteration on P1 + SHIFT trace(P1) I started from the eigenvector of the previous
    sample (P1 changes little from one sample to the next, so one or two iterations
    converge), its Rayleigh quotient lam (>= lambda_min), and a certificate: a Cholesky
    factor of P1 - (lam - c) I exists, c = CERTIFY trace(P1), only if lambda_min > lam - c
    (:func:`~servolab.kernels.laws.cholesky_lower`). So ``out[s]`` is lambda_min to
    within c, as LAPACK's is to within its round-off. ``ok[s]`` is False where no
    certificate was found in ``MAX_ITERATIONS`` (a trace that is not positive and
    finite, a jump of the eigenvector): :func:`pe_margins` computes those with LAPACK.
    """
    n, p = P1.shape[0], P1.shape[1]
    A = np.empty((p, p))
    L = np.empty((p, p))
    C = np.empty((p, p))
    v = np.full(p, 1.0 / math.sqrt(p))
    w = np.empty(p)
    for s in range(n):
        ok[s] = False
        tr = 0.0
        for i in range(p):
            for j in range(p):
                A[i, j] = 0.5 * (P1[s, i, j] + P1[s, j, i])
            tr += A[i, i]
        if not (tr > 0.0 and math.isfinite(tr)) or not cholesky_lower(A, -SHIFT * tr, L):
            continue
        for _ in range(MAX_ITERATIONS):
            for i in range(p):  # w = (L L^T)^-1 v: forward, then back substitution
                acc = v[i]
                for k in range(i):
                    acc -= L[i, k] * w[k]
                w[i] = acc / L[i, i]
            for i in range(p - 1, -1, -1):
                acc = w[i]
                for k in range(i + 1, p):
                    acc -= L[k, i] * w[k]
                w[i] = acc / L[i, i]
            norm = math.sqrt(np.sum(w * w))
            lam = 0.0
            for i in range(p):
                v[i] = w[i] / norm
            for i in range(p):
                acc = 0.0
                for j in range(p):
                    acc += A[i, j] * v[j]
                lam += v[i] * acc
            if cholesky_lower(A, lam - CERTIFY * tr, C):
                out[s] = lam
                ok[s] = True
                break
        if not ok[s]:
            v[:] = 1.0 / math.sqrt(p)


def pe_margins(P1: np.ndarray) -> np.ndarray:
    """:func:`pe_margin` of each matrix of a (n, p, p) stack.

    :func:`warm_margins` along the stack (about 0.2 us a sample for p = 6), and one
    batched LAPACK ``eigvalsh`` for the samples it could not certify.
    """
    P1 = np.ascontiguousarray(P1, dtype=float)
    out = np.empty(P1.shape[0])
    ok = np.zeros(P1.shape[0], dtype=np.bool_)
    if P1.shape[0]:
        warm_margins(P1, out, ok)
    rest = ~ok
    if rest.any():
        S = 0.5 * (P1[rest] + np.swapaxes(P1[rest], -1, -2))
        out[rest] = np.linalg.eigvalsh(S)[..., 0]
    return out
