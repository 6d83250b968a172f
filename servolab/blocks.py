"""python-control blocks of the closed loop, joined by name with ``ct.interconnect``.

Each function returns a ``ct.NonlinearIOSystem`` whose update and output functions read
the block's ``params`` and call the kernels; none restates the maths. Signals (SI
units; every name as in :data:`servolab.signals.SIGNALS`, shared with the closed loop,
``Result`` and ``Result.to_timeresponse``)::

    reference  -> q_ref, qd_ref, qdd_ref
    plant      u[, Td][, noise] -> q, qdot, q_meas      (q true, q_meas measured)
    controller q_meas, qdot, q_ref, qd_ref, qdd_ref, theta_hat[i] -> u, s
    filters    q_meas, qdot, u -> psi[i], psi_f[i], P1[i,j], Q1[i], y_f
    estimator  s, psi[i], psi_f[i], P1[i,j], Q1[i], y_f -> theta_hat[i]

Any block can be replaced by a user's own system with the same signal names, e.g.
``ct.interconnect([my_controller, sl.blocks.plant(), ...], ...)``.

**Parameters.** A block's ``params`` are the scenario's values under their field names (the paper's
symbols: ``J``, ``KE``, ``KT``, ``Ra``, ``Tl``, ``Tc``, ``B``, ``beta``, ``Lambda``,
``k1``, ``k2``, ``k``, ``l``, ``kappa``, ``gamma``, ``theta0``, ...; :data:`PARAMS`
lists them per block, ``book/api.md`` with units). As in python-control, a value can be
overridden per call, ``ct.input_output_response(sys, T, U, X0, params={"J": 0.125})``,
or per interconnection, ``ct.interconnect(..., params=...)``; python-control merges the
params of every block, and a key means the same in every block that has it. A new value
is validated as a :class:`~servolab.params.Scenario` field would be (a bad one raises
:class:`~servolab.errors.ScenarioError`), and the scenario is packed once per simulation
(:mod:`servolab.model`), not at every call of the right-hand side. A key that no block
of a servolab block or closed loop knows raises :class:`~servolab.errors.ScenarioError`
naming it; in your own ``ct.interconnect`` (where python-control hands every block the
keys of all of them) such a key warns, and :func:`check_params` raises.
What sets the size of a block (the basis and its RBF centres, the controller, the
armature model ``La > 0``) is fixed when the block is built: pass it to
:func:`servolab.scenarios.get`.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import control as ct
import numpy as np

from servolab import model as md
from servolab._jit import kernel
from servolab.errors import ScenarioError
from servolab.iosys import SGN_BAND, ServoBlock, ServoLoop, known_params, unknown_params_message
from servolab.iosys import block_model as _model
from servolab.iosys import block_scalars as _scalars
from servolab.kernels import controllers as ck
from servolab.kernels import filters as fk
from servolab.kernels import laws as lk
from servolab.kernels import loop as lp
from servolab.kernels import plant as pk
from servolab.kernels import reference as rk
from servolab.kernels import regressor as xk
from servolab.params import Scenario
from servolab.scenarios import get as _get
from servolab.signals import matrix as _mat
from servolab.signals import vector as _vec

SUBSYSTEMS = ("reference", "plant", "filters", "estimator", "controller")
#: The scenario fields each block takes as ``params``.
PARAMS = {
    "reference": ("ref_amplitude", "ref_omega", "ref_offset"),
    "plant": (
        "J", "KE", "KT", "Ra", "Tl", "Td", "friction", "Tc", "B", "Ts", "vs",
        "friction_width", "plant_alpha", "beta", "ripple_amplitude", "ripple_periods",
        "jump_time", "jump", "noise_amplitude", "noise_dt", "seed",
    ),
    "filters": ("k", "l", "beta", "rbf_widths"),
    "estimator": (
        "law", "gamma", "kappa", "theta0", "sigma_target", "ft_delta", "projection",
        "theta_min",
    ),
    "controller": (
        "Lambda", "k1", "k2", "switch_width", "theta_floor", "kp", "ki", "kd", "u_limit",
        "beta", "rbf_widths",
    ),
}  # fmt: skip
#: Signals ``closed_loop(sc, inputs=...)`` can take from outside.
LOOP_INPUTS = ("q_ref", "qd_ref", "qdd_ref", "Td", "noise")
#: Friction width [rad/s] of a plant block built for your own loop (see :func:`plant`).
BLOCK_FRICTION_WIDTH = 1e-3


def _default(sc: Scenario | None) -> Scenario:
    return _get("sim-a") if sc is None else sc


def _bundle(params, make):
    """``make(model)`` (:func:`servolab.model.law_gains`, ``control_settings``) of the
    block's packed scenario as a plain tuple (see :func:`_filter_bank_rates`),
    remembered in ``params`` while that scenario stays."""
    m = _model(params)
    key = f"_bundle_{make.__name__}"
    last = params.get(key)
    if last is None or last[0] is not m:
        last = params[key] = (m, tuple(make(m)))
    return last[1]


# -- the kernels the blocks call, with their bundles as plain tuples -------------------
# numba types a NamedTuple argument from Python about ten times slower than a plain
# tuple (a plain one is typed in C), and a block's function runs at every evaluation of
# the right-hand side: the blocks hand the bundles over as plain tuples, in the order of
# their fields, and these name them again in compiled code.
@kernel
def _filter_bank_rates(qdot, psi, x2f, f, k, l, rate):  # noqa: E741 - the paper's symbol
    """:func:`servolab.kernels.loop.filter_bank_rates` with ``f`` and ``rate`` as plain
    tuples of :class:`~servolab.kernels.filters.Filters`' fields."""
    return lp.filter_bank_rates(qdot, psi, x2f, fk.Filters(*f), k, l, fk.Filters(*rate))


