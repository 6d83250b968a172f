"""Certificates for the inequalities that carry the proofs, each re-checked in exact arithmetic.

* (24) as an S-procedure LMI, solved by cvxpy (Clarabel): the multipliers are rounded to
  rationals and the Gram matrix they leave is proved positive semidefinite by an exact
  LDL' factorisation over the rationals (:func:`exact_ldl`), independently of the solver.
* The regressor-free bound of Theorem 1 (:func:`check_psi_free_bound`): P1, Delta and
  E = int e^{-l(t-r)} eps_f^2 dr are the blocks of one Gram matrix, so a sum-of-squares
  certificate in SymPy (exact) bounds V' without PE and without any bound on Psi.
* (36)'s constant by an SMT solver (z3): the corrected constant has no counterexample
  (``unsat``), the printed one has a witness, re-checked in exact rationals.
* The kappa condition of Theorem 2 over a compact set by interval arithmetic (python-flint
  ``arb``), with the closed form Delta* = -P1^-1 Psi_f (Psi_f'P1^-1 Delta + eps_f).

The solvers are optional (``pip install servolab[proofs]``): a missing or failing solver
gives a row with status ``unverifiable`` and the reason, never an exception.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from fractions import Fraction
from types import ModuleType

import sympy as sp

from .core import (
    CORRECTED,
    FALSIFIED,
    GAP,
    UNVERIFIABLE,
    VERIFIED,
    Row,
    Term,
    certificate_residual,
    fn,
    fvec,
    inverse,
    is_zero,
    r,
    short,
    t,
)


def load(name: str) -> tuple[ModuleType | None, str]:
    """``(module, "")`` if ``name`` imports, else ``(None, reason)`` (never raises)."""
    try:
        return importlib.import_module(name), ""
    except Exception as exc:  # noqa: BLE001 - a broken install is a reason, not a crash
        return None, f"{name} is not importable ({type(exc).__name__}: {exc}); install the " \
                     "'proofs' extra: pip install 'servolab[proofs]'"


# ---------------------------------------------------------------------------------------
# exact positive semidefiniteness
# ---------------------------------------------------------------------------------------


def exact_ldl(G: Sequence[Sequence[Fraction]]) -> tuple[bool, list[Fraction], str]:
    """Decide ``G >= 0`` (symmetric, rational) exactly by an LDL' factorisation.

    Symmetric elimination without pivoting: a negative pivot disproves PSD; a zero pivot is
    allowed only when the rest of its column is zero (a PSD matrix with a zero diagonal entry
    has a zero row). Returns ``(psd, D, reason)`` with ``D`` the pivots found."""
    n = len(G)
    A = [[Fraction(x) for x in row] for row in G]
    if any(A[i][j] != A[j][i] for i in range(n) for j in range(i)):
        return False, [], "not symmetric"
    D: list[Fraction] = []
    for k in range(n):
        p = A[k][k]
        if p < 0:
            return False, D, f"pivot {k} = {p} < 0"
        if p == 0:
            if any(A[i][k] != 0 for i in range(k + 1, n)):
                return False, D, f"pivot {k} = 0 with a non-zero entry below it"
            D.append(p)
            continue
        D.append(p)
        for i in range(k + 1, n):
            f = A[i][k] / p
            if f:
                for j in range(k, n):
                    A[i][j] -= f * A[k][j]
    return True, D, "all pivots >= 0"


def _fmt_q(x: Fraction) -> str:
    return str(x.numerator) if x.denominator == 1 else f"{x.numerator}/{x.denominator}"


def rationalise(x: float, limits: Sequence[int] = (10, 100, 1000, 10**4, 10**6)) -> list[Fraction]:
    """Rational candidates for a solver's float ``x``, simplest first."""
    out: list[Fraction] = []
    for lim in limits:
        q = Fraction(x).limit_denominator(lim)
        if q not in out:
            out.append(q)
    return out


# ---------------------------------------------------------------------------------------
# (24) as an S-procedure LMI
# ---------------------------------------------------------------------------------------

#: rational instances (k1, kappa, sigma1, eta1, eps_N, eps_Nf) of (24), n = 2: the LMI is
#: solved for each (sigma1 > 1/(2 eta1) and k1 > 1/(2 eta1), as Theorem 1 asks)
INSTANCES_24: tuple[tuple[Fraction, ...], ...] = (
    tuple(map(Fraction, ("3", "10", "1", "1", "7/10", "2"))),
    tuple(map(Fraction, ("2", "1/2", "3/2", "2", "1", "1/3"))),
)


