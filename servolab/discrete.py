"""The controller at a sampling period (the paper's rig runs it at 0.01 s), and the
sampled-data plant it drives.

Nothing here restates the paper's maths: one sample of the controller calls the
compositions of :mod:`servolab.kernels.loop` (control output (5)+(10)/(30)/PID, filter
bank (13)-(14), estimator (15)+law) and advances their states with the discretisations
below. What is new is the discretisation itself, written once in small kernels.

Discretisation of each filter (period ``T``, sample ``k``; inputs held over the sample)
    Every filter of the paper is linear in its own state, ``v' = -a v + b(t)``. Holding
    its forcing ``b`` over the sample gives the exact step (the *exponential Euler*, or
    zero-order-hold equivalent)::

        v[k+1] = v[k] + g(a, T) * v'[k],   g(a, T) = (1 - exp(-a T)) / a

    where ``v'[k]`` is the rate the continuous kernel returns at sample ``k``.

    * x2f and Psi_f of (13): a = 1/k. Exact for a speed and regressor held over the
      sample (which they are: both are computed once a sample), i.e. the ZOH
      equivalent of 1/(k s + 1), ``v[k+1] = e^(-T/k) v[k] + (1 - e^(-T/k)) x[k]``.
    * P1 and Q1 of (14): a = l. Exact if Psi_f and (x2 - x2f)/k were constant over the
      sample; first order in T otherwise. The step keeps P1 symmetric positive
      semi-definite (a positive combination of P1 and Psi_f Psi_f^T), so Lemma 2's test
      lambda_min(P1) stays meaningful.
    * Theta_hat of (21), (25), (27), (31): forward Euler with the rate of
      :func:`servolab.kernels.loop.estimator_rate`, then the projection of theta_hat
      onto theta >= theta_min (the discrete counterpart of the continuous projection).
    * The PID integral: forward Euler (rectangle rule).
    * The speed: Levant's differentiator, :mod:`servolab.kernels.differentiator`.

Timing of one sample ``k`` (what the rig does, see ``docs/protocol.md``): the position
q[k] is sampled at t_k; the command u[k] computed from it is applied from t_{k+1}
(``delay_samples = 1``), so over [t_k, t_{k+1}) the plant sees the *applied* command
u[k - d]. The regressor Psi that feeds the filters and the law holds that applied
command, since (12) relates x2' to the input the plant actually sees.

Controller state layout (``n_plant = 0`` in :func:`servolab.engine.state_layout`,
then the command delay line)::

    [x2f | Psi_f (p) | P1 (p*p) | Q1 (p) | Theta_hat (p) | e_int | u[k-1] ... u[k-d]]
"""

from __future__ import annotations

import math

import control as ct
import numpy as np

from servolab import engine
from servolab._jit import kernel
from servolab.kernels import controllers as ck
from servolab.kernels import differentiator as dk
from servolab.kernels import laws as lk
from servolab.kernels import loop as lp
from servolab.kernels import plant as pk
from servolab.kernels import reference as rk
from servolab.kernels import regressor as xk
from servolab.params import Scenario

#: Default sampling period of the controller [s] (section VI: 0.01 s).
DEFAULT_PERIOD = 0.01
#: Default order of Levant's differentiator (1: super-twisting; see ``docs/lab.md``).
DEFAULT_DIFF_ORDER = 1
#: Default bound L of |q''| for the first-order differentiator [rad/s^2] (``docs/lab.md``).
DEFAULT_DIFF_GAIN = 20.0
#: Speed sources of the sampled loop.
VELOCITY = {"levant": 0, "exact": 1, "difference": 2}
#: Columns of the per-sample signals written by :func:`controller_step`.
STEP_SIGNALS = ("q_ref", "e1", "e2", "s", "u", "u_applied")
#: Columns of the signal array of :func:`sampled_loop`.
LOOP_SIGNALS = ("q_ref", "q_meas", "qdot_hat", "s", "u", "u_applied")


# -- discretisation kernels -----------------------------------------------------------
@kernel
def exp_euler_gain(a: float, T: float) -> float:
    """Step gain g(a, T) = (1 - exp(-a T)) / a of the exact ZOH step of v' = -a v + b.

    With it ``v[k+1] = v[k] + g * v'[k]`` is exact for ``b`` held over the sample; for
    ``a -> 0`` it tends to ``T`` (forward Euler).
    """
    x = a * T
    if abs(x) < 1e-8:
        return T
    return -math.expm1(-x) / a


