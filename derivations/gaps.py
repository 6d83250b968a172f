"""Steps of sections III-IV that no equation check covers: the proofs' gaps.

Each check computes what it can (SymPy, or SciPy for a counterexample) and, where a
numerical experiment can probe the step, quotes a run of servolab's own ``simulate``
(:mod:`derivations.probes`; skipped with ``numeric=False`` or without servolab). Statuses:
``verified`` (closed, with the argument), ``corrected`` (closed by a named extra hypothesis),
``falsified`` (a counterexample), ``gap`` (the paper does not justify the step and
servolab cannot close it; the reason is given).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
import sympy as sp

from . import error_dynamics as ed
from . import filtered_regression as fr
from . import theorem2 as t2
from .core import (
    CORRECTED,
    EXAMPLE,
    FALSIFIED,
    GAP,
    UNVERIFIABLE,
    VERIFIED,
    Row,
    fn,
    freeze,
    fvec,
    inverse,
    is_zero,
    numeric_residual,
    short,
    svec,
    t,
)


def _probe(numeric: bool, func: Callable[[], dict]) -> dict | None:
    """Run a probe if asked to and servolab is importable; None otherwise."""
    if not numeric:
        return None
    from .crosscheck import servolab_available

    return func() if servolab_available() else None


_SKIPPED = " [numeric probe skipped: run with servolab]"


def _g(x: float) -> str:
    return f"{x:.3g}"


# ---------------------------------------------------------------------------------------
# circular boundedness of Psi / u
# ---------------------------------------------------------------------------------------


def unbounded_entries(Psi: sp.Matrix, signals: dict[str, sp.Expr]) -> list[int]:
    """Indices of entries of ``Psi`` that are unbounded in one of ``signals`` (limits at
    +-oo of each signal, the others fixed at generic values)."""
    out = []
    syms = {name: sp.Symbol(f"_{name}", real=True) for name in signals}
    for i, e in enumerate(Psi):
        e = e.xreplace({v: syms[n] for n, v in signals.items()})
        for s in syms.values():
            rest = {o: sp.Rational(1, 3) for o in syms.values() if o is not s}
            ex = e.xreplace(rest)
            if not ex.has(s):  # constant in this signal: its own value is the limit
                lims = [ex, ex]
            else:
                lims = [_limit(ex, s, lim) for lim in (sp.oo, -sp.oo)]
            if not all(lim.is_finite for lim in lims):
                out.append(i)
                break
    return out


def _limit(e: sp.Expr, x: sp.Symbol, to: sp.Expr) -> sp.Expr:
    """``limit(e, x, to)``, a sum term by term when every term's limit is finite (then the
    sum's limit is their sum; SymPy's limit of tanh(b1 x) - tanh(b2 x) at once is ten times
    slower); otherwise the limit of the whole."""
    if e.is_Add:
        parts = [sp.limit(a, x, to) for a in e.args]
        if all(p.is_finite for p in parts):
            return sp.Add(*parts)
    return sp.limit(e, x, to)


def check_circular(Psi: sp.Matrix | None = None, numeric: bool = True) -> list[Row]:
    """Lemma 1 and Theorems 1-2 assume Psi bounded; Psi holds u (and x2)."""
    d = ed.default_defs(2, 3)
    Psi = d.Psi(d.u).xreplace({d.phi1[0]: -d.x2, d.phi1[1]: -1}) if Psi is None else Psi
    # the section V entries of phi1, phi2 (8), as in row 'V (sim-a regressor)'
    b = sp.symbols("beta1:4", positive=True)
    Psi = Psi.xreplace(
        {
            d.phi2[0]: sp.tanh(b[0] * d.x2) - sp.tanh(b[1] * d.x2),
            d.phi2[1]: sp.tanh(b[2] * d.x2),
            d.phi2[2]: d.x2,
        }
    )
    bad = unbounded_entries(Psi, {"x2": d.x2, "u": d.u})
    # ||Delta|| <= ||Psi_f||_inf eps_N / l (row 'Lemma 1 bound') depends on sup ||Psi||
    pN, eN, ell = sp.symbols("PsifN eps_N l", positive=True)
    depends = sp.diff(pN * eN / ell, pN) != 0
    # (10) divides by theta^: its pole at theta^ = 0
    pole = is_zero(sp.limit(1 / d.control.subs(d.thh, sp.Symbol("_th")), sp.Symbol("_th"), 0))
    claim = (
        "Lemma 1: 'the regressor Psi and the NN error eps are all bounded', so ||Delta|| < "
        "eps_Nf; Theorem 2 then concludes 'u bounded' (for Theorem 1: row 'Thm 1: Psi bounded')"
    )
    if not bad or not depends:
        return [
            Row(
                "Lemma 1, Thm 2: Psi bounded",
                claim,
                VERIFIED,
                "every entry of Psi is bounded a priori (limits finite in x2 and u): no "
                "circularity",
            )
        ]
    names = ", ".join(f"Psi_{i + 1} = {sp.sstr(Psi[i])}" for i in bad)
    note = (
        "closed for Theorem 1 (row 'Thm 1: Psi bounded': the Gram bound makes gamma' free of "
        "sup||Psi||); Theorem 2 stays circular: its gain conditions k2 > eps_N + ||Delta'P1^-1 "
        "Psi|| and kappa > ||P1^-1 Gamma^-1 Delta*|| contain Psi (which holds u of (30)) and "
        "Psi_f (rows 'Thm 2, gain conditions', 'Thm 2, Delta* closed form'). As printed: "
        f"{names} are unbounded in x2 or u (limits), and eps_Nf = ||Psi_f||_inf "
        "eps_N/l (row 'Lemma 1 bound') grows with sup||Psi||, so the bound on Delta, hence gamma"
        " of (24) and the set Omega, assume the boundedness of u that Theorem 1 concludes from "
        "them; and u = bracket/theta^ of (10) has a pole at theta^ = 0"
        + (" (SymPy: 1/u -> 0 there)" if pole else "")
        + ", which no step of the proof excludes (the projection is mentioned after (21), not "
        "used in V'). A continuation argument would close it under extra hypotheses the paper "
        "does not state: theta^ >= theta_min > 0 (projection) and a small-gain condition on "
        "eps_N (the Delta-bound fed back through u must grow slower than the bound assumed)"
    )
    p = _probe(numeric, _circular_probes)
    if p is None:
        return [Row("Lemma 1, Thm 2: Psi bounded", claim, GAP, note + _SKIPPED)]
    runs, pole_p, proj = p["runs"], p["pole"], p["projection"]
    worst = ", ".join(f"{k} {_g(v['max_u'])}" for k, v in runs.items())
    gap_psi = max(v["max_psi"] - v["max_u"] for v in runs.values())
    t_hit = max(proj["t_bound_q0=1"], proj["t_bound_q0=2"])
    note += (
        f". Probes (fast engine): max|u| [V] along the paper's runs (15 s): {worst}; "
        f"max||Psi|| - max|u| <= {_g(gap_psi)} (the u entry dominates); sim-b/gradient sits on "
        f"its projection bound theta^ = {_g(runs['sim-b/gradient']['min_theta'])}. Outside: "
        f"sim-a, projection off, q(0) = {_g(pole_p['q0'])} rad: theta^ reaches 0 at t = "
        f"{pole_p['t_cross_0'] * 1e3:.2f} ms (steps 1e-5 and 1e-6 s: "
        f"{pole_p['t_cross_1'] * 1e3:.2f} ms) while the bracket of (10) is "
        f"{_g(pole_p['bracket_0'])} V ({_g(pole_p['bracket_1'])}): u has a pole (largest "
        f"sampled |u| before it {_g(pole_p['max_u_before_0'])}, {_g(pole_p['max_u_before_1'])}"
        f" V, growing with refinement). With the projection (theta_min = 0.1), q(0) = 1, 2 rad:"
        f" theta^ hits the bound within {t_hit * 1e3:.2g} ms and max|u| ~ "
        f"{_g(proj['max_u_q0=1'])}, {_g(proj['max_u_q0=2'])} V (20 ms, step 1e-5 s, sampled "
        "every 10 us): bounded, by |bracket|/theta_min"
    )
    return [Row("Lemma 1, Thm 2: Psi bounded", claim, GAP, note)]


def _circular_probes() -> dict:
    from . import probes

    return {
        "runs": probes.paper_runs(),
        "pole": probes.pole_probe(),
        "projection": probes.projection_probe(),
    }


# ---------------------------------------------------------------------------------------
# the NN's compact set; semiglobal
# ---------------------------------------------------------------------------------------


def section5_nn_error(Tf: sp.Expr | None = None) -> tuple[sp.Expr, sp.Symbol, dict]:
    """eps = x2' - Theta'Psi for section V's plant, regressor and Theta (f = Td = 0).

    Returns (eps as a function of x2, x2, the symbols)."""
    x2, u = sp.symbols("x2 u", real=True)
    J, KE, KT, Ra, Tl, Tc, B = sp.symbols("J K_E K_T R_a T_l T_c B", positive=True)
    b3 = sp.Symbol("beta3", positive=True)
    b1, b2 = sp.symbols("beta1 beta2", positive=True)
    K1, K2 = KT / Ra, KT * KE / Ra
    Tf = (
        Tc * sp.sign(x2) + B * x2
        if Tf is None
        else Tf.xreplace(
            {
                sp.Symbol("x2", real=True): x2,
                sp.Symbol("T_c", positive=True): Tc,
                sp.Symbol("B", positive=True): B,
            }
        )
    )
    x2dot = (K1 * u - K2 * x2 - Tl - Tf) / J  # (3) with f = Td = 0
    Psi = sp.Matrix([-x2, -1, -(sp.tanh(b1 * x2) - sp.tanh(b2 * x2)), -sp.tanh(b3 * x2), -x2, u])
    Theta = sp.Matrix([K2 / J, Tl / J, 0, Tc / J, B / J, K1 / J])
    eps = sp.simplify(x2dot - (Theta.T * Psi)[0, 0])
    return eps, x2, {"J": J, "Tc": Tc, "beta3": b3, "B": B}


def sup_abs_on_half_lines(eps: sp.Expr, x2: sp.Symbol) -> tuple[sp.Expr | None, list]:
    """``sup |eps(x2)|`` over ``x2 != 0`` when ``eps`` is monotone on each half-line (proved
    from the sign of its derivative): the larger end value (limits at 0 and at infinity).
    Returns (sup or None if a monotonicity is not proved or a limit is infinite, the limits)."""
    y = sp.Symbol("y", positive=True)
    ends, sup = [], sp.S.Zero
    for side in (1, -1):
        e = sp.simplify(eps.subs(x2, side * y))
        lims = [sp.limit(e, y, 0, "+"), sp.limit(e, y, sp.oo)]
        ends.append(lims)
        if not all(v.is_finite for v in lims):
            return None, ends
        slope = sp.factor(sp.diff(e, y).rewrite(sp.exp))
        if not (slope.is_positive or slope.is_negative or slope == 0):
            return None, ends
        sup = sp.Max(sup, *[sp.Abs(v) for v in lims])
    return sp.simplify(sup), ends


def check_compact_set(Tf: sp.Expr | None = None, numeric: bool = True) -> list[Row]:
    """Section V: does (7)-(8) need a compact set at all?  ``sup |eps|`` over R^2 computed."""
    eps, x2, sy = section5_nn_error(Tf)
    claim = (
        "(7)-(8): F(x) = W1'phi1 + eps and T_F = W2'phi2 hold over a compact set Omega with "
        "|eps| <= eps_N; nothing checks that x(t) stays in Omega (section V instance)"
    )
    sup, ends = sup_abs_on_half_lines(eps, x2)
    if sup is None:
        unbounded = not all(v.is_finite for lims in ends for v in lims)
        return [
            Row(
                "(7)-(8), NN compact set (V)",
                claim,
                FALSIFIED if unbounded else GAP,
                f"eps = x2' - Theta'Psi = {short(eps)}; limits at 0+, +oo and 0-, -oo {ends}: "
                + (
                    "unbounded on R^2: the approximation needs a compact set, whose invariance "
                    "the proofs do not show"
                    if unbounded
                    else "monotonicity on a half-line not proved: sup |eps| over R^2 not computed"
                ),
            )
        ]
    paper = is_zero(sup - sy["Tc"] / sy["J"]) is True
    form = sy["Tc"] / sy["J"] * (sp.tanh(sy["beta3"] * x2) - sp.sign(x2))
    shown = "(Tc/J)(tanh(beta3 x2) - sgn(x2))" if is_zero(eps - form) else short(eps)
    note = (
        f"eps = x2' - Theta'Psi simplifies to {shown} for every (x1, x2) (W1'phi1 = F exactly; "
        "alpha1 = 0); "
        f"it is monotone on x2 > 0 and on x2 < 0 (sign of d eps/dx2 proved) with end values "
        f"{ends} at 0+, +oo and 0-, -oo, so sup |eps| over R^2 = {sp.sstr(sup)}, not attained"
        + (": eps_N = Tc/J (0.7 in sim-a, 0.5 after sim-b's jump)" if paper else "")
        + ". In section V no compact set is needed and nothing has to stay in one"
    )
    p = _probe(numeric, _friction_probe)
    if p is not None:
        note += (
            f". Probe: max|eps| along sim-a (15 s, 1 ms samples) = {_g(p['max_eps'])} < "
            f"eps_N = {_g(p['eps_N'])}"
        )
    return [Row("(7)-(8), NN compact set (V)", claim, VERIFIED, note)]


def _friction_probe() -> dict:
    from . import probes

    return probes.friction_error_probe()


def check_semiglobal(phi1: sp.Matrix | None = None) -> list[Row]:
    """Theorems 1-2 claim semiglobal stability for the NN of (7): is Omega invariant?"""
    x1, x2 = sp.symbols("x1 x2", real=True)
    K2, J, Tl = sp.symbols("K2 J T_l", positive=True)
    c = sp.symbols("c1:3", real=True)
    w = sp.Symbol("w", positive=True)
    if phi1 is None:  # a Gaussian RBF node, the NN of the title (servolab's basis 'rbf')
        phi1 = sp.Matrix([sp.exp(-((x1 - c[0]) ** 2 + (x2 - c[1]) ** 2) / w**2)])
    W = sp.Matrix(sp.symbols(f"w1:{phi1.shape[0] + 1}", real=True))
    F = (-K2 * x2 - Tl) / J  # f = Td = 0
    eps = F - (W.T * phi1)[0, 0]
    # bounded for some ideal W? the growth rate lim eps/x2 must vanish, then eps must stay finite
    rate = sp.limit((eps / x2).subs(x1, 0), x2, sp.oo)
    unknowns = [w for w in W if rate.has(w)]
    fix = sp.solve(sp.numer(sp.together(rate)), unknowns, dict=True) if unknowns else []
    if fix:
        eps = eps.subs(fix[0])
    lim = sp.limit(eps.subs(x1, 0), x2, sp.oo)
    claim = (
        "Theorems 1-2: 'the system is semiglobally stable' with the NN (7) valid over a "
        "compact set Omega"
    )
    if lim.is_finite:
        return [
            Row(
                "Thm 1-2, semiglobal",
                claim,
                VERIFIED,
                f"eps = F - W1'phi1 stays bounded as x2 -> oo (limit {lim}): the approximation "
                "holds globally for this basis and no invariance of Omega is needed",
            )
        ]
    return [
        Row(
            "Thm 1-2, semiglobal",
            claim,
            GAP,
            f"for RBF nodes phi1 = exp(-|x - c|^2/w^2), eps = F - W1'phi1 -> {lim} as x2 -> oo "
            f"whatever the weights (SymPy limit of eps/x2: {rate}): the approximation, hence "
            "|eps| <= eps_N, holds only on Omega. The proofs "
            "never show that x(t) stays in Omega: that needs the sublevel set {V <= V(0) + "
            "gamma/mu~} "
            "(which bounds s, hence e1, e2, x) to map into Omega, while gamma' = eps_N^2/(2k1) + "
            "kappa eps_N^2/(2l) grows with eps_N(Omega) only (row 'Thm 1, Psi-free bound "
            "(Gram)'; no sup||Psi||), and Lemma 2's window T0 and sigma1 must be uniform over the "
            "set of initial states, which nothing shows; and 'semiglobal' is not "
            "defined (which gains or NN size are chosen after the set of initial states). servolab "
            "cannot close this in general; for section V's basis the question does not arise (row "
            "'(7)-(8), NN compact set (V)')",
        )
    ]


# ---------------------------------------------------------------------------------------
# gain conditions of Theorem 2
# ---------------------------------------------------------------------------------------


def check_gain_conditions(Psi_u: Callable | None = None, numeric: bool = True) -> list[Row]:
    """k2 > eps_N + ||Delta'P1^-1 Psi|| and kappa > ||P1^-1 Gamma^-1 Delta*||: do gains exist?"""
    d = ed.default_defs(1, 1)
    Psi = d.Psi(d.control_ft) if Psi_u is None else Psi_u(d)
    a = fvec("a", Psi.shape[0])  # a = P1^-1 Delta (generic)
    lhs = (a.T * Psi)[0, 0]
    slope = sp.diff(lhs, d.k2).xreplace({d.s: sp.Symbol("s")})
    linear = is_zero(sp.diff(lhs, d.k2, 2)) is True
    claim = (
        "Theorem 2: 'we can set large gains k2 > eps_N + ||Delta'P1^-1 Psi|| and kappa > "
        "||P1^-1 Gamma^-1 Delta*||' (Delta* = -P1^-1 P1' P1^-1 Delta + P1^-1 Delta')"
    )
    if slope == 0:
        return [
            Row(
                "Thm 2, gain conditions",
                claim,
                CORRECTED,
                "the thresholds do not depend on k2 through Psi; they are finite under the "
                "hypotheses sup||Psi|| < oo (row 'Lemma 1, Thm 2: Psi bounded') and "
                "lambda_min(P1) >= sigma1 (PE)",
            )
        ]
    dvf, sigma_f, _, vd_f = _filippov_vdot()
    dk2 = sp.diff(vd_f, dvf.k2).xreplace({sigma_f: sp.sign(dvf.s)})
    exact_k2 = is_zero_sn_k2(dk2, dvf)
    note = (
        f"implicit in k2: Psi holds u of (30), so Delta'P1^-1 Psi = A + b k2 with b = "
        f"d/dk2 = {short(slope)} (a = P1^-1 Delta; linear in k2: {linear}); k2 > eps_N + "
        "|A + b k2| holds for every large k2 only if |b| < 1 (for |b| > 1 it fails for all large"
        " k2), i.e. 'large gains' need sup_t |(P1^-1 Delta)_p|/|theta^| < 1, a hypothesis the "
        "paper does not state (the Gram bound ||P1^-1 Delta|| <= eps_N/sqrt(l sigma1), row 'Thm"
        " 1, Psi-free bound (Gram)', gives it when eps_N/sqrt(l sigma1) < theta_min); with "
        "Delta* = -P1^-1 Psi_f (Psi_f'P1^-1 Delta + eps_f) (row 'Thm 2, Delta* closed form') the"
        " kappa threshold scales as 1/sigma1^2, which explains the sup kappa* below; and A, b, "
        "Delta*, P1^-1 are functions of the "
        "trajectory the gains produce (u, hence Psi_f, P1, Delta), so 'set large gains' "
        "presumes bounds uniform in the gains, which the paper does not show and servolab "
        "cannot. In section V the thresholds do not exist: P1 is singular at every t (row 'V "
        "(sim-a regressor)'), so P1^-1 and Delta* are undefined for any gains. Exactly: "
        "along (30)-(32), dV'/dk2 = -|s| (1 + (P1^-1 Delta)_p/theta^) (identity, n = 2: "
        f"{exact_k2}), so a larger k2 lowers V' wherever (P1^-1 Delta)_p/theta^ > -1: a repaired"
        " proof needs only (P1^-1 Delta)_p/theta^ >= -1 + m for a margin m > 0 (the two-sided "
        "|b| < 1 above is what the printed triangle-inequality step asks)"
    )
    p = _probe(numeric, _gain_probe)
    if p is None:
        return [Row("Thm 2, gain conditions", claim, GAP, note + _SKIPPED)]
    g, g3 = p["paper"], p["kappa1000"]
    note += (
        f". Probe, sim-a with the reduced basis (merged column; P1 > 0: lambda_min >= "
        f"{_g(g['min_lambda_P1'])} on [0.5, 5] s), (30)/(31), the paper's k2 = 1, kappa = 10:"
        f" sup k2* = {_g(g['sup_k2_star'])} < k2 (eps_N = 0.7), but sup kappa* = "
        f"{_g(g['sup_kappa_star'])} (median {_g(g['median_kappa_star'])}; violated "
        f"{100 * g['share_kappa_violated']:.1f}% of the time, worst at t = "
        f"{_g(g['t_sup_kappa'])} s next to a velocity reversal, qdot = "
        f"{_g(g['qdot_at_sup'])}); with kappa = 1000: sup kappa* = "
        f"{_g(g3['sup_kappa_star'])}, violated {100 * g3['share_kappa_violated']:.1f}%: the "
        "paper's own gains break the condition, a kappa ~ 1e4 might meet it along this run"
    )
    return [Row("Thm 2, gain conditions", claim, GAP, note)]


