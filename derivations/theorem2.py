"""Theorem 2: equations (31)-(36) and the settling time.

``V`` (34) is differentiated along (32) and (31) with ``H1 = -P1 Theta~ + Delta``; ``P1``
and ``Delta`` keep generic time derivatives.  ``sgn(s)`` and ``||H1||`` are handled
exactly: identities are checked for ``sgn(s) = +1`` and ``-1`` (with ``|s| = sgn(s) s``)
and modulo ``||H1||^2 = H1'H1``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import sympy as sp

from . import error_dynamics as ed
from . import filtered_regression as fr
from .core import (
    CORRECTED,
    FALSIFIED,
    UNVERIFIABLE,
    VERIFIED,
    RationalForm,
    Row,
    ddt,
    fmat,
    fn,
    freeze,
    fvec,
    inverse,
    is_zero,
    judge_equal,
    smat,
    svec,
    t,
)
from .falsify import positive, search

DIMS: tuple[int, ...] = (1, 2)


@dataclass(frozen=True)
class Thm2Defs:
    """Objects of Theorem 2 and the overridable definitions (31), (32), (34)."""

    n: int
    s: sp.Expr
    Theta: sp.Matrix
    Theta_hat: sp.Matrix
    Psi: sp.Matrix
    eps: sp.Expr
    Delta: sp.Matrix
    P1: sp.Matrix
    Gamma: sp.Matrix
    k1: sp.Symbol
    k2: sp.Symbol
    kappa: sp.Symbol
    sdot: sp.Expr
    law: sp.Matrix
    H1: sp.Matrix
    V: sp.Expr

    @property
    def Theta_t(self) -> sp.Matrix:
        """``Theta~ = Theta - Theta^``."""
        return self.Theta - self.Theta_hat

    @property
    def normH1(self) -> sp.Expr:
        """``||H1||``."""
        return sp.sqrt((self.H1.T * self.H1)[0, 0])

    @property
    def Delta_star(self) -> sp.Matrix:
        """``Delta* = -P1^-1 P1' P1^-1 Delta + P1^-1 Delta'`` (33)."""
        Pi = inverse(self.P1)
        return -Pi * sp.diff(self.P1, t) * Pi * self.Delta + Pi * sp.diff(self.Delta, t)


def default_defs(n: int = 2) -> Thm2Defs:
    """The paper's definitions with parameter dimension ``n``."""
    s, eps = fn("s"), fn("eps")
    Theta, Theta_hat = svec("Theta", n), fvec("Thetah", n)
    Psi, Delta = fvec("Psi", n), fvec("Delta", n)
    P1 = fmat("P1", n, symmetric=True)
    Gamma = smat("Gamma", n, symmetric=True)
    k1, k2, kappa = sp.symbols("k1 k2 kappa", positive=True)
    Theta_t = Theta - Theta_hat
    H1 = -P1 * Theta_t + Delta
    nH = sp.sqrt((H1.T * H1)[0, 0])
    Pi = inverse(P1)
    return Thm2Defs(
        n=n, s=s, Theta=Theta, Theta_hat=Theta_hat, Psi=Psi, eps=eps, Delta=Delta, P1=P1,
        Gamma=Gamma, k1=k1, k2=k2, kappa=kappa,
        sdot=-k1 * s - k2 * sp.sign(s) + (Theta_t.T * Psi)[0, 0] + eps,
        law=Gamma * (Psi * s - kappa * P1.T * H1 / nH),
        H1=H1,
        V=s**2 / 2 + (H1.T * Pi * inverse(Gamma) * Pi * H1)[0, 0] / 2,
    )


def vdot(d: Thm2Defs) -> sp.Expr:
    """``dV/dt`` along (32) and (31); ``P1'`` and ``Delta'`` stay generic."""
    rules = {d.s: d.sdot}
    rules.update(dict(zip(d.Theta_hat, d.law, strict=True)))
    return ddt(d.V, rules)