def _s_procedure_24(inst: Sequence[Fraction], rhs: Callable | None, n: int = 2):
    """The quadratic form ``rhs - V' - sum tau_i c_i`` in ``z = (s, eps, Theta~, Delta, 1)``
    with ``q = Theta~'P1 Theta~`` free: returns (z, q, taus, form, constraints)."""
    k1, kap, sig, eta, eN, eNf = (sp.Rational(x.numerator, x.denominator) for x in inst)
    s, e, q = sp.symbols("s eps q", real=True)
    th = sp.Matrix(sp.symbols(f"th0:{n}", real=True))
    de = sp.Matrix(sp.symbols(f"de0:{n}", real=True))
    one = sp.Symbol("one", positive=True)
    n2 = (th.T * th)[0, 0]
    # (23) line 2 with q = Theta~'P1 Theta~
    vdot = -k1 * s**2 + s * e - kap * q + kap * (th.T * de)[0, 0]
    bound = (rhs or _rhs24_numbers)(s=s, n2=n2, k1=k1, kappa=kap, sigma1=sig, eta1=eta, eN=eN,
                                    eNf=eNf)
    taus = sp.symbols("tau_eps tau_P tau_Delta", real=True)
    cons = [eN**2 - e**2, q - sig * n2, eNf**2 - (de.T * de)[0, 0]]  # each >= 0
    form = sp.expand(bound - vdot - sum(tk * c for tk, c in zip(taus, cons, strict=True)))
    qcoef = sp.expand(sp.diff(form, q))  # affine in the taus; must vanish (q is free)
    z = [s, e, *th, *de]
    # homogenise the constants with 'one' (z's last entry)
    hom = sp.expand(sum(term * one ** (2 - sp.Poly(term, *z).total_degree())
                        for term in sp.Add.make_args(sp.expand(form.subs(q, 0)))))
    return [*z, one], qcoef, taus, hom


def _gram(hom: sp.Expr, zs: list) -> sp.Matrix:
    """The symmetric Gram matrix of a quadratic form in ``zs`` (entries affine in the taus)."""
    m = len(zs)
    poly = sp.Poly(hom, *zs)
    G = sp.zeros(m, m)
    for monom, coef in poly.terms():
        idx = [i for i, k in enumerate(monom) for _ in range(k)]
        i, j = idx
        if i == j:
            G[i, i] += coef
        else:
            G[i, j] += coef / 2
            G[j, i] += coef / 2
    return G


def _rhs24_numbers(s, n2, k1, kappa, sigma1, eta1, eN, eNf):
    """The printed right-hand side of (24) line 1 at numbers (``n2 = ||Theta~||^2``)."""
    return (-(k1 - 1 / (2 * eta1)) * s**2 - kappa * (sigma1 - 1 / (2 * eta1)) * n2
            + eta1 / 2 * eN**2 + kappa * eta1 / 2 * eNf**2)


def check_lmi_24(rhs: Callable | None = None,
                 instances: Sequence[Sequence[Fraction]] = INSTANCES_24) -> list[Row]:
    """(24) line 1 as an S-procedure LMI (cvxpy + Clarabel), re-checked exactly.

    ``rhs`` replaces the printed right-hand side (a mutation test weakens its constant):
    called as ``rhs(s=, n2=, k1=, kappa=, sigma1=, eta1=, eN=, eNf=)`` with ``n2 = ||Theta~||^2``.
    """
    eq = "(24) S-procedure LMI"
    claim = ("(24) line 1 as an LMI: rhs - V' - tau_eps (eps_N^2 - eps^2) - tau_P Theta~'(P1 - "
             "sigma1 I)Theta~ - tau_D (eps_Nf^2 - ||Delta||^2) = z'Gz with G >= 0, tau >= 0, "
             "z = (s, eps, Theta~, Delta, 1)")
    cp, why = load("cvxpy")
    if cp is None:
        return [Row(eq, claim, UNVERIFIABLE, why)]
    if "CLARABEL" not in cp.installed_solvers():
        return [Row(eq, claim, UNVERIFIABLE, "cvxpy has no Clarabel solver: install clarabel")]
    notes = []
    for inst in instances:
        zs, qcoef, taus, hom = _s_procedure_24(inst, rhs)
        G = _gram(hom, zs)
        m = len(zs)
        tv = cp.Variable(3)
        sub = dict(zip(taus, [0, 0, 0], strict=True))
        G0 = [[float(G[i, j].subs(sub)) for j in range(m)] for i in range(m)]
        Gk = [[[float(sp.diff(G[i, j], tk)) for j in range(m)] for i in range(m)] for tk in taus]
        import numpy as np

        Gexpr = np.array(G0) + sum(tv[k] * np.array(Gk[k]) for k in range(3))
        qpoly = sp.Poly(sp.expand(qcoef), *taus)
        qlin = [float(qpoly.coeff_monomial(tk)) for tk in taus]
        qconst = float(qpoly.coeff_monomial(1))
        S = cp.Variable((m, m), symmetric=True)
        cons = [S >> 0, S == Gexpr, tv >= 0, sum(qlin[k] * tv[k] for k in range(3)) + qconst == 0]
        prob = cp.Problem(cp.Minimize(0), cons)
        try:
            prob.solve(solver="CLARABEL")
        except Exception as exc:  # noqa: BLE001 - a solver failure is a reason
            return [Row(eq, claim, UNVERIFIABLE, f"Clarabel failed: {type(exc).__name__}: {exc}")]
        text = ", ".join(_fmt_q(x) for x in inst)
        if prob.status not in ("optimal", "optimal_inaccurate"):
            return [Row(eq, claim, FALSIFIED if prob.status == "infeasible" else UNVERIFIABLE,
                        f"instance (k1, kappa, sigma1, eta1, eps_N, eps_Nf) = ({text}): the LMI "
                        f"is {prob.status} (Clarabel): no S-procedure certificate; "
                        + _witness_24(inst, rhs))]
        found = None
        cands = [rationalise(float(v)) for v in tv.value]
        for depth in range(len(cands[0])):
            trial = [c[min(depth, len(c) - 1)] for c in cands]
            sub = {tk: sp.Rational(x.numerator, x.denominator)
                   for tk, x in zip(taus, trial, strict=True)}
            if sp.expand(qcoef.subs(sub)) != 0:
                continue
            Gq = [[Fraction(int(sp.fraction(v)[0]), int(sp.fraction(v)[1]))
                   for v in (G.subs(sub).row(i))] for i in range(m)]
            ok, D, _ = exact_ldl(Gq)
            if ok:
                found = (trial, D)
                break
        if found is None:
            return [Row(eq, claim, UNVERIFIABLE,
                        f"instance ({text}): Clarabel's multipliers {list(tv.value)} round to no "
                        "rationals whose Gram matrix is exactly PSD")]
        trial, D = found
        notes.append(f"({text}): tau = ({', '.join(_fmt_q(x) for x in trial)}), LDL' pivots of "
                     f"the {m}x{m} Gram matrix D = ({', '.join(_fmt_q(x) for x in D)}) >= 0")
    return [Row(eq, claim, VERIFIED,
                "instances (k1, kappa, sigma1, eta1, eps_N, eps_Nf), n = 2, Clarabel via cvxpy, "
                "multipliers rounded to rationals and re-checked in exact arithmetic (Gram matrix "
                "rebuilt in SymPy rationals, exact LDL', q-coefficient 0): " + "; ".join(notes)
                + ". The certificate is the one of row '(24) line 1' (tau_eps = eta1/2, tau_D = "
                "kappa eta1/2: Young's inequality is tight, G is singular)")]