def is_zero_sn_k2(dk2: sp.Expr, d: t2.Thm2Defs) -> bool:
    """Is ``dk2 = -|s| (1 + (P1^-1 Delta)_p/theta^)`` (sgn(s) = +-1, ``||H1||^2 = H1'H1``)?"""
    return t2.is_zero_sn(dk2 + sp.Abs(d.s) * _u_factor(d), d)


def _gain_probe() -> dict:
    from . import probes

    return {"paper": probes.gain_thresholds(), "kappa1000": probes.gain_thresholds(kappa=1000.0)}


# ---------------------------------------------------------------------------------------
# solutions of the discontinuous laws (30)/(31)
# ---------------------------------------------------------------------------------------


def filippov_defs(n: int = 2, u_in_psi: bool = True) -> tuple[t2.Thm2Defs, sp.Symbol, sp.Matrix]:
    """Theorem 2's definitions with sgn(s) replaced by a free sigma and H1/||H1|| by a free
    vector b: the elements of the Filippov set-valued map where s = 0 or H1 = 0.

    With ``u_in_psi`` the last regressor entry is the control (30), ``u = u0 - k2 sigma/theta^``
    (``theta^`` the last estimate, ``u0`` the rest of (30)): the multiplier enters Psi too."""
    d = t2.default_defs(n)
    sigma = sp.Symbol("sigma", real=True)
    bvec = fvec("b", n)
    Tt = d.Theta_t
    Psi = d.Psi.copy()
    if u_in_psi:
        Psi[n - 1] = fn("u0") - d.k2 * sigma / d.Theta_hat[n - 1]
    d = t2.mutate(
        d,
        Psi=Psi,
        sdot=-d.k1 * d.s - d.k2 * sigma + (Tt.T * Psi)[0, 0] + d.eps,
        law=d.Gamma * (Psi * d.s - d.kappa * d.P1.T * bvec),
    )
    return d, sigma, bvec