@kernel
def encoder_position(q: float, resolution: float) -> float:
    """The position an incremental encoder reports: round(q / resolution) * resolution.

    ``resolution = 0`` is an exact sensor. Rounding to the nearest count (the zero of
    the count sits in the middle of a count) makes the error zero-mean, within
    +-resolution/2.
    """
    if resolution <= 0.0:
        return q
    return math.floor(q / resolution + 0.5) * resolution


# -- one sample of the controller -----------------------------------------------------
@kernel
def controller_step(
    t,
    q,
    qdot,
    u_applied,
    x,
    T,
    ints,
    cpar,
    epar,
    beta,
    centers,
    widths,
    gamma,
    target,
    psi,
    H1,
    dpsif,
    dP1,
    dQ1,
    dth,
    sig,
):
    """One sample of the discrete controller: command u[k] and the state update, in place.

    Parameters
    ----------
    t, q, qdot : float
        Sample time [s], measured position [rad] and speed estimate [rad/s].
    u_applied : float
        The command the plant sees over this sample [V] (the rig's telemetry reports
        it). NaN: the controller's own delay line (its length is the scenario's
        ``delay_samples``; with no delay line, the command just computed).
    x : ndarray
        Controller state (module docstring), advanced from sample k to k+1.
    T : float
        Sampling period [s].
    ints, cpar, epar, beta, centers, widths, gamma, target : ndarray
        A scenario packed by :func:`servolab.engine.pack`.
    psi, H1, dpsif, dP1, dQ1, dth : ndarray
        Work arrays (p,), (p,), (p,), (p, p), (p,), (p,).
    sig : ndarray
        Receives ``STEP_SIGNALS`` of this sample.

    Returns
    -------
    float
        The command u[k] [V] (saturated at the scenario's ``u_limit``).
    """
    p = ints[engine.I_P]
    i_p1 = 1 + p
    i_q1 = i_p1 + p * p
    i_th = i_q1 + p
    i_ei = i_th + p
    n_delay = x.shape[0] - i_ei - 1
    xd, xd_dot, xd_ddot = rk.sine_reference(
        t, epar[engine.E_REF_A], epar[engine.E_REF_W], epar[engine.E_REF_OFF]
    )
    theta_hat = x[i_th:i_ei]
    e1, e2, s, u = lp.control_output(
        ints[engine.I_CTRL],
        q,
        qdot,
        xd,
        xd_dot,
        xd_ddot,
        theta_hat,
        x[i_ei],
        ints[engine.I_BASIS],
        beta,
        centers,
        widths,
        cpar,
        psi,
    )
    if math.isnan(u_applied):
        u_applied = x[i_ei + 1 + n_delay - 1] if n_delay > 0 else u
    # the regressor (12) at the input the plant sees over this sample
    xk.regressor(q, qdot, u_applied, ints[engine.I_BASIS], beta, centers, widths, psi)
    k, l = epar[engine.E_K], epar[engine.E_L]  # noqa: E741 - the paper's symbols
    P1 = x[i_p1:i_q1].reshape((p, p))
    Q1 = x[i_q1:i_th]
    psif = x[1:i_p1]
    dx2f = lp.filter_bank_rates(qdot, psi, x[0], psif, P1, Q1, k, l, dpsif, dP1, dQ1)
    lp.estimator_rate(
        ints[engine.I_LAW],
        gamma,
        psi,
        s,
        epar[engine.E_KAPPA],
        theta_hat,
        target,
        P1,
        Q1,
        psif,
        dx2f,
        epar[engine.E_DELTA],
        ints[engine.I_PROJECTION] != 0,
        epar[engine.E_THMIN],
        H1,
        dth,
    )
    # advance every state with its discretisation (module docstring)
    g_f = exp_euler_gain(1.0 / k, T)
    g_l = exp_euler_gain(l, T)
    x[0] += g_f * dx2f
    for i in range(p):
        psif[i] += g_f * dpsif[i]
        Q1[i] += g_l * dQ1[i]
        theta_hat[i] += T * dth[i]
        for j in range(p):
            P1[i, j] += g_l * dP1[i, j]
    if ints[engine.I_PROJECTION] != 0:
        lk.project_sample(theta_hat, p - 1, epar[engine.E_THMIN])
    if ints[engine.I_CTRL] == ck.PID:
        x[i_ei] += -T * e1
    for j in range(n_delay - 1, 0, -1):
        x[i_ei + 1 + j] = x[i_ei + j]
    if n_delay > 0:
        x[i_ei + 1] = u
    sig[0], sig[1], sig[2], sig[3], sig[4], sig[5] = xd, e1, e2, s, u, u_applied
    return u


