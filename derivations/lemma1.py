"""Lemma 1, equation (18): ``H1 = P1 Theta^ - Q1 = -P1 Theta~ + Delta``.

The difference ``D = H1 - (-P1 Theta~ + Delta)`` is differentiated along (12)-(14) and the
derivative of ``Delta`` is taken from its *integral definition* (Leibniz rule); ``D`` then
satisfies a linear ODE whose forcing is the defect ``z`` of (17).  Solving it gives the
exact statement, including the conditions on the initial state.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import sympy as sp

from . import filtered_regression as fr
from .core import (
    CORRECTED,
    FALSIFIED,
    VERIFIED,
    Row,
    ddt,
    fvec,
    is_zero,
    r,
    short,
    solve_linear_ode,
    t,
)

DIMS: tuple[int, ...] = (1, 2, 3, 6)


@dataclass(frozen=True)
class Lemma1Defs:
    """Filter definitions plus ``Theta^`` (generic), ``Delta`` (as printed) and ``H1`` (15)."""

    filt: fr.FilterDefs
    Theta_hat: sp.Matrix
    Delta_integrand: sp.Matrix  # integrand of Delta, as a function of r, with t free
    H1: sp.Matrix

    @property
    def Delta_integral(self) -> sp.Matrix:
        """``Delta`` as the printed integral ``-int_0^t e^{-l(t-r)} Psi_f(r) eps_f(r) dr``."""
        return self.Delta_integrand.applyfunc(lambda e: sp.Integral(e, (r, 0, t)))


def default_defs(p: int = 2) -> Lemma1Defs:
    """The paper's Lemma 1 with regressor dimension ``p``."""
    f = fr.default_defs(p)
    Theta_hat = fvec("Thetah", p)
    integrand = sp.Matrix(
        [-sp.exp(-f.ell * (t - r)) * f.Psif[i].subs(t, r) * f.epsf.subs(t, r) for i in range(p)]
    )
    return Lemma1Defs(filt=f, Theta_hat=Theta_hat, Delta_integrand=integrand,
                      H1=f.P1 * Theta_hat - f.Q1)


def delta_derivative(d: Lemma1Defs) -> tuple[bool, sp.Matrix, sp.Matrix]:
    """Leibniz derivative of the integral ``Delta`` and check of ``Delta' = -l Delta -
    Psi_f eps_f``.

    Returns
    -------
    ok, derivative, candidate
    """
    f = d.filt
    integral = d.Delta_integral
    derivative = sp.diff(integral, t)
    candidate = -f.ell * integral - f.Psif * f.epsf
    return bool(is_zero(derivative - candidate)), derivative, candidate


