"""Theorem 1: equations (22)-(24), the constants mu~ and gamma, the set Omega.

``V`` (22) is differentiated along (11) and (21) with ``H1`` from Lemma 1.  The bound (24)
is proved by exhibiting the slack ``rhs - V'`` as an explicit sum of squares plus terms
that are non-negative by the theorem's assumptions (Young's inequality made explicit).
A numerical falsification search backs every inequality and decides the mutated ones.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import sympy as sp

from .core import (
    FALSIFIED,
    UNVERIFIABLE,
    VERIFIED,
    Row,
    Term,
    certificate_residual,
    ddt,
    fmat,
    fn,
    fvec,
    inverse,
    judge_equal,
    smat,
    solve_linear_ode,
    svec,
    t,
)
from .falsify import positive, search

#: (n, Gamma structure) pairs: full symmetric Gamma for small n, diagonal at the paper's 6
DIMS: tuple[tuple[int, str], ...] = ((1, "full"), (2, "full"), (3, "full"), (6, "diagonal"))


@dataclass(frozen=True)
class Thm1Defs:
    """Objects of Theorem 1 and the overridable definitions (11), (21), (18), (22)."""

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
    kappa: sp.Symbol
    sdot: sp.Expr
    law: sp.Matrix
    H1: sp.Matrix
    V: sp.Expr

    @property
    def Theta_t(self) -> sp.Matrix:
        """``Theta~ = Theta - Theta^``."""
        return self.Theta - self.Theta_hat


def default_defs(n: int = 2, gamma: str = "full") -> Thm1Defs:
    """The paper's definitions with parameter dimension ``n``.

    ``gamma`` is ``"full"`` (generic symmetric), ``"diagonal"`` or ``"nonsymmetric"``.
    """
    s, eps = fn("s"), fn("eps")
    Theta, Theta_hat = svec("Theta", n), fvec("Thetah", n)
    Psi, Delta = fvec("Psi", n), fvec("Delta", n)
    P1 = fmat("P1", n, symmetric=True)
    Gamma = smat("Gamma", n, symmetric=gamma == "full", diagonal=gamma == "diagonal")
    k1, kappa = sp.symbols("k1 kappa", positive=True)
    Theta_t = Theta - Theta_hat
    H1 = -P1 * Theta_t + Delta
    return Thm1Defs(
        n=n, s=s, Theta=Theta, Theta_hat=Theta_hat, Psi=Psi, eps=eps, Delta=Delta, P1=P1,
        Gamma=Gamma, k1=k1, kappa=kappa,
        sdot=-k1 * s + (Theta_t.T * Psi)[0, 0] + eps,
        law=Gamma * (Psi * s - kappa * H1),
        H1=H1,
        V=s**2 / 2 + (Theta_t.T * inverse(Gamma) * Theta_t)[0, 0] / 2,
    )


def vdot(d: Thm1Defs) -> sp.Expr:
    """``dV/dt`` along (11) and (21) (``Theta`` constant)."""
    rules = {d.s: d.sdot}
    rules.update(dict(zip(d.Theta_hat, d.law, strict=True)))
    return ddt(d.V, rules)


def check_eq23(defs: Thm1Defs | None = None, dims: Sequence[tuple[int, str]] = DIMS) -> list[Row]:
    """(23): both lines of ``V'``."""
    all_defs = [defs] if defs is not None else [default_defs(n, g) for n, g in dims]
    results = []
    for d in all_defs:
        Tt = d.Theta_t
        derived = vdot(d)
        line1 = (d.s * (-d.k1 * d.s + (Tt.T * d.Psi)[0, 0] + d.eps)
                 + (Tt.T * (-d.s * d.Psi + d.kappa * d.H1))[0, 0])
        line2 = (-d.k1 * d.s**2 + d.s * d.eps - d.kappa * (Tt.T * d.P1 * Tt)[0, 0]
                 + d.kappa * (Tt.T * d.Delta)[0, 0])
        results.append((judge_equal(derived, line1), judge_equal(derived, line2)))
    dims_text = ", ".join(f"n={d.n} ({_gamma_kind(d)} Gamma)" for d in all_defs)
    rows = []
    for idx, (eq, claim) in enumerate((
        ("(23) line 1", "V' = s(-k1 s + Theta~'Psi + eps) + Theta~'(-s Psi + kappa H1)"),
        ("(23) line 2", "V' = -k1 s^2 + s eps - kappa Theta~'P1 Theta~ + kappa Theta~'Delta"),
    )):
        bad = [r[idx] for r in results if r[idx][0] != VERIFIED]
        if bad:
            rows.append(Row(eq, claim, bad[0][0], bad[0][1]))
        else:
            rows.append(Row(eq, claim, VERIFIED,
                            f"dV/dt along (11), (21), Lemma 1 equals the printed form [{dims_text}]"
                            + ("; requires Gamma = Gamma' (" + _nonsym_note() + ")"
                               if defs is None else "")))
    return rows


