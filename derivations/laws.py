"""Estimation-error dynamics of the three laws: (25)-(26), (27)-(28), (21)-(29).

``Theta`` is constant, so ``Theta~' = -Theta^'``; each law is a definition of ``Theta^'``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import sympy as sp

from .core import (
    CORRECTED,
    VERIFIED,
    Row,
    ddt,
    fmat,
    fn,
    fvec,
    is_zero,
    judge_equal,
    short,
    smat,
    solve_linear_ode,
    svec,
    t,
)

DIMS: tuple[int, ...] = (1, 2, 3, 6)


@dataclass(frozen=True)
class LawDefs:
    """The three adaptive laws as right-hand sides for ``Theta^'``."""

    n: int
    s: sp.Expr
    Theta: sp.Matrix
    Theta_hat: sp.Matrix
    Psi: sp.Matrix
    Delta: sp.Matrix
    P1: sp.Matrix
    Gamma: sp.Matrix
    kappa: sp.Symbol
    gradient: sp.Matrix
    sigma: sp.Matrix
    proposed: sp.Matrix

    @property
    def Theta_t(self) -> sp.Matrix:
        """``Theta~ = Theta - Theta^``."""
        return self.Theta - self.Theta_hat


def default_defs(n: int = 2) -> LawDefs:
    """(25), (27), (21) with ``H1 = -P1 Theta~ + Delta`` (Lemma 1); ``Gamma`` generic."""
    s = fn("s")
    Theta, Theta_hat = svec("Theta", n), fvec("Thetah", n)
    Psi, Delta = fvec("Psi", n), fvec("Delta", n)
    P1 = fmat("P1", n, symmetric=True)
    Gamma = smat("Gamma", n)
    kappa = sp.Symbol("kappa", positive=True)
    H1 = -P1 * (Theta - Theta_hat) + Delta
    return LawDefs(
        n=n, s=s, Theta=Theta, Theta_hat=Theta_hat, Psi=Psi, Delta=Delta, P1=P1, Gamma=Gamma,
        kappa=kappa,
        gradient=Gamma * Psi * s,
        sigma=Gamma * (Psi * s - kappa * Theta_hat),
        proposed=Gamma * (Psi * s - kappa * H1),
    )


def error_rate(d: LawDefs, law: sp.Matrix) -> sp.Matrix:
    """``Theta~'`` under ``Theta^' = law``."""
    return ddt(d.Theta_t, dict(zip(d.Theta_hat, law, strict=True)))


def check_laws(defs: LawDefs | None = None, dims: Sequence[int] = DIMS) -> list[Row]:
    """(26), (28), (29)."""
    all_defs = [defs] if defs is not None else [default_defs(n) for n in dims]
    specs = (
        ("(26)", "gradient (25): Theta~' = -Gamma Psi s",
         lambda d: (d.gradient, -d.Gamma * d.Psi * d.s)),
        ("(28)", "sigma-mod (27): Theta~' = -kappa Gamma Theta~ - Gamma Psi s + kappa Gamma Theta",
         lambda d: (d.sigma, -d.kappa * d.Gamma * d.Theta_t - d.Gamma * d.Psi * d.s
                    + d.kappa * d.Gamma * d.Theta)),
        ("(29)",
         "proposed (21): Theta~' = -kappa Gamma P1 Theta~ - Gamma Psi s + kappa Gamma Delta",
         lambda d: (d.proposed, -d.kappa * d.Gamma * d.P1 * d.Theta_t - d.Gamma * d.Psi * d.s
                    + d.kappa * d.Gamma * d.Delta)),
    )
    rows = []
    for eq, claim, build in specs:
        verdict = None
        for d in all_defs:
            law, printed = build(d)
            verdict = judge_equal(error_rate(d, law), printed)
            if verdict[0] != VERIFIED:
                break
        status, note = verdict
        if status == VERIFIED:
            note += f" (generic nonsymmetric Gamma, n = {', '.join(str(d.n) for d in all_defs)})"
        rows.append(Row(eq, claim, status, note))
    return rows


def check_sigma_target(defs: LawDefs | None = None) -> list[Row]:
    """Section III-C: does (27) keep Theta^ near its preset (initial) value?  Solve s = 0."""
    d = defs if defs is not None else default_defs(1)
    th0 = sp.Symbol("Thetah(0)", real=True)
    # scalar case with s = 0: Theta^' = law(s=0)
    gpos = sp.Symbol("Gamma", positive=True)  # Gamma > 0 in the scalar case
    law = d.sigma.xreplace({d.s: 0, d.Gamma[0, 0]: gpos})[0]
    a = -sp.simplify(law / d.Theta_hat[0])
    if not is_zero(law + a * d.Theta_hat[0]) or a.has(t):
        return [Row("III-C (27)", "sigma-modification keeps Theta^ around preset values",
                    CORRECTED, f"law with s = 0 is {short(law)}")]
    sol = sp.simplify(solve_linear_ode(a, 0, th0))
    limit = sp.limit(sol, t, sp.oo)
    return [Row(
        "III-C (27)",
        "sigma-modification keeps Theta^ 'around the preselected values'",
        CORRECTED if limit != th0 else VERIFIED,
        f"with s = 0, (27) gives Theta^ = {sp.sstr(sol)} -> {sp.sstr(limit)}: the leak pulls "
        "Theta^ to 0, not to Theta^(0) (the text later says 'Theta^ -> 0 for large kappa'). "
        "Corrected reading: 'preselected value' = 0, or use kappa(Theta^ - Theta^(0)) as the "
        "leak; with theta^ -> 0, control (10) divides by ~0 without a projection",
    )]


def check_scalar_transfer(defs: LawDefs | None = None, P: sp.Expr | None = None) -> list[Row]:
    """Scalar reading of (29) as the transfer function 1/(p + kappa Gamma P1); ``P`` replaces
    ``P1(t)`` (a constant makes the transfer function exact)."""
    kg = sp.Symbol("kappaGamma", positive=True)
    P = fn("P1") if P is None else P
    g = fn("w")  # the input -Gamma Psi s + kappa Gamma Delta
    y = sp.Function("y", real=True)
    sol = sp.dsolve(sp.Eq(y(t).diff(t), -kg * P * y(t) + g), y(t), hint="1st_linear").rhs
    time_varying = any(i.function.has(t) and i.function.has(P) for i in sol.atoms(sp.Integral)
                       if P.has(t))
    return [Row(
        "III-C (29) scalar",
        "Theta~ = [1/(p + kappa Gamma P1)](-Gamma Psi s + kappa Gamma Delta)",
        CORRECTED if time_varying else VERIFIED,
        "P1 = P1(t) is time-varying, so no transfer function exists; dsolve of the scalar LTV "
        f"ODE gives {short(sol, 150)}: a frozen-time heuristic only (the sigma-mod transfer "
        "function after (28) is exact, since kappa Gamma is constant there)",
    )]


def checks() -> list[Row]:
    """All rows of this module with the paper's definitions."""
    return check_laws() + check_sigma_target() + check_scalar_transfer()


def mutate(defs: LawDefs, **changes: object) -> LawDefs:
    """Return ``defs`` with some definitions replaced (for mutation tests)."""
    return replace(defs, **changes)


__all__ = ["LawDefs", "default_defs", "error_rate", "check_laws", "check_sigma_target",
           "check_scalar_transfer", "checks", "mutate"]