# -- the sampled-data plant -----------------------------------------------------------
@kernel
def zoh_plant_step(x, u, T, n_sub, pp, fcode, fp, k1, k2, k3, k4, xs):
    """Advance the continuous plant (1)-(3) over one sample with ``u`` held, in place.

    Classical RK4 with ``n_sub`` equal sub-steps of :func:`servolab.kernels.plant.plant_rate`;
    ``k1..k4``, ``xs`` are work arrays of the plant's size.
    """
    n = x.shape[0]
    h = T / n_sub
    for _ in range(n_sub):
        pk.plant_rate(x, u, pp, fcode, fp, k1)
        for i in range(n):
            xs[i] = x[i] + 0.5 * h * k1[i]
        pk.plant_rate(xs, u, pp, fcode, fp, k2)
        for i in range(n):
            xs[i] = x[i] + 0.5 * h * k2[i]
        pk.plant_rate(xs, u, pp, fcode, fp, k3)
        for i in range(n):
            xs[i] = x[i] + h * k3[i]
        pk.plant_rate(xs, u, pp, fcode, fp, k4)
        for i in range(n):
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@kernel
def speed_estimate(mode, z, q_meas, q_prev, qdot_true, T, diff_gain, lam, implicit, rate):
    """The speed the controller sees at a sample (``VELOCITY``): Levant's differentiator
    (fed the sample), the true speed, or the backward difference."""
    if mode == 0:
        return dk.differentiator_update(z, q_meas, diff_gain, lam, T, implicit, rate)
    if mode == 1:
        return qdot_true
    return (q_meas - q_prev) / T


@kernel
def sampled_loop(
    xp0,
    xc0,
    n_samples,
    T,
    n_sub,
    delay,
    resolution,
    vel_mode,
    diff_gain,
    lam,
    implicit,
    bound,
    ints,
    cpar,
    epar,
    pp0,
    pp1,
    fp0,
    fp1,
    beta,
    centers,
    widths,
    gamma,
    target,
    noise,
):
    """Sampled-data closed loop: continuous plant, ZOH, encoder, delay, voltage limit.

    At each sample t_k: the encoder reads the plant (plus held noise), the speed source
    gives q_dot (``vel_mode``, see ``VELOCITY``), :func:`controller_step` computes
    u[k], the plant integrates over [t_k, t_{k+1}) with u[k - delay] held (limited to
    ``u_limit``) and the differentiator takes the sample.

    Returns
    -------
    tuple
        ``(XP, XC, S, PSI, status, k_bad)``: plant states at t_k (n, n_plant), controller
        states at t_k before the update (n, n_c), ``LOOP_SIGNALS`` (n, 6), regressors
        (n, p); ``status`` 0 (ok), 1 (non-finite), 2 (beyond ``bound``) at sample ``k_bad``.
    """
    p = ints[engine.I_P]
    n_plant = xp0.shape[0]
    nc = xc0.shape[0]
    XP = np.empty((n_samples, n_plant))
    XC = np.empty((n_samples, nc))
    S = np.empty((n_samples, 6))
    PSI = np.empty((n_samples, p))
    xp = xp0.copy()
    xc = xc0.copy()
    psi = np.empty(p)
    H1 = np.empty(p)
    dpsif = np.empty(p)
    dP1 = np.empty((p, p))
    dQ1 = np.empty(p)
    dth = np.empty(p)
    sig = np.empty(6)
    k1 = np.empty(n_plant)
    k2 = np.empty(n_plant)
    k3 = np.empty(n_plant)
    k4 = np.empty(n_plant)
    xs = np.empty(n_plant)
    z = np.empty(dk.N_STATES)
    rate = np.empty(dk.N_STATES)
    pipe = np.zeros(delay + 1)  # pipe[j] = u[k - j]
    q_prev = 0.0
    for step in range(n_samples):
        t = step * T
        q_meas = encoder_position(xp[0], resolution) + pk.held_sample(
            t, noise, epar[engine.E_NOISE_DT]
        )
        if step == 0:
            dk.levant_reset(z, q_meas)
            q_prev = q_meas
        qdot = speed_estimate(vel_mode, z, q_meas, q_prev, xp[1], T, diff_gain, lam, implicit, rate)
        XP[step] = xp
        XC[step] = xc
        u = controller_step(
            t,
            q_meas,
            qdot,
            math.nan,
            xc,
            T,
            ints,
            cpar,
            epar,
            beta,
            centers,
            widths,
            gamma,
            target,
            psi,
            H1,
            dpsif,
            dP1,
            dQ1,
            dth,
            sig,
        )
        for j in range(delay, 0, -1):
            pipe[j] = pipe[j - 1]
        pipe[0] = u
        u_plant = ck.saturate(pipe[delay], cpar[lp.C_ULIM])
        S[step, 0], S[step, 1], S[step, 2] = sig[0], q_meas, qdot
        S[step, 3], S[step, 4], S[step, 5] = sig[3], u, u_plant
        PSI[step] = psi
        jumped = t >= epar[engine.E_TJUMP]
        zoh_plant_step(
            xp,
            u_plant,
            T,
            n_sub,
            pp1 if jumped else pp0,
            ints[engine.I_FRICTION],
            fp1 if jumped else fp0,
            k1,
            k2,
            k3,
            k4,
            xs,
        )
        q_prev = q_meas
        for i in range(n_plant):
            if not math.isfinite(xp[i]):
                return XP[: step + 1], XC[: step + 1], S[: step + 1], PSI[: step + 1], 1, step
            if abs(xp[i]) > bound:
                return XP[: step + 1], XC[: step + 1], S[: step + 1], PSI[: step + 1], 2, step
        for i in range(nc):
            if not math.isfinite(xc[i]):
                return XP[: step + 1], XC[: step + 1], S[: step + 1], PSI[: step + 1], 1, step
    return XP, XC, S, PSI, 0, -1