@kernel
def _estimator_rate(law, projection, gains, signals, theta_hat, out):
    """:func:`servolab.kernels.loop.estimator_rate` with ``gains`` and ``signals`` as
    plain tuples (``signals[2]`` too) of :class:`~servolab.kernels.laws.LawGains`' and
    :class:`~servolab.kernels.laws.LawSignals`' fields."""
    psi, s, f, yf, H1 = signals
    sig = lk.LawSignals(psi, s, fk.Filters(*f), yf, H1)
    lp.estimator_rate(law, projection, lk.LawGains(*gains), sig, theta_hat, out)


@kernel
def _control_output(ctrl, basis, y, ref, theta_hat, e_int, settings, psi):
    """:func:`servolab.kernels.loop.control_output` with ``y``, ``ref`` and ``settings``
    as plain tuples of their bundles' fields."""
    states = lp.ControllerStates(theta_hat, e_int)
    return lp.control_output(ctrl, basis, lp.Measured(*y), rk.Reference(*ref), states,
                             lp.ControlSettings(*settings), psi)  # fmt: skip


# -- reference ------------------------------------------------------------------------
def _reference_output(t, x, u, params):
    e = _scalars(params)[1]
    return np.array(rk.sine_reference(float(t), e[md.E_REF_A], e[md.E_REF_W], e[md.E_REF_OFF]))


def reference(sc: Scenario | None = None, name: str = "reference") -> ServoBlock:
    """Static block: the desired trajectory x_d and its two derivatives.

    Outputs ``q_ref`` [rad], ``qd_ref`` [rad/s], ``qdd_ref`` [rad/s^2];
    params ``ref_amplitude`` [rad], ``ref_omega`` [rad/s], ``ref_offset`` [rad].
    """
    return ServoBlock(None, _reference_output, scenario=_default(sc),
                      fields=PARAMS["reference"], inputs=[],
                      outputs=["q_ref", "qd_ref", "qdd_ref"], name=name)  # fmt: skip


