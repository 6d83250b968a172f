"""python-control blocks of the closed loop, joined by name with ``ct.interconnect``.

Each function returns a ``ct.NonlinearIOSystem`` whose update and output functions read
the block's ``params`` and call the kernels; none restates the maths. Signals (SI
units; every name as in :data:`servolab.data.signal_names.SIGNALS`, shared with the closed loop,
``Result`` and ``Result.to_timeresponse``)::

    reference  -> q_ref, qd_ref, qdd_ref
    plant      u[, Td][, noise] -> q, qdot, q_meas      (q true, q_meas measured)
    controller q_meas, qdot, q_ref, qd_ref, qdd_ref, theta_hat[i] -> u, s
    filters    q_meas, qdot, u -> psi[i], psi_f[i], P1[k], Q1[i], y_f
    estimator  s, psi[i], psi_f[i], P1[k], Q1[i], y_f -> theta_hat[i]

Any block can be replaced by a user's own system with the same signal names, e.g.
``ct.interconnect([my_controller, sl.blocks.plant(), ...], ...)``.

**Parameters.** A block's ``params`` are the scenario's values under their field names (the paper's
symbols: ``J``, ``KE``, ``KT``, ``Ra``, ``Tl``, ``Tc``, ``B``, ``beta``, ``Lambda``,
``k1``, ``k2``, ``k``, ``l``, ``kappa``, ``gamma``, ``theta0``, ...; :data:`PARAMS`
lists them per block, ``book/api.md`` with units). As in python-control, a value can be
overridden per call, ``ct.input_output_response(sys, T, U, X0, params={"J": 0.125})``,
or per interconnection, ``ct.interconnect(..., params=...)`` (``closed_loop(sc,
params=...)``); python-control merges the params of every block and hands the merged
dict to each of them: as python-control's own blocks, a servolab block takes the keys it
knows (a key means the same in every block that has it) and ignores the rest, so the
blocks and loops compose inside any interconnect of yours. A new value is validated as a
:class:`~servolab.data.scenario.Scenario` field would be (a bad one raises
:class:`~servolab.errors.ScenarioError`), and the scenario is packed once per simulation
(:mod:`servolab.data.layout`; :class:`servolab.blocks.iosys.BlockData`), not at every call of the
right-hand side. A misspelt key is caught where servolab is called:
:func:`~servolab.blocks.iosys.check_params` (and ``closed_loop(sc, params=...)``) raises
:class:`~servolab.errors.ScenarioError` naming it and the nearest known key.
Blocks and loops pickle (their functions are module-level, with frozen data), so they go
to a process pool.
What sets the size of a block (the basis and its RBF centres, the controller, the
armature model ``La > 0``) is fixed when the block is built: pass it to
:func:`servolab.scenarios.get`.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from functools import partial

import control as ct
import numpy as np
from scipy.optimize import least_squares

from servolab._jit import kernel
from servolab.blocks.iosys import (
    SGN_BAND,
    BlockData,
    Packed,
    ServoBlock,
    ServoLoop,
    block_data,
    check_params,
    known_params,
    no_state_rate,
    one_pass,
    unknown_params_message,
)
from servolab.data import layout as md
from servolab.data.scenario import Scenario
from servolab.data.signal_names import matrix as _mat
from servolab.data.signal_names import vector as _vec
from servolab.errors import ScenarioError
from servolab.kernels import controllers as ck
from servolab.kernels import filters as fk
from servolab.kernels import laws as lk
from servolab.kernels import loop as lp
from servolab.kernels import plant as pk
from servolab.kernels import reference as rk
from servolab.kernels import regressor as xk
from servolab.scenarios import get as _get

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


def _packed(data: BlockData, params: dict | None, t) -> Packed:
    """The block's scenario of ``params`` packed (:meth:`BlockData.packed`)."""
    return data.packed(params, t)


def _bundle(packed: Packed, make):
    """``make(model)`` (:func:`servolab.data.layout.law_gains`, ``control_settings``) of the
    packed scenario as a plain tuple (see :func:`_filter_bank_rates`), made once per
    packing."""
    last = packed.bundles.get(make.__name__)
    if last is None:
        last = packed.bundles[make.__name__] = tuple(make(packed.model))
    return last


