"""The exercises of notebook 02 (the adaptive laws) and their practice checks.

See :mod:`servolab.course.bank` for what a practice check may and may not hold.
"""

from __future__ import annotations

import numpy as np

from servolab.course.checkers import (
    as_float,
    call,
    exercise,
    keyed,
    plausible,
    practice_rng,
    same_arrays,
    wrong,
)

#: the salted digests of the keyed answers (:func:`servolab.course.checkers.keyed`)
KEYS = {
    "02.1": "50b98796735b7a72b1cd5263",
    "02.3": "c3ea86d46eb1b3b633ba59c4",
}

_SPLIT = "both weights multiply the same signal: compare their rates in (21)."

_KAPPA_ZERO = "run the same scenario twice, changing only law= and kappa= (same t_final, gains)."


def _split(answer):
    return keyed("02.1", [answer], KEYS["02.1"], [1e-3], hint=_SPLIT)


def _sigma_rate(answer):
    rng = practice_rng()
    p = 6
    th, psi, target = rng.normal(size=p), rng.normal(size=p), rng.normal(size=p)
    gamma, s, kappa = rng.uniform(1, 30, p), float(rng.normal()), float(rng.uniform(0.5, 20))
    got = np.asarray(call(answer, th.copy(), psi.copy(), s, gamma.copy(), kappa, target.copy()))
    if got.shape != (p,):
        return wrong(f"it returned shape {got.shape} for {p} parameters.", "one rate a parameter.")
    at_rest = call(answer, target.copy(), psi.copy(), 0.0, gamma.copy(), kappa, target.copy())
    if not same_arrays(at_rest, np.zeros(p), 0.0, 1e-12):
        return wrong(
            "with s = 0 and theta_hat at the target, the estimate should not move.",
            "what does the leak pull theta_hat towards?",
        )
    return plausible("one rate a parameter, at rest on the target with s = 0.")


def _kappa_zero(answer):
    x = as_float(answer, "the difference")
    if x < 0:
        return wrong("a maximum of absolute values is never negative.", "np.max(np.abs(...)).")
    return keyed("02.3", [x], KEYS["02.3"], [1e-3], atol=1e-9, hint=_KAPPA_ZERO)


#: the exercises of notebook 02, in order
EXERCISES = (
    exercise(
        "02.1",
        "the split follows Gamma",
        "predict",
        "goal 4",
        "regressor (12) of section V (-x2 twice), Fig. 1(b)-(c)",
        "answer_02_1",
        "answer_02_1 = ...   # K2/J estimate divided by a3/J estimate, "
        "Gamma = (10, 5, 5, 5, 10, 5)",
        checker=_split,
    ),
    exercise(
        "02.2",
        "the sigma-modification (27)",
        "function",
        "goal 1",
        "the sigma-modification law (27), with its leak target",
        "answer_02_2",
        '''
def sigma_rate(theta_hat, psi, s, gamma, kappa, target):
    """d theta_hat / dt of (27) leaking towards target; gamma: the diagonal of Gamma."""
    return ...   # your code here

answer_02_2 = sigma_rate
''',
        checker=_sigma_rate,
    ),
    exercise(
        "02.3",
        "kappa = 0",
        "predict",
        "goal 2",
        "laws (21) and (25): the leakage is the only difference",
        "answer_02_3",
        "answer_02_3 = ...   # max |theta_hat(proposed, kappa=0) - theta_hat(gradient)| over sim-a",
        checker=_kappa_zero,
    ),
)
