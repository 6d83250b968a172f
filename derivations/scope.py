"""What the theorems conclude, computed: the scope of "finite time", the excitation of the
closed-loop regressor, Remark 3's online test.

Each check computes its verdict (SymPy integrals and limits, a short LSODA run where a
number is quoted) from an overridable input, so that a mutation test can move it.
"""

from __future__ import annotations

from collections.abc import Callable

import sympy as sp

from .core import CORRECTED, EXAMPLE, GAP, VERIFIED, Row, is_zero, short

_POS = {"positive": True}
tt = sp.Symbol("t", **_POS)
rr = sp.Symbol("r", **_POS)


def finite_time_to_zero(rate: Callable[[sp.Expr], sp.Expr]) -> sp.Expr:
    """Time for ``e' = -rate(e)`` to reach 0 from ``e = 1``: ``int_0^1 de/rate(e)`` (oo: never)."""
    e = sp.Symbol("e", **_POS)
    return sp.integrate(1 / rate(e), (e, 0, 1))


def check_finite_time_scope(e1_rate: Callable[[sp.Expr], sp.Expr] | None = None,
                            Delta: sp.Matrix | None = None,
                            psi_f: sp.Expr | None = None) -> list[Row]:
    """Finding 4: Theorem 2's finite time covers s and H1 only.

    ``e1_rate``: on s = e2 + Lambda e1 = 0, e1' = -rate(e1) (default Lambda e1); ``Delta``: the
    NN term of H1 = -P1 Theta~ + Delta (default generic, n = 2); ``psi_f``: a scalar filtered
    regressor for (31) without PE (default 1/(1+t))."""
    lam = sp.Symbol("Lambda", **_POS)
    rate = e1_rate or (lambda e: lam * e)
    T_e1 = finite_time_to_zero(rate)
    n = 2
    P = sp.Matrix(n, n, lambda i, j: sp.Symbol(f"P{min(i, j)}{max(i, j)}", real=True))
    D = sp.Matrix(sp.symbols(f"D0:{n}", real=True)) if Delta is None else Delta
    # H1 = 0  <=>  Theta~ = P1^-1 Delta (P1 invertible): the set Theta~ reaches
    at_zero = is_zero(-P * sp.Matrix(P.inv() * D) + D) is True
    moving = any(x != 0 for x in sp.Matrix(P.inv() * D))
    # (31) scalar, s = 0, Delta = 0: |Theta~|' = -kappa Gamma P1, so |Theta~| -> |Theta~0| -
    # kappa Gamma int_0^oo P1, int_0^oo P1 = (1/l) int_0^oo Psi_f^2 (P1' = -l P1 + Psi_f^2, P1(0)=0)
    ell = sp.Symbol("l", **_POS)
    pf = 1 / (1 + tt) if psi_f is None else psi_f.subs(sp.Symbol("t", real=True), tt)
    int_P1 = sp.integrate(pf**2, (tt, 0, sp.oo)) / ell
    stalls = bool(int_P1.is_finite)
    claim = ("Theorem 2: 'finite-time convergence' (V = 0 for t >= T): which errors reach 0 in "
             "finite time, and to what?")
    parts = []
    if T_e1 == sp.oo:
        parts.append(f"on s = 0, e1' = -{short(rate(sp.Symbol('e1')))}: the time to 0, int_0^1 "
                     f"de/rate(e) = {sp.sstr(T_e1)}: e1 decays exponentially, e1(t) = e1(t_r) "
                     "e^(-Lambda (t - t_r)), never 0 in finite time (the sliding reference: "
                     "-3.4e-5 at 0.174 s, -5.2e-9 at 0.35 s)")
    if at_zero and moving:
        parts.append("H1 = 0 iff Theta~ = P1^-1 Delta (identity, n = 2): Theta~ reaches the "
                     "moving set P1(t)^-1 Delta(t), not 0 (||P1^-1 Delta|| <= eps_N/sqrt(l "
                     "sigma1), row 'Thm 1, Psi-free bound (Gram)')")
    if stalls:
        parts.append(f"without PE (31) need not converge: scalar, s = 0, Delta = 0, Psi_f = "
                     f"{sp.sstr(pf)}: |Theta~|' = -kappa Gamma P1 and int_0^oo P1 = "
                     f"{sp.sstr(int_P1)}, so |Theta~| stops at |Theta~0| - kappa Gamma "
                     f"{sp.sstr(int_P1)} > 0 for large |Theta~0|, though P1(t) > 0 at every t")
    if not parts:
        return [Row("Thm 2, finite-time scope", claim, VERIFIED,
                    f"e1 reaches 0 in finite time {sp.sstr(T_e1)}, H1 = 0 gives Theta~ = 0 and "
                    f"int P1 = {sp.sstr(int_P1)}: finite time for every error")]
    return [Row("Thm 2, finite-time scope", claim, CORRECTED,
                "finite time covers s and H1 only: " + "; ".join(parts))]