# -- Python API -----------------------------------------------------------------------
def period_of(sc: Scenario, period: float | None = None) -> float:
    """The sampling period: ``period``, else ``sc.sample_period``, else 0.01 s."""
    T = period if period is not None else (sc.sample_period or DEFAULT_PERIOD)
    if not (math.isfinite(T) and T > 0):
        raise ValueError(f"sampling period {T!r} must be a finite number > 0")
    return float(T)


def controller_layout(sc: Scenario) -> dict[str, slice]:
    """Slices of the named groups of the discrete controller's state."""
    lay = engine.state_layout(0, sc.n_params)
    end = lay["e_int"].stop
    return lay | {"u_delay": slice(end, end + sc.delay_samples)}


def controller_state_names(sc: Scenario) -> list[str]:
    """Names of the entries of the discrete controller's state."""
    names = engine.state_names(0, sc.n_params)
    return names + [f"u_delay[{j + 1}]" for j in range(sc.delay_samples)]


def initial_controller_state(sc: Scenario) -> np.ndarray:
    """Controller state at sample 0: filters, P1, Q1 and the delay line at zero."""
    n = engine.state_layout(0, sc.n_params)["e_int"].stop + sc.delay_samples
    x = np.zeros(n)
    x[controller_layout(sc)["theta_hat"]] = sc.theta0
    return x


def diff_lambdas(order: int = DEFAULT_DIFF_ORDER) -> np.ndarray:
    """Levant's parameters of the differentiator of ``order`` (1 or 2) as an array."""
    try:
        return np.array(dk.LAMBDAS[order])
    except KeyError:
        raise ValueError(
            f"differentiator order {order!r}; choose one of {sorted(dk.LAMBDAS)}"
        ) from None


