"""Numerical cross-checks along a simulated sim-a trajectory.

* Lemma 1: ``H1 = -P1 Theta~ + Delta`` with ``Delta = -int e^{-l(t-r)} Psi_f eps_f dr``
  computed from its own integral, ``eps = q'' - Theta' Psi`` from a numerical derivative of
  the simulated velocity and ``eps_f`` from the filter ``1/(ks+1)``.
* (23) against a finite-difference derivative of (22).

``servolab`` is imported lazily; without it the rows are ``unverifiable``.

Tolerances are not tuned: each residual is compared with an error yardstick computed from
the same samples (derivatives are compared at interior samples, where central differences
apply) -- the error the same trapezoid rule makes when it reproduces ``Q1`` (an
integral of the same kind, which the engine integrates with RK4), or the spread of the
finite-difference derivative between steps ``h`` and ``2h``.  A factor 2 allows for the
extra differentiation and filtering steps.  Each check runs at two output periods (1 ms and
0.1 ms) and also requires the residual to shrink at least tenfold between them, as
discretisation error must.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np

from .core import FALSIFIED, UNVERIFIABLE, VERIFIED, Row

#: output periods [s] of the two runs and the run length [s]
PERIODS: tuple[float, float] = (1e-3, 1e-4)
T_FINAL: float = 2.5
#: allowed ratio residual / yardstick, and the minimum improvement between the two periods
FACTOR: float = 2.0
MIN_GAIN: float = 10.0


@dataclass(frozen=True)
class Trajectory:
    """The samples and scenario constants the cross-checks need (overridable in tests)."""

    t: np.ndarray
    qdot: np.ndarray
    s: np.ndarray
    psi: np.ndarray
    psi_f: np.ndarray
    x2f: np.ndarray
    P1: np.ndarray
    Q1: np.ndarray
    H1: np.ndarray
    theta_hat: np.ndarray
    theta_true: np.ndarray
    k: float
    ell: float
    kappa: float
    k1: float
    Gamma: np.ndarray


def servolab_available() -> bool:
    """True if ``servolab.simulate`` can be imported."""
    try:
        from servolab import simulate  # noqa: F401
    except Exception:  # noqa: BLE001 - any import failure means "not available"
        return False
    return True


@functools.lru_cache(maxsize=4)
def load_trajectory(sample_dt: float, t_final: float = T_FINAL) -> Trajectory:
    """Simulate sim-a (proposed law (21), control (10)) and collect the samples."""
    import servolab as sl

    sc = sl.scenarios.get("sim-a", t_final=t_final, sample_dt=sample_dt,
                          rk4_step=min(sample_dt, 1e-4))
    res = sl.simulate(sc)
    return Trajectory(
        t=res.t, qdot=res.qdot, s=res.s, psi=res.psi, psi_f=res.psi_f, x2f=res.x2f,
        P1=res.P1, Q1=res.Q1, H1=res.H1, theta_hat=res.theta_hat,
        theta_true=res.theta_true, k=float(sc.k), ell=float(sc.l), kappa=float(sc.kappa),
        k1=float(sc.k1), Gamma=np.asarray(sc.gamma_matrix, dtype=float),
    )


# ---------------------------------------------------------------------------------------
# discrete versions of the paper's filters and integrals
# ---------------------------------------------------------------------------------------


def first_order_filter(x: np.ndarray, h: float, k: float) -> np.ndarray:
    """``k y' + y = x``, ``y(0) = 0``, exact for ``x`` linear between samples."""
    from scipy.signal import lfilter

    a = np.exp(-h / k)
    b0 = 1 - (k / h) * (1 - a)
    b1 = (k / h) * (1 - a) - a
    zi = np.array([-b0 * x[0]])
    y, _ = lfilter([b0, b1], [1.0, -a], x, zi=zi)
    return y


def forgetting_integral(g: np.ndarray, h: float, ell: float) -> np.ndarray:
    """``int_0^t e^{-l(t-r)} g(r) dr`` by the trapezoid rule, ``g`` of shape (n, p)."""
    from scipy.signal import lfilter

    e = np.exp(-ell * h)
    out, _ = lfilter([h / 2, h / 2 * e], [1.0, -e], g, axis=0,
                     zi=-(h / 2) * g[:1])
    return out