def _witness_24(inst: Sequence[Fraction], rhs: Callable | None) -> str:
    """Young's tight point (s = eta1 eps, eps = eps_N, Theta~ = eta1 Delta, ||Delta|| = eps_Nf,
    P1 = sigma1 I), checked exactly against the claimed bound."""
    k1, kap, sig, eta, eN, eNf = (sp.Rational(x.numerator, x.denominator) for x in inst)
    e = eN
    s = eta * e
    de = sp.Matrix([eNf, 0])
    th = eta * de
    n2 = (th.T * th)[0, 0]
    vdot = -k1 * s**2 + s * e - kap * sig * n2 + kap * (th.T * de)[0, 0]
    bound = (rhs or _rhs24_numbers)(
        s=s, n2=n2, k1=k1, kappa=kap, sigma1=sig, eta1=eta, eN=eN, eNf=eNf)
    if vdot > bound:
        return (f"witness (exact): s = {s}, eps = {e}, Theta~ = {list(th)}, Delta = {list(de)}, "
                f"P1 = {sig} I: V' = {vdot} > bound {bound}")
    return f"Young's tight point is no witness (V' = {vdot} <= {bound})"


# ---------------------------------------------------------------------------------------
# finding 1: the Psi-free bound from one Gram matrix
# ---------------------------------------------------------------------------------------

k1, kappa, ell, eN, sigma1, lam, mu = sp.symbols(
    "k1 kappa l eps_N sigma1 lambda_max mu", positive=True)


def psi_free_bounds() -> tuple[sp.Expr, sp.Expr]:
    """``(c, gamma')``: V' <= c without PE, V' <= -mu V + gamma' under PE."""
    return (eN**2 / (4 * k1) + kappa * eN**2 / (4 * ell),
            eN**2 / (2 * k1) + kappa * eN**2 / (2 * ell))


def _gram_identities(n: int = 2) -> list[str]:
    """What makes M = [[P1, -Delta], [-Delta', E]] a Gram matrix and what it gives; a list of
    the identities that fail (empty: all proved)."""
    failed = []
    Pf, ef = fvec("Psif", n, r), fn("epsf", r)
    x, a = sp.Matrix(sp.symbols(f"x0:{n}", real=True)), sp.Symbol("a", real=True)
    w = sp.exp(-ell * (t - r))
    # integrand of x'P1 x - 2a x'Delta + a^2 E (P1 of (16), Delta of (18), E) vs a square
    lhs = w * ((x.T * Pf)[0, 0] ** 2 + 2 * a * (x.T * Pf)[0, 0] * ef + a**2 * ef**2)
    if is_zero(lhs - w * ((x.T * Pf)[0, 0] + a * ef) ** 2) is not True:
        failed.append("Gram integrand")
    # Schur: E - Delta'P1^-1 Delta = w'Mw, w = (P1^-1 Delta, 1)
    P = sp.Matrix(n, n, lambda i, j: sp.Symbol(f"P{min(i, j)}{max(i, j)}", real=True))
    D = sp.Matrix(sp.symbols(f"D0:{n}", real=True))
    E = sp.Symbol("E", real=True)
    M = sp.BlockMatrix([[P, -D], [-D.T, sp.Matrix([[E]])]]).as_explicit()
    wv = sp.Matrix([*(inverse(P) * D), 1])
    if is_zero((wv.T * M * wv)[0, 0] - (E - (D.T * inverse(P) * D)[0, 0])) is not True:
        failed.append("Schur complement")
    # E <= eps_N^2/l from |eps_f| <= eps_N: int_0^t e^{-l(t-r)} dr = (1 - e^{-lt})/l
    kern = sp.integrate(w, (r, 0, t))
    if is_zero(kern - (1 - sp.exp(-ell * t)) / ell) is not True:
        failed.append("kernel integral")
    return failed