def _remembered(data: BlockData, what: str, key, compute):
    """``compute()``, remembered for the last ``key`` of ``what`` while the block's packed
    scenario stays (python-control asks every block's outputs again in each of the passes
    that settle an interconnect's signals, with the same t, x and, mostly, u)."""
    last = data.memo.get(what)
    if last is None or last[0] != key:
        last = data.memo[what] = (key, compute())
    return last[1]


def _vector(v) -> np.ndarray:
    """``v`` as a 1-D float array (python-control's own are passed through)."""
    if type(v) is np.ndarray and v.dtype == np.float64 and v.ndim == 1:
        return v
    return np.asarray(v, dtype=float).reshape(-1)


def _arrays(x, u):
    return _vector(x), _vector(u)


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


# -- the kernel calls, one small function each (the rest of a block is bookkeeping) ----
def _reference_kernel(t: float, pk_: Packed) -> np.ndarray:
    e = pk_.epar
    return np.array(rk.sine_reference(t, e[md.E_REF_A], e[md.E_REF_W], e[md.E_REF_OFF]))


def _plant_rate_kernel(x, u_volts: float, pp, code: int, fp) -> np.ndarray:
    dx = np.empty(x.shape[0])
    pk.plant_rate(x, u_volts, pp, code, fp, dx)
    return dx


def _held_noise_kernel(t: float, pk_: Packed) -> float:
    return pk.held_sample(t, pk_.model.noise, pk_.epar[md.E_NOISE_DT])


def _regressor_kernel(q: float, qdot: float, u: float, pk_: Packed) -> np.ndarray:
    m = pk_.model
    psi = np.empty(pk_.ints[md.I_P])
    xk.regressor(q, qdot, u, pk_.ints[md.I_BASIS], m.beta, m.centers, m.widths, psi)
    return psi


def _filters_rate_kernel(qdot, psi, x2f, psif, P1, Q1, pk_: Packed, dx) -> None:
    """The rates of (13), (14) into ``dx`` (laid out as the filters block's state)."""
    p = psi.shape[0]
    _, dpsif, dP1, dQ1 = _split_filters(dx, p)
    dx[0] = _filter_bank_rates(qdot, psi, x2f, (psif, P1, Q1), pk_.epar[md.E_K],
                               pk_.epar[md.E_L], (dpsif, dP1, dQ1))  # fmt: skip


def _lowpass_kernel(qdot: float, x2f: float, pk_: Packed) -> float:
    return fk.lowpass_rate(qdot, x2f, pk_.epar[md.E_K])  # x2f' of (13)


def _estimator_rate_kernel(theta_hat, s, psi, psif, P1, Q1, yf, pk_: Packed) -> np.ndarray:
    p = theta_hat.shape[0]
    out = np.empty(p)
    signals = (psi, s, (psif, P1, Q1), yf, np.empty(p))  # lk.LawSignals' fields
    _estimator_rate(pk_.ints[md.I_LAW], pk_.ints[md.I_PROJECTION] != 0,
                    _bundle(pk_, md.law_gains), signals, theta_hat, out)  # fmt: skip
    return out


def _control_kernel(y, ref, theta_hat, e_int: float, pk_: Packed):
    psi = np.empty(theta_hat.shape[0])
    return _control_output(pk_.ints[md.I_CTRL], pk_.ints[md.I_BASIS], y, ref, theta_hat,
                           e_int, _bundle(pk_, md.control_settings), psi)  # fmt: skip


# -- reference ------------------------------------------------------------------------
def reference_output(data: BlockData, t, x, u, params) -> np.ndarray:
    """The reference block's outputs ``[q_ref, qd_ref, qdd_ref]`` at ``t``."""
    pk_ = _packed(data, params, t)
    return _remembered(data, "out", float(t), lambda: _reference_kernel(float(t), pk_))


def _block(update, output, data: BlockData, **kw) -> ServoBlock:
    """A :class:`ServoBlock` whose functions are ``update`` and ``output`` of ``data``."""
    upd = None if update is None else partial(update, data)
    out = None if output is None else partial(output, data)
    return ServoBlock(upd, out, data=data, **kw)


def reference(sc: Scenario | None = None, name: str = "reference") -> ServoBlock:
    """Static block: the desired trajectory x_d and its two derivatives.

    Outputs ``q_ref`` [rad], ``qd_ref`` [rad/s], ``qdd_ref`` [rad/s^2];
    params ``ref_amplitude`` [rad], ``ref_omega`` [rad/s], ``ref_offset`` [rad].
    """
    data = BlockData(_default(sc), PARAMS["reference"])
    return _block(None, reference_output, data, inputs=[],
                  outputs=["q_ref", "qd_ref", "qdd_ref"], name=name)  # fmt: skip


