"""The exercises of the eight notebooks and their checkers.

Each checker compares the answer with what servolab (or the physics of the exercise) says,
with a tolerance that comes from the physics; a function answer is called on inputs that the
notebook does not show. The hints name the likely mistake, never the expected value.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from servolab.course.core import (
    as_float,
    call,
    choice,
    close,
    exercise,
    number,
    right,
    same_arrays,
    wrong,
)

_RNG_SEED = 20200913  # hidden inputs: fixed, so a verdict is reproducible


def _rng() -> np.random.Generator:
    return np.random.default_rng(_RNG_SEED)


def _pair(answer: object, what: str) -> tuple[float, float]:
    if not isinstance(answer, tuple | list) or len(answer) != 2:
        raise TypeError(f"{what} should be a pair (a, b)")
    return as_float(answer[0], "the first number"), as_float(answer[1], "the second number")


def _sim_a():
    from servolab import scenarios

    return scenarios.get("sim-a")


# ------------------------------------------------------------------------------ notebook 1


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
    sc = _sim_a()
    k1 = sc.KT / sc.Ra
    return number(
        answer,
        (2 * sc.Tl + sc.Tc) / k1,
        rtol=0.01,
        what="the break-away voltage",
        traps=[
            ((sc.Tl + sc.Tc) / k1, "that is the break-away for the original load."),
            (2 * sc.Tl / k1, "the Coulomb friction Tc has to be overcome as well."),
        ],
        hint="at the break-away the motor torque K1 u just balances the load and Coulomb friction.",
    )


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
    sc = _sim_a()
    tau, theta = _pair(answer, "the answer")
    k1, k2, J = sc.KT / sc.Ra, sc.KT * sc.KE / sc.Ra, 0.2
    tau_new, tau_old = J / (k2 + sc.B), sc.J / (k2 + sc.B)
    # 3 %: the 63 % point read on a grid from a response that has not fully settled
    if not close(tau, tau_new, 0.03):
        if close(tau, tau_old, 0.03):
            return wrong("the time constant is the one of J = 0.1.", "J/(K2 + B) grows with J.")
        return wrong(
            "the time constant is off.",
            "read the 63 % point of a step response long enough to settle (4 s).",
        )
    if not close(theta, k1 / J, 0.01):
        if close(theta, k1 / sc.J, 0.01):
            return wrong("theta is the one of J = 0.1.", "theta = K1/J: J is in the denominator.")
        return wrong("theta is off.", "theta = K1/J with K1 = KT/Ra.")
    return right()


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
    ...   # your code here

answer_01_3 = friction_4
''',
)
def _friction_4(answer):
    from servolab.kernels import friction

    rng = _rng()
    for _ in range(3):
        v = rng.uniform(-0.5, 0.5, 50)
        alpha = rng.uniform(0.01, 0.3, 3)
        beta = (rng.uniform(20, 200), rng.uniform(0.5, 3), rng.uniform(300, 3000))
        got = call(answer, v, tuple(alpha), beta)
        want = [friction.smooth_friction(x, *alpha, *beta) for x in v]
        if np.shape(got) != np.shape(want):
            return wrong(
                f"it returned shape {np.shape(got)} for {len(v)} speeds.",
                "return one torque per speed: numpy's tanh works on whole arrays.",
            )
        if not same_arrays(got, want, rtol=1e-9, atol=1e-12):
            return wrong(
                "its torques differ from (4) at speeds you did not try.",
                "(4) is a1 (tanh b1 v - tanh b2 v) + a2 tanh b3 v + a3 v.",
            )
    return right()


# ------------------------------------------------------------------------------ notebook 2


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
    return number(
        answer,
        10.0 / 10.0,
        rtol=1e-3,
        what="the ratio",
        traps=[(25.0 / 10.0, "that is the ratio for the paper's Gamma (25 : 10).")],
        hint="both weights multiply the same signal -x2: compare their rates in (21).",
    )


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
    ...   # your code here

answer_02_2 = sigma_rate
''',
)
def _sigma_rate(answer):
    from servolab.kernels import laws

    rng = _rng()
    for p in (6, 5, 6):
        th, psi, target = rng.normal(size=p), rng.normal(size=p), rng.normal(size=p)
        gamma, s, kappa = rng.uniform(1, 30, p), rng.normal(), rng.uniform(0.5, 20)
        got = call(answer, th.copy(), psi.copy(), s, gamma.copy(), kappa, target.copy())
        want = np.empty(p)
        laws.sigma_law(np.diag(gamma), psi, s, kappa, th, target, want)
        if same_arrays(got, want, 1e-9, 1e-12):
            continue
        if same_arrays(got, gamma * (psi * s + kappa * (th - target)), 1e-9, 1e-12):
            return wrong(
                "the leak pushes the wrong way.", "the leak pulls theta_hat back to target."
            )
        if same_arrays(got, psi * s - kappa * (th - target), 1e-9, 1e-12):
            return wrong("the gain is missing.", "every term of (27) is multiplied by Gamma.")
        if same_arrays(got, gamma * (psi * s - kappa * th), 1e-9, 1e-12):
            return wrong(
                "it leaks towards zero.", "leak towards `target` (zero is the printed case)."
            )
        return wrong(
            "its rates differ from (27) on inputs you did not try.",
            "(27): Gamma (Psi s - kappa (theta_hat - target)), elementwise for a diagonal Gamma.",
        )
    return right()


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
    if x <= 1e-9:
        return right()
    return wrong(
        "the two runs differ.",
        "run the same scenario twice, changing only law= and kappa= (same t_final, gains).",
    )


# ------------------------------------------------------------------------------ notebook 3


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
    from servolab import scenarios

    after = scenarios.get("sim-b", jump=(("Tl", 0.3),)).true_theta(after_jump=True)
    tl_j, theta = _pair(answer, "the answer")
    if not close(tl_j, after[1], 1e-3):
        if close(tl_j, 0.3, 1e-3):
            return wrong("Tl/J is off.", "the regressor learns Tl divided by J.")
        if close(tl_j, 1.5, 1e-3):
            return wrong("Tl/J is off.", "that is the paper's jump, which also changes J.")
        return wrong("Tl/J is off.", "only Tl changes; J stays 0.1 kg m^2.")
    if not close(theta, after[-1], 1e-3):
        return wrong("theta is off.", "theta = KT/(Ra J): does a load torque change it?")
    return right()


@exercise(
    "03.2",
    "forgetting and the size of P1",
    "parameter",
    "goal 2",
    "the filters (14) and Remark 4 (the DC gain of P1 is 1/l)",
    "answer_03_2",
    "answer_03_2 = ...   # mean trace(P1) over t >= 10 s: (l = 5 run) / (l = 1 run)",
)
def _forgetting(answer):
    # Remark 4: P1 is Psi_f Psi_f^T through 1/(s + l); for a periodic excitation its mean is
    # mean(Psi_f Psi_f^T) / l. 5 %: the two runs' estimates, hence u in Psi, differ a little.
    return number(
        answer,
        1.0 / 5.0,
        rtol=0.05,
        what="the ratio",
        traps=[(5.0, "you divided the l = 1 run by the l = 5 run.")],
        hint="average over the last seconds only, after the jump's transient (t >= 10 s).",
    )


@exercise(
    "03.3",
    "the sigma trap, by hand",
    "function",
    "goal 4",
    "(27) as printed with s = 0: theta_hat = exp(-kappa Gamma t) theta_hat(0)",
    "answer_03_3",
    '''
def time_to_floor(theta0, kappa, gamma, floor):
    """Time [s] for (27) as printed, with s = 0, to take theta_hat from theta0 down to floor."""
    ...   # your code here

answer_03_3 = time_to_floor
''',
)
def _time_to_floor(answer):
    rng = _rng()
    for _ in range(4):
        th0, kappa, gamma = rng.uniform(1, 20), rng.uniform(0.5, 30), rng.uniform(1, 30)
        floor = th0 * rng.uniform(0.001, 0.5)
        got = as_float(call(answer, th0, kappa, gamma, floor), "the time")
        want = math.log(th0 / floor) / (kappa * gamma)
        if close(got, want, 1e-6):
            continue
        if close(got, math.log(th0 / floor) / kappa, 1e-6):
            return wrong("the rate is off.", "the exponent of (27) with s = 0 is kappa Gamma t.")
        if close(got, math.log10(th0 / floor) / (kappa * gamma), 1e-6):
            return wrong("the logarithm is off.", "the exponential needs the natural logarithm.")
        return wrong(
            "the time differs on inputs you did not try.",
            "solve floor = theta0 exp(-kappa gamma t) for t.",
        )
    return right()


# ------------------------------------------------------------------------------ notebook 4


@exercise(
    "04.1",
    "printed against corrected (36)",
    "predict",
    "goal 3",
    "Theorem 2, the constant of (36): sqrt of lambda_max(Gamma^-1)",
    "answer_04_1",
    "answer_04_1 = ...   # printed mu_1 / corrected mu_1 for the paper's Gamma (sigma branch)",
)
def _printed_factor(answer):
    g_inv = float(np.linalg.eigvalsh(np.linalg.inv(_sim_a().gamma_matrix)).max())
    printed, corrected = 1.0 / g_inv, 1.0 / math.sqrt(g_inv)
    return number(
        answer,
        printed / corrected,
        rtol=1e-3,
        what="the factor",
        traps=[
            (corrected / printed, "that is corrected / printed: the printed one is larger."),
            (1.0 / g_inv**2, "one of the two constants has a square root, not a square."),
        ],
        hint="the printed constant divides by lambda_max(Gamma^-1), the corrected one by its root.",
    )


@exercise(
    "04.2",
    "the settling-time bound of Theorem 2",
    "function",
    "goal 3",
    "Theorem 2: T = t0 + 2 sqrt(V(t0)) / mu_1, mu_1 corrected",
    "answer_04_2",
    '''
def settling_bound(V0, sigma1, kappa, k2, gamma_diag, t0=0.0):
    """Theorem 2's bound T [s] with the corrected mu_1; gamma_diag: the diagonal of Gamma."""
    ...   # your code here