# -- plant ----------------------------------------------------------------------------
def _plant_arrays(t, u, params):
    """The plant and friction arrays at ``t`` (the jump), with the ``Td`` input added."""
    m = _model(params)
    ints, e = _scalars(params)
    jumped = t >= e[md.E_TJUMP]
    pp = m.pp1 if jumped else m.pp0
    if params["_td_input"] is not None:
        pp = pp.copy()
        pp[pk.TD] += float(u[params["_td_input"]])
    return pp, m.fp1 if jumped else m.fp0, ints[md.I_FRICTION]


def _plant_update(t, x, u, params):
    pp, fp, code = _plant_arrays(t, u, params)
    dx = np.empty(x.shape[0])
    pk.plant_rate(x, float(u[0]), pp, code, fp, dx)
    return dx


def _plant_output(t, x, u, params):
    m = _model(params)
    q_meas = float(x[0])
    if m.noise.size:
        q_meas += pk.held_sample(float(t), m.noise, _scalars(params)[1][md.E_NOISE_DT])
    if params["_noise_input"] is not None:
        q_meas += float(u[params["_noise_input"]])
    return np.array([x[0], x[1], q_meas][: params["_n_out"]])


def plant(
    sc: Scenario | None = None,
    name: str = "plant",
    *,
    inputs: Sequence[str] = ("u",),
    friction_width: float | None = None,
    measured: bool = True,
) -> ServoBlock:
    """The turntable servo (3) (or (1) when ``sc.La > 0``).

    Parameters
    ----------
    sc : Scenario, optional
        Default the paper's sim-a.
    name : str
        The block's name.
    inputs : sequence of str
        ``"u"`` [V] and optionally ``"Td"``, a disturbance torque [N m] added to the
        scenario's constant ``Td``, and ``"noise"`` [rad], added to the measured ``q``.
    friction_width : float, optional
        Width w [rad/s] of the plant's sgn(qdot) as tanh(qdot / w). Default: the
        scenario's own when it is > 0, else :data:`BLOCK_FRICTION_WIDTH` = 1e-3: a plant
        you build, ``plant()`` or ``plant(sc)``, is smooth; ``friction_width=0`` gives the
        exact sgn of the paper's presets (which :func:`closed_loop` keeps). The exact sgn
        makes python-control's adaptive solvers crawl wherever the table sticks: a
        set-point loop around it (a PD, 2 s to 0.5 rad) took 134 s with RK45; smooth, it
        takes about a second.
    measured : bool
        Whether the block has the output ``q_meas``, which the controller and filters
        blocks read (default True). ``measured=False`` (without the ``noise`` input) spares
        a loop of your own that reads only ``q`` python-control's "unused output" warning.
        With w = 1e-3 the friction is within 0.1 % of Tc once |qdot| > 4e-3 rad/s; the
        price is a creep of a stuck table at |qdot| = w atanh(F / Tc) < w for a net
        torque |F| < Tc, and, in the paper's runs, changes of Theta_hat(15) up to 1e-2
        (measured with the fast engine; 1.6e-4 with w = 1e-4): use it for your own
        loops, not to reproduce the paper.

    Notes
    -----
    Outputs ``q`` [rad] and ``qdot`` [rad/s] (true) and ``q_meas`` [rad] (measured: with
    the scenario's held noise and the ``noise`` input; see ``measured``); states ``q``,
    ``qdot`` (and ``i_a`` [A]). The parameter jump of section V-B happens at
    ``jump_time``. Params: ``J`` [kg m^2], ``KE`` [V s/rad], ``KT`` [N m/A],
    ``Ra`` [ohm], ``Tl``, ``Td``, ``Tc``, ``Ts`` [N m], ``B`` [N m s/rad], ``vs``,
    ``friction_width`` [rad/s], ``plant_alpha`` (a1, a2, a3 of (4)), ``beta`` (of (4)),
    ``ripple_amplitude`` [N m], ``ripple_periods``, ``jump_time`` [s], ``jump``,
    ``noise_amplitude`` [rad], ``noise_dt`` [s], ``seed``.

    **The sticking band.** With the exact sgn every voltage that the friction can
    hold, |K1 u - Tl - Td| <= Tc with K1 = KT/Ra, is an equilibrium at rest: for sim-a
    u in [0.03, 0.17] V (:func:`sticking_band`). ``ct.find_operating_point`` at
    qdot = 0 then lands anywhere in that band (often on its edge) and the
    linearisation there is meaningless; with a smooth friction the equilibrium is the
    unique u = (Tl + Td)/K1.
    """
    sc = _default(sc)
    if friction_width is None:
        friction_width = sc.friction_width if sc.friction_width > 0 else BLOCK_FRICTION_WIDTH
    allowed = ("u", "Td", "noise")
    inputs = list(inputs)
    if not inputs or inputs[0] != "u" or len(set(inputs)) != len(inputs):
        raise ScenarioError(f"plant inputs={inputs!r}: 'u' first, then any of ['Td', 'noise']")
    for s in inputs:
        if s not in allowed:
            raise ScenarioError(f"plant input {s!r} is not known; choose from {list(allowed)}")
    sc = sc.replace(friction_width=float(friction_width))
    measured = bool(measured) or "noise" in inputs
    outputs = ["q", "qdot", "q_meas"] if measured else ["q", "qdot"]
    fixed = {  # which input carries Td and the noise: set by the signals, not a parameter
        "_td_input": inputs.index("Td") if "Td" in inputs else None,
        "_noise_input": inputs.index("noise") if "noise" in inputs else None,
        "_n_out": len(outputs),
        "_out_reads_u": "noise" in inputs,  # else its outputs depend on t and x alone
    }
    return ServoBlock(
        _plant_update, _plant_output, scenario=sc, fields=PARAMS["plant"], fixed=fixed,
        inputs=inputs, outputs=outputs, states=list(md.PLANT_STATES[: md.n_plant(sc)]),
        name=name,
    )  # fmt: skip


