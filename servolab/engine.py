"""The fast engine: the kernels composed into one compiled closed-loop right-hand side.

The closed-loop state and the packed scenario (one :class:`~servolab.model.Model`) are
laid out by :mod:`servolab.model`. The loop is integrated with the classical fourth-
order Runge-Kutta method (:mod:`servolab.kernels.rk4`) on a fixed grid (step
``Scenario.rk4_step``, chosen by refinement: see ``benchmarks/convergence.py``), aligned
with the 1 ms hold of the measurement noise. A fixed grid suits this problem: the
plant's sgn(q_dot) friction and the held noise are discontinuous, where adaptive solvers
crawl, and the stiffest linear mode of the paper's runs (the filter pole -1/k = -1000
1/s) is well inside RK4's stability region at 2e-4 s. A step of the grid is redone in
sub-steps where it needs it (near q_dot = 0; where its embedded error estimate is above
``Scenario.rk4_tol``) and is split where theta_hat meets the bound of its projection:
see :func:`integrate`. Only the output samples are stored.

Speed: the right-hand side is inlined into the RK4 step with the kernels it calls (the
heavy laws beyond the paper stay calls: ``servolab._jit.CALLED_NOT_INLINED``), and the
loop (``_march``) works on borrowed views of its arrays
(``servolab._jit.borrow``), so that no view or call of the loop counts references.
``benchmarks/engines.py`` times it against a C program of the same loop.
"""

from __future__ import annotations

import math

import numpy as np

from servolab import model as md
from servolab._jit import borrow, engine_function, inlined_engine_function, kernel
from servolab.kernels import controllers as ck
from servolab.kernels import laws as lk
from servolab.kernels import loop as lp
from servolab.kernels import plant as pk
from servolab.kernels import reference as rk
from servolab.kernels import rk4

#: Columns of the per-sample signal array returned by :func:`integrate`.
SIGNALS = ("q_ref", "q_meas", "e1", "s", "u")


@kernel
def loop_signals(t, t_hold, x, model, psi):
    """Reference, measured position (with held noise) and the controller's output.

    ``model`` is a :class:`~servolab.model.Model`. Held (piecewise-constant) inputs, the measurement
    noise and the parameter jump, are read at ``t_hold``: the start of the integration
    step, so that every stage of a step sees the same held value (steps are aligned with
    the hold grid). Fills ``psi`` with the regressor at the applied input and returns
    ``(xd, q_meas, e1, s, u)``.
    """
    ints, cpar, epar, pp0, pp1, fp0, fp1, beta, centers, widths, gamma, target, noise = model
    n_plant, p = ints[md.I_NPLANT], ints[md.I_P]
    o_th, o_ei = md.offsets(n_plant, p)[4:]
    e = epar
    xd, xd_dot, xd_ddot = rk.sine_reference(t, e[md.E_REF_A], e[md.E_REF_W], e[md.E_REF_OFF])
    q_meas = x[0] + pk.held_sample(t_hold, noise, epar[md.E_NOISE_DT])
    e1, e2, s, u = lp.control_output(
        ints[md.I_CTRL], q_meas, x[1], xd, xd_dot, xd_ddot, x[o_th:o_ei], x[o_ei],
        ints[md.I_BASIS], beta, centers, widths, cpar, psi,
    )  # fmt: skip
    return xd, q_meas, e1, s, u


@inlined_engine_function
def closed_loop_rate(t, t_hold, x, dx, model, psi, H1):
    """Closed-loop derivative: controller, plant (1)-(3), filter bank (13)-(14), law.

    ``t_hold`` is the time at which held inputs are read (see :func:`loop_signals`).
    """
    ints, cpar, epar, pp0, pp1, fp0, fp1, beta, centers, widths, gamma, target, noise = model
    n_plant, p = ints[md.I_NPLANT], ints[md.I_P]
    xd, q_meas, e1, s, u = loop_signals(t, t_hold, x, model, psi)
    jumped = t_hold >= epar[md.E_TJUMP]
    pk.plant_rate(x[:n_plant], u, pp1 if jumped else pp0, ints[md.I_FRICTION],
                  fp1 if jumped else fp0, dx[:n_plant])  # fmt: skip
    o, i_pf, i_p1, i_q1, i_th, i_ei = md.offsets(n_plant, p)
    P1 = x[i_p1:i_q1].reshape((p, p))
    Q1 = x[i_q1:i_th]
    dx[o] = lp.filter_bank_rates(
        x[1], psi, x[o], x[i_pf:i_p1], P1, Q1, epar[md.E_K], epar[md.E_L], dx[i_pf:i_p1],
        dx[i_p1:i_q1].reshape((p, p)), dx[i_q1:i_th],
    )  # fmt: skip
    lp.estimator_rate(
        ints[md.I_LAW], gamma, psi, s, epar[md.E_KAPPA], x[i_th : i_th + p], target, P1, Q1,
        x[i_pf:i_p1], dx[o], epar[md.E_DELTA], ints[md.I_PROJECTION] != 0, epar[md.E_THMIN], H1,
        dx[i_th : i_th + p],
    )  # fmt: skip
    dx[i_ei] = -e1 if ints[md.I_CTRL] == ck.PID else 0.0


