"""python-control blocks of the closed loop, joined by name with ``ct.interconnect``.

Each function returns a ``ct.NonlinearIOSystem`` whose update and output functions
unpack python-control's ``params`` dict and call the kernels; none restates the maths.
Signals (SI units)::

    reference  -> q_ref, qd_ref, qdd_ref
    plant      u -> q, qdot                          (q is the measured position)
    controller q, qdot, q_ref, qd_ref, qdd_ref, theta_hat[i] -> u, s
    filters    q, qdot, u -> psi[i], psi_f[i], P1[k], Q1[i], y_f   (P1 row major, k = i p + j)
    estimator  s, psi[i], psi_f[i], P1[k], Q1[i], y_f -> theta_hat[i]

Any block can be replaced by a user's own system with the same signal names, e.g.
``ct.interconnect([my_controller, sl.blocks.plant(), ...], ...)``.

python-control merges the ``params`` of all blocks of an interconnection (and lets the
merged values override each block's own), so every key below is either unique to one
block or shared with the same meaning (the basis settings of filters and controller).
"""

from __future__ import annotations

import control as ct
import numpy as np

from servolab import engine
from servolab.kernels import controllers as ck
from servolab.kernels import filters as fk
from servolab.kernels import friction as frk
from servolab.kernels import laws as lk
from servolab.kernels import loop as lp
from servolab.kernels import plant as pk
from servolab.kernels import reference as rk
from servolab.kernels import regressor as xk
from servolab.params import Scenario
from servolab.scenarios import get as _get

SUBSYSTEMS = ("reference", "plant", "filters", "estimator", "controller")


def _default(sc: Scenario | None) -> Scenario:
    return _get("sim-a") if sc is None else sc


def _vec(name: str, n: int) -> list[str]:
    return [f"{name}[{i}]" for i in range(n)]


def _basis_params(sc: Scenario) -> dict:
    return {
        "basis": xk.CODES[sc.basis],
        "beta": np.asarray(sc.beta, dtype=float),
        "centers": np.asarray(sc.rbf_centers, dtype=float).reshape(-1, 2),
        "widths": np.asarray(sc.rbf_widths, dtype=float),
    }


# -- reference ------------------------------------------------------------------------
def _reference_output(t, x, u, params):
    return rk.sine_reference(t, params["ref_amplitude"], params["ref_omega"], params["ref_offset"])


def reference(sc: Scenario | None = None, name: str = "reference") -> ct.NonlinearIOSystem:
    """Static block: the desired trajectory and its two derivatives."""
    sc = _default(sc)
    return ct.nlsys(
        None,
        _reference_output,
        inputs=[],
        outputs=["q_ref", "qd_ref", "qdd_ref"],
        name=name,
        params={
            "ref_amplitude": sc.ref_amplitude,
            "ref_omega": sc.ref_omega,
            "ref_offset": sc.ref_offset,
        },
    )


# -- plant ----------------------------------------------------------------------------
def _plant_update(t, x, u, params):
    jumped = t >= params["jump_time"]
    dx = np.empty(x.shape[0])
    pk.plant_rate(
        x,
        float(u[0]),
        params["pp_jump"] if jumped else params["pp"],
        params["friction"],
        params["fp_jump"] if jumped else params["fp"],
        dx,
    )
    return dx


def _plant_output(t, x, u, params):
    return np.array([x[0] + pk.held_sample(t, params["noise"], params["noise_dt"]), x[1]])


def plant(sc: Scenario | None = None, name: str = "plant") -> ct.NonlinearIOSystem:
    """The turntable servo (3) (or (1) when ``sc.La > 0``); input ``u`` [V].

    Outputs ``q`` [rad] (measured: with the scenario's held noise) and ``qdot`` [rad/s].
    The parameter jump of section V-B happens at ``params['jump_time']``.
    """
    sc = _default(sc)
    states = ["q", "qdot"] + (["i_a"] if sc.has_armature else [])
    return ct.nlsys(
        _plant_update,
        _plant_output,
        inputs=["u"],
        outputs=["q", "qdot"],
        states=states,
        name=name,
        params={
            "pp": sc.plant_array(),
            "pp_jump": sc.plant_array(after_jump=True),
            "fp": sc.friction_array(),
            "fp_jump": sc.friction_array(after_jump=True),
            "friction": frk.CODES[sc.friction],
            "jump_time": sc.jump_time,
            "noise": engine.noise_samples(sc),
            "noise_dt": sc.noise_dt,
        },
    )


