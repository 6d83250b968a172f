"""Shared machinery: symbols, generic functions of time, zero tests, verdicts.

Every check in :mod:`derivations` is a function that takes its *definitions* as an
overridable argument and returns :class:`Row` objects.  The verdict of a row comes from
SymPy (an expression that simplifies to zero, a solved ODE, an explicit certificate) or
from a numerical falsification search (:mod:`derivations.falsify`) -- never from a
hard-coded answer.  The paper's printed result enters only as the *claim* that the
derived expression is compared against.
"""

from __future__ import annotations

import functools
import random
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import sympy as sp
from sympy.core.function import AppliedUndef
from sympy.polys.domains import QQ
from sympy.polys.orderings import lex
from sympy.polys.polyerrors import CoercionFailed
from sympy.polys.rings import PolyRing

__all__ = [
    "VERIFIED",
    "CORRECTED",
    "FALSIFIED",
    "UNVERIFIABLE",
    "GAP",
    "READING",
    "EXAMPLE",
    "ERROR",
    "STATUSES",
    "Row",
    "Term",
    "t",
    "r",
    "fvec",
    "fmat",
    "svec",
    "smat",
    "fn",
    "freeze",
    "is_zero",
    "numeric_residual",
    "judge_equal",
    "ddt",
    "solve_linear_ode",
    "certificate_residual",
    "short",
    "inverse",
    "RationalForm",
]

VERIFIED = "verified"
CORRECTED = "corrected"
FALSIFIED = "falsified"
UNVERIFIABLE = "unverifiable"
#: a step the paper does not justify and the checks cannot close (the note says why)
GAP = "gap"
#: a row that reports how the text reads (a cited result, a wording): nothing is computed that
#: could come out otherwise, so it is counted apart from the verdicts in the summaries
READING = "reading"
ERROR = "error"
#: a row that checks one input (a regressor, an instance): it is not a counterexample, which
#: proves nothing general ("verified" is kept for statements proved for every input)
EXAMPLE = "example"
STATUSES = (VERIFIED, CORRECTED, FALSIFIED, UNVERIFIABLE, GAP, EXAMPLE, READING, ERROR)

#: time and a dummy integration variable
t = sp.Symbol("t", real=True)
r = sp.Symbol("r", real=True)


@dataclass(frozen=True)
class Row:
    """One line of the report.

    Parameters
    ----------
    equation : str
        Where in the paper, e.g. ``"(11)"`` or ``"Lemma 1 (18)"``.
    claim : str
        What the paper states, in words or plain-text formulae.
    status : str
        One of :data:`STATUSES`.
    note : str
        The correction, counterexample or evidence.
    """

    equation: str
    claim: str
    status: str
    note: str = ""

    def as_dict(self) -> dict[str, str]:
        """Return the row as a JSON-ready dictionary."""
        return {
            "equation": self.equation,
            "claim": self.claim,
            "status": self.status,
            "note": self.note,
        }


# ---------------------------------------------------------------------------------------
# generic objects
# ---------------------------------------------------------------------------------------


def fn(name: str, arg: sp.Expr = t) -> sp.Expr:
    """A generic real scalar function of time, ``name(arg)``."""
    return sp.Function(name, real=True)(arg)


def fvec(name: str, n: int, arg: sp.Expr = t) -> sp.Matrix:
    """Column vector of ``n`` generic real functions ``name_i(arg)``."""
    return sp.Matrix([fn(f"{name}_{i}", arg) for i in range(n)])


def fmat(name: str, n: int, symmetric: bool = False, arg: sp.Expr = t) -> sp.Matrix:
    """``n``-by-``n`` matrix of generic real functions of time (optionally symmetric)."""

    def entry(i: int, j: int) -> sp.Expr:
        if symmetric and j < i:
            i, j = j, i
        return fn(f"{name}_{i}{j}", arg)

    return sp.Matrix(n, n, entry)


