"""The closed loop's data model: state layouts, the packed scenario, initial states, noise.

This is the one module that knows how a scenario is laid out for compiled code. The fast
engine (:mod:`servolab.engines.fast`), the python-control blocks (:mod:`servolab.blocks`), the
sampled-data engine (:mod:`servolab.engines.sampled`), the digital controller
(:mod:`servolab.engines.digital`) and the hardware emulator take layouts, packing and initial
states from here; none of them derives them again, and no engine imports another.

The closed-loop state (``n_plant`` plant states, ``p`` parameters)::

    [plant (q, qdot[, i_a]) | x2f | Psi_f (p) | P1 (p*p, row major) | Q1 (p) | Theta_hat (p)
     | e_int]

``e_int`` is the PID's integral of the error (its rate is zero for the adaptive
controllers). The digital controller's state is the same layout with ``n_plant = 0``,
followed by its command delay line ``u[k-1] ... u[k-d]``.

A scenario is packed into one :class:`Model` (a NamedTuple of arrays, which numba takes
as one argument); the per-run options of the fast engine into one :class:`FastSettings`,
those of the sampled-data loop into one :class:`SampledSettings`. The kernels take what
belongs together as one named bundle too (:class:`~servolab.kernels.filters.Filters`,
:class:`~servolab.kernels.laws.LawGains`, ...); :func:`law_gains` and
:func:`control_settings` make the bundles of a packed scenario.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from servolab._jit import kernel, plain
from servolab.data.scenario import Scenario
from servolab.data.signal_names import matrix, vector
from servolab.kernels import controllers as ck
from servolab.kernels import friction as frk
from servolab.kernels import laws as lk
from servolab.kernels import loop as lp
from servolab.kernels import regressor as xk

#: Indices of ``Model.ints`` (integer settings).
I_LAW, I_CTRL, I_BASIS, I_FRICTION, I_PROJECTION, I_NPLANT, I_P = range(7)
#: Indices of ``Model.epar`` (estimator and run settings).
E_K, E_L, E_KAPPA, E_DELTA, E_THMIN, E_TJUMP, E_NOISE_DT, E_REF_A, E_REF_W, E_REF_OFF = range(10)
N_EPAR = 10
#: Names of the groups of the closed-loop state, in their order.
GROUPS = ("plant", "x2f", "psi_f", "P1", "Q1", "theta_hat", "e_int")
#: Names of the plant states (the first ``n_plant`` of them).
PLANT_STATES = ("q", "qdot", "i_a")


class Model(NamedTuple):
    """A scenario flattened into the arrays compiled code takes, as one argument.

    ``ints`` (``I_*``), ``cpar`` (:mod:`servolab.kernels.loop` ``C_*``), ``epar``
    (``E_*``); the plant (``pp``) and friction (``fp``) arrays of
    :mod:`servolab.kernels.plant` before (``0``) and after (``1``) the parameter jump;
    the regressor's ``beta``, RBF ``centers`` and ``widths``; Gamma; the leakage target;
    the held measurement-noise samples.
    """

    ints: np.ndarray
    cpar: np.ndarray
    epar: np.ndarray
    pp0: np.ndarray
    pp1: np.ndarray
    fp0: np.ndarray
    fp1: np.ndarray
    beta: np.ndarray
    centers: np.ndarray
    widths: np.ndarray
    gamma: np.ndarray
    target: np.ndarray
    noise: np.ndarray


class Config(NamedTuple):
    """What the engines are compiled for: the integer settings of a :class:`Model`.

    The codes of the law (:mod:`servolab.kernels.laws`), controller
    (:mod:`~servolab.kernels.controllers`), basis (:mod:`~servolab.kernels.regressor`)
    and plant friction (:mod:`~servolab.kernels.friction`), the projection (0/1), the
    number of plant states and of parameters: ``Model.ints`` in the order of ``I_*``.
    The compiled engines read them as they run (one compile serves every configuration).
    """

    law: int
    controller: int
    basis: int
    friction: int
    projection: int
    n_plant: int
    p: int


def config_of(model: Model) -> Config:
    """The :class:`Config` of a packed scenario."""
    return Config(*(int(v) for v in model.ints))


def _name(table: dict[str, int], code: int) -> str:
    return next(k for k, v in table.items() if v == code)


def _code_names(codes) -> list[str]:
    """The names of ``codes``, the first of (law, controller, basis, friction)."""
    tables = (lk.CODES, ck.CODES, xk.CODES, frk.CODES)[: len(codes)]
    return [_name(t, c) for t, c in zip(tables, codes, strict=True)]


def _identifier(words) -> str:
    return "_".join(w.replace("-", "") for w in words)


def config_name(config: Config) -> str:
    """A name of ``config`` that is an identifier, e.g. ``proposed_adaptive_linear_...``."""
    words = [*_code_names(config[:4]), f"proj{config.projection}", f"n{config.n_plant}"]
    return _identifier([*words, f"p{config.p}"])


def config_text(config: Config) -> str:
    """``config`` in words, e.g. ``law proposed, controller adaptive, basis linear, p = 6``."""
    law, ctrl, basis, _ = _code_names(config[:4])
    return f"law {law}, controller {ctrl}, basis {basis}, p = {config.p}"


class FastSettings(NamedTuple):
    """The fast engine's own settings (:mod:`servolab.engines.fast`), as one argument.

    The RK4 step ``h`` [s], one stored sample every ``every`` steps, the divergence
    ``bound``; a step is redone in ``n_sub`` sub-steps where |q_dot| < ``band`` [rad/s]
    at its start or end (or q_dot changes sign), and in enough sub-steps where its error
    estimate is above ``tol`` (:func:`servolab.engines.fast.integrate`).
    """

    h: float
    every: int
    bound: float
    band: float
    n_sub: int
    tol: float


def fast_settings(sc: Scenario) -> FastSettings:
    """The :class:`FastSettings` of a run of ``sc``."""
    return FastSettings(
        h=sc.rk4_step,
        every=int(round(sc.sample_dt / sc.rk4_step)),
        bound=sc.divergence_bound,
        band=sc.refine_band,
        n_sub=sc.refine_substeps,
        tol=sc.rk4_tol,
    )


class SampledSettings(NamedTuple):
    """The sampled-data loop's own settings (:mod:`servolab.engines.sampled`), as one argument.

    Period ``T`` [s], RK4 sub-steps ``n_sub`` of the plant per sample, command
    ``delay`` [samples], encoder ``resolution`` [rad], the speed source ``velocity``
    (a code of ``servolab.engines.sampled.VELOCITY``), the differentiator's ``diff_gain``,
    ``lam`` and ``implicit``, and the divergence ``bound``.
    """

    T: float
    n_sub: int
    delay: int
    resolution: float
    velocity: int
    diff_gain: float
    lam: np.ndarray
    implicit: bool
    bound: float


# -- the bundles the kernels take, from a packed scenario ------------------------------
@kernel(inline="always")
def law_gains(model: Model) -> lk.LawGains:
    """The estimator's settings of ``model`` (Gamma, kappa, the leakage target, delta,
    theta_min)."""
    e = model.epar
    return lk.LawGains(model.gamma, e[E_KAPPA], model.target, e[E_DELTA], e[E_THMIN])


@kernel(inline="always")
def control_settings(model: Model) -> lp.ControlSettings:
    """The control output's constants of ``model`` (the gains, the regressor's shape)."""
    return lp.ControlSettings(model.cpar, model.beta, model.centers, model.widths)


# -- sizes and layouts ----------------------------------------------------------------
def n_plant(sc: Scenario) -> int:
    """Number of plant states: 3 for model (1) with armature current, else 2 (model (3))."""
    return 3 if sc.has_armature else 2


@kernel(inline="always")
def offsets(n_plant: int, p: int):
    """Start indices of the groups after the plant: (x2f, Psi_f, P1, Q1, Theta_hat, e_int)."""
    o = n_plant
    return o, o + 1, o + 1 + p, o + 1 + p + p * p, o + 1 + 2 * p + p * p, o + 1 + 3 * p + p * p


def layout_offsets(n_plant: int, p: int) -> tuple[int, ...]:
    """:func:`offsets` as plain Python (``servolab._jit.plain``), for Python callers."""
    return plain(offsets)(n_plant, p)


def state_size(n_plant: int, p: int) -> int:
    """Length of the closed-loop state."""
    return layout_offsets(n_plant, p)[-1] + 1


def state_layout(n_plant: int, p: int) -> dict[str, slice]:
    """Slices of the named groups (``GROUPS``) in the closed-loop state vector."""
    bounds = (0, *layout_offsets(n_plant, p), state_size(n_plant, p))
    return {g: slice(bounds[i], bounds[i + 1]) for i, g in enumerate(GROUPS)}


def state_names(n_plant: int, p: int) -> list[str]:
    """Names of every entry of the closed-loop state vector."""
    names = list(PLANT_STATES[:n_plant]) + ["x2f", *vector("psi_f", p), *matrix("P1", p)]
    return names + vector("Q1", p) + vector("theta_hat", p) + ["e_int"]


@kernel
def theta_offset(n_plant: int, p: int) -> int:
    """Index of Theta_hat[0] in the closed-loop state (the layout of :func:`state_layout`)."""
    return offsets(n_plant, p)[4]


def block_order(sc: Scenario) -> np.ndarray:
    """Indices into the closed-loop layout, in the state order of ``blocks.closed_loop``.

    The blocks hold the same groups in the order of their subsystems (plant, filters,
    estimator, controller); the PID alone has the ``e_int`` state. ``x_blocks =
    x[block_order(sc)]``.
    """
    p, n = sc.n_params, n_plant(sc)
    lay = state_layout(n, p)
    idx = np.arange(state_size(n, p))
    groups = list(GROUPS[:-1]) + (["e_int"] if sc.controller_name == "pid" else [])
    return np.concatenate([idx[lay[g]] for g in groups])


def controller_layout(sc: Scenario) -> dict[str, slice]:
    """Slices of the named groups of the digital controller's state (and ``u_delay``)."""
    lay = state_layout(0, sc.n_params)
    end = lay["e_int"].stop
    return lay | {"u_delay": slice(end, end + sc.delay_samples)}


