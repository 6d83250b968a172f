"""python-control blocks of the sampled-data loop: the digital controller, Levant's
differentiator and the plant behind a ZOH, a command delay, a voltage limit and an encoder.

Discrete-time ``ct.NonlinearIOSystem`` blocks (``dt`` = the period) whose update and
output functions call the same kernels as the sampled-data engine
(:mod:`servolab.engines.sampled`): :func:`servolab.engines.digital.controller_step`,
:func:`servolab.kernels.differentiator.differentiator_update` and
:func:`servolab.kernels.plant.zoh_step`.
"""

from __future__ import annotations

import math
from functools import partial

import control as ct
import numpy as np

from servolab.blocks import PARAMS
from servolab.blocks.iosys import BlockData, ServoBlock
from servolab.data import layout as md
from servolab.data.scenario import Scenario
from servolab.engines import digital
from servolab.errors import SimulationDiverged
from servolab.kernels import controllers as ck
from servolab.kernels import differentiator as dk
from servolab.kernels import loop as lp
from servolab.kernels import plant as pk
from servolab.kernels import rk4

#: The scenario fields the sampled controller and plant take as ``params``.
CONTROLLER_PARAMS = PARAMS["reference"] + PARAMS["estimator"] + PARAMS["controller"]
PLANT_PARAMS = PARAMS["plant"] + ("encoder_resolution",)


def _ctrl_eval(data: BlockData, t, x, u, params):
    m = data.packed(params, t).model
    xn = np.array(x, dtype=float)
    work = digital.work_arrays(int(m.ints[md.I_P]))
    cmd = digital.controller_step(
        float(t), float(u[0]), float(u[1]), math.nan, xn, data.settings["T"], m, work
    )
    return cmd, xn, work[-1]


def controller_update(data: BlockData, t, x, u, params) -> np.ndarray:
    """The digital controller's next state (:func:`servolab.engines.digital.controller_step`)."""
    return _ctrl_eval(data, t, x, u, params)[1]


def controller_output(data: BlockData, t, x, u, params) -> np.ndarray:
    """The digital controller's outputs ``[u, s, q_ref, theta_hat[i]]``."""
    cmd, _, sig = _ctrl_eval(data, t, x, u, params)
    i_th, i_ei = md.layout_offsets(0, int(data.packed(params, t).ints[md.I_P]))[4:]
    x = np.asarray(x, dtype=float)
    return np.concatenate([[cmd, sig[3], sig[0]], x[i_th:i_ei]])


def controller_block(
    sc: Scenario, period: float | None = None, name: str = "controller"
) -> ServoBlock:
    """The digital controller as a python-control system with ``dt = period``.

    Inputs ``q_meas`` (measured position [rad]) and ``qdot_hat`` (speed estimate [rad/s]);
    outputs ``u`` [V], ``s``, ``q_ref`` and ``theta_hat[i]``; states as
    :func:`servolab.data.layout.controller_state_names`. Its update and output call
    :func:`servolab.engines.digital.controller_step`. Params: those of the continuous
    reference, estimator and controller blocks (``CONTROLLER_PARAMS``).
    """
    T = digital.period_of(sc, period)
    p = sc.n_params
    data = BlockData(sc, CONTROLLER_PARAMS, T=T)
    return ServoBlock(
        partial(controller_update, data), partial(controller_output, data), data=data,
        inputs=["q_meas", "qdot_hat"],
        outputs=["u", "s", "q_ref"] + [f"theta_hat[{i}]" for i in range(p)],
        states=md.controller_state_names(sc), dt=T, name=name,
    )  # fmt: skip


def _diff_eval(t, x, u, params):
    z = np.array(x, dtype=float)
    v = dk.differentiator_update(
        z, float(u[0]), params["L"], params["lam"], params["T"], params["implicit"], np.empty(3)
    )
    return z, v


def differentiator_update(t, x, u, params) -> np.ndarray:
    """Levant's differentiator's next state."""
    return _diff_eval(t, x, u, params)[0]


def differentiator_output(t, x, u, params) -> np.ndarray:
    """Levant's differentiator's speed estimate ``[qdot_hat]``."""
    return np.array([_diff_eval(t, x, u, params)[1]])


def differentiator_block(
    period: float = digital.DEFAULT_PERIOD,
    gain: float = digital.DEFAULT_DIFF_GAIN,
    order: int = digital.DEFAULT_DIFF_ORDER,
    implicit: bool = True,
    name: str = "differentiator",
) -> ct.NonlinearIOSystem:
    """Levant's differentiator as a python-control system with ``dt = period``.

    Input ``q_meas`` [rad]; output ``qdot_hat`` [rad/s], the estimate at the sample time
    (:func:`servolab.kernels.differentiator.differentiator_update`; the implicit scheme
    has direct feedthrough); states ``z0, z1, z2``. Start them at ``[q(0), 0, 0]``.
    Params ``L`` [rad/s^2] (the bound of |q''|), ``lam`` (Levant's lambdas), ``T`` [s],
    ``implicit``.
    """
    return ct.nlsys(
        differentiator_update,
        differentiator_output,
        inputs=["q_meas"],
        outputs=["qdot_hat"],
        states=["z0", "z1", "z2"],
        dt=period,
        name=name,
        params={
            "L": float(gain),
            "lam": digital.diff_lambdas(order),
            "T": float(period),
            "implicit": bool(implicit) and order == 1,
        },
    )


