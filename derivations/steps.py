"""Steps of sections II-IV that the proofs use without a line of their own (issue 25).

Each check computes the step from the definitions, on the smallest instance that shows it
(``n = 1`` or ``2``; a few tenths of a second each), and its verdict follows the
computation: a mutated input (an argument of each check) moves it. Statuses as in
:mod:`derivations.gaps`: ``verified`` (closed, the argument in the note), ``corrected``
(closed by the named extra hypothesis), ``falsified`` (a counterexample), ``gap`` (not
closed here).

* :func:`check_barbalat` -- Theorem 2: V' <= -k1 s^2 implies s -> 0 (Barbalat).
* :func:`check_x20_carried` -- Lemma 1's x2(0) term carried into (23)-(24) and (33)-(36).
* :func:`check_projection` -- the projection mentioned after (10)/(21) in V' of (23), (35).
* :func:`check_before_window` -- Theorem 1 on [0, T): no finite escape.
* :func:`check_uniform_rate` -- mu~1 of (36) must be a bound uniform in t.
* :func:`check_sigma_bibo` -- III-C: (28) is BIBO.
* :func:`check_ultimate_29` -- III-C: (29)'s ultimate bound "determined by Delta only".
* :func:`check_tracking_errors` -- (5): e1, e2 bounded if s is bounded.
* :func:`check_inductance` -- (1) -> (2): dropping La.
"""

from __future__ import annotations

import random

import sympy as sp

from . import error_dynamics as ed
from . import filtered_regression as fr
from . import laws
from . import theorem1 as t1
from . import theorem2 as t2
from .core import (
    CORRECTED,
    FALSIFIED,
    GAP,
    VERIFIED,
    Row,
    Term,
    certificate_residual,
    ddt,
    fn,
    inverse,
    is_zero,
    short,
    solve_linear_ode,
    svec,
    t,
)
from .core import r as r_

_POS = {"positive": True}


# ---------------------------------------------------------------------------------------
# Theorem 2: the Barbalat step
# ---------------------------------------------------------------------------------------


def check_barbalat(slack: sp.Expr = sp.S.Zero, sdot: sp.Expr | None = None) -> list[Row]:
    """Theorem 2's 'V' <= -k1 s^2 ... implying lim s(t) = 0': s in L2 plus ds/dt bounded.

    ``slack`` is a constant added to the bound (V' <= -k1 s^2 + slack; Theorem 1's gamma
    would be one), ``sdot`` the closed-loop s' (default (32))."""
    k1, V0, T, S = sp.symbols("k1 V0 T S", **_POS)
    # integrating V' <= -k1 s^2 + slack over [0, T] with V >= 0
    energy = (V0 + slack * T) / k1
    in_l2 = sp.limit(energy, T, sp.oo).is_finite
    # s in L2 alone is not enough: unit-height triangles of half-width 2^-n at t = n
    n = sp.Symbol("n", integer=True, positive=True)
    w, tau, h, M = sp.symbols("w tau h M", **_POS)
    bump = 2 * sp.integrate((1 - tau / w) ** 2, (tau, 0, w))
    total = sp.summation(bump.subs(w, 2**-n), (n, 1, sp.oo))
    steepest = sp.limit(2**n, n, sp.oo)  # |s'| = 1/w_n
    # with |s'| <= M a bump of height h lasts >= 2h/M: energy >= 2h^3/(3M) > 0 per bump
    floor = 2 * sp.integrate((h - M * tau) ** 2, (tau, 0, h / M))
    # s' of (32): bounded where s, Theta~, Psi, eps are (no signal in a denominator)?
    if sdot is None:
        sdot = t2.default_defs(1).sdot
    den = sp.denom(sp.together(sp.expand(sdot)))
    from sympy.core.function import AppliedUndef

    state_den = sorted({sp.sstr(a) for a in den.atoms(AppliedUndef)})
    claim = ("Theorem 2: V' <= -k1 s^2 'implying semiglobal stability ... and lim s(t) = 0' "
             "(a Barbalat step)")
    if not in_l2:
        return [Row("Thm 2, Barbalat step", claim, FALSIFIED,
                    f"with V' <= -k1 s^2 + {short(slack)} the energy bound int_0^T s^2 <= "
                    f"{short(energy)} grows without bound: s = sqrt({short(slack)}/k1) constant "
                    "(V' = 0) meets the bound and does not tend to 0")]
    note = (f"int_0^oo s^2 <= V(t0)/k1 (limit of {short(energy)}: finite): s in L2. Not enough "
            f"alone: triangles of height 1 and half-width 2^-n at t = n have int s^2 = "
            f"{sp.sstr(total)} (SymPy sum) and |s'| -> {steepest}, and s does not tend to 0. "
            f"Barbalat needs s uniformly continuous, e.g. |s'| <= M: then each bump of height h "
            f"carries >= {sp.sstr(sp.factor(floor))} of energy, so s -> 0")
    if state_den:
        return [Row("Thm 2, Barbalat step", claim, GAP,
                    f"{note}; but s' = {short(sdot)} divides by {', '.join(state_den)}: no bound "
                    "on s' follows from bounded s, Theta~, Psi")]
    note += (f". s' of (32), {short(sdot, 120)}, is a polynomial in s, sgn(s), Theta~, "
             "Psi, eps (no signal in a denominator): bounded once s, Theta~ and Psi are; V "
             "bounded gives s and P1^-1 H1 = -Theta~ + P1^-1 Delta (so Theta~, with P1^-1 Delta "
             "bounded), but Psi holds u = [.]/theta^ of (30) (written in the states, s' divides "
             "by theta^: see the mutation), bounded only by the hypothesis of row 'Lemma 1, "
             "Thm 2: Psi bounded'. Corrected proof: add 's' bounded (from (32) and bounded "
             "Psi)' before 'lim s = 0'")
    return [Row("Thm 2, Barbalat step", claim, CORRECTED, note)]