answer_04_2 = settling_bound
''',
)
def _settling_bound(answer):
    rng = _rng()
    for case in range(4):
        V0, sigma1, kappa = rng.uniform(1e-3, 0.1), rng.uniform(1e-4, 1e-3), rng.uniform(1, 20)
        k2, g, t0 = rng.uniform(0.1, 2), rng.uniform(1, 30, 5), rng.uniform(0, 1)
        if case == 0:
            sigma1 = 50.0  # the k2 branch is the smaller rate (the sigma1 branch otherwise)
        g_inv = 1.0 / g.min()
        rate_sigma = math.sqrt(2) * sigma1 * kappa / math.sqrt(g_inv)
        mu = min(math.sqrt(2) * k2, rate_sigma)
        got = as_float(call(answer, V0, sigma1, kappa, k2, g.copy(), t0), "the bound")
        if close(got, t0 + 2 * math.sqrt(V0) / mu, 1e-6):
            continue
        printed = min(math.sqrt(2) * k2, math.sqrt(2) * sigma1 * kappa / g_inv)
        if close(got, t0 + 2 * math.sqrt(V0) / printed, 1e-6):
            return wrong(
                "that is the printed constant of (36).",
                "the corrected mu_1 divides by sqrt(lambda_max(Gamma^-1)).",
            )
        if case == 0 and close(got, t0 + 2 * math.sqrt(V0) / rate_sigma, 1e-6):
            return wrong(
                "with a large sigma1 the bound is off.", "mu_1 is the smaller of two rates."
            )
        if close(got, 2 * math.sqrt(V0) / mu, 1e-6):
            return wrong("the start time is missing.", "the bound counts from t0.")
        return wrong(
            "the bound differs on inputs you did not try.",
            "mu_1 = min(sqrt2 k2, sqrt2 sigma1 kappa / sqrt(lambda_max(Gamma^-1))).",
        )
    return right()


@exercise(
    "04.3",
    "the size of a switch of (30)",
    "predict",
    "goal 2",
    "control (30): the term -k2 sgn(s) / theta_hat, Remark 5",
    "answer_04_3",
    "answer_04_3 = ...   # jump of u [V] when s changes sign, k2 = 0.5, theta_hat near theta",
)
def _switch(answer):
    sc = _sim_a()
    theta = sc.true_theta()[-1]
    # 5 %: theta_hat is within about 1 % of theta after 0.5 s, and the smooth part of (30)
    # moves u a little within one step
    return number(
        answer,
        2 * 0.5 / theta,
        rtol=0.05,
        what="the jump",
        traps=[
            (0.5 / theta, "sgn(s) goes from -1 to +1: the term changes by twice k2."),
            (2 * 0.5, "the term is divided by theta_hat in (30)."),
            (2 * 1.0 / theta, "that is the jump for the paper's k2 = 1."),
        ],
        hint="only the switching term of (30) jumps: -k2 sgn(s) / theta_hat.",
    )


# ------------------------------------------------------------------------------ notebook 5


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
    ...   # your code here

answer_05_1 = weakest_direction
''',
)
def _weakest(answer):
    rng = _rng()
    for n in (6, 5, 4):
        Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
        ev = np.sort(rng.uniform(0.1, 10, n))
        ev[0] = 1e-9
        perm = rng.permutation(n)
        Q = Q[:, perm]  # the weak direction is not the first column
        P = (Q * ev[np.argsort(perm)]) @ Q.T
        P = 0.5 * (P + P.T)
        weak = Q[:, int(np.argmin(ev[np.argsort(perm)]))]
        got = np.asarray(call(answer, P.copy()), dtype=float).ravel()
        if got.shape != (n,):
            return wrong(
                f"it returned shape {got.shape} for a {n} x {n} matrix.",
                "return one vector (a column of the eigenvector matrix).",
            )
        if not close(float(np.linalg.norm(got)), 1.0, 1e-6):
            return wrong("the vector is not of unit length.", "normalise it.")
        if abs(float(got @ weak)) >= 1 - 1e-6:
            continue
        strong = Q[:, int(np.argmax(ev[np.argsort(perm)]))]
        if abs(float(got @ strong)) >= 1 - 1e-6:
            return wrong("that is the best-excited direction.", "numpy's eigh sorts ascending.")
        return wrong(
            "it is not the weakest direction of matrices you did not try.",
            "the eigenvector of the smallest eigenvalue (np.linalg.eigh).",
        )
    return right()


