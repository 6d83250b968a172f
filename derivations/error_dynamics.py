"""Control-error dynamics: equations (5)-(12) and (32) of the paper.

Everything is built from the plant (3), the control error (5), the approximations (7)-(8)
and the control laws (10), (30), with the NN dimension ``L`` and the friction-regressor
dimension ``m`` free (the paper's simulation has ``L = 2``, ``m = 3``, so ``p = 6``).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, replace

import sympy as sp

from .core import (
    CORRECTED,
    FALSIFIED,
    UNVERIFIABLE,
    VERIFIED,
    Row,
    ddt,
    fn,
    fvec,
    is_zero,
    judge_equal,
    short,
    svec,
    t,
)

#: (L, m) pairs checked; (2, 3) is the paper's p = 6
DIMS: tuple[tuple[int, int], ...] = ((1, 1), (2, 3), (3, 2))


@dataclass(frozen=True)
class ErrorDefs:
    """Definitions of section II-III A, with overridable pieces for mutation tests."""

    L: int
    m: int
    x1: sp.Expr
    x2: sp.Expr
    xd: sp.Expr
    u: sp.Symbol
    Lam: sp.Symbol
    k1: sp.Symbol
    k2: sp.Symbol
    J: sp.Symbol
    K1: sp.Symbol
    K2: sp.Symbol
    f: sp.Expr
    Tl: sp.Expr
    Td: sp.Expr
    Tf: sp.Expr
    eps: sp.Expr
    W1: sp.Matrix
    phi1: sp.Matrix
    W2: sp.Matrix
    phi2: sp.Matrix
    W1h: sp.Matrix
    W2h: sp.Matrix
    thh: sp.Expr
    e1: sp.Expr
    e2: sp.Expr
    s: sp.Expr
    x2dot: sp.Expr
    F: sp.Expr
    TF: sp.Expr
    theta: sp.Expr
    nn: sp.Expr
    friction: sp.Expr
    control: sp.Expr
    control_ft: sp.Expr

    @property
    def Theta(self) -> sp.Matrix:
        """Augmented parameter vector ``[W1; W2; theta]``."""
        return sp.Matrix.vstack(self.W1, self.W2, sp.Matrix([self.theta]))

    @property
    def Theta_hat(self) -> sp.Matrix:
        """Its estimate."""
        return sp.Matrix.vstack(self.W1h, self.W2h, sp.Matrix([self.thh]))

    def Psi(self, u: sp.Expr) -> sp.Matrix:
        """Regressor ``[phi1; -phi2; u]`` of (11)-(12)."""
        return sp.Matrix.vstack(self.phi1, -self.phi2, sp.Matrix([u]))


def default_defs(L: int = 2, m: int = 3) -> ErrorDefs:
    """The paper's definitions (3), (5), (7), (8), (10), (30) with ``L`` and ``m`` free."""
    x1, x2, xd = fn("x1"), fn("x2"), fn("xd")
    u = sp.Symbol("u", real=True)
    Lam, k1, k2, J, K1, K2 = sp.symbols("Lambda k1 k2 J K1 K2", positive=True)
    f, Tl, Td, Tf, eps = fn("f"), fn("T_l"), fn("T_d"), fn("T_f"), fn("eps")
    W1, phi1 = svec("W1", L), fvec("phi1", L)
    W2, phi2 = svec("W2", m), fvec("phi2", m)
    W1h, W2h, thh = fvec("W1h", L), fvec("W2h", m), fn("thetah")
    e1 = x1 - xd
    e2 = x2 - sp.diff(xd, t)
    s = Lam * e1 + e2
    bracket = -k1 * s + (-(W1h.T * phi1) + W2h.T * phi2)[0, 0] - Lam * e2 + sp.diff(xd, t, 2)
    return ErrorDefs(
        L=L, m=m, x1=x1, x2=x2, xd=xd, u=u, Lam=Lam, k1=k1, k2=k2, J=J, K1=K1, K2=K2,
        f=f, Tl=Tl, Td=Td, Tf=Tf, eps=eps, W1=W1, phi1=phi1, W2=W2, phi2=phi2,
        W1h=W1h, W2h=W2h, thh=thh, e1=e1, e2=e2, s=s,
        x2dot=(K1 * u - K2 * x2 - f - Tl - Td - Tf) / J,
        F=(-K2 * x2 - f - Tl - Td) / J,
        TF=Tf / J,
        theta=K1 / J,
        nn=(W1.T * phi1)[0, 0] + eps,
        friction=(W2.T * phi2)[0, 0],
        control=bracket / thh,
        control_ft=(bracket - k2 * sp.sign(s)) / thh,
    )