def _u_factor(d: t2.Thm2Defs) -> sp.Expr:
    """``1 + (P1^-1 Delta)_p / theta^``: how u of (30) in Psi scales the k2 terms of V'."""
    a = inverse(d.P1) * d.Delta
    return 1 + a[d.n - 1] / d.Theta_hat[d.n - 1]


@functools.lru_cache(maxsize=1)
def _filippov_vdot() -> tuple:
    """V' of (34) along the Filippov elements with u in Psi (n = 2), computed once."""
    d, sigma, bvec = filippov_defs(2)
    return d, sigma, bvec, t2.vdot(d)


def _vanishes_on(coeff: sp.Matrix, d: t2.Thm2Defs, zero: str) -> bool:
    """Does ``coeff`` vanish where s = 0 (``zero='s'``) or where H1 = 0 (``'H1'``)? Checked at
    random points with the frozen values (derivatives as free symbols)."""
    rng = np.random.default_rng(7)
    frozen, back = freeze(sp.Matrix(coeff))
    syms = sorted(frozen.free_symbols, key=sp.default_sort_key)
    for _ in range(4):
        vals = {s: sp.Rational(int(rng.integers(-20, 21)), 7) for s in syms}
        if zero == "s":
            vals.update({s: 0 for s in syms if back.get(s) == d.s})
        else:  # choose Delta = P1 Theta~ so that H1 = -P1 Theta~ + Delta = 0
            value = {back.get(s, s): v for s, v in vals.items()}
            for i in range(d.n):
                target = sum(
                    d.P1[i, j].xreplace(value) * d.Theta_t[j].xreplace(value) for j in range(d.n)
                )
                for s in syms:
                    if back.get(s) == d.Delta[i]:
                        vals[s] = sp.nsimplify(target)
        try:
            vv = [sp.nsimplify(sp.sympify(e).xreplace(vals)) for e in frozen]
        except ZeroDivisionError:
            continue
        if any(v.has(sp.nan, sp.zoo) for v in vv):  # a pole (a random 0 in a denominator)
            continue
        if any(v != 0 for v in vv):
            return False
    return True


