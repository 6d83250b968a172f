"""The finite-time loop (30)/(31) as printed: sgn(s) and ||H1||, integrated sliding-mode aware.

``tests/support/reference_sim.py`` integrates (30) with servolab's sat(s/w), w = 0.01, and (31) with
sqrt(||H1||^2 + delta^2): smooth, but it cannot show a finite reaching time. This module
integrates the same loop (the same plant, regressor, filters and law, from
``reference_sim``; nothing of servolab) with the discontinuity kept:

* off the surface s = 0 the switching term of (30) is sgn(s), constant on a segment; the
  segment ends at the event s = 0 (SciPy's DOP853 with event location);
* at s = 0 the loop is affine in the switching value sigma (u is, and u enters (3) and Psi;
  the law sees it only through Psi s = 0), so Filippov's solution on the surface is the
  equivalent control: sigma_eq with ds/dt = 0, i.e. u_eq = u0 - (k2/theta^) sigma_eq
  (:func:`sigma_eq`). The loop slides, integrated with sigma = sigma_eq and s not reset,
  while |sigma_eq| <= 1 (the sliding condition: |u_eq - u0| <= k2/theta^, the switching
  gain); it leaves the surface, to the side sgn(sigma_eq), at the event |sigma_eq| = 1. A
  crossing with |sigma_eq| > 1 is transversal (s passes through, sigma flips);
* velocity reversals end segments as in ``reference_sim`` (the Coulomb sign of a segment);
  on the surface x2 is kinematic (x2' = x_d'' - Lambda e2), so only sigma_eq jumps there;
* the law's ||H1|| -> 0: H1(0) = P1(0) theta^ - Q1(0) = 0 with P1(0) = 0; since
  ||P1' H1||/||H1|| <= ||P1||, the term's limit at t = 0 is 0, which ``law_rate`` takes.
  For t > 0 the run records min ||H1|| (:attr:`SlidingRun.min_norm_h1`) and raises
  :class:`NotIntegrated` if it falls below :data:`H1_FLOOR` (a second sliding mode on
  H1 = 0, which this module does not integrate; it does not occur in sim-a's first seconds).

The projection bound theta^ = theta_min and measurement noise are not handled (both raise
:class:`NotIntegrated`); sim-a's finite-time run stays far from theta_min.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import tests.support.reference_sim as rs

#: ||H1||/||P1|| below this (t > 0) ends the run: the law (31) starts sliding on H1 = 0
#: (in sim-a at about 0.37 s: ||H1||/||P1|| falls from 1.6e-3 at 0.3625 s to 8.5e-5 at 0.375 s,
#: where DOP853 chatters about H1 = 0 at about 5e6 evaluations a second)
H1_FLOOR = 1e-3
#: sigma's values: +1, -1 off the surface, SLIDING on it (sigma = sigma_eq)
SLIDING = 0.0


class NotIntegrated(RuntimeError):
    """The run reached a case this reference does not integrate (named in the message)."""


def sdot_with(t: float, x: np.ndarray, prm: np.ndarray, switch: float) -> float:
    """ds/dt = Lambda e2 + x2' - x_d'' of the loop with the switching term ``switch``."""
    th, x2 = x[rs.TH0 : rs.N_STATE], x[rs.IV]
    u, _ = rs.control_with(prm, t, x[rs.IQ], x2, th, switch)
    _, e2, xd2 = rs.control_error(prm, t, x[rs.IQ], x2)
    return prm[rs.LAMBDA] * e2 + rs.acceleration_of(prm, x2, u) - xd2


def sigma_eq(t: float, x: np.ndarray, prm: np.ndarray) -> float:
    """Filippov's equivalent switching value on s = 0: ds/dt is affine in sigma, zero here."""
    a = sdot_with(t, x, prm, 0.0)
    return a / (a - sdot_with(t, x, prm, 1.0))


def sliding_rate(t: float, x: np.ndarray, prm: np.ndarray) -> np.ndarray:
    """The loop on the surface s = 0: (30) with sigma_eq in place of sgn(s)."""
    return rs.rate_with(t, x, prm, sigma_eq(t, x, prm))


