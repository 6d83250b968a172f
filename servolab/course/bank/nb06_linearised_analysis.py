"""The exercises of notebook 06 (the linearised analysis) and their practice checks.

See :mod:`servolab.course.bank` for what a practice check may and may not hold.
"""

from __future__ import annotations

import functools

import numpy as np

from servolab.course.checkers import (
    as_float,
    as_pair,
    call,
    exercise,
    keyed,
    right,
    wrong,
)

#: the salted digests of the keyed answers (:func:`servolab.course.checkers.keyed`)
KEYS = {
    "06.3": "572db6f452301b9379d3e8d4",
}

_COUNTING = "count every state the filters integrate, and the free directions at rest."


@functools.cache
def _stable_at(k: float) -> bool:
    from servolab import analysis, scenarios

    sc = scenarios.get("sim-a", k1=k, Lambda=k)
    L = analysis.loop_transfer(sc, sample_period=0.01, delay_samples=1)
    return bool(analysis.margins(L)["stable"])


def _frozen_loop(answer):
    import control as ct

    from servolab import analysis, scenarios

    w = np.array([0.07, 0.9, 13.0, 170.0, 2300.0])  # frequencies [rad/s] never shown
    for kw in ({"k1": 20.0, "Lambda": 7.0}, {"J": 0.3, "k1": 5.0}, {"Lambda": 3.0, "B": 0.2}):
        sc = scenarios.get("sim-a", **kw)
        L = call(answer, sc)
        if not isinstance(L, ct.TransferFunction) or L.isdtime(strict=True):
            return wrong(
                "it did not return a continuous-time control.TransferFunction.",
                "ct.tf(numerator, denominator).",
            )
        want = np.asarray(analysis.loop_transfer(sc)(1j * w)).ravel()
        got = np.asarray(L(1j * w)).ravel()
        if not np.allclose(got, want, rtol=1e-6):
            if np.allclose(got, -want, rtol=1e-6):
                return wrong(
                    "the sign is off.", "python-control's margins assume negative feedback."
                )
            return wrong(
                f"L differs for a scenario you did not try ({kw}).",
                "take every constant from sc: none is fixed.",
            )
    return right()


def _largest_gain(answer):
    k = as_float(answer, "the gain")
    if k <= 0:
        return wrong("the gain must be positive.", "k1 = Lambda > 0.")
    # 3 %: the margin of the bisection a student runs; the loop is checked on both sides.
    # No direction: a wrong gain is told only that it is not the boundary.
    if _stable_at(0.97 * k) and not _stable_at(1.03 * k):
        return right()
    return wrong(
        "the sampled, delayed loop does not change from stable to unstable within 3 % of"
        " your gain.",
        "bisect on analysis.margins(...)['stable'] with the sampled, delayed loop.",
    )


def _counting(answer):
    n_l, n_0 = as_pair(answer, "the answer")
    return keyed("06.3", [n_l, n_0], KEYS["06.3"], [0, 0], hint=_COUNTING)


#: the exercises of notebook 06, in order
EXERCISES = (
    exercise(
        "06.1",
        "the frozen loop as a python-control block",
        "block",
        "goal 4",
        "control (10) with Theta_hat = Theta, as a python-control block",
        "answer_06_1",
        '''
def frozen_loop(sc):
    """L(s) of the frozen-estimate loop of scenario sc, a control.TransferFunction."""
    return ...   # your code here

answer_06_1 = frozen_loop
''',
        checker=_frozen_loop,
    ),
    exercise(
        "06.2",
        "the largest gains a 100 Hz controller survives",
        "parameter",
        "goal 4",
        "section V's gains against section VI's sampling (T = 10 ms, one sample of delay)",
        "answer_06_2",
        "answer_06_2 = ...   # the largest k1 = Lambda for which the sampled, delayed loop "
        "is stable",
        checker=_largest_gain,
    ),
    exercise(
        "06.3",
        "counting eigenvalues",
        "predict",
        "goal 2",
        "the filters (14): P1 and Q1 forget at the rate l; the equilibrium manifold",
        "answer_06_3",
        "answer_06_3 = (..., ...)   # (eigenvalues at -l, eigenvalues at 0) of the 57-state loop",
        checker=_counting,
    ),
)