# ---------------------------------------------------------------------------------------
# Lemma 1's x2(0) term in Theorems 1 and 2
# ---------------------------------------------------------------------------------------


def check_x20_carried(filt: fr.FilterDefs | None = None) -> list[Row]:
    """Carry D = H1 - (-P1 Theta~ + Delta) (row 'Lemma 1 (18)') into (23)-(24), (33)-(36)."""
    f = fr.default_defs(1) if filt is None else filt
    res = fr.analyse_17(f)  # z = z0 e^(-t/k), the defect of (17)
    z, z0 = res.solution, res.z0
    D = solve_linear_ode(f.ell, -f.Psif[0] * z, 0)  # D' = -l D - Psi_f z, D(0) = 0
    claim = ("Lemma 1's correction (H1 = -P1 Theta~ + Delta + D when x2(0) != 0) in (23)-(24) "
             "and (33)-(36): D adds to Delta, its derivative to Delta* in the kappa condition")
    if is_zero(z0):
        return [Row("Lemma 1 term in Thm 1-2", claim, VERIFIED,
                    f"z(0) = {sp.sstr(z0)}: D = {sp.sstr(D)}, nothing to carry (x2f(0) = x2(0) "
                    "or x2(0) = 0)")]
    Dp = sp.diff(D, t)
    rate_ok = is_zero(Dp - (-f.ell * D - f.Psif[0] * z))
    # the part of D' that is not -l D: its coefficient of Psi_f(t) e^(-t/k)
    head = sp.simplify((Dp + f.ell * D) / (f.Psif[0] * sp.exp(-t / f.k)))
    # |D| <= |z0| sup|Psi_f| int_0^t e^(-l(t-r)) e^(-r/k) dr <= |z0| sup|Psi_f| int e^(-r/k)
    kern = sp.integrate(sp.exp(-r_ / f.k), (r_, 0, t))
    kern_sup = sp.limit(kern, t, sp.oo)
    amp = sp.simplify(sp.Abs(z0) * kern_sup)
    # Theorem 1: V' with H1 = -P1 Theta~ + Delta + D against the printed (23)
    d = t1.default_defs(1)
    Dg = fn("D")
    h1 = d.H1 + sp.Matrix([Dg])
    dm = t1.mutate(d, H1=h1, law=d.Gamma * (d.Psi * d.s - d.kappa * h1))
    Tt = d.Theta_t
    line2 = (-d.k1 * d.s**2 + d.s * d.eps - d.kappa * (Tt.T * d.P1 * Tt)[0, 0]
             + d.kappa * (Tt.T * d.Delta)[0, 0])
    extra = sp.expand(t1.vdot(dm) - line2)
    extra_is = is_zero(extra - d.kappa * Tt[0] * Dg)
    if not (rate_ok and extra_is):
        return [Row("Lemma 1 term in Thm 1-2", claim, FALSIFIED,
                    f"D = {short(D)}: D' + l D + Psi_f z = {short(Dp + f.ell * D + f.Psif[0] * z)}"
                    f"; V' - (23) line 2 = {short(extra)}")]
    note = (
        f"from (17): z = {sp.sstr(z)}, and D = {short(D, 120)} solves D' = -l D - Psi_f z, "
        f"D(0) = 0 (dsolve; p = 1). (23)-(24): V' - (23) line 2 = kappa Theta~'D (identity), "
        f"so Delta becomes Delta + D and eps_Nf becomes eps_Nf + sup||D||, with ||D|| <= "
        f"{sp.sstr(amp)} ||Psi_f||_inf (kernel int_0^t e^(-l(t-r)) e^(-r/k) dr <= "
        f"int_0^t e^(-r/k) dr -> {sp.sstr(kern_sup)}; for l != 1/k the kernel is "
        "(e^(-t/k) - e^(-l t))/(l - 1/k), so D -> 0): the "
        "ultimate set Omega is unchanged, the transient bound is not. (33)-(36): Delta* gains "
        "Delta*_D = -P1^-1 P1' P1^-1 D + P1^-1 D' with D' = -l D + "
        f"({sp.sstr(head)}) Psi_f e^(-t/k) (identity), i.e. |x2(0)|/k e^(-t/k) ||Psi_f|| "
        "(x2(0)/k, not x2(0)/k^2: D' carries z itself), so kappa > ||P1^-1 Gamma^-1 (Delta* + "
        "Delta*_D)|| and k2 > eps_N + ||(Delta + D)'P1^-1 Psi||; from t >= T (Lemma 2's "
        "window) the e^(-t/k) part is below |x2(0)| e^(-T/k)/k ||Psi_f||, the l D part decays "
        "with D; and the finite-time set of Theorem 2 is P1 Theta~ = Delta + D, not Delta. "
        "sim-a has x2(0) = 0 (D = 0)"
    )
    return [Row("Lemma 1 term in Thm 1-2", claim, CORRECTED, note)]