def norm_h1(x: np.ndarray) -> np.ndarray:
    """||H1||/||P1|| (Frobenius) at the states ``x`` (n, N_STATE): H1 of (15) on P1's scale."""
    P1 = x[:, rs.IP1].reshape(-1, rs.P, rs.P)
    h = np.einsum("nij,nj->ni", P1, x[:, rs.ITH]) - x[:, rs.IQ1]
    return np.linalg.norm(h, axis=1) / np.linalg.norm(P1, axis=(1, 2))


@dataclass
class SlidingRun:
    """The states at the requested times, and what the integration met on the way.

    ``intervals`` lists ``(start, end)`` of each stay on the surface; ``t_reach`` is the
    first start (inf if the surface is never reached), ``t_touch`` the first time s = 0
    (a crossing or the reaching); ``u`` is (30) with sgn(s), or u_eq on the surface;
    ``max_s_sliding`` is the largest |s| sampled on the surface (the integration's drift: s
    is never reset), ``sigma_on_surface`` the range of sigma_eq sampled there and
    ``min_norm_h1`` the smallest ||H1||/||P1|| sampled for t > 0."""

    t: np.ndarray
    x: np.ndarray
    s: np.ndarray
    u: np.ndarray
    t_touch: float
    t_reach: float
    intervals: list[tuple[float, float]]
    crossings: int
    reversals: int
    max_s_sliding: float
    sigma_on_surface: tuple[float, float]
    min_norm_h1: float

    @property
    def theta_hat(self) -> np.ndarray:
        return self.x[:, rs.ITH]

    @property
    def q(self) -> np.ndarray:
        return self.x[:, rs.IQ]


def _leave(prm, side: float):
    """The event sigma_eq = side (+-1): the sliding condition fails on that side."""
    return lambda tt, xx: sigma_eq(tt, xx, prm) - side