def svec(name: str, n: int, **assumptions: bool) -> sp.Matrix:
    """Column vector of ``n`` real constant symbols."""
    assumptions.setdefault("real", True)
    return sp.Matrix([sp.Symbol(f"{name}_{i}", **assumptions) for i in range(n)])


def smat(name: str, n: int, symmetric: bool = False, diagonal: bool = False) -> sp.Matrix:
    """``n``-by-``n`` matrix of real constant symbols (optionally symmetric or diagonal)."""
    if diagonal:
        return sp.diag(*[sp.Symbol(f"{name}_{i}{i}", positive=True) for i in range(n)])

    def entry(i: int, j: int) -> sp.Expr:
        if symmetric and j < i:
            i, j = j, i
        return sp.Symbol(f"{name}_{i}{j}", real=True)

    return sp.Matrix(n, n, entry)


@functools.lru_cache(maxsize=64)
def _inverse(m: sp.ImmutableMatrix) -> sp.ImmutableMatrix:
    return m.inv()


def inverse(m: sp.MatrixBase) -> sp.Matrix:
    """``m.inv()``, computed once per matrix and process (the symbolic inverse of a generic
    P1(t) costs 0.1-0.3 s, and Theorem 2's checks need it again and again)."""
    return sp.Matrix(_inverse(sp.ImmutableMatrix(m)))


def short(expr: object, limit: int = 160) -> str:
    """Plain-text form of an expression, cut to ``limit`` characters."""
    text = sp.sstr(expr)
    return text if len(text) <= limit else text[: limit - 3] + "..."


# ---------------------------------------------------------------------------------------
# differentiation along the definitions
# ---------------------------------------------------------------------------------------


def _derivative_key(expr: sp.Expr) -> sp.Expr:
    return sp.Derivative(expr, t)


def ddt(expr: sp.Expr | sp.Matrix, rules: Mapping[sp.Expr, sp.Expr]) -> sp.Expr | sp.Matrix:
    """Differentiate with respect to ``t`` and replace first derivatives by ``rules``.

    Parameters
    ----------
    expr : sympy expression or Matrix
        Expression in generic functions of time.
    rules : mapping
        ``{f(t): rhs}``: the right-hand side of the ODE that defines ``f``.  Functions
        not in ``rules`` keep their derivative ``Derivative(f(t), t)``.

    Returns
    -------
    sympy expression or Matrix
        ``d expr / dt`` along the definitions.
    """
    repl = {_derivative_key(k): v for k, v in rules.items()}
    d = sp.diff(expr, t)
    return d.xreplace(repl)


# ---------------------------------------------------------------------------------------
# zero tests
# ---------------------------------------------------------------------------------------


def _as_list(expr: sp.Expr | sp.MatrixBase | Sequence[sp.Expr]) -> list[sp.Expr]:
    if isinstance(expr, sp.MatrixBase):
        return list(expr)
    if isinstance(expr, list | tuple):
        return [sp.sympify(e) for e in expr]
    return [sp.sympify(expr)]


def freeze(expr: sp.Expr | sp.MatrixBase) -> tuple[sp.Expr | sp.MatrixBase, dict]:
    """Replace derivatives and applied generic functions by plain real symbols.

    A pointwise identity in functions of time holds iff it holds with every function value
    and every derivative value replaced by an independent symbol (they can be prescribed
    independently at any instant).  The result is a rational (or algebraic) expression in
    ordinary symbols that :func:`sympy.cancel` can decide.

    Returns
    -------
    frozen, mapping
        The frozen expression and the mapping ``{symbol: original}``.
    """
    atoms: set[sp.Expr] = set()
    for e in _as_list(expr):
        atoms |= e.atoms(sp.Derivative)
    repl: dict[sp.Expr, sp.Symbol] = {}
    for i, d in enumerate(sorted(atoms, key=sp.default_sort_key)):
        repl[d] = sp.Symbol(f"_d{i}_{_name(d)}", real=True)
    out = expr.xreplace(repl) if repl else expr
    funcs: set[sp.Expr] = set()
    for e in _as_list(out):
        funcs |= e.atoms(AppliedUndef)
    frepl = {
        f: sp.Symbol(f"_f{i}_{_name(f)}", real=True)
        for i, f in enumerate(sorted(funcs, key=sp.default_sort_key))
    }
    out = out.xreplace(frepl) if frepl else out
    back = {v: k for k, v in {**repl, **frepl}.items()}
    return out, back