class Differentiator:
    """Levant's differentiator sampled at ``period``: speed from position samples.

    Parameters
    ----------
    period : float
        Sampling period [s].
    gain : float
        L, an upper bound of |q^(order+1)| (``DEFAULT_DIFF_GAIN`` [rad/s^2] for order 1).
    order : int
        1 (super-twisting, the default) or 2.
    implicit : bool
        Implicit Euler (order 1 only; the default) or Livne and Levant's explicit scheme.

    Examples
    --------
    >>> d = Differentiator(0.01)
    >>> speeds = [d.update(0.5 * 0.01 * k) for k in range(200)]   # a ramp of 0.5 rad/s
    >>> round(speeds[-1], 6)
    0.5
    """

    def __init__(
        self,
        period: float,
        gain: float = DEFAULT_DIFF_GAIN,
        order: int = DEFAULT_DIFF_ORDER,
        implicit: bool = True,
    ):
        if not (period > 0 and gain > 0):
            raise ValueError(f"period={period!r} and gain={gain!r} must be > 0")
        self.period = float(period)
        self.gain = float(gain)
        self.order = int(order)
        self.implicit = bool(implicit) and self.order == 1
        self._lam = diff_lambdas(order)
        self._z = np.zeros(dk.N_STATES)
        self._rate = np.empty(dk.N_STATES)
        self._started = False

    def reset(self) -> None:
        """Forget the past: the next sample restarts the differentiator at rest."""
        self._started = False

    def update(self, q: float) -> float:
        """Feed the sample q[k] [rad]; return the speed estimate at t_k [rad/s]."""
        if not self._started:
            dk.levant_reset(self._z, q)
            self._started = True
        return float(
            dk.differentiator_update(
                self._z, float(q), self.gain, self._lam, self.period, self.implicit, self._rate
            )
        )


class DiscreteController:
    """The scenario's estimator, law and controller as a step function at ``period``.

    One call of :meth:`step` per sample: it returns the command and advances the
    state. The maths is :func:`controller_step` (the shared kernels).

    Parameters
    ----------
    scenario : Scenario
        Gains, law, controller, Theta_hat(0), the command delay ``delay_samples``.
    period : float, optional
        Sampling period [s]; default ``scenario.sample_period`` or 0.01 s.

    Examples
    --------
    >>> import servolab as sl
    >>> ctl = DiscreteController(sl.scenarios.get("exp-1"))
    >>> u = ctl.step(0.0, q=0.0, qdot=0.0)
    >>> ctl.theta_hat.shape
    (5,)
    """

    def __init__(self, scenario: Scenario, period: float | None = None):
        self.scenario = scenario
        self.period = period_of(scenario, period)
        self._packed = engine.pack(scenario)
        p = scenario.n_params
        self._layout = controller_layout(scenario)
        self._work = (
            np.empty(p),
            np.empty(p),
            np.empty(p),
            np.empty((p, p)),
            np.empty(p),
            np.empty(p),
        )
        self.signals = np.zeros(len(STEP_SIGNALS))
        self.reset()

    def warm_up(self) -> None:
        """Compile (or load) the step kernel now, not in the first real-time sample."""
        x, sig = self.x.copy(), self.signals.copy()
        self.step(0.0, 0.0, 0.0)
        self.x, self.signals[:] = x, sig

    def reset(self) -> None:
        """Back to the initial state (Theta_hat(0), filters at zero)."""
        self.x = initial_controller_state(self.scenario)
        self.signals[:] = 0.0

    def step(self, t: float, q: float, qdot: float, u_applied: float | None = None) -> float:
        """Command u[k] [V] for the sample (t, q, qdot); advances the state to k+1.

        ``u_applied`` is the command the plant sees over this sample (the rig's telemetry
        reports it); None uses the controller's own delay line.
        """
        pk_ = self._packed
        ua = math.nan if u_applied is None else float(u_applied)
        return float(
            controller_step(
                float(t),
                float(q),
                float(qdot),
                ua,
                self.x,
                self.period,
                pk_.ints,
                pk_.cpar,
                pk_.epar,
                pk_.beta,
                pk_.centers,
                pk_.widths,
                pk_.gamma,
                pk_.target,
                *self._work,
                self.signals,
            )
        )

    def _get(self, name: str) -> np.ndarray:
        return self.x[self._layout[name]].copy()

    @property
    def theta_hat(self) -> np.ndarray:
        """Current Theta_hat (paper's order)."""
        return self._get("theta_hat")

    @property
    def P1(self) -> np.ndarray:
        """Current P1 (14), (p, p)."""
        p = self.scenario.n_params
        return self._get("P1").reshape(p, p)

    @property
    def Q1(self) -> np.ndarray:
        """Current Q1 (14)."""
        return self._get("Q1")

    @property
    def psi_f(self) -> np.ndarray:
        """Current Psi_f (13)."""
        return self._get("psi_f")

    @property
    def x2f(self) -> float:
        """Current x2f (13)."""
        return float(self.x[0])

    def last(self) -> dict[str, float]:
        """The signals of the last sample, ``STEP_SIGNALS`` as a dict."""
        return dict(zip(STEP_SIGNALS, map(float, self.signals), strict=True))