def plant_update(data: BlockData, t, x, u, params) -> np.ndarray:
    """The sampled plant's next state: one period of (1)-(3) behind the ZOH and delay."""
    m = data.packed(params, t).model
    st = data.settings
    x = np.asarray(x, dtype=float)
    n, d = int(m.ints[md.I_NPLANT]), st["delay"]
    xp = np.array(x[:n], dtype=float)
    pipe = np.concatenate([[float(u[0])], x[n : n + d]])  # u[k], u[k-1], ... u[k-d]
    jumped = t >= m.epar[md.E_TJUMP]
    _check_bounded(t, "u", float(u[0]), st)
    u_plant = ck.saturate(float(pipe[d]), m.cpar[lp.C_ULIM])
    pk.zoh_step(xp, u_plant, st["T"], st["n_sub"], m.pp1 if jumped else m.pp0,
                int(m.ints[md.I_FRICTION]), m.fp1 if jumped else m.fp0,
                rk4.Stages(np.empty((4, n)), np.empty(n)))  # fmt: skip
    for name, v in zip(md.PLANT_STATES, xp, strict=False):
        _check_bounded(t, name, float(v), st)
    return np.concatenate([xp, pipe[:d]])


def _check_bounded(t, name: str, value: float, settings: dict) -> None:
    """Stop a diverging loop with one line, before its NaN trips python-control's
    "algebraic loop detected"."""
    bound = settings["bound"]
    if not abs(value) <= bound:  # also NaN
        raise SimulationDiverged(
            t, name, value,
            f"beyond divergence_bound={bound:g} in the loop sampled at T = {settings['T']:g} s: "
            "the scenario's gains must suit the sampled loop (the exp-* presets are tuned "
            "for it; the sim-* gains are for the continuous loop)",
        )  # fmt: skip


def plant_output(data: BlockData, t, x, u, params) -> np.ndarray:
    """The sampled plant's outputs ``[q_meas, q, qdot]`` (the encoder reading first)."""
    res = data.packed(params, t).scenario.encoder_resolution
    return np.array([pk.encoder_position(float(x[0]), res), x[0], x[1]])


def sampled_plant_block(
    sc: Scenario, period: float | None = None, substeps: int = 10, name: str = "plant"
) -> ServoBlock:
    """The continuous plant behind a ZOH, a command delay, a voltage limit and an encoder.

    Discrete python-control system with ``dt = period``: input ``u`` [V] (the command of
    this sample; it reaches the plant ``sc.delay_samples`` samples later, limited to
    ``u_limit``); outputs ``q_meas`` (encoder reading [rad]), ``q`` and ``qdot`` (true).
    Between samples the plant (1)-(3) is integrated with ``substeps`` RK4 steps. Params:
    the continuous plant's (``PLANT_PARAMS``, with ``encoder_resolution``
    [rad/count]) and ``u_limit`` [V].
    """
    T = digital.period_of(sc, period)
    states = list(md.PLANT_STATES[: md.n_plant(sc)])
    states += [f"u_pipe[{j + 1}]" for j in range(sc.delay_samples)]
    data = BlockData(sc, PLANT_PARAMS + ("u_limit",), T=T, n_sub=int(substeps),
                     delay=sc.delay_samples, bound=sc.divergence_bound)  # fmt: skip
    return ServoBlock(
        partial(plant_update, data), partial(plant_output, data), data=data,
        inputs=["u"], outputs=["q_meas", "q", "qdot"], states=states, dt=T, name=name,
    )  # fmt: skip


def sampled_closed_loop(
    sc: Scenario,
    period: float | None = None,
    substeps: int = 10,
    diff_gain: float = digital.DEFAULT_DIFF_GAIN,
    diff_order: int = digital.DEFAULT_DIFF_ORDER,
    diff_implicit: bool = True,
) -> ct.InterconnectedSystem:
    """Sampled plant, differentiator and discrete controller joined with ``interconnect``.

    Subsystems ``plant``, ``differentiator``, ``controller``; outputs ``q_meas``
    (encoder), ``q``, ``qdot`` (true), ``qdot_hat`` (estimate), ``u``, ``s``, ``q_ref``,
    ``theta_hat[i]`` (the names of :mod:`servolab.data.signal_names`). Simulate it with
    ``ct.input_output_response(sys, np.arange(n) * T, 0, x0)`` where ``x0`` is
    :func:`sampled_initial_state`. A loop that diverges (gains that do not suit the
    period, such as sim-a's at 100 Hz) stops with
    :class:`~servolab.errors.SimulationDiverged` saying so.
    """
    T = digital.period_of(sc, period)
    plant = sampled_plant_block(sc, T, substeps)
    diff = differentiator_block(T, diff_gain, diff_order, diff_implicit)
    ctrl = controller_block(sc, T)
    return ct.interconnect(
        [plant, diff, ctrl],
        connections=[
            ["differentiator.q_meas", "plant.q_meas"],
            ["controller.q_meas", "plant.q_meas"],
            ["controller.qdot_hat", "differentiator.qdot_hat"],
            ["plant.u", "controller.u"],
        ],
        inplist=[],
        outlist=[
            "plant.q_meas",
            "plant.q",
            "plant.qdot",
            "differentiator.qdot_hat",
            "controller.u",
            "controller.s",
            "controller.q_ref",
        ]
        + [f"controller.theta_hat[{i}]" for i in range(sc.n_params)],
        outputs=["q_meas", "q", "qdot", "qdot_hat", "u", "s", "q_ref"]
        + [f"theta_hat[{i}]" for i in range(sc.n_params)],
        dt=T,
        name="sampled_loop",
    )


def sampled_initial_state(sc: Scenario) -> np.ndarray:
    """Initial state of :func:`sampled_closed_loop` (plant, pipe, differentiator, controller)."""
    xp = np.concatenate([md.initial_plant_state(sc), np.zeros(sc.delay_samples)])
    z = np.array([pk.encoder_position(sc.q0, sc.encoder_resolution), 0.0, 0.0])
    return np.concatenate([xp, z, md.initial_controller_state(sc)])