def controller_state_names(sc: Scenario) -> list[str]:
    """Names of the entries of the digital controller's state."""
    names = state_names(0, sc.n_params)
    return names + [f"u_delay[{j + 1}]" for j in range(sc.delay_samples)]


# -- initial states -------------------------------------------------------------------
def initial_plant_state(sc: Scenario) -> np.ndarray:
    """Plant state at t = 0: (q0, qdot0[, 0])."""
    x = np.zeros(n_plant(sc))
    x[0], x[1] = sc.q0, sc.qdot0
    return x


def initial_state(sc: Scenario) -> np.ndarray:
    """Closed-loop initial state: plant at (q0, qdot0[, 0]), Theta_hat(0), the rest zero."""
    n, p = n_plant(sc), sc.n_params
    x0 = np.zeros(state_size(n, p))
    x0[:n] = initial_plant_state(sc)
    x0[state_layout(n, p)["theta_hat"]] = sc.theta0
    return x0


def initial_controller_state(sc: Scenario) -> np.ndarray:
    """Digital controller state at sample 0: Theta_hat(0); filters, P1, Q1, delays zero."""
    lay = controller_layout(sc)
    x = np.zeros(lay["u_delay"].stop)
    x[lay["theta_hat"]] = sc.theta0
    return x


# -- packing --------------------------------------------------------------------------
def noise_samples(sc: Scenario) -> np.ndarray:
    """The held measurement-noise sequence of ``sc`` (uniform, amplitude, from ``seed``)."""
    if sc.noise_amplitude == 0.0:
        return np.zeros(0)
    n = int(math.ceil(sc.t_final / sc.noise_dt)) + 1
    rng = np.random.default_rng(sc.seed)
    return rng.uniform(-sc.noise_amplitude, sc.noise_amplitude, n)


