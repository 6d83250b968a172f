"""The exercises of notebook 05 (excitation and identifiability) and their practice checks.

See :mod:`servolab.course.bank` for what a practice check may and may not hold.
"""

from __future__ import annotations

import numpy as np

from servolab.course.checkers import (
    as_letter,
    as_pair,
    call,
    close,
    exercise,
    keyed,
    plausible,
    practice_rng,
    right,
    wrong,
)

#: the salted digests of the keyed answers (:func:`servolab.course.checkers.keyed`)
KEYS = {
    "05.3": "4334b3ddb31a349d42a359c1",
}


def _weakest(answer):
    rng = practice_rng()
    for n in (6, 5, 4, 6, 5, 4, 6, 3):  # eig lists the weakest first about half the time
        Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
        ev = rng.uniform(0.1, 10, n)
        ev[rng.integers(n)] = 1e-6
        P = (Q * ev) @ Q.T
        P = 0.5 * (P + P.T)
        got = np.asarray(call(answer, P.copy()), dtype=float).ravel()
        if got.shape != (n,):
            return wrong(
                f"it returned shape {got.shape} for a {n} x {n} matrix.", "return one vector."
            )
        if not close(float(np.linalg.norm(got)), 1.0, 1e-6):
            return wrong("the vector is not of unit length.", "normalise it.")
        # the definition of the docstring: v^T P v is the smallest a unit vector can give
        if not close(float(got @ P @ got), float(np.linalg.eigvalsh(P)[0]), 0.0, 1e-8):
            return wrong(
                "along your vector v^T P v is not the smallest, on a matrix you did not try.",
                "which eigenvalue belongs to which eigenvector, and in what order does your"
                " function list them?",
            )
    return right()


def _split_fn(answer):
    got = call(answer, 3.0, 10.0, 5.0, 1.0, 0.5)
    x, y = as_pair(tuple(np.asarray(got, dtype=float).ravel()), "the split")
    if not close(x + y, 3.0, 1e-6, 1e-9):
        return wrong("the two estimates do not add up to the sum.", "their sum is `total`.")
    return plausible("the two estimates add up to the sum.")


def _short_memory(answer):
    letter = as_letter(answer, "abc")
    return keyed("05.3", [letter], KEYS["05.3"], [0], hint="compare the two averages of pe_margin.")


#: the exercises of notebook 05, in order
EXERCISES = (
    exercise(
        "05.1",
        "the direction no data see",
        "function",
        "goal 1",
        "Lemma 2: the PE test lambda_min(P1), and its eigenvector",
        "answer_05_1",
        '''
def weakest_direction(P):
    """Unit vector v (1-D array) along which v^T P v is smallest, for a symmetric P."""
    return ...   # your code here

answer_05_1 = weakest_direction
''',
        checker=_weakest,
    ),
    exercise(
        "05.2",
        "how the sum is split",
        "function",
        "goal 2",
        "(29) with P1 singular",
        "answer_05_2",
        '''
def split(total, gamma11, gamma55, theta1_0, theta5_0):
    """The final (K2/J, a3/J) estimates whose sum is total, from Gamma and Theta_hat(0)."""
    return ...   # your code here

answer_05_2 = split
''',
        checker=_split_fn,
    ),
    exercise(
        "05.3",
        "a short memory on the reduced regressor",
        "parameter",
        "goal 1",
        "Lemma 2 and the forgetting factor l of (14) (section VI uses l = 10)",
        "answer_05_3",
        """
# lambda_min(P1) on the reduced sim-a with l = 10 instead of 1, averaged over t >= 10 s, is
#   (a) larger   (b) smaller, by a factor between 3 and 30   (c) more than 30 times smaller
answer_05_3 = ...   # "a", "b" or "c"
""",
        checker=_short_memory,
    ),
)
