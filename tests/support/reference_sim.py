"""An independent reference integration of sim-a and sim-b, written from the paper alone.

Nothing here imports ``servolab``: the plant (1)-(3) with Coulomb-viscous friction
``Tc sgn(x2) + B x2``, the regressor (12), the filters (13), ``P1``, ``Q1`` (14), ``H1``
(15), the laws (21), (25), (31) and the controls (10), (30) are written again below, and
only the scenario numbers are typed in (section V of the paper; the choices servolab makes
where the paper leaves one are restated as numbers, see :data:`SIM_A`).

The closed loop is integrated with SciPy's DOP853 at a tight tolerance, *piecewise*: every
place where the right-hand side is not smooth ends a segment and the integration restarts
there, so that each segment integrates a smooth (analytic) vector field:

* each velocity reversal ``x2 = 0`` (an event): the sign of the Coulomb term is a constant
  of the segment, exact up to the event time; a reversal where the table would stick
  (Filippov sliding on ``x2 = 0``) raises :class:`Sticking` (it does not occur in sim-a/-b);
* ``|s| = w`` for the saturation ``sat(s/w)`` of (30) (finite-time law);
* ``theta_hat = theta_min`` and the release of the projection (the estimate slides on its
  bound while the law pushes it down);
* sim-b: every hold boundary of the 1 ms measurement noise and the parameter jump at 3 s.

Conventions matched (read off servolab's scenario, re-implemented here): the noise is
``default_rng(seed).uniform(-a, a, n)`` held on ``[i dt, (i+1) dt)`` and added to the
measured position only (the velocity is measured exactly); the jump applies from ``t = 3``
on; ``||H1||`` in (31) is ``sqrt(||H1||^2 + delta^2)``; (30) uses ``sat(s/0.01)``.

``tests/support/sliding_reference.py`` reuses these functions for (30)/(31) as printed (sgn(s) and
||H1||, with Filippov's equivalent control on s = 0): :func:`rate_with` and
:func:`control_with` take the switching term's value as an argument for that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

#: number of parameters, Theta = [K2/J, Tl/J, a1/J, a2/J, a3/J, K1/J]
P = 6
# state layout of the reference (its own): q, x2, x2f, Psi_f, P1 (row major), Q1, Theta_hat
IQ, IV, IXF = 0, 1, 2
PF0, P10, Q10, TH0 = 3, 3 + P, 3 + P + P * P, 3 + 2 * P + P * P  # first index of each
N_STATE = 3 + 3 * P + P * P
IPF, IP1, IQ1, ITH = slice(PF0, P10), slice(P10, Q10), slice(Q10, TH0), slice(TH0, N_STATE)
LAWS = ("proposed", "gradient", "finite-time")


@dataclass(frozen=True)
class Plant:
    """Physical constants of (1)-(3) with Coulomb-viscous friction (SI units)."""

    J: float
    KE: float
    KT: float
    Ra: float
    Tl: float
    Tc: float
    B: float

    @property
    def theta(self) -> np.ndarray:
        """Theta = [K2/J, Tl/J, 0, Tc/J, B/J, K1/J], K1 = KT/Ra, K2 = KT KE/Ra."""
        k1, k2 = self.KT / self.Ra, self.KT * self.KE / self.Ra
        return np.array([k2, self.Tl, 0.0, self.Tc, self.B, k1]) / self.J


@dataclass(frozen=True)
class Case:
    """One run: sim-a's numbers by default (section V-A)."""

    law: str = "proposed"
    t_final: float = 15.0
    plant: Plant = Plant(J=0.1, KE=0.2, KT=5.0, Ra=5.0, Tl=0.1, Tc=0.07, B=0.08)
    # sim-b: the plant after the jump, the jump time, the noise
    plant_after: Plant | None = None
    jump_time: float = math.inf
    noise_amplitude: float = 0.0
    noise_dt: float = 1e-3
    seed: int = 0
    # reference x_d = A sin(w t)
    ref_amplitude: float = 0.1
    ref_omega: float = 2 * math.pi
    # controller and estimator
    Lambda: float = 50.0
    k1: float = 50.0
    k2: float = 1.0
    switch_width: float = 0.01
    beta: tuple[float, float, float] = (100.0, 1.0, 1000.0)
    k: float = 0.001
    ell: float = 1.0
    kappa: float = 10.0
    gamma: tuple[float, ...] = (25.0, 5.0, 5.0, 5.0, 10.0, 5.0)
    theta0: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 5.0)
    ft_delta: float = 0.05
    theta_min: float = 0.1
    q0: float = 0.1
    qdot0: float = 0.0