# -- filters --------------------------------------------------------------------------
def _split_filters(x, p):
    return x[0], x[1 : 1 + p], x[1 + p : 1 + p + p * p].reshape(p, p), x[1 + p + p * p :]


def regressor_of(u, params):
    """Psi (12) from the filters block's inputs ``[q, qdot, u]`` and its params."""
    p = params["p"]
    psi = np.empty(p)
    xk.regressor(
        float(u[0]),
        float(u[1]),
        float(u[2]),
        params["basis"],
        params["beta"],
        params["centers"],
        params["widths"],
        psi,
    )
    return psi


def _filters_update(t, x, u, params):
    p = params["p"]
    x2f, psif, P1, Q1 = _split_filters(x, p)
    dx = np.empty(x.shape[0])
    dP1 = np.empty((p, p))
    dQ1 = np.empty(p)
    dpsif = np.empty(p)
    dx[0] = lp.filter_bank_rates(
        float(u[1]),
        regressor_of(u, params),
        x2f,
        psif,
        P1,
        Q1,
        params["k"],
        params["l"],
        dpsif,
        dP1,
        dQ1,
    )
    dx[1 : 1 + p], dx[1 + p : 1 + p + p * p], dx[1 + p + p * p :] = dpsif, dP1.ravel(), dQ1
    return dx


def _filters_output(t, x, u, params):
    y_f = fk.lowpass_rate(float(u[1]), float(x[0]), params["k"])  # x2f' of (13)
    return np.concatenate([regressor_of(u, params), x[1:], [y_f]])


def filters(sc: Scenario | None = None, name: str = "filters") -> ct.NonlinearIOSystem:
    """Regressor (12), filters (13) and P1, Q1 (14); inputs q, qdot, u.

    States ``x2f``, ``psi_f[i]``, ``P1[k]``, ``Q1[i]`` (all zero at t = 0 in the paper);
    outputs ``psi[i]`` (unfiltered, for the gradient part of the laws), ``P1[k]`` and
    ``Q1[i]``.
    """
    sc = _default(sc)
    p = sc.n_params
    return ct.nlsys(
        _filters_update,
        _filters_output,
        inputs=["q", "qdot", "u"],
        outputs=_vec("psi", p) + _vec("psi_f", p) + _vec("P1", p * p) + _vec("Q1", p) + ["y_f"],
        states=["x2f"] + _vec("psi_f", p) + _vec("P1", p * p) + _vec("Q1", p),
        name=name,
        params={"p": p, "k": sc.k, "l": sc.l, **_basis_params(sc)},
    )


# -- estimator ------------------------------------------------------------------------
def _estimator_update(t, x, u, params):
    p = x.shape[0]
    psi, psif, P1, Q1, yf = _split_estimator_inputs(u, p)
    out = np.empty(p)
    lp.estimator_rate(
        params["law"],
        params["gamma"],
        psi,
        float(u[0]),
        params["kappa"],
        x,
        params["target"],
        P1,
        Q1,
        psif,
        yf,
        params["ft_delta"],
        params["projection"],
        params["theta_min"],
        np.empty(p),
        out,
    )
    return out


def _split_estimator_inputs(u, p):
    """``[s, psi, psi_f, P1, Q1, y_f]`` -> (psi, psi_f, P1, Q1, y_f) as contiguous arrays."""
    c = np.ascontiguousarray
    return (
        c(u[1 : 1 + p]),
        c(u[1 + p : 1 + 2 * p]),
        c(u[1 + 2 * p : 1 + 2 * p + p * p]).reshape(p, p),
        c(u[1 + 2 * p + p * p : 1 + 3 * p + p * p]),
        float(u[-1]),
    )


def estimator(sc: Scenario | None = None, name: str = "estimator") -> ct.NonlinearIOSystem:
    """The adaptive law (``sc.law``): states and outputs ``theta_hat[i]``."""
    sc = _default(sc)
    p = sc.n_params
    return ct.nlsys(
        _estimator_update,
        None,
        inputs=["s"]
        + _vec("psi", p)
        + _vec("psi_f", p)
        + _vec("P1", p * p)
        + _vec("Q1", p)
        + ["y_f"],
        outputs=_vec("theta_hat", p),
        states=_vec("theta_hat", p),
        name=name,
        params={
            "law": lk.CODES[sc.law],
            "gamma": sc.gamma_matrix,
            "kappa": sc.kappa,
            "target": sc.leakage_target,
            "ft_delta": sc.ft_delta,
            "projection": bool(sc.projection),
            "theta_min": sc.theta_min,
        },
    )