@exercise(
    "05.2",
    "how the sum is split",
    "function",
    "goal 2",
    "(29) with P1 singular: theta~_1/Gamma_11 - theta~_5/Gamma_55 is conserved",
    "answer_05_2",
    '''
def split(total, gamma11, gamma55, theta1_0, theta5_0):
    """The final (K2/J, a3/J) estimates whose sum is total, from Gamma and Theta_hat(0)."""
    ...   # your code here

answer_05_2 = split
''',
)
def _split_fn(answer):
    rng = _rng()
    for _ in range(4):
        total, g11, g55 = rng.uniform(1, 5), rng.uniform(1, 30), rng.uniform(1, 30)
        a0, b0 = rng.uniform(-2, 4), rng.uniform(-2, 4)
        c = a0 / g11 - b0 / g55  # the conserved combination
        b = (total - g11 * c) / (1 + g11 / g55)
        got = call(answer, total, g11, g55, a0, b0)
        x, y = _pair(tuple(np.asarray(got, dtype=float).ravel()), "the split")
        if close(x, total - b, 1e-6, 1e-9) and close(y, b, 1e-6, 1e-9):
            continue
        if not close(x + y, total, 1e-6, 1e-9):
            return wrong("the two estimates do not add up to the sum.", "their sum is `total`.")
        if close(x / y if y else math.inf, g11 / g55, 1e-6):
            return wrong(
                "that split ignores Theta_hat(0).",
                "the ratio of the gains holds only from Theta_hat(0) = 0.",
            )
        return wrong(
            "the split differs on inputs you did not try.",
            "the rates of the two estimates are in the ratio Gamma_11 : Gamma_55.",
        )
    return right()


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
    return choice(
        answer,
        "b",
        {
            "a": "a shorter memory integrates less data: P1 shrinks (Remark 4).",
            "b": "",
            "c": "measure it: compare the two averages of pe_margin.",
        },
    )


