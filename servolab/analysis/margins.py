"""Frozen-estimate loop analysis: the loop broken at the plant input, its margins.

With the estimates converged (Theta_hat = Theta, frozen) the control (10) is a static
nonlinear state feedback u = c(q, q', x_d, x_d', x_d''). Linearised along the
reference at a speed v0 (e1 = e2 = 0 there), the loop broken at the plant input is

    L(s) = -K(s) [P_q(s); P_v(s) F(s)],

P the plant (3) linearised at (q, q') = (x_d, v0) from ``blocks.plant``, K the
controller linearised from ``blocks.controller`` (the PID has its integrator), and F
an optional first-order lag 1/(k s + 1) on the measured speed. With Theta_hat = Theta,
(10) cancels the plant's friction slope a = (K2 + dTf/dq')/J exactly, so for (10):

    L(s) = [k1 Lambda + (k1 + Lambda - a) s] / (s (s + a)),  1 + L = 0 <=> (s + k1)(s + Lambda) = 0.

Sampling at T with a zero-order hold discretises P with ``ct.c2d(P, T, 'zoh')``; the
controller acts on the sampled q and q' (the PID's integral by the rectangle rule) and
``delay_samples`` whole samples of computation delay multiply by z^-d. Margins are
python-control's ``ct.stability_margins`` (``ct.margin``), Nyquist counts from
``ct.nyquist_response``.
"""

from __future__ import annotations

import math
import warnings

import control as ct
import numpy as np

from servolab import blocks
from servolab.data.scenario import Scenario


def _frozen(sc: Scenario) -> Scenario:
    return sc.replace(noise_amplitude=0.0, jump_time=math.inf, jump=())


def default_speed(sc: Scenario) -> float:
    """The reference's peak speed A omega [rad/s] (the frozen loop's default v0)."""
    return float(abs(sc.ref_amplitude * sc.ref_omega))


def loop_components(
    scenario: Scenario, qdot0: float | None = None, theta_hat: np.ndarray | None = None
) -> tuple[ct.StateSpace, ct.StateSpace]:
    """The linearised plant (u -> q, q') and the frozen controller ((q, q') -> u).

    Parameters
    ----------
    scenario : Scenario
        Plant, controller and gains. Noise and the parameter jump are ignored.
    qdot0 : float, optional
        Speed of the operating point [rad/s] (default: :func:`default_speed`). The
        plant's sgn(q') friction (``friction_width = 0``) has no slope away from 0; at
        ``qdot0 = 0`` a ``friction_width > 0`` is needed for a meaningful linearisation.
    theta_hat : array_like, optional
        The frozen estimate (default: the true Theta).
    """
    sc = _frozen(scenario)
    v0 = default_speed(sc) if qdot0 is None else float(qdot0)
    th = sc.true_theta() if theta_hat is None else np.asarray(theta_hat, dtype=float)
    q0 = sc.ref_offset
    ctrl = blocks.controller(sc)
    uc = np.concatenate([[q0, v0, q0, v0, 0.0], th])
    # the PID's integral state at 0: L does not depend on it (the controller is linear in
    # it), only u0 does, and the plant's linearisation does not depend on u0 either
    xc = np.zeros(ctrl.nstates)
    u0 = float(ctrl.output(0.0, xc, uc)[0])
    plant = blocks.plant(sc, friction_width=sc.friction_width, measured=False)  # sc's friction
    P = ct.linearize(plant, np.array([q0, v0]), np.array([u0]))
    K = ct.linearize(ctrl, xc, uc)[0, :2]
    return P, K


def loop_transfer(
    scenario: Scenario,
    qdot0: float | None = None,
    theta_hat: np.ndarray | None = None,
    velocity_filter: float = 0.0,
    sample_period: float = 0.0,
    delay_samples: int = 0,
) -> ct.TransferFunction:
    """L, the loop broken at the plant input (negative-feedback convention of ``ct.margin``).

    Parameters
    ----------
    scenario, qdot0, theta_hat
        As in :func:`loop_components`.
    velocity_filter : float
        k > 0 puts 1/(k s + 1) on the measured speed (continuous loop only); 0: none.
    sample_period : float
        T > 0: plant sampled with a zero-order hold, discrete controller (static gains;
        the PID integral by the rectangle rule T / (z - 1)).
    delay_samples : int
        Whole samples of delay of the command (discrete loop).

    Returns
    -------
    control.TransferFunction
        SISO L(s) or L(z) (``dt = sample_period``), named ``loop_transfer[<scenario>]``:
        input ``u``, the voltage [V] injected at the plant input where the loop is
        broken, output ``u_return`` [V], the negated voltage the controller returns
        (``ct.margin``'s negative-feedback convention: the loop closes as
        ``ct.feedback(L, 1)``).
    """
    L = _loop_transfer(scenario, qdot0, theta_hat, velocity_filter, sample_period, delay_samples)
    return ct.tf(L.num, L.den, L.dt, name=f"loop_transfer[{scenario.name}]", inputs=["u"],
                 outputs=["u_return"])  # fmt: skip