# ---------------------------------------------------------------------------------------
# the projection of (21) and (31)
# ---------------------------------------------------------------------------------------


def _projection_change(G: sp.Matrix, tau: sp.Matrix, y: sp.Matrix) -> sp.Expr:
    """Change of V' when the projection is active on the last entry (its rate (G tau)_p set
    to 0): V' holds -y'G^-1 Theta^' (y = Theta~ for (22)) or +y'G^-1 Theta^' (y = P1^-1 H1
    for (34)); ``y`` carries that sign."""
    n = G.shape[0]
    ep = sp.zeros(n, 1)
    ep[n - 1] = 1
    proj_minus = -ep * (G * tau)[n - 1]  # Proj(G tau) - G tau
    return (y.T * inverse(G) * proj_minus)[0, 0]


def _sign_search(expr: sp.Expr, active: dict, seed: int = 5, trials: int = 40) -> dict | None:
    """A rational point where ``expr > 0`` with the active-set substitution ``active``
    (already applied) and random values of the rest (symmetric Gamma kept positive
    definite by the caller's parametrisation); None if none found."""
    rng = random.Random(seed)
    syms = sorted(expr.free_symbols, key=sp.default_sort_key)
    for _ in range(trials):
        pt = {s: sp.Rational(rng.randint(1 if s.is_positive else -9, 9), 3) for s in syms}
        val = expr.xreplace(pt)
        if val.is_positive:
            return {sp.sstr(k): float(v) for k, v in pt.items()}
    return None


