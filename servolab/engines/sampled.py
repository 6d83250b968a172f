"""The sampled-data engine: the digital controller at 100 Hz driving the continuous plant.

``simulate(sc, engine="sampled")`` runs a scenario the way the rig runs it: continuous
plant, zero-order hold, quantised encoder, the command delay, the voltage limit, the speed
from Levant's differentiator and the controller of :mod:`servolab.engines.digital` at its period.
The plant between samples is :func:`servolab.kernels.plant.zoh_step`; one sample of the
controller is :func:`servolab.engines.digital.controller_step`. Layouts and packing come from
:mod:`servolab.data.layout`. The loop is one compiled function for every configuration
(``servolab._jit``), compiled on its first use or loaded from numba's disk cache.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from servolab._jit import announce_first_use, engine_function, kernel, mark_compiled
from servolab.data import layout as md
from servolab.data.result import Result
from servolab.data.scenario import Scenario
from servolab.engines import digital
from servolab.errors import ScenarioError, SimulationDiverged, divergence_reason
from servolab.kernels import controllers as ck
from servolab.kernels import differentiator as dk
from servolab.kernels import loop as lp
from servolab.kernels import plant as pk
from servolab.kernels import rk4

#: Speed sources of the sampled loop.
VELOCITY = {"levant": 0, "exact": 1, "difference": 2}
#: Columns of the signal array of the loop (:class:`SampledLoop`).
LOOP_SIGNALS = ("q_ref", "q_meas", "qdot_hat", "s", "u", "u_applied")


@kernel
def speed_estimate(settings, q_meas, q_prev, qdot_true, z, rate):
    """The speed the controller sees at a sample (``settings.velocity``, a code of
    ``VELOCITY``): Levant's differentiator (state ``z``, work array ``rate``) fed the
    sample ``q_meas``, the true speed, or the backward difference from ``q_prev``."""
    T = settings.T
    if settings.velocity == 0:
        return dk.differentiator_update(
            z, q_meas, settings.diff_gain, settings.lam, T, settings.implicit, rate
        )
    if settings.velocity == 1:
        return qdot_true
    return (q_meas - q_prev) / T


@kernel
def _finite_within(x, bound):
    """0 if every entry of ``x`` is finite and within ``bound``; 1 non-finite; 2 beyond."""
    for v in x:
        if not math.isfinite(v):
            return 1
        if abs(v) > bound:
            return 2
    return 0


@engine_function
def run(n_samples, settings, model, bufs):
    """Sampled-data closed loop: continuous plant, ZOH, encoder, delay, voltage limit.

    At each sample t_k: the encoder reads the plant (plus held noise), the speed source
    gives q_dot (``settings.velocity``, see ``VELOCITY``), the controller computes u[k]
    (:func:`servolab.engines.digital.configured_step`), the plant integrates over
    [t_k, t_{k+1}) with u[k - delay] held (limited to ``u_limit``) and the
    differentiator takes the sample. ``settings`` is the loop's
    :class:`~servolab.data.layout.SampledSettings`, ``model`` the packed scenario
    (:func:`servolab.data.layout.pack`, its configuration ``model.ints``), ``bufs`` the run's
    :class:`Buffers` (:func:`buffers`: the stores, and the plant and controller states
    from t = 0). Fills ``XP`` (plant states at t_k), ``XC`` (controller states at t_k
    before the update), ``S`` (``LOOP_SIGNALS``) and ``PSI`` (regressors) and returns
    ``(samples stored, status, k_bad)``: ``status`` 0 (ok), 1 (non-finite), 2 (beyond
    ``bound``) at sample ``k_bad``.
    """
    epar = model.epar
    friction = model.ints[md.I_FRICTION]
    T, delay = settings.T, settings.delay
    XP, XC, S, PSI = bufs.XP, bufs.XC, bufs.S, bufs.PSI
    xp, xc, work, stages = bufs.xp, bufs.xc, bufs.work, bufs.stages
    z, rate, pipe = bufs.z, bufs.rate, bufs.pipe
    psi, sig = work[0], work[-1]
    q_prev = 0.0
    for step in range(n_samples):
        t = step * T
        q_meas = pk.encoder_position(xp[0], settings.resolution) + pk.held_sample(
            t, model.noise, epar[md.E_NOISE_DT]
        )
        if step == 0:
            dk.levant_reset(z, q_meas)
            q_prev = q_meas
        qdot = speed_estimate(settings, q_meas, q_prev, xp[1], z, rate)
        XP[step] = xp
        XC[step] = xc
        inp = digital.StepInput(t, q_meas, qdot, math.nan, T)
        u = digital.configured_step(inp, xc, model, work)
        for j in range(delay, 0, -1):
            pipe[j] = pipe[j - 1]
        pipe[0] = u
        u_plant = ck.saturate(pipe[delay], model.cpar[lp.C_ULIM])
        S[step, 0], S[step, 1], S[step, 2] = sig[0], q_meas, qdot
        S[step, 3], S[step, 4], S[step, 5] = sig[3], u, u_plant
        PSI[step] = psi
        jumped = t >= epar[md.E_TJUMP]
        pk.zoh_step(xp, u_plant, T, settings.n_sub, model.pp1 if jumped else model.pp0,
                    friction, model.fp1 if jumped else model.fp0, stages)  # fmt: skip
        q_prev = q_meas
        status = _finite_within(xp, settings.bound)
        if status == 0 and _finite_within(xc, math.inf) != 0:
            status = 1
        if status != 0:
            return step + 1, status, step
    return n_samples, 0, -1


class Buffers(NamedTuple):
    """The arrays of a sampled run (:func:`buffers`), made here rather than in the
    compiled loop (each allocation there is a function numba compiles): the stores of
    the plant states ``XP`` (n, n_plant), controller states ``XC`` (n, n_c), signals
    ``S`` (n, 6) and regressors ``PSI`` (n, p); the plant and controller states ``xp``,
    ``xc`` (from their values at t = 0); the controller's ``work``
    (:func:`servolab.engines.digital.work_arrays`), the plant step's ``stages``, the
    differentiator's state ``z`` and ``rate``, the delay line ``pipe`` (delay + 1)."""

    XP: np.ndarray
    XC: np.ndarray
    S: np.ndarray
    PSI: np.ndarray
    xp: np.ndarray
    xc: np.ndarray
    work: tuple
    stages: rk4.Stages
    z: np.ndarray
    rate: np.ndarray
    pipe: np.ndarray