def _witness_values(pe: bool) -> dict:
    """Tight points (n = 1): no PE: s = eps/(2k1), q = E/4; PE: s = eps/k1, w'Mw = 0."""
    if not pe:
        return {"k1": 1, "kappa": 1, "l": 1, "eps_N": 1, "s": sp.Rational(1, 2), "eps": 1,
                "P1": 1, "E": 1, "Th": sp.Rational(1, 2), "D": 1, "sigma1": 1, "G": 1}
    return {"k1": 1, "kappa": 1, "l": 1, "eps_N": 1, "s": 1, "eps": 1, "P1": 1, "E": 1,
            "Th": 1, "D": 1, "sigma1": 1, "G": 1}


def check_psi_free_bound(bound: sp.Expr | None = None, gamma_pe: sp.Expr | None = None,
                         n: int = 2) -> list[Row]:
    """Finding 1: V' of (23) bounded free of Psi, by a Gram (sum-of-squares) certificate.

    ``bound`` (no PE) and ``gamma_pe`` (the constant under PE) replace the claimed constants
    (mutation tests); the certificates are SymPy identities (exact), the Gram structure is
    checked from (16) and (18), and a wrong constant is refuted at an exact tight point."""
    c0, g0 = psi_free_bounds()
    bound = c0 if bound is None else bound
    gamma_pe = g0 if gamma_pe is None else gamma_pe
    eq = "Thm 1, Psi-free bound (Gram)"
    claim = ("finding 1: M = [[P1, -Delta], [-Delta', E]], E = int_0^t e^{-l(t-r)} eps_f^2 dr, is "
             "PSD, so |Theta~'Delta|^2 <= (Theta~'P1 Theta~) eps_N^2/l and Delta'P1^-1 Delta <= "
             "eps_N^2/l; with (23): V' <= eps_N^2/(4k1) + kappa eps_N^2/(4l) without PE, and "
             "V' <= -mu V + gamma', gamma' = eps_N^2/(2k1) + kappa eps_N^2/(2l), under PE")
    failed = _gram_identities(n)
    s, e = fn("s"), fn("eps")
    Th = sp.Matrix(sp.symbols(f"Th0:{n}", real=True))
    D = sp.Matrix(sp.symbols(f"D0:{n}", real=True))
    P = sp.Matrix(n, n, lambda i, j: sp.Symbol(f"P{min(i, j)}{max(i, j)}", real=True))
    E = sp.Symbol("E", real=True)
    M = sp.BlockMatrix([[P, -D], [-D.T, sp.Matrix([[E]])]]).as_explicit()
    q = (Th.T * P * Th)[0, 0]
    vdot = -k1 * s**2 + s * e - kappa * q + kappa * (Th.T * D)[0, 0]  # (23) line 2
    half = sp.Matrix([*Th, sp.Rational(1, 2)])
    whole = sp.Matrix([*Th, 1])
    G = sp.Matrix(n, n, lambda i, j: sp.Symbol(f"Gi{min(i, j)}{max(i, j)}", real=True))  # Gamma^-1
    V = s**2 / 2 + (Th.T * G * Th)[0, 0] / 2
    terms_a = [
        Term.square(k1, s - e / (2 * k1), "s - eps/(2k1)"),
        Term((eN**2 - e**2) / (4 * k1), "|eps| <= eps_N"),
        Term(kappa * (half.T * M * half)[0, 0], "M >= 0: w'Mw, w = (Theta~, 1/2)"),
        Term(kappa * (eN**2 / ell - E) / 4, "E <= eps_N^2/l (|eps_f| <= eps_N)"),
    ]
    ok_a, parts_a = certificate_residual(bound - vdot, terms_a)
    terms_b = [
        Term.square(k1 / 2, s - e / k1, "s - eps/k1"),
        Term((eN**2 - e**2) / (2 * k1), "|eps| <= eps_N"),
        Term(kappa / 2 * (whole.T * M * whole)[0, 0], "M >= 0: w'Mw, w = (Theta~, 1)"),
        Term(kappa * (eN**2 / ell - E) / 2, "E <= eps_N^2/l"),
        Term(kappa / 2 * (Th.T * (P - sigma1 * sp.eye(n)) * Th)[0, 0], "lambda_min(P1) >= sigma1"),
        Term((k1 - mu) * s**2 / 2, "mu <= k1"),
        Term((kappa * sigma1 - mu * lam) * (Th.T * Th)[0, 0] / 2,
             "mu <= kappa sigma1/lambda_max(Gamma^-1)"),
        Term(mu / 2 * (Th.T * (lam * sp.eye(n) - G) * Th)[0, 0],
             "lambda_max(Gamma^-1) I >= Gamma^-1"),
    ]
    ok_b, parts_b = certificate_residual(-mu * V + gamma_pe - vdot, terms_b)
    if failed:
        return [Row(eq, claim, FALSIFIED, f"identities that fail: {failed}")]
    if ok_a and ok_b:
        return [Row(eq, claim, VERIFIED,
                    f"Gram: the integrand of x'P1 x - 2a x'Delta + a^2 E is e^(-l(t-r)) (x'Psi_f + "
                    "a eps_f)^2 (identity from (16), (18)), so M >= 0; Schur: E - Delta'P1^-1 "
                    "Delta = w'Mw, w = (P1^-1 Delta, 1) (identity, n = 2); int_0^t e^(-l(t-r)) dr "
                    "= (1 - e^(-lt))/l <= 1/l, so E <= eps_N^2/l when |eps_f| <= eps_N (filter of "
                    "L1 gain 1, eps_f(0) = 0). Certificates (exact SymPy identities, n = "
                    f"{n}, no PE, no bound on Psi): bound - V' = {parts_a}; under PE with mu = "
                    f"min{{k1, kappa sigma1/lambda_max(Gamma^-1)}}: -mu V + gamma' - V' = "
                    f"{parts_b}. Hence ||P1^-1 Delta|| <= eps_N/sqrt(l sigma1) and gamma' is free "
                    "of eps_Nf and sup||Psi|| (rows 'Thm 1: Psi bounded', 'III-C (29) ultimate "
                    "bound', 'Thm 2, gain conditions')")]
    notes = []
    for pe, ok, claimed in ((False, ok_a, bound), (True, ok_b, gamma_pe)):
        if ok:
            continue
        w = _witness_values(pe)
        sub = {k1: w["k1"], kappa: w["kappa"], ell: w["l"], eN: w["eps_N"], sigma1: w["sigma1"],
               lam: w["G"], mu: min(w["k1"], w["kappa"] * w["sigma1"] / w["G"])}
        vd = (-w["k1"] * w["s"] ** 2 + w["s"] * w["eps"] - w["kappa"] * w["P1"] * w["Th"] ** 2
              + w["kappa"] * w["Th"] * w["D"])
        rhs = claimed.subs(sub)
        if pe:
            rhs = -sub[mu] * (w["s"] ** 2 + w["G"] * w["Th"] ** 2) / 2 + rhs
        notes.append(f"{'PE' if pe else 'no PE'}: certificate fails; n = 1 point k1 = kappa = l "
                     f"= eps_N = sigma1 = Gamma = 1, s = {w['s']}, eps = 1, P1 = E = 1, Theta~ = "
                     f"{w['Th']}, Delta = 1 (M = [[1, -1], [-1, 1]] >= 0): V' = {vd} vs claimed "
                     f"{rhs}" + (" (violated)" if vd > rhs else ""))
    violated = any("violated" in x for x in notes)
    return [Row(eq, claim, FALSIFIED if violated else UNVERIFIABLE, "; ".join(notes))]