def sticking_band(sc: Scenario | None = None) -> tuple[float, float]:
    """Voltages [V] that the exact Coulomb friction holds at rest: |K1 u - Tl - Td| <= Tc.

    Every u in the band is an equilibrium of the plant at qdot = 0 when its friction is
    the exact Tc sgn(qdot) (see :func:`plant`). K1 = KT/Ra.
    """
    sc = _default(sc)
    k1 = sc.KT / sc.Ra
    tc = sc.Ts if sc.friction == "stribeck" else sc.Tc
    return ((sc.Tl + sc.Td - tc) / k1, (sc.Tl + sc.Td + tc) / k1)


# -- filters --------------------------------------------------------------------------
def _split_filters(x, p):
    return x[0], x[1 : 1 + p], x[1 + p : 1 + p + p * p].reshape(p, p), x[1 + p + p * p :]


def regressor_of(u, params):
    """Psi (12) from the filters block's inputs ``[q_meas, qdot, u]`` and its params.

    ``params``: the block's ``internal_params(...)`` (its named params, packed).
    """
    m = _model(params)
    ints = _scalars(params)[0]
    psi = np.empty(ints[md.I_P])
    xk.regressor(float(u[0]), float(u[1]), float(u[2]), ints[md.I_BASIS], m.beta,
                 m.centers, m.widths, psi)  # fmt: skip
    return psi


def _psi(u, params):
    """:func:`regressor_of`, remembered for the last ``u`` (the update asks for the same
    regressor as the output just before it)."""
    key = u.tobytes()
    last = params.get("_psi")
    if last is None or last[0] != key:
        last = params["_psi"] = (key, regressor_of(u, params))
    return last[1]


def _filters_update(t, x, u, params):
    ints, e = _scalars(params)
    p = ints[md.I_P]
    x2f, psif, P1, Q1 = _split_filters(x, p)
    dx = np.empty(x.shape[0])
    dP1 = np.empty((p, p))
    dQ1 = np.empty(p)
    dpsif = np.empty(p)
    dx[0] = _filter_bank_rates(float(u[1]), _psi(u, params), float(x2f), (psif, P1, Q1),
                               e[md.E_K], e[md.E_L], (dpsif, dP1, dQ1))  # fmt: skip
    dx[1 : 1 + p], dx[1 + p : 1 + p + p * p], dx[1 + p + p * p :] = dpsif, dP1.ravel(), dQ1
    return dx