def check_filippov(defs: tuple | None = None, numeric: bool = True) -> list[Row]:
    """(30)/(31) in the sense of Filippov: does (35) hold for every element of the set?"""
    if defs is None:
        d, sigma, bvec, V_dot = _filippov_vdot()
    else:
        d, sigma, bvec = defs
        V_dot = t2.vdot(d)
    c_sigma = sp.Matrix([sp.diff(V_dot, sigma)])
    c_b = sp.Matrix([sp.diff(V_dot, bi) for bi in bvec])
    u_term = d.Psi.has(sigma)
    expected_sigma = -d.k2 * d.s * (_u_factor(d) if u_term else 1)
    exact = (is_zero(c_sigma[0] - expected_sigma) is True
             and is_zero(c_b + d.kappa * d.H1) is True)
    on_sets = _vanishes_on(c_sigma, d, "s") and _vanishes_on(c_b, d, "H1")
    claim = (
        "(30) has sgn(s), (31) has P1'H1/||H1|| (undefined at H1 = 0): in which sense do "
        "solutions exist, and does the finite-time argument (35)-(36) survive it?"
    )
    if not on_sets:
        return [
            Row(
                "Thm 2, solutions of (30)/(31)",
                claim,
                FALSIFIED,
                f"dV/dt depends on the set-valued part where it is set-valued: dV'/dsigma = "
                f"{short(c_sigma[0])}, dV'/db = {short(list(c_b))} do not vanish at s = 0 / "
                "H1 = 0",
            )
        ]
    note = (
        "Filippov: the closed loop's right-hand side is measurable and locally bounded where "
        "theta^ != 0 (sgn, "
        "the unit vector and the plant's Tc sgn(x2) are bounded), so Filippov solutions exist "
        "(Filippov 1988, sec. 7), not necessarily unique. Their set-valued map is "
        "contained in the one with sgn(s) -> sigma in [-1, 1] at s = 0 and H1/||H1|| -> b, "
        "||b|| <= 1 at H1 = 0 (Paden and Sastry 1987, the calculus of F[.]; Shevitz and Paden 1994 "
        "for smooth V), sigma entering both s' (32) and Psi_p = u of (30), which holds "
        "-k2 sigma/theta^; the plant's friction "
        "only moves eps inside [-eps_N, eps_N]. With V of (34) smooth where P1 is invertible, "
        "dV/dt along (32), (31) has dV'/dsigma = "
        + ("-k2 s (1 + (P1^-1 Delta)_p/theta^)" if u_term else short(c_sigma[0]))
        + f" and dV'/db = -kappa H1 (identities: {exact}, n = {d.n}): both vanish exactly on "
        "the sets where the map is set-valued,"
        " so every element of the set-valued derivative obeys (35) and V'(t) <= -mu~1 sqrt(V)"
        " a.e. along every Filippov solution; V is absolutely continuous, the comparison "
        "argument of row '(36) settling time' applies: the finite-time claim survives "
        "(verified under Theorem 2's hypotheses: P1 invertible, theta^ != 0, and the gain "
        "conditions, see the rows on P1 and the gains)"
    )
    p = _probe(numeric, _regularisation_probe)
    if p is not None:
        note += (
            f". servolab integrates the regularised laws (sat(s/{_g(p['width'])}), "
            f"sqrt(||H1||^2 + {_g(p['delta'])}^2)), which are not finite-time: along sim-a "
            f"over [1, 15] s min||H1|| = {_g(p['min_normH1'])} (median "
            f"{_g(p['median_normH1'])}), max|s| = {_g(p['max_abs_s'])}: convergence to a "
            "boundary layer, not to 0"
        )
    return [Row("Thm 2, solutions of (30)/(31)", claim, VERIFIED, note)]