def check_lemma1(defs: Lemma1Defs | None = None, dims: Sequence[int] = DIMS) -> list[Row]:
    """(18) from (12)-(16): solve the ODE of ``D = H1 + P1 Theta~ - Delta``."""
    all_defs = [defs] if defs is not None else [default_defs(p) for p in dims]
    claim = "H1 = P1 Theta^ - Q1 = -P1 Theta~ + Delta, Delta = -int_0^t e^{-l(t-r)} Psi_f eps_f dr"
    notes = []
    for d in all_defs:
        f = d.filt
        ok, deriv, cand = delta_derivative(d)
        if not ok:
            return [Row("Lemma 1 (18)", claim, FALSIFIED,
                        f"Leibniz: Delta' = {short(deriv)} is not -l Delta - Psi_f eps_f")]
        Delta = fvec("Delta", f.p)
        Theta_t = f.Theta - d.Theta_hat
        D = d.H1 - (-f.P1 * Theta_t + Delta)
        rules = f.rules()
        rules.update(dict(zip(Delta, -f.ell * Delta - f.Psif * f.epsf, strict=True)))
        Ddot = ddt(D, rules)
        z = fr.residual_17(f)
        # D' + l D + Psi_f z must vanish identically for D to be driven only by z
        forcing = sp.expand(Ddot + f.ell * D)
        if not is_zero(forcing + f.Psif * z):
            return [Row("Lemma 1 (18)", claim, FALSIFIED,
                        f"D = H1 + P1 Theta~ - Delta obeys D' + l D = {short(forcing)} (p={f.p}),"
                        " which is not -Psi_f z: the identity cannot hold")]
        delta0 = d.Delta_integral.subs(t, 0).doit()
        D0 = (D.subs(t, 0).xreplace(f.at_zero())
              .xreplace({Delta[i].subs(t, 0): delta0[i] for i in range(f.p)}))
        D0 = D0.xreplace({x.subs(t, 0): sp.Symbol(f"{x.func.__name__}(0)")
                          for x in d.Theta_hat})
        if not is_zero(D0):
            return [Row("Lemma 1 (18)", claim, FALSIFIED,
                        f"D(0) = {short(D0)} != 0 with the initial values of (13)-(14)")]
        res17 = fr.analyse_17(f)
        if not is_zero(res17.homogeneity):
            return [Row("Lemma 1 (18)", claim, FALSIFIED, "(17) fails: see row (17)")]
        # solve D_i' = -l D_i - Psi_f,i z(t), D_i(0) = 0, with z(t) from the (17) analysis
        sol = sp.Matrix([solve_linear_ode(f.ell, -f.Psif[i] * res17.solution, 0)
                         for i in range(f.p)])
        notes.append((f.p, sol, res17.z0))
    p_text = ", ".join(str(p) for p, _, _ in notes)
    common = ("D = H1 + P1 Theta~ - Delta obeys D' = -l D - Psi_f z with z = x2f' - Theta'Psi_f -"
              " eps_f (the defect of (17)), D(0) = 0; Delta' = -l Delta - Psi_f eps_f by Leibniz")
    if all(is_zero(sol) for _, sol, _ in notes):
        return [Row("Lemma 1 (18)", claim, VERIFIED,
                    f"{common}; z = 0 so dsolve gives D = 0 [p = {p_text}]")]
    p, sol, z0 = notes[0]
    f = all_defs[0].filt
    candidate = sp.Matrix([
        -z0 * sp.Integral(sp.exp(-f.ell * (t - r)) * sp.exp(-r / f.k) * f.Psif[i].subs(t, r),
                          (r, 0, t))
        for i in range(f.p)])
    if not is_zero(sol - candidate):
        return [Row("Lemma 1 (18)", claim, FALSIFIED,
                    f"{common}; D = {short(sol)} != 0 and not of the expected decaying form")]
    return [Row(
        "Lemma 1 (18)", claim, CORRECTED,
        f"{common}. With (13)'s zero filter states z = z(0) e^(-t/k), z(0) = {short(z0)}, and "
        "dsolve gives D = -z(0) int_0^t e^(-l(t-r)) e^(-r/k) Psi_f(r) dr (checked, "
        f"p={p}): exact iff x2(0) = 0 (true in "
        "sim-a) or x2f(0) = x2(0); otherwise H1 = -P1 Theta~ + Delta - (x2(0)/k) int_0^t "
        f"e^(-l(t-r)) e^(-r/k) Psi_f(r) dr, a term that decays [p = {p_text}]",
    )]


def check_delta_bound(rate_scale: sp.Expr = 1) -> list[Row]:
    """``||Delta|| <= ||Psi_f||_inf eps_N / l`` from the integral definitions; ``rate_scale``
    multiplies the forgetting rate in Delta's kernel (a mutation test sets 1/2)."""
    ell, k, eN, pN = sp.symbols("l k eps_N PsifN", positive=True)
    weight_delta = sp.integrate(sp.exp(-rate_scale * ell * (t - r)), (r, 0, t))
    weight_epsf = sp.integrate(sp.exp(-(t - r) / k) / k, (r, 0, t))
    # |eps_f| <= eps_N * int kernel ; ||Delta|| <= PsifN * eps_N * int e^{-l(t-r)}
    bound_epsf = sp.simplify(eN * weight_epsf)
    bound_delta = sp.simplify(pN * eN * weight_delta)
    tt = sp.Symbol("tt", positive=True)
    ok = (sp.simplify(eN - bound_epsf.subs(t, tt)).is_nonnegative
          and sp.simplify(pN * eN / ell - bound_delta.subs(t, tt)).is_nonnegative)
    claim = "||Delta|| < eps_Nf for a constant eps_Nf (Lemma 1)"
    if ok:
        return [Row("Lemma 1 bound", claim, VERIFIED,
                    f"|eps_f| <= {short(bound_epsf)} <= eps_N and ||Delta|| <= "
                    f"{short(bound_delta)} <= ||Psi_f||_inf eps_N / l =: eps_Nf")]
    return [Row("Lemma 1 bound", claim, FALSIFIED, "kernel integrals not bounded as expected")]


def checks() -> list[Row]:
    """All rows of this module with the paper's definitions."""
    return check_lemma1() + check_delta_bound()


def mutate(defs: Lemma1Defs, **changes: object) -> Lemma1Defs:
    """Return ``defs`` with some definitions replaced (for mutation tests)."""
    return replace(defs, **changes)


__all__ = ["Lemma1Defs", "default_defs", "delta_derivative", "check_lemma1",
           "check_delta_bound", "checks", "mutate"]