def check_projection(gamma: str = "diagonal", theta_inside: bool = True) -> list[Row]:
    """The projection theta^ >= theta_min (servolab's ``project_lower``: the rate of the last
    entry is set to 0 where theta^_p <= theta_min and (Gamma tau)_p < 0), in V' of (22) with
    (21) and of (34) with (31). ``gamma``: ``"diagonal"`` (the paper's) or ``"full"``
    (symmetric positive definite, Cholesky); ``theta_inside``: the true theta >= theta_min."""
    n = 2
    if gamma == "diagonal":
        G = sp.diag(*sp.symbols("g1:3", **_POS))
    else:
        l11, l22 = sp.symbols("L11 L22", **_POS)
        l21 = sp.Symbol("L21", real=True)
        L = sp.Matrix([[l11, 0], [l21, l22]])
        G = L * L.T
    tau = svec("tau", n)
    Tt = svec("Tt", n)
    a = svec("a", n)  # P1^-1 Delta
    b, c = sp.symbols("b c", **_POS)  # where active: Theta~_p = theta - theta^_p, tau_p
    # active set: theta^_p <= theta_min <= theta (Theta~_p = b >= 0), (G tau)_p = -c < 0
    gt = (G * tau)[n - 1]
    tau_p = sp.solve(sp.Eq(gt, -c), tau[n - 1])[0]
    theta_t_p = b if theta_inside else -b
    act = {tau[n - 1]: tau_p, Tt[n - 1]: theta_t_p}
    ch21 = sp.factor(_projection_change(G, tau, -Tt).xreplace(act))  # V = Theta~'G^-1 Theta~/2
    ch31 = sp.factor(_projection_change(G, tau, -Tt + a).xreplace(act))  # y = P1^-1 H1
    ch31_0 = sp.factor(ch31.xreplace({x: 0 for x in a}))
    rows = []
    claim21 = ("after (10)/(21): 'introduce the projection operation' to keep theta^ != 0; no V' "
               "computation includes it: with it, is (23)-(24) still an upper bound (the "
               "property -Theta~'Gamma^-1 (Proj(Gamma tau) - Gamma tau) <= 0, tau = Psi s - "
               "kappa H1)?")
    bad21 = None if ch21.is_nonpositive else _sign_search(ch21, act)
    if ch21.is_nonpositive:
        rows.append(Row("(21) with projection, Thm 1", claim21, CORRECTED,
                        f"where the projection acts (last entry, n = 2) V' changes by "
                        f"{sp.sstr(ch21)} <= 0 (Theta~_p = b >= 0, (Gamma tau)_p = -c < 0): "
                        "V' with the projection <= V' of (23) pointwise, for any tau, so the "
                        "leakage's -kappa Theta~'P1 Theta~ and (24) survive; i.e. "
                        "Theta~'Gamma^-1 (Proj - Gamma tau) >= 0 with the paper's Theta~ = "
                        "Theta - Theta^ (<= 0 in the convention Theta^ - Theta). Needs two "
                        "hypotheses the paper does not state: the true theta >= theta_min (the "
                        "set contains Theta) and Gamma diagonal for this componentwise clamp (for "
                        "a full symmetric Gamma it raises V', see the mutation; the Gamma-metric "
                        "projection needs no diagonal Gamma: row '(21) Gamma-metric "
                        "projection'); Lemma 1 does not"
                        " depend on the law, so H1 = -P1 Theta~ + Delta still holds"))
    else:
        rows.append(Row("(21) with projection, Thm 1", claim21, FALSIFIED,
                        f"where the projection acts V' changes by {sp.sstr(ch21)}, positive at "
                        f"{bad21}: the projection can raise V' above (23)"))
    claim31 = ("(31) with the same projection: V of (34) is written in P1^-1 H1 = -Theta~ + "
               "P1^-1 Delta, not Theta~: does the projection keep (35)?")
    if ch31.is_nonpositive:
        rows.append(Row("(31) with projection, Thm 2", claim31, VERIFIED,
                        f"V' changes by {sp.sstr(ch31)} <= 0 where the projection acts"))
    else:
        pt = _sign_search(ch31, act)
        rows.append(Row(
            "(31) with projection, Thm 2", claim31,
            CORRECTED if ch31_0.is_nonpositive else FALSIFIED,
            f"where the projection acts V' of (34) changes by {sp.sstr(ch31)} (a = P1^-1 Delta)"
            + (f", positive at {pt}" if pt else "")
            + f": with Delta = 0 it is {sp.sstr(ch31_0)}"
            + (" <= 0, but in general the projection adds c ((P1^-1 Delta)_p - Theta~_p)-type "
               "terms of either sign to (35). Corrected hypothesis: (P1^-1 Delta)_p <= "
               "theta - theta^_p wherever the projection acts (e.g. eps = 0), or a projection "
               "in the coordinates P1^-1 H1 of (34)" if ch31_0.is_nonpositive else
               ", not <= 0 either")))
    return rows


def check_gamma_projection(metric: str = "gamma") -> list[Row]:
    """Finding 6: the projection in the Gamma metric, Proj(Gamma tau) = Gamma tau - Gamma e_p
    (Gamma tau)_p/Gamma_pp where it acts, keeps (23)-(24) for any symmetric positive
    definite Gamma (full 2x2, by its Cholesky factor). ``metric="clamp"``: the componentwise
    clamp of :func:`check_projection` with the same full Gamma (a mutation)."""
    n = 2
    l11, l22 = sp.symbols("L11 L22", **_POS)
    L = sp.Matrix([[l11, 0], [sp.Symbol("L21", real=True), l22]])
    G = L * L.T
    tau, Tt = svec("tau", n), svec("Tt", n)
    b, c = sp.symbols("b c", **_POS)
    ep = sp.zeros(n, 1)
    ep[n - 1] = 1
    gt = (G * tau)[n - 1]
    if metric == "gamma":
        proj_minus = -G * ep * gt / G[n - 1, n - 1]
    else:
        proj_minus = -ep * gt
    act = {tau[n - 1]: sp.solve(sp.Eq(gt, -c), tau[n - 1])[0], Tt[n - 1]: b}
    change = sp.factor((-Tt.T * inverse(G) * proj_minus)[0, 0].xreplace(act))
    claim = ("the projection of (21) for a non-diagonal Gamma: in the Gamma metric (Proj(Gamma "
             "tau) = Gamma tau - Gamma e_p (Gamma tau)_p/Gamma_pp where theta^_p <= theta_min "
             "and (Gamma tau)_p < 0), does V' of (22) stay below (23)?")
    if change.is_nonpositive:
        return [Row("(21) Gamma-metric projection", claim, VERIFIED,
                    f"where it acts V' changes by {sp.sstr(change)} <= 0 (Theta~_p = b >= 0, "
                    "(Gamma tau)_p = -c < 0, Gamma = LL' any symmetric positive definite 2x2, "
                    "Gamma_22 = L21^2 + L22^2): the diagonal Gamma of rows '(21) with projection,"
                    " Thm 1' and '(31) with projection, Thm 2' is needed only for the "
                    "componentwise clamp; the projected rate still keeps theta^_p' = 0 on the "
                    "bound")]
    pt = _sign_search(change, act)
    return [Row("(21) Gamma-metric projection", claim, FALSIFIED,
                f"with the {metric} projection V' changes by {sp.sstr(change)}, positive at {pt}")]


