"""Lemma 2 (19)-(20), the excitation assumption, and the paper's own regressor.

What can be checked symbolically is checked (the integrand, the split of the integral, the
kernel bounds, the algebra from (19) to (20), the filter step from ``Psi_f`` PE to ``Psi``
PE); the matrix inequalities (19)-(20) are also put to a numerical falsification search
over random filtered regressors.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import sympy as sp

from . import filtered_regression as fr
from .core import (
    CORRECTED,
    EXAMPLE,
    FALSIFIED,
    UNVERIFIABLE,
    VERIFIED,
    Row,
    ddt,
    fn,
    is_zero,
    judge_equal,
    r,
    short,
    solve_linear_ode,
    svec,
    t,
)
from .falsify import search

l_, T_ = sp.symbols("l T", positive=True)
tau = sp.Symbol("tau", real=True)


def check_integrand(defs: fr.FilterDefs | None = None) -> list[Row]:
    """Proof of Lemma 2 writes ``Psi_f' Psi_f`` (a scalar) for ``P1``'s integrand."""
    d = defs if defs is not None else fr.default_defs(2)
    p = d.p
    printed = (d.Psif.T * d.Psif)
    corrected = d.Psif * d.Psif.T
    sol = sp.Matrix(p, p, lambda i, j: solve_linear_ode(
        d.ell, sp.expand(d.P1_dot[i, j] + d.ell * d.P1[i, j]), d.P10[i, j]))
    as_printed = sp.Matrix(p, p, lambda i, j: sp.Integral(
        sp.exp(-d.ell * (t - r)) * (printed[0, 0] * (1 if i == j else 0)).subs(t, r), (r, 0, t)))
    as_fixed = sp.Matrix(p, p, lambda i, j: sp.Integral(
        sp.exp(-d.ell * (t - r)) * corrected[i, j].subs(t, r), (r, 0, t)))
    ok_fixed = is_zero(sol - as_fixed)
    ok_printed = is_zero(sol - as_printed)
    claim = "P1 = int_0^t e^{-l(t-tau)} Psi_f'(tau) Psi_f(tau) dtau >= sigma I (proof of Lemma 2)"
    eq = "Lemma 2 proof, (19), (20)"  # one name whatever the verdict
    if ok_printed:
        return [Row(eq, claim, VERIFIED, "printed integrand reproduces (14)")]
    if ok_fixed:
        return [Row(eq, claim, CORRECTED,
                    f"Psi_f'Psi_f has shape {printed.shape}, P1 has shape {(p, p)}; even read as "
                    "Psi_f'Psi_f I it is not the solution of (14). Corrected: Psi_f Psi_f' "
                    "(outer product), which reproduces (14)/(16) exactly (dsolve); the same "
                    "misprint runs through (19) and (20)")]
    return [Row(eq, claim, FALSIFIED, "neither integrand reproduces (14)")]


def check_p1_at_zero(defs: fr.FilterDefs | None = None) -> list[Row]:
    """``lambda_min(P1(t)) > sigma1`` cannot hold at ``t = 0``."""
    d = defs if defs is not None else fr.default_defs(2)
    p = d.p
    sol = sp.Matrix(p, p, lambda i, j: solve_linear_ode(
        d.ell, sp.expand(d.P1_dot[i, j] + d.ell * d.P1[i, j]), d.P10[i, j]))
    P0 = sol.subs(t, 0).doit()
    eig0 = list(P0.eigenvals())
    claim = ("lambda_min(P1) > sigma1 > 0 (Lemma 2), used for all t >= 0 in (24) and (33)-(36)")
    if P0 == sp.zeros(p, p):
        return [Row("Lemma 2 / Thm 1-2", claim, CORRECTED,
                    f"solving (14) gives P1(0) = 0 (eigenvalues {eig0}), so the bound fails on "
                    "[0, T): holds only for t >= T (the excitation window of (20)); (24) and "
                    "Theorem 2's V (34), which needs P1^-1, apply from then on, and T of (36) "
                    "counts from there")]
    return [Row("Lemma 2 / Thm 1-2", claim, VERIFIED, f"P1(0) = {short(P0)}")]


def check_eq19_symbolic() -> tuple[bool, str]:
    """The split of the integral and the two kernel bounds used in (19)."""
    g = fn("g", tau)
    tt = sp.Symbol("t", positive=True)
    split = (sp.Integral(g, (tau, 0, tt)) - sp.Integral(g, (tau, 0, tt - T_))
             - sp.Integral(g, (tau, tt - T_, tt)))
    # split(t) has zero derivative (Leibniz) and vanishes at t = T
    ok_split = sp.simplify(sp.diff(split, tt)) == 0 and sp.simplify(split.subs(tt, T_)) == 0
    head = sp.integrate(sp.exp(-l_ * (tt - tau)), (tau, 0, tt - T_))
    gap = sp.simplify(sp.exp(-l_ * T_) / l_ - head)
    ok_head = bool(gap.is_positive)
    # on [t-T, t]: e^{-l(t-tau)} is increasing in tau, from e^{-lT} to 1
    kernel = sp.exp(-l_ * (tt - tau))
    ok_kernel = (sp.simplify(sp.diff(kernel, tau)).is_positive
                 and sp.simplify(kernel.subs(tau, tt)) == 1
                 and sp.simplify(kernel.subs(tau, tt - T_) - sp.exp(-l_ * T_)) == 0)
    v = svec("v", 2)
    ev = (v * v.T).eigenvals()
    ok_rank1 = set(ev) == {0, sp.expand((v.T * v)[0, 0])} or is_zero(
        sp.Matrix([sum(ev) - (v.T * v)[0, 0]]))
    ok = bool(ok_split and ok_head and ok_kernel and ok_rank1)
    return ok, (f"split of the integral (derivative 0, zero at t = T); int_0^(t-T) e^(-l(t-tau))"
                f" dtau = {sp.sstr(head)} <= e^(-lT)/l (gap {sp.sstr(gap)} > 0); e^(-l(t-tau)) "
                "rises from e^(-lT) to 1 on [t-T, t]; eig(Psi_f Psi_f') = {0, ||Psi_f||^2}")


# ---------------------------------------------------------------------------------------
# numerical search over random filtered regressors
# ---------------------------------------------------------------------------------------


def _signal_sampler(p: int, K: int = 3) -> tuple[Callable[[np.ndarray], dict], int]:
    """``z`` -> a random smooth ``Psi_f`` (sum of ``K`` sinusoids per entry), ``l``, ``T``,
    ``t``, sampled on a grid."""

    def sampler(z: np.ndarray) -> dict:
        z = np.asarray(z, dtype=float)
        ell = 0.05 + 5.0 / (1 + np.exp(-z[0]))
        T = 0.1 + 3.0 / (1 + np.exp(-z[1]))
        t_end = T + 6.0 / (1 + np.exp(-z[2]))
        amp = z[3:3 + p * K].reshape(p, K)
        freq = np.abs(z[3 + p * K:3 + 2 * p * K].reshape(p, K)) * 2.0
        phase = z[3 + 2 * p * K:3 + 3 * p * K].reshape(p, K)
        grid = np.linspace(0.0, t_end, 4001)
        sig = np.einsum("ik,ikn->in", amp,
                        np.sin(freq[:, :, None] * grid[None, None, :] + phase[:, :, None]))
        return {"l": ell, "T": T, "t": t_end, "grid": grid, "Psif": sig}

    return sampler, 3 + 3 * p * K


def _trapz_weights(grid: np.ndarray) -> np.ndarray:
    w = np.empty_like(grid)
    h = np.diff(grid)
    w[0], w[-1] = h[0] / 2, h[-1] / 2
    w[1:-1] = (h[:-1] + h[1:]) / 2
    return w


def _pieces(pt: dict) -> dict:
    grid, sig, ell, T, tt = pt["grid"], pt["Psif"], pt["l"], pt["T"], pt["t"]
    outer = np.einsum("in,jn->nij", sig, sig)
    w = _trapz_weights(grid)
    kern = np.exp(-ell * (tt - grid))
    P1 = np.einsum("n,nij->ij", w * kern, outer)
    mask = grid >= tt - T
    wi = _trapz_weights(grid[mask])
    window = np.einsum("n,nij->ij", wi, outer[mask])
    sup2 = float(np.max(np.sum(sig**2, axis=0)))
    return {"P1": P1, "window": window, "sup2": sup2}


def _margin19(pt: dict, head_weight: float = 1.0):
    q = _pieces(pt)
    p = q["P1"].shape[0]
    rhs = (head_weight * np.exp(-pt["l"] * pt["T"]) / pt["l"] * q["sup2"] * np.eye(p)
           + q["window"])
    return float(np.min(np.linalg.eigvalsh(rhs - q["P1"]))), 1e-4 * (1 + q["sup2"])


def _margin20(pt: dict, head_weight: float = 1.0):
    q = _pieces(pt)
    sigma = float(np.min(np.linalg.eigvalsh(q["P1"])))  # P1(t) >= sigma I holds with this
    sig_dag = sigma - head_weight * np.exp(-pt["l"] * pt["T"]) * q["sup2"] / pt["l"]
    return (float(np.min(np.linalg.eigvalsh(q["window"]))) - sig_dag), 1e-4 * (1 + q["sup2"])


def check_eq19_20(n_random: int = 300, head_weight: float = 1.0) -> list[Row]:
    """(19) and (20), with the outer-product integrand.

    ``head_weight`` scales the first term of (19)'s bound (1 as printed; a mutation test
    sets it to 0 and expects a counterexample).
    """
    ok, text = check_eq19_symbolic()
    sampler, dim = _signal_sampler(2)
    res19 = search(lambda pt: _margin19(pt, head_weight), sampler, dim, n_random=n_random,
                   n_optimize=0, seed=19, tol=1e-4)
    res20 = search(lambda pt: _margin20(pt, head_weight), sampler, dim, n_random=n_random,
                   n_optimize=0, seed=20, tol=1e-4)
    rows = [Row(
        "(19)",
        "int_0^t e^{-l(t-tau)} Psi_f Psi_f' <= e^{-lT}/l ||Psi_f||_inf^2 I + int_{t-T}^t Psi_f "
        "Psi_f'", VERIFIED if ok and not res19.found else (FALSIFIED if res19.found
                                                          else UNVERIFIABLE),
        f"{text}; search over random Psi_f (p = 2, trapezoid, rel. tol 1e-4): "
        f"{res19.describe()}",
    )]
    # sigma_dagger upper bound: sigma <= lambda_min(P1) <= ||Psi_f||^2 (1 - e^{-lt})/l
    S, tt = sp.symbols("S t", positive=True)
    trace_bound = sp.integrate(S * sp.exp(-l_ * (tt - tau)), (tau, 0, tt))
    sig_dag_max = sp.simplify(trace_bound - sp.exp(-l_ * T_) * S / l_)
    rows.append(Row(
        "(20)",
        "int_{t-T}^t Psi_f Psi_f' >= sigma_dagger I (t >= T), sigma_dagger = sigma - e^{-lT}"
        "||Psi_f||_inf^2/l > 0 for l and T large",
        VERIFIED if not res20.found else FALSIFIED,
        "from (19) and P1(t) >= sigma I: window >= P1 - e^{-lT}/l S I >= sigma_dagger I "
        f"(S = ||Psi_f||_inf^2); needs P1(t) >= sigma I for every t >= T, not mere positive "
        f"definiteness. Since sigma <= lambda_min(P1(t)) <= {sp.sstr(trace_bound)}, "
        f"sigma_dagger <= {sp.sstr(sig_dag_max)}: positivity needs e^(-lT) small, i.e. lT large "
        f"(a large l alone also shrinks sigma). Search: {res20.describe()}",
    ))
    rows += check_text_after_19()
    return rows


def check_text_after_19(printed: sp.Expr | None = None) -> list[Row]:
    """The sentence after (19) bounds ``e^{-l(t-T)}`` 'for tau in [t-T, t]'; the step of (19)
    needs the bound on the kernel ``e^{-l(t-tau)}``, which depends on ``tau``."""
    tt = sp.Symbol("t", positive=True)
    printed = sp.exp(-l_ * (tt - T_)) if printed is None else printed
    kernel = sp.exp(-l_ * (tt - tau))
    # the printed expression must be the kernel (a function of tau) for the sentence to be
    # the bound (19) uses; then its range on [t-T, t] is [e^{-lT}, 1] (it rises with tau)
    is_kernel = printed.has(tau) and is_zero(printed - kernel) is True
    rising = sp.simplify(sp.diff(kernel, tau)).is_positive
    ends = (is_zero(kernel.subs(tau, tt) - 1) is True,
            is_zero(kernel.subs(tau, tt - T_) - sp.exp(-l_ * T_)) is True)
    claim = "0 < e^{-l(t-T)} <= 1 for tau in [t-T, t]"
    if is_kernel and rising and all(ends):
        return [Row("text after (19)", claim, VERIFIED,
                    "the printed expression is the kernel e^(-l(t-tau)), which rises from "
                    "e^(-lT) to 1 on [t-T, t]")]
    return [Row(
        "text after (19)", claim, CORRECTED,
        f"the printed {sp.sstr(printed)} does not depend on tau (d/dtau = "
        f"{sp.sstr(sp.diff(printed, tau))}) while the step of (19) bounds the kernel: "
        f"e^{{-lT}} <= e^{{-l(t-tau)}} <= 1 for tau in [t-T, t] (d/dtau > 0: {bool(rising)}, "
        f"values at the ends checked: {all(ends)}); misprint",
    )]


def second_part_probe(psi: Callable[[float], float], times: tuple[float, ...] = (1e1, 1e2, 1e3),
                      ell: float = 1.0, k: float = 1e-3) -> dict[str, list[float]]:
    """Scalar (13)-(14) driven by ``psi``: P1(t) at ``times`` (LSODA) and t P1(t)."""
    from scipy.integrate import solve_ivp

    def rhs(tt: float, y: list[float]) -> list[float]:
        return [(psi(tt) - y[0]) / k, -ell * y[1] + y[0] ** 2]

    sol = solve_ivp(rhs, (0.0, max(times)), [0.0, 0.0], method="LSODA", rtol=1e-9, atol=1e-13,
                    t_eval=sorted(times))
    return {"P1": [float(v) for v in sol.y[1]], "tP1": [float(a * b) for a, b in
                                                       zip(sol.t, sol.y[1], strict=True)]}


def check_second_part(psi: sp.Expr | None = None) -> list[Row]:
    """Lemma 2, second part: 'if P1 is positive definite then Psi is PE'.

    Counterexample ``Psi = (1 + t)^(-1/2)``: the excitation over a window of length ``T``
    (SymPy: ``int_t^{t+T} Psi^2``) tends to 0, while ``P1(t) > 0`` for every ``t > 0``
    (``P1 ~ 1/(l t)``, integrated).  ``psi`` (an expression in ``t``) replaces the regressor."""
    tt = sp.Symbol("t", positive=True)
    psi = (1 + tt) ** sp.Rational(-1, 2) if psi is None else psi.subs(t, tt)
    window = sp.simplify(sp.integrate((psi**2).subs(tt, tau), (tau, tt, tt + T_)))
    limit = sp.limit(window, tt, sp.oo)
    f = sp.lambdify(tt, psi, "math")
    probe = second_part_probe(lambda x: float(f(x)))
    positive = all(v > 0 for v in probe["P1"])
    claim = ("Lemma 2, second part: if P1 is positive definite then Psi is PE (used for 'the "
             "PE condition can be checked online through lambda_min(P1)')")
    numbers = (f"P1(t) = {', '.join(f'{v:.3g}' for v in probe['P1'])} at t = 10, 100, 1000 "
               f"(LSODA, l = 1, k = 1e-3; t P1 = {', '.join(f'{v:.3g}' for v in probe['tP1'])})")
    if positive and limit == 0:
        return [Row(
            "Lemma 2, second part", claim, CORRECTED,
            f"false as stated: Psi = {sp.sstr(psi)} is bounded and {numbers}: positive for "
            f"every t > 0, yet the excitation over any window, int_t^(t+T) Psi^2 = "
            f"{sp.sstr(window)}, tends to {sp.sstr(limit)} (SymPy limit): not PE. Corrected "
            "hypothesis: a uniform bound inf_(t >= T) lambda_min(P1(t)) >= sigma > 0 (then "
            "(19)-(20) give the window bound sigma_dagger); positive definiteness at each t "
            "is not enough",
        )]
    unbounded = sp.limit(psi**2, tt, sp.oo) == sp.oo
    return [Row("Lemma 2, second part", claim, EXAMPLE if positive else FALSIFIED,
                f"with Psi = {sp.sstr(psi)}: {numbers}; window excitation int_t^(t+T) Psi^2 = "
                f"{sp.sstr(window)} -> {sp.sstr(limit)}: this input is not a counterexample "
                "(one input: nothing general follows)"
                + ("; Psi is unbounded, outside the lemma's setting" if unbounded else ""))]


def check_filter_pe(defs: fr.FilterDefs | None = None) -> list[Row]:
    """Last step of Lemma 2: ``Psi_f`` PE implies ``Psi`` PE (filter ``1/(ks+1)``)."""
    d = fr.default_defs(2) if defs is None else defs
    v = svec("v", 2)
    y = (v.T * d.Psif)[0, 0]
    ydot = ddt(y, d.rules())
    vpsi = (v.T * d.Psi)[0, 0]
    ok1 = is_zero(d.k * ydot + y - vpsi)
    Y, Yd = sp.symbols("y ydot", real=True)
    ok2 = is_zero((d.k * Yd + Y) ** 2 - (d.k**2 * Yd**2 + Y**2 + d.k * sp.diff(
        fn("yy") ** 2, t).subs(sp.Derivative(fn("yy"), t), Yd).subs(fn("yy"), Y)))
    claim = "Psi_f PE implies Psi PE since 1/(ks+1) is stable minimum phase"
    if ok1 and ok2:
        return [Row("Lemma 2, last step", claim, VERIFIED,
                    "v'Psi = k y' + y with y = v'Psi_f (from (13)), and (k y' + y)^2 = k^2 y'^2 + "
                    "y^2 + k d(y^2)/dt (identities proved); integrating over [t, t + mT]: "
                    "int (v'Psi)^2 >= m alpha - k ||Psi_f||_inf^2 > 0 for m > k||Psi_f||_inf^2/"
                    "alpha, so Psi is PE with the window enlarged to mT")]
    return [Row("Lemma 2, last step", claim, FALSIFIED,
                f"v'Psi = k y' + y: {ok1}; square identity: {ok2}")]


def first_part_probe(psi: Callable[[float], float], times: tuple[float, ...] = (10.0, 20.0, 30.0),
                     ell: float = 1.0, k: float = 0.1) -> list[float]:
    """Scalar (13)-(14) driven by ``psi`` with filter constant ``k``: P1 at ``times`` (LSODA)."""
    from scipy.integrate import solve_ivp

    def rhs(x: float, y: list[float]) -> list[float]:
        return [(psi(x) - y[0]) / k, -ell * y[1] + y[0] ** 2]

    sol = solve_ivp(rhs, (0.0, max(times)), [0.0, 0.0], method="LSODA", rtol=1e-8, atol=1e-12,
                    t_eval=sorted(times))
    return [float(v) for v in sol.y[1]]


def check_first_part(psi: sp.Expr | None = None) -> list[Row]:
    """Lemma 2's first part: 'Psi PE implies lambda_min(P1) > sigma1 > 0', computed.

    The filter step needs sup|Psi'|: e = Psi - Psi_f obeys k e' + e = k Psi' (identity from
    (13)), so |e| <= k sup|Psi'| and, by Minkowski over a window of length T, int (v'Psi_f)^2
    >= (sqrt(alpha) - k sup|Psi'| sqrt(T))^2. Without that bound the first part fails:
    ``psi`` (default cos(t^2)) is PE (window limit computed) while the filtered P1 decays."""
    x = sp.Symbol("t", positive=True)
    psi = sp.cos(x**2) if psi is None else psi.subs(t, x)
    d = fr.default_defs(1)
    e_def = d.Psi[0] - d.Psif[0]
    ok_e = is_zero(d.k * ddt(e_def, d.rules()) + e_def - d.k * sp.diff(d.Psi[0], t)) is True
    # an antiderivative by the heuristic integrators (the Meijer-G and Risch ones cost 2-6 s
    # for cos(t^2)'s Fresnel integral); the definite integral where they find none
    anti = sp.integrate((psi**2).subs(x, tau), tau, meijerg=False, risch=False)
    if anti.has(sp.Integral):
        window = sp.integrate((psi**2).subs(x, tau), (tau, x, x + T_))
    else:
        window = anti.subs(tau, x + T_) - anti.subs(tau, x)
    w_lim = sp.limit(window, x, sp.oo)
    dpsi = sp.limit(sp.Abs(sp.diff(psi, x)), x, sp.oo)
    sup_dot_inf = dpsi == sp.oo or not dpsi.is_finite
    f = sp.lambdify(x, psi, "math")
    times = (10.0, 20.0, 30.0)
    P1 = first_part_probe(lambda y: float(f(y)), times)
    decays = P1[0] > P1[1] > P1[2] and P1[2] < 0.05
    claim = "Psi PE implies lambda_min(P1) > sigma1 > 0 (Lemma 2, first part, 'proved in [24]')"
    kernel_min = sp.exp(-l_ * (x - tau)).subs(tau, x - T_)  # evaluates to e^(-lT) itself
    kernel = judge_equal(kernel_min, sp.exp(-l_ * T_))[0]
    numbers = (f"P1 = {', '.join(f'{v:.3g}' for v in P1)} at t = 10, 20, 30 (LSODA, k = 0.1, l = "
               "1; ~ 1/(2(1 + 4k^2 t^2)) for cos t^2)")
    common = (f"computed: k e' + e = k Psi' for e = Psi - Psi_f (identity from (13): {ok_e}), so "
              "|e| <= k sup|Psi'| and over a window of length T int (v'Psi_f)^2 >= (sqrt(alpha) - "
              "k sup|Psi'| sqrt(T))^2 (Minkowski); the kernel's minimum on the window is "
              f"e^(-lT) ({kernel}), so P1(t) >= e^(-lT)(sqrt(alpha) - k sup|Psi'| sqrt(T))^2 I for"
              " t >= T")
    if ok_e and w_lim.is_positive and sup_dot_inf and decays:
        return [Row("Lemma 2, first part", claim, CORRECTED,
                    f"{common}: holds under the added hypothesis k sup|Psi'| < sqrt(alpha/T). "
                    f"Without a bound on Psi' it fails: Psi = {sp.sstr(psi)} is PE (int_t^(t+T) "
                    f"Psi^2 -> {sp.sstr(w_lim)}, SymPy limit), |Psi'| unbounded, and {numbers}:"
                    " the filter removes the excitation, P1 -> 0. The u of (30) jumps (sgn), so "
                    "the hypothesis matters")]
    return [Row("Lemma 2, first part", claim, EXAMPLE if ok_e else FALSIFIED,
                f"{common}; Psi = {sp.sstr(psi)}: window -> {sp.sstr(w_lim)}, lim |Psi'| = "
                f"{sp.sstr(dpsi)}, {numbers}: this input is no counterexample")]


def section5_regressor() -> sp.Matrix:
    """Section V's ``Psi = [phi1; -phi2; u]`` with ``phi1 = [-x2, -1]`` and (8)'s ``phi2``."""
    x2 = fn("x2")
    b1, b2, b3 = sp.symbols("beta1 beta2 beta3", positive=True)
    phi1 = sp.Matrix([-x2, -1])
    phi2 = sp.Matrix([sp.tanh(b1 * x2) - sp.tanh(b2 * x2), sp.tanh(b3 * x2), x2])
    return sp.Matrix.vstack(phi1, -phi2, sp.Matrix([fn("u")]))


def check_sim_regressor(Psi: sp.Matrix | None = None) -> list[Row]:
    """Section V's regressor: is it PE, as Theorems 1-2 assume?"""
    Psi = section5_regressor() if Psi is None else Psi
    p = Psi.shape[0]
    pairs = [(i, j) for i in range(p) for j in range(i + 1, p) if is_zero(Psi[i] - Psi[j])]
    if not pairs:
        return [Row("V (sim-a regressor)", "Psi of section V is PE", UNVERIFIABLE,
                    "no identical columns found")]
    i, j = pairs[0]
    k = sp.Symbol("k", positive=True)
    # filtered difference: k y' + y = Psi_i - Psi_j = 0, y(0) = 0
    ydiff = solve_linear_ode(1 / k, (Psi[i] - Psi[j]) / k, 0)
    ok = is_zero(ydiff.doit())
    v = [0] * p
    v[i], v[j] = 1, -1
    return [Row(
        "V (sim-a regressor)",
        "Theorems 1-2 assume Psi PE; section V uses Psi = [-x2, -1, -(tanh(b1 x2) - tanh(b2 x2)),"
        " -tanh(b3 x2), -x2, u]",
        FALSIFIED if ok else UNVERIFIABLE,
        f"entries {i + 1} and {j + 1} are both -x2 (phi1 holds -x2, -phi2 holds -x2 again), so "
        f"Psi_f,{i + 1} - Psi_f,{j + 1} solves k y' + y = 0, y(0) = 0: y = {sp.sstr(ydiff.doit())};"
        f" hence P1 v = 0 for v = {v} at every t and lambda_min(P1) = 0: Psi is never PE, only "
        f"Theta_{i + 1} + Theta_{j + 1} (K2/J + alpha3/J) is identifiable",
    )]


def checks() -> list[Row]:
    """All rows of this module."""
    return (check_integrand() + check_p1_at_zero() + check_eq19_20() + check_filter_pe()
            + check_first_part() + check_second_part() + check_sim_regressor())


__all__ = ["check_integrand", "check_p1_at_zero", "check_eq19_20", "check_filter_pe",
           "check_first_part", "check_second_part", "second_part_probe", "check_text_after_19",
           "check_sim_regressor", "checks"]