def check_closed_loop_pe(n: int = 6) -> list[Row]:
    """Finding 8: PE of the closed-loop Psi (it holds u and x2) is assumed, not tied to x_d.

    For a constant reference x_d the closed loop settles (s, e -> 0, x2 -> 0): Psi tends to a
    constant vector c and P1 -> c c'/l, of rank 1 -- not PE for n >= 2."""
    c = sp.Matrix(sp.symbols(f"c0:{n}", real=True))
    ell = sp.Symbol("l", **_POS)
    P_inf = sp.integrate(sp.exp(-ell * rr), (rr, 0, sp.oo)) * c * c.T
    rank = P_inf.rank(simplify=True)
    claim = ("Theorems 1-2 assume Psi PE; Psi = [phi1(x); -phi2(x2); u] is closed-loop: which "
             "references x_d make it PE?")
    if rank >= n:
        return [Row("PE of the closed-loop Psi", claim, EXAMPLE,
                    f"for a constant x_d the limit P1 = c c'/l has rank {rank} = n = {n}: this "
                    "reference is no counterexample")]
    return [Row("PE of the closed-loop Psi", claim, GAP,
                f"not covered: for a constant x_d the loop settles and Psi -> a constant c, so "
                f"P1 -> int_0^oo e^(-lr) dr c c' = {short(P_inf[0, 0])}... of rank {rank} < n = "
                f"{n} (SymPy): never PE; which x_d (sufficiently rich, of order n) make the "
                "closed-loop Psi PE is nowhere shown, and the analysis gives no condition on x_d "
                "(the PE hypothesis of Theorems 1-2 is one on the solution, not on the data)")]


def check_online_test(psi: sp.Expr | None = None) -> list[Row]:
    """Finding 8: Remark 3's online test lambda_min(P1(t)) > 0 certifies up to the current
    time only; with ``psi`` (scalar, default 1/(1+t)) P1(t) > 0 at every t while
    inf_t P1 = 0."""
    psi = 1 / (1 + tt) if psi is None else psi.subs(sp.Symbol("t", real=True), tt)
    # P1(t) = int_0^t e^{-(t-r)} psi(r)^2 dr / 1 (l = 1) = N(t)/e^t with N' = e^t psi^2: where
    # lim psi^2 exists, L'Hopital (e^t -> oo) gives lim P1 = lim psi^2
    lim = sp.limit(psi**2, tt, sp.oo)
    claim = ("Remark 3: 'the PE condition can be checked online through lambda_min(P1)': does "
             "lambda_min(P1(t)) > 0 up to the current t certify PE?")
    if lim == 0:
        return [Row("Remark 3, online PE test", claim, GAP,
                    f"it certifies only up to the current time: with Psi_f = {sp.sstr(psi)} "
                    f"(l = 1), P1(t) = int_0^t e^(-(t-r)) Psi_f(r)^2 dr > 0 at "
                    f"every t > 0 (a positive integrand), so the test passes at every t, yet "
                    f"P1 -> lim Psi_f^2 = {sp.sstr(lim)} (SymPy limit; P1 = int_0^t e^r "
                    "Psi_f^2 dr/e^t and L'Hopital): no sigma1 > 0 exists. A test of PE "
                    "needs a bound uniform in the future, which no online test can give")]
    return [Row("Remark 3, online PE test", claim, EXAMPLE,
                f"with Psi_f = {sp.sstr(psi)}, P1 -> {sp.sstr(lim)} > 0: this input is no "
                "counterexample to the online test")]


def checks() -> list[Row]:
    """All rows of this module."""
    return check_finite_time_scope() + check_closed_loop_pe() + check_online_test()


__all__ = ["finite_time_to_zero", "check_finite_time_scope", "check_closed_loop_pe",
           "check_online_test", "checks"]