# ---------------------------------------------------------------------------------------
# Theorem 1 before the excitation window
# ---------------------------------------------------------------------------------------


def check_before_window(defs: t1.Thm1Defs | None = None) -> list[Row]:
    """On [0, T) lambda_min(P1) >= sigma1 is not available; does V stay finite there?"""
    d = t1.default_defs(1) if defs is None else defs
    eN, ell, W0, T = sp.symbols("eps_N l W0 T", **_POS)
    E = sp.Symbol("E", real=True)  # int_0^t e^{-l(t-r)} eps_f^2 dr
    Tt = d.Theta_t
    # the Psi-free bound (row 'Thm 1, Psi-free bound (Gram)'): M = [[P1, -Delta], [-Delta', E]]
    M = sp.BlockMatrix([[d.P1, -d.Delta], [-d.Delta.T, sp.Matrix([[E]])]]).as_explicit()
    w = sp.Matrix([*Tt, sp.Rational(1, 2)])
    c0 = eN**2 / (4 * d.k1) + d.kappa * eN**2 / (4 * ell)
    c1 = sp.S.Zero
    terms = [
        Term.square(d.k1, d.s - d.eps / (2 * d.k1), "s - eps/(2k1)"),
        Term((eN**2 - d.eps**2) / (4 * d.k1), "|eps| <= eps_N"),
        Term(d.kappa * (w.T * M * w)[0, 0], "M >= 0 (a Gram matrix, every t)"),
        Term(d.kappa * (eN**2 / ell - E) / 4, "E <= eps_N^2/l"),
    ]
    ok, parts = certificate_residual(c0 + c1 * d.V - t1.vdot(d), terms)
    claim = ("Theorem 1 on [0, T), before Lemma 2's window (lambda_min(P1) >= sigma1 only for "
             "t >= T): nothing in the proof rules out a finite escape there")
    if not ok:
        return [Row("Thm 1 on [0, T)", claim, GAP,
                    f"no certificate of V' <= c0 + c1 V with c0 = {short(c0)}, c1 = {short(c1)}: "
                    "a linear growth bound is not established, finite escape not excluded")]
    W = sp.simplify(solve_linear_ode(-c1, c0, W0).doit())
    at_T = W.subs(t, T)
    finite = at_T.is_finite
    return [Row(
        "Thm 1 on [0, T)", claim, VERIFIED if finite else GAP,
        f"c0 + c1 V - V' = {parts} (identity proved, n = {d.n}) with c0 = {sp.sstr(c0)}, c1 = "
        f"{sp.sstr(c1)}: V' <= c0 + c1 V needs only the Gram matrix M = [[P1, -Delta], "
        "[-Delta', E]] >= 0 (every t, no excitation) and |eps| <= eps_N, |eps_f| <= eps_N (row "
        f"'Thm 1, Psi-free bound (Gram)'); comparison: V(t) <= {sp.sstr(W)}, finite at every T "
        f"({finite}): no finite escape on [0, T), and (24) takes over at T from V(T). No bound "
        "on Psi is assumed (the proviso of the earlier certificate, ||Delta|| <= eps_Nf, is gone)"
    )]


# ---------------------------------------------------------------------------------------
# mu~1 uniform in t
# ---------------------------------------------------------------------------------------


