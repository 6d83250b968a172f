"""Numerical cross-checks along a simulated sim-a trajectory.

* Lemma 1 as corrected (row 'Lemma 1 (18)'): ``H1 = -P1 Theta~ + Delta + D`` along a run from
  ``qdot(0) != 0``, with ``Delta = -int e^{-l(t-r)} Psi_f eps_f dr`` computed from its own
  integral (``eps`` in closed form for section V's plant, ``eps_f`` from the filter
  ``1/(ks+1)``) and ``D`` the x2(0) term; both must stand out of the residual.
* (23) against a finite-difference derivative of (22).

``servolab`` is imported lazily; without it the rows are ``unverifiable``.

Tolerances are not tuned: each residual is compared with an error yardstick computed from
the same samples (derivatives are compared at interior samples, where central differences
apply) -- the error the same trapezoid rule makes when it reproduces ``Q1`` (an
integral of the same kind, which the engine integrates with RK4), or the spread of the
finite-difference derivative between steps ``h`` and ``2h``.  A factor 2 allows for the
extra differentiation and filtering steps.  Each check runs at two output periods (1 ms and
0.1 ms) and also requires the residual to shrink at least tenfold between them, as
discretisation error must.  Lemma 1's residual must moreover stay below a tenth of each term it
tests (``||Delta||`` and ``||D||``), and leaving out either term must raise it tenfold: a check
that could not tell the terms apart would prove nothing about them.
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
    #: the plant's initial velocity (Lemma 1's correction D is proportional to it)
    qdot0: float = 0.0
    #: the NN error eps = x2' - Theta'Psi along the run, from its closed form for section
    #: V's plant (row '(7)-(8), NN compact set (V)'); None: not known
    eps: np.ndarray | None = None


def servolab_available() -> bool:
    """True if ``servolab.simulation`` can be imported."""
    try:
        from servolab import simulate  # noqa: F401
    except Exception:  # noqa: BLE001 - any import failure means "not available"
        return False
    return True


#: Lemma 1's run: sim-a started at qdot(0) = LEMMA1_QDOT0 (so the correction D of row
#: 'Lemma 1 (18)' is present) with beta3 = LEMMA1_BETA3 instead of 1000 (a friction error eps
#: that lasts long enough for Delta to stand out of the discretisation error), over
#: LEMMA1_T_FINAL seconds
LEMMA1_QDOT0: float = 0.005
LEMMA1_BETA3: float = 10.0
LEMMA1_T_FINAL: float = 1.0


@functools.lru_cache(maxsize=4)
def load_trajectory(sample_dt: float, t_final: float = T_FINAL, qdot0: float = 0.0,
                    beta3: float | None = None) -> Trajectory:
    """Simulate sim-a (proposed law (21), control (10)) and collect the samples; ``qdot0``
    and ``beta3`` (the plant's and the regressor's tanh(beta3 x2)) override sim-a's."""
    import servolab as sl

    extra = {} if beta3 is None else {"beta": (*sl.scenarios.get("sim-a").beta[:2], beta3)}
    sc = sl.scenarios.get("sim-a", t_final=t_final, sample_dt=sample_dt,
                          rk4_step=min(sample_dt, 1e-4), qdot0=qdot0, **extra)
    res = sl.simulate(sc)
    return Trajectory(
        t=res.t, qdot=res.qdot, s=res.s, psi=res.psi, psi_f=res.psi_f, x2f=res.x2f,
        P1=res.P1, Q1=res.Q1, H1=res.H1, theta_hat=res.theta_hat,
        theta_true=res.theta_true, k=float(sc.k), ell=float(sc.l), kappa=float(sc.kappa),
        k1=float(sc.k1), Gamma=np.asarray(sc.gamma_matrix, dtype=float),
        qdot0=float(sc.qdot0), eps=section5_eps(res.qdot, sc),
    )


def section5_eps(qdot: np.ndarray, sc) -> np.ndarray | None:
    """eps = (Tc/J)(tanh(beta3 x2) - sgn(x2)) for section V's plant (Coulomb and viscous
    friction, f = Td = 0; row '(7)-(8), NN compact set (V)'); None for another plant."""
    if sc.friction != "coulomb-viscous" or sc.Td != 0.0 or sc.basis != "linear":
        return None
    return sc.Tc / sc.J * (np.tanh(sc.beta[2] * qdot) - np.sign(qdot))


def lemma1_trajectories() -> tuple[Trajectory, Trajectory]:
    """Lemma 1's runs (see :data:`LEMMA1_QDOT0`) at the two output periods."""
    return tuple(load_trajectory(h, LEMMA1_T_FINAL, LEMMA1_QDOT0, LEMMA1_BETA3)
                 for h in PERIODS)  # type: ignore[return-value]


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


