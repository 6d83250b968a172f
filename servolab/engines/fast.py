"""The fast engine: the kernels composed into one compiled closed loop, per configuration.

The closed-loop state and the packed scenario (one :class:`~servolab.data.layout.Model`) are
laid out by :mod:`servolab.data.layout`. The loop is integrated with the classical fourth-
order Runge-Kutta method (:mod:`servolab.kernels.rk4`) on a fixed grid (step
``Scenario.rk4_step``, chosen by refinement: see ``benchmarks/convergence.py``), aligned
with the 1 ms hold of the measurement noise. A fixed grid suits this problem: the
plant's sgn(q_dot) friction and the held noise are discontinuous, where adaptive solvers
crawl, and the stiffest linear mode of the paper's runs (the filter pole -1/k = -1000
1/s) is well inside RK4's stability region at 2e-4 s. A step of the grid is redone in
sub-steps where it needs it (near q_dot = 0; where its embedded error estimate is above
``Scenario.rk4_tol``) and is split where theta_hat meets the bound of its projection:
see :func:`integrate`. Only the output samples are stored.

Speed: the loop is one module-level function compiled by numba (cached on disk by numba
itself) for every configuration: the law, controller, basis, friction, projection and the
state's sizes are integers of the packed scenario (``Model.ints``) that the kernels
branch on as the loop runs. The right-hand side, the RK4 step and the loop are kernels
of their own; LLVM inlines them into the loop. ``benchmarks/engines.py`` times it against
a C program of the same loop; ``benchmarks/jit_before_after.py`` against the engine of
servolab 0.1's own compiler.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from servolab._jit import borrow, engine_function, kernel, mark_compiled
from servolab.data import layout as md
from servolab.errors import ScenarioError
from servolab.kernels import controllers as ck
from servolab.kernels import filters as fk
from servolab.kernels import laws as lk
from servolab.kernels import loop as lp
from servolab.kernels import plant as pk
from servolab.kernels import reference as rk
from servolab.kernels import rk4

#: Columns of the per-sample signal array returned by :func:`integrate`.
SIGNALS = ("q_ref", "q_meas", "e1", "s", "u")
#: Splits of one step at the projection bound before the rest of it is clamped.
MAX_SPLITS = 3
#: Most sub-steps a step is redone in when its error estimate is above the tolerance.
MAX_SUBSTEPS = 64


class Loop(NamedTuple):
    """The compiled functions of the fast engine (:func:`compiled`): the same for every
    configuration.

    ``march(n_steps, settings, model, stores, work, bufs)`` is the loop of
    :func:`integrate`; ``rk4_step(t, x, h, xnew, model, work, keep)`` one RK4 step of the
    closed loop (returns its error estimate).
    """

    march: object
    rk4_step: object


class Work(NamedTuple):
    """The work arrays of the compiled loop (:func:`work_arrays`), as one argument.

    ``psi`` (p,) the regressor, ``H1`` (p,) the leakage, ``k`` (4, n) and ``xs`` (n,)
    the RK4 stages (:mod:`servolab.kernels.rk4`), ``sig`` (5 + p) a sample's signals
    (``SIGNALS``) and regressor.
    """

    psi: np.ndarray
    H1: np.ndarray
    k: np.ndarray
    xs: np.ndarray
    sig: np.ndarray


class Stores(NamedTuple):
    """Where the loop stores its samples: states ``X`` (n_out, n), signals ``S``
    (n_out, len(SIGNALS)) and regressors ``PSI`` (n_out, p)."""

    X: np.ndarray
    S: np.ndarray
    PSI: np.ndarray


@kernel(inline="always")
def closed_loop_rate(t, t_hold, x, dx, model, work, keep):
    """Closed-loop derivative: controller, plant (1)-(3), filter bank (13)-(14), law.

    Held (piecewise-constant) inputs, the measurement noise and the parameter jump,
    are read at ``t_hold``: the start of the integration step, so that every stage of
    a step sees the same held value (steps are aligned with the hold grid).
    ``work.psi`` gets the regressor at the applied input. With ``keep`` the signals
    (``SIGNALS``: reference, measured position, e1, s, u) and the regressor are
    written to ``work.sig``. The configuration is ``model.ints``.
    """
    ints, epar, psi, sig = model.ints, model.epar, work.psi, work.sig
    n_plant, p = ints[md.I_NPLANT], ints[md.I_P]
    o, i_pf, i_p1, i_q1, i_th, i_ei = md.offsets(n_plant, p)
    ref = rk.sine_reference(t, epar[md.E_REF_A], epar[md.E_REF_W], epar[md.E_REF_OFF])
    q_meas = x[0] + pk.held_sample(t_hold, model.noise, epar[md.E_NOISE_DT])
    y = lp.Measured(q_meas, x[1])
    theta_hat = x[i_th:i_ei]
    states = lp.ControllerStates(theta_hat, x[i_ei])
    e1, e2, s, u = lp.control_output(ints[md.I_CTRL], ints[md.I_BASIS], y, ref, states,
                                     md.control_settings(model), psi)  # fmt: skip
    if keep:
        sig[0], sig[1], sig[2], sig[3], sig[4] = ref.xd, q_meas, e1, s, u
        sig[5:] = psi
    jumped = t_hold >= epar[md.E_TJUMP]
    pk.plant_rate(x[:n_plant], u, model.pp1 if jumped else model.pp0, ints[md.I_FRICTION],
                  model.fp1 if jumped else model.fp0, dx[:n_plant])  # fmt: skip
    f = fk.Filters(x[i_pf:i_p1], x[i_p1:i_q1].reshape((p, p)), x[i_q1:i_th])
    rate = fk.Filters(dx[i_pf:i_p1], dx[i_p1:i_q1].reshape((p, p)), dx[i_q1:i_th])
    dx[o] = lp.filter_bank_rates(x[1], psi, x[o], f, epar[md.E_K], epar[md.E_L], rate)
    signals = lk.LawSignals(psi, s, f, dx[o], work.H1)
    projected = ints[md.I_PROJECTION] != 0
    lp.estimator_rate(ints[md.I_LAW], projected, md.law_gains(model), signals, theta_hat,
                      dx[i_th:i_ei])  # fmt: skip
    dx[i_ei] = -e1 if ints[md.I_CTRL] == ck.PID else 0.0


@kernel(inline="always")
def step_error(x, h, k, n_plant, p):
    """The error estimate of a step: the largest over the plant and Theta_hat."""
    i_th = md.theta_offset(n_plant, p)
    err = 0.0
    for i in range(n_plant + p):
        e = rk4.rk4_error(x, h, k, i if i < n_plant else i_th + i - n_plant)
        if not e <= err:  # a NaN wins too
            err = e
    return err


@kernel(inline="always")
def rk4_step_of(t, x, h, xnew, model, work, keep):
    """One RK4 step (:mod:`servolab.kernels.rk4`) of :func:`closed_loop_rate` from ``x``
    into ``xnew``; returns its error estimate (:func:`step_error`). With ``keep`` its
    first stage keeps the sample's signals in ``work.sig``."""
    k, xs = work.k, work.xs
    for stage in range(4):
        xe = x if stage == 0 else xs
        closed_loop_rate(rk4.rk4_time(t, h, stage), t, xe, k[stage], model, work,
                         keep and stage == 0)  # fmt: skip
        rk4.rk4_stage(stage, x, h, k, xs, xnew)
    return step_error(x, h, k, model.ints[md.I_NPLANT], model.ints[md.I_P])