def check_thm1_psi_bounded(gamma_pe: sp.Expr | None = None) -> list[Row]:
    """Row 'Thm 1: Psi bounded': is the constant of V' <= -mu V + gamma' free of sup||Psi||?"""
    psiN = sp.Symbol("PsifN", positive=True)  # sup ||Psi_f||, the old bound's factor
    g = psi_free_bounds()[1] if gamma_pe is None else gamma_pe
    claim = ("Theorem 1 concludes 'u bounded' from bounds that assume Psi (which holds u) bounded "
             "(row 'Lemma 1, Thm 2: Psi bounded' for the circle): closed for Theorem 1?")
    if sp.diff(g, psiN) != 0:
        return [Row("Thm 1: Psi bounded", claim, GAP,
                    f"the constant {sp.sstr(g)} grows with sup||Psi_f||: circular as before")]
    return [Row("Thm 1: Psi bounded", claim, CORRECTED,
                f"closed for Theorem 1 without a small-gain condition: V' <= -mu V + gamma', "
                f"gamma' = {sp.sstr(g)} (row 'Thm 1, Psi-free bound (Gram)'), free of sup||Psi|| "
                "and eps_Nf, so V(t) <= max(V(0), gamma'/mu): s and Theta~ are bounded, hence e1, "
                "e2, x (row '(5) e1, e2 from s'), Theta^, and u = bracket/theta^ with theta^ >= "
                "theta_min: bounded Psi is a conclusion. Hypotheses kept: the projection "
                "(theta^ >= theta_min, row '(21) with projection, Thm 1'), |eps| <= eps_N along "
                "the solution (the compact set, row 'Thm 1-2, semiglobal'), lambda_min(P1) >= "
                "sigma1 (PE of the closed-loop Psi, row 'PE of the closed-loop Psi'); without PE "
                "only V' <= eps_N^2/(4k1) + kappa eps_N^2/(4l), linear growth at most")]