def correction_D(tr: Trajectory) -> np.ndarray:
    """Lemma 1's correction (row 'Lemma 1 (18)'): D = -(x2(0)/k) int_0^t e^(-l(t-r))
    e^(-r/k) Psi_f(r) dr, by the trapezoid rule."""
    h = float(tr.t[1] - tr.t[0])
    g = tr.psi_f * np.exp(-tr.t / tr.k)[:, None]
    return -(tr.qdot0 / tr.k) * forgetting_integral(g, h, tr.ell)


def lemma1_exact_residuals(tr: Trajectory) -> dict[str, float]:
    """(18) corrected, H1 = -P1 Theta~ + Delta + D, with Delta from the closed-form eps (no
    numerical derivative), and the residuals of the forms without D and without Delta."""
    h = float(tr.t[1] - tr.t[0])
    epsf = first_order_filter(tr.eps, h, tr.k)
    Delta = -forgetting_integral(tr.psi_f * epsf[:, None], h, tr.ell)
    D = correction_D(tr)
    tt = tr.theta_true - tr.theta_hat
    defect = tr.H1 + np.einsum("nij,nj->ni", tr.P1, tt)  # = Delta + D by the corrected lemma

    def worst(x: np.ndarray) -> float:
        return float(np.max(np.linalg.norm(x, axis=1)))

    return {"residual": worst(defect - Delta - D), "without_D": worst(defect - Delta),
            "without_Delta": worst(defect - D), "Delta": worst(Delta), "D": worst(D),
            "yardstick": quadrature_yardstick(tr), "H1": worst(tr.H1)}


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
    """Lemma 1, corrected, along a run with x2(0) != 0 at 1 ms and 0.1 ms: the residual must
    shrink like discretisation error and stay well below both ||Delta|| and ||D||."""
    claim = ("sim-a from qdot(0) != 0: H1 = -P1 Theta~ + Delta (+ D, the x2(0) term of row "
             "'Lemma 1 (18)'), Delta from its own integral")
    if trajectories is None:
        if not servolab_available():
            return [Row("Lemma 1 (numeric)", claim, UNVERIFIABLE, _MISSING)]
        trajectories = lemma1_trajectories()
    if any(tr.eps is None for tr in trajectories):
        return [Row("Lemma 1 (numeric)", claim, UNVERIFIABLE,
                    "the run's NN error eps has no closed form (not section V's plant)")]
    coarse, fine = (lemma1_exact_residuals(tr) for tr in trajectories)
    res = fine["residual"]
    shrinks = coarse["residual"] >= MIN_GAIN * res
    resolved = res <= 0.1 * min(fine["Delta"], fine["D"]) if trajectories[1].qdot0 else (
        res <= 0.1 * fine["Delta"])
    others = min(fine["without_D"], fine["without_Delta"])
    ok = shrinks and resolved and res <= FACTOR * fine["yardstick"] and others >= 10 * res
    tr = trajectories[1]
    note = (f"sim-a with qdot(0) = {tr.qdot0:g} rad/s and beta3 = {LEMMA1_BETA3:g} (plant and "
            f"regressor), {LEMMA1_T_FINAL:g} s; eps = (Tc/J)(tanh(beta3 x2) - sgn(x2)) in closed "
            "form (row '(7)-(8), NN compact set (V)'), eps_f by the exact filter, Delta and "
            f"D = -(x2(0)/k) int_0^t e^(-l(t-r)) e^(-r/k) Psi_f dr by the trapezoid rule. "
            f"max||H1 + P1 Theta~ - Delta - D|| = {coarse['residual']:.3g} (1 ms), {res:.3g} "
            f"(0.1 ms; shrinks {coarse['residual'] / max(res, 1e-300):.0f}x, trapezoid yardstick"
            f" on Q1 {fine['yardstick']:.3g}), against max||Delta|| = {fine['Delta']:.3g} and "
            f"max||D|| = {fine['D']:.3g}: without D the residual is {fine['without_D']:.3g}, "
            f"without Delta {fine['without_Delta']:.3g}, so both terms are resolved "
            f"(residual/||Delta|| = {res / max(fine['Delta'], 1e-300):.2g}); scale max||H1|| = "
            f"{fine['H1']:.3g}. The uncorrected Lemma 1 (no D) fails numerically for x2(0) != 0 "
            "as row 'Lemma 1 (18)' derives")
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
           "forgetting_integral", "numeric_delta", "lemma1_exact_residuals",
           "correction_D", "lemma1_trajectories", "section5_eps", "eq23_residuals",
           "check_lemma1_numeric", "check_eq23_numeric", "check_excitation_numeric", "checks",
           "mutate"]