#: the paper's equations (1)-(3) as printed (LaTeX of the paper's text, verbatim): the
#: symbols they define are read from this text, not from :func:`default_defs` (whose names
#: are this package's own choice)
PRINTED_PLANT = (
    r"J\ddot{q} + f(q, \dot{q}) + T_f + T_l + T_d = T_m",
    r"K_E \dot q + L_a \frac{dI_a}{dt} + R_a I_a = u",
    r"J\ddot{q} + f(q, \dot{q}) + T_f + T_l + T_d = K_T(u - K_E \dot{q})/R_a",
    r"\dot{x}_2 = \frac{1}{J} (K_1 u - K_2 x_2 - f(x_1, x_2) - T_l - T_d - T_f)",
)
#: Theorem 2's settling time as printed (the sentence after (36))
PRINTED_SETTLING = r"we can claim V=0 and thus H_1=0 in FT T_d=2\sqrt{V(0)}/\tilde{\mu}_1"

_SUBSCRIPTED = re.compile(r"(?<![A-Za-z\\])([A-Za-z])_(\{?)([A-Za-z0-9]+)")


def printed_names(text: str) -> set[str]:
    """The subscripted symbols (``T_d``, ``K_1``, ...) in a printed LaTeX fragment."""
    return {f"{m.group(1)}_{m.group(3)}" for m in _SUBSCRIPTED.finditer(text)}


def settling_name_clash(
    plant: tuple[str, ...] = PRINTED_PLANT, settling: str = PRINTED_SETTLING
) -> set[str]:
    """Names the printed settling-time sentence defines (``X = ...``) that the printed plant
    (1)-(3) already uses for something else (empty if none)."""
    defined = {m.group(1) for m in re.finditer(r"([A-Za-z]_\{?[A-Za-z0-9]+\}?)\s*=", settling)}
    defined = {n.replace("{", "").replace("}", "") for n in defined}
    used = set().union(*(printed_names(eq) for eq in plant))
    return defined & used


# ---------------------------------------------------------------------------------------
# derivations
# ---------------------------------------------------------------------------------------


def sdot_plant(d: ErrorDefs) -> sp.Expr:
    """``ds/dt`` from (5) and the plant (3): differentiate ``s`` along ``x1' = x2``."""
    return ddt(d.s, {d.x1: d.x2, d.x2: d.x2dot})


def approximation_rules(d: ErrorDefs) -> dict[sp.Expr, sp.Expr]:
    """Solve (7) for the unknown ``f`` and (8) for ``T_f``: they *define* ``eps`` and fix
    the friction model."""
    f_sol = sp.solve(sp.Eq(d.F, d.nn), d.f)
    tf_sol = sp.solve(sp.Eq(d.TF, d.friction), d.Tf)
    return {d.f: f_sol[0], d.Tf: tf_sol[0]}


def sdot_eq9(d: ErrorDefs) -> sp.Expr:
    """``ds/dt`` after substituting (7) and (8)."""
    return sdot_plant(d).xreplace(approximation_rules(d))


def _tilde(d: ErrorDefs) -> tuple[sp.Matrix, sp.Matrix, sp.Expr]:
    return d.W1 - d.W1h, d.W2 - d.W2h, d.theta - d.thh


def _combine(results: Sequence[tuple[str, str]], dims: Sequence[tuple[int, int]]) -> tuple:
    order = {FALSIFIED: 0, UNVERIFIABLE: 1, CORRECTED: 2, VERIFIED: 3}
    worst = min(range(len(results)), key=lambda i: order.get(results[i][0], -1))
    status, note = results[worst]
    dims_text = ", ".join(f"(L,m)={a},{b}" for a, b in dims)
    return status, f"{note} [checked for {dims_text}]"


def _rows_for(defs: ErrorDefs | None, dims: Sequence[tuple[int, int]], build) -> tuple:
    """Apply ``build(defs)`` for the given defs, or for default defs at each of ``dims``."""
    if defs is not None:
        return build(defs), [(defs.L, defs.m)]
    return [build(default_defs(L, m)) for L, m in dims], list(dims)


def check_eq6(defs: ErrorDefs | None = None, dims=DIMS) -> list[Row]:
    """(6): both lines of ``ds/dt`` from (3) and (5)."""

    def build(d: ErrorDefs):
        derived = sdot_plant(d)
        xdd = sp.diff(d.xd, t, 2)
        line1 = d.Lam * d.e2 - xdd + (d.K1 * d.u - d.K2 * d.x2 - d.f - d.Tl - d.Td - d.Tf) / d.J
        line2 = d.Lam * d.e2 - xdd + d.F - d.TF + d.theta * d.u
        return judge_equal(derived, line1), judge_equal(derived, line2)

    res, dd = _rows_for(defs, dims, build)
    res = res if isinstance(res, list) else [res]
    return [
        Row("(6) line 1", "ds/dt = Lambda e2 - xd'' + (K1 u - K2 x2 - f - Tl - Td - Tf)/J",
            *_combine([x[0] for x in res], dd)),
        Row("(6) line 2", "ds/dt = Lambda e2 - xd'' + F(x) - T_F(x2) + theta u",
            *_combine([x[1] for x in res], dd)),
    ]