def is_zero_sn(expr: sp.Expr, d: Thm2Defs) -> bool:
    """Zero test with ``|s| = sgn(s) s``, ``sgn(s) = +-1`` and ``||H1||^2 = H1'H1``.

    ``sgn(s)`` becomes a symbol ``sg`` and the numerator is reduced modulo ``sg^2 = 1`` and
    ``||H1||^2 = H1'H1`` (sparse polynomial ring, :class:`~derivations.core.RationalForm`):
    what is left, ``A + B sg + C ||H1|| + D sg ||H1||``, vanishes for both signs iff A, B,
    C, D all vanish (the ``||H1||`` part as before: exact when the reduced numerator is 0).
    The denominator's factors are reduced the same way for ``sg = +1`` and ``sg = -1``; a
    factor that vanishes there makes the test fail (the numerator would prove nothing)."""
    nH = sp.Symbol("_normH1", positive=True)
    sg = sp.Symbol("_sgn_s", real=True)
    e = expr.xreplace({sp.sign(d.s): sg, sp.Abs(d.s): sg * d.s})
    e = e.xreplace({d.normH1: nH, 1 / d.normH1: 1 / nH})
    both, _ = freeze(sp.Matrix([e, (d.H1.T * d.H1)[0, 0]]))
    form = RationalForm([both[0], both[1]])
    (p, den), (n_poly, n_den) = form.parts
    if n_den:
        return False  # cannot happen: H1'H1 is a polynomial
    ring = form.ring
    gens = ring.symbols
    i_s = gens.index(sg) if sg in gens else None
    i_h = gens.index(nH) if nH in gens else None
    if i_h is not None and n_poly.degree(i_h) > 0:
        return False  # cannot happen: H1'H1 holds no ||H1||
    powers = [ring.one]

    def reduce(poly):
        total = ring.zero
        for monom, coeff in poly.terms():
            m = list(monom)
            k = 0
            if i_s is not None:
                m[i_s] %= 2
            if i_h is not None:
                k, m[i_h] = divmod(m[i_h], 2)
            while len(powers) <= k:
                powers.append(powers[-1] * n_poly)
            total += ring({tuple(m): coeff}) * powers[k]
        return total

    if reduce(p) != 0:
        return False
    # each factor of the denominator for sgn(s) = +1 and -1 (or as it is, without sgn(s))
    cases = [[]] if i_s is None else [[(ring.gens[i_s], 1)], [(ring.gens[i_s], -1)]]
    return all(reduce(factor.subs(c)) != 0 for factor in den for c in cases)


def check_eq33(defs: Thm2Defs | None = None, dims: Sequence[int] = DIMS) -> list[Row]:
    """(33): derivative of ``P1^-1 H1``."""
    all_defs = [defs] if defs is not None else [default_defs(n) for n in dims]
    for d in all_defs:
        y = inverse(d.P1) * d.H1
        derived = sp.diff(y, t)
        middle = (-sp.diff(d.Theta_t, t) + sp.diff(inverse(d.P1), t) * d.Delta
                  + inverse(d.P1) * sp.diff(d.Delta, t))
        final = sp.diff(d.Theta_hat, t) + d.Delta_star
        for label, printed in (("middle", middle), ("final", final)):
            st, note = judge_equal(derived, printed)
            if st != VERIFIED:
                return [Row("(33)", "d/dt(P1^-1 H1) = -Theta~' + (P1^-1)' Delta + P1^-1 Delta' = "
                            "Theta^' + Delta*", st, f"{label}: {note}")]
    return [Row("(33)",
                "d/dt(P1^-1 H1) = -Theta~' + (P1^-1)' Delta + P1^-1 Delta' = Theta^' + Delta*, "
                "Delta* = -P1^-1 P1' P1^-1 Delta + P1^-1 Delta'", VERIFIED,
                "both equalities simplify to 0 with generic P1(t), Delta(t) "
                f"[n = {', '.join(str(d.n) for d in all_defs)}]; needs P1 invertible")]


