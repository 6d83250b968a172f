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

from collections.abc import Sequence
from functools import partial

import control as ct
import numpy as np

from servolab._jit import kernel
from servolab.blocks.iosys import (
    BlockData,
    Packed,
    ServoBlock,
    block_data,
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
        exact sgn of the paper's presets (which
        :func:`~servolab.blocks.interconnection.closed_loop` keeps). The exact sgn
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