def check_eq9(defs: ErrorDefs | None = None, dims=DIMS) -> list[Row]:
    """(9): ``ds/dt`` after (7) and (8)."""

    def build(d: ErrorDefs):
        printed = (d.Lam * d.e2 - sp.diff(d.xd, t, 2) + (d.W1.T * d.phi1)[0, 0] + d.eps
                   - (d.W2.T * d.phi2)[0, 0] + d.theta * d.u)
        return judge_equal(sdot_eq9(d), printed)

    res, dd = _rows_for(defs, dims, build)
    res = res if isinstance(res, list) else [res]
    return [Row("(9)", "ds/dt = Lambda e2 - xd'' + W1'phi1 + eps - W2'phi2 + theta u",
                *_combine(res, dd))]


def check_eq12(defs: ErrorDefs | None = None, dims=DIMS) -> list[Row]:
    """(12): ``x2' = Theta' Psi + eps`` with ``Psi = [phi1; -phi2; u]``."""

    def build(d: ErrorDefs):
        derived = d.x2dot.xreplace(approximation_rules(d))
        printed = (d.Theta.T * d.Psi(d.u))[0, 0] + d.eps
        return judge_equal(derived, printed)

    res, dd = _rows_for(defs, dims, build)
    res = res if isinstance(res, list) else [res]
    return [Row("(12)", "x2' = W1'phi1 + eps - W2'phi2 + theta u = Theta'Psi + eps",
                *_combine(res, dd))]


def check_eq11(defs: ErrorDefs | None = None, dims=DIMS) -> list[Row]:
    """(11): the three lines of ``ds/dt`` after substituting the control (10)."""

    def build(d: ErrorDefs):
        u = d.control
        derived = sdot_eq9(d).xreplace({d.u: u})
        W1t, W2t, tht = _tilde(d)
        bracket = u * d.thh
        line1 = (d.Lam * d.e2 - sp.diff(d.xd, t, 2) + (d.W1.T * d.phi1)[0, 0] + d.eps
                 - (d.W2.T * d.phi2)[0, 0] + (tht + d.thh) / d.thh * bracket)
        w1 = (W1t.T * d.phi1)[0, 0]
        w2 = (W2t.T * d.phi2)[0, 0]
        line2 = -d.k1 * d.s + w1 + w2 + tht * u
        line2_fix = -d.k1 * d.s + w1 - w2 + tht * u + d.eps
        Theta_t = d.Theta - d.Theta_hat
        line3 = -d.k1 * d.s + (Theta_t.T * d.Psi(u))[0, 0] + d.eps
        r1 = judge_equal(derived, line1)
        fix_text = "-k1 s + W1~'phi1 - W2~'phi2 + theta~ u + eps"
        r2 = judge_equal(derived, line2, [(fix_text, line2_fix)])
        if r2[0] == CORRECTED:
            resid = sp.cancel(line2 - derived)  # a polynomial: cancel is its normal form
            r2 = (r2[0], f"printed - derived = {short(resid)}; " + r2[1].split("; ", 1)[1])
        r3 = judge_equal(derived, line3)
        return r1, r2, r3

    res, dd = _rows_for(defs, dims, build)
    res = res if isinstance(res, list) else [res]
    rows = [
        Row("(11) line 1", "ds/dt = ... + (theta~ + theta^)/theta^ [-k1 s - W1^'phi1 + W2^'phi2"
            " - Lambda e2 + xd'']", *_combine([x[0] for x in res], dd)),
        Row("(11) line 2", "ds/dt = -k1 s + W1~'phi1 + W2~'phi2 + theta~ u",
            *_combine([x[1] for x in res], dd)),
        Row("(11) line 3", "ds/dt = -k1 s + Theta~'Psi + eps, Psi = [phi1', -phi2', u]'",
            *_combine([x[2] for x in res], dd)),
    ]
    return rows


def check_eq32(defs: ErrorDefs | None = None, dims=DIMS) -> list[Row]:
    """(32): ``ds/dt`` with the finite-time control (30)."""

    def build(d: ErrorDefs):
        u = d.control_ft
        derived = sdot_eq9(d).xreplace({d.u: u})
        Theta_t = d.Theta - d.Theta_hat
        printed = -d.k1 * d.s - d.k2 * sp.sign(d.s) + (Theta_t.T * d.Psi(u))[0, 0] + d.eps
        return judge_equal(derived, printed)

    res, dd = _rows_for(defs, dims, build)
    res = res if isinstance(res, list) else [res]
    return [Row("(32)", "ds/dt = -k1 s - k2 sgn(s) + Theta~'Psi + eps under control (30)",
                *_combine(res, dd))]


def checks() -> list[Row]:
    """All rows of this module with the paper's definitions."""
    return check_eq6() + check_eq9() + check_eq12() + check_eq11() + check_eq32()


def mutate(defs: ErrorDefs, **changes: sp.Expr) -> ErrorDefs:
    """Return ``defs`` with some definitions replaced (for mutation tests)."""
    return replace(defs, **changes)


__all__ = [
    "ErrorDefs",
    "default_defs",
    "sdot_plant",
    "sdot_eq9",
    "check_eq6",
    "check_eq9",
    "check_eq11",
    "check_eq12",
    "check_eq32",
    "checks",
    "mutate",
    "is_zero",
]
