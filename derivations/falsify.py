"""Numerical falsification search for inequalities.

An inequality is given as a *margin* ``m(point) = rhs - lhs`` that must be ``>= 0`` at every
point satisfying the assumptions.  Points are produced by a *sampler* that maps an
unconstrained vector ``z`` to a point that satisfies the assumptions by construction (for
example ``P1 = sigma1 I + B B'``, ``eps = eps_N tanh(z)``).  The search tries random
vectors, user-supplied adversarial points, and then a local minimisation of the margin
(Nelder-Mead from the worst random points), so adversarial directions are also explored.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import numpy as np

__all__ = ["SearchResult", "search"]


@dataclass(frozen=True)
class SearchResult:
    """Outcome of :func:`search`.

    Attributes
    ----------
    counterexample : dict or None
        The point (as produced by the sampler) with a negative margin, if any.
    margin : float
        The smallest margin seen (negative iff a counterexample was found).
    tried : int
        How many points were evaluated.
    """

    counterexample: Mapping[str, object] | None
    margin: float
    tried: int

    @property
    def found(self) -> bool:
        """True if a counterexample was found."""
        return self.counterexample is not None

    def describe(self) -> str:
        """One-line summary for a report note."""
        if self.found:
            pts = ", ".join(f"{k}={_fmt(v)}" for k, v in self.counterexample.items())
            return f"counterexample (margin {self.margin:.3g}): {pts}"
        return f"no counterexample in {self.tried} points (smallest margin {self.margin:.3g})"


def positive(x: float) -> float:
    """A positive number from any real ``x`` (softplus, plus 1e-3 to stay off 0): how the
    searches map an unconstrained sample to a gain or bound that must be positive."""
    return float(np.log1p(np.exp(-abs(x))) + max(x, 0.0)) + 1e-3


def _fmt(v: object) -> str:
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        return f"{float(a):.4g}"
    return np.array2string(a, precision=3, suppress_small=True, separator=",").replace("\n", "")


def search(
    margin: Callable[[Mapping[str, object]], float],
    sampler: Callable[[np.ndarray], Mapping[str, object]],
    dim: int,
    n_random: int = 2000,
    adversarial: Iterable[Mapping[str, object]] = (),
    n_optimize: int = 5,
    seed: int = 0,
    tol: float = 1e-9,
) -> SearchResult:
    """Look for a point with ``margin < -tol * scale``.

    Parameters
    ----------
    margin : callable
        ``point -> rhs - lhs``.  May return a tuple ``(value, scale)``; the test is then
        ``value < -tol * max(1, scale)`` (relative round-off).
    sampler : callable
        ``z (shape (dim,)) -> point`` satisfying the assumptions.
    dim : int
        Length of ``z``.
    n_random : int
        Number of random vectors ``z ~ N(0, 2^2)``.
    adversarial : iterable of points
        Hand-made extreme points (already satisfying the assumptions).
    n_optimize : int
        Number of local minimisations started from the worst random points.
    seed : int
        Random seed (the search is reproducible).
    tol : float
        Relative tolerance for round-off.

    Returns
    -------
    SearchResult
    """
    from scipy.optimize import minimize  # here: only the searches need scipy

    rng = np.random.default_rng(seed)
    tried = 0
    best = (np.inf, None)

    def evaluate(point: Mapping[str, object]) -> float:
        nonlocal tried, best
        tried += 1
        val = margin(point)
        value, scale = val if isinstance(val, tuple) else (val, 1.0)
        value = float(value)
        if not np.isfinite(value):
            return np.inf
        rel = value / max(1.0, float(scale))
        if rel < best[0]:
            best = (rel, point)
        return rel

    for point in adversarial:
        if evaluate(point) < -tol:
            return SearchResult(dict(point), best[0], tried)
    zs = rng.normal(scale=2.0, size=(n_random, dim))
    vals = np.array([evaluate(sampler(z)) for z in zs])
    if best[0] < -tol:
        return SearchResult(dict(best[1]), best[0], tried)
    for idx in np.argsort(vals)[:n_optimize]:
        res = minimize(lambda z: evaluate(sampler(z)), zs[idx], method="Nelder-Mead",
                       options={"maxiter": 150 * dim, "xatol": 1e-10, "fatol": 1e-14})
        del res
        if best[0] < -tol:
            return SearchResult(dict(best[1]), best[0], tried)
    return SearchResult(None, best[0], tried)
