"""The exercises of notebook 03 (robustness) and their practice checks.

See :mod:`servolab.course.bank` for what a practice check may and may not hold.
"""

from __future__ import annotations

from servolab.course.checkers import (
    as_float,
    as_pair,
    call,
    close,
    exercise,
    keyed,
    plausible,
    wrong,
)

#: the salted digests of the keyed answers (:func:`servolab.course.checkers.keyed`)
KEYS = {
    "03.1": "029cf66bffc48049a8f9eca7",
    "03.2": "d8de1f0ae431a1abb340482f",
}

_LOAD = "which entries of Theta involve the load torque, and which J?"

_FORGETTING = "average over the last seconds only, after the jump's transient (t >= 10 s)."


def _load_jump(answer):
    return keyed("03.1", as_pair(answer, "the answer"), KEYS["03.1"], [1e-3, 1e-3], hint=_LOAD)


def _forgetting(answer):
    return keyed("03.2", [answer], KEYS["03.2"], [0.05], hint=_FORGETTING)


def _time_to_floor(answer):
    got = as_float(call(answer, 5.0, 2.0, 3.0, 0.5), "the time")
    if got <= 0:
        return wrong("the time to decay down to the floor should be positive.", "")
    if not close(as_float(call(answer, 5.0, 2.0, 3.0, 5.0), "the time"), 0.0, 0.0, 1e-12):
        return wrong("from theta0 = floor, no time is needed.", "")
    faster = as_float(call(answer, 5.0, 4.0, 3.0, 0.5), "the time")
    if not faster < got:
        return wrong("doubling kappa should shorten the time.", "")
    return plausible("positive, zero at the floor, shorter with twice the kappa.")


#: the exercises of notebook 03, in order
EXERCISES = (
    exercise(
        "03.1",
        "a jump of the load only",
        "predict",
        "goal 1",
        "section V-B's parameter jump, read physically",
        "answer_03_1",
        "answer_03_1 = (..., ...)   # (Tl/J, theta) after a jump of Tl to 0.3 N m",
        checker=_load_jump,
    ),
    exercise(
        "03.2",
        "forgetting and the size of P1",
        "parameter",
        "goal 2",
        "the filters (14) and Remark 4",
        "answer_03_2",
        "answer_03_2 = ...   # mean trace(P1) over t >= 10 s: (l = 5 run) / (l = 1 run)",
        checker=_forgetting,
    ),
    exercise(
        "03.3",
        "the sigma trap, by hand",
        "function",
        "goal 4",
        "(27) as printed, with s = 0",
        "answer_03_3",
        '''
def time_to_floor(theta0, kappa, gamma, floor):
    """Time [s] for (27) as printed, with s = 0, to take theta_hat from theta0 down to floor."""
    return ...   # your code here

answer_03_3 = time_to_floor
''',
        checker=_time_to_floor,
    ),
)
