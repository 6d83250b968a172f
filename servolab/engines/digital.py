"""The digital controller: the scenario's estimator, law and control at a sampling period
(the paper's rig runs it at 0.01 s), and Levant's differentiator that gives it the speed.

:class:`DiscreteController` and :class:`Differentiator` are what the hardware runner
steps; the sampled-data engine (:mod:`servolab.engines.sampled`) calls the same
:func:`controller_step`.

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

The controller's state is laid out by :func:`servolab.data.layout.controller_layout`::

    [x2f | Psi_f (p) | P1 (p*p) | Q1 (p) | Theta_hat (p) | e_int | u[k-1] ... u[k-d]]
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from servolab._jit import kernel
from servolab.data import layout as md
from servolab.data.scenario import Scenario
from servolab.kernels import controllers as ck
from servolab.kernels import differentiator as dk
from servolab.kernels import filters as fk
from servolab.kernels import laws as lk
from servolab.kernels import loop as lp
from servolab.kernels import reference as rk
from servolab.kernels import regressor as xk

#: Default sampling period of the controller [s] (section VI: 0.01 s).
DEFAULT_PERIOD = 0.01
#: Default order of Levant's differentiator (1: super-twisting; see ``docs/lab.md``).
DEFAULT_DIFF_ORDER = 1
#: Default bound L of |q''| for the first-order differentiator [rad/s^2] (``docs/lab.md``).
DEFAULT_DIFF_GAIN = 20.0
#: Columns of the per-sample signals written by :func:`controller_step`.
STEP_SIGNALS = ("q_ref", "e1", "e2", "s", "u", "u_applied")


# -- discretisation --------------------------------------------------------------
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


# -- one sample of the controller -----------------------------------------------------
class StepInput(NamedTuple):
    """What the controller takes in at a sample, as one argument.

    The sample time ``t`` [s], the measured position ``q`` [rad], the speed estimate
    ``qdot`` [rad/s], the command ``u_applied`` [V] the plant sees over this sample (NaN:
    the controller's own delay line) and the sampling period ``T`` [s].
    """

    t: float
    q: float
    qdot: float
    u_applied: float
    T: float


def controller_step(t, q, qdot, u_applied, x, T, model, work) -> float:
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
    model : Model
        The scenario packed by :func:`servolab.data.layout.pack`.
    work : tuple
        Work arrays (:func:`work_arrays`); its last, ``sig``, receives
        ``STEP_SIGNALS`` of this sample.

    Returns
    -------
    float
        The command u[k] [V] (saturated at the scenario's ``u_limit``).

    Notes
    -----
    :func:`sample_step`, compiled once for every configuration (the codes are
    ``model.ints``); :class:`DiscreteController` calls it at every sample.
    """
    return sample_step(t, q, qdot, u_applied, x, T, model, work)


@kernel
def sample_step(t, q, qdot, u_applied, x, T, model, work):
    """:func:`controller_step` compiled: :func:`configured_step` of the sample's
    :class:`StepInput`."""
    return configured_step(StepInput(t, q, qdot, u_applied, T), x, model, work)


@kernel
def configured_step(inp, x, model, work):
    """:func:`controller_step` of the sample ``inp`` (a :class:`StepInput`), for the
    controller, law, basis and projection of ``model.ints``. The sampled-data engine
    calls it too (:mod:`servolab.engines.sampled`).
    """
    t, q, qdot, u_applied, T = inp
    epar, ints = model.epar, model.ints
    ctrl, law, basis = ints[md.I_CTRL], ints[md.I_LAW], ints[md.I_BASIS]
    projected = ints[md.I_PROJECTION] != 0
    settings = md.control_settings(model)
    psi, H1, dpsif, dP1, dQ1, dth, sig = work
    rate = fk.Filters(dpsif, dP1, dQ1)
    p = ints[md.I_P]
    i_x2f, i_pf, i_p1, i_q1, i_th, i_ei = md.offsets(0, p)
    n_delay = x.shape[0] - i_ei - 1
    ref = rk.sine_reference(t, epar[md.E_REF_A], epar[md.E_REF_W], epar[md.E_REF_OFF])
    theta_hat = x[i_th:i_ei]
    states = lp.ControllerStates(theta_hat, x[i_ei])
    e1, e2, s, u = lp.control_output(ctrl, basis, lp.Measured(q, qdot), ref, states, settings, psi)
    if math.isnan(u_applied):
        u_applied = x[i_ei + 1 + n_delay - 1] if n_delay > 0 else u
    # the regressor (12) at the input the plant sees over this sample
    xk.regressor(q, qdot, u_applied, basis, model.beta, model.centers, model.widths, psi)
    k, l = epar[md.E_K], epar[md.E_L]  # noqa: E741 - the paper's symbols
    f = fk.Filters(x[i_pf:i_p1], x[i_p1:i_q1].reshape((p, p)), x[i_q1:i_th])
    dx2f = lp.filter_bank_rates(qdot, psi, x[i_x2f], f, k, l, rate)
    signals = lk.LawSignals(psi, s, f, dx2f, H1)
    lp.estimator_rate(law, projected, md.law_gains(model), signals, theta_hat, dth)
    # advance every state with its discretisation (module docstring)
    psif, P1, Q1 = f
    g_f = exp_euler_gain(1.0 / k, T)
    g_l = exp_euler_gain(l, T)
    x[i_x2f] += g_f * dx2f
    for i in range(p):
        psif[i] += g_f * dpsif[i]
        Q1[i] += g_l * dQ1[i]
        theta_hat[i] += T * dth[i]
        for j in range(p):
            P1[i, j] += g_l * dP1[i, j]
    if projected:
        lk.project_sample(theta_hat, p - 1, epar[md.E_THMIN])
    if ctrl == ck.PID:
        x[i_ei] += -T * e1
    for j in range(n_delay - 1, 0, -1):
        x[i_ei + 1 + j] = x[i_ei + j]
    if n_delay > 0:
        x[i_ei + 1] = u
    sig[0], sig[1], sig[2], sig[3], sig[4], sig[5] = ref.xd, e1, e2, s, u, u_applied
    return u


def work_arrays(p: int):
    """Work arrays of :func:`controller_step` for ``p`` parameters.

    ``(psi, H1, dpsif, dP1, dQ1, dth, sig)``: the regressor, the leakage, the rates of
    the filter bank's Psi_f, P1 and Q1, of Theta_hat, and the sample's ``STEP_SIGNALS``,
    of shapes (p,), (p,), (p,), (p, p), (p,), (p,), (6,). A plain tuple, not a named
    one: numba types a plain tuple of arrays from Python at a fraction of the cost of a
    NamedTuple, and :class:`DiscreteController` passes it at every sample.
    """
    return (np.empty(p), np.empty(p), np.empty(p), np.empty((p, p)), np.empty(p), np.empty(p),
            np.empty(len(STEP_SIGNALS)))  # fmt: skip


# -- Python API -------------------------------------------------------------------
def period_of(sc: Scenario, period: float | None = None) -> float:
    """The sampling period: ``period``, else ``sc.sample_period``, else 0.01 s."""
    T = period if period is not None else (sc.sample_period or DEFAULT_PERIOD)
    if not (math.isfinite(T) and T > 0):
        raise ValueError(f"sampling period {T!r} must be a finite number > 0")
    return float(T)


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
        self._model = md.pack(scenario)
        self._layout = md.controller_layout(scenario)
        self._work = work_arrays(scenario.n_params)
        self.signals = self._work[-1]  # the kernel writes a sample's signals here
        self.reset()

    def warm_up(self) -> None:
        """Compile (or load) the step kernel now, not in the first real-time sample."""
        x, sig = self.x.copy(), self.signals.copy()
        self.step(0.0, 0.0, 0.0)
        self.x, self.signals[:] = x, sig

    def reset(self) -> None:
        """Back to the initial state (Theta_hat(0), filters at zero)."""
        self.x = md.initial_controller_state(self.scenario)
        self.signals[:] = 0.0

    def step(self, t: float, q: float, qdot: float, u_applied: float | None = None) -> float:
        """Command u[k] [V] for the sample (t, q, qdot); advances the state to k+1.

        ``u_applied`` is the command the plant sees over this sample (the rig's telemetry
        reports it); None uses the controller's own delay line.
        """
        ua = math.nan if u_applied is None else float(u_applied)
        args = (float(t), float(q), float(qdot), ua, self.x, self.period, self._model,
                self._work)  # fmt: skip
        return float(sample_step(*args))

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