def check_uniform_rate(rate: sp.Expr | None = None) -> list[Row]:
    """(36): V' <= -mu~1(t) sqrt(V) with c1(t), c2(t) time-varying; ``rate`` is a positive
    mu(t) (default (1 + t)^-2, positive at every t but integrable)."""
    rate = (1 + t) ** -2 if rate is None else rate
    W0 = sp.Symbol("W0", **_POS)
    Y = sp.sqrt(W0) - sp.integrate(rate.subs(t, r_), (r_, 0, t)) / 2  # Y = sqrt(W)
    solves = is_zero(sp.diff(Y**2, t) + rate * Y)  # W' = -mu sqrt(W) while Y > 0
    total = sp.integrate(rate, (t, 0, sp.oo))
    claim = ("(36): mu~1 = min{(k2 - eps_N - ||Delta'P1^-1 Psi||) sqrt2, (kappa - ||P1^-1 "
             "Gamma^-1 Delta*||) sigma1 sqrt2/...} 'is a positive constant', while c1(t), c2(t) "
             "vary with t")
    if not solves:
        return [Row("(36) mu~1 uniform in t", claim, FALSIFIED,
                    f"sqrt(W) = {short(Y)} does not solve W' = -mu(t) sqrt(W)")]
    if total.is_finite:
        w0 = (total / 2 + 1) ** 2
        left = sp.simplify(sp.limit(Y, t, sp.oo).subs(W0, w0) ** 2)
        return [Row(
            "(36) mu~1 uniform in t", claim, CORRECTED,
            f"the comparison W' = -mu(t) sqrt(W) has sqrt(W) = sqrt(W0) - (1/2) int_0^t mu "
            f"(identity proved): W reaches 0 iff int_0^oo mu >= 2 sqrt(W0). With mu(t) = "
            f"{sp.sstr(rate)} (> 0 at every t) int_0^oo mu = {sp.sstr(total)}, and from W0 = "
            f"{sp.sstr(w0)}: W -> {sp.sstr(left)} > 0, no finite time. Corrected hypothesis: "
            "mu~1 := inf over t >= t0 of the printed min{...} > 0, i.e. k2 >= eps_N + sup_t "
            "||Delta'P1^-1 Psi|| + m and kappa >= sup_t ||P1^-1 Gamma^-1 Delta*|| + m for a "
            "margin m > 0; then T <= t0 + 2 sqrt(V(t0))/mu~1 (row '(36) settling time'). "
            "Along sim-a the kappa condition fails at times (row 'Thm 2, gain conditions')",
        )]
    return [Row("(36) mu~1 uniform in t", claim, VERIFIED,
                f"with mu(t) = {sp.sstr(rate)}, int_0^oo mu = {sp.sstr(total)}: sqrt(W) = "
                "sqrt(W0) - (1/2) int_0^t mu reaches 0 in finite time from every W0")]


# ---------------------------------------------------------------------------------------
# section III-C
# ---------------------------------------------------------------------------------------


def check_sigma_bibo(Gamma: sp.Matrix | None = None) -> list[Row]:
    """(28): Theta~' = -kappa Gamma Theta~ + (-Gamma Psi s + kappa Gamma Theta) is BIBO."""
    kappa = sp.Symbol("kappa", **_POS)
    if Gamma is None:  # symmetric positive definite, by its Cholesky factor
        l11, l22 = sp.symbols("L11 L22", **_POS)
        L = sp.Matrix([[l11, 0], [sp.Symbol("L21", real=True), l22]])
        Gamma = L * L.T
    lam = sp.Symbol("lambda")
    cp = sp.Poly((lam * sp.eye(2) + kappa * Gamma).det(), lam)  # det(lam I - A), A = -kG
    a1, a0 = cp.all_coeffs()[1:]
    hurwitz = bool(sp.factor(a1).is_positive and sp.factor(a0).is_positive)
    d = laws.default_defs(2)
    rate = laws.error_rate(d, d.sigma)
    needs_psi = any(sp.diff(rate, p) != sp.zeros(2, 1) for p in d.Psi)
    claim = ("III-C: '(28) ... BIBO, which confirms that Theta~ is bounded provided that s and "
             "Theta are all bounded'")
    if not hurwitz:
        return [Row("III-C (28) BIBO", claim, FALSIFIED,
                    f"A = -kappa Gamma has det(lambda I - A) = {sp.sstr(cp.as_expr())}: not "
                    "Hurwitz, so (28) is not BIBO for this Gamma")]
    return [Row(
        "III-C (28) BIBO", claim, CORRECTED if needs_psi else VERIFIED,
        f"A = -kappa Gamma is constant with det(lambda I - A) = {short(cp.as_expr(), 120)}, "
        f"coefficients {sp.sstr(sp.factor(a1))} > 0 and {sp.sstr(sp.factor(a0))} > 0 for a "
        "symmetric positive definite Gamma (Cholesky factor; Routh-Hurwitz, n = 2): "
        "exponentially stable, so BIBO"
        + ("; but the input is -Gamma Psi s + kappa Gamma Theta (dTheta~'/dPsi != 0): bounded s "
           "and Theta give bounded Theta~ only with Psi bounded too (Psi holds u: bounded under "
           "Theorem 1's hypotheses, row 'Thm 1: Psi bounded'; circular in Theorem 2, row 'Lemma 1,"
           " Thm 2: Psi bounded')" if needs_psi else "")
    )]