def numeric_delta(tr: Trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``eps`` (numerical derivative), ``eps_f`` and ``Delta`` from its own integral."""
    h = float(tr.t[1] - tr.t[0])
    eps = np.gradient(tr.qdot, tr.t, edge_order=2) - np.sum(tr.theta_true * tr.psi, axis=1)
    epsf = first_order_filter(eps, h, tr.k)
    Delta = -forgetting_integral(tr.psi_f * epsf[:, None], h, tr.ell)
    return eps, epsf, Delta


def quadrature_yardstick(tr: Trajectory) -> float:
    """Largest error of the trapezoid rule reproducing ``Q1`` (14) from the samples."""
    h = float(tr.t[1] - tr.t[0])
    Q = forgetting_integral(tr.psi_f * ((tr.qdot - tr.x2f) / tr.k)[:, None], h, tr.ell)
    return float(np.max(np.linalg.norm(Q - tr.Q1, axis=1)))


def lemma1_residuals(tr: Trajectory) -> dict[str, float]:
    """Residuals of (18) along ``tr``."""
    _, _, Delta = numeric_delta(tr)
    tt = tr.theta_true - tr.theta_hat
    P1tt = np.einsum("nij,nj->ni", tr.P1, tt)
    h = float(tr.t[1] - tr.t[0])
    epsf17 = (tr.qdot - tr.x2f) / tr.k - np.sum(tr.theta_true * tr.psi_f, axis=1)
    Delta17 = -forgetting_integral(tr.psi_f * epsf17[:, None], h, tr.ell)
    return {
        "residual": float(np.max(np.linalg.norm(tr.H1 - (-P1tt + Delta), axis=1))),
        "residual17": float(np.max(np.linalg.norm(tr.H1 - (-P1tt + Delta17), axis=1))),
        "yardstick": quadrature_yardstick(tr),
        "H1": float(np.max(np.linalg.norm(tr.H1, axis=1))),
        "P1tt": float(np.max(np.linalg.norm(P1tt, axis=1))),
        "Delta": float(np.max(np.linalg.norm(Delta, axis=1))),
        "Delta17": float(np.max(np.linalg.norm(Delta17, axis=1))),
    }


def eq23_residuals(tr: Trajectory) -> dict[str, float]:
    """(23) lines 1 and 2 against ``dV/dt`` of (22) by central differences."""
    eps, _, Delta = numeric_delta(tr)
    tt = tr.theta_true - tr.theta_hat
    Gi = np.linalg.inv(tr.Gamma)
    V = tr.s**2 / 2 + 0.5 * np.einsum("ni,ij,nj->n", tt, Gi, tt)
    Vfd = np.gradient(V, tr.t, edge_order=2)
    Vfd2 = np.gradient(V[::2], tr.t[::2], edge_order=2)
    s, psi = tr.s, tr.psi
    line1 = (s * (-tr.k1 * s + np.sum(tt * psi, axis=1) + eps)
             + np.sum(tt * (-s[:, None] * psi + tr.kappa * tr.H1), axis=1))
    line2 = (-tr.k1 * s**2 + s * eps - tr.kappa * np.einsum("ni,nij,nj->n", tt, tr.P1, tt)
             + tr.kappa * np.sum(tt * Delta, axis=1))
    # interior samples only: at the two ends np.gradient switches to one-sided formulas,
    # whose error the central-difference yardstick does not measure
    inner = slice(1, -1)
    return {
        "line1": float(np.max(np.abs(Vfd - line1)[inner])),
        "line2": float(np.max(np.abs(Vfd - line2)[inner])),
        "yardstick": float(np.max(np.abs(Vfd[::2] - Vfd2)[inner])),
        "Vdot": float(np.max(np.abs(Vfd))),
        "line1_ends": float(max(abs(Vfd - line1)[0], abs(Vfd - line1)[-1])),
    }


# ---------------------------------------------------------------------------------------
# rows
# ---------------------------------------------------------------------------------------

_MISSING = "servolab not available"


def _verdict(coarse: float, fine: float, yard_c: float, yard_f: float) -> bool:
    return (coarse <= FACTOR * yard_c and fine <= FACTOR * yard_f
            and coarse >= MIN_GAIN * fine)


def check_lemma1_numeric(trajectories: tuple[Trajectory, Trajectory] | None = None) -> list[Row]:
    """Lemma 1 along sim-a at 1 ms and 0.1 ms."""
    claim = "sim-a: H1 = -P1 Theta~ + Delta, Delta from its own integral (numerical eps)"
    if trajectories is None:
        if not servolab_available():
            return [Row("Lemma 1 (numeric)", claim, UNVERIFIABLE, _MISSING)]
        trajectories = tuple(load_trajectory(h) for h in PERIODS)  # type: ignore[assignment]
    coarse, fine = (lemma1_residuals(tr) for tr in trajectories)
    ok = _verdict(coarse["residual"], fine["residual"], coarse["yardstick"], fine["yardstick"])
    note = (f"max||H1 - (-P1 Theta~ + Delta)|| = {coarse['residual']:.3g} (1 ms), "
            f"{fine['residual']:.3g} (0.1 ms); trapezoid yardstick on Q1 {coarse['yardstick']:.3g},"
            f" {fine['yardstick']:.3g}; scale max||H1|| = {fine['H1']:.3g}, max||P1 Theta~|| = "
            f"{fine['P1tt']:.3g}. The residual is discretisation error (it shrinks "
            f"{coarse['residual'] / max(fine['residual'], 1e-300):.0f}x for a 10x finer grid) and "
            f"is the error of the reconstructed Delta itself: in sim-a the true Delta is tiny, "
            f"max||Delta|| = {fine['Delta17']:.2g} via eps_f = (x2 - x2f)/k - Theta'Psi_f of (17) "
            f"(residual then {fine['residual17']:.2g}), while differentiating q' gives an eps with "
            f"O(h^2) errors in the fast start-up transient; so Lemma 1 is confirmed to ~"
            f"{fine['residual'] / fine['H1']:.1g} of ||H1|| but Delta is not resolved by this "
            "route")
    return [Row("Lemma 1 (numeric)", claim, VERIFIED if ok else FALSIFIED, note)]


def check_eq23_numeric(trajectories: tuple[Trajectory, Trajectory] | None = None) -> list[Row]:
    """(23) against the finite-difference derivative of (22) at 1 ms and 0.1 ms."""
    claim = "sim-a: dV/dt of (22) by finite differences = (23) lines 1 and 2"
    if trajectories is None:
        if not servolab_available():
            return [Row("(23) (numeric)", claim, UNVERIFIABLE, _MISSING)]
        trajectories = tuple(load_trajectory(h) for h in PERIODS)  # type: ignore[assignment]
    coarse, fine = (eq23_residuals(tr) for tr in trajectories)
    ok1 = _verdict(coarse["line1"], fine["line1"], coarse["yardstick"], fine["yardstick"])
    ok2 = _verdict(coarse["line2"], fine["line2"], coarse["yardstick"], fine["yardstick"])
    note = (f"max|V'_fd - line1| = {coarse['line1']:.3g} (1 ms), {fine['line1']:.3g} (0.1 ms); "
            f"line 2: {coarse['line2']:.3g}, {fine['line2']:.3g}; finite-difference yardstick "
            f"max|D_h V - D_2h V| = {coarse['yardstick']:.3g}, {fine['yardstick']:.3g}; "
            f"max|V'| = {fine['Vdot']:.3g}; interior samples (the two end samples use one-sided "
            f"differences: residual there {coarse['line1_ends']:.3g}, {fine['line1_ends']:.3g});"
            " the largest interior residuals sit in the fast start-up transient")
    return [Row("(23) (numeric)", claim, VERIFIED if ok1 and ok2 else FALSIFIED, note)]


def check_excitation_numeric(trajectory: Trajectory | None = None) -> list[Row]:
    """Along sim-a: is ``lambda_min(P1)`` bounded away from zero, as Theorems 1-2 assume?"""
    claim = "sim-a: lambda_min(P1(t)) > sigma1 > 0 (PE, Lemma 2) along the run"
    if trajectory is None:
        if not servolab_available():
            return [Row("V (numeric PE)", claim, UNVERIFIABLE, _MISSING)]
        trajectory = load_trajectory(PERIODS[0])
    P1 = trajectory.P1
    lam = np.array([np.linalg.eigvalsh((P + P.T) / 2) for P in P1])
    scale = float(np.max(lam[:, -1]))
    lmin = float(np.max(lam[:, 0]))
    v = np.zeros(P1.shape[1])
    v[0], v[4 % P1.shape[1]] = 1.0, -1.0
    null = float(np.max(np.linalg.norm(P1 @ v, axis=1)))
    ok = lmin > 1e-9 * scale
    return [Row("V (numeric PE)", claim, VERIFIED if ok else FALSIFIED,
                f"max over t of lambda_min(P1) = {lmin:.3g} while max lambda_max(P1) = "
                f"{scale:.3g}; max ||P1 (e1 - e5)|| = {null:.2g}: the direction found "
                "symbolically (row 'V (sim-a regressor)') is a null direction of the simulated P1 "
                "at every sample, so the run never meets the PE hypothesis")]


def checks() -> list[Row]:
    """The numerical cross-checks (or ``unverifiable`` rows without servolab)."""
    return check_lemma1_numeric() + check_eq23_numeric() + check_excitation_numeric()


def mutate(tr: Trajectory, **changes: object) -> Trajectory:
    """Return ``tr`` with some fields replaced (for mutation tests)."""
    return replace(tr, **changes)


__all__ = ["Trajectory", "servolab_available", "load_trajectory", "first_order_filter",
           "forgetting_integral", "numeric_delta", "lemma1_residuals", "eq23_residuals",
           "check_lemma1_numeric", "check_eq23_numeric", "check_excitation_numeric", "checks",
           "mutate"]