# ---------------------------------------------------------------------------------------
# (36) by SMT
# ---------------------------------------------------------------------------------------


def _z3_value(z3: ModuleType, v) -> Fraction:
    if z3.is_rational_value(v):
        return Fraction(v.numerator_as_long(), v.denominator_as_long())
    return Fraction(v.approx(30).as_fraction()).limit_denominator(10**12)


def mu1_squared_corrected(c1, c2, sig, L):
    """The two candidates of the corrected mu~1^2 (mu~1 = min of their square roots):
    2 c1^2 and 2 sigma1^2 c2^2/lambda_max(Gamma^-1); for z3 terms or rationals alike."""
    return (2 * c1 * c1, 2 * sig * sig * c2 * c2 / L)


def mu1_squared_printed(c1, c2, sig, L):
    """The printed mu~1^2 candidates: 2 c1^2 and 2 sigma1^2 c2^2/lambda_max(Gamma^-1)^2."""
    return (2 * c1 * c1, 2 * sig * sig * c2 * c2 / (L * L))


def check_eq36_smt(corrected: Callable = mu1_squared_corrected,
                   printed: Callable = mu1_squared_printed) -> list[Row]:
    """(36)'s constant with z3: no counterexample to the corrected mu~1 (unsat), a witness
    for the printed one (re-checked in exact rationals).

    ``corrected``, ``printed``: the candidates of mu~1^2 (:func:`mu1_squared_corrected`); a
    mutation test passes the printed one as the corrected."""
    eq = "(36) constant, SMT"
    claim = ("c1|s| + c2||H1|| >= mu~1 sqrt(V) for all s, H1 with ||H1||^2 >= 2 sigma1^2 V2/"
             "lambda_max(Gamma^-1), V = s^2/2 + V2: corrected mu~1 = min{sqrt2 c1, sqrt2 sigma1 "
             "c2/sqrt(lambda_max)} (unsat), printed min{sqrt2 c1, sqrt2 sigma1 c2/lambda_max}")
    z3, why = load("z3")
    if z3 is None:
        return [Row(eq, claim, UNVERIFIABLE, why)]
    c1, c2, sig, L, a, h, v1, v2, m2 = z3.Reals("c1 c2 sig L a h v1 v2 m2")  # m2 = mu~1^2
    hyp = [c1 > 0, c2 > 0, sig > 0, L > 0, a >= 0, h >= 0, v2 >= 0, m2 > 0,
           a * a == 2 * v1, h * h * L >= 2 * sig * sig * v2]
    # (c1 a + c2 h)^2 < mu~1^2 V: the negation of the claim (both sides >= 0)
    neg = (c1 * a + c2 * h) * (c1 * a + c2 * h) < m2 * (v1 + v2)
    out, texts, witness_ok = {}, [], {}
    try:
        for name, form in (("corrected", corrected), ("printed", printed)):
            cands = form(c1, c2, sig, L)
            solver = z3.Solver()
            solver.set("timeout", 20000)
            solver.add(*hyp, *[m2 <= x for x in cands], z3.Or(*[m2 == x for x in cands]), neg)
            res = solver.check()
            out[name] = str(res)
            if res != z3.sat:
                texts.append(f"{name}: {res}")
                continue
            model = solver.model()
            raw = {str(x): _z3_value(z3, model[x]) for x in (c1, c2, sig, L, a, h)}
            for lim in (10, 100, 10**4, 10**12):  # the simplest rationals that still refute
                vals = {k: v.limit_denominator(lim) for k, v in raw.items()}
                c1v, c2v, sv, Lv, av, hv = (vals[k] for k in ("c1", "c2", "sig", "L", "a", "h"))
                if min(c1v, c2v, sv, Lv) <= 0 or min(av, hv) < 0:
                    continue
                mu2 = min(form(c1v, c2v, sv, Lv))
                V = av**2 / 2 + Lv * hv**2 / (2 * sv**2)
                lhs = (c1v * av + c2v * hv) ** 2
                witness_ok[name] = lhs < mu2 * V
                if witness_ok[name]:
                    break
            pt = ", ".join(f"{k} = {_fmt_q(v)}" for k, v in vals.items())
            texts.append(f"{name}: sat, witness {pt} (n = 1: s = a, P1 = sigma1, Gamma = 1/L, H1 "
                         f"= h), re-checked in rationals: (c1|s| + c2|H1|)^2 = {_fmt_q(lhs)} < "
                         f"mu~1^2 V = {_fmt_q(mu2 * V)}: {witness_ok[name]}")
    except Exception as exc:  # noqa: BLE001 - a solver failure is a reason
        return [Row(eq, claim, UNVERIFIABLE, f"z3 failed: {type(exc).__name__}: {exc}")]
    note = ("z3 " + z3.get_version_string() + " (nonlinear real arithmetic), the negation "
            "(c1|s| + c2||H1||)^2 < mu~1^2 V asserted with mu~1^2 = min of the candidates; "
            + "; ".join(texts))
    if out["corrected"] == "sat" and witness_ok.get("corrected"):
        return [Row(eq, claim, FALSIFIED, note)]
    if out["corrected"] != "unsat":
        return [Row(eq, claim, UNVERIFIABLE, note)]
    if out["printed"] == "sat" and witness_ok.get("printed"):
        return [Row(eq, claim, CORRECTED, note + ": the printed constant fails for "
                    "lambda_max(Gamma^-1) < 1, the corrected one has no counterexample (row "
                    "'(36)')")]
    return [Row(eq, claim, VERIFIED, note)]