# -- python-control blocks ------------------------------------------------------------
def _ctrl_params(sc: Scenario, T: float) -> dict:
    pk_ = engine.pack(sc)
    return {
        "T": T,
        "ints": pk_.ints,
        "cpar": pk_.cpar,
        "epar": pk_.epar,
        "beta": pk_.beta,
        "centers": pk_.centers,
        "widths": pk_.widths,
        "gamma": pk_.gamma,
        "target": pk_.target,
        "p": sc.n_params,
    }


def _ctrl_eval(t, x, u, params):
    p = params["p"]
    xn = np.array(x, dtype=float)
    sig = np.empty(len(STEP_SIGNALS))
    work = (np.empty(p), np.empty(p), np.empty(p), np.empty((p, p)), np.empty(p), np.empty(p))
    cmd = controller_step(
        float(t),
        float(u[0]),
        float(u[1]),
        math.nan,
        xn,
        params["T"],
        params["ints"],
        params["cpar"],
        params["epar"],
        params["beta"],
        params["centers"],
        params["widths"],
        params["gamma"],
        params["target"],
        *work,
        sig,
    )
    return cmd, xn, sig


def _ctrl_update(t, x, u, params):
    return _ctrl_eval(t, x, u, params)[1]


def _ctrl_output(t, x, u, params):
    cmd, _, sig = _ctrl_eval(t, x, u, params)
    p = params["p"]
    i_th = 1 + p + p * p + p
    return np.concatenate([[cmd, sig[3], sig[0]], x[i_th : i_th + p]])


def controller_block(
    sc: Scenario, period: float | None = None, name: str = "controller"
) -> ct.NonlinearIOSystem:
    """The discrete controller as a python-control system with ``dt = period``.

    Inputs ``q`` (measured position [rad]) and ``qdot`` (speed estimate [rad/s]);
    outputs ``u`` [V], ``s``, ``q_ref`` and ``theta_hat[i]``; states as
    :func:`controller_state_names`. Its update and output call :func:`controller_step`.
    """
    T = period_of(sc, period)
    p = sc.n_params
    return ct.nlsys(
        _ctrl_update,
        _ctrl_output,
        inputs=["q", "qdot"],
        outputs=["u", "s", "q_ref"] + [f"theta_hat[{i}]" for i in range(p)],
        states=controller_state_names(sc),
        dt=T,
        name=name,
        params=_ctrl_params(sc, T),
    )


def _diff_eval(t, x, u, params):
    z = np.array(x, dtype=float)
    v = dk.differentiator_update(
        z, float(u[0]), params["L"], params["lam"], params["T"], params["implicit"], np.empty(3)
    )
    return z, v


def _diff_update(t, x, u, params):
    return _diff_eval(t, x, u, params)[0]


def _diff_output(t, x, u, params):
    return np.array([_diff_eval(t, x, u, params)[1]])


def differentiator_block(
    period: float = DEFAULT_PERIOD,
    gain: float = DEFAULT_DIFF_GAIN,
    order: int = DEFAULT_DIFF_ORDER,
    implicit: bool = True,
    name: str = "differentiator",
) -> ct.NonlinearIOSystem:
    """Levant's differentiator as a python-control system with ``dt = period``.

    Input ``q`` [rad]; output ``qdot`` [rad/s], the estimate at the sample time
    (:func:`servolab.kernels.differentiator.differentiator_update`; the implicit scheme
    has direct feedthrough); states ``z0, z1, z2``. Start them at ``[q(0), 0, 0]``.
    """
    return ct.nlsys(
        _diff_update,
        _diff_output,
        inputs=["q"],
        outputs=["qdot"],
        states=["z0", "z1", "z2"],
        dt=period,
        name=name,
        params={
            "L": float(gain),
            "lam": diff_lambdas(order),
            "T": float(period),
            "implicit": bool(implicit) and order == 1,
        },
    )


def _plant_params(sc: Scenario, T: float, substeps: int) -> dict:
    return {
        "T": T,
        "n_sub": int(substeps),
        "pp": sc.plant_array(),
        "pp_jump": sc.plant_array(after_jump=True),
        "fp": sc.friction_array(),
        "fp_jump": sc.friction_array(after_jump=True),
        "fcode": engine.pack(sc).ints[engine.I_FRICTION],
        "jump_time": sc.jump_time,
        "u_limit": sc.u_limit,
        "res": sc.encoder_resolution,
        "n_plant": 3 if sc.has_armature else 2,
        "delay": sc.delay_samples,
    }