def _name(e: sp.Expr) -> str:
    if isinstance(e, sp.Derivative):
        return "D" + _name(e.expr)
    if isinstance(e, AppliedUndef):
        return e.func.__name__
    return "x"


def _random_point(syms: Sequence[sp.Symbol], rng: random.Random) -> dict[sp.Symbol, sp.Expr]:
    point = {}
    for s in syms:
        if s.is_positive:
            point[s] = sp.Rational(rng.randint(50, 200), 97)
        else:
            point[s] = sp.Rational(rng.randint(-200, 200), 97)
    return point


def _nonzero_at_random_points(e: sp.Expr, trials: int, seed: int,
                              prepare: Callable[[sp.Expr], sp.Expr] = lambda a: a) -> bool:
    """True if ``e``'s exact value at one of ``trials`` random rational points (``prepare``d,
    then evaluated to 30 digits) is non-zero and finite.  False means "no witness found"."""
    syms = sorted(e.free_symbols, key=sp.default_sort_key)
    rng = random.Random(seed)
    for _ in range(trials):
        try:
            value = complex(sp.N(prepare(e.xreplace(_random_point(syms, rng))), 30))
        except (TypeError, ValueError, ZeroDivisionError):
            continue
        if value == value and abs(value) > 1e-12 and abs(value) != float("inf"):
            return True
    return False


def _numerically_nonzero(e: sp.Expr, trials: int = 3) -> bool:
    """True if ``e`` is provably not identically zero: its exact value at a random rational
    point (evaluated to 30 digits) is non-zero.  False means "no witness found"."""
    if e.has(sp.Integral):
        return False
    return _nonzero_at_random_points(e, trials, seed=12345)


def _integrals_by_quadrature(e: sp.Expr) -> sp.Expr:
    """Each integral of ``e`` evaluated to 30 digits: evaluated whole, a sum of integrals
    that cancel (an identity) would make evalf raise its precision again and again."""
    return e.replace(lambda a: isinstance(a, sp.Integral), lambda a: a.evalf(30))


def _instance_nonzero(e: sp.Expr, trials: int = 2) -> bool:
    """True if ``e`` (an expression in generic functions of time, holding integrals) is
    provably not identically zero: it is non-zero for one instance of its functions, every
    generic function a constant ``f(x) = c_f`` (its derivatives 0), at a random rational
    point, the integrals evaluated numerically to 30 digits.  False means "no witness"."""
    consts = {f: sp.Symbol(f"_c_{f.func.__name__}", real=True)
              for f in e.atoms(AppliedUndef)}
    inst = e.xreplace(consts).replace(lambda a: isinstance(a, sp.Derivative),
                                      lambda a: a.doit())
    if inst.has(AppliedUndef, sp.Derivative, sp.Subs):
        return False
    return _nonzero_at_random_points(inst, trials, seed=54321, prepare=_integrals_by_quadrature)