# ---------------------------------------------------------------------------------------
# the kappa condition by interval arithmetic
# ---------------------------------------------------------------------------------------

#: the compact set (n = 1): |Psi_f| <= PSI, |eps_f| <= eps_N, P1 in [sigma1, P_MAX],
#: Delta^2/P1 <= eps_N^2/l (finding 1), Gamma = G
BOX_KAPPA = {"PSI": Fraction(1), "eps_N": Fraction(7, 10), "sigma1": Fraction(1, 10),
             "P_MAX": Fraction(10), "l": Fraction(1), "G": Fraction(1)}


def kappa_closed_form_sup(box: dict = BOX_KAPPA) -> float:
    """sup of ||P1^-1 Gamma^-1 Delta*|| over the box: PSI (PSI eps_N/sqrt(l sigma1) + eps_N)/
    (G sigma1^2) -- the 1/sigma1^2 scaling of the measured sup kappa*."""
    b = {k: float(v) for k, v in box.items()}
    return b["PSI"] * (b["PSI"] * b["eps_N"] / (b["l"] * b["sigma1"]) ** 0.5 + b["eps_N"]) / (
        b["G"] * b["sigma1"] ** 2)


def check_delta_star_form(n: int = 2, sign: int = 1) -> list[Row]:
    """Delta* = -P1^-1 P1' P1^-1 Delta + P1^-1 Delta' along (14), (18) equals
    -P1^-1 Psi_f (Psi_f'P1^-1 Delta + eps_f) (the l-terms cancel). ``sign`` flips the
    eps_f term of Delta' (a mutation)."""
    P = sp.Matrix(n, n, lambda i, j: sp.Symbol(f"P{min(i, j)}{max(i, j)}", real=True))
    D = sp.Matrix(sp.symbols(f"D0:{n}", real=True))
    pf = sp.Matrix(sp.symbols(f"pf0:{n}", real=True))
    ef = sp.Symbol("ef", real=True)
    Pdot = -ell * P + pf * pf.T  # (14)
    Ddot = -ell * D - sign * pf * ef  # (18): Delta = -int e^{-l(t-r)} Psi_f eps_f
    Pi = inverse(P)
    star = -Pi * Pdot * Pi * D + Pi * Ddot
    form = -Pi * pf * ((pf.T * Pi * D)[0, 0] + ef)
    ok = is_zero(star - form) is True
    claim = "Delta* of (33) in closed form: -P1^-1 Psi_f (Psi_f'P1^-1 Delta + eps_f)"
    if not ok:
        return [Row("Thm 2, Delta* closed form", claim, FALSIFIED,
                    f"Delta* - closed form = {short(sp.simplify((star - form)[0]))} != 0")]
    return [Row("Thm 2, Delta* closed form", claim, VERIFIED,
                f"identity along P1' = -l P1 + Psi_f Psi_f' (14) and Delta' = -l Delta - Psi_f "
                f"eps_f (18), n = {n}: the l-terms cancel. With Delta'P1^-1 Delta <= eps_N^2/l "
                "(row 'Thm 1, Psi-free bound (Gram)'): ||Delta*|| <= ||Psi_f||/sigma1 (||Psi_f|| "
                "eps_N/sqrt(l sigma1) + eps_N), so the kappa threshold ||P1^-1 Gamma^-1 Delta*|| "
                "scales as 1/sigma1^2 (sim-a's sup kappa* ~ 8.9e3 with sigma1 ~ 1e-2)")]


def check_kappa_arb(kappa_factor: float = 1.05, box: dict = BOX_KAPPA,
                    max_boxes: int = 20000) -> list[Row]:
    """:func:`kappa_arb_rows` with a failure of python-flint turned into ``unverifiable``."""
    try:
        return kappa_arb_rows(kappa_factor, box, max_boxes)
    except Exception as exc:  # noqa: BLE001 - a solver failure is a reason
        return [Row("Thm 2, kappa condition (arb)", "kappa > ||P1^-1 Gamma^-1 Delta*|| over a "
                    "compact set", UNVERIFIABLE,
                    f"python-flint failed: {type(exc).__name__}: {exc}")]