def _gamma_kind(d: Thm1Defs) -> str:
    G = d.Gamma
    if G.is_diagonal():
        return "diagonal"
    return "symmetric" if G.is_symmetric() else "nonsymmetric"


def _nonsym_note() -> str:
    d = default_defs(2, "nonsymmetric")
    Tt = d.Theta_t
    line2 = (-d.k1 * d.s**2 + d.s * d.eps - d.kappa * (Tt.T * d.P1 * Tt)[0, 0]
             + d.kappa * (Tt.T * d.Delta)[0, 0])
    status, _ = judge_equal(vdot(d), line2)
    return ("with a nonsymmetric 2x2 Gamma the check gives: " + status
            + "; Gamma > 0 in (21) must be read as symmetric positive definite")


# ---------------------------------------------------------------------------------------
# (24)
# ---------------------------------------------------------------------------------------

eN, eNf, sigma1, eta1, lam, mu = sp.symbols(
    "eps_N eps_Nf sigma1 eta1 lambda_max mu", positive=True)


def _norm2(v: sp.Matrix) -> sp.Expr:
    return (v.T * v)[0, 0]


def rhs24(d: Thm1Defs) -> sp.Expr:
    """First line of (24), as printed."""
    return (-(d.k1 - 1 / (2 * eta1)) * d.s**2
            - d.kappa * (sigma1 - 1 / (2 * eta1)) * _norm2(d.Theta_t)
            + eta1 / 2 * eN**2 + d.kappa * eta1 / 2 * eNf**2)


def gamma_printed(d: Thm1Defs) -> sp.Expr:
    """``gamma = eta1 (eps_N^2 + kappa eps_Nf^2) / 2`` as printed."""
    return eta1 * (eN**2 + d.kappa * eNf**2) / 2


def mu_printed(d: Thm1Defs) -> sp.Expr:
    """``mu~ = min{2(k1 - 1/(2 eta1)), 2 kappa (sigma1 - 1/(2 eta1)) / lambda_max(Gamma^-1)}``."""
    return sp.Min(2 * (d.k1 - 1 / (2 * eta1)), 2 * d.kappa * (sigma1 - 1 / (2 * eta1)) / lam)


def certificate_24a(d: Thm1Defs) -> list[Term]:
    """Young's inequality made explicit: ``rhs24 - V' = sum of these terms``."""
    Tt, n = d.Theta_t, d.n
    return [
        Term.square(1 / (2 * eta1), d.s - eta1 * d.eps, "s - eta1 eps"),
        Term(eta1 * (eN**2 - d.eps**2) / 2, "|eps| <= eps_N"),
        Term(d.kappa * (Tt.T * (d.P1 - sigma1 * sp.eye(n)) * Tt)[0, 0],
             "lambda_min(P1) >= sigma1"),
        Term.square(d.kappa / (2 * eta1), Tt - eta1 * d.Delta, "Theta~ - eta1 Delta"),
        Term(d.kappa * eta1 * (eNf**2 - _norm2(d.Delta)) / 2, "||Delta|| <= eps_Nf"),
    ]