def check_ultimate_29(law: str = "proposed") -> list[Row]:
    """III-C after (29): 'the ultimate bound of Theta~ is determined by the amplitude of NN
    error Delta only when s = 0' -- the scalar frozen-P1 reading, and the vector bound."""
    d = laws.default_defs(1)
    y = sp.Symbol("y", real=True)  # Theta~
    P, Dc, g = sp.symbols("P D g", **_POS)
    frozen = {d.s: 0, d.P1[0, 0]: P, d.Delta[0]: Dc, d.Gamma[0, 0]: g}
    rate = laws.error_rate(d, getattr(d, law))[0].xreplace(frozen)
    rate = sp.expand(rate.xreplace({d.Theta_hat[0]: d.Theta[0] - y}).doit())
    a = -sp.diff(rate, y)
    b = rate.subs(y, 0)
    y0 = sp.Symbol("y0", real=True)
    sol = solve_linear_ode(a, b, y0).doit()
    limit = sp.simplify(sp.limit(sol, t, sp.oo))
    claim = ("III-C after (29): 'the ultimate bound of Theta~ is determined by the amplitude of "
             "NN error Delta only when s = 0' (scalar reading Theta~ = [1/(p + kappa Gamma P1)]"
             "(-Gamma Psi s + kappa Gamma Delta))")
    others = sorted(sp.sstr(x) for x in limit.free_symbols - {Dc, P})
    if others or not limit.has(Dc):
        return [Row("III-C (29) ultimate bound", claim, FALSIFIED,
                    f"with s = 0 and frozen P1 = P, Delta = D the law gives Theta~ -> "
                    f"{sp.sstr(limit)}: it depends on {', '.join(others) or 'no Delta'}")]
    return [Row(
        "III-C (29) ultimate bound", claim, CORRECTED,
        f"with s = 0 and frozen P1 = P, Delta = D: Theta~ -> {sp.sstr(limit)} (dsolve, "
        "scalar): free of Theta and Theta~(0), as claimed, but divided by P1: the bound is set "
        "by Delta and the excitation level. For the vector (29) with s = 0, W = Theta~'Gamma^-1 "
        "Theta~/2 has W' = -kappa Theta~'P1 Theta~ + kappa Theta~'Delta <= -kappa q + kappa "
        "sqrt(q) eps_N/sqrt(l) < 0 for q = Theta~'P1 Theta~ > eps_N^2/l (Gram bound |Theta~'"
        "Delta|^2 <= q eps_N^2/l, row 'Thm 1, Psi-free bound (Gram)'), so ultimately "
        "||Theta~|| <= sqrt(lambda_max(Gamma)/lambda_min(Gamma)) eps_N/sqrt(l sigma1), free of "
        "sup||Psi|| -- only where lambda_min(P1) >= sigma1 > 0 (row '(29) BIBO, P1 only "
        "PSD': without it no bound at all); with s != 0 the input -Gamma Psi s adds "
        "sup||Psi s||/(kappa sigma1)-type terms"
    )]


# ---------------------------------------------------------------------------------------
# (5) and (1) -> (2)
# ---------------------------------------------------------------------------------------


def check_tracking_errors(defs: ed.ErrorDefs | None = None) -> list[Row]:
    """After (5): 'e1 and e2 are all bounded provided that s is bounded' (cited from [2])."""
    d = ed.default_defs(1, 1) if defs is None else defs
    S = fn("S")  # the value of s along the trajectory
    x2_of_s = sp.solve(sp.Eq(d.s, S), d.x2)[0]
    e1dot = ddt(d.e1, {d.x1: d.x2}).xreplace({d.x2: x2_of_s})  # e1' in terms of s and e1
    a = sp.simplify(-sp.diff(e1dot, d.x1))  # e1' = S - a e1
    lin = is_zero(e1dot - (S - a * d.e1))
    e10, Sb = sp.Symbol("e1_0", real=True), sp.Symbol("S_max", **_POS)
    e1 = solve_linear_ode(a, S, e10)
    kern = sp.integrate(sp.exp(-a * (t - r_)), (r_, 0, t))
    kern_sup = sp.limit(kern, t, sp.oo)
    claim = "after (5): 'e1 and e2 are all bounded provided that s is bounded' (from [2])"
    if not lin or not kern_sup.is_finite:
        return [Row("(5) e1, e2 from s", claim, FALSIFIED,
                    f"e1' = {short(e1dot)}: e1 = {short(e1)} with kernel int_0^t e^(-a(t-r)) dr ="
                    f" {short(kern)} -> {kern_sup}: a bounded s does not bound e1")]
    b1 = sp.Abs(e10) + Sb * kern_sup
    return [Row(
        "(5) e1, e2 from s", claim, VERIFIED,
        f"along x1' = x2, e1' = s - {sp.sstr(a)} e1 (identity), so e1 = {short(e1, 110)} "
        f"(dsolve) and |e1| <= {sp.sstr(b1)} (kernel int_0^t e^(-Lambda(t-r)) dr -> "
        f"{sp.sstr(kern_sup)}), |e2| = |s - Lambda e1| <= 2 S_max + Lambda |e1_0| with S_max = "
        "sup|s|: needs Lambda > 0 (stated after (5))"
    )]