def _regularisation_probe() -> dict:
    from . import probes

    return probes.regularisation_probe()


# ---------------------------------------------------------------------------------------
# BIBO of (29) when P1 is only positive semidefinite
# ---------------------------------------------------------------------------------------


def bibo_run(
    psi: Callable[[float], float],
    t_end: float | tuple[float, ...],
    kappa_gamma: float = 1.0,
    gamma: float = 1.0,
    ell: float = 1.0,
    k: float = 1e-3,
) -> float | list[float]:
    """Scalar (13), (14), (29) with s = 1, Delta = 0 and regressor ``psi(t)``: Theta~(t_end)
    (a list for a tuple of times, from one run).

    Theta~' = -kappa Gamma P1 Theta~ - Gamma Psi s, P1' = -l P1 + Psi_f^2, k Psi_f' + Psi_f = Psi.
    """

    def rhs(tt, y):
        psif, P1, th = y
        return [(psi(tt) - psif) / k, -ell * P1 + psif**2, -kappa_gamma * P1 * th - gamma * psi(tt)]

    from scipy.integrate import solve_ivp  # here: scipy.integrate costs 0.7 s to import

    times = t_end if isinstance(t_end, tuple) else (t_end,)
    sol = solve_ivp(rhs, (0.0, max(times)), [0.0, 0.0, 0.0], method="LSODA", rtol=1e-9,
                    atol=1e-12, t_eval=sorted(times))
    out = [float(v) for v in sol.y[2]]
    return out if isinstance(t_end, tuple) else out[0]