def certificate_24b(d: Thm1Defs) -> list[Term]:
    """``(-mu V + gamma) - rhs24 = sum of these terms`` for ``mu`` below both entries of mu~."""
    Tt, n = d.Theta_t, d.n
    a = d.k1 - 1 / (2 * eta1)
    b = d.kappa * (sigma1 - 1 / (2 * eta1))
    Ginv = inverse(d.Gamma)
    return [
        Term((2 * a - mu) * d.s**2 / 2, "mu <= 2(k1 - 1/(2 eta1))"),
        Term(lam / 2 * (2 * b / lam - mu) * _norm2(Tt),
             "mu <= 2 kappa(sigma1 - 1/(2 eta1))/lambda_max(Gamma^-1)"),
        Term(mu / 2 * (Tt.T * (lam * sp.eye(n) - Ginv) * Tt)[0, 0],
             "lambda_max(Gamma^-1) I - Gamma^-1 >= 0"),
    ]


def _numeric_margin_24(d: Thm1Defs, which: str):
    """Margin and sampler for the falsification search of (24) at dimension ``d.n``."""
    n = d.n
    Tt_syms = list(d.Theta_hat)
    args = ([d.s, d.eps, d.k1, d.kappa, eN, eNf, sigma1, eta1, lam] + list(d.Theta) + Tt_syms
            + list(d.Psi) + list(d.Delta) + list(d.P1) + list(d.Gamma))
    args = list(dict.fromkeys(args))
    V_dot = vdot(d)
    if which == "a":
        expr = rhs24(d) - V_dot
    else:
        expr = -mu_printed(d) * d.V + gamma_printed(d) - V_dot
    f = sp.lambdify(args, expr, modules=[{"Min": min}, "numpy"])
    vdot_f = sp.lambdify(args, V_dot, "numpy")

    diagonal = _gamma_kind(d) == "diagonal"  # once, not per sample

    eye = np.eye(n)
    # where each part of z goes (slices of z: the same numbers as reading z one by one)
    cut = np.cumsum([8, n, n, n, n * n, n * n])

    def sampler(z: np.ndarray) -> dict:
        z = np.asarray(z, dtype=float)
        pt: dict[str, object] = {}
        pt["eta1"] = positive(z[0])
        pt["sigma1"] = 1 / (2 * pt["eta1"]) + positive(z[1])
        pt["k1"] = 1 / (2 * pt["eta1"]) + positive(z[2])
        pt["kappa"] = positive(z[3])
        pt["eps_N"] = positive(z[4])
        pt["eps_Nf"] = positive(z[5])
        pt["s"] = 3 * z[6]
        pt["eps"] = pt["eps_N"] * np.tanh(z[7])
        tt, dv, psi = z[cut[0]:cut[1]].copy(), z[cut[1]:cut[2]], z[cut[2]:cut[3]].copy()
        norm = np.linalg.norm(dv)
        pt["Delta"] = pt["eps_Nf"] * dv / (1e-9 + norm) * np.tanh(norm)
        pt["Theta~"] = tt
        pt["Psi"] = psi
        B = z[cut[3]:cut[4]].reshape(n, n)
        pt["P1"] = pt["sigma1"] * eye + B @ B.T
        C = z[cut[4]:cut[5]].reshape(n, n)
        G = C @ C.T + 0.05 * eye
        if diagonal:
            G = np.diag(np.diag(G))
        pt["Gamma"] = G
        return pt

    dim = 8 + 3 * n + 2 * n * n

    # where each argument of f comes from (the last writer wins, as in a dict built in order)
    slots: dict[sp.Expr, tuple] = {d.s: ("s",), d.eps: ("eps",), d.k1: ("k1",),
                                   d.kappa: ("kappa",), eN: ("eps_N",), eNf: ("eps_Nf",),
                                   sigma1: ("sigma1",), eta1: ("eta1",), lam: ("lam",)}
    for i in range(n):
        slots[d.Theta[i]] = ("zero",)
        slots[d.Theta_hat[i]] = ("-Theta~", i)
        slots[d.Psi[i]] = ("Psi", i)
        slots[d.Delta[i]] = ("Delta", i)
        for j in range(n):
            slots[d.P1[i, j]] = ("P1", i, j)
            slots[d.Gamma[i, j]] = ("Gamma", i, j)
    getters = [slots.get(a, ("zero",)) for a in args]

    def values(pt: dict) -> list:
        G = pt["Gamma"]
        Ginv = np.linalg.inv(G)
        src = dict(pt, lam=float(np.max(np.linalg.eigvalsh((Ginv + Ginv.T) / 2))), zero=0.0)
        src["-Theta~"] = -pt["Theta~"]
        return [src[g[0]] if len(g) == 1 else src[g[0]][g[1:]] for g in getters]

    def margin(pt: dict):
        v = values(pt)
        return float(f(*v)), abs(float(vdot_f(*v))) + 1.0

    return margin, sampler, dim


