"""The online persistent-excitation test of Lemma 2."""

from __future__ import annotations

import math

import numpy as np

from servolab._jit import kernel
from servolab.kernels.laws import cholesky_lower

#: Shift of the inverse iteration of :func:`warm_margins`, relative to trace(P1): P1 +
#: shift I is positive definite even where P1 is singular up to round-off.
SHIFT = 1e-10
#: ... or, where that keeps P1 - shift I positive definite, this times the previous
#: sample's lambda_min: the iteration then converges by about (1 - NEAR) lambda_1 /
#: lambda_2 a step.
NEAR = 0.9
#: A sample's lambda_min is certified to within this times trace(P1) (about 64 round-offs).
CERTIFY = 64 * np.finfo(float).eps
#: Inverse iterations per sample before :func:`warm_margins` asks LAPACK.
MAX_ITERATIONS = 4


@kernel
def pe_margin(P1: np.ndarray) -> float:
    """lambda_min(P1), the excitation margin of Lemma 2.

    Lemma 2: Psi is PE if and only if P1 is positive definite, i.e.
    lambda_min(P1) > sigma_1 > 0. ``P1`` is symmetrised before the eigenvalue
    computation so that round-off cannot produce complex pairs; a P1 with a non-finite
    entry gives NaN.
    """
    S = 0.5 * (P1 + P1.T)
    if not np.all(np.isfinite(S)):  # LAPACK would return a number (not the minimum)
        return np.nan
    return np.linalg.eigvalsh(S)[0]


@kernel
def warm_margins(P1: np.ndarray, out: np.ndarray, ok: np.ndarray) -> int:
    """lambda_min of each symmetrised P1[s] of a (n, p, p) stack, warm-started along it.

    A numerical method for the test of Lemma 2 along a run, not an equation: inverse
    iteration on P1 - NEAR lambda_prev I (or P1 + SHIFT trace(P1) I) started from the
    eigenvector of the previous sample (P1 changes little from one sample to the next,
    so one or two iterations converge), its Rayleigh quotient lam (>= lambda_min), and
    a certificate: a Cholesky factor of P1 - (lam - c) I exists, c = CERTIFY trace(P1),
    only if lambda_min > lam - c (:func:`~servolab.kernels.laws.cholesky_lower`). So
    ``out[s]`` is lambda_min to within c, as LAPACK's is to within its round-off. A
    sample with no certificate after ``MAX_ITERATIONS`` (a trace that is not positive,
    the smallest eigenvalue changing places with another) is solved by LAPACK
    (``eigh``), whose eigenvector starts the next. ``ok[s]`` is False where P1[s] has a
    non-finite entry (``out[s]`` is then not set). Returns the number of samples LAPACK
    solved.
    """
    n, p = P1.shape[0], P1.shape[1]
    A = np.empty((p, p))
    L = np.empty((p, p))
    C = np.empty((p, p))
    v = np.full(p, 1.0 / math.sqrt(p))
    w = np.empty(p)
    previous = 0.0
    solved = 0
    for s in range(n):
        tr = 0.0
        finite = True
        for i in range(p):
            for j in range(p):
                A[i, j] = 0.5 * (P1[s, i, j] + P1[s, j, i])
                finite = finite and math.isfinite(A[i, j])
            tr += A[i, i]
        ok[s] = finite
        if not finite:
            continue
        certified = False
        # shift just below the previous sample's lambda_min when that keeps P1 - shift I
        # positive definite (fast convergence), else below zero
        near = tr > 0.0 and previous > SHIFT * tr and cholesky_lower(A, NEAR * previous, L)
        if near or (tr > 0.0 and cholesky_lower(A, -SHIFT * tr, L)):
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
                    out[s] = previous = lam
                    certified = True
                    break
        if not certified:
            values, vectors = np.linalg.eigh(A)
            out[s] = previous = values[0]
            v[:] = vectors[:, 0]
            solved += 1
    return solved


def pe_margins(P1: np.ndarray) -> np.ndarray:
    """:func:`pe_margin` of each matrix of a (n, p, p) stack.

    :func:`warm_margins` along the stack (about 0.3 us a sample for p = 6 along a run);
    NaN for a matrix with a non-finite entry (LAPACK would return a number).
    """
    P1 = np.asarray(P1, dtype=float)  # a Result's P1 is a view of its state array: as it is
    out = np.empty(P1.shape[0])
    ok = np.zeros(P1.shape[0], dtype=np.bool_)
    if P1.shape[0]:
        warm_margins(P1, out, ok)
    out[~ok] = np.nan
    return out