def _filters_output(t, x, u, params):
    y_f = fk.lowpass_rate(float(u[1]), float(x[0]), _scalars(params)[1][md.E_K])  # x2f' of (13)
    return np.concatenate([_psi(u, params), x[1:], [y_f]])


def filters(sc: Scenario | None = None, name: str = "filters") -> ServoBlock:
    """Regressor (12), filters (13) and P1, Q1 (14); inputs ``q_meas``, ``qdot``, ``u``.

    States ``x2f``, ``psi_f[i]``, ``P1[i,j]``, ``Q1[i]`` (all zero at t = 0 in the paper);
    outputs ``psi[i]`` (unfiltered, for the gradient part of the laws), ``psi_f[i]``,
    ``P1[i,j]``, ``Q1[i]`` and ``y_f`` = x2f'. Params ``k`` [s] (13), ``l`` [1/s] (14),
    ``beta`` of (4) and the RBF ``rbf_widths``.
    """
    sc = _default(sc)
    p = sc.n_params
    return ServoBlock(
        _filters_update, _filters_output, scenario=sc, fields=PARAMS["filters"],
        inputs=["q_meas", "qdot", "u"],
        outputs=_vec("psi", p) + _vec("psi_f", p) + _mat("P1", p) + _vec("Q1", p) + ["y_f"],
        states=["x2f"] + _vec("psi_f", p) + _mat("P1", p) + _vec("Q1", p), name=name,
    )  # fmt: skip


# -- estimator ------------------------------------------------------------------------
def _estimator_update(t, x, u, params):
    ints = _scalars(params)[0]
    p = x.shape[0]
    psi, psif, P1, Q1, yf = _split_estimator_inputs(u, p)
    out = np.empty(p)
    signals = (psi, float(u[0]), (psif, P1, Q1), yf, np.empty(p))  # lk.LawSignals' fields
    _estimator_rate(ints[md.I_LAW], ints[md.I_PROJECTION] != 0,
                    _bundle(params, md.law_gains), signals, x, out)  # fmt: skip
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


def estimator(sc: Scenario | None = None, name: str = "estimator") -> ServoBlock:
    """The adaptive law ``law``: states and outputs ``theta_hat[i]``.

    Params ``law`` (``servolab.params.LAWS``), ``gamma`` (Gamma: p diagonal entries or a
    p x p matrix), ``kappa`` (21), (27), (31), ``theta0`` and ``sigma_target`` (the
    leakage target), ``ft_delta`` (31), ``projection`` and ``theta_min``.
    """
    sc = _default(sc)
    p = sc.n_params
    inputs = ["s"] + _vec("psi", p) + _vec("psi_f", p) + _mat("P1", p) + _vec("Q1", p)
    return ServoBlock(_estimator_update, None, scenario=sc, fields=PARAMS["estimator"],
                      inputs=inputs + ["y_f"], outputs=_vec("theta_hat", p),
                      states=_vec("theta_hat", p), name=name)  # fmt: skip


# -- controller -----------------------------------------------------------------------
def _controller_signals(x, u, params):
    ints = _scalars(params)[0]
    e_int = float(x[0]) if x.shape[0] else 0.0
    psi = np.empty(u.shape[0] - 5)
    y, ref = (float(u[0]), float(u[1])), (float(u[2]), float(u[3]), float(u[4]))
    theta_hat, settings = np.ascontiguousarray(u[5:]), _bundle(params, md.control_settings)
    return _control_output(ints[md.I_CTRL], ints[md.I_BASIS], y, ref, theta_hat, e_int,
                           settings, psi)  # fmt: skip


def _controller_output(t, x, u, params):
    e1, e2, s, uu = _controller_signals(x, u, params)
    return np.array([uu, s])