class RationalForm:
    """Expressions as ``numerator / denominator`` over one sparse polynomial ring.

    Every part of an expression that is not a sum, a product, an integer power or a rational
    number (a symbol, ``sqrt(x)``, ``exp(x)``, ``Abs(x)``, ...) is a generator of the ring,
    independent of the others; the expression tree is evaluated in the ring without
    expanding it as SymPy expressions (``together``/``expand`` are what made the zero tests
    slow).  The denominator is kept as a product of monic factors with exponents (a sum
    brings its terms to the least common multiple of their factors), so an expression is
    identically zero iff its numerator is the zero polynomial: the denominator is a product
    of polynomials none of which is zero.  A zero numerator is therefore a proof that the
    expression is 0 wherever it is defined, with its generators free; a non-zero numerator
    proves nothing when generators are related (``sqrt(x)**2 = x``).

    Parameters
    ----------
    exprs : sequence of expressions
        Evaluated over one ring (the attribute ``ring``, a SymPy ``PolyRing``); the
        attribute ``parts`` holds ``(numerator, {factor: exponent})`` for each.
    """

    def __init__(self, exprs: Sequence[sp.Expr]) -> None:
        gens: dict[sp.Expr, None] = {}
        for e in exprs:
            self._collect(sp.sympify(e), gens, set())
        self.ring = PolyRing(list(gens) or [sp.Dummy("_1")], QQ, lex)
        self._gen = dict(zip(gens, self.ring.gens, strict=False))
        self._memo: dict[sp.Expr, tuple] = {}
        self.parts = [self._eval(sp.sympify(e)) for e in exprs]

    @staticmethod
    def _atom(e: sp.Expr) -> tuple[sp.Expr, int] | None:
        """``(generator, exponent)`` for a leaf of the tree, None for a sum/product/power
        that is evaluated (rational numbers are ground elements)."""
        if e.is_Rational or e.is_Add or e.is_Mul:
            return None
        if e.is_Pow:
            b, x = e.args
            if x.is_Integer:
                return None
            if x.is_Rational:  # b**(p/q) = (b**(1/q))**p
                return sp.Pow(b, sp.Rational(1, x.q), evaluate=False), int(x.p)
        return e, 1

    def _collect(self, e: sp.Expr, gens: dict, seen: set) -> None:
        if e in seen:
            return
        seen.add(e)
        atom = self._atom(e)
        if atom is not None:
            gens.setdefault(atom[0], None)
        elif e.is_Add or e.is_Mul:
            for a in e.args:
                self._collect(a, gens, seen)
        elif e.is_Pow:
            self._collect(e.args[0], gens, seen)

    def _eval(self, e: sp.Expr) -> tuple:
        hit = self._memo.get(e)
        if hit is not None:
            return hit
        ring = self.ring
        if e.is_Rational:
            out = (ring.ground_new(QQ(int(e.p), int(e.q))), {})
        elif e.is_Add:
            out = (ring.zero, {})
            for a in e.args:
                out = self._add(out, self._eval(a))
        elif e.is_Mul:
            out = (ring.one, {})
            for a in e.args:
                out = self._mul(out, self._eval(a))
        else:
            atom = self._atom(e)
            if atom is None:  # integer power
                out = self._pow(self._eval(e.args[0]), int(e.args[1]))
            else:
                out = self._pow((self._gen[atom[0]], {}), atom[1])
        self._memo[e] = out
        return out

    @staticmethod
    def _add(a: tuple, b: tuple) -> tuple:
        (na, da), (nb, db) = a, b
        if not na:
            return b
        if not nb:
            return a
        if da == db:
            return na + nb, da
        lcm = dict(da)
        for f, k in db.items():
            lcm[f] = max(lcm.get(f, 0), k)
        for f, k in lcm.items():
            if da.get(f, 0) < k:
                na = na * f ** (k - da.get(f, 0))
            if db.get(f, 0) < k:
                nb = nb * f ** (k - db.get(f, 0))
        return na + nb, lcm

    @staticmethod
    def _mul(a: tuple, b: tuple) -> tuple:
        (na, da), (nb, db) = a, b
        den = dict(da)
        for f, k in db.items():
            den[f] = den.get(f, 0) + k
        return na * nb, den

    def _pow(self, a: tuple, k: int) -> tuple:
        num, den = a
        if k >= 0:
            return num**k, {f: j * k for f, j in den.items()}
        if not num:
            raise ZeroDivisionError("1/0 in a zero test")
        # 1/(num/den) = den/num: num's constant goes to the numerator, its monic part below
        top = self.ring.one
        for f, j in den.items():
            top = top * f**j
        lc = num.LC
        top = top * self.ring.ground_new(1 / lc)
        low = {} if num.is_ground else {num.monic(): 1}
        return self._pow((top, low), -k)

    def is_zero(self, i: int = 0) -> bool:
        """True if expression ``i`` is identically 0 (its numerator is the zero polynomial)."""
        return not self.parts[i][0]