#: sim-a (section V-A)
SIM_A = Case()
#: sim-b (section V-B): Theta jumps to [2, 1.5, 0, 0.5, 0.8, 8] at 3 s, read as J 0.1 ->
#: 0.125, KE 0.2 -> 0.25, Tl 0.1 -> 0.1875, Tc 0.07 -> 0.0625, B 0.08 -> 0.1; noise 0.01
SIM_B = Case(
    plant_after=Plant(J=0.125, KE=0.25, KT=5.0, Ra=5.0, Tl=0.1875, Tc=0.0625, B=0.1),
    jump_time=3.0,
    noise_amplitude=0.01,
)


class Sticking(RuntimeError):
    """The table would stick at a velocity reversal (not implemented by the reference)."""


# ---------------------------------------------------------------------------------------
# the paper's equations
# ---------------------------------------------------------------------------------------
# Compiled with numba (a compiler, not servolab code): DOP853 at rtol 1e-11 evaluates the
# right-hand side about 35 000 times a simulated second, and as plain Python that was most of
# the test suite's reference time. The functions take the run's numbers as one float array
# (``prm``, laid out below by :func:`numbers`), since numba takes no dataclasses.

#: indices into ``prm``
(LAW, AMP, OMEGA, LAMBDA, K1C, K2C, WIDTH, B1, B2, B3, KF, ELL, KAPPA, DELTA, THMIN,
 J, K1, K2, TL, TC, BV, SIGN, NOISE, CLAMPED) = range(24)  # fmt: skip
G0 = 24  # gamma: prm[G0:G0 + P]
N_NUMBERS = G0 + P
LAW_CODES = {"proposed": 0.0, "gradient": 1.0, "finite-time": 2.0}


@dataclass
class Mode:
    """What is constant over one segment."""

    plant: Plant
    sign: float  # sgn(x2) of the Coulomb term
    noise: float  # held measurement noise
    clamped: bool  # theta_hat[5] held at theta_min by the projection


def numbers(c: Case, m: Mode) -> np.ndarray:
    """The run ``c`` in the segment mode ``m`` as the float array ``prm``."""
    pl = m.plant
    prm = np.empty(N_NUMBERS)
    prm[LAW], prm[AMP], prm[OMEGA] = LAW_CODES[c.law], c.ref_amplitude, c.ref_omega
    prm[LAMBDA], prm[K1C], prm[K2C], prm[WIDTH] = c.Lambda, c.k1, c.k2, c.switch_width
    prm[B1], prm[B2], prm[B3] = c.beta
    prm[KF], prm[ELL], prm[KAPPA], prm[DELTA], prm[THMIN] = (
        c.k, c.ell, c.kappa, c.ft_delta, c.theta_min,
    )  # fmt: skip
    prm[J], prm[K1], prm[K2] = pl.J, pl.KT / pl.Ra, pl.KT * pl.KE / pl.Ra
    prm[TL], prm[TC], prm[BV] = pl.Tl, pl.Tc, pl.B
    prm[SIGN], prm[NOISE], prm[CLAMPED] = m.sign, m.noise, float(m.clamped)
    prm[G0:] = c.gamma
    return prm


@njit(cache=True)
def desired(prm, t):
    """x_d = A sin(w t), x_d', x_d''."""
    a, w = prm[AMP], prm[OMEGA]
    return a * math.sin(w * t), a * w * math.cos(w * t), -a * w * w * math.sin(w * t)


@njit(cache=True)
def regressor(prm, x2, u):
    """Psi (12) of section V: [-x2, -1, -(tanh b1x2 - tanh b2x2), -tanh b3x2, -x2, u]."""
    psi = np.empty(P)
    psi[0], psi[1] = -x2, -1.0
    psi[2] = -(math.tanh(prm[B1] * x2) - math.tanh(prm[B2] * x2))
    psi[3], psi[4], psi[5] = -math.tanh(prm[B3] * x2), -x2, u
    return psi


@njit(cache=True)
def control_error(prm, t, q_meas, x2):
    """(5): e1 = x1 - x_d, e2 = x2 - x_d', s = Lambda e1 + e2; returns (s, e2, x_d'')."""
    xd, xd1, xd2 = desired(prm, t)
    e1, e2 = q_meas - xd, x2 - xd1
    return prm[LAMBDA] * e1 + e2, e2, xd2


