"""The exercises of notebook 01 (the servo and its friction) and their practice checks.

See :mod:`servolab.course.bank` for what a practice check may and may not hold.
"""

from __future__ import annotations

import numpy as np

from servolab.course.checkers import (
    as_pair,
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
    "01.1": "e99fd2a103b2a26603e09e43",
    "01.2": "0c632b8cf5d69702248d7c9f",
}

_BREAK_AWAY = "at the break-away the motor torque just balances every constant torque."

_HEAVIER = "read the 63 % point of a step response long enough to settle; theta is K1/J."


def _break_away(answer):
    return keyed("01.1", [answer], KEYS["01.1"], [0.01], hint=_BREAK_AWAY)


def _heavier(answer):
    return keyed("01.2", as_pair(answer, "the answer"), KEYS["01.2"], [0.03, 0.01], hint=_HEAVIER)


def _friction_4(answer):
    rng = practice_rng()
    v = rng.uniform(-0.5, 0.5, 50)
    alpha = tuple(rng.uniform(0.01, 0.3, 3))
    beta = (rng.uniform(20, 200), rng.uniform(0.5, 3), rng.uniform(300, 3000))
    got = np.asarray(call(answer, v, alpha, beta), dtype=float)
    if got.shape != v.shape:
        return wrong(
            f"it returned shape {got.shape} for {len(v)} speeds.",
            "return one torque per speed: numpy's functions work on whole arrays.",
        )
    if not same_arrays(call(answer, -v, alpha, beta), -got, 1e-9, 1e-12):
        return wrong("friction should oppose the motion: T_f(-v) = -T_f(v).", "")
    if not same_arrays(call(answer, v, tuple(2 * a for a in alpha), beta), 2 * got, 1e-9, 1e-12):
        return wrong("(4) is linear in alpha: doubling alpha should double T_f.", "")
    return plausible("one torque per speed, odd in the speed, linear in alpha.")


#: the exercises of notebook 01, in order
EXERCISES = (
    exercise(
        "01.1",
        "break-away with twice the load",
        "predict",
        "goal 3",
        "model (2)-(3): the plant moves only if K1 u > Tl + Tc",
        "answer_01_1",
        "answer_01_1 = ...   # the break-away voltage [V] with Tl = 0.2 N m",
        checker=_break_away,
    ),
    exercise(
        "01.2",
        "a heavier table",
        "parameter",
        "goal 3",
        "model (3) and the parameter theta = K1/J of (12)",
        "answer_01_2",
        "answer_01_2 = (..., ...)   # (time constant [s], theta = K1/J) with J = 0.2 kg m^2",
        checker=_heavier,
    ),
    exercise(
        "01.3",
        "the friction model (4) on an array",
        "function",
        "goal 2",
        "the smooth friction model (4)",
        "answer_01_3",
        '''
def friction_4(v, alpha, beta):
    """T_f of model (4) at each speed of the array v [rad/s]; alpha, beta: 3 numbers each."""
    return ...   # your code here

answer_01_3 = friction_4
''',
        checker=_friction_4,
    ),
)