@functools.lru_cache(maxsize=4096)
def _ring_zero(e: sp.Expr) -> bool:
    """True if ``e`` is 0 as a rational function of its generators (:class:`RationalForm`:
    sparse ring arithmetic; non-polynomial parts such as ``exp(x)`` count as independent
    generators, so True is a proof; False proves nothing)."""
    if e == 0:
        return True
    try:
        return RationalForm([e]).is_zero()
    except (sp.PolynomialError, CoercionFailed, TypeError, ValueError, ZeroDivisionError):
        return False


@functools.lru_cache(maxsize=4096)
def _cancels(e: sp.Expr) -> bool:
    """True if ``e`` is 0 as a rational function after ``expand`` (``cancel``)."""
    try:
        return sp.cancel(sp.together(sp.expand(e))) == 0
    except (sp.PolynomialError, TypeError, ValueError):
        return False


@functools.lru_cache(maxsize=4096)
def _simplifies(e: sp.Expr) -> bool:
    return sp.simplify(e) == 0


def is_zero(expr: sp.Expr | sp.MatrixBase | Sequence[sp.Expr]) -> bool | None:
    """Decide whether ``expr`` (scalar or every matrix entry) is identically zero.

    Returns
    -------
    True if SymPy proves it zero; ``None`` if SymPy could not decide.  (Non-zero is decided
    numerically by :func:`numeric_residual`.)
    """
    entries = _as_list(expr)
    frozen, _ = freeze(sp.Matrix(entries))
    for e, orig in zip(frozen, entries, strict=True):
        # cheapest proof first; a numerical witness of non-zero ends the search (no method
        # could prove such an expression zero); simplify only when everything else fails
        if _ring_zero(e):
            continue
        if _numerically_nonzero(e):
            return None
        if _cancels(e):
            continue
        if orig.has(sp.Integral) and _instance_nonzero(orig):
            return None
        if orig.has(sp.Integral) and _is_zero_integral(orig):
            continue
        if _simplifies(e):
            continue
        return None
    return True


def _is_zero_integral(e: sp.Expr) -> bool:
    """Zero test for expressions holding integrals: pull factors free of the integration
    variable out of each integrand, then simplify."""

    def pull(integral: sp.Integral) -> sp.Expr:
        var = integral.limits[0][0]
        body = sp.expand(sp.powsimp(sp.expand(integral.function), combine="exp"))
        terms = sp.Add.make_args(sp.expand(sp.expand_power_exp(body)))
        total = sp.S.Zero
        for term in terms:
            indep, dep = term.as_independent(var, as_Add=False)
            total += indep * sp.Integral(dep, *integral.limits)
        return total

    x = e.replace(lambda a: isinstance(a, sp.Integral), pull)
    x = sp.expand(sp.expand_power_exp(sp.expand(x)))
    return x == 0 or sp.simplify(x) == 0