@kernel
def borrowed_model(model):
    """``model`` with every array borrowed (``servolab._jit.borrow``)."""
    return md.Model(
        borrow(model.ints), borrow(model.cpar), borrow(model.epar), borrow(model.pp0),
        borrow(model.pp1), borrow(model.fp0), borrow(model.fp1), borrow(model.beta),
        borrow(model.centers), borrow(model.widths), borrow(model.gamma),
        borrow(model.target), borrow(model.noise),
    )  # fmt: skip


@kernel
def borrowed_work(work):
    """``work`` with every array borrowed (``servolab._jit.borrow``)."""
    return Work(borrow(work.psi), borrow(work.H1), borrow(work.k), borrow(work.xs),
                borrow(work.sig))  # fmt: skip


@engine_function
def march(n_steps, settings, model_in, stores, work_in, bufs_in):
    """The loop of :func:`integrate`.

    ``settings`` is a :class:`~servolab.data.layout.FastSettings`, ``stores`` the
    :class:`Stores` of the samples, ``work`` the :class:`Work`. ``bufs`` is (4, n): the
    state (row 0, holding x0) and three work states. Returns ``(samples stored, status,
    time, index, value, n_redone)``.

    A step of the grid is taken as jobs of one loop: ``m = -1`` the whole step from
    ``x``, then ``m = 0 .. m_sub - 1`` the sub-steps it is redone in, if any.
    Each job stops where theta_hat[-1] meets the bound of its projection: the exact
    solution slides along theta_hat[-1] = theta_min once it reaches it, but a whole
    step that crosses the bound ends below it (the rate is clamped only at the bound,
    :func:`~servolab.kernels.laws.project_lower`), and it would stay there, a floor
    that depends on the step. So a job that crosses is split where it crosses
    (linear interpolation, up to ``MAX_SPLITS`` times; ``phase`` 0 is the whole job,
    1 the part up to the bound, 2 the rest after it), the estimate is put on the bound
    there (:func:`~servolab.kernels.laws.project_sample`) and the job goes on from
    it. The error estimate of a step is that of its whole first job.

    The signals of a sample are those of the first stage of the step that starts
    there (the last sample's: of a step of length 0). The loop runs on borrowed views
    of its arguments (``servolab._jit.borrow``), which its caller holds.
    """
    h, every, bound, band, n_sub, tol = settings
    model, work, bufs = borrowed_model(model_in), borrowed_work(work_in), borrow(bufs_in)
    n_plant, p = model.ints[md.I_NPLANT], model.ints[md.I_P]
    i_th, i_ei = md.offsets(n_plant, p)[4:]
    n = i_ei + 1
    k_th = i_th + p - 1  # theta_hat[-1], the projected estimate
    X, S, PSI = borrow(stores.X), borrow(stores.S), borrow(stores.PSI)
    x, xn, xm, xa = bufs[0], bufs[1], bufs[2], bufs[3]
    sig = work.sig
    theta_min = model.epar[md.E_THMIN]
    projected = model.ints[md.I_PROJECTION] != 0
    n_redone = 0
    j = 0
    for step in range(n_steps + 1):
        t = step * h
        keep = step % every == 0
        last = step == n_steps
        if keep:
            X[j] = x
        m, m_sub, src, t0, hs = -1, 1, x, t, 0.0 if last else h
        err = 0.0
        while True:
            phase, splits, done = 0, 0, 0.0
            tq, xq, hq = t0, src, hs
            while True:
                # one RK4 step from xq over hq; with `first` its first stage keeps the
                # sample's signals
                first = keep and m < 0 and phase == 0
                e = rk4_step_of(tq, xq, hq, xn, model, work, first)
                if phase == 0:
                    if m < 0:
                        err = e
                    if not projected or xn[k_th] >= theta_min:
                        break
                    xa[:] = src
                elif phase == 1:
                    lk.project_sample(xn[i_th:i_ei], p - 1, theta_min)
                    done += hq
                    xa[:] = xn
                    tq, xq, hq, phase = t0 + done, xa, hs - done, 2
                    continue
                else:
                    if xn[k_th] >= theta_min:
                        break
                    splits += 1
                if splits == MAX_SPLITS or xa[k_th] <= theta_min:
                    lk.project_sample(xn[i_th:i_ei], p - 1, theta_min)
                    break
                part = (hs - done) * (xa[k_th] - theta_min) / (xa[k_th] - xn[k_th])
                tq, xq, hq, phase = t0 + done, xa, part, 1
            if m >= 0:
                xm[:] = xn
                if m + 1 == m_sub:
                    break
            else:
                if keep:
                    S[j, 0], S[j, 1], S[j, 2], S[j, 3], S[j, 4] = (
                        sig[0], sig[1], sig[2], sig[3], sig[4]
                    )  # fmt: skip
                    PSI[j] = sig[5:]
                    j += 1
                if last:
                    break
                if n_sub > 1 and (abs(x[1]) < band or abs(xn[1]) < band or x[1] * xn[1] < 0.0):
                    m_sub = n_sub
                if not err <= tol:
                    n_redone += 1
                    m_err = MAX_SUBSTEPS
                    if err < tol * MAX_SUBSTEPS**3:
                        m_err = int(math.ceil((err / tol) ** (1.0 / 3.0)))
                    m_sub = max(m_sub, m_err)
                if m_sub == 1:
                    break
                xm[:] = x
                src, hs = xm, h / m_sub
            m += 1
            t0 = t + m * hs
        if last:
            break
        for i in range(n):
            v = xn[i]
            x[i] = v
            if not math.isfinite(v):
                return j, 1, t + h, i, v, n_redone
            if abs(v) > bound:
                return j, 2, t + h, i, v, n_redone
    return j, 0, 0.0, -1, 0.0, n_redone


