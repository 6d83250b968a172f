"""Persistent excitation: Lemma 2's online test and a study of which references excite what.

Lemma 2: Psi is PE if and only if P1 of (14) is positive definite, i.e.
lambda_min(P1) > sigma_1 > 0. :func:`pe_test` applies that test at every sample of a
run, on P1 itself and on its *identifiable part* (identical regressor columns merged,
the rule DREM uses, :func:`servolab.kernels.laws.collinear_groups`): with the section V
regressor, which holds -x2 twice, P1 is singular whatever the reference, and only the
merged test can ever say "PE".

:func:`excitation_study` runs a grid of sinusoidal references and reports, per
parameter, how much of its regressor column is not explained by the others
(:func:`parameter_excitation`), i.e. which references excite which parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from servolab.data.result import Result
from servolab.data.scenario import Scenario
from servolab.kernels import excitation as ek
from servolab.kernels import laws as lk

#: Relative size below which an eigenvalue of the correlation matrix counts as zero.
RANK_RTOL = 1e-12


def merged_matrix(
    P1: np.ndarray, psi: np.ndarray, psi_f: np.ndarray
) -> tuple[np.ndarray, list[list[int]]]:
    """P1 with identical regressor columns merged, and the groups (column indices).

    Uses the DREM kernel :func:`~servolab.kernels.laws.collinear_groups` (identical
    current values of Psi and Psi_f and cos^2 = 1 in the P1 Gram). Columns that are not
    excited are left out.
    """
    p = P1.shape[0]
    rep = np.empty(p, dtype=np.int64)
    lk.collinear_groups(
        np.ascontiguousarray(P1),
        np.ascontiguousarray(psi),
        np.ascontiguousarray(psi_f),
        lk.COLLINEAR_TOL,
        lk.ACTIVE_TOL,
        rep,
    )
    firsts = [j for j in range(p) if rep[j] == j]
    groups = [[j for j in range(p) if rep[j] == r] for r in firsts]
    return P1[np.ix_(firsts, firsts)], groups


def parameter_excitation(P: np.ndarray, rtol: float = RANK_RTOL) -> tuple[np.ndarray, np.ndarray]:
    """Per-parameter excitation of a regression with information matrix ``P``.

    Returns ``(share, excitation)``: ``share[i] = 1 / (C^-1)_ii`` in [0, 1], the part of
    column i not explained by the other columns (1 - R_i^2, C the correlation form of
    ``P``), and ``excitation[i] = share[i] P_ii = 1 / (P^-1)_ii``, the information about
    Theta_i alone (the Schur complement: what a leakage -kappa Gamma P1 of (29) can act
    on). Both are 0 for a column in an exactly collinear group (eigenvalues of C below
    ``rtol`` times the largest count as zero) and for a column that is not excited.
    """
    P = 0.5 * (np.asarray(P, dtype=float) + np.asarray(P, dtype=float).T)
    d = np.sqrt(np.clip(np.diag(P), 0.0, None))
    share = np.zeros(P.shape[0])
    on = d > 0
    if not np.any(on):
        return share, share.copy()
    C = P[np.ix_(on, on)] / np.outer(d[on], d[on])
    w, V = np.linalg.eigh(C)
    zero = w <= rtol * max(w[-1], 0.0)
    inv_diag = (V[:, ~zero] ** 2 / w[~zero]).sum(axis=1)
    touches_null = (V[:, zero] ** 2).sum(axis=1) > 1e-12
    share[on] = np.where(touches_null, 0.0, 1.0 / inv_diag)
    return share, share * np.diag(P)


@dataclass(frozen=True)
class PETest:
    """Lemma 2's test over a run.

    Attributes
    ----------
    t : ndarray
        Sample times [s].
    margin : ndarray
        lambda_min(P1) at each sample (Lemma 2, the kernel ``pe_margin``).
    margin_merged : ndarray
        lambda_min of P1 with identical columns merged (the identifiable part).
    sigma1 : float
        The threshold.
    verdict, verdict_merged : ndarray of bool
        ``margin > sigma1`` and ``margin_merged > sigma1``.
    groups : list of list of int
        The merged column groups at the last sample.
    """

    t: np.ndarray
    margin: np.ndarray
    margin_merged: np.ndarray
    sigma1: float
    verdict: np.ndarray
    verdict_merged: np.ndarray
    groups: list[list[int]]

    @staticmethod
    def _first(t: np.ndarray, v: np.ndarray) -> float | None:
        """First time after which ``v`` stays True to the end (None if never)."""
        if not v[-1]:
            return None
        bad = np.flatnonzero(~v)
        return float(t[0] if bad.size == 0 else t[min(bad[-1] + 1, t.size - 1)])

    @property
    def pe_from(self) -> float | None:
        """Time from which P1 passes the test for good (None: it fails at the end)."""
        return self._first(self.t, self.verdict)

    @property
    def merged_pe_from(self) -> float | None:
        """Time from which the merged P1 passes the test for good."""
        return self._first(self.t, self.verdict_merged)

    def summary(self) -> str:
        """The verdict in words."""

        def say(name: str, frm: float | None, v: np.ndarray, m: np.ndarray) -> str:
            share = 100.0 * float(np.mean(v))
            end = f"lambda_min = {m[-1]:.3g} at the end"
            if frm is None:
                return f"{name}: not PE at the end ({end}; passes on {share:.0f} % of samples)"
            return f"{name}: PE from t = {frm:.3g} s on ({end})"

        merged = [g for g in self.groups if len(g) > 1]
        return "; ".join(
            [
                f"sigma_1 = {self.sigma1:g}",
                say("P1", self.pe_from, self.verdict, self.margin),
                say(
                    f"P1 with columns {merged} merged" if merged else "P1 (nothing to merge)",
                    self.merged_pe_from,
                    self.verdict_merged,
                    self.margin_merged,
                ),
            ]
        )


def pe_test(result: Result, sigma1: float = 1e-4, every: int = 1) -> PETest:
    """Lemma 2's online test lambda_min(P1) > ``sigma1`` at every ``every``-th sample.

    Parameters
    ----------
    result : Result
        A run (any engine).
    sigma1 : float
        Threshold sigma_1 > 0 of Lemma 2 (in the units of P1: Psi_f^2 s).
    every : int
        Stride over the samples.

    Returns
    -------
    PETest
    """
    idx = np.arange(0, result.t.size, every)
    margin = np.array([ek.pe_margin(np.ascontiguousarray(result.P1[i])) for i in idx])
    merged = np.empty(idx.size)
    groups: list[list[int]] = []
    for n, i in enumerate(idx):
        Pm, groups = merged_matrix(result.P1[i], result.psi[i], result.psi_f[i])
        merged[n] = ek.pe_margin(np.ascontiguousarray(Pm)) if Pm.size else 0.0
    return PETest(
        t=result.t[idx],
        margin=margin,
        margin_merged=merged,
        sigma1=float(sigma1),
        verdict=margin > sigma1,
        verdict_merged=merged > sigma1,
        groups=groups,
    )


def excitation_study(
    scenario: Scenario,
    amplitudes: tuple[float, ...] = (0.05, 0.1, 0.4),
    omegas: tuple[float, ...] = (0.5 * np.pi, 2 * np.pi, 6 * np.pi),
    t_final: float = 6.0,
    average_over: float = 2.0,
    engine: str = "fast",
) -> list[dict[str, object]]:
    """Which sinusoidal references x_d = A sin(omega t) excite which parameters.

    Each (A, omega) is a closed-loop run of ``scenario`` (its law, gains, basis) for
    ``t_final`` seconds. Over the last ``average_over`` seconds the function averages,
    per parameter, the *share* and *excitation* of :func:`parameter_excitation` on P1
    with identical columns merged, and lambda_min of that merged P1 (Lemma 2).

    Returns
    -------
    list of dict
        One row per run: ``amplitude``, ``omega``, ``peak_speed`` (A omega),
        ``lambda_min``, ``share`` and ``excitation`` (dicts keyed by parameter name;
        a merged group is keyed ``'a+b'``), ``e1_rms``; a run that diverges gets NaNs and
        its message under ``diverged``.
    """
    from servolab.errors import SimulationDiverged
    from servolab.simulation import simulate

    rows = []
    for A in amplitudes:
        for w in omegas:
            sc = scenario.replace(
                ref_amplitude=float(A),
                ref_omega=float(w),
                t_final=float(t_final),
                jump_time=np.inf,
                jump=(),
            )
            try:
                res = simulate(sc, engine=engine)
            except SimulationDiverged as exc:
                rows.append(
                    {
                        "amplitude": float(A),
                        "omega": float(w),
                        "peak_speed": float(A * w),
                        "lambda_min": np.nan,
                        "share": {},
                        "excitation": {},
                        "e1_rms": np.nan,
                        "diverged": str(exc),
                    }
                )
                continue
            sel = np.flatnonzero(res.t >= t_final - average_over)
            shares, excs, lams = [], [], []
            for i in sel[:: max(1, sel.size // 50)]:
                Pm, groups = merged_matrix(res.P1[i], res.psi[i], res.psi_f[i])
                sh, ex = parameter_excitation(Pm)
                shares.append(sh)
                excs.append(ex)
                lams.append(ek.pe_margin(np.ascontiguousarray(Pm)))
            names = ["+".join(res.param_names[j] for j in g) for g in groups]
            rows.append(
                {
                    "amplitude": float(A),
                    "omega": float(w),
                    "peak_speed": float(A * w),
                    "lambda_min": float(np.mean(lams)),
                    "share": dict(zip(names, np.mean(shares, axis=0).tolist(), strict=True)),
                    "excitation": dict(zip(names, np.mean(excs, axis=0).tolist(), strict=True)),
                    "e1_rms": res.e1_rms(1.0),
                }
            )
    return rows
