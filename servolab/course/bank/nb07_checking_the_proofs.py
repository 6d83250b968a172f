"""The exercises of notebook 07 (checking the proofs) and their practice checks.

See :mod:`servolab.course.bank` for what a practice check may and may not hold.
"""

from __future__ import annotations

from servolab.course.checkers import (
    exercise,
    keyed,
)

#: the salted digests of the keyed answers (:func:`servolab.course.checkers.keyed`)
KEYS = {
    "07.1": "e891f3538d07841444d5b4fc",
    "07.2": "f63cd978a9c7bc586397ac96",
    "07.3": "9b5c1bc1949fcfb30ee6892e",
}

_COMPARISON = "substitute Y = sqrt(W) and solve for the time Y reaches 0."


def _sympy_value(expr, values: dict[str, float]) -> float:
    import sympy as sp

    expr = sp.sympify(expr)
    subs = {s: values[s.name] for s in expr.free_symbols if s.name in values}
    unknown = sorted(s.name for s in expr.free_symbols if s.name not in values)
    if unknown:
        raise ValueError(f"the expression has symbols {unknown}; use {sorted(values)}")
    return float(expr.subs(subs).evalf())


def _comparison(answer):
    import sympy as sp

    if not isinstance(answer, sp.Basic):
        raise TypeError("the answer should be a SymPy expression")
    values = [_sympy_value(answer, {"W0": W0, "mu": mu}) for W0, mu in ((0.37, 2.9), (4.1, 0.013))]
    return keyed("07.1", values, KEYS["07.1"], [1e-9, 1e-9], hint=_COMPARISON)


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


def _mutation(answer):
    if not isinstance(answer, str):
        raise TypeError("the answer should be a status, e.g. 'verified'")
    return keyed(
        "07.3", [answer], KEYS["07.3"], [0], hint="run check_eq9 on the mutant; read the row."
    )


#: the exercises of notebook 07, in order
EXERCISES = (
    exercise(
        "07.1",
        "the settling time of the comparison ODE",
        "proof",
        "goal 3",
        "Theorem 2: the comparison ODE dW/dt = -mu sqrt(W)",
        "answer_07_1",
        "answer_07_1 = ...   # a SymPy expression in the symbols W0 and mu",
        checker=_comparison,
    ),
    exercise(
        "07.2",
        "the sign misprint of (11)",
        "proof",
        "goal 1",
        "(11), second line: the factor of W2~ in ds/dt",
        "answer_07_2",
        "answer_07_2 = ...   # the SymPy factor of W2t in `expanded` (section 1)",
        checker=_misprint,
    ),
    exercise(
        "07.3",
        "a mutation of the friction model",
        "parameter",
        "goal 2",
        "(9): ds/dt after the approximations (7)-(8)",
        "answer_07_3",
        "answer_07_3 = ...   # the status check_eq9 gives with the friction model's sign flipped",
        checker=_mutation,
    ),
)