def numeric_residual(
    expr: sp.Expr | sp.MatrixBase | Sequence[sp.Expr],
    seed: int = 0,
    trials: int = 8,
    positive: Iterable[sp.Symbol] = (),
) -> tuple[float, dict[str, float]]:
    """Largest absolute value of ``expr`` at random points.

    Symbols declared positive (or listed in ``positive``) get values in ``[0.5, 2]``; the
    others in ``[-2, 2]``.  Returns the worst magnitude and the point where it occurred.
    """
    frozen, back = freeze(sp.Matrix(_as_list(expr)))
    syms = sorted(frozen.free_symbols, key=sp.default_sort_key)
    pos = set(positive)
    rng = random.Random(seed)
    worst, where = 0.0, {}
    for _ in range(trials):
        point = {}
        for s in syms:
            if s.is_positive or s in pos:
                point[s] = sp.Rational(rng.randint(50, 200), 100)
            else:
                point[s] = sp.Rational(rng.randint(-200, 200), 100)
        vals = []
        for e in frozen:
            try:
                v = complex(sp.N(e.xreplace(point), 20))
            except (TypeError, ValueError, ZeroDivisionError):
                continue
            vals.append(abs(v))
        if vals and max(vals) > worst:
            worst = max(vals)
            where = {sp.sstr(back.get(s, s)): float(point[s]) for s in syms}
    return worst, where


def judge_equal(
    derived: sp.Expr | sp.MatrixBase,
    printed: sp.Expr | sp.MatrixBase,
    corrections: Sequence[tuple[str, sp.Expr | sp.MatrixBase]] = (),
) -> tuple[str, str]:
    """Compare a derived expression with the printed one (and candidate corrections).

    Parameters
    ----------
    derived : expression or Matrix
        What follows from the definitions.
    printed : expression or Matrix
        The paper's claim.
    corrections : sequence of (description, expression)
        Candidate corrected forms; each is *checked*, not trusted.

    Returns
    -------
    status, note
        ``verified`` if ``derived - printed`` is identically zero; ``corrected`` if it is
        not but a candidate correction is; ``falsified`` (with a numerical counterexample)
        if neither is; ``unverifiable`` if SymPy cannot decide and no counterexample is
        found.
    """
    d = sp.Matrix(_as_list(derived))
    p = sp.Matrix(_as_list(printed))
    if d.shape != p.shape:
        return FALSIFIED, f"shape mismatch: derived {d.shape}, printed {p.shape}"
    if is_zero(d - p):
        return VERIFIED, "derived - printed simplifies to 0"
    worst, where = numeric_residual(d - p)
    for desc, corr in corrections:
        c = sp.Matrix(_as_list(corr))
        if c.shape == d.shape and is_zero(d - c):
            note = f"printed form is wrong (|derived - printed| = {worst:.3g} at {where}); "
            return CORRECTED, note + f"corrected: {desc} (derived - corrected simplifies to 0)"
    if worst > 1e-9:
        return FALSIFIED, f"derived - printed = {short(d - p)}; = {worst:.3g} at {where}"
    return UNVERIFIABLE, "SymPy could not simplify derived - printed to 0; no numeric witness"


# ---------------------------------------------------------------------------------------
# linear first-order ODEs, solved once by SymPy's ODE solver
# ---------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def _generic_linear_solution() -> tuple[sp.Expr, sp.Symbol, sp.Symbol, sp.Function]:
    """Solve ``y' = -a y + g(t), y(0) = y0`` with SymPy's first-order linear solver
    (``FirstLinear``, what :func:`sympy.dsolve` runs for the hint ``1st_linear``; called
    directly, without dsolve's classification of the equation against every other hint,
    which costs ten times the solution). ``FirstLinear`` is not public SymPy: where a
    release has moved it, :func:`sympy.dsolve` with that hint gives the same solution."""
    a = sp.Symbol("_a", positive=True)
    y0 = sp.Symbol("_y0", real=True)
    g = sp.Function("_g", real=True)
    y = sp.Function("_y", real=True)
    ode = y(t).diff(t) + a * y(t) - g(t)
    try:
        from sympy.solvers.ode.single import FirstLinear, SingleODEProblem
    except ImportError:
        sol = sp.dsolve(ode, y(t), hint="1st_linear", simplify=False)
    else:
        (sol,) = FirstLinear(SingleODEProblem(ode, y(t), t)).get_general_solution()
    # the integrating factor's integral of the constant a, done as dsolve does
    sol = sol.rhs.replace(lambda e: isinstance(e, sp.Integral) and not e.has(g),
                          lambda e: e.doit())
    # the solver returns an antiderivative; fix it as the integral from 0 (the constant is C1)
    sol = sol.replace(
        lambda e: isinstance(e, sp.Integral) and len(e.limits[0]) == 1,
        lambda e: sp.Integral(e.function.subs(t, r), (r, 0, t)),
    )
    (c1,) = sol.free_symbols - {t, a}
    c1_val = sp.solve(sp.Eq(sol.subs(t, 0).doit(), y0), c1)[0]
    sol = sp.expand(sol.subs(c1, c1_val))
    return sol, a, y0, g