def _lines35(d: Thm2Defs, eN: sp.Symbol):
    Pi = inverse(d.P1)
    PiT = Pi
    Gi = inverse(d.Gamma)
    Tt, Ds = d.Theta_t, d.Delta_star
    a = (d.Delta.T * Pi * d.Psi)[0, 0]
    b = Pi * Gi * Ds
    nb = sp.sqrt((b.T * b)[0, 0])
    printed_sdot = -d.k1 * d.s - d.k2 * sp.sign(d.s) + (Tt.T * d.Psi)[0, 0] + d.eps
    line1 = d.s * printed_sdot + (d.H1.T * PiT * Gi * (d.law + Ds))[0, 0]
    line2 = (-d.k1 * d.s**2 - (d.k2 - eN) * sp.Abs(d.s) + (Tt.T * d.Psi)[0, 0] * d.s
             + ((-Tt.T + d.Delta.T * Pi) * d.Psi)[0, 0] * d.s - d.kappa * d.normH1
             + (d.H1.T * Pi * Gi * Ds)[0, 0])
    line3 = (-d.k1 * d.s**2 - (d.k2 - eN - sp.Abs(a)) * sp.Abs(d.s)
             - (d.kappa - nb) * d.normH1)
    return line1, line2, line3, a, b, nb


def check_eq35(defs: Thm2Defs | None = None, dims: Sequence[int] = DIMS) -> list[Row]:
    """(35): the identity line and the two inequalities."""
    all_defs = [defs] if defs is not None else [default_defs(n) for n in dims]
    eN = sp.Symbol("eps_N", positive=True)
    rows: list[Row] = []
    claim1 = "V' = s(-k1 s - k2 sgn s + Theta~'Psi + eps) + H1'P1^-1 Gamma^-1 (Theta^' + Delta*)"
    claim2 = ("V' <= -k1 s^2 - (k2 - eps_N)|s| + Theta~'Psi s + (-Theta~' + Delta'P1^-1)Psi s "
              "- kappa||H1|| + H1'P1^-1 Gamma^-1 Delta*")
    claim3 = ("V' <= -k1 s^2 - (k2 - eps_N - ||Delta'P1^-1 Psi||)|s| - (kappa - ||P1^-1 Gamma^-1 "
              "Delta*||)||H1||")
    ok = [True, True, True]
    for d in all_defs:
        V_dot = vdot(d)
        line1, line2, line3, a, b, nb = _lines35(d, eN)
        ok[0] &= is_zero_sn(V_dot - line1, d)
        # line 2 - V' must be |s|(eps_N - sgn(s) eps) >= 0 by |eps| <= eps_N
        ok[1] &= is_zero_sn(line2 - V_dot - sp.Abs(d.s) * (eN - sp.sign(d.s) * d.eps), d)
        # line 3 - line 2: (|a||s| - a s) + (||H1|| ||b|| - H1'b), both >= 0
        cs = (sp.Abs(a) * sp.Abs(d.s) - a * d.s) + (d.normH1 * nb - (d.H1.T * b)[0, 0])
        ok[2] &= is_zero_sn(line3 - line2 - cs, d) and _nonnegative_at_points(cs)
    dims_text = ", ".join(str(d.n) for d in all_defs)
    sym_note = ""
    if defs is None:
        sym_note = "; " + _symmetry_note()
    rows.append(Row("(35) line 1", claim1, VERIFIED if ok[0] else FALSIFIED,
                    ("dV/dt along (31), (32) equals the printed line" if ok[0] else
                     "dV/dt along (31), (32) differs from the printed line")
                    + f" [n = {dims_text}]{sym_note}"))
    rows.append(Row("(35) line 2", claim2, VERIFIED if ok[1] else FALSIFIED,
                    ("line 2 - V' = |s|(eps_N - sgn(s) eps) >= 0 by |eps| <= eps_N (identity "
                     "proved); the sign of (-Theta~' + Delta'P1^-1)Psi s is right (it is "
                     "(P1^-1 H1)'Psi s), and H1'P1^-1 Gamma^-1 Gamma kappa P1'H1/||H1|| = "
                     "kappa||H1|| uses P1^-1 P1' = I" if ok[1] else
                     "line 2 - V' is not |s|(eps_N - sgn(s) eps)") + f" [n = {dims_text}]"))
    rows.append(Row("(35) line 3", claim3, VERIFIED if ok[2] else FALSIFIED,
                    ("line 3 - line 2 = (|a||s| - a s) + (||H1|| ||b|| - H1'b), a = Delta'P1^-1 "
                     "Psi, b = P1^-1 Gamma^-1 Delta*; >= 0 by Cauchy-Schwarz "
                     f"({_lagrange_note()})" if ok[2] else "line 3 - line 2 is not the "
                     "Cauchy-Schwarz slack") + f" [n = {dims_text}]"))
    return rows