# -- plant ----------------------------------------------------------------------------
def _plant_arrays(data: BlockData, t: float, u, pk_: Packed):
    """The plant and friction arrays at ``t`` (the jump), with the ``Td`` input added."""
    m = pk_.model
    jumped = t >= pk_.epar[md.E_TJUMP]
    pp = m.pp1 if jumped else m.pp0
    td = data.settings["td_input"]
    if td is not None:
        pp = pp.copy()
        pp[pk.TD] += float(u[td])
    return pp, m.fp1 if jumped else m.fp0, pk_.ints[md.I_FRICTION]


def plant_update(data: BlockData, t, x, u, params) -> np.ndarray:
    """dx/dt of the plant block (``x`` its states, ``u`` its inputs)."""
    pk_ = _packed(data, params, t)
    x, u = _arrays(x, u)
    pp, fp, code = _plant_arrays(data, float(t), u, pk_)
    return _plant_rate_kernel(x, float(u[0]), pp, code, fp)


def plant_output(data: BlockData, t, x, u, params) -> np.ndarray:
    """The plant block's outputs ``[q, qdot[, q_meas]]``."""
    pk_ = _packed(data, params, t)
    x, u = _arrays(x, u)
    st = data.settings
    noise_in = st["noise_input"]
    key = (t, x.tobytes(), u.tobytes() if noise_in is not None else b"")

    def compute():
        q_meas = float(x[0])
        if pk_.model.noise.size:
            q_meas += _held_noise_kernel(float(t), pk_)
        if noise_in is not None:
            q_meas += float(u[noise_in])
        return np.array([x[0], x[1], q_meas][: st["n_out"]])

    return _remembered(data, "out", key, compute)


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
        set-point loop around it (a PD, 2 s to 0.5 rad) took 134 s with RK45, and LSODA
        too runs past 120 s (measured once, not by the tests: too slow); smooth, it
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
    data = BlockData(  # which input carries Td and the noise: set by the signals
        sc, PARAMS["plant"], td_input=inputs.index("Td") if "Td" in inputs else None,
        noise_input=inputs.index("noise") if "noise" in inputs else None, n_out=len(outputs),
        feedthrough="noise" in inputs,  # else its outputs depend on t and x alone
    )  # fmt: skip
    return _block(plant_update, plant_output, data, inputs=inputs, outputs=outputs,
                  states=list(md.PLANT_STATES[: md.n_plant(sc)]), name=name)  # fmt: skip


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


def regressor_of(u, block: ct.NonlinearIOSystem, params: dict | None = None) -> np.ndarray:
    """Psi (12) from the filters block's inputs ``u = [q_meas, qdot, u]``.

    ``block`` is a :func:`filters` block, ``params`` values of its params (default its
    own).
    """
    data = block_data(block)
    if data is None:
        raise ScenarioError("regressor_of takes a servolab.blocks.filters(...) block")
    u = np.asarray(u, dtype=float).reshape(-1)
    return _regressor_kernel(float(u[0]), float(u[1]), float(u[2]), data.packed(params))


def _psi(data: BlockData, u, pk_: Packed) -> np.ndarray:
    """The regressor of the inputs ``u``, remembered for the last ``u`` (the update asks
    for the same regressor as the output just before it)."""
    q, qdot, volts = float(u[0]), float(u[1]), float(u[2])
    return _remembered(data, "psi", u.tobytes(), lambda: _regressor_kernel(q, qdot, volts, pk_))


def filters_update(data: BlockData, t, x, u, params) -> np.ndarray:
    """dx/dt of the filters block: x2f, psi_f (13), P1, Q1 (14)."""
    pk_ = _packed(data, params, t)
    x, u = _arrays(x, u)
    x2f, psif, P1, Q1 = _split_filters(x, pk_.ints[md.I_P])
    dx = np.empty(x.shape[0])
    _filters_rate_kernel(float(u[1]), _psi(data, u, pk_), float(x2f), psif, P1, Q1, pk_, dx)
    return dx