def check_eq24(defs: Thm1Defs | None = None, dims: Sequence[tuple[int, str]] = DIMS,
               n_random: int = 800, lines: Sequence[str] = ("a", "b")) -> list[Row]:
    """(24): both inequalities, mu~ and gamma, by certificate; plus a falsification search.

    ``lines`` picks the rows: ``"a"`` the first inequality, ``"b"`` the second (each is
    independent of the other: :func:`check_eq24_line1` and :func:`check_eq24_line2` run
    them side by side)."""
    all_defs = [defs] if defs is not None else [default_defs(n, g) for n, g in dims]
    rows = []
    claim_a = ("V' <= -(k1 - 1/(2eta1)) s^2 - kappa(sigma1 - 1/(2eta1))||Theta~||^2 "
               "+ eta1 eps_N^2/2 + kappa eta1 eps_Nf^2/2")
    claim_b = ("... <= -mu~ V + gamma, mu~ = min{2(k1-1/(2eta1)), 2kappa(sigma1-1/(2eta1))/"
               "lambda_max(Gamma^-1)}, gamma = eta1(eps_N^2 + kappa eps_Nf^2)/2")
    for which, claim, eq in (("a", claim_a, "(24) line 1"), ("b", claim_b, "(24) line 2")):
        if which not in lines:
            continue
        failed = None
        parts = ""
        for d in all_defs:
            if which == "a":
                ok, parts = certificate_residual(rhs24(d) - vdot(d), certificate_24a(d))
            else:
                slack = -mu * d.V + gamma_printed(d) - rhs24(d)
                ok, parts = certificate_residual(slack, certificate_24b(d))
            if not ok:
                failed = d
                break
        small = failed if failed is not None else next(
            (x for x in all_defs if x.n == 2), all_defs[0])
        margin, sampler, dim = _numeric_margin_24(small, which)
        res = search(margin, sampler, dim, n_random=n_random, n_optimize=2, seed=24)
        if failed is None and not res.found:
            dims_text = ", ".join(f"n={d.n}" for d in all_defs)
            extra = _mu_conditions() if which == "b" else ""
            rows.append(Row(eq, claim, VERIFIED,
                            f"slack = {parts} (identity proved, {dims_text}){extra}; "
                            f"search n={small.n}: {res.describe()}"))
        elif res.found:
            rows.append(Row(eq, claim, FALSIFIED,
                            f"certificate fails (n={small.n}); {res.describe()}"))
        else:
            rows.append(Row(eq, claim, UNVERIFIABLE,
                            f"certificate fails (n={small.n}) and {res.describe()}"))
    return rows


def check_eq24_line1() -> list[Row]:
    """The row of (24)'s first inequality (:func:`check_eq24`)."""
    return check_eq24(lines=("a",))


def check_eq24_line2() -> list[Row]:
    """The row of (24)'s second inequality (:func:`check_eq24`)."""
    return check_eq24(lines=("b",))


def _mu_conditions() -> str:
    k1 = sp.Symbol("k1", positive=True)
    c1 = sp.solve(2 * (k1 - 1 / (2 * eta1)) > 0, k1)
    c2 = sp.solve(sigma1 - 1 / (2 * eta1) > 0, eta1)
    return (f"; the printed mu~ is the largest mu meeting both conditions, and mu~ > 0 iff "
            f"{sp.sstr(c1)} and {sp.sstr(c2)} (as stated); gamma is exactly the constant left")