def solve_linear_ode(a: sp.Expr, forcing: sp.Expr, y0: sp.Expr) -> sp.Expr:
    """Solution of ``y' = -a y + forcing(t)``, ``y(0) = y0`` (``a`` constant).

    The generic solution is obtained once from SymPy's ODE solver (the ``1st_linear`` of
    :func:`sympy.dsolve`) and the forcing is
    substituted into it; ``forcing`` may contain generic functions of ``t``.
    """
    sol, a_s, y0_s, g = _generic_linear_solution()
    forcing = sp.sympify(forcing)
    out = sol.subs({a_s: a, y0_s: y0})
    return out.replace(
        lambda e: isinstance(e, AppliedUndef) and e.func == g,
        lambda e: forcing.subs(t, e.args[0]),
    ).doit() if forcing == 0 else out.replace(
        lambda e: isinstance(e, AppliedUndef) and e.func == g,
        lambda e: forcing.subs(t, e.args[0]),
    )


# ---------------------------------------------------------------------------------------
# inequality certificates
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Term:
    """A term of a non-negativity certificate.

    Parameters
    ----------
    expr : expression
        The term itself.
    reason : str
        Why it is non-negative: ``"square"`` (checked: ``weight * base**2`` with SymPy
        proving ``weight >= 0``), or an assumption of the paper, stated in words.
    weight, base : expression, optional
        For squares only.
    """

    expr: sp.Expr
    reason: str
    weight: sp.Expr | None = None
    base: sp.Expr | None = None
    label: str = ""

    @staticmethod
    def square(weight: sp.Expr, base: sp.Expr | sp.MatrixBase, label: str = "") -> Term:
        """``weight * |base|^2`` for a scalar or a vector ``base``."""
        b = sp.Matrix(_as_list(base))
        return Term(weight * (b.T * b)[0, 0], "square", weight, b, label)


def certificate_residual(slack: sp.Expr, terms: Sequence[Term]) -> tuple[bool, str]:
    """Check ``slack == sum(terms)`` identically and that every square has weight >= 0.

    Returns
    -------
    ok, note
        ``ok`` is True when the identity is proved and every square weight is provably
        non-negative; ``note`` lists the terms.
    """
    for term in terms:
        if term.reason == "square" and not sp.sympify(term.weight).is_nonnegative:
            return False, f"weight {term.weight} not provably >= 0"
    total = sp.Add(*[term.expr for term in terms])
    ok = is_zero(slack - total) is True
    parts = "; ".join(
        f"{short(term.weight)}*|{term.label or short(list(term.base), 60)}|^2"
        if term.reason == "square"
        else f"[{term.reason}]"
        for term in terms
    )
    return ok, parts


def call_safely(func: Callable[[], list[Row]], equation: str) -> list[Row]:
    """Run a check, turning an exception into an ``error`` row."""
    try:
        return func()
    except Exception as exc:  # noqa: BLE001 - a check that errors is reported, not raised
        return [Row(equation, "check raised an exception", ERROR, f"{type(exc).__name__}: {exc}")]