def filters_output(data: BlockData, t, x, u, params) -> np.ndarray:
    """The filters block's outputs ``[psi, psi_f, P1, Q1, y_f]``."""
    pk_ = _packed(data, params, t)
    x, u = _arrays(x, u)
    key = (x.tobytes(), u.tobytes())
    last = data.memo.get("out")
    if last is not None and last[0] == key:
        return last[1]
    p = pk_.ints[md.I_P]
    y = np.empty(p + x.shape[0])  # psi, then the states but x2f, then y_f
    y[:p] = _psi(data, u, pk_)
    y[p:-1] = x[1:]
    y[-1] = _lowpass_kernel(float(u[1]), float(x[0]), pk_)
    data.memo["out"] = (key, y)
    return y


def filters(sc: Scenario | None = None, name: str = "filters") -> ServoBlock:
    """Regressor (12), filters (13) and P1, Q1 (14); inputs ``q_meas``, ``qdot``, ``u``.

    States ``x2f``, ``psi_f[i]``, ``P1[k]``, ``Q1[i]`` (all zero at t = 0 in the paper);
    outputs ``psi[i]`` (unfiltered, for the gradient part of the laws), ``psi_f[i]``,
    ``P1[k]``, ``Q1[i]`` and ``y_f`` = x2f'. Params ``k`` [s] (13), ``l`` [1/s] (14),
    ``beta`` of (4) and the RBF ``rbf_widths``.
    """
    sc = _default(sc)
    p = sc.n_params
    return _block(
        filters_update, filters_output, BlockData(sc, PARAMS["filters"]),
        inputs=["q_meas", "qdot", "u"],
        outputs=_vec("psi", p) + _vec("psi_f", p) + _mat("P1", p) + _vec("Q1", p) + ["y_f"],
        states=["x2f"] + _vec("psi_f", p) + _mat("P1", p) + _vec("Q1", p), name=name,
    )  # fmt: skip


# -- estimator ------------------------------------------------------------------------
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


def estimator_update(data: BlockData, t, x, u, params) -> np.ndarray:
    """dTheta_hat/dt of the law ``law``."""
    pk_ = _packed(data, params, t)
    x, u = _arrays(x, u)
    psi, psif, P1, Q1, yf = _split_estimator_inputs(u, x.shape[0])
    return _estimator_rate_kernel(x, float(u[0]), psi, psif, P1, Q1, yf, pk_)


def estimator(sc: Scenario | None = None, name: str = "estimator") -> ServoBlock:
    """The adaptive law ``law``: states and outputs ``theta_hat[i]``.

    Params ``law`` (``servolab.data.scenario.LAWS``), ``gamma`` (Gamma: p diagonal entries or a
    p x p matrix), ``kappa`` (21), (27), (31), ``theta0`` and ``sigma_target`` (the
    leakage target), ``ft_delta`` (31), ``projection`` and ``theta_min``.
    """
    sc = _default(sc)
    p = sc.n_params
    inputs = ["s"] + _vec("psi", p) + _vec("psi_f", p) + _mat("P1", p) + _vec("Q1", p)
    return _block(estimator_update, None, BlockData(sc, PARAMS["estimator"]),
                  inputs=inputs + ["y_f"], outputs=_vec("theta_hat", p),
                  states=_vec("theta_hat", p), name=name)  # fmt: skip


# -- controller -----------------------------------------------------------------------
def _controller_signals(data: BlockData, t, x, u, params):
    """(e1, e2, s, u) of the control law at the controller block's inputs."""
    pk_ = _packed(data, params, t)
    x, u = _arrays(x, u)

    def compute():
        e_int = float(x[0]) if x.shape[0] else 0.0
        y, ref = (float(u[0]), float(u[1])), (float(u[2]), float(u[3]), float(u[4]))
        return _control_kernel(y, ref, np.ascontiguousarray(u[5:]), e_int, pk_)

    return _remembered(data, "signals", (x.tobytes(), u.tobytes()), compute)


def controller_output(data: BlockData, t, x, u, params) -> np.ndarray:
    """The controller block's outputs ``[u, s]``."""
    e1, e2, s, uu = _controller_signals(data, t, x, u, params)
    return np.array([uu, s])


def controller_update(data: BlockData, t, x, u, params) -> np.ndarray:
    """d e_int/dt = -e1 of the PID."""
    e1, e2, s, uu = _controller_signals(data, t, x, u, params)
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
    return _block(
        controller_update if is_pid else None, controller_output,
        BlockData(sc, PARAMS["controller"]),
        inputs=["q_meas", "qdot", "q_ref", "qd_ref", "qdd_ref"] + _vec("theta_hat", p),
        outputs=["u", "s"], name=name, **stateful,
    )  # fmt: skip