def buffers(xp0: np.ndarray, xc0: np.ndarray, n_samples: int, p: int, delay: int) -> Buffers:
    """The :class:`Buffers` of a run of ``n_samples`` from plant and controller states
    ``xp0``, ``xc0`` with ``p`` parameters and a delay of ``delay`` samples."""
    n_plant = xp0.shape[0]
    return Buffers(
        XP=np.empty((n_samples, n_plant)), XC=np.empty((n_samples, xc0.shape[0])),
        S=np.empty((n_samples, len(LOOP_SIGNALS))), PSI=np.empty((n_samples, p)),
        xp=xp0.copy(), xc=xc0.copy(), work=digital.work_arrays(p),
        stages=rk4.Stages(np.empty((4, n_plant)), np.empty(n_plant)),
        z=np.empty(dk.N_STATES), rate=np.empty(dk.N_STATES), pipe=np.zeros(delay + 1),
    )  # fmt: skip


def settings_of(
    sc: Scenario,
    *,
    period: float | None = None,
    substeps: int = 10,
    velocity: str = "levant",
    diff_gain: float = digital.DEFAULT_DIFF_GAIN,
    diff_order: int = digital.DEFAULT_DIFF_ORDER,
    diff_implicit: bool = True,
) -> md.SampledSettings:
    """The :class:`~servolab.data.layout.SampledSettings` of a run of ``sc`` (validated)."""
    if velocity not in VELOCITY:
        raise ScenarioError(f"velocity={velocity!r} is not known; choose one of {list(VELOCITY)}")
    if not (isinstance(substeps, int) and substeps >= 1):
        raise ScenarioError(f"substeps={substeps!r} is not allowed; it must be an integer >= 1")
    if not (isinstance(diff_gain, int | float) and math.isfinite(diff_gain) and diff_gain > 0):
        raise ScenarioError(f"diff_gain={diff_gain!r} is not allowed; it must be a number > 0")
    return md.SampledSettings(
        T=digital.period_of(sc, period),
        n_sub=substeps,
        delay=sc.delay_samples,
        resolution=sc.encoder_resolution,
        velocity=VELOCITY[velocity],
        diff_gain=float(diff_gain),
        lam=digital.diff_lambdas(diff_order),
        implicit=bool(diff_implicit) and diff_order == 1,
        bound=sc.divergence_bound,
    )