def _plant_update(t, x, u, params):
    n, d = params["n_plant"], params["delay"]
    xp = np.array(x[:n], dtype=float)
    pipe = np.concatenate([[float(u[0])], x[n : n + d]])  # u[k], u[k-1], ... u[k-d]
    jumped = t >= params["jump_time"]
    w = [np.empty(n) for _ in range(5)]
    zoh_plant_step(
        xp,
        ck.saturate(float(pipe[d]), params["u_limit"]),
        params["T"],
        params["n_sub"],
        params["pp_jump"] if jumped else params["pp"],
        params["fcode"],
        params["fp_jump"] if jumped else params["fp"],
        *w,
    )
    return np.concatenate([xp, pipe[:d]])


def _plant_output(t, x, u, params):
    return np.array([encoder_position(float(x[0]), params["res"]), x[0], x[1]])


def sampled_plant_block(
    sc: Scenario, period: float | None = None, substeps: int = 10, name: str = "plant"
) -> ct.NonlinearIOSystem:
    """The continuous plant behind a ZOH, a command delay, a voltage limit and an encoder.

    Discrete python-control system with ``dt = period``: input ``u`` [V] (the command of
    this sample; it reaches the plant ``sc.delay_samples`` samples later, limited to
    ``sc.u_limit``); outputs ``q`` (encoder reading [rad]), ``q_true``, ``qdot_true``.
    Between samples the plant (1)-(3) is integrated with ``substeps`` RK4 steps.
    """
    T = period_of(sc, period)
    states = ["q", "qdot"] + (["i_a"] if sc.has_armature else [])
    states += [f"u_pipe[{j + 1}]" for j in range(sc.delay_samples)]
    return ct.nlsys(
        _plant_update,
        _plant_output,
        inputs=["u"],
        outputs=["q", "q_true", "qdot_true"],
        states=states,
        dt=T,
        name=name,
        params=_plant_params(sc, T, substeps),
    )


def sampled_closed_loop(
    sc: Scenario,
    period: float | None = None,
    substeps: int = 10,
    diff_gain: float = DEFAULT_DIFF_GAIN,
    diff_order: int = DEFAULT_DIFF_ORDER,
    diff_implicit: bool = True,
) -> ct.InterconnectedSystem:
    """Sampled plant, differentiator and discrete controller joined with ``interconnect``.

    Subsystems ``plant``, ``differentiator``, ``controller``; outputs ``q`` (encoder),
    ``q_true``, ``qdot_true``, ``qdot`` (estimate), ``u``, ``s``, ``q_ref``,
    ``theta_hat[i]``. Simulate
    it with ``ct.input_output_response(sys, np.arange(n) * T, 0, x0)`` where ``x0`` is
    :func:`sampled_initial_state`.
    """
    T = period_of(sc, period)
    plant = sampled_plant_block(sc, T, substeps)
    diff = differentiator_block(T, diff_gain, diff_order, diff_implicit)
    ctrl = controller_block(sc, T)
    return ct.interconnect(
        [plant, diff, ctrl],
        connections=[
            ["differentiator.q", "plant.q"],
            ["controller.q", "plant.q"],
            ["controller.qdot", "differentiator.qdot"],
            ["plant.u", "controller.u"],
        ],
        inplist=[],
        outlist=[
            "plant.q",
            "plant.q_true",
            "plant.qdot_true",
            "differentiator.qdot",
            "controller.u",
            "controller.s",
            "controller.q_ref",
        ]
        + [f"controller.theta_hat[{i}]" for i in range(sc.n_params)],
        outputs=["q", "q_true", "qdot_true", "qdot", "u", "s", "q_ref"]
        + [f"theta_hat[{i}]" for i in range(sc.n_params)],
        dt=T,
        name="sampled_loop",
    )


def sampled_initial_state(sc: Scenario) -> np.ndarray:
    """Initial state of :func:`sampled_closed_loop` (plant, pipe, differentiator, controller)."""
    n_plant = 3 if sc.has_armature else 2
    xp = np.zeros(n_plant + sc.delay_samples)
    xp[0], xp[1] = sc.q0, sc.qdot0
    z = np.array([encoder_position(sc.q0, sc.encoder_resolution), 0.0, 0.0])
    return np.concatenate([xp, z, initial_controller_state(sc)])