@njit(cache=True)
def switching(prm, s):
    """The switching term of (30) as servolab regularises it: sat(s/w), w = ``prm[WIDTH]``."""
    return min(1.0, max(-1.0, s / prm[WIDTH]))


@njit(cache=True)
def control_with(prm, t, q_meas, x2, th, switch):
    """(10), or (30) with ``switch`` in place of sgn(s) (the finite-time law): (u, s).

    ``switch`` is the value of the switching term: sat(s/w) here, sgn(s) or Filippov's
    equivalent value on s = 0 in ``tests/support/sliding_reference.py``."""
    s, e2, xd2 = control_error(prm, t, q_meas, x2)
    phi = regressor(prm, x2, 0.0)
    known = 0.0  # W1^ phi1 - W2^ phi2
    for i in range(P - 1):
        known += th[i] * phi[i]
    bracket = -prm[K1C] * s - known - prm[LAMBDA] * e2 + xd2
    if prm[LAW] == 2.0:
        bracket -= prm[K2C] * switch
    return bracket / th[P - 1], s


@njit(cache=True)
def control(prm, t, q_meas, x2, th):
    """(10) (or (30) for the finite-time law, with sat(s/w)): returns (u, s)."""
    s = control_error(prm, t, q_meas, x2)[0]
    return control_with(prm, t, q_meas, x2, th, switching(prm, s))


@njit(cache=True)
def law_rate(prm, psi, s, P1, Q1, th):
    """(25) gradient, (21) proposed, (31) finite-time (before the projection)."""
    g = prm[G0 : G0 + P]
    if prm[LAW] == 1.0:
        return g * psi * s
    H1 = P1 @ th - Q1  # (15)
    if prm[LAW] == 0.0:
        return g * (psi * s - prm[KAPPA] * H1)
    norm = math.sqrt(H1 @ H1 + prm[DELTA] ** 2)  # ||H1|| as printed when prm[DELTA] = 0
    if norm == 0.0:  # H1 = 0 with delta = 0: only at t = 0, where P1 = 0 too, and
        return g * psi * s  # ||P1' H1||/||H1|| <= ||P1|| -> 0: the term's limit is 0
    return g * (psi * s - prm[KAPPA] * (P1.T @ H1) / norm)


@njit(cache=True)
def acceleration_of(prm, x2, u):
    """x2' of (3) with the Coulomb term's sign ``prm[SIGN]`` of the segment."""
    friction = prm[TC] * prm[SIGN] + prm[BV] * x2
    return (prm[K1] * u - prm[K2] * x2 - prm[TL] - friction) / prm[J]


@njit(cache=True)
def rate_of(t, x, prm):
    """The closed loop: (10)/(30) with sat(s/w), (3), (13), (14), the law, the projection."""
    s = control_error(prm, t, x[IQ] + prm[NOISE], x[IV])[0]
    return rate_with(t, x, prm, switching(prm, s))


@njit(cache=True)
def rate_with(t, x, prm, switch):
    """:func:`rate_of` with the switching term of (30) set to ``switch``."""
    x2, x2f = x[IV], x[IXF]
    psif = x[PF0:P10]
    P1 = np.ascontiguousarray(x[P10:Q10]).reshape(P, P)
    Q1, th = x[Q10:TH0], x[TH0:N_STATE]
    u, s = control_with(prm, t, x[IQ] + prm[NOISE], x2, th, switch)
    psi = regressor(prm, x2, u)
    dx = np.empty(N_STATE)
    dx[IQ] = x2
    dx[IV] = acceleration_of(prm, x2, u)
    yf = (x2 - x2f) / prm[KF]
    dx[IXF] = yf
    # entry by entry: numba compiles a slice assignment of an array with a shape check
    # whose error message alone took a third of this function's compile
    for i in range(P):
        dx[PF0 + i] = (psi[i] - psif[i]) / prm[KF]
        for j in range(P):
            dx[P10 + P * i + j] = psif[i] * psif[j] - prm[ELL] * P1[i, j]
        dx[Q10 + i] = psif[i] * yf - prm[ELL] * Q1[i]
    dth = law_rate(prm, psi, s, P1, Q1, th)
    if prm[CLAMPED] != 0.0:
        dth[P - 1] = 0.0
    for i in range(P):
        dx[TH0 + i] = dth[i]
    return dx