# ------------------------------------------------------------------------------ notebook 6


@exercise(
    "06.1",
    "the frozen loop as a python-control block",
    "block",
    "goal 4",
    "control (10) with Theta_hat = Theta: L(s) = [k1 Lambda + (k1 + Lambda - a) s] / (s (s + a))",
    "answer_06_1",
    '''
def frozen_loop(sc):
    """L(s) of the frozen-estimate loop of scenario sc, a control.TransferFunction."""
    ...   # your code here

answer_06_1 = frozen_loop
''',
)
def _frozen_loop(answer):
    import control as ct

    from servolab import scenarios

    w = np.array([0.07, 0.9, 13.0, 170.0, 2300.0])  # frequencies [rad/s] never shown
    for kw in ({"k1": 20.0, "Lambda": 7.0}, {"J": 0.3, "k1": 5.0}, {"Lambda": 3.0, "B": 0.2}):
        sc = scenarios.get("sim-a", **kw)
        L = call(answer, sc)
        if not isinstance(L, ct.TransferFunction) or L.isdtime(strict=True):
            return wrong(
                "it did not return a continuous-time control.TransferFunction.",
                "ct.tf(numerator, denominator).",
            )
        a = (sc.KT * sc.KE / sc.Ra + sc.B) / sc.J
        want = (sc.k1 * sc.Lambda + (sc.k1 + sc.Lambda - a) * 1j * w) / (1j * w * (1j * w + a))
        got = np.asarray(L(1j * w)).ravel()
        if not np.allclose(got, want, rtol=1e-6):
            if np.allclose(got, -want, rtol=1e-6):
                return wrong(
                    "the sign is off.", "python-control's margins assume negative feedback."
                )
            return wrong(
                f"L differs for a scenario you did not try ({kw}).",
                "a = (K2 + B) / J with K2 = KT KE / Ra; the gains come from sc.",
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
    # 3 %: the margin of the bisection a student runs; the loop is checked on both sides
    if not _stable_at(0.97 * k):
        return wrong(
            "the loop is already unstable a little below your gain.",
            "bisect on analysis.margins(...)['stable'].",
        )
    if _stable_at(1.03 * k):
        return wrong(
            "the loop is still stable a little above your gain.",
            "search higher: the boundary is where 'stable' turns False.",
        )
    return right()


@functools.cache
def _stable_at(k: float) -> bool:
    from servolab import analysis, scenarios

    sc = scenarios.get("sim-a", k1=k, Lambda=k)
    L = analysis.loop_transfer(sc, sample_period=0.01, delay_samples=1)
    return bool(analysis.margins(L)["stable"])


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
    from servolab import analysis

    pred = analysis.predicted_spectrum(_sim_a())
    n_l, n_0 = _pair(answer, "the answer")
    if n_l != pred["P1/Q1"].size:
        if n_l == 36:
            return wrong("eigenvalues at -l: P1 is not all of it.", "Q1 forgets at the rate l too.")
        if n_l == 21 + 6:
            return wrong(
                "eigenvalues at -l: count P1's entries as states.",
                "the loop integrates all p^2 entries of P1, symmetric or not.",
            )
        return wrong("the count at -l is off.", "P1 is p x p and Q1 has p entries, p = 6.")
    if n_0 != pred["null"].size:
        return wrong(
            "the count at 0 is off.",
            "P1 has rank one at rest: how many directions of Theta_hat are free?",
        )
    return right()


# ------------------------------------------------------------------------------ notebook 7


def _sympy_value(expr, values: dict[str, float]) -> float:
    import sympy as sp

    expr = sp.sympify(expr)
    subs = {s: values[s.name] for s in expr.free_symbols if s.name in values}
    unknown = sorted(s.name for s in expr.free_symbols if s.name not in values)
    if unknown:
        raise ValueError(f"the expression has symbols {unknown}; use {sorted(values)}")
    return float(expr.subs(subs).evalf())


@exercise(
    "07.1",
    "the settling time of the comparison ODE",
    "proof",
    "goal 3",
    "Theorem 2: dW/dt = -mu sqrt(W) reaches 0 at T = ...",
    "answer_07_1",
    "answer_07_1 = ...   # a SymPy expression in the symbols W0 and mu",
)
def _comparison(answer):
    import sympy as sp

    if not isinstance(answer, sp.Basic):
        raise TypeError("the answer should be a SymPy expression")
    for W0, mu in ((0.37, 2.9), (4.1, 0.013), (1e-3, 0.5)):
        got = _sympy_value(answer, {"W0": W0, "mu": mu})
        want = 2 * math.sqrt(W0) / mu
        if close(got, want, 1e-9):
            continue
        if close(got, math.sqrt(W0) / mu, 1e-9):
            return wrong("T is half what it should be.", "d sqrt(W)/dt = -mu/2.")
        if close(got, 2 * W0 / mu, 1e-9):
            return wrong("T depends on W0 the wrong way.", "substitute Y = sqrt(W) first.")
        return wrong("T is off.", "with Y = sqrt(W): dY/dt = -mu/2, solve Y(T) = 0.")
    return right()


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

    from derivations import error_dynamics

    if not isinstance(answer, sp.Basic):
        raise TypeError("the answer should be a SymPy expression")
    phi2 = error_dynamics.default_defs(L=1, m=1).phi2[0]
    if sp.simplify(answer + phi2) == 0:
        return right()
    if sp.simplify(answer - phi2) == 0:
        return wrong("that is the sign printed in (11).", "derive it: expanded.coeff(W2t).")
    return wrong("that is not the factor of W2~.", "expanded.coeff(W2t), with W2t = fn('W2t_0').")


@functools.cache
def _mutant_status() -> str:
    from derivations import error_dynamics

    d = error_dynamics.default_defs(L=1, m=1)
    rows = error_dynamics.check_eq9(error_dynamics.mutate(d, friction=-d.friction))
    return rows[0].status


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
    status = answer.strip().lower()
    if status == _mutant_status():
        return right()
    if status == "verified":
        return wrong(
            "a check that still says verified after a mutation would prove nothing.",
            "run check_eq9 on the mutant.",
        )
    return wrong(f"check_eq9 does not say {status!r} for this mutant.", "run it and read the row.")


# ------------------------------------------------------------------------------ notebook 8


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
    ...   # your code here

answer_08_1 = speed_resolution
''',
)
def _resolution(answer):
    for rpc, period in ((2 * math.pi / 4096, 0.001), (1e-5, 0.02), (2 * math.pi / 1e4, 0.005)):
        got = as_float(call(answer, rpc, period), "the resolution")
        if close(got, rpc / period, 1e-9):
            continue
        if close(got, rpc * period, 1e-9):
            return wrong("the units are off.", "one count in one period: divide.")
        return wrong(
            "the resolution differs on a rig you did not try.",
            "the smallest step of q is one count.",
        )
    return right()


#: the bound of 08.2 [rad]: the hand-written PD of section 2 tracks exp-2's reference with
#: about 1.5e-2 rad RMS; with the feedforward of the nominal model about 5e-4 rad
FEEDFORWARD_RMS = 3e-3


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
    ...   # your code here

answer_08_2 = my_controller
''',
)
def _own_controller(answer):
    from servolab import hardware
    from servolab.course.lab import track

    call(answer, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # NotYet before a rig is opened
    with hardware.setup(connected=False, speedup=math.inf) as rig:
        run = track(answer, rig, amplitude=0.6, omega=0.4 * math.pi, duration=6.0)  # exp-2's
    rms = run.rms_error(last=3.0)
    if rms <= FEEDFORWARD_RMS:
        return right(f"RMS error {rms:.1e} rad on a reference you did not try.")
    return wrong(
        f"on a reference you did not try the RMS error is {rms:.1e} rad.",
        "add feedforward: J xd'' + (K2 + B) xd' + Tl + Tc sgn(xd'), divided by K1.",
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
answer_08_3 = ...   # "a", "b" or "c"
""",
)
def _rig_forgetting(answer):
    return choice(
        answer,
        "b",
        {
            "a": "tracking rests on H1 -> 0, which both memories achieve.",
            "b": "",
            "c": "a longer memory does not destabilise the loop here: measure it.",
        },
    )