def _nonnegative_at_points(expr: sp.Expr, trials: int = 3, seed: int = 35) -> bool:
    """``expr >= 0`` at random points of its frozen symbols (a Cauchy-Schwarz slack with the
    definitions' own norms: a wrong norm makes it negative somewhere)."""
    frozen, _ = freeze(expr)
    syms = sorted(frozen.free_symbols, key=sp.default_sort_key)
    rng = np.random.default_rng(seed)
    for _ in range(trials):
        point = {x: sp.Rational(int(rng.integers(1 if x.is_positive else -20, 21)), 7)
                 for x in syms}
        try:
            value = complex(sp.N(frozen.xreplace(point), 20))
        except (TypeError, ValueError, ZeroDivisionError):
            continue
        if value.real < -1e-12:
            return False
    return True


def _symmetry_note() -> str:
    """Is ``H1'P1^-1 P1' H1 = ||H1||^2`` (the step to ``-kappa||H1||``)?"""
    out = []
    for sym in (True, False):
        P = smat("P", 2, symmetric=sym)
        h = svec("h", 2)
        st, _ = judge_equal((h.T * inverse(P) * P.T * h)[0, 0], (h.T * h)[0, 0])
        out.append(st)
    return (f"the step H1'P1^-1 Gamma^-1 Gamma kappa P1'H1/||H1|| = kappa||H1|| needs "
            f"H1'P1^-1 P1'H1 = ||H1||^2: {out[0]} for symmetric P1, {out[1]} for a generic "
            "nonsymmetric P1; P1 is symmetric (row 'P1 symmetry'); Gamma = Gamma' is needed too")


def _lagrange_note() -> str:
    out = []
    for n in (2, 3):
        x, y = svec("x", n), svec("y", n)
        lhs = (x.T * x)[0, 0] * (y.T * y)[0, 0] - ((x.T * y)[0, 0]) ** 2
        rhs = sum((x[i] * y[j] - x[j] * y[i]) ** 2 for i in range(n) for j in range(i + 1, n))
        out.append(bool(is_zero(lhs - rhs)))
    return "Lagrange identity |x|^2|y|^2 - (x'y)^2 = sum (x_i y_j - x_j y_i)^2 proved for n=2,3" \
        if all(out) else "Lagrange identity NOT proved"


# ---------------------------------------------------------------------------------------
# (36)
# ---------------------------------------------------------------------------------------


def _mu36(c1: float, c2: float, sigma1: float, lam: float, corrected: bool) -> float:
    second = c2 * sigma1 * np.sqrt(2) / (np.sqrt(lam) if corrected else lam)
    return min(c1 * np.sqrt(2), second)


def _search36(d: Thm2Defs, corrected: bool, n_random: int = 1500):
    n = d.n
    args = [d.s] + list(d.Theta) + list(d.Theta_hat) + list(d.Delta) + list(
        dict.fromkeys(d.P1)) + list(dict.fromkeys(d.Gamma))
    V_f = sp.lambdify(args, d.V, "numpy")

    eye = np.eye(n)
    # where each part of z goes (slices of z: the same numbers as reading z one by one)
    cut = np.cumsum([3, n, n * n, 1, n * n])

    def sampler(z: np.ndarray) -> dict:
        z = np.asarray(z, dtype=float)
        pt: dict[str, object] = {"s": z[0], "c1": positive(z[1]), "c2": positive(z[2])}
        pt["H1"] = z[cut[0]:cut[1]].copy()
        B = z[cut[1]:cut[2]].reshape(n, n)
        sig = positive(z[cut[2]])
        pt["P1"] = sig * eye + B @ B.T
        C = z[cut[3]:cut[4]].reshape(n, n)
        pt["Gamma"] = C @ C.T + 0.01 * eye
        pt["sigma1"] = float(np.min(np.linalg.eigvalsh(pt["P1"]))) * (1 - np.tanh(z[cut[4]]) ** 2)
        return pt

    def values(pt: dict) -> list:
        vals = {d.s: pt["s"]}
        for i in range(n):
            vals[d.Theta[i]] = 0.0
            vals[d.Theta_hat[i]] = 0.0
            vals[d.Delta[i]] = pt["H1"][i]
            for j in range(n):
                vals[d.P1[i, j]] = pt["P1"][i, j]
                vals[d.Gamma[i, j]] = pt["Gamma"][i, j]
        return [vals[a] for a in args]

    def margin(pt: dict):
        V = float(V_f(*values(pt)))
        lam = float(np.max(np.linalg.eigvalsh(np.linalg.inv(pt["Gamma"]))))
        mu = _mu36(pt["c1"], pt["c2"], pt["sigma1"], lam, corrected)
        lhs = pt["c1"] * abs(pt["s"]) + pt["c2"] * np.linalg.norm(pt["H1"])
        return lhs - mu * np.sqrt(max(V, 0.0)), lhs

    # adversarial: s = 0, P1 = sigma1 I, Gamma = 5 I (sim-a's smallest gain), H1 = e1
    adv = [{"s": 0.0, "c1": 10.0, "c2": 1.0, "H1": np.eye(n)[0], "P1": 0.5 * np.eye(n),
            "Gamma": g * np.eye(n), "sigma1": 0.5} for g in (5.0, 25.0)]
    dim = 4 + n + 2 * n * n + 1
    return search(margin, sampler, dim, n_random=n_random, adversarial=adv, n_optimize=2,
                  seed=36)