def bibo_certificate(psi: sp.Expr, kappa_gamma: sp.Expr = 1, gamma: sp.Expr = 1,
                     ell: sp.Expr = 1) -> tuple[sp.Expr | None, str]:
    """A certified lower bound on |Theta~(t)| of :func:`bibo_run`'s system, or None.

    With Theta~(0) = 0, Theta~(t) = -int_0^t e^{-kappa Gamma (A(t) - A(r))} Gamma Psi(r) dr,
    A' = P1. If Psi >= 0 and int_0^oo Psi^2 < oo, then 0 <= A(t) - A(r) <= int_0^oo P1 =
    (1/l) int_0^oo Psi_f^2 <= (1/l) int_0^oo Psi^2 (P1(0) = 0; the filter 1/(ks+1) has
    L2 gain 1), so |Theta~(t)| >= Gamma e^{-kappa Gamma int Psi^2/l} int_0^t Psi: unbounded
    when int_0^oo Psi = oo. Returns (bound as a function of t or None, reason)."""
    x = sp.Symbol("t", positive=True)
    psi = psi.subs(t, x)
    negative = sp.solveset(psi < 0, x, sp.Interval(0, sp.oo))
    if negative != sp.S.EmptySet:
        return None, f"Psi < 0 on {negative}: the sign argument does not apply"
    i2 = sp.integrate(psi**2, (x, 0, sp.oo))
    if not i2.is_finite:
        return None, f"int_0^oo Psi^2 = {sp.sstr(i2)}: the excitation is not integrable"
    i1 = sp.integrate(psi, (x, 0, sp.oo))
    if i1 != sp.oo:
        return None, f"int_0^oo Psi = {sp.sstr(i1)} is finite: no growth forced"
    r_ = sp.Symbol("r", positive=True)
    bound = gamma * sp.exp(-kappa_gamma * i2 / ell) * sp.integrate(psi.subs(x, r_), (r_, 0, x))
    return sp.simplify(bound), (f"Psi >= 0, int_0^oo Psi^2 = {sp.sstr(i2)}, int_0^oo Psi = oo")


