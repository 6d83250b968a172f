"""The filtered regression: equations (13), (14), (16), (17).

The filter ODEs are *solved* (with :func:`derivations.core.solve_linear_ode`, which calls
:func:`sympy.dsolve` once), never assumed; the initial conditions are symbols so that the
conditions under which (17) is exact come out of the computation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import sympy as sp

from .core import (
    CORRECTED,
    FALSIFIED,
    VERIFIED,
    Row,
    ddt,
    fmat,
    fn,
    fvec,
    is_zero,
    r,
    short,
    solve_linear_ode,
    svec,
    t,
)

#: regressor dimensions checked (6 is the paper's simulation)
DIMS: tuple[int, ...] = (1, 2, 3, 6)


@dataclass(frozen=True)
class FilterDefs:
    """Filters (13), the matrix filters (14) and the plant in regression form (12).

    ``*_dot`` are right-hand sides of the defining ODEs; ``*0`` their initial values;
    ``x20`` is the plant's initial velocity (a free symbol).
    """

    p: int
    k: sp.Symbol
    ell: sp.Symbol
    Theta: sp.Matrix
    x2: sp.Expr
    x2f: sp.Expr
    Psi: sp.Matrix
    Psif: sp.Matrix
    eps: sp.Expr
    epsf: sp.Expr
    P1: sp.Matrix
    Q1: sp.Matrix
    x2_dot: sp.Expr
    x2f_dot: sp.Expr
    Psif_dot: sp.Matrix
    epsf_dot: sp.Expr
    P1_dot: sp.Matrix
    Q1_dot: sp.Matrix
    x20: sp.Symbol
    x2f0: sp.Expr = sp.S.Zero
    epsf0: sp.Expr = sp.S.Zero
    Psif0: sp.Matrix = field(default=None)  # type: ignore[assignment]
    P10: sp.Matrix = field(default=None)  # type: ignore[assignment]
    Q10: sp.Matrix = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        zeros = {"Psif0": (self.p, 1), "P10": (self.p, self.p), "Q10": (self.p, 1)}
        for name, shape in zeros.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, sp.zeros(*shape))

    def rules(self) -> dict[sp.Expr, sp.Expr]:
        """``{state: rhs}`` for :func:`derivations.core.ddt`."""
        out: dict[sp.Expr, sp.Expr] = {
            self.x2: self.x2_dot, self.x2f: self.x2f_dot, self.epsf: self.epsf_dot,
        }
        out.update(dict(zip(self.Psif, self.Psif_dot, strict=True)))
        out.update(dict(zip(self.P1, self.P1_dot, strict=True)))
        out.update(dict(zip(self.Q1, self.Q1_dot, strict=True)))
        return out

    def at_zero(self) -> dict[sp.Expr, sp.Expr]:
        """Values of the states at ``t = 0``."""
        out: dict[sp.Expr, sp.Expr] = {
            self.x2.subs(t, 0): self.x20, self.x2f.subs(t, 0): self.x2f0,
            self.epsf.subs(t, 0): self.epsf0,
        }
        for a, b in ((self.Psif, self.Psif0), (self.P1, self.P10), (self.Q1, self.Q10)):
            out.update({x.subs(t, 0): v for x, v in zip(a, b, strict=True)})
        return out


def default_defs(p: int = 2) -> FilterDefs:
    """The paper's (12), (13), (14) and Lemma 1's ``eps_f`` filter, regressor dimension ``p``."""
    k, ell = sp.symbols("k l", positive=True)
    Theta = svec("Theta", p)
    x2, x2f, eps, epsf = fn("x2"), fn("x2f"), fn("eps"), fn("epsf")
    Psi, Psif = fvec("Psi", p), fvec("Psif", p)
    P1, Q1 = fmat("P1", p), fvec("Q1", p)
    return FilterDefs(
        p=p, k=k, ell=ell, Theta=Theta, x2=x2, x2f=x2f, Psi=Psi, Psif=Psif, eps=eps, epsf=epsf,
        P1=P1, Q1=Q1,
        x2_dot=(Theta.T * Psi)[0, 0] + eps,
        x2f_dot=(x2 - x2f) / k,
        Psif_dot=(Psi - Psif) / k,
        epsf_dot=(eps - epsf) / k,
        P1_dot=-ell * P1 + Psif * Psif.T,
        Q1_dot=-ell * Q1 + Psif * (x2 - x2f) / k,
        x20=sp.Symbol("x2_0", real=True),
    )


def residual_17(d: FilterDefs) -> sp.Expr:
    """``z = dx2f/dt - (Theta' Psi_f + eps_f)``: the defect of (17)'s first equality."""
    return d.x2f_dot - (d.Theta.T * d.Psif)[0, 0] - d.epsf


@dataclass(frozen=True)
class Eq17Result:
    """What the analysis of (17) found: ``z`` obeys ``k z' + z = homogeneity`` and
    ``z(t) = solution``, with ``z(0) = z0``."""

    homogeneity: sp.Expr
    z0: sp.Expr
    solution: sp.Expr


def analyse_17(d: FilterDefs) -> Eq17Result:
    """Differentiate ``z`` along (12)-(13), then solve its ODE from ``z(0)``."""
    z = residual_17(d)
    homog = sp.cancel(d.k * ddt(z, d.rules()) + z)  # rational in the frozen values
    z0 = sp.simplify(z.subs(t, 0).xreplace(d.at_zero()))
    sol = solve_linear_ode(1 / d.k, homog / d.k, z0)
    return Eq17Result(homog, z0, sp.simplify(sol))


def check_eq17(defs: FilterDefs | None = None, dims: Sequence[int] = DIMS) -> list[Row]:
    """(17): ``x2f' = Theta'Psi_f + eps_f = (x2 - x2f)/k`` and when it is exact."""
    all_defs = [defs] if defs is not None else [default_defs(p) for p in dims]
    claim = "x2f' = Theta'Psi_f + eps_f = (x2 - x2f)/k (filter 1/(ks+1) applied to (12))"
    results = []
    for d in all_defs:
        res = analyse_17(d)
        results.append(res)
        if is_zero(res.homogeneity) is not True:
            return [Row("(17)", claim, FALSIFIED,
                        f"z = x2f' - Theta'Psi_f - eps_f obeys k z' + z = {short(res.homogeneity)}"
                        f" != 0 (p={d.p}); the filters do not commute with (12)")]
    d, res = all_defs[0], results[0]
    if is_zero(res.z0):
        return [Row("(17)", claim, VERIFIED,
                    "z = x2f' - Theta'Psi_f - eps_f obeys k z' + z = 0 with z(0) = 0, so z = 0"
                    f" [p = {', '.join(str(x.p) for x in all_defs)}]")]
    cond = sp.solve(sp.Eq(res.z0, 0), d.x20)
    cond_text = f"x2(0) = {short(cond[0])}" if cond else f"{short(res.z0)} = 0"
    general = sp.solve(
        sp.Eq(
            residual_17(d).subs(t, 0).xreplace(
                {d.x2.subs(t, 0): sp.Symbol("x2(0)"), d.x2f.subs(t, 0): sp.Symbol("x2f(0)"),
                 d.epsf.subs(t, 0): sp.Symbol("epsf(0)")}
            ).xreplace({x.subs(t, 0): sp.Symbol(f"{x.func.__name__}(0)") for x in d.Psif}),
            0,
        ),
        sp.Symbol("x2(0)"),
    )
    return [Row(
        "(17)", claim, CORRECTED,
        "first equality holds only up to a decaying term: z = x2f' - Theta'Psi_f - eps_f "
        f"solves k z' + z = 0, z(0) = {short(res.z0)}, so z = {short(res.solution)}. "
        f"Exact iff z(0) = 0, i.e. x2(0) = {short(general[0]) if general else '?'}; with "
        f"(13)'s zero filter states: {cond_text} (sim-a: x(0) = [0.1, 0], so exact). "
        "Alternative fix: start the velocity filter at x2f(0) = x2(0) "
        f"[p = {', '.join(str(x.p) for x in all_defs)}]",
    )]


def check_eq16(defs: FilterDefs | None = None, dims: Sequence[int] = (1, 2, 3)) -> list[Row]:
    """(16): the solution of (14) is the convolution printed in (16); P1 is symmetric."""
    all_defs = [defs] if defs is not None else [default_defs(p) for p in dims]
    rows: list[Row] = []
    claim = ("P1 = int_0^t e^{-l(t-r)} Psi_f Psi_f' dr, Q1 = int_0^t e^{-l(t-r)} Psi_f "
             "(x2 - x2f)/k dr solve (14)")
    bad = None
    for d in all_defs:
        for i in range(d.p):
            q_forcing = sp.expand(d.Q1_dot[i] + d.ell * d.Q1[i])
            q_sol = solve_linear_ode(d.ell, q_forcing, d.Q10[i])
            q_printed = sp.Integral(
                sp.exp(-d.ell * (t - r)) * (d.Psif[i] * (d.x2 - d.x2f) / d.k).subs(t, r),
                (r, 0, t))
            if q_forcing.has(d.Q1[i]) or not is_zero(q_sol - q_printed):
                bad = f"Q1[{i}]: solution {short(q_sol)} != printed (p={d.p})"
                break
            for j in range(d.p):
                forcing = sp.expand(d.P1_dot[i, j] + d.ell * d.P1[i, j])
                sol = solve_linear_ode(d.ell, forcing, d.P10[i, j])
                printed = sp.Integral(
                    sp.exp(-d.ell * (t - r)) * (d.Psif[i] * d.Psif[j]).subs(t, r), (r, 0, t))
                if forcing.has(d.P1[i, j]) or not is_zero(sol - printed):
                    bad = f"P1[{i},{j}]: solution {short(sol)} != printed (p={d.p})"
                    break
            if bad:
                break
        if bad:
            break
    dims_text = ", ".join(str(d.p) for d in all_defs)
    if bad:
        rows.append(Row("(16)", claim, FALSIFIED, bad))
    else:
        rows.append(Row("(16)", claim, VERIFIED,
                        "dsolve solution of each entry of (14) with P1(0)=0, Q1(0)=0 equals the "
                        f"printed convolution [p = {dims_text}]"))
    rows.append(check_p1_symmetric(all_defs))
    return rows


def check_p1_symmetric(all_defs: Sequence[FilterDefs]) -> Row:
    """``P1(t)`` is symmetric: ``D = P1 - P1'`` solves ``D' = -l D``, ``D(0) = 0``."""
    claim = "P1(t) = P1(t)' for all t (used in (35): P1^-1 P1' = I)"
    for d in all_defs:
        D = d.P1 - d.P1.T
        Ddot = ddt(D, d.rules())
        forcing = sp.expand(Ddot + d.ell * D)
        D0 = d.P10 - d.P10.T
        if not is_zero(forcing) or not is_zero(D0):
            return Row("P1 symmetry", claim, FALSIFIED,
                       f"D = P1 - P1' obeys D' + l D = {short(forcing)}, D(0) = {short(D0)}")
        sol = sp.Matrix([[solve_linear_ode(d.ell, 0, D0[i, j]) for j in range(d.p)]
                         for i in range(d.p)])
        if not is_zero(sol):
            return Row("P1 symmetry", claim, FALSIFIED, f"D(t) = {short(sol)}")
    return Row("P1 symmetry", claim, VERIFIED,
               "D = P1 - P1' satisfies D' = -l D, D(0) = 0; dsolve gives D = 0 "
               f"[p = {', '.join(str(d.p) for d in all_defs)}]")


def checks() -> list[Row]:
    """All rows of this module with the paper's definitions."""
    return check_eq16() + check_eq17()


def mutate(defs: FilterDefs, **changes: object) -> FilterDefs:
    """Return ``defs`` with some definitions replaced (for mutation tests)."""
    return replace(defs, **changes)


__all__ = [
    "FilterDefs",
    "Eq17Result",
    "default_defs",
    "residual_17",
    "analyse_17",
    "check_eq16",
    "check_eq17",
    "check_p1_symmetric",
    "checks",
    "mutate",
]