def state_permutation(sc: Scenario) -> np.ndarray:
    """Indices into the closed-loop layout in :func:`closed_loop`'s state order.

    ``x_blocks = x[state_permutation(sc)]`` (:func:`servolab.data.layout.block_order`).
    """
    return md.block_order(sc)


def initial_state(sc: Scenario | None = None) -> np.ndarray:
    """The paper's initial state of :func:`closed_loop` (x(0), Theta_hat(0), zero filters).

    Pass it as ``initial_state`` to ``ct.input_output_response(closed_loop(sc), ...)``.
    """
    sc = _default(sc)
    return md.initial_state(sc)[md.block_order(sc)]


def zero_output(n: int, t, x, u, params) -> np.ndarray:
    """``n`` zeros: the output of the reference block's stand-in (:func:`closed_loop`)."""
    return np.zeros(n)


def _zero_reference(signals: list[str]) -> ct.NonlinearIOSystem:
    """The reference block's stand-in: zero for the reference signals not taken as inputs."""
    return ct.nlsys(no_state_rate, partial(zero_output, len(signals)), inputs=[],
                    outputs=signals, states=0, name="reference")  # fmt: skip


def loop_scenario(loop: ct.InputOutputSystem) -> Scenario | None:
    """The scenario of the servolab blocks of ``loop`` (the plant's first), or None."""
    data = block_data(loop)
    if data is not None:
        return data.scenario
    found = [block_data(s) for s in getattr(loop, "syslist", ())]
    found = [d for d in found if d is not None]
    plants = [d for d in found if "td_input" in d.settings]
    return (plants or found)[0].scenario if found else None