def check_eq36(defs: Thm2Defs | None = None) -> list[Row]:
    """(36): ``-c1|s| - c2||H1|| <= -mu~1 sqrt(V)`` with the printed and a corrected mu~1."""
    d = defs if defs is not None else default_defs(2)
    claim = ("V' <= -c1|s| - c2||H1|| <= -mu~1 sqrt(V), mu~1 = min{c1 sqrt2, c2 sigma1 sqrt2/"
             "lambda_max(Gamma^-1)}, c1 = k2 - eps_N - ||Delta'P1^-1 Psi||, c2 = kappa - "
             "||P1^-1 Gamma^-1 Delta*||")
    printed = _search36(d, corrected=False)
    fixed = _search36(d, corrected=True)
    chain = _chain36()
    if fixed.found:
        return [Row("(36)", claim, FALSIFIED,
                    f"printed mu~1: {printed.describe()}; sqrt-corrected: {fixed.describe()}")]
    if not printed.found:
        return [Row("(36)", claim, VERIFIED if chain else UNVERIFIABLE,
                    f"printed mu~1: {printed.describe()}")]
    return [Row(
        "(36)", claim, CORRECTED if chain else UNVERIFIABLE,
        f"printed mu~1 fails: {printed.describe()} (there s = 0, P1 = sigma1 I, Gamma = gI: "
        "c2||H1|| = mu~1 sqrt(V)/sqrt(g), false for lambda_max(Gamma^-1) = 1/g < 1, e.g. sim-a's "
        "Gamma = diag(25,5,5,5,10,5)). Corrected: mu~1 = min{sqrt2 c1, sqrt2 sigma1 c2/"
        "sqrt(lambda_max(Gamma^-1))} (same for mu1 of the eps = 0 case), from ||H1|| >= sigma1 "
        "||P1^-1 H1|| >= sigma1 sqrt(2 V2/lambda_max(Gamma^-1)), |s| = sqrt2 sqrt(s^2/2), "
        f"sqrt(a)+sqrt(b) >= sqrt(a+b) ({chain}); corrected: {fixed.describe()}. The first "
        "inequality drops -k1 s^2 <= 0",
    )]


def _chain36() -> str:
    """SymPy identities behind the corrected constant; empty string if one fails."""
    s = sp.Symbol("s", real=True)
    a, b, sig = sp.symbols("a b sigma1", positive=True)
    P = smat("P", 2, symmetric=True)
    y = svec("y", 2)
    ok = [
        is_zero(sp.Abs(s) - sp.sqrt(2) * sp.sqrt(s**2 / 2)),
        is_zero((sp.sqrt(a) + sp.sqrt(b)) ** 2 - (a + b) - 2 * sp.sqrt(a) * sp.sqrt(b)),
        is_zero(((P * y).T * (P * y))[0, 0] - sig**2 * (y.T * y)[0, 0]
                - (y.T * (P - sig * sp.eye(2)) * (P + sig * sp.eye(2)) * y)[0, 0]),
    ]
    if not all(ok):
        return ""
    return ("identities |s| = sqrt2 sqrt(s^2/2), (sqrt a + sqrt b)^2 - (a+b) = 2 sqrt(ab), "
            "||P1 y||^2 - sigma1^2||y||^2 = y'(P1 - sigma1 I)(P1 + sigma1 I)y proved")