@engine_function
def rk4_step(t, x, h, xnew, model, work):
    """One classical Runge-Kutta step of :func:`closed_loop_rate` from ``x`` into ``xnew``.

    Returns an estimate of the step's local error, free of charge: the midpoint solution
    ``x + h k2`` shares the stages and is second-order, so ``h/6 (k1 - 4 k2 + 2 k3 + k4)``
    (RK4 minus midpoint) is its local error, O(h^3). The estimate is the largest entry of
    it over the plant and Theta_hat, each relative to ``1 + |x_i|``: the signals a run
    reports. It is conservative: RK4's own error is smaller by a factor O(h).

    ``work`` = (psi, H1, k, xs) are preallocated buffers, ``k`` of shape (4, n): the
    stage rates of :func:`servolab.kernels.rk4.rk4_stage`.
    """
    psi, H1, k, xs = work
    for stage in range(4):
        xe = x if stage == 0 else xs
        closed_loop_rate(rk4.rk4_time(t, h, stage), t, xe, k[stage], model, psi, H1)
        rk4.rk4_stage(stage, x, h, k, xs, xnew)
    n_plant, p = model.ints[md.I_NPLANT], model.ints[md.I_P]
    i_th = md.theta_offset(n_plant, p)
    err = 0.0
    for i in range(n_plant + p):
        j = i if i < n_plant else i_th + i - n_plant
        e = abs(k[0, j] - 4.0 * k[1, j] + 2.0 * k[2, j] + k[3, j]) / (1.0 + abs(x[j]))
        if not e <= err:  # a NaN wins too
            err = e
    return h / 6.0 * err


#: Splits of one step at the projection bound before the rest of it is clamped.
MAX_SPLITS = 3
#: Most sub-steps a step is redone in when its error estimate is above the tolerance.
MAX_SUBSTEPS = 64


@engine_function
def projected_step(t, x, h, xnew, model, work, xa):
    """:func:`rk4_step` that stops where theta_hat[-1] meets the bound of its projection.

    With the projection on, the exact solution slides along theta_hat[-1] = theta_min
    once it reaches it, but a whole step that crosses the bound ends below it (the
    rate is clamped only at the bound, :func:`~servolab.kernels.laws.project_lower`),
    and it would stay there: a floor that depends on the step. So a step that
    crosses is split where it crosses (linear interpolation, up to ``MAX_SPLITS``
    times), the estimate is put on the bound there
    (:func:`~servolab.kernels.laws.project_sample`) and the step goes on from it.
    ``xa`` is a work buffer.

    Returns the error estimate of the whole step (:func:`rk4_step`).
    """
    err = rk4_step(t, x, h, xnew, model, work)
    ints, epar = model.ints, model.epar
    if ints[md.I_PROJECTION] == 0:
        return err
    n_plant, p = ints[md.I_NPLANT], ints[md.I_P]
    i_th = md.theta_offset(n_plant, p)
    k = i_th + p - 1
    bound = epar[md.E_THMIN]
    if xnew[k] >= bound:
        return err
    xa[:] = x
    done = 0.0
    for _ in range(MAX_SPLITS):
        if xa[k] <= bound:
            break
        part = (h - done) * (xa[k] - bound) / (xa[k] - xnew[k])
        rk4_step(t + done, xa, part, xnew, model, work)
        lk.project_sample(xnew[i_th : i_th + p], p - 1, bound)
        done += part
        xa[:] = xnew
        rk4_step(t + done, xa, h - done, xnew, model, work)
        if xnew[k] >= bound:
            return err
    lk.project_sample(xnew[i_th : i_th + p], p - 1, bound)
    return err


