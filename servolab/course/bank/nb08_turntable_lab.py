"""The exercises of the eight notebooks and their practice checks.

A practice check never holds the answer in clear: a number, a letter, a count or a SymPy
expression is compared with a salted digest of its value (:data:`KEYS`, made by
:func:`servolab.course.checkers.make_key` from the instructor's values, which stay in the
instructor's notebooks and the tests); a function is called on inputs the notebook does not
show and checked for properties that any right answer has (``plausible``), or against
servolab's own implementation of the paper where the exercise is to use it. No check says
whether a number is too large or too small, and the hints name a likely mistake, never the
formula. What is graded is decided by the hidden tests of the instructor's notebooks
(:mod:`servolab.course.grading`).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from servolab.course.checkers import (
    as_float,
    call,
    close,
    keyed,
    plausible,
    right,
    same_arrays,
    wrong,
)
from servolab.course.core import exercise

_RNG_SEED = 20200913  # practice inputs: fixed, so a verdict is reproducible

#: the salted digests of the keyed answers (see :func:`servolab.course.checkers.keyed`)
KEYS = {
    "01.1": "e99fd2a103b2a26603e09e43",
    "01.2": "0c632b8cf5d69702248d7c9f",
    "02.1": "50b98796735b7a72b1cd5263",
    "02.3": "c3ea86d46eb1b3b633ba59c4",
    "03.1": "029cf66bffc48049a8f9eca7",
    "03.2": "d8de1f0ae431a1abb340482f",
    "04.1": "ee5b800a0200e55fba08d7e6",
    "04.3": "479166df6cb2af6334050804",
    "05.3": "4334b3ddb31a349d42a359c1",
    "06.3": "572db6f452301b9379d3e8d4",
    "07.1": "e891f3538d07841444d5b4fc",
    "07.2": "f63cd978a9c7bc586397ac96",
    "07.3": "9b5c1bc1949fcfb30ee6892e",
}

#: the hints of the keyed exercises: the likely mistake, never the value
_BREAK_AWAY = "at the break-away the motor torque just balances every constant torque."
_HEAVIER = "read the 63 % point of a step response long enough to settle; theta is K1/J."
_SPLIT = "both weights multiply the same signal: compare their rates in (21)."
_KAPPA_ZERO = "run the same scenario twice, changing only law= and kappa= (same t_final, gains)."
_LOAD = "which entries of Theta involve the load torque, and which J?"
_FORGETTING = "average over the last seconds only, after the jump's transient (t >= 10 s)."
_PRINTED = "compare how the two constants use lambda_max(Gamma^-1)."
_SWITCH = "only the switching term of (30) jumps: by how much does sgn(s) change?"
_COUNTING = "count every state the filters integrate, and the free directions at rest."
_COMPARISON = "substitute Y = sqrt(W) and solve for the time Y reaches 0."
#: the bound of 08.2 [rad]: the hand-written PD of section 2 tracks exp-2's reference with
#: about 1.5e-2 rad RMS; with the feedforward of the nominal model about 5e-4 rad
FEEDFORWARD_RMS = 3e-3
#: the emulated rig's voltage limit [V]
_U_LIMIT = 10.0


def _rng() -> np.random.Generator:
    return np.random.default_rng(_RNG_SEED)


def _pair(answer: object, what: str) -> tuple[float, float]:
    if not isinstance(answer, tuple | list) or len(answer) != 2:
        raise TypeError(f"{what} should be a pair (a, b)")
    return as_float(answer[0], "the first number"), as_float(answer[1], "the second number")


def _letter(answer: object, letters: str) -> str:
    if not isinstance(answer, str) or answer.strip().lower() not in letters:
        raise TypeError(f"the answer should be one of the letters {list(letters)}")
    return answer.strip().lower()


def _sympy_value(expr, values: dict[str, float]) -> float:
    import sympy as sp

    expr = sp.sympify(expr)
    subs = {s: values[s.name] for s in expr.free_symbols if s.name in values}
    unknown = sorted(s.name for s in expr.free_symbols if s.name not in values)
    if unknown:
        raise ValueError(f"the expression has symbols {unknown}; use {sorted(values)}")
    return float(expr.subs(subs).evalf())


@functools.cache
def _stable_at(k: float) -> bool:
    from servolab import analysis, scenarios

    sc = scenarios.get("sim-a", k1=k, Lambda=k)
    L = analysis.loop_transfer(sc, sample_period=0.01, delay_samples=1)
    return bool(analysis.margins(L)["stable"])


# ---------------------------------------------------------------------- notebook 1


@exercise(
    "01.1",
    "break-away with twice the load",
    "predict",
    "goal 3",
    "model (2)-(3): the plant moves only if K1 u > Tl + Tc",
    "answer_01_1",
    "answer_01_1 = ...   # the break-away voltage [V] with Tl = 0.2 N m",
)
def _break_away(answer):
    return keyed("01.1", [answer], KEYS["01.1"], [0.01], hint=_BREAK_AWAY)


@exercise(
    "01.2",
    "a heavier table",
    "parameter",
    "goal 3",
    "model (3) and the parameter theta = K1/J of (12)",
    "answer_01_2",
    "answer_01_2 = (..., ...)   # (time constant [s], theta = K1/J) with J = 0.2 kg m^2",
)
def _heavier(answer):
    return keyed("01.2", _pair(answer, "the answer"), KEYS["01.2"], [0.03, 0.01], hint=_HEAVIER)


@exercise(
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
)
def _friction_4(answer):
    rng = _rng()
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


# ---------------------------------------------------------------------- notebook 2


@exercise(
    "02.1",
    "the split follows Gamma",
    "predict",
    "goal 4",
    "regressor (12) of section V (-x2 twice), Fig. 1(b)-(c)",
    "answer_02_1",
    "answer_02_1 = ...   # K2/J estimate divided by a3/J estimate, Gamma = (10, 5, 5, 5, 10, 5)",
)
def _split(answer):
    return keyed("02.1", [answer], KEYS["02.1"], [1e-3], hint=_SPLIT)


@exercise(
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
)
def _sigma_rate(answer):
    rng = _rng()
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


@exercise(
    "02.3",
    "kappa = 0",
    "predict",
    "goal 2",
    "laws (21) and (25): the leakage is the only difference",
    "answer_02_3",
    "answer_02_3 = ...   # max |theta_hat(proposed, kappa=0) - theta_hat(gradient)| over sim-a",
)
def _kappa_zero(answer):
    x = as_float(answer, "the difference")
    if x < 0:
        return wrong("a maximum of absolute values is never negative.", "np.max(np.abs(...)).")
    return keyed("02.3", [x], KEYS["02.3"], [1e-3], atol=1e-9, hint=_KAPPA_ZERO)


# ---------------------------------------------------------------------- notebook 3


@exercise(
    "03.1",
    "a jump of the load only",
    "predict",
    "goal 1",
    "section V-B's parameter jump, read physically",
    "answer_03_1",
    "answer_03_1 = (..., ...)   # (Tl/J, theta) after a jump of Tl to 0.3 N m",
)
def _load_jump(answer):
    return keyed("03.1", _pair(answer, "the answer"), KEYS["03.1"], [1e-3, 1e-3], hint=_LOAD)


@exercise(
    "03.2",
    "forgetting and the size of P1",
    "parameter",
    "goal 2",
    "the filters (14) and Remark 4",
    "answer_03_2",
    "answer_03_2 = ...   # mean trace(P1) over t >= 10 s: (l = 5 run) / (l = 1 run)",
)
def _forgetting(answer):
    return keyed("03.2", [answer], KEYS["03.2"], [0.05], hint=_FORGETTING)


@exercise(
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
)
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


# ---------------------------------------------------------------------- notebook 4


@exercise(
    "04.1",
    "printed against corrected (36)",
    "predict",
    "goal 3",
    "Theorem 2, the constant of (36)",
    "answer_04_1",
    "answer_04_1 = ...   # printed mu_1 / corrected mu_1 for the paper's Gamma (sigma branch)",
)
def _printed_factor(answer):
    return keyed("04.1", [answer], KEYS["04.1"], [1e-3], hint=_PRINTED)


@exercise(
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
)
def _settling_bound(answer):
    g = np.array([10.0, 20.0, 5.0, 25.0, 10.0])
    t1 = as_float(call(answer, 0.01, 5e-4, 10.0, 1.0, g.copy(), 0.3), "the bound")
    if t1 < 0.3:
        return wrong("the bound ends before it starts: it counts from t0.", "")
    t4 = as_float(call(answer, 0.04, 5e-4, 10.0, 1.0, g.copy(), 0.3), "the bound")
    if not close(t4 - 0.3, 2 * (t1 - 0.3), 1e-6):
        return wrong("the time after t0 should grow as sqrt(V0).", "how does sqrt(V) fall?")
    return plausible("it counts from t0 and grows as sqrt(V0).")


@exercise(
    "04.3",
    "the size of a switch of (30)",
    "predict",
    "goal 2",
    "control (30), Remark 5",
    "answer_04_3",
    "answer_04_3 = ...   # jump of u [V] when s changes sign, k2 = 0.5, theta_hat near theta",
)
def _switch(answer):
    return keyed("04.3", [answer], KEYS["04.3"], [0.05], hint=_SWITCH)


# ---------------------------------------------------------------------- notebook 5


@exercise(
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
)
def _weakest(answer):
    rng = _rng()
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


@exercise(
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
)
def _split_fn(answer):
    got = call(answer, 3.0, 10.0, 5.0, 1.0, 0.5)
    x, y = _pair(tuple(np.asarray(got, dtype=float).ravel()), "the split")
    if not close(x + y, 3.0, 1e-6, 1e-9):
        return wrong("the two estimates do not add up to the sum.", "their sum is `total`.")
    return plausible("the two estimates add up to the sum.")


@exercise(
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
)
def _short_memory(answer):
    letter = _letter(answer, "abc")
    return keyed("05.3", [letter], KEYS["05.3"], [0], hint="compare the two averages of pe_margin.")


# ---------------------------------------------------------------------- notebook 6


@exercise(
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
)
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


@exercise(
    "06.2",
    "the largest gains a 100 Hz controller survives",
    "parameter",
    "goal 4",
    "section V's gains against section VI's sampling (T = 10 ms, one sample of delay)",
    "answer_06_2",
    "answer_06_2 = ...   # the largest k1 = Lambda for which the sampled, delayed loop is stable",
)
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


@exercise(
    "06.3",
    "counting eigenvalues",
    "predict",
    "goal 2",
    "the filters (14): P1 and Q1 forget at the rate l; the equilibrium manifold",
    "answer_06_3",
    "answer_06_3 = (..., ...)   # (eigenvalues at -l, eigenvalues at 0) of the 57-state loop",
)
def _counting(answer):
    n_l, n_0 = _pair(answer, "the answer")
    return keyed("06.3", [n_l, n_0], KEYS["06.3"], [0, 0], hint=_COUNTING)


# ---------------------------------------------------------------------- notebook 7


@exercise(
    "07.1",
    "the settling time of the comparison ODE",
    "proof",
    "goal 3",
    "Theorem 2: the comparison ODE dW/dt = -mu sqrt(W)",
    "answer_07_1",
    "answer_07_1 = ...   # a SymPy expression in the symbols W0 and mu",
)
def _comparison(answer):
    import sympy as sp

    if not isinstance(answer, sp.Basic):
        raise TypeError("the answer should be a SymPy expression")
    values = [_sympy_value(answer, {"W0": W0, "mu": mu}) for W0, mu in ((0.37, 2.9), (4.1, 0.013))]
    return keyed("07.1", values, KEYS["07.1"], [1e-9, 1e-9], hint=_COMPARISON)


@exercise(
    "07.2",
    "the sign misprint of (11)",
    "proof",
    "goal 1",
    "(11), second line: the factor of W2~ in ds/dt",
    "answer_07_2",
    "answer_07_2 = ...   # the SymPy factor of W2t in `expanded` (section 1)",
)
def _misprint(answer):
    import sympy as sp

    if not isinstance(answer, sp.Basic):
        raise TypeError("the answer should be a SymPy expression")
    return keyed(
        "07.2",
        [str(sp.simplify(answer))],
        KEYS["07.2"],
        [0],
        hint="derive it from `expanded` (section 1), do not copy it from the paper.",
    )


@exercise(
    "07.3",
    "a mutation of the friction model",
    "parameter",
    "goal 2",
    "(9): ds/dt after the approximations (7)-(8)",
    "answer_07_3",
    "answer_07_3 = ...   # the status check_eq9 gives with the friction model's sign flipped",
)
def _mutation(answer):
    if not isinstance(answer, str):
        raise TypeError("the answer should be a status, e.g. 'verified'")
    return keyed(
        "07.3", [answer], KEYS["07.3"], [0], hint="run check_eq9 on the mutant; read the row."
    )


# ---------------------------------------------------------------------- notebook 8


@exercise(
    "08.1",
    "the speed resolution of a backward difference",
    "function",
    "goal 1",
    "section VI: the speed is estimated from a quantised position at 100 Hz",
    "answer_08_1",
    '''
def speed_resolution(rad_per_count, period):
    """The smallest non-zero |speed| [rad/s] a backward difference of encoder counts shows."""
    return ...   # your code here

answer_08_1 = speed_resolution
''',
)
def _resolution(answer):
    base = as_float(call(answer, 2 * math.pi / 4096, 0.01), "the resolution")
    if base <= 0:
        return wrong("a resolution is a positive speed.", "")
    finer = as_float(call(answer, math.pi / 4096, 0.01), "the resolution")
    if not finer < base:
        return wrong(
            "a finer encoder (more counts a turn) should resolve a finer step of speed.", ""
        )
    return plausible("positive, and finer with a finer encoder.")


@exercise(
    "08.2",
    "your own controller on the rig",
    "rig",
    "goal 2",
    "section VI: model-based feedforward against the PID of Fig. 4-6",
    "answer_08_2",
    '''
def my_controller(t, q, qdot, xd, xd_dot, xd_ddot):
    """The voltage [V] for one sample: position q, speed qdot, reference and its derivatives."""
    return ...   # your code here

answer_08_2 = my_controller
''',
)
def _own_controller(answer):
    from servolab import hardware
    from servolab.course.lab import track

    call(answer, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # NotYet before a rig is opened
    amplitude = 0.6
    with hardware.setup(connected=False, speedup=math.inf) as rig:
        run = track(answer, rig, amplitude=amplitude, omega=0.4 * math.pi, duration=6.0)
    rms = run.rms_error(last=3.0)
    if rms <= FEEDFORWARD_RMS:
        return right(f"RMS error {rms:.1e} rad on a reference you did not try.")
    if rms > 0.5 * amplitude or np.max(np.abs(run.u)) >= 0.999 * _U_LIMIT:
        return wrong(
            f"on a reference you did not try the loop does not track (RMS error {rms:.1e} rad,"
            f" the voltage up to {np.max(np.abs(run.u)):.1f} V).",
            "check the sign of the feedback: u must push q towards xd.",
        )
    return wrong(
        f"on a reference you did not try the RMS error is {rms:.1e} rad.",
        "feedback alone needs an error to make the torque the motion needs: what could supply"
        " it ahead of time?",
    )


@exercise(
    "08.3",
    "forgetting on the rig",
    "parameter",
    "goal 4",
    "Fig. 4(c) and Lemma 2: section VI forgets with l = 10",
    "answer_08_3",
    """
# On the rig, exp-1 with the proposed law and l = 1 instead of 10 tracks
#   (a) clearly better (RMS error below 0.8 x)  (b) about as well (0.8 x to 1.25 x)
#   (c) clearly worse (above 1.25 x)
answer_08_3 = (..., ...)   # (the RMS ratio you measured, "a", "b" or "c")
""",
)
def _rig_forgetting(answer):
    if not isinstance(answer, tuple | list) or len(answer) != 2:
        raise TypeError("the answer should be a pair (your measured ratio, a letter)")
    ratio = as_float(answer[0], "the ratio")
    letter = _letter(answer[1], "abc")
    if ratio <= 0:
        return wrong("a ratio of two RMS errors is positive.", "")
    band = "a" if ratio < 0.8 else ("b" if ratio <= 1.25 else "c")
    if letter != band:
        return wrong(f"({letter}) is not what your measured ratio {ratio:.2f} says.", "")
    return right("the letter says what your rig measured.")