_HALF = sp.Rational(1, 2)


def check_settling(
    defs: Thm2Defs | None = None,
    power: sp.Expr = _HALF,
    settling: str = ed.PRINTED_SETTLING,
    P10: sp.Matrix | None = None,
) -> list[Row]:
    """Settling time from ``V' <= -mu V^power`` (power 1/2 as in (36); comparison ODE solved
    with dsolve; a mutation test sets power 1, which never reaches 0).

    The formula is then read against what the paper names and starts it from: ``settling``
    (the printed sentence; its name is checked against the printed (1)-(3)) and ``P10``
    (``P1(0)`` of (14), default the paper's 0; V(0) of (34) needs its inverse)."""
    mu, V0 = sp.symbols("mu V0", positive=True)
    W = sp.Function("W", real=True)
    sols = sp.dsolve(sp.Eq(W(t).diff(t), -mu * W(t) ** power), W(t))
    sols = sols if isinstance(sols, list) else [sols]
    found = None
    for sol in sols:
        (c1,) = sol.rhs.free_symbols - {t, mu}
        for c in sp.solve(sp.Eq(sol.rhs.subs(t, 0), V0), c1):
            w = sol.rhs.subs(c1, c)
            # the branch that satisfies the ODE (decreasing) at t = 0+
            slope = sp.simplify(sp.diff(w, t).subs(t, 0) + mu * V0**power)
            if slope == 0:
                roots = [x for x in sp.solve(sp.Eq(w, 0), t) if x.is_positive]
                if roots:
                    found = (w, roots[0])
    claim = "V = 0 for t >= T_d = 2 sqrt(V(0))/mu~1"
    if found is None:
        return [Row("(36) settling time", claim, UNVERIFIABLE, "dsolve gave no usable branch")]
    w, T = found
    st, _ = judge_equal(T, 2 * sp.sqrt(V0) / mu)
    if st != VERIFIED:
        return [Row("(36) settling time", claim, FALSIFIED, f"comparison solution vanishes at {T}")]
    P10 = fr.default_defs(1).P10 if P10 is None else P10
    clash = sorted(ed.settling_name_clash(settling=settling))
    singular = P10.det() == 0
    holds = (f"comparison ODE W' = -mu sqrt(W), W(0) = V0: dsolve gives W = "
             f"{sp.sstr(sp.factor(w))}, zero at T = {sp.sstr(T)}: the formula holds")
    fixes = []
    if clash:
        fixes.append(f"the paper names it {', '.join(clash)}, a symbol of the printed (1)-(3) "
                     "(the disturbance torque, also in F(x)): rename, e.g. T_s")
    if singular:
        fixes.append(f"V(0) in (34) needs P1(0)^-1, but P1(0) = {P10.tolist()} by (14): count "
                     "from t0 with lambda_min(P1(t)) >= sigma1 for t >= t0, T = t0 + 2 "
                     "sqrt(V(t0))/mu~1")
    tail = "; the eps = 0 sentence should use mu1 with sqrt(lambda_max) (row (36))"
    if not fixes:
        return [Row("(36) settling time", claim, VERIFIED,
                    f"{holds}; P1(0) = {P10.tolist()} is invertible and the name is free{tail}")]
    listed = "; ".join(f"({'i' * (i + 1)}) {x}" for i, x in enumerate(fixes))
    return [Row("(36) settling time", claim, CORRECTED,
                f"{holds}. Corrections: {listed}{tail}")]


def checks() -> list[Row]:
    """All rows of this module with the paper's definitions."""
    return check_eq33() + check_eq35() + check_eq36() + check_settling()


def mutate(defs: Thm2Defs, **changes: object) -> Thm2Defs:
    """Return ``defs`` with some definitions replaced (for mutation tests)."""
    return replace(defs, **changes)


__all__ = ["Thm2Defs", "default_defs", "vdot", "check_eq33", "check_eq35", "check_eq36",
           "check_settling", "checks", "mutate", "is_zero_sn"]