def _controller_update(t, x, u, params):
    e1, e2, s, uu = _controller_signals(x, u, params)
    return np.array([-e1])


def controller(sc: Scenario | None = None, name: str = "controller") -> ServoBlock:
    """Control (10), (30) or the PID (``sc.controller_name``); outputs ``u`` [V] and ``s``.

    The PID carries the integral of the error as its state ``e_int``; (10) and (30) are
    static. Params ``Lambda`` [1/s] of (5), ``k1`` of (10)/(30), ``k2`` of (30),
    ``switch_width`` (sat(s/width) for sgn(s) in (30)), ``theta_floor``, the PID's
    ``kp``, ``ki``, ``kd``, the voltage limit ``u_limit`` [V], ``beta`` and
    ``rbf_widths`` of the regressor.
    """
    sc = _default(sc)
    p = sc.n_params
    is_pid = ck.CODES[sc.controller_name] == ck.PID
    stateful = {"states": ["e_int"]} if is_pid else {}  # static blocks take no states=
    return ServoBlock(
        _controller_update if is_pid else None, _controller_output, scenario=sc,
        fields=PARAMS["controller"],
        inputs=["q_meas", "qdot", "q_ref", "qd_ref", "qdd_ref"] + _vec("theta_hat", p),
        outputs=["u", "s"], name=name, **stateful,
    )  # fmt: skip


def state_permutation(sc: Scenario) -> np.ndarray:
    """Indices into the closed-loop layout in :func:`closed_loop`'s state order.

    ``x_blocks = x[state_permutation(sc)]`` (:func:`servolab.model.block_order`).
    """
    return md.block_order(sc)


def initial_state(sc: Scenario | None = None) -> np.ndarray:
    """The paper's initial state of :func:`closed_loop` (x(0), Theta_hat(0), zero filters).

    Pass it as ``initial_state`` to ``ct.input_output_response(closed_loop(sc), ...)``.
    """
    sc = _default(sc)
    return md.initial_state(sc)[md.block_order(sc)]


def _zero_reference(signals: list[str]) -> ct.NonlinearIOSystem:
    """The reference block's stand-in: zero for the reference signals not taken as inputs."""
    return ct.nlsys(None, lambda t, x, u, params: np.zeros(len(signals)), inputs=[],
                    outputs=signals, name="reference")  # fmt: skip


