"""The exercises of notebook 04 (finite-time convergence) and their practice checks.

See :mod:`servolab.course.bank` for what a practice check may and may not hold.
"""

from __future__ import annotations

import numpy as np

from servolab.course.checkers import (
    as_float,
    call,
    close,
    exercise,
    keyed,
    plausible,
    wrong,
)

#: the salted digests of the keyed answers (:func:`servolab.course.checkers.keyed`)
KEYS = {
    "04.1": "ee5b800a0200e55fba08d7e6",
    "04.3": "479166df6cb2af6334050804",
}

_PRINTED = "compare how the two constants use lambda_max(Gamma^-1)."

_SWITCH = "only the switching term of (30) jumps: by how much does sgn(s) change?"


def _printed_factor(answer):
    return keyed("04.1", [answer], KEYS["04.1"], [1e-3], hint=_PRINTED)


def _settling_bound(answer):
    g = np.array([10.0, 20.0, 5.0, 25.0, 10.0])
    t1 = as_float(call(answer, 0.01, 5e-4, 10.0, 1.0, g.copy(), 0.3), "the bound")
    if t1 < 0.3:
        return wrong("the bound ends before it starts: it counts from t0.", "")
    t4 = as_float(call(answer, 0.04, 5e-4, 10.0, 1.0, g.copy(), 0.3), "the bound")
    if not close(t4 - 0.3, 2 * (t1 - 0.3), 1e-6):
        return wrong("the time after t0 should grow as sqrt(V0).", "how does sqrt(V) fall?")
    return plausible("it counts from t0 and grows as sqrt(V0).")


def _switch(answer):
    return keyed("04.3", [answer], KEYS["04.3"], [0.05], hint=_SWITCH)


#: the exercises of notebook 04, in order
EXERCISES = (
    exercise(
        "04.1",
        "printed against corrected (36)",
        "predict",
        "goal 3",
        "Theorem 2, the constant of (36)",
        "answer_04_1",
        "answer_04_1 = ...   # printed mu_1 / corrected mu_1 for the paper's Gamma (sigma branch)",
        checker=_printed_factor,
    ),
    exercise(
        "04.2",
        "the settling-time bound of Theorem 2",
        "function",
        "goal 3",
        "Theorem 2's settling time, with the corrected constant",
        "answer_04_2",
        '''
def settling_bound(V0, sigma1, kappa, k2, gamma_diag, t0=0.0):
    """Theorem 2's bound T [s] with the corrected mu_1; gamma_diag: the diagonal of Gamma."""
    return ...   # your code here

answer_04_2 = settling_bound
''',
        checker=_settling_bound,
    ),
    exercise(
        "04.3",
        "the size of a switch of (30)",
        "predict",
        "goal 2",
        "control (30), Remark 5",
        "answer_04_3",
        "answer_04_3 = ...   # jump of u [V] when s changes sign, k2 = 0.5, theta_hat near theta",
        checker=_switch,
    ),
)
