"""Identifiability: the weakest directions of P1 in parameter terms, in plain words.

By Lemma 1, H1 = -P1 Theta_tilde (+ Delta): every law built on H1 (and DREM, and any
estimator on the filtered regression (17)) learns Theta_tilde only along the directions
P1 excites. An eigenvector v of P1 with a small eigenvalue is a combination v^T Theta
the run teaches almost nothing about; its support says which parameters are
entangled. The correlation form C_ij = P1_ij / sqrt(P1_ii P1_jj) is the cosine between
two filtered regressor columns over P1's memory: 1 means the same signal.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from servolab.analysis.persistent_excitation import parameter_excitation
from servolab.data.result import Result

#: |cos| at or above which two columns are "the same signal" (exact up to round-off).
SAME_SIGNAL = 1.0 - 1e-9
#: |cos| at or above which two columns are reported as nearly collinear.
NEAR_COLLINEAR = 0.95


@dataclass(frozen=True)
class Identifiability:
    """What one P1 says about which parameters can be learnt.

    Attributes
    ----------
    param_names : list of str
        Names of the entries of Theta.
    t : float
        Time of the P1 analysed [s].
    P1 : ndarray, shape (p, p)
        The matrix.
    eigenvalues : ndarray
        Ascending eigenvalues of P1.
    eigenvectors : ndarray, shape (p, p)
        Matching unit eigenvectors (columns), sign chosen so the largest entry is > 0.
    null_directions : list of (float, ndarray)
        (eigenvalue, vector) pairs of the weak directions (eigenvalue <=
        ``rel_tol`` * largest), weakest first.
    correlation : ndarray, shape (p, p)
        Cosines between the filtered regressor columns.
    collinear_pairs : list of (int, int, float)
        Pairs with |cos| >= ``NEAR_COLLINEAR``, most collinear first.
    share : ndarray
        Per parameter, the part of its column not explained by the others (1 - R^2).
    reading : list of str
        The findings in plain words.
    """

    param_names: list[str]
    t: float
    P1: np.ndarray
    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    null_directions: list[tuple[float, np.ndarray]]
    correlation: np.ndarray
    collinear_pairs: list[tuple[int, int, float]]
    share: np.ndarray
    reading: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        return "\n".join(
            [f"identifiability at t = {self.t:g} s:"] + [f"- {line}" for line in self.reading]
        )


def _combination(v: np.ndarray, names: list[str], support: np.ndarray) -> str:
    """``v`` restricted to ``support`` as a readable combination of parameter names."""
    vs = v[support] / np.max(np.abs(v[support]))
    terms = []
    for c, j in zip(vs, support, strict=True):
        mag = "" if abs(abs(c) - 1.0) < 5e-3 else f"{abs(c):.2f} "
        terms.append(("- " if c < 0 else "+ ") + mag + names[j])
    text = " ".join(terms)
    return text[2:] if text.startswith("+ ") else "-" + text[1:]


def _size(ev: float, lmax: float) -> str:
    """An eigenvalue and its size relative to the largest, in words."""
    if lmax <= 0 or abs(ev) <= 1e-12 * lmax:
        return f"eigenvalue {ev:.1g}: zero up to round-off"
    return f"eigenvalue {ev:.2g}, {ev / lmax:.1e} of the largest"


def _read(
    ev: float,
    v: np.ndarray,
    lmax: float,
    C: np.ndarray,
    names: list[str],
    same: list[tuple[int, int]],
) -> tuple[str, tuple[int, int] | None]:
    """One weak direction in words, and the column pair it blames (if any).

    ``same`` lists the pairs already known to be the same signal: inside a larger
    cluster they count as one column, so that the blame falls on the next culprit.
    """
    support = np.flatnonzero(np.abs(v) >= 0.25 * np.max(np.abs(v)))
    size = _size(ev, lmax)
    if support.size == 1:
        return (f"a direction made mostly of {names[support[0]]} is weakly excited ({size})", None)
    if support.size == 2:
        i, j = (int(k) for k in support)
        cos = C[i, j]
        if abs(cos) >= SAME_SIGNAL:
            # Psi_j = c Psi_i: only Theta_i + c Theta_j enters; v ~ (c, -1) is not learnt
            c = -v[i] / v[j]
            one = abs(c - 1.0) < 1e-6
            learnt = f"{names[i]} + {names[j]}" if one else f"{names[i]} + {c:.3g} {names[j]}"
            return (
                f"the {names[i]} and {names[j]} columns are the same signal "
                f"(cos = {cos:.6f}): only their {'sum' if one else 'combination'} "
                f"{learnt} is learnt; how it is split is decided by Gamma and "
                f"Theta_hat(0), not by the data ({size})",
                (i, j),
            )
        return (
            f"the {names[i]} and {names[j]} columns are nearly collinear "
            f"(cos = {cos:.4f}): the combination {_combination(v, names, support)} is "
            f"weakly excited ({size}), so {names[i]} and {names[j]} are learnt only "
            f"slowly and poorly apart",
            (i, j),
        )
    # a larger cluster: its most collinear pair, a same-signal pair counting as one column
    best, pair = -1.0, None
    for a in support:
        for b in support:
            if a < b and (a, b) not in same and abs(C[a, b]) > best:
                best, pair = abs(C[a, b]), (int(a), int(b))
    text = f"the combination {_combination(v, names, support)} is weakly excited ({size})"
    if pair is not None and best >= NEAR_COLLINEAR:
        i, j = pair
        text += (
            f"; at its core the {names[i]} and {names[j]} columns are nearly collinear "
            f"(cos = {C[i, j]:.4f})"
        )
        return text, pair
    return text, None


def identifiability_of(
    P1: np.ndarray, param_names: list[str], t: float = np.nan, rel_tol: float = 1e-2
) -> Identifiability:
    """:func:`identifiability` for a bare matrix P1."""
    P = 0.5 * (np.asarray(P1, dtype=float) + np.asarray(P1, dtype=float).T)
    w, V = np.linalg.eigh(P)
    for k in range(V.shape[1]):
        if V[np.argmax(np.abs(V[:, k])), k] < 0:
            V[:, k] = -V[:, k]
    lmax = max(float(w[-1]), 0.0)
    weak = [(float(w[k]), V[:, k].copy()) for k in range(w.size) if w[k] <= rel_tol * lmax]
    d = np.sqrt(np.clip(np.diag(P), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        C = np.where(np.outer(d, d) > 0, P / np.outer(d, d), 0.0)
    p = P.shape[0]
    pairs = sorted(
        (
            (i, j, float(C[i, j]))
            for i in range(p)
            for j in range(i + 1, p)
            if abs(C[i, j]) >= NEAR_COLLINEAR
        ),
        key=lambda r: -abs(r[2]),
    )
    share, _ = parameter_excitation(P)
    names = list(param_names)
    same = [(i, j) for i, j, cos in pairs if abs(cos) >= SAME_SIGNAL]
    reading, blamed = [], set(same)
    for ev, v in weak:
        text, pair = _read(ev, v, lmax, C, names, same)
        reading.append(text)
        if pair is not None:
            blamed.add(pair)
    if not weak:
        reading.append(
            f"no direction below {rel_tol:g} of the largest eigenvalue: every "
            f"parameter is excited (lambda_min(P1) = {w[0]:.3g})"
        )
    rest = [(i, j, cos) for i, j, cos in pairs if (i, j) not in blamed]
    for i, j, cos in rest[:3]:
        reading.append(
            f"the {names[i]} and {names[j]} columns are nearly collinear (cos = {cos:.4f})"
        )
    if len(rest) > 3:
        reading.append(f"... and {len(rest) - 3} more column pairs with |cos| >= {NEAR_COLLINEAR}")
    low = [names[i] for i in range(p) if share[i] < 0.05]
    if low:
        reading.append(
            "parameters whose column is mostly explained by the others "
            f"(1 - R^2 < 0.05): {', '.join(low)}"
        )
    return Identifiability(
        param_names=names,
        t=float(t),
        P1=P,
        eigenvalues=w,
        eigenvectors=V,
        null_directions=weak,
        correlation=C,
        collinear_pairs=pairs,
        share=share,
        reading=reading,
    )


def identifiability(
    result: Result, t: float | None = None, rel_tol: float = 1e-2
) -> Identifiability:
    """The weakest directions of P1 (14) of a run, in parameter terms and plain words.

    Parameters
    ----------
    result : Result
        A run of any engine.
    t : float, optional
        Time of the P1 to analyse (default: the last sample).
    rel_tol : float
        Directions with eigenvalue <= ``rel_tol`` * lambda_max(P1) are reported.

    Returns
    -------
    Identifiability
        ``null_directions`` lists (eigenvalue, vector) pairs, weakest first;
        ``reading`` says what they mean. For sim-a: "the K2/J and a3/J columns are the
        same signal: only their sum K2/J + a3/J is learnt", and the a1/J, a2/J friction
        pair is nearly collinear.
    """
    i = result.t.size - 1 if t is None else result.at(t)
    return identifiability_of(result.P1[i], result.param_names, float(result.t[i]), rel_tol)