def controller_array(sc: Scenario) -> np.ndarray:
    """The ``cpar`` array of :mod:`servolab.kernels.loop` for ``sc``."""
    c = np.zeros(lp.N_CPAR)
    c[lp.C_LAMBDA], c[lp.C_K1], c[lp.C_K2] = sc.Lambda, sc.k1, sc.k2
    c[lp.C_WIDTH], c[lp.C_FLOOR], c[lp.C_KP] = sc.switch_width, sc.theta_floor, sc.kp
    c[lp.C_KI], c[lp.C_KD], c[lp.C_ULIM] = sc.ki, sc.kd, sc.u_limit
    return c


def pack(sc: Scenario) -> Model:
    """Flatten ``sc`` into the :class:`Model` every compiled engine takes."""
    ints = np.array(
        [
            lk.CODES[sc.law],
            ck.CODES[sc.controller_name],
            xk.CODES[sc.basis],
            frk.CODES[sc.friction],
            int(sc.projection),
            n_plant(sc),
            sc.n_params,
        ],
        dtype=np.int64,
    )
    ep = np.zeros(N_EPAR)
    ep[E_K], ep[E_L], ep[E_KAPPA], ep[E_DELTA] = sc.k, sc.l, sc.kappa, sc.ft_delta
    ep[E_THMIN], ep[E_TJUMP], ep[E_NOISE_DT] = sc.theta_min, sc.jump_time, sc.noise_dt
    ep[E_REF_A], ep[E_REF_W], ep[E_REF_OFF] = sc.ref_amplitude, sc.ref_omega, sc.ref_offset
    return Model(
        ints=ints,
        cpar=controller_array(sc),
        epar=ep,
        pp0=sc.plant_array(),
        pp1=sc.plant_array(after_jump=True),
        fp0=sc.friction_array(),
        fp1=sc.friction_array(after_jump=True),
        beta=np.asarray(sc.beta, dtype=float),
        centers=np.asarray(sc.rbf_centers, dtype=float).reshape(-1, 2),
        widths=np.asarray(sc.rbf_widths, dtype=float),
        gamma=sc.gamma_matrix,
        target=sc.leakage_target,
        noise=noise_samples(sc),
    )