def check_bibo(psi: sp.Expr | None = None) -> list[Row]:
    """(29): 'Theta~ is BIBO' with P1 only PSD (not PE): a certified counterexample.

    ``psi`` (an expression in ``t``, default ``1/(1 + t)``) is the regressor. Unboundedness is
    certified (:func:`bibo_certificate`), never read from growth per decade: a run that grows
    without a certificate is ``unverifiable``, one that does not is an ``example``."""
    psi = 1 / (1 + t) if psi is None else sp.sympify(psi)
    times = (1e2, 1e3, 1e4)
    f = sp.lambdify(t, psi, "math")
    vals = [abs(v) for v in bibo_run(lambda x: float(f(x)), times)]
    run = (f"LSODA (p = 1, s = 1, Delta = 0, kappa Gamma = Gamma = l = 1, k = 1e-3): |Theta~| = "
           f"{', '.join(_g(v) for v in vals)} at t = 1e2, 1e3, 1e4")
    claim = (
        "III-C: (29) has 'a similar forgetting factor kappa Gamma P1 Theta~ as the "
        "sigma-modification (28) ... such that the error Theta~ is also BIBO' (bounded s, "
        "Delta => bounded Theta~), stated with no excitation hypothesis on P1"
    )
    bound, why = bibo_certificate(psi)
    if bound is not None:
        x = sp.Symbol("t", positive=True)
        lows = [float(bound.subs(x, T)) for T in times]
        consistent = all(lo <= v * (1 + 1e-6) for lo, v in zip(lows, vals, strict=True))
        return [Row(
            "(29) BIBO, P1 only PSD", claim, FALSIFIED,
            f"certified counterexample: Psi(t) = {sp.sstr(psi)} is bounded, P1(t) > 0 for t > 0 "
            f"but not PE; {why}, so |Theta~(t)| >= {sp.sstr(bound)} -> oo (A(t) - A(r) <= "
            "int_0^oo P1 <= (1/l) int_0^oo Psi^2: P1(0) = 0, the filter's L2 gain is 1; "
            f"SymPy integrals). {run}, above the bound {', '.join(_g(v) for v in lows)}: "
            f"{consistent}. Log growth: a growth-per-decade test calls this bounded. BIBO "
            "holds when lambda_min(P1) >= sigma1 > 0 (exponential stability, Theorem 1's "
            "setting); in section V P1 has an exact null direction instead (next row)",
        )]
    ratios = [vals[i + 1] / vals[i] for i in range(2)]
    if all(q > 2.0 for q in ratios):
        return [Row("(29) BIBO, P1 only PSD", claim, UNVERIFIABLE,
                    f"Psi = {sp.sstr(psi)}: {run} (ratios {[_g(q) for q in ratios]} per decade) "
                    f"grows, but no certificate ({why}): a finite run proves neither")]
    return [Row("(29) BIBO, P1 only PSD", claim, EXAMPLE,
                f"Psi = {sp.sstr(psi)}: {run}: this input is not a counterexample (no "
                f"certificate of growth: {why}); it proves no boundedness")]


def check_null_direction(identical: bool = True, numeric: bool = True) -> list[Row]:
    """Section V: P1 v = 0 with v = e1 - e5; what (21), (25), (31) do in that direction.

    ``identical``: Psi_5 = Psi_1 (section V: both -x2); then Psi_f, P1 (14) and Delta (18)
    repeat row/entry 1 in row/entry 5. ``False`` lets column 5 differ.
    """
    n = 6

    def m(i: int) -> int:
        return 0 if (identical and i == 4) else i

    G = sp.diag(*sp.symbols(f"g1:{n + 1}", positive=True))
    Psi = sp.Matrix([fn(f"Psi_{m(i)}") for i in range(n)])
    Delta = sp.Matrix([fn(f"D_{m(i)}") for i in range(n)])
    P1 = sp.Matrix(n, n, lambda i, j: fn(f"P_{min(m(i), m(j))}{max(m(i), m(j))}"))
    Theta, Thh = svec("Th", n), fvec("Thh", n)
    v = sp.Matrix([1, 0, 0, 0, -1, 0])
    s, kappa = sp.Symbol("s", real=True), sp.Symbol("kappa", positive=True)
    H1 = -P1 * (Theta - Thh) + Delta
    nH = sp.sqrt((H1.T * H1)[0, 0])
    laws = {
        "(21)": G * (Psi * s - kappa * H1),
        "(25)": G * Psi * s,
        "(31)": G * (Psi * s - kappa * P1.T * H1 / nH),
    }
    # Theta~' = -Theta^': d/dt v'Gamma^-1 Theta~ = -v'Gamma^-1 Theta^'
    rates = {k: (-(v.T * inverse(G)) * law)[0, 0] for k, law in laws.items()}
    # a random point decides "not zero" fast; SymPy proves zero
    conserved = all(numeric_residual(r, trials=2)[0] < 1e-12 and is_zero(r) for r in rates.values())
    claim = (
        "section V (P1 (e1 - e5) = 0 at every t, row 'V (sim-a regressor)'): what do (29) "
        "and the laws do in the null direction?"
    )
    if not conserved:
        return [
            Row(
                "(29) in section V, null direction",
                claim,
                FALSIFIED,
                f"d/dt v'Gamma^-1 Theta~ = {short(rates)} is not 0: the null direction drifts",
            )
        ]
    note = (
        "d/dt (v'Gamma^-1 Theta~) = -v'Psi s + kappa v'(P1 Theta~ - Delta) [(21)], -v'Psi s "
        "[(25)], -v'Psi s + kappa v'P1'H1/||H1|| [(31)] all simplify to 0 (Gamma diagonal, "
        "Psi_1 = Psi_5 so rows 1 and 5 of P1 and Delta coincide): c = Theta~1/G11 - "
        "Theta~5/G55 is conserved, so Theta~ is bounded in that direction (no BIBO needed) but "
        "never converges there unless c(0) = 0: the split of K2/J + a3/J is fixed by Gamma and "
        "Theta^(0)"
    )
    p = _probe(numeric, _null_probe)
    if p is not None:
        note += (
            f". Probe (sim-a, 15 s): c(0) = {_g(p['proposed_start'])} (Theta~1(0)/25 = 2/25 = "
            f"Theta~5(0)/10 = 0.8/10: the paper's Gamma and Theta^(0) make the true split the "
            f"conserved one), drift max|c(t) - c(0)| = {_g(p['proposed_drift'])} [(21)], "
            f"{_g(p['gradient_drift'])} [(25)], {_g(p['finite-time_drift'])} [(31)]"
        )
    return [Row("(29) in section V, null direction", claim, VERIFIED, note)]