def simulate(
    c: rs.Case,
    t_eval: np.ndarray,
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> SlidingRun:
    """Integrate the finite-time run ``c`` of (30)/(31) as printed over [0, c.t_final].

    Parameters
    ----------
    c : reference_sim.Case
        A run without noise or jump (sim-a's numbers, ``law="finite-time"``).
    t_eval : array
        Increasing sample times in [0, c.t_final].
    rtol, atol : float
        DOP853's tolerances.
    """
    if c.law != "finite-time":
        raise ValueError(f"law={c.law!r}; this reference integrates law='finite-time'")
    if c.noise_amplitude or c.jump_time < c.t_final:
        raise NotIntegrated("noise or a parameter jump: not integrated by this reference")
    c = replace(c, ft_delta=0.0)  # ||H1|| as printed
    t_eval = np.asarray(t_eval, dtype=float)
    x = np.zeros(rs.N_STATE)
    x[rs.IQ], x[rs.IV], x[rs.ITH] = c.q0, c.qdot0, c.theta0
    mode = rs.Mode(c.plant, sign=math.copysign(1.0, c.qdot0 or 1.0), noise=0.0, clamped=False)
    if c.qdot0 == 0:  # at rest: the table starts the way the net torque pushes it
        s0 = rs.control_error(rs.numbers(c, mode), 0.0, c.q0, 0.0)[0]
        a0 = rs.rate_with(0.0, x, rs.numbers(c, replace(mode, sign=0.0)), np.sign(s0))[rs.IV]
        mode.sign = math.copysign(1.0, a0)
    sigma = float(np.sign(rs.control_error(rs.numbers(c, mode), 0.0, c.q0, c.qdot0)[0]))
    out = np.full((t_eval.size, rs.N_STATE), np.nan)
    intervals: list[list[float]] = []
    crossings = reversals = 0
    max_s, sig_lo, sig_hi, min_h1 = 0.0, math.inf, -math.inf, math.inf
    t, t_touch = 0.0, math.inf
    sigmas = np.full(t_eval.size, np.nan)  # the switching value at each sample
    while t < c.t_final:
        prm = rs.numbers(c, mode)
        events = [rs.terminal(lambda tt, xx: xx[rs.IV], -mode.sign)]
        kinds = ["reversal"]
        if sigma == SLIDING:
            fun = lambda tt, xx, prm=prm: sliding_rate(tt, xx, prm)  # noqa: E731
            for side in (1.0, -1.0):
                events.append(rs.terminal(_leave(prm, side), side))
                kinds.append(("leave", side))
        else:
            fun = lambda tt, xx, prm=prm, sg=sigma: rs.rate_with(tt, xx, prm, sg)  # noqa: E731
            events.append(rs.terminal(rs.s_level(prm, 0.0), -sigma))
            kinds.append("surface")
        events.append(rs.terminal(lambda tt, xx: xx[rs.ITH][5] - c.theta_min, -1.0))
        kinds.append("bound")
        sol, t_stop, x, fired = rs.to_first_event(fun, (t, c.t_final), x, events, rtol, atol)
        sel = (t_eval >= t) & (t_eval <= t_stop)
        if np.any(sel):
            out[sel] = sol.sol(t_eval[sel]).T
            sigmas[sel] = sigma
        # what the segment met: sampled on its steps and at 64 points in between
        grid = np.unique(np.concatenate([sol.t[sol.t <= t_stop], np.linspace(t, t_stop, 64)]))
        states = sol.sol(grid).T
        if np.any(grid > 0):
            min_h1 = min(min_h1, float(np.min(norm_h1(states[grid > 0]))))
        if min_h1 < H1_FLOOR:
            raise NotIntegrated(f"||H1||/||P1|| = {min_h1:.3g} < {H1_FLOOR}: sliding on H1 = 0")
        if sigma == SLIDING:
            s_of = rs.s_level(prm, 0.0)
            s_grid = [s_of(ti, xi) for ti, xi in zip(grid, states, strict=True)]
            max_s = max(max_s, float(np.max(np.abs(s_grid))))
            sg = [sigma_eq(ti, xi, prm) for ti, xi in zip(grid, states, strict=True)]
            sig_lo, sig_hi = min(sig_lo, min(sg)), max(sig_hi, max(sg))
            intervals[-1][1] = t_stop
        t = t_stop
        if fired is None:
            break
        kind = kinds[fired]
        if kind == "bound":
            raise NotIntegrated(f"theta^ reaches theta_min at t = {t:.6f} (the projection)")
        if kind == "reversal":
            x[rs.IV] = 0.0
            mode.sign = -mode.sign
            reversals += 1
            if sigma != SLIDING:
                a = rs.rate_with(t, x, rs.numbers(c, mode), sigma)[rs.IV]
                if a * mode.sign <= 0:
                    raise NotIntegrated(f"the table would stick at t = {t:.6f}")
                continue
        elif isinstance(kind, tuple):  # sigma_eq reached +-1: leave to that side
            sigma = kind[1]
            continue
        # on the surface (reached, or a reversal while sliding): slide if sigma_eq allows
        t_touch = min(t_touch, t)
        se = sigma_eq(t, x, rs.numbers(c, mode))
        if abs(se) < 1.0:
            if sigma != SLIDING:
                intervals.append([t, t])
            sigma = SLIDING
        elif sigma == SLIDING:
            sigma = math.copysign(1.0, se)
        else:  # transversal crossing
            sigma, crossings = -sigma, crossings + 1
    prm = rs.numbers(c, mode)  # (30) reads no plant constant, sigma_eq the Coulomb sign:
    s, u = np.empty(t_eval.size), np.empty(t_eval.size)
    for i, (ti, xi) in enumerate(zip(t_eval, out, strict=True)):
        sgn = sigmas[i]
        if sgn == SLIDING:
            m = replace(mode, sign=math.copysign(1.0, xi[rs.IV]))
            sgn = sigma_eq(ti, xi, rs.numbers(c, m))
        u[i], s[i] = rs.control_with(prm, ti, xi[rs.IQ], xi[rs.IV], xi[rs.ITH], sgn)
    return SlidingRun(
        t=t_eval,
        x=out,
        s=s,
        u=u,
        t_touch=t_touch,
        t_reach=intervals[0][0] if intervals else math.inf,
        intervals=[(a, b) for a, b in intervals],
        crossings=crossings,
        reversals=reversals,
        max_s_sliding=max_s,
        sigma_on_surface=(sig_lo, sig_hi),
        min_norm_h1=min_h1,
    )
