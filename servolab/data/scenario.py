"""The scenario: one frozen, validated dataclass holding everything a run needs (SI units).

A :class:`Scenario` is the plant, the reference, the controller, the estimator and the
run settings. The paper's presets live in :mod:`servolab.scenarios`; any field can be
overridden by keyword (``dataclasses.replace`` semantics, with validation).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from servolab._jit import plain
from servolab.errors import ScenarioError
from servolab.kernels import controllers, friction, laws, regressor
from servolab.kernels import plant as plant_k

LAWS = tuple(laws.CODES)
CONTROLLERS = tuple(controllers.CODES)
BASES = tuple(regressor.CODES)
FRICTIONS = tuple(friction.CODES)
SIGMA_TARGETS = ("initial", "zero")
#: Physical plant fields that a parameter jump may change.
JUMPABLE = ("J", "KE", "KT", "Ra", "Tl", "Td", "Tc", "B", "Ts")
#: Every name a command's ``--law`` takes: the adaptive laws, and ``pid`` (which selects the
#: PID controller, whose estimator runs but is not used). One list for ``simulate``,
#: ``run`` and ``reproduce``; :func:`law_overrides` turns a name into scenario overrides.
LAW_CHOICES = (*LAWS, "pid")
#: Float fields that may be infinite (``inf``: never / no limit).
INF_ALLOWED = ("jump_time", "u_limit", "rk4_tol")
#: Most output samples a run may hold (t_final / sample_dt + 1): about 5 GB of estimates,
#: P1 and signals for the section V basis.
MAX_SAMPLES = 10_000_000


def law_overrides(choice: str) -> dict[str, str]:
    """Scenario overrides for a name of :data:`LAW_CHOICES`.

    ``"pid"`` selects the PID controller; a law name selects that law (and, through
    :attr:`Scenario.controller_name`, its controller).

    Raises
    ------
    ScenarioError
        If ``choice`` is not in :data:`LAW_CHOICES`.
    """
    _choice("law", choice, LAW_CHOICES)
    return {"controller": "pid"} if choice == "pid" else {"law": choice}


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def _number(name: str, value: Any, allow_inf: bool = False) -> float:
    """``value`` as a float, refused unless a (finite) real number."""
    what = "a number (inf allowed)" if allow_inf else "a finite number"
    if not _is_number(value):
        raise ScenarioError(f"{name}={value!r} is not allowed; it must be {what}")
    x = float(value)
    if math.isnan(x) or (math.isinf(x) and not allow_inf):
        raise ScenarioError(f"{name}={value!r} is not allowed; it must be {what}")
    return x


def _integer(name: str, value: Any, minimum: int) -> int:
    if not (isinstance(value, numbers.Integral) and not isinstance(value, bool | np.bool_)):
        raise ScenarioError(f"{name}={value!r} is not allowed; it must be an integer >= {minimum}")
    if value < minimum:
        raise ScenarioError(f"{name}={value!r} is not allowed; it must be an integer >= {minimum}")
    return int(value)


def _sequence(name: str, value: Any, takes: str) -> list:
    """``value`` as a list, refused with a message if a scalar or not a sequence."""
    scalar = isinstance(value, np.ndarray) and value.ndim == 0
    if scalar or _is_number(value) or isinstance(value, str | bool | np.bool_) or value is None:
        raise ScenarioError(f"{name}={value!r} is a scalar; {name} takes {takes}")
    try:
        return list(value)
    except TypeError:
        raise ScenarioError(f"{name}={value!r} is not allowed; {name} takes {takes}") from None


def _vector(name: str, value: Any, takes: str, length: int | None = None) -> tuple[float, ...]:
    items = _sequence(name, value, takes)
    if length is not None and len(items) != length:
        raise ScenarioError(f"{name}={value!r} has {len(items)} entries; {name} takes {takes}")
    return tuple(_number(f"{name}[{i}]", v) for i, v in enumerate(items))


def _pairs(name: str, value: Any, takes: str) -> tuple[tuple[float, float], ...]:
    rows = _sequence(name, value, takes)
    out = []
    for i, row in enumerate(rows):
        out.append(_vector(f"{name}[{i}]", row, "two numbers (x1, x2)", 2))
    return tuple(out)


def _jump(value: Any) -> tuple[tuple[str, float], ...]:
    takes = f"(field, value) pairs or a dict {{field: value}}, fields in {list(JUMPABLE)}"
    if isinstance(value, dict):
        value = sorted(value.items())
    rows = _sequence("jump", value, takes)
    out = []
    for row in rows:
        if isinstance(row, str) or not isinstance(row, tuple | list) or len(row) != 2:
            raise ScenarioError(f"jump entry {row!r} is not allowed; jump takes {takes}")
        key, v = row
        _choice("jump field", key, JUMPABLE)
        out.append((key, _number(f"jump value {key}", v)))
    return tuple(out)


def _choice(name: str, value: Any, allowed: tuple[str, ...]) -> None:
    if not isinstance(value, str) or value not in allowed:
        raise ScenarioError(f"{name}={value!r} is not known; choose one of {list(allowed)}")


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ScenarioError(f"{name}={value!r} is not allowed; it must be a finite number > 0")


def _nonnegative(name: str, value: float, allow_inf: bool = False) -> None:
    ok = isinstance(value, int | float) and value >= 0 and (allow_inf or math.isfinite(value))
    if not ok:
        what = "a number >= 0 (inf allowed)" if allow_inf else "a finite number >= 0"
        raise ScenarioError(f"{name}={value!r} is not allowed; it must be {what}")


@dataclass(frozen=True)
class Scenario:
    """Everything one closed-loop run needs. Defaults are the paper's sim-a (section V-A).

    Plant (eqs. 1-3), friction, disturbances
        ``J`` inertia [kg m^2], ``KE`` back-emf [V/(rad/s)], ``KT`` torque constant
        [N m/A], ``Ra`` [ohm], ``La`` [H] (0: reduced model (2); > 0: model (1) with
        the armature current as a third state), ``Tl`` load and ``Td`` constant
        disturbance torque [N m]; ``friction`` in ``FRICTIONS`` with ``Tc`` Coulomb,
        ``Ts`` static (Stribeck), ``vs`` Stribeck velocity [rad/s], ``B`` viscous
        [N m/(rad/s)], ``friction_width`` (0: sgn, > 0: tanh(v/width)),
        ``plant_alpha`` (a1, a2, a3) for ``friction="smooth"``; a position ripple
        ``ripple_amplitude`` sin(``ripple_periods`` q); ``u_limit`` [V].
    Parameter jump and noise (section V-B)
        At ``jump_time`` the plant fields named in ``jump`` (pairs of name and value,
        names in ``JUMPABLE``) take their new values. ``noise_amplitude`` [rad] is
        uniform noise on the measured position, held for ``noise_dt`` [s], drawn from
        ``seed``.
    Reference
        x_d = ``ref_offset`` + ``ref_amplitude`` sin(``ref_omega`` t).
    Controller
        ``controller`` in ``CONTROLLERS`` or None (the ``finite-time`` law picks (30),
        every other law (10)); gains ``Lambda``, ``k1``, ``k2``,
        ``switch_width`` (0: sgn(s) in (30), > 0: sat(s/width)), PID ``kp, ki, kd``.
    Estimator
        ``law`` in ``LAWS`` (the paper's ``gradient``, ``sigma``, ``emod``, ``proposed``,
        ``finite-time``; and ``drem``, ``drem-ft``, ``composite``); ``basis`` in
        ``BASES`` with ``beta`` = (b1, b2, b3) of (4),
        ``rbf_centers`` ((x1, x2) pairs) and ``rbf_widths``; filter constant ``k`` (13),
        forgetting ``l`` (14), leakage gain ``kappa``; ``gamma`` the diagonal of Gamma
        (p values) or a p x p matrix; ``theta0`` = Theta_hat(0); ``sigma_target`` the
        leakage target of sigma/e-modification (``"zero"`` as printed in (27),
        ``"initial"`` = Theta_hat(0)); ``ft_delta`` regularisation of ||H1|| in (31);
        ``projection`` keeps theta_hat >= ``theta_min``.
    Run
        ``q0``, ``qdot0`` initial state, ``t_final`` [s], ``sample_dt`` output period [s],
        ``rk4_step`` step of the fast engine, which redoes a step as ``refine_substeps``
        sub-steps where |q_dot| < ``refine_band`` (the friction discontinuity), and in
        as many as its local error estimate asks where that is above ``rk4_tol``
        (relative to 1 + |x| on the plant and Theta_hat; ``inf``: never);
        ``rtol``/``atol``/``max_step`` of the blocks engine's solver;
        ``divergence_bound`` on any state's magnitude;
        ``sample_period`` (> 0: sampled-data controller), ``encoder_resolution``
        [rad/count] (0: exact), ``delay_samples`` of the command.
    """

    name: str = "custom"
    # plant
    J: float = 0.1
    KE: float = 0.2
    KT: float = 5.0
    Ra: float = 5.0
    La: float = 0.0
    Tl: float = 0.1
    Td: float = 0.0
    friction: str = "coulomb-viscous"
    Tc: float = 0.07
    B: float = 0.08
    Ts: float = 0.1
    vs: float = 0.05
    friction_width: float = 0.0
    plant_alpha: tuple[float, float, float] = (0.0, 0.07, 0.08)
    ripple_amplitude: float = 0.0
    ripple_periods: float = 0.0
    u_limit: float = math.inf
    jump_time: float = math.inf
    jump: tuple[tuple[str, float], ...] = ()
    noise_amplitude: float = 0.0
    noise_dt: float = 1e-3
    seed: int = 0
    # reference
    ref_amplitude: float = 0.1
    ref_omega: float = 2 * math.pi
    ref_offset: float = 0.0
    # controller
    controller: str | None = None
    Lambda: float = 50.0
    k1: float = 50.0
    k2: float = 1.0
    switch_width: float = 0.01
    kp: float = 4.0
    ki: float = 1.0
    kd: float = 0.1
    theta_floor: float = 1e-3
    # estimator
    law: str = "proposed"
    basis: str = "linear"
    beta: tuple[float, float, float] = (100.0, 1.0, 1000.0)
    rbf_centers: tuple[tuple[float, float], ...] = ()
    rbf_widths: tuple[float, float] = (0.1, 1.0)
    k: float = 0.001
    l: float = 1.0  # noqa: E741 - the paper's symbol
    kappa: float = 10.0
    gamma: tuple = (25.0, 5.0, 5.0, 5.0, 10.0, 5.0)
    theta0: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 5.0)
    sigma_target: str = "initial"
    ft_delta: float = 0.05
    projection: bool = True
    theta_min: float = 0.1
    # run
    q0: float = 0.1
    qdot0: float = 0.0
    t_final: float = 15.0
    sample_dt: float = 1e-3
    rk4_step: float = 2e-4
    refine_band: float = 5e-3
    refine_substeps: int = 20
    rk4_tol: float = 1e-4
    rtol: float = 1e-7
    atol: float = 1e-9
    max_step: float = 1e-3
    divergence_bound: float = 1e6
    sample_period: float = 0.0
    encoder_resolution: float = 0.0
    delay_samples: int = 0
    description: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        self._normalise()
        self._validate()

    def _set(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)

    def _normalise(self) -> None:
        """Check every field's type and shape; store numbers as float, vectors as tuples.

        A scalar given for a vector field, a string for a number, ``2`` for a boolean:
        each is refused with a :class:`ScenarioError` naming the field, the value and
        what the field takes.
        """
        for f in dataclasses.fields(self):
            name, value = f.name, getattr(self, f.name)
            if f.type == "float":
                self._set(name, _number(name, value, allow_inf=name in INF_ALLOWED))
            elif f.type == "bool":
                if not isinstance(value, bool | np.bool_):
                    raise ScenarioError(
                        f"{name}={value!r} is not allowed; it must be true or false"
                    )
                self._set(name, bool(value))
            elif f.type == "str" and not isinstance(value, str):
                raise ScenarioError(f"{name}={value!r} is not allowed; it must be a string")
        self._set("seed", _integer("seed", self.seed, 0))
        self._set("refine_substeps", _integer("refine_substeps", self.refine_substeps, 1))
        self._set("delay_samples", _integer("delay_samples", self.delay_samples, 0))
        if self.controller is not None:
            _choice("controller", self.controller, CONTROLLERS)
        _choice("basis", self.basis, BASES)
        self._set("jump", _jump(self.jump))
        self._set("beta", _vector("beta", self.beta, "three numbers > 0 (b1, b2, b3) of (4)", 3))
        self._set("plant_alpha", _vector("plant_alpha", self.plant_alpha, "(a1, a2, a3)", 3))
        self._set("rbf_widths", _vector("rbf_widths", self.rbf_widths, "two widths > 0", 2))
        self._set(
            "rbf_centers",
            _pairs("rbf_centers", self.rbf_centers, "(x1, x2) pairs, e.g. ((0, 0), (0.1, 0))"),
        )
        p, names = self.n_params, self.param_names
        self._set(
            "theta0",
            _vector("theta0", self.theta0, f"{p} numbers, one per parameter {names}"),
        )
        takes = f"the {p} diagonal entries of Gamma or a {p}x{p} matrix"
        rows = _sequence("gamma", self.gamma, takes)
        try:
            g = np.asarray(rows, dtype=float)
        except (TypeError, ValueError):
            raise ScenarioError(
                f"gamma={self.gamma!r} is not allowed; gamma takes {takes} (numbers)"
            ) from None
        if g.ndim not in (1, 2):
            raise ScenarioError(f"gamma has shape {g.shape}; gamma takes {takes}")
        self._set("gamma", tuple(map(tuple, g.tolist())) if g.ndim == 2 else tuple(g.tolist()))

    # -- validation -------------------------------------------------------------------
    def _validate(self) -> None:
        _choice("law", self.law, LAWS)
        _choice("friction", self.friction, FRICTIONS)
        _choice("sigma_target", self.sigma_target, SIGMA_TARGETS)
        for name in (
            "J",
            "KE",
            "KT",
            "Ra",
            "Lambda",
            "k1",
            "k2",
            "k",
            "l",
            "vs",
            "t_final",
            "sample_dt",
            "noise_dt",
            "rk4_step",
            "rtol",
            "atol",
            "max_step",
            "divergence_bound",
            "theta_floor",
        ):
            _positive(name, getattr(self, name))
        for name in (
            "La",
            "Tl",
            "Tc",
            "B",
            "Ts",
            "friction_width",
            "switch_width",
            "kp",
            "ki",
            "kd",
            "noise_amplitude",
            "ft_delta",
            "kappa",
            "sample_period",
            "encoder_resolution",
            "ripple_periods",
            "theta_min",
        ):
            _nonnegative(name, getattr(self, name))
        _nonnegative("jump_time", self.jump_time, allow_inf=True)
        _nonnegative("u_limit", self.u_limit, allow_inf=True)
        _nonnegative("refine_band", self.refine_band)
        if not (isinstance(self.rk4_tol, int | float) and self.rk4_tol > 0):
            raise ScenarioError(
                f"rk4_tol={self.rk4_tol!r} is not allowed; it must be a number > 0 (inf allowed)"
            )
        self._on_step_grid("sample_dt", self.sample_dt, "")
        held = ": the fast engine reads held inputs (noise, the jump) at the start of a step"
        if self.noise_amplitude > 0:
            self._on_step_grid("noise_dt", self.noise_dt, held)
        if self.jump and math.isfinite(self.jump_time):
            self._on_step_grid("jump_time", self.jump_time, held)
        if len(self.beta) != 3 or min(self.beta) <= 0:
            raise ScenarioError(f"beta={self.beta!r} must be three numbers > 0")
        if self.basis == "rbf":
            if not self.rbf_centers or any(len(c) != 2 for c in self.rbf_centers):
                raise ScenarioError(
                    f"rbf_centers={self.rbf_centers!r}: basis 'rbf' needs (x1, x2) pairs"
                )
            if len(self.rbf_widths) != 2 or min(self.rbf_widths) <= 0:
                raise ScenarioError(f"rbf_widths={self.rbf_widths!r} must be two numbers > 0")
        p = self.n_params
        if len(self.theta0) != p:
            raise ScenarioError(
                f"theta0={self.theta0!r} has {len(self.theta0)} entries; basis "
                f"{self.basis!r} has {p} parameters {self.param_names}"
            )
        if self.theta0[-1] == 0.0:
            raise ScenarioError(
                "theta0[-1]=0 is not allowed: controls (10) and (30) divide by theta_hat; "
                "start theta_hat away from zero (the paper uses 5)"
            )
        if self.projection and self.theta0[-1] < self.theta_min:
            raise ScenarioError(
                f"theta0[-1]={self.theta0[-1]!r} lies below theta_min={self.theta_min!r} "
                "of the projection"
            )
        gm = self.gamma_matrix
        if gm.shape != (p, p):
            raise ScenarioError(
                f"gamma has shape {np.shape(self.gamma)}; expected {p} diagonal entries or "
                f"a {p}x{p} matrix"
            )
        if (
            not np.all(np.isfinite(gm))
            or not np.allclose(gm, gm.T)
            or (np.linalg.eigvalsh(gm)[0] <= 0)
        ):
            raise ScenarioError(
                f"gamma={self.gamma!r} is not symmetric positive definite "
                f"(eigenvalues {np.round(np.linalg.eigvals(gm), 6).tolist()})"
            )
        if self.sample_dt > self.t_final:
            raise ScenarioError(f"sample_dt={self.sample_dt} exceeds t_final={self.t_final}")
        samples = self.t_final / self.sample_dt
        if samples > MAX_SAMPLES:
            raise ScenarioError(
                f"t_final={self.t_final:g} with sample_dt={self.sample_dt:g} makes "
                f"{samples:.3g} output samples; at most {MAX_SAMPLES:.0e} are allowed "
                "(raise sample_dt or shorten t_final)"
            )

    # -- derived quantities -----------------------------------------------------------
    def _on_step_grid(self, name: str, value: float, why: str) -> None:
        steps = value / self.rk4_step
        if abs(steps - round(steps)) > 1e-9 * max(steps, 1.0):
            raise ScenarioError(
                f"{name}={value} must be a whole multiple of rk4_step={self.rk4_step}{why}"
            )

    @property
    def n_params(self) -> int:
        """Length p of Theta for this basis."""
        count = plain(regressor.n_params)  # a Python call of the kernel would compile it
        return int(count(regressor.CODES[self.basis], len(self.rbf_centers)))

    @property
    def param_names(self) -> list[str]:
        """Names of the entries of Theta in the paper's order."""
        if self.basis == "linear":
            return ["K2/J", "Tl/J", "a1/J", "a2/J", "a3/J", "theta"]
        if self.basis == "reduced":
            return ["(K2+a3)/J", "Tl/J", "a1/J", "a2/J", "theta"]
        nodes = [f"w{i + 1}" for i in range(len(self.rbf_centers))]
        return nodes + ["a1/J", "a2/J", "(K2+a3)/J", "theta"]

    @property
    def controller_name(self) -> str:
        """The controller in use: explicit, else (30) for the finite-time law, else (10)."""
        if self.controller is not None:
            return self.controller
        return "finite-time" if self.law == "finite-time" else "adaptive"

    @property
    def gamma_matrix(self) -> np.ndarray:
        """Gamma as a (p, p) array."""
        g = np.asarray(self.gamma, dtype=float)
        return np.diag(g) if g.ndim == 1 else g

    @property
    def leakage_target(self) -> np.ndarray:
        """Target of the sigma/e-modification leakage: 0 or Theta_hat(0)."""
        t0 = np.asarray(self.theta0, dtype=float)
        return np.zeros_like(t0) if self.sigma_target == "zero" else t0

    @property
    def has_armature(self) -> bool:
        """True when the full model (1) with armature current is simulated."""
        return self.La > 0

    def plant_values(self, after_jump: bool = False) -> dict[str, float]:
        """Physical plant parameters before (or after) the jump."""
        values = {name: float(getattr(self, name)) for name in JUMPABLE}
        if after_jump:
            values.update(dict(self.jump))
        return values

    def plant_array(self, after_jump: bool = False) -> np.ndarray:
        """The ``pp`` array of :mod:`servolab.kernels.plant`."""
        v = self.plant_values(after_jump)
        pp = np.zeros(plant_k.N_PLANT_PARAMS)
        pp[plant_k.J], pp[plant_k.KE], pp[plant_k.KT] = v["J"], v["KE"], v["KT"]
        pp[plant_k.RA], pp[plant_k.LA], pp[plant_k.TL] = v["Ra"], self.La, v["Tl"]
        pp[plant_k.TD] = v["Td"]
        pp[plant_k.RIPPLE_AMPLITUDE] = self.ripple_amplitude
        pp[plant_k.RIPPLE_PERIODS] = self.ripple_periods
        return pp

    def friction_array(self, after_jump: bool = False) -> np.ndarray:
        """The ``fp`` array of :mod:`servolab.kernels.friction` for the plant friction."""
        v = self.plant_values(after_jump)
        if self.friction == "coulomb-viscous":
            return np.array([v["Tc"], v["B"], self.friction_width])
        if self.friction == "smooth":
            return np.array([*self.plant_alpha, *self.beta])
        return np.array([v["Tc"], v["Ts"], self.vs, v["B"], self.friction_width])

    def true_theta(self, after_jump: bool = False) -> np.ndarray:
        """The parameter vector Theta that the estimator should learn (paper's order).

        Reading of section V: W1 = [K2/J, (Tl + Td)/J], W2 = [a1, a2, a3]/J with
        (a1, a2, a3) = (0, Tc, B) for Coulomb-viscous friction (tanh(1000 v) stands
        for sgn(v)), the plant's own alphas for the smooth model, and
        (Ts - Tc, Tc, B) for Stribeck friction (an approximation: (4) is not the
        Stribeck curve); theta = K1/J = KT/(Ra J). RBF weights have no true value (NaN).
        """
        v = self.plant_values(after_jump)
        J = v["J"]
        if self.friction == "smooth":
            a = np.asarray(self.plant_alpha)
        elif self.friction == "stribeck":
            a = np.array([v["Ts"] - v["Tc"], v["Tc"], v["B"]])
        else:
            a = np.array([0.0, v["Tc"], v["B"]])
        k1 = v["KT"] / v["Ra"]
        k2 = v["KT"] * v["KE"] / v["Ra"]
        w2 = a / J
        load = (v["Tl"] + v["Td"]) / J
        if self.basis == "linear":
            return np.array([k2 / J, load, w2[0], w2[1], w2[2], k1 / J])
        if self.basis == "reduced":
            return np.array([k2 / J + w2[2], load, w2[0], w2[1], k1 / J])
        nodes = np.full(len(self.rbf_centers), np.nan)
        return np.concatenate([nodes, [w2[0], w2[1], k2 / J + w2[2], k1 / J]])

    def replace(self, **changes: Any) -> Scenario:
        """A validated copy with ``changes`` applied; unknown field names are refused."""
        known = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            name = unknown[0]
            close = difflib.get_close_matches(name, sorted(known), n=3)
            hint = (
                f"did you mean {' or '.join(map(repr, close))}?"
                if close
                else f"known fields: {sorted(known)}"
            )
            raise ScenarioError(f"unknown scenario field {name!r}; {hint}")
        return dataclasses.replace(self, **changes)