def kappa_arb_rows(kappa_factor: float, box: dict, max_boxes: int) -> list[Row]:
    """kappa > ||P1^-1 Gamma^-1 Delta*|| over the compact set ``box`` (n = 1), proved by
    branch and bound in python-flint ``arb`` (every box's enclosure rigorous), for
    ``kappa = kappa_factor * sup`` (the closed-form sup); below the sup a point is found where
    the condition fails, its value enclosed by arb."""
    eq = "Thm 2, kappa condition (arb)"
    claim = ("kappa > ||P1^-1 Gamma^-1 Delta*|| for every point of a compact set (n = 1: "
             "|Psi_f| <= 1, |eps_f| <= eps_N = 0.7, P1 in [0.1, 10], Delta^2/P1 <= eps_N^2/l, "
             "l = Gamma = 1), with Delta* in closed form")
    flint, why = load("flint")
    if flint is None:
        return [Row(eq, claim, UNVERIFIABLE, why)]
    arb = flint.arb
    sup = kappa_closed_form_sup(box)
    kap = arb(kappa_factor) * arb(sup)  # an arb ball; compared rigorously below
    b = {k: arb(v.numerator) / v.denominator for k, v in box.items()}

    def kstar(psi, e, c, p):  # Delta = c eps_N sqrt(p/l), c in [-1, 1]
        delta = c * b["eps_N"] * (p / b["l"]).sqrt()
        dstar = -(psi / p) * (psi * delta / p + e)
        return abs(dstar / (b["G"] * p))

    def q(x: Fraction) -> arb:  # a ball containing the rational x
        return arb(flint.fmpq(x.numerator, x.denominator))

    def ball(lo: Fraction, hi: Fraction) -> arb:
        return q(lo).union(q(hi))

    lo0 = [-box["PSI"], -box["eps_N"], Fraction(-1), box["sigma1"]]
    hi0 = [box["PSI"], box["eps_N"], Fraction(1), box["P_MAX"]]
    stack = [(lo0, hi0)]
    proved = evaluated = 0
    while stack:
        if proved + len(stack) > max_boxes:
            return [Row(eq, claim, UNVERIFIABLE,
                        f"branch and bound stopped after {max_boxes} boxes")]
        lo, hi = stack.pop()
        enc = kstar(*[ball(x, y) for x, y in zip(lo, hi, strict=True)])
        evaluated += 1
        if enc < kap:  # arb: True only if every point of the enclosure is below kappa
            proved += 1
            continue
        mid = [(x + y) / 2 for x, y in zip(lo, hi, strict=True)]
        corner = [hi[0], hi[1], hi[2], lo[3]]  # the analytic maximiser of the box
        for pt in (corner, mid):
            val = kstar(*[q(x) for x in pt])
            if val > kap:
                return [Row(eq, claim, FALSIFIED,
                            f"kappa = {kappa_factor} x sup = {float(kap.mid()):.6g}: at (Psi_f, "
                            f"eps_f, c, P1) = ({', '.join(_fmt_q(x) for x in pt)}) (Delta = c eps_N"
                            f" sqrt(P1/l)) arb encloses ||P1^-1 Gamma^-1 Delta*|| in {val.str(8)} "
                            f"> kappa: the condition fails; closed-form sup {sup:.6g} (1/sigma1^2 "
                            "scaling)")]
        balls = [ball(x, y) for x, y in zip(lo, hi, strict=True)]

        def without(i: int, balls: list = balls, mid: list = mid) -> arb:
            return kstar(*[q(mid[j]) if j == i else balls[j] for j in range(4)]).upper()

        k = min(range(4), key=without)  # split where the enclosure shrinks most
        cut = (lo[k] + hi[k]) / 2
        stack.append((lo, hi[:k] + [cut] + hi[k + 1:]))
        stack.append((lo[:k] + [cut] + lo[k + 1:], hi))
    return [Row(eq, claim, VERIFIED,
                f"python-flint {flint.__version__} arb: kappa = {kappa_factor} x sup = "
                f"{float(kap.mid()):.6g} exceeds the enclosure of ||P1^-1 Gamma^-1 Delta*|| on "
                f"each of {proved} boxes covering the set (branch and bound, rigorous interval "
                f"bounds): proved for every point; closed-form sup = PSI (PSI eps_N/sqrt(l "
                f"sigma1) + eps_N)/(Gamma sigma1^2) = {sup:.6g}. Only n = 1: for n = 6 the set "
                "of P1 (a 21-dimensional cone section) is beyond a box search")]


def checks_exact() -> list[Row]:
    """The rows after the LMI's (a piece that runs beside :func:`check_lmi_24`)."""
    return (check_psi_free_bound() + check_thm1_psi_bounded() + check_eq36_smt()
            + check_delta_star_form() + check_kappa_arb())


def checks() -> list[Row]:
    """All rows of this module."""
    return check_lmi_24() + checks_exact()


__all__ = ["load", "exact_ldl", "rationalise", "check_lmi_24", "psi_free_bounds",
           "check_psi_free_bound", "check_thm1_psi_bounded", "check_eq36_smt",
           "kappa_closed_form_sup", "check_delta_star_form", "check_kappa_arb", "checks_exact",
           "checks", "mu1_squared_corrected", "mu1_squared_printed",
           "INSTANCES_24", "BOX_KAPPA"]