@engine_function
def integrate(x0, t_final, h, every, bound, band, n_sub, tol, model):
    """RK4 of :func:`closed_loop_rate` on a fixed grid, storing every ``every``-th step.

    Each step of the grid is one RK4 step unless it is redone as sub-steps (the held
    inputs stay on the grid):

    - ``n_sub`` sub-steps where it starts or ends with |q_dot| < ``band``, or q_dot
      changes sign across it: there the plant's sgn(q_dot) friction jumps and
      tanh(b3 q_dot) of the regressor is steep (see ``benchmarks/convergence.py``);
    - ``ceil((err / tol)^(1/3))`` sub-steps (at most ``MAX_SUBSTEPS``) where its error
      estimate ``err`` (:func:`rk4_step`) is above ``tol``: where the loop is locally
      much faster than the grid, as when an estimate of theta drifts onto its
      projection bound and the control becomes large.

    A step that crosses the projection bound is split there (:func:`projected_step`).

    Returns
    -------
    tuple
        ``(X, S, PSI, status, t_bad, i_bad, v_bad, n_redone)``: sampled states
        (n_out, n), signals (n_out, len(SIGNALS)), regressors (n_out, p); ``status``
        0 (ok), 1 (non-finite), 2 (a state beyond ``bound``) with the time, state index
        and value where it happened; the number of steps redone for their error.
    """
    n = x0.shape[0]
    p = model.ints[md.I_P]
    n_steps = int(round(t_final / h))
    n_out = n_steps // every + 1
    X = np.empty((n_out, n))
    S = np.empty((n_out, 5))
    PSI = np.empty((n_out, p))
    work = (np.empty(p), np.empty(p), np.empty((4, n)), np.empty(n))
    bufs = np.empty((4, n))
    bufs[0] = x0
    j, status, t_end, i_bad, v_bad, n_redone = _march(
        n_steps, h, every, bound, band, n_sub, tol, model, X, S, PSI, work, bufs
    )
    if status:
        return X[:j], S[:j], PSI[:j], status, t_end, i_bad, v_bad, n_redone
    return X, S, PSI, 0, t_final, -1, 0.0, n_redone


@engine_function
def _borrowed_model(model):
    """``model`` with every array borrowed (``servolab._jit.borrow``)."""
    return md.Model(
        borrow(model.ints), borrow(model.cpar), borrow(model.epar), borrow(model.pp0),
        borrow(model.pp1), borrow(model.fp0), borrow(model.fp1), borrow(model.beta),
        borrow(model.centers), borrow(model.widths), borrow(model.gamma),
        borrow(model.target), borrow(model.noise),
    )  # fmt: skip


@engine_function
def _march(n_steps, h, every, bound, band, n_sub, tol, model_in, X_in, S_in, PSI_in, work_in,
           bufs_in):  # fmt: skip
    """The loop of :func:`integrate`, on borrowed views of its arguments.

    The caller owns every array (and holds it for the call): here they are borrowed
    (``servolab._jit.borrow``), so that the millions of views and calls of the loop
    count no references. ``bufs_in`` is (4, n): the state (row 0, holding x0) and three
    work states. Returns ``(samples stored, status, time, index, value, n_redone)``.
    """
    model = _borrowed_model(model_in)
    X, S, PSI = borrow(X_in), borrow(S_in), borrow(PSI_in)
    work = (borrow(work_in[0]), borrow(work_in[1]), borrow(work_in[2]), borrow(work_in[3]))
    bufs = borrow(bufs_in)
    x, xn, xm, xa = bufs[0], bufs[1], bufs[2], bufs[3]
    psi = work[0]
    n = x.shape[0]
    n_redone = 0
    j = 0
    for step in range(n_steps + 1):
        t = step * h
        if step % every == 0:
            xd, q_meas, e1, s, u = loop_signals(t, t, x, model, psi)
            X[j] = x
            S[j, 0], S[j, 1], S[j, 2], S[j, 3], S[j, 4] = xd, q_meas, e1, s, u
            PSI[j] = psi
            j += 1
        if step == n_steps:
            break
        err = projected_step(t, x, h, xn, model, work, xa)
        m_sub = 1
        if n_sub > 1 and (abs(x[1]) < band or abs(xn[1]) < band or x[1] * xn[1] < 0.0):
            m_sub = n_sub
        if not err <= tol:
            n_redone += 1
            m_err = MAX_SUBSTEPS
            if err < tol * MAX_SUBSTEPS**3:
                m_err = int(math.ceil((err / tol) ** (1.0 / 3.0)))
            m_sub = max(m_sub, m_err)
        if m_sub > 1:
            xm[:] = x
            hs = h / m_sub
            for m in range(m_sub):
                projected_step(t + m * hs, xm, hs, xn, model, work, xa)
                xm[:] = xn
        for i in range(n):
            v = xn[i]
            x[i] = v
            if not math.isfinite(v):
                return j, 1, t + h, i, v, n_redone
            if abs(v) > bound:
                return j, 2, t + h, i, v, n_redone
    return j, 0, 0.0, -1, 0.0, n_redone


#: The engine's compiled entry points (``servolab._jit.announce_first_use``).
COMPILED = (integrate, _march)