def _loop_transfer(scenario, qdot0, theta_hat, velocity_filter, sample_period, delay_samples):
    P, K = loop_components(scenario, qdot0, theta_hat)
    if sample_period > 0:
        if velocity_filter:
            raise ValueError("velocity_filter applies to the continuous loop only")
        T = float(sample_period)
        Pd = ct.c2d(P, T, "zoh")
        Kd = _discretise_controller(K, T)
        G = Kd * Pd
        L = -ct.tf(G)
        if delay_samples:
            L = L * ct.tf([1.0], [1.0] + [0.0] * int(delay_samples), T)
        return ct.minreal(L, verbose=False)
    F = ct.tf([1.0], [velocity_filter, 1.0]) if velocity_filter > 0 else ct.tf([1.0], [1.0])
    Lq = ct.tf(K[0, 0]) * ct.tf(P[0, 0])
    Lv = ct.tf(K[0, 1]) * F * ct.tf(P[1, 0])
    return ct.minreal(-(Lq + Lv), verbose=False)


def _discretise_controller(K: ct.StateSpace, T: float) -> ct.StateSpace:
    """The frozen controller at period T: D kept, an integrator state by the rectangle rule."""
    if K.nstates == 0:
        return ct.ss([], [], [], K.D, T)
    # x' = A x + B y (A = 0 for the PID's integral)  ->  x[k+1] = x[k] + T (A x + B y)
    A = np.eye(K.nstates) + T * K.A
    return ct.ss(A, T * K.B, K.C, K.D, T)


def _frequency_grid(L: ct.TransferFunction) -> np.ndarray:
    if L.isdtime(strict=True):
        return np.linspace(1e-4, 1.0, 20000) * math.pi / L.dt
    return np.logspace(-3, 6, 20000)


def margins(L: ct.TransferFunction) -> dict[str, float]:
    """Gain and phase margins of ``L`` (``ct.stability_margins``), closed-loop stability.

    Returns ``gm`` (gain margin, inf when the phase never crosses -180 deg at a
    frequency > 0), ``gm_db``, ``pm`` [deg], ``w_gc`` (gain crossover) and ``w_pc``
    (phase crossover) [rad/s], ``sm`` (stability margin min |1 + L| over a dense grid),
    ``stable`` (poles of the closed loop 1/(1 + L)) and, for a continuous-time L, the
    Nyquist count: ``nyquist_count`` N (encirclements of -1, ``ct.nyquist_response``,
    which indents around the integrator's pole at 0), ``open_loop_P`` (open-loop poles
    with Re p > 0) and ``nyquist_Z`` = N + P, the closed-loop poles the criterion puts
    in the right half-plane (0 for a stable loop). For a discrete L these three are
    None: with the integrator's pole at z = 1, python-control's count depends on whether
    round-off puts that pole on or just inside the unit circle.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # 'poly' -> 'frd' fall-back notice
        gms, pms, _, wpcs, wgcs, _ = ct.stability_margins(L, returnall=True)
    dt = L.isdtime(strict=True)
    valid = [
        (g, w)
        for g, w in zip(np.atleast_1d(gms), np.atleast_1d(wpcs), strict=True)
        if w > 1e-6 and np.isfinite(g) and g > 0
    ]
    gm, wpc = min(valid) if valid else (math.inf, math.nan)
    pms, wgcs = np.atleast_1d(pms), np.atleast_1d(wgcs)
    k = int(np.argmin(np.abs(pms))) if pms.size else -1
    pm = float(pms[k]) if k >= 0 else math.inf
    wgc = float(wgcs[k]) if k >= 0 else math.nan
    w = _frequency_grid(L)
    Ljw = L(np.exp(1j * w * L.dt)) if dt else L(1j * w)
    sm = float(np.min(np.abs(1.0 + Ljw)))
    N = P = None
    if not dt:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            N = int(ct.nyquist_response(L, warn_encirclements=False, warn_nyquist=False).count)
        P = int(np.sum(np.real(ct.poles(L)) > 1e-12))
    cl = ct.poles(ct.feedback(L, 1))
    stable = bool(np.all(np.abs(cl) < 1.0)) if dt else bool(np.all(np.real(cl) < 0.0))
    return {
        "gm": float(gm),
        "gm_db": float(20 * np.log10(gm)) if gm > 0 else -math.inf,
        "pm": pm,
        "sm": sm,
        "w_gc": wgc,
        "w_pc": float(wpc),
        "stable": stable,
        "nyquist_count": N,
        "open_loop_P": P,
        "nyquist_Z": None if N is None else N + P,
    }


def margin_table(
    scenario: Scenario,
    qdot0: float | None = None,
    velocity_filters: tuple[float, ...] | None = None,
    sample_period: float = 0.01,
    delays: tuple[int, ...] = (0, 1),
) -> list[dict[str, object]]:
    """Margins of the frozen loop: continuous, with speed filters, sampled with ZOH.

    ``velocity_filters`` defaults to (scenario.k, 0.1): the paper's filter constant of
    this scenario and of section VI. Returns one row per case with a ``case`` label and
    the entries of :func:`margins`.
    """
    if velocity_filters is None:
        velocity_filters = tuple(dict.fromkeys((scenario.k, 0.1)))
    cases: list[tuple[str, dict]] = [("continuous", {})]
    cases += [(f"speed through 1/({k:g}s+1)", {"velocity_filter": k}) for k in velocity_filters]
    cases += [
        (
            f"ZOH T={sample_period:g} s, delay {d}",
            {"sample_period": sample_period, "delay_samples": d},
        )
        for d in delays
    ]
    rows = []
    for label, kw in cases:
        L = loop_transfer(scenario, qdot0, **kw)
        rows.append({"case": label, **margins(L)})
    return rows