def rate(t: float, x: np.ndarray, c: Case, m: Mode) -> np.ndarray:
    """:func:`rate_of` for the run ``c`` in the mode ``m``."""
    return rate_of(t, x, numbers(c, m))


def acceleration(x: np.ndarray, c: Case, m: Mode, t: float, sign: float) -> float:
    """x2' at ``x`` with the Coulomb term's sign set to ``sign``."""
    return rate(t, x, c, replace(m, sign=sign))[IV]


def held(noise: np.ndarray, c: Case, t: float) -> float:
    """The noise value held at ``t``: sample i on [i dt, (i+1) dt) (0 without noise)."""
    if not noise.size:
        return 0.0
    return float(noise[min(int(math.floor(t / c.noise_dt + 1e-9)), noise.size - 1)])


def noise_sequence(c: Case) -> np.ndarray:
    """Uniform noise of amplitude a, one value per hold interval, from default_rng(seed)."""
    if c.noise_amplitude == 0.0:
        return np.zeros(0)
    n = int(math.ceil(c.t_final / c.noise_dt)) + 1
    return np.random.default_rng(c.seed).uniform(-c.noise_amplitude, c.noise_amplitude, n)


# ---------------------------------------------------------------------------------------
# piecewise integration
# ---------------------------------------------------------------------------------------


@dataclass
class RefResult:
    """States (n, N_STATE) at the requested times, with u and s, and integration counts."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    s: np.ndarray
    reversals: int
    segments: int
    nfev: int

    @property
    def q(self) -> np.ndarray:
        return self.x[:, IQ]

    @property
    def qdot(self) -> np.ndarray:
        return self.x[:, IV]

    @property
    def theta_hat(self) -> np.ndarray:
        return self.x[:, ITH]

    @property
    def P1(self) -> np.ndarray:
        return self.x[:, IP1].reshape(-1, P, P)

    @property
    def Q1(self) -> np.ndarray:
        return self.x[:, IQ1]


def _breaks(c: Case) -> np.ndarray:
    """Times where held inputs change: noise holds, the jump, the end."""
    pts = [0.0, c.t_final]
    if c.noise_amplitude > 0:
        n = int(round(c.t_final / c.noise_dt))
        pts += [i * c.noise_dt for i in range(1, n)]
    if 0.0 < c.jump_time < c.t_final:
        pts.append(c.jump_time)
    return np.unique(np.array(pts))


def terminal(fun, direction: float):
    """``fun`` as a terminal event of ``solve_ivp`` crossing zero in ``direction``."""
    fun.terminal = True
    fun.direction = direction
    return fun


def s_level(prm: np.ndarray, level: float):
    """Event ``s - level`` (the kinks of sat(s/w) in (30); ``level`` 0: the surface s = 0)."""
    return lambda tt, xx: control_error(prm, tt, xx[IQ] + prm[NOISE], xx[IV])[0] - level


@njit(cache=True)
def release_rate(tt, xx, prm):
    """The law's rate of theta_hat[5] before the projection (its release event)."""
    th, x2 = xx[TH0:N_STATE], xx[IV]
    u, s = control(prm, tt, xx[IQ] + prm[NOISE], x2, th)
    P1 = np.ascontiguousarray(xx[P10:Q10]).reshape(P, P)
    return law_rate(prm, regressor(prm, x2, u), s, P1, xx[Q10:TH0], th)[P - 1]


def _events(
    c: Case, m: Mode, prm: np.ndarray, t: float, x: np.ndarray, s_dir: dict
) -> tuple[list, list]:
    """Terminal events of a segment and what each one means."""
    events = [terminal(lambda tt, xx: xx[IV], -m.sign)]
    kinds: list = ["reversal"]
    if c.law == "finite-time":
        for sgn in (1.0, -1.0):
            g = s_level(prm, sgn * c.switch_width)
            # from above the level the first crossing is downwards, and vice versa
            events.append(terminal(g, s_dir[sgn] or (-1.0 if g(t, x) > 0 else 1.0)))
            kinds.append(("s", sgn))
    if m.clamped:
        events.append(terminal(lambda tt, xx: release_rate(tt, xx, prm), 1.0))
        kinds.append("release")
    else:
        events.append(terminal(lambda tt, xx: xx[ITH][5] - c.theta_min, -1.0))
        kinds.append("bound")
    return events, kinds