def closed_loop(
    sc: Scenario | None = None,
    *,
    inputs: Sequence[str] = (),
    **replacements: ct.NonlinearIOSystem,
) -> ServoLoop:
    """The closed loop of ``sc`` as one ``ct.InterconnectedSystem``.

    Subsystems are named ``'reference'``, ``'plant'``, ``'filters'``, ``'estimator'``,
    ``'controller'`` and joined by signal name. Pass a replacement by keyword (e.g.
    ``closed_loop(sc, controller=my_block)``) to swap a block for your own with the
    same signal names. Outputs: ``q``, ``qdot`` (true), ``q_meas``, ``q_ref``, ``u``,
    ``s``, ``theta_hat[i]``; states under the same names as the blocks' (``q``,
    ``qdot``, ``x2f``, ``psi_f[i]``, ``P1[i,j]``, ``Q1[i]``, ``theta_hat[i]``[, ``e_int``]),
    the names of ``Result.to_timeresponse`` (:mod:`servolab.signals`). For an
    equilibrium (to linearise), :func:`operating_point`.

    Parameters
    ----------
    sc : Scenario, optional
        Default the paper's sim-a. The plant keeps the scenario's friction as it is
        (the exact sgn of the paper's runs, unless ``sc.friction_width > 0``). A loop
        that brings the table to rest (a set point, a slow reference) then makes
        python-control's adaptive solvers crawl: give such a scenario a smooth friction,
        ``sc.replace(friction_width=blocks.BLOCK_FRICTION_WIDTH)`` (see :func:`plant`).
    inputs : sequence of str
        Signals taken from outside, in this order as the system's inputs (default none:
        the loop is self-contained): any of ``q_ref``, ``qd_ref``, ``qdd_ref`` (the
        reference block then gives way: a reference signal not listed is zero, so
        ``inputs=["q_ref"]`` is a set-point input), ``Td`` (a disturbance torque [N m]
        added to the scenario's) and ``noise`` (added to the measured position [rad]);
        ``"reference"`` stands for all three reference signals.
    """
    sc = _default(sc)
    unknown = sorted(set(replacements) - set(SUBSYSTEMS))
    if unknown:
        raise ScenarioError(f"unknown block(s) {unknown}; blocks are {list(SUBSYSTEMS)}")
    inputs = [r for s in inputs for r in (LOOP_INPUTS[:3] if s == "reference" else [s])]
    bad = [s for s in inputs if s not in LOOP_INPUTS] or len(set(inputs)) != len(inputs)
    if bad:
        raise ScenarioError(
            f"closed_loop inputs={inputs!r}: each at most once, from {list(LOOP_INPUTS)} "
            "('reference' for all three of the reference)"
        )
    refs = [s for s in inputs if s in LOOP_INPUTS[:3]]
    rest = [r for r in LOOP_INPUTS[:3] if r not in refs]  # reference signals made inside
    plant_inputs = ["u"] + [s for s in ("Td", "noise") if s in inputs]
    makers = {
        "reference": (lambda s: _zero_reference(rest)) if refs else reference,
        "plant": lambda s: plant(s, inputs=plant_inputs, friction_width=s.friction_width),
        "filters": filters,
        "estimator": estimator,
        "controller": controller,
    }
    wanted = [n for n in SUBSYSTEMS if n != "reference" or rest]
    syslist = [replacements.get(n) or makers[n](sc) for n in wanted]
    p = sc.n_params
    outputs = ["q", "qdot", "q_meas", "q_ref", "u", "s"] + _vec("theta_hat", p)
    outlist = [o if o != "q_ref" or "q_ref" not in refs else "controller.q_ref" for o in outputs]
    states = [x for block in syslist for x in block.state_labels]
    named = {"states": states} if len(set(states)) == len(states) else {}  # else python-control's
    loop = ct.interconnect(syslist, inplist=inputs, inputs=inputs, outlist=outlist,
                           outputs=outputs, name=f"closed_loop[{sc.name}]", **named)  # fmt: skip
    loop.__class__ = ServoLoop
    loop.scenario = sc
    return loop