def closed_loop(
    sc: Scenario | None = None,
    *,
    inputs: Sequence[str] = (),
    params: dict | None = None,
    **replacements: ct.InputOutputSystem,
) -> ServoLoop:
    """The closed loop of ``sc`` as one ``ct.InterconnectedSystem``.

    Subsystems are named ``'reference'``, ``'plant'``, ``'filters'``, ``'estimator'``,
    ``'controller'`` and joined by signal name. Pass a replacement by keyword (e.g.
    ``closed_loop(sc, controller=my_block)``) to swap a block for your own with the
    same signal names (a ``ct.interconnect`` of your own too). Outputs: ``q``, ``qdot``
    (true), ``q_meas``, ``q_ref``, ``u``, ``s``, ``theta_hat[i]``; states under the same
    names as the blocks' (``q``, ``qdot``, ``x2f``, ``psi_f[i]``, ``P1[k]``, ``Q1[i]``,
    ``theta_hat[i]``[, ``e_int``]), the names of ``Result.to_timeresponse``
    (:mod:`servolab.data.signal_names`). For an equilibrium (to linearise), :func:`operating_point`.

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
    params : dict, optional
        Named values for the blocks (``ct.interconnect``'s ``params``), checked by
        :func:`~servolab.blocks.iosys.check_params` first: a key no block knows raises
        :class:`~servolab.errors.ScenarioError` naming it and the nearest known one.

    Notes
    -----
    A key of ``params`` given later, to ``ct.input_output_response(loop, ...,
    params=...)``, goes to python-control, which hands it to every block; each block
    takes the keys it knows and ignores the rest (so the loop composes inside any
    interconnect of yours): check such a dict with :func:`~servolab.blocks.iosys.check_params`.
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
    if params:  # a misspelt key or a bad value fails here, before any simulation
        message = unknown_params_message(params, set().union(*map(known_params, syslist)))
        if message:
            raise ScenarioError(message)
        for data in filter(None, map(block_data, syslist)):
            data.scenario_of(params)
    p = sc.n_params
    outputs = ["q", "qdot", "q_meas", "q_ref", "u", "s"] + _vec("theta_hat", p)
    outlist = [o if o != "q_ref" or "q_ref" not in refs else "controller.q_ref" for o in outputs]
    states = [x for block in syslist for x in block.state_labels]
    named = {"states": states} if len(set(states)) == len(states) else {}  # else python-control's
    joined = ct.interconnect(syslist, inplist=inputs, inputs=inputs, outlist=outlist,
                             outputs=outputs, name=f"closed_loop[{sc.name}]", params=params,
                             **named)  # fmt: skip
    return ServoLoop.from_interconnect(joined, sc)


#: Largest max |dx/dt| that :func:`operating_point` accepts as an equilibrium.
EQUILIBRIUM_TOL = 1e-9


def _solve_equilibrium(loop, x0, u0, pinned, tol):
    """The states of ``loop`` (``pinned`` ones held at ``x0``) where the rates vanish,
    with ``ct.find_operating_point`` (Powell's hybrid method, as many equations as
    unknowns: :func:`_square_equations`), and max |dx/dt| of every state there."""
    n = loop.nstates
    system = one_pass(loop)  # the same rates, in half the time
    free = [i for i in range(n) if i not in set(pinned)]
    equations = _square_equations(system, x0, u0, free, pinned)
    with warnings.catch_warnings():
        # python-control counts the outputs as constraints even when none is asked
        warnings.filterwarnings("ignore", message="number of constraints")
        op = ct.find_operating_point(system, x0, u0, ix=list(pinned), idx=equations,
                                     iu=list(range(loop.ninputs)), root_kwargs={"tol": tol},
                                     return_result=True)  # fmt: skip
    x = np.asarray(op.states, dtype=float)
    return x, np.abs(np.asarray(loop.dynamics(0.0, x, u0), dtype=float))


def _square_equations(system, x0, u0, free, pinned) -> list[int]:
    """The rates to solve for the states ``free``: their own, but where one of them does
    not depend on any of them (the PID's integral, whose rate -e1 is fixed once q is
    held) the rate of the first pinned state (q' = qdot) takes its place."""
    f0 = np.asarray(system.dynamics(0.0, x0, u0), dtype=float)
    depends = np.zeros(len(free), dtype=bool)
    for i in free:
        z = np.array(x0, dtype=float)
        z[i] += 1e-6 * (1.0 + abs(z[i]))
        depends |= np.asarray(system.dynamics(0.0, z, u0), dtype=float)[free] != f0[free]
    dead = [i for i, d in zip(free, depends, strict=True) if not d]
    if len(dead) == 1:
        return [i for i in free if i != dead[0]] + [pinned[0]]
    return free


#: Weight of the distance from the requested estimate in :func:`_move_estimate`.
_NEAREST_WEIGHT = 1e-6


def _move_estimate(loop, x, u0, i_q, i_th, tol, max_nfev=60):
    """The equilibrium whose estimate is nearest to ``x[i_th]``: least squares over the
    estimate of every rate (the other states solved for each estimate), with a small
    weight on the distance moved; then the states solved again at the estimate found."""
    requested = x[i_th].copy()
    current = [x.copy()]

    def rates(theta):
        z = current[0].copy()
        z[i_th] = theta
        z, _ = _solve_equilibrium(loop, z, u0, [i_q, *i_th], tol)
        current[0] = z
        moved = _NEAREST_WEIGHT * (theta - requested)
        return np.concatenate([np.asarray(loop.dynamics(0.0, z, u0), dtype=float), moved])

    with np.errstate(all="ignore"):
        found = least_squares(rates, requested, method="lm", xtol=tol, ftol=tol, gtol=tol,
                              max_nfev=max_nfev)  # fmt: skip
    z = current[0].copy()
    z[i_th] = found.x
    return _solve_equilibrium(loop, z, u0, [i_q, *i_th], tol)


def operating_point(
    loop: ct.InterconnectedSystem,
    q: float | None = None,
    theta_hat: Sequence[float] | None = None,
    inputs: Sequence[float] | None = None,
    *,
    initial_state: Sequence[float] | None = None,
    tol: float = 1e-14,
    residual_tol: float = EQUILIBRIUM_TOL,
) -> ct.OperatingPoint:
    """An equilibrium of a closed loop as python-control's ``ct.OperatingPoint``.

    Every rate of the loop vanishes there, to ``residual_tol``: the loop of
    :func:`closed_loop` with any controller (adaptive, PID, a block of your own) and any
    constant inputs (a disturbance ``Td`` too). It holds the position ``q`` [rad] and
    ``theta_hat`` and solves for the other states (filters, P1, Q1, the PID's integral)
    with ``ct.find_operating_point``, then checks the rate of every state. When no
    equilibrium has that ``theta_hat`` (a disturbance the estimate must take up), it
    looks for the equilibrium whose estimate is nearest (``scipy.optimize.least_squares``
    over the estimate). (``ct.find_operating_point`` alone, with every state free, does
    not converge on the adaptive loop: its equilibria form a manifold, Theta_hat is only
    determined along Psi*.)

    Parameters
    ----------
    loop : ct.InterconnectedSystem
        From :func:`closed_loop` (blocks replaced by your own too); with
        ``inputs=["q_ref", ...]`` for a set point.
    q : float, optional
        Position [rad] to hold; default: ``q_ref`` of ``inputs`` when the loop takes it,
        else the scenario's ``ref_offset``.
    theta_hat : sequence of float, optional
        The estimate there; default the scenario's true Theta.
    inputs : sequence of float, optional
        The loop's input values (in ``loop.input_labels`` order); default ``q_ref = q``
        and zero for the others.
    initial_state : sequence of float, optional
        Where the solver starts (default: ``q``, ``theta_hat`` and zero elsewhere).
    tol : float
        Tolerance of the root finder.
    residual_tol : float
        The largest max |dx/dt| accepted.

    Returns
    -------
    ct.OperatingPoint
        ``.states``, ``.inputs``, ``.outputs``, ``.result`` (the solver's); unpacks as
        ``x, u`` and goes to ``ct.linearize(loop, op)``.

    Raises
    ------
    ScenarioError
        When the loop has no servolab plant, or no equilibrium exists near the request:
        the message names the state with the largest residual dx/dt and its value.
    """
    sc = getattr(loop, "scenario", None) or loop_scenario(loop)
    states = list(getattr(loop, "state_labels", ()))
    if sc is None or not isinstance(loop, ct.InterconnectedSystem) or "q" not in states:
        raise ScenarioError("operating_point takes a closed loop of servolab blocks "
                            "(servolab.blocks.closed_loop(...))")  # fmt: skip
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
    th_names = [n for n in _vec("theta_hat", sc.n_params) if n in states]
    th = sc.true_theta() if theta_hat is None else np.asarray(theta_hat, dtype=float)
    if th_names and (th.shape != (len(th_names),) or not np.all(np.isfinite(th))):
        raise ScenarioError(
            f"operating_point theta_hat: give {len(th_names)} finite values "
            f"(the scenario's basis {sc.basis!r} has no true weights)"
        )
    i_q, i_th = states.index("q"), [states.index(n) for n in th_names]
    if initial_state is None:
        x0 = np.zeros(loop.nstates)  # where a run starts: filters, P1, Q1, e_int at zero
    else:
        x0 = np.asarray(initial_state, dtype=float).reshape(-1).copy()
    x0[i_q] = float(q)
    x0[i_th] = th[: len(i_th)]
    x, res = _solve_equilibrium(loop, x0, u0, [i_q, *i_th], tol)
    if i_th and not np.max(res) <= residual_tol:  # the estimate must move: free it
        moved, res_moved = _move_estimate(loop, x, u0, i_q, i_th, tol)
        if np.max(res_moved) < np.max(res):  # else name the residual of the request
            x, res = moved, res_moved
    if not np.max(res) <= residual_tol:  # NaN too
        k = int(np.nanargmax(np.where(np.isfinite(res), res, np.inf)))
        exact = sc.friction_width == 0.0 and sc.friction != "smooth"
        if states[k] == "e_int":
            hint = "the PID's integral rests only where q = q_ref"
        elif exact:
            hint = (
                "the exact sgn friction holds the table for every voltage of "
                "blocks.sticking_band(): build the loop from sc.replace(friction_width=1e-3)"
            )
        else:
            hint = "the loop cannot rest there: change q, theta_hat or the inputs"
        raise ScenarioError(
            f"operating_point: no equilibrium at q={q:g} with inputs {u0.tolist()}: "
            f"d{states[k]}/dt = {res[k]:.3g} (largest residual, max |dx/dt| allowed "
            f"{residual_tol:g}); {hint}"
        )
    return ct.OperatingPoint(x, u0, np.asarray(loop.output(0.0, x, u0), dtype=float))


__all__ = [
    "BLOCK_FRICTION_WIDTH",
    "EQUILIBRIUM_TOL",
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
    "loop_scenario",
    "one_pass",
    "plant",
    "reference",
    "regressor_of",
    "state_permutation",
    "sticking_band",
]