def to_first_event(fun, span, x, events, rtol, atol):
    """One DOP853 segment from ``x`` at ``span[0]`` to ``span[1]`` or to the first of
    ``events``: ``(solution with dense output, the time it stops, the state there, the
    index of the event that stopped it or None)``."""
    sol = solve_ivp(
        fun, span, x, method="DOP853", rtol=rtol, atol=atol, events=events, dense_output=True
    )
    if sol.status < 0:
        raise RuntimeError(f"DOP853 failed at t = {sol.t[-1]}: {sol.message}")
    t_stop, fired = span[1], None
    for i, te in enumerate(sol.t_events):
        if te.size and te[0] <= t_stop:
            t_stop, fired = float(te[0]), i
    x_stop = sol.sol(t_stop) if fired is not None else sol.y[:, -1].copy()
    return sol, t_stop, x_stop, fired


def simulate(c: Case, t_eval: np.ndarray, rtol: float = 1e-12, atol: float = 1e-12) -> RefResult:
    """Integrate ``c`` piecewise with DOP853; return the states at ``t_eval``.

    Parameters
    ----------
    c : Case
        The run (``SIM_A`` or ``SIM_B`` with a law and a horizon).
    t_eval : array
        Increasing times in [0, c.t_final].
    rtol, atol : float
        Tolerances of DOP853.
    """
    if c.law not in LAWS:
        raise ValueError(f"law={c.law!r}; the reference has {LAWS}")
    t_eval = np.asarray(t_eval, dtype=float)
    noise = noise_sequence(c)
    x = np.zeros(N_STATE)
    x[IQ], x[IV], x[ITH] = c.q0, c.qdot0, c.theta0
    mode = Mode(plant=c.plant, sign=0.0, noise=held(noise, c, 0.0), clamped=False)
    if c.qdot0 != 0:
        mode.sign = math.copysign(1.0, c.qdot0)
    else:  # at rest: the table starts the way the net torque pushes it
        mode.sign = math.copysign(1.0, acceleration(x, c, mode, 0.0, 0.0))
        if acceleration(x, c, mode, 0.0, mode.sign) * mode.sign <= 0:
            raise Sticking("the table sticks at t = 0")
    out = np.full((t_eval.size, N_STATE), np.nan)
    reversals = segments = nfev = 0
    t = 0.0
    for t_end in _breaks(c)[1:]:
        if t >= c.jump_time and c.plant_after is not None:
            mode.plant = c.plant_after
        mode.noise = held(noise, c, t)
        s_dir = {1.0: 0.0, -1.0: 0.0}  # a new held value: the s-events start from values
        while t < t_end:
            segments += 1
            m = replace(mode)
            prm = numbers(c, m)
            events, kinds = _events(c, m, prm, t, x, s_dir)
            sol, t_stop, x, fired = to_first_event(
                lambda tt, xx, prm=prm: rate_of(tt, xx, prm), (t, t_end), x, events, rtol, atol
            )
            nfev += sol.nfev
            sel = (t_eval >= t) & (t_eval <= t_stop)
            if np.any(sel):
                out[sel] = sol.sol(t_eval[sel]).T
            t = t_stop
            if fired is None:
                break
            kind = kinds[fired]
            if kind == "reversal":
                x[IV] = 0.0
                new = -mode.sign
                if acceleration(x, c, mode, t, new) * new <= 0:
                    raise Sticking(f"the table would stick at t = {t:.6f}")
                mode.sign = new
                reversals += 1
            elif kind == "bound":
                x[ITH.start + 5] = c.theta_min
                mode.clamped = True
            elif kind == "release":
                mode.clamped = False
            else:  # s crossed +-w in the direction of s': its next crossing is the other way
                _, e2, xd2 = control_error(numbers(c, mode), t, x[IQ] + mode.noise, x[IV])
                ds = c.Lambda * e2 + rate(t, x, c, mode)[IV] - xd2
                s_dir[kind[1]] = -math.copysign(1.0, ds)
        t = t_end
    u, s = np.empty(t_eval.size), np.empty(t_eval.size)
    prm = numbers(c, mode)  # (10) and (30) read no plant constant
    for i, (ti, xi) in enumerate(zip(t_eval, out, strict=True)):
        u[i], s[i] = control(prm, ti, xi[IQ] + held(noise, c, ti), xi[IV], xi[ITH])
    return RefResult(t=t_eval, x=out, u=u, s=s, reversals=reversals, segments=segments, nfev=nfev)