def check_inductance(back_emf_sign: int = 1) -> list[Row]:
    """(1) -> (2): 'L_a dI_a/dt ... can be ignored'. The reduced model and what it drops;
    ``back_emf_sign`` multiplies K_E q' in (1) (a mutation sets -1)."""
    J, KT, KE, Ra, La = sp.symbols("J K_T K_E R_a L_a", **_POS)
    u, qd, qdd, Ia = sp.symbols("u qdot qddot I_a", real=True)
    load = sp.Symbol("f_T_l_T_d_T_f", real=True)  # f + T_f + T_l + T_d
    elec = back_emf_sign * KE * qd + Ra * Ia - u  # (1) line 2 with La dI_a/dt = 0
    Ia_qs = sp.solve(elec, Ia)[0]
    mech = sp.solve(sp.Eq(J * qdd + load, KT * Ia_qs), qdd)[0]  # (1) lines 1, 3
    printed2 = sp.solve(sp.Eq(J * qdd + load, KT * (u - KE * qd) / Ra), qdd)[0]  # (2)
    same = is_zero(mech - printed2)
    # the neglected lag: y = I_a - I_a,qs obeys (La/Ra) y' + y = -(La/Ra) I_a,qs'
    g = fn("g")  # I_a,qs'(t)
    y = solve_linear_ode(Ra / La, -g, 0)
    kern = sp.limit(sp.integrate(sp.exp(-(Ra / La) * (t - r_)), (r_, 0, t)), t, sp.oo)
    t1_, dU = sp.symbols("t_1 DeltaU", **_POS)
    jump = sp.simplify(sp.integrate(sp.exp(-(Ra / La) * (t - r_)) * (-dU / Ra)
                                    * sp.DiracDelta(r_ - t1_), (r_, 0, t)))
    claim = ("(1) -> (2): 'the transient dynamics determined by L_a dI_a/dt decay to zero rapidly"
             " ... and can be ignored'")
    if not same:
        return [Row("(1) -> (2), L_a dropped", claim, FALSIFIED,
                    f"setting L_a = 0 in (1) gives q'' = {short(mech)}, not (2)'s "
                    f"{short(printed2)}")]
    return [Row(
        "(1) -> (2), L_a dropped", claim, CORRECTED,
        f"L_a = 0 in (1) gives I_a = {sp.sstr(Ia_qs)} and exactly (2) (identity). With L_a > 0 "
        f"the error y = I_a - I_a,qs solves (L_a/R_a) y' + y = -(L_a/R_a) I_a,qs' (dsolve: y = "
        f"{short(y, 90)}), so |y| <= {sp.sstr(kern)} sup|I_a,qs'|: negligible for a smooth u. "
        "But (30) switches u by 2 k2/theta^ each time s changes sign (sgn(s)): a jump DeltaU at "
        f"t1 gives y = {sp.sstr(jump)} (DiracDelta forcing), a torque deficit K_T DeltaU/R_a for "
        "about L_a/R_a after every switch: (2) does not hold uniformly along (30), and the ideal "
        "sliding s = 0 of Theorem 2 becomes a chattering layer of width ~ (K_T/J) (2 k2/theta^)"
        " (L_a/R_a)/R_a. Corrected hypothesis: a continuous u (Remark 5's sat(s)), or the current"
        " loop in the model"
    )]


def checks() -> list[Row]:
    """All rows of this module with the paper's definitions."""
    return (
        check_barbalat()
        + check_x20_carried()
        + check_projection()
        + check_gamma_projection()
        + check_before_window()
        + check_uniform_rate()
        + check_sigma_bibo()
        + check_ultimate_29()
        + check_tracking_errors()
        + check_inductance()
    )


__all__ = [
    "check_barbalat",
    "check_x20_carried",
    "check_projection",
    "check_before_window",
    "check_uniform_rate",
    "check_sigma_bibo",
    "check_ultimate_29",
    "check_tracking_errors",
    "check_inductance",
    "checks",
]