#: The fast engine's choices of loop (``simulate(..., loop=...)``), kept for the callers
#: of servolab 0.1: one compiled loop serves every configuration now, so both are it.
LOOPS = ("shared", "own")


def compiled(config: md.Config | None = None, loop: str = "shared") -> Loop:
    """The engine's compiled functions (numba compiles them on their first call, or loads
    them from its disk cache): the same for every ``config``; ``loop`` is checked."""
    if loop not in LOOPS:
        raise ScenarioError(f"loop={loop!r} is not known; choose one of {list(LOOPS)}")
    return Loop(march=march, rk4_step=rk4_step_of)


def work_arrays(n: int, p: int) -> Work:
    """The buffers ``work`` of the compiled loop: (psi, H1, k (4, n), xs, sig (5 + p))."""
    return Work(np.empty(p), np.empty(p), np.empty((4, n)), np.empty(n), np.empty(5 + p))


def integrate(
    x0: np.ndarray, t_final: float, settings: md.FastSettings, model: md.Model, loop: str = "shared"
):
    """RK4 of the closed loop on a fixed grid, storing every ``settings.every``-th step.

    Each step of the grid (``settings.h``) is one RK4 step unless it is redone as
    sub-steps (the held inputs stay on the grid):

    - ``settings.n_sub`` sub-steps where it starts or ends with |q_dot| <
      ``settings.band``, or q_dot changes sign across it: there the plant's sgn(q_dot)
      friction jumps and tanh(b3 q_dot) of the regressor is steep (see
      ``benchmarks/convergence.py``);
    - ``ceil((err / tol)^(1/3))`` sub-steps (at most ``MAX_SUBSTEPS``) where its error
      estimate ``err`` (``rk4_step``) is above ``settings.tol``: where the loop is
      locally much faster than the grid, as when an estimate of theta drifts onto its
      projection bound and the control becomes large.

    A step that crosses the projection bound is split there (see ``march``).

    Parameters
    ----------
    x0 : ndarray
        The closed-loop state at t = 0 (:func:`servolab.data.layout.initial_state`).
    t_final : float
        Duration [s].
    settings : FastSettings
        The run's settings (:func:`servolab.data.layout.fast_settings`).
    model : Model
        The packed scenario (:func:`servolab.data.layout.pack`).
    loop : {"shared", "own"}
        The compiled loop that runs it (:func:`compiled`).

    Returns
    -------
    tuple
        ``(X, S, PSI, status, t_bad, i_bad, v_bad, n_redone)``: sampled states
        (n_out, n), signals (n_out, len(SIGNALS)), regressors (n_out, p); ``status``
        0 (ok), 1 (non-finite), 2 (a state beyond ``settings.bound``) with the time, state
        index and value where it happened; the number of steps redone for their error.
    """
    config = md.config_of(model)
    n, p = md.state_size(config.n_plant, config.p), config.p
    if x0.shape != (n,):
        raise ValueError(f"x0 has shape {x0.shape}; the state of this model has {n} entries")
    n_steps = int(round(t_final / settings.h))
    n_out = n_steps // settings.every + 1
    X = np.empty((n_out, n))
    S = np.empty((n_out, len(SIGNALS)))
    PSI = np.empty((n_out, p))
    bufs = np.empty((4, n))
    bufs[0] = x0
    compiled(config, loop)  # checks loop
    j, status, t_end, i_bad, v_bad, n_redone = march(
        n_steps, settings, model, Stores(X, S, PSI), work_arrays(n, p), bufs
    )
    mark_compiled("fast")
    if status:
        return X[:j], S[:j], PSI[:j], status, t_end, i_bad, v_bad, n_redone
    return X, S, PSI, 0, t_final, -1, 0.0, n_redone


def rk4_step(t, x, h, xnew, model) -> float:
    """One RK4 step of the closed loop from ``x`` into ``xnew``; returns its error estimate.

    The step of :func:`integrate` (without the projection split), for tests and studies
    of the integrator.
    """
    config = md.config_of(model)
    n = md.state_size(config.n_plant, config.p)
    if x.shape != (n,) or xnew.shape != (n,):
        raise ValueError(f"x and xnew must have shape ({n},), not {x.shape}, {xnew.shape}")
    return rk4_step_of(t, x, h, xnew, model, work_arrays(n, config.p), False)