def simulate_sampled(
    scenario: Scenario,
    *,
    period: float | None = None,
    t_final: float | None = None,
    substeps: int = 10,
    velocity: str = "levant",
    diff_gain: float = digital.DEFAULT_DIFF_GAIN,
    diff_order: int = digital.DEFAULT_DIFF_ORDER,
    diff_implicit: bool = True,
) -> Result:
    """Sampled-data simulation of ``scenario`` (``simulate(sc, engine="sampled")``).

    Parameters
    ----------
    scenario : Scenario
        Plant, controller, ``encoder_resolution``, ``delay_samples``, ``u_limit``.
    period : float, optional
        Controller period [s]; default ``scenario.sample_period`` or 0.01 s.
    t_final : float, optional
        Duration [s]; default ``scenario.t_final``.
    substeps : int
        RK4 sub-steps of the continuous plant per sample (10: 1 ms steps at 100 Hz;
        the test suite checks that 40 changes nothing that matters).
    velocity : {"levant", "exact", "difference"}
        The speed the controller sees: Levant's differentiator of the encoder reading,
        the true speed (for convergence checks), or the backward difference.
    diff_gain, diff_order, diff_implicit : float, int, bool
        L, order and discretisation of the differentiator
        (:class:`servolab.engines.digital.Differentiator`).

    Returns
    -------
    Result
        One row per sample t_k: ``q``/``qdot`` the true plant, ``q_meas`` the encoder
        reading, ``u`` the command computed at t_k, ``s``, and the controller's state
        before its update at t_k (``theta_hat``, ``psi_f``, ``x2f``, ``P1``, ``Q1``);
        ``psi`` is the regressor at the applied command. ``extra`` holds ``qdot_hat``
        (the speed the controller used), ``u_applied`` (what the plant saw over the
        sample) and the run's settings.

    Raises
    ------
    SimulationDiverged
        If a state becomes non-finite or exceeds ``scenario.divergence_bound``.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario must be a servolab Scenario, not {type(scenario).__name__}")
    sc = scenario
    settings = settings_of(sc, period=period, substeps=substeps, velocity=velocity,
                           diff_gain=diff_gain, diff_order=diff_order,
                           diff_implicit=diff_implicit)  # fmt: skip
    T = settings.T
    t_end = sc.t_final if t_final is None else float(t_final)
    n = int(math.floor(t_end / T + 1e-9)) + 1
    model = md.pack(sc)
    announce_first_use("sampled", [run])
    bufs = buffers(md.initial_plant_state(sc), md.initial_controller_state(sc), n, sc.n_params,
                   settings.delay)  # fmt: skip
    m, status, k_bad = run(n, settings, model, bufs)
    mark_compiled("sampled")
    XP, XC, S, PSI = bufs.XP[:m], bufs.XC[:m], bufs.S[:m], bufs.PSI[:m]
    if status:
        bad = np.flatnonzero(~np.isfinite(XP[-1]) | (np.abs(XP[-1]) > sc.divergence_bound))
        signal = md.PLANT_STATES[int(bad[0])] if bad.size else "controller state"
        reason = divergence_reason(status, sc.divergence_bound) + " (sampled)"
        raise SimulationDiverged((k_bad + 1) * T, signal, math.nan, reason)
    sig = {name: S[:, j].copy() for j, name in enumerate(LOOP_SIGNALS)}
    core = md.controller_layout(sc)["e_int"].stop  # the controller's part of the loop state
    X = np.hstack([XP, XC[:, :core]])
    result = Result.from_states(sc, "sampled", np.arange(XP.shape[0]) * T, X, sig, PSI)
    result.extra.update(
        qdot_hat=sig["qdot_hat"],
        u_applied=sig["u_applied"],
        period=T,
        velocity=velocity,
        diff_gain=float(diff_gain),
        diff_order=diff_order,
        substeps=substeps,
    )
    return result