def _null_probe() -> dict:
    from . import probes

    return probes.null_direction_probe()


# ---------------------------------------------------------------------------------------
# Theorem 2: V(0) and the name T_d
# ---------------------------------------------------------------------------------------


def check_v0_and_td(
    filt: fr.FilterDefs | None = None,
    settling: str = ed.PRINTED_SETTLING,
    numeric: bool = True,
) -> list[Row]:
    """V(0) of (34) needs P1(0)^-1; T_d names both a torque and the settling time.

    ``settling`` is the printed sentence that names the settling time; the clash is read
    from the printed text of (1)-(3) (:func:`derivations.error_dynamics.settling_name_clash`),
    not from this package's own symbols."""
    from .core import solve_linear_ode

    f = fr.default_defs(2) if filt is None else filt
    P0 = (
        sp.Matrix(
            f.p,
            f.p,
            lambda i, j: solve_linear_ode(
                f.ell, sp.expand(f.P1_dot[i, j] + f.ell * f.P1[i, j]), f.P10[i, j]
            ),
        )
        .subs(t, 0)
        .doit()
    )
    singular = P0.det() == 0
    clash = sorted(ed.settling_name_clash(settling=settling))
    claim = (
        "Theorem 2: H1 = 0 in the finite time T_d = 2 sqrt(V(0))/mu~1, V of (34) = s^2/2 + "
        "H1'P1^-1 Gamma^-1 P1^-1 H1/2"
    )
    parts = []
    if singular:
        parts.append(
            f"(14) gives P1(0) = {P0.tolist()}, so V(0) needs the inverse of a singular "
            "matrix (P1^-1 H1 = -Theta~ + P1^-1 Delta exists only where P1 is "
            "invertible): corrected hypothesis: start the argument at a t0 with "
            "lambda_min(P1(t)) >= sigma1 for all t >= t0 (Lemma 2's window) and read "
            "T = t0 + 2 sqrt(V(t0))/mu~1"
        )
    if clash:
        parts.append(
            f"{', '.join(clash)} also names a quantity of the printed (1)-(3) (the disturbance "
            "torque, which enters x2' in (3)): rename the settling time, e.g. T_s"
        )
    if not parts:
        return [
            Row(
                "Thm 2, V(0) and T_d",
                claim,
                VERIFIED,
                f"P1(0) = {P0.tolist()} is invertible and the printed settling-time name is "
                "not used in (1)-(3)",
            )
        ]
    note = "; ".join(parts)
    p = _probe(numeric, _v0_probe)
    if p is not None:
        note += (
            f". Probe: in sim-a lambda_min/lambda_max of P1 <= {_g(p['max_ratio_sim_a'])} at "
            "every sample, so V of (34) is not defined at any t0 and the settling time "
            "cannot be evaluated for the paper's own run; with the reduced basis "
            f"lambda_min(P1) = {_g(p['lambda_min_reduced_t=0.01'])}, "
            f"{_g(p['lambda_min_reduced_t=0.1'])}, {_g(p['lambda_min_reduced_t=0.5'])}, "
            f"{_g(p['lambda_min_reduced_t=1'])} at t = 0.01, 0.1, 0.5, 1 s: t0 depends on "
            "the run and on the sigma1 chosen"
        )
    return [Row("Thm 2, V(0) and T_d", claim, CORRECTED, note)]


def _v0_probe() -> dict:
    from . import probes

    return probes.p1_singularity_probe()


def compiled_loop(index: int) -> list[Row]:
    """A piece of this section with no rows: the probes' fast-engine loop ``index``
    compiled or loaded (:func:`derivations.probes.compile_loop`)."""
    from . import probes

    probes.compile_loop(index)
    return []


def checks_symbolic_first(numeric: bool = True) -> list[Row]:
    """The first rows of :func:`checks` (Psi/u, compact set): a piece that
    ``derivations.report`` runs beside :func:`checks_rest`, after the pieces that compile
    the fast-engine loops their probes run (:func:`compiled_loop`)."""
    return check_circular(numeric=numeric) + check_compact_set(numeric=numeric)


def checks_rest(numeric: bool = True) -> list[Row]:
    """The other rows of :func:`checks` (semiglobal, gains, Filippov, BIBO, null direction,
    V(0))."""
    return (
        check_semiglobal()
        + check_gain_conditions(numeric=numeric)
        + check_filippov(numeric=numeric)
        + check_bibo()
        + check_null_direction(numeric=numeric)
        + check_v0_and_td(numeric=numeric)
    )


def checks(numeric: bool = True) -> list[Row]:
    """All rows of this module (numeric probes with servolab when ``numeric``)."""
    return checks_symbolic_first(numeric) + checks_rest(numeric)


__all__ = [
    "unbounded_entries",
    "check_circular",
    "section5_nn_error",
    "sup_abs_on_half_lines",
    "check_compact_set",
    "check_semiglobal",
    "check_gain_conditions",
    "filippov_defs",
    "check_filippov",
    "bibo_run",
    "check_bibo",
    "check_null_direction",
    "check_v0_and_td",
    "compiled_loop",
    "checks_symbolic_first",
    "checks_rest",
    "checks",
]