# -- controller -----------------------------------------------------------------------
def _controller_signals(x, u, params):
    e_int = float(x[0]) if x.shape[0] else 0.0
    psi = np.empty(u.shape[0] - 5)
    return lp.control_output(
        params["controller"],
        float(u[0]),
        float(u[1]),
        float(u[2]),
        float(u[3]),
        float(u[4]),
        np.ascontiguousarray(u[5:]),
        e_int,
        params["basis"],
        params["beta"],
        params["centers"],
        params["widths"],
        params["cpar"],
        psi,
    )


def _controller_output(t, x, u, params):
    e1, e2, s, uu = _controller_signals(x, u, params)
    return np.array([uu, s])


def _controller_update(t, x, u, params):
    e1, e2, s, uu = _controller_signals(x, u, params)
    return np.array([-e1])


def controller(sc: Scenario | None = None, name: str = "controller") -> ct.NonlinearIOSystem:
    """Control (10), (30) or the PID (``sc.controller_name``); outputs ``u`` and ``s``.

    The PID carries the integral of the error as its state ``e_int``; (10) and (30) are
    static.
    """
    sc = _default(sc)
    p = sc.n_params
    code = ck.CODES[sc.controller_name]
    is_pid = code == ck.PID
    stateful = {"states": ["e_int"]} if is_pid else {}  # static blocks take no states=
    return ct.nlsys(
        _controller_update if is_pid else None,
        _controller_output,
        inputs=["q", "qdot", "q_ref", "qd_ref", "qdd_ref"] + _vec("theta_hat", p),
        outputs=["u", "s"],
        name=name,
        **stateful,
        params={"controller": code, "cpar": engine.controller_array(sc), **_basis_params(sc)},
    )


def state_permutation(sc: Scenario) -> np.ndarray:
    """Indices into the fast engine's state layout, in :func:`closed_loop`'s state order.

    ``x_blocks = x_fast[state_permutation(sc)]``.
    """
    p, n_plant = sc.n_params, (3 if sc.has_armature else 2)
    lay = engine.state_layout(n_plant, p)
    idx = np.arange(n_plant + 2 + 3 * p + p * p)
    # reference (no state), plant, filters (x2f, psi_f, P1, Q1), estimator, controller
    groups = ["plant", "x2f", "psi_f", "P1", "Q1", "theta_hat"]
    groups += ["e_int"] if sc.controller_name == "pid" else []
    return np.concatenate([idx[lay[g]] for g in groups])


def initial_state(sc: Scenario | None = None) -> np.ndarray:
    """The paper's initial state of :func:`closed_loop` (x(0), Theta_hat(0), zero filters).

    Pass it as ``initial_state`` to ``ct.input_output_response(closed_loop(sc), ...)``.
    """
    sc = _default(sc)
    return engine.initial_state(sc)[state_permutation(sc)]


def closed_loop(
    sc: Scenario | None = None, **replacements: ct.NonlinearIOSystem
) -> ct.InterconnectedSystem:
    """The closed loop of ``sc`` as one ``ct.InterconnectedSystem``.

    Subsystems are named ``'reference'``, ``'plant'``, ``'filters'``, ``'estimator'``,
    ``'controller'`` and joined by signal name. Pass a replacement by keyword (e.g.
    ``closed_loop(sc, controller=my_block)``) to swap a block for your own with the
    same signal names. Outputs: ``q``, ``qdot``, ``q_ref``, ``u``, ``s``,
    ``theta_hat[i]``.
    """
    sc = _default(sc)
    unknown = sorted(set(replacements) - set(SUBSYSTEMS))
    if unknown:
        raise ValueError(f"unknown block(s) {unknown}; blocks are {list(SUBSYSTEMS)}")
    makers = {
        "reference": reference,
        "plant": plant,
        "filters": filters,
        "estimator": estimator,
        "controller": controller,
    }
    syslist = [replacements.get(n) or makers[n](sc) for n in SUBSYSTEMS]
    p = sc.n_params
    outputs = ["q", "qdot", "q_ref", "u", "s"] + _vec("theta_hat", p)
    return ct.interconnect(
        syslist, inplist=[], outlist=outputs, outputs=outputs, name=f"closed_loop[{sc.name}]"
    )