def operating_point(
    loop: ServoLoop,
    q: float | None = None,
    theta_hat: Sequence[float] | None = None,
    inputs: Sequence[float] | None = None,
    *,
    tol: float = 1e-12,
) -> ct.OperatingPoint:
    """An equilibrium of a :func:`closed_loop` as python-control's ``ct.OperatingPoint``.

    ``ct.find_operating_point`` with every state free does not converge on the adaptive
    loop (its equilibria form a manifold, Theta_hat is only determined along Psi*); this
    holds the position ``q`` [rad] and ``theta_hat`` fixed and solves for the rest
    (filters, P1, Q1, the PID's integral), as ``ix``/``idx`` of ``find_operating_point``.

    Parameters
    ----------
    loop : ServoLoop
        From :func:`closed_loop`; with ``inputs=["q_ref", ...]`` for a set point.
    q : float, optional
        Position [rad] to hold; default: ``q_ref`` of ``inputs`` when the loop takes it,
        else the scenario's ``ref_offset``.
    theta_hat : sequence of float, optional
        The estimate there; default the scenario's true Theta.
    inputs : sequence of float, optional
        The loop's input values (in ``loop.input_labels`` order); default ``q_ref = q``
        and zero for the others.
    tol : float
        Tolerance of the root finder.

    Returns
    -------
    ct.OperatingPoint
        ``.states``, ``.inputs``, ``.outputs``; unpacks as ``x, u`` and goes to
        ``ct.linearize(loop, op)``.

    Raises
    ------
    ScenarioError
        When the loop is not a closed loop of servolab blocks, or no equilibrium is found
        (the message says what to change).
    """
    sc = getattr(loop, "scenario", None)
    if sc is None or not isinstance(loop, ServoLoop):
        raise ScenarioError("operating_point takes a servolab.blocks.closed_loop(...)")
    labels = list(loop.input_labels)
    if inputs is None:
        u0 = np.zeros(loop.ninputs)
        if "q_ref" in labels:
            u0[labels.index("q_ref")] = sc.ref_offset if q is None else float(q)
    else:
        u0 = np.asarray(inputs, dtype=float).reshape(-1)
        if u0.size != loop.ninputs:
            raise ScenarioError(f"operating_point inputs={list(u0)}: {loop.ninputs} values "
                                f"for {labels}")  # fmt: skip
    if q is None:
        q = u0[labels.index("q_ref")] if "q_ref" in labels else sc.ref_offset
    th = sc.true_theta() if theta_hat is None else np.asarray(theta_hat, dtype=float)
    if th.shape != (sc.n_params,) or not np.all(np.isfinite(th)):
        raise ScenarioError(
            f"operating_point theta_hat: give {sc.n_params} finite values "
            f"(the scenario's basis {sc.basis!r} has no true weights)"
        )
    states = list(loop.state_labels)
    fixed_names = ["q"] + _vec("theta_hat", sc.n_params)
    if not set(fixed_names) <= set(states):
        raise ScenarioError(f"operating_point: the loop has no states {fixed_names}")
    fixed = [states.index(n) for n in fixed_names]
    free_eqs = [i for i in range(loop.nstates) if i not in fixed]
    x0 = np.zeros(loop.nstates)  # where a run starts: filters, P1, Q1 (and e_int) at zero
    x0[fixed] = np.concatenate([[float(q)], th])
    with warnings.catch_warnings():
        # with ix/idx given, python-control counts every output as a constraint even
        # when no y0 is given (and iy=[] fails on min([])): the count warning is spurious
        warnings.filterwarnings("ignore", message="number of constraints")
        op = ct.find_operating_point(loop, x0, u0, ix=fixed, idx=free_eqs, iu=range(loop.ninputs),
                                     root_kwargs={"tol": tol})  # fmt: skip
    if op.states is not None and op.outputs is None:
        op.outputs = loop.output(0.0, op.states, op.inputs)
    if op.states is None:
        exact = sc.friction_width == 0.0 and sc.friction != "smooth"
        hint = (
            "the exact sgn friction holds the table for every voltage of "
            "blocks.sticking_band(): build the loop from sc.replace(friction_width=1e-3)"
            if exact
            else "give a theta_hat and q the loop can hold (residual "
            f"{np.max(np.abs(op.result.fun)):.2g})"
        )
        raise ScenarioError(
            f"operating_point: no equilibrium at q={q:g}, "
            f"theta_hat={np.round(th, 6).tolist()}; {hint}"
        )
    return op


def check_params(system: ct.InputOutputSystem, params: dict) -> None:
    """Raise :class:`~servolab.errors.ScenarioError` for a key no block of ``system`` knows.

    In your own ``ct.interconnect`` python-control hands every block every key of
    ``params`` and ignores the ones no block reads; call this first (a misspelt
    ``{"kapa": 5}`` then fails naming the key and the nearest known one). Keys are
    those of ``system.params`` and of its subsystems' ``params``.
    """
    message = unknown_params_message(params, known_params(system))
    if message:
        raise ScenarioError(message)


__all__ = [
    "BLOCK_FRICTION_WIDTH",
    "check_params",
    "operating_point",
    "LOOP_INPUTS",
    "PARAMS",
    "SUBSYSTEMS",
    "SGN_BAND",
    "ServoBlock",
    "ServoLoop",
    "closed_loop",
    "controller",
    "estimator",
    "filters",
    "initial_state",
    "plant",
    "reference",
    "regressor_of",
    "state_permutation",
    "sticking_band",
]