def check_omega(defs: Thm1Defs | None = None, gamma_scale: sp.Expr = 1) -> list[Row]:
    """The ultimate set Omega from ``V' <= -mu V + gamma`` (comparison lemma); ``gamma_scale``
    multiplies the constant of the comparison ODE (a mutation test sets 2)."""
    W0, g = sp.symbols("W0 gamma", positive=True)
    W = solve_linear_ode(mu, gamma_scale * g, W0)
    W = sp.simplify(W.doit())
    Winf = sp.limit(W, t, sp.oo)
    s = sp.Symbol("s", real=True)
    lmin = sp.Symbol("lambda_min", positive=True)
    nt = sp.Symbol("normTheta", positive=True)
    s_bound = max(sp.solve(sp.Eq(s**2 / 2, Winf), s), key=lambda e: e.could_extract_minus_sign()
                  is False)
    th_bound = sp.solve(sp.Eq(lmin * nt**2 / 2, Winf), nt)[0]
    printed_s = sp.sqrt(2 * g / mu)
    printed_th = sp.sqrt(2 * g / (mu * lmin))
    st1, _ = judge_equal(s_bound, printed_s)
    st2, _ = judge_equal(th_bound, printed_th)
    status = VERIFIED if st1 == st2 == VERIFIED else FALSIFIED
    return [Row("Theorem 1, Omega",
                "|s| <= sqrt(2gamma/mu~), ||Theta~|| <= sqrt(2gamma/(mu~ lambda_min(Gamma^-1)))",
                status,
                f"comparison ODE W' = -mu~ W + gamma solved: W = {sp.sstr(W)} -> {sp.sstr(Winf)};"
                " s^2/2 <= V and lambda_min(Gamma^-1)||Theta~||^2/2 <= V give the printed radii"
                " (an ultimate bound, reached as t -> oo)")]


def check_ideal(defs: Thm1Defs | None = None, dims=((1, "full"), (2, "full"))) -> list[Row]:
    """Ideal case eps = 0, Delta = 0: ``V' <= -mu V``, ``mu = min{2k1, 2 kappa sigma1/lambda}``."""
    all_defs = [defs] if defs is not None else [default_defs(n, g) for n, g in dims]
    claim = "eps = 0: V' = -k1 s^2 - kappa Theta~'P1 Theta~ <= -mu V, mu = min{2k1, 2kappa sigma1/lambda_max(Gamma^-1)}"  # noqa: E501
    for d in all_defs:
        zero = {d.eps: 0, **{x: 0 for x in d.Delta}}
        V_dot = vdot(d).xreplace(zero)
        Tt, n = d.Theta_t, d.n
        terms = [
            Term((2 * d.k1 - mu) * d.s**2 / 2, "mu <= 2 k1"),
            Term(d.kappa * (Tt.T * (d.P1 - sigma1 * sp.eye(n)) * Tt)[0, 0],
                 "lambda_min(P1) >= sigma1"),
            Term(lam / 2 * (2 * d.kappa * sigma1 / lam - mu) * _norm2(Tt),
                 "mu <= 2 kappa sigma1/lambda_max(Gamma^-1)"),
            Term(mu / 2 * (Tt.T * (lam * sp.eye(n) - inverse(d.Gamma)) * Tt)[0, 0],
                 "lambda_max(Gamma^-1) I - Gamma^-1 >= 0"),
        ]
        ok, parts = certificate_residual(-mu * d.V - V_dot, terms)
        if not ok:
            return [Row("Theorem 1, eps = 0", claim, FALSIFIED,
                        f"certificate for -mu V - V' fails at n={d.n}")]
    return [Row("Theorem 1, eps = 0", claim, VERIFIED,
                f"-mu V - V' = {parts} (identity proved)")]


def checks() -> list[Row]:
    """All rows of this module with the paper's definitions."""
    return check_eq23() + check_eq24() + check_omega() + check_ideal()


def mutate(defs: Thm1Defs, **changes: object) -> Thm1Defs:
    """Return ``defs`` with some definitions replaced (for mutation tests)."""
    return replace(defs, **changes)


__all__ = ["Thm1Defs", "default_defs", "vdot", "check_eq23", "check_eq24", "check_eq24_line1",
           "check_eq24_line2", "check_omega",
           "check_ideal", "checks", "mutate", "certificate_24a", "certificate_24b"]
