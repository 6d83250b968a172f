"""Linearised closed loop: an operating point of ``blocks.closed_loop`` and its spectrum.

The closed loop of section III (plant (3), control (10), filters (13), P1/Q1 (14),
law (21)) is time-invariant when the reference is constant, so regulation to a constant
position has equilibria. With Theta_hat = Theta the equilibrium reads

    q = q*, q' = 0, x2f = 0, Psi_f = Psi* = Psi(q*, 0, u*), P1 = Psi* Psi*^T / l, Q1 = 0,

with u* the voltage that holds the load (K1 u* = Tl + Td at zero speed). P1 has rank
one there: at rest the regressor is a constant vector, so Lemma 2's test says "not PE",
and every Theta_hat with Psi*^T (Theta_hat - Theta) = 0 is an equilibrium too. The
equilibria form a (p-1)-dimensional manifold and the linearisation has p - 1 zero
eigenvalues.

Analytic spectrum (model matched: plant friction ``Tc tanh(v/w) + B v`` with
w = 1/beta_3, so that the NN error eps of (12) vanishes near v = 0). In the
coordinates e1, s, r = Theta^T Psi_f - (x2 - x2f)/k, z = P1 Theta - Q1 the linearised
loop is block triangular:

* tracking   e1' = -Lambda e1 + s                                 -> -Lambda
* filters    x2f, Psi_f of (13) (r' = -r/k exactly)               -> -1/k   (p + 1 times)
* P1, Q1     of (14)                                              -> -l     (p^2 + p times)
* control + estimator: s' = -k1 s - w, w = Psi*^T dTheta_hat, and the law's
  dTheta_hat' = Gamma Psi* ds - Gamma M dTheta_hat - ... with M = mu Psi* Psi*^T
  (proposed (21): mu = kappa / l, the -kappa Gamma P1 of (29)); on w:
  [[-k1, -1], [g, -mu g]], g = Psi*^T Gamma Psi*, i.e. the roots of
  lambda^2 + (k1 + mu g) lambda + g (1 + k1 mu) = 0, and p - 1 zeros (directions with
  Psi*^T dTheta_hat = 0 change neither u nor anything else).

(29) alone, with s frozen, predicts eig(-kappa Gamma P1*) = {-kappa g / l, 0 (p - 1
times)}; the coupling through s turns -k1 and -kappa g / l into the pair above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np
from scipy.optimize import linear_sum_assignment

from servolab import blocks
from servolab.data import layout as md
from servolab.data.scenario import Scenario
from servolab.kernels import regressor as xk

#: Inputs of the linearised loop: the set point [rad] and a disturbance torque [N m].
LOOP_INPUTS = ("q_ref", "Td")
#: Laws whose linearisation at the equilibrium has the rank-one form M = mu Psi* Psi*^T.
ANALYTIC_LAWS = ("proposed", "gradient", "finite-time", "composite", "drem", "drem-ft")


def regulation_scenario(
    scenario: Scenario, q_ref: float = 0.0, friction_width: float | None = None
) -> Scenario:
    """``scenario`` regulating to the constant position ``q_ref``, ready to linearise.

    The reference becomes x_d = ``q_ref`` (amplitude 0), noise and the parameter jump are
    removed, the run starts at the set point and, unless ``friction_width`` is given or
    the scenario already has one, the plant's sgn(q') becomes tanh(q' beta_3): the
    model (4) with the true Theta is then exact near q' = 0, so the linearisation and
    the analytic spectrum describe the same system.
    """
    if friction_width is None:
        friction_width = scenario.friction_width or 1.0 / scenario.beta[2]
    return scenario.replace(
        ref_amplitude=0.0,
        ref_offset=float(q_ref),
        noise_amplitude=0.0,
        jump_time=math.inf,
        jump=(),
        q0=float(q_ref),
        qdot0=0.0,
        friction_width=float(friction_width),
    )


def _holding_voltage(sc: Scenario) -> float:
    """u* with K1 u* = Tl + Td + f(q*) at zero speed (reduced model (3))."""
    pp = sc.plant_array()
    from servolab.kernels import plant as pk

    torque = pp[pk.TL] + pp[pk.TD] + pk.ripple_torque(sc.ref_offset, pp)
    return float(torque * sc.Ra / sc.KT)


def _equilibrium_guess(sc: Scenario, theta_hat: np.ndarray) -> np.ndarray:
    """The analytic equilibrium in the state order of ``blocks.closed_loop``."""
    p = sc.n_params
    u_star = _holding_voltage(sc)
    psi = np.empty(p)
    m = md.pack(sc)
    xk.regressor(sc.ref_offset, 0.0, u_star, m.ints[md.I_BASIS], m.beta, m.centers, m.widths,
                 psi)  # fmt: skip
    x = np.zeros(md.state_size(md.n_plant(sc), p))
    lay = md.state_layout(md.n_plant(sc), p)
    x[0] = sc.ref_offset
    x[lay["psi_f"]] = psi
    x[lay["P1"]] = np.outer(psi, psi).ravel() / sc.l
    x[lay["theta_hat"]] = np.asarray(theta_hat, dtype=float)
    if sc.controller_name == "pid":
        x[lay["e_int"]] = u_star / sc.ki if sc.ki else 0.0
    return x[md.block_order(sc)]


@dataclass(frozen=True)
class Linearization:
    """A linearised closed loop with the operating point it was taken at.

    Attributes
    ----------
    scenario : Scenario
        The regulation scenario that was linearised.
    system : control.StateSpace
        ``ct.linearize`` of ``blocks.closed_loop(scenario)`` (state names copied).
    states : ndarray
        The operating point (closed-loop state order).
    residual : float
        max |f(x_op)| of the nonlinear right-hand side there.
    """

    scenario: Scenario
    system: ct.StateSpace
    states: np.ndarray
    residual: float

    @property
    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of the linearised closed loop."""
        return np.linalg.eigvals(self.system.A)


def operating_point(
    scenario: Scenario,
    q_ref: float = 0.0,
    theta_hat: np.ndarray | None = None,
    friction_width: float | None = None,
) -> tuple[Scenario, ct.InterconnectedSystem, ct.OperatingPoint, float]:
    """Equilibrium of ``blocks.closed_loop`` for regulation to ``q_ref``.

    The loop takes ``q_ref`` and ``Td`` as inputs (:data:`LOOP_INPUTS`);
    :func:`servolab.blocks.operating_point` holds q at ``q_ref`` and Theta_hat at
    ``theta_hat`` (default: the true Theta) and solves for the other states. Returns the
    regulation scenario, its closed loop, the ``ct.OperatingPoint`` and the residual
    max |f(x, u)| of every state equation.
    """
    sc = regulation_scenario(scenario, q_ref, friction_width)
    if sc.has_armature:
        raise NotImplementedError("linearize: the armature model (La > 0) is not supported")
    th = sc.true_theta() if theta_hat is None else np.asarray(theta_hat, dtype=float)
    if not np.all(np.isfinite(th)):
        raise ValueError("theta_hat must be given for a basis without true weights (rbf)")
    sys = blocks.closed_loop(sc, inputs=LOOP_INPUTS)
    op = blocks.operating_point(sys, q=sc.ref_offset, theta_hat=th, tol=1e-14)
    x = np.asarray(op.states, dtype=float)
    residual = float(np.max(np.abs(sys.dynamics(0.0, x, np.asarray(op.inputs, dtype=float)))))
    return sc, sys, op, residual


def analytic_equilibrium(
    scenario: Scenario,
    q_ref: float = 0.0,
    theta_hat: np.ndarray | None = None,
    friction_width: float | None = None,
) -> np.ndarray:
    """The equilibrium of the module docstring, in the state order of ``closed_loop``."""
    sc = regulation_scenario(scenario, q_ref, friction_width)
    th = sc.true_theta() if theta_hat is None else np.asarray(theta_hat, dtype=float)
    return _equilibrium_guess(sc, th)


def linearize(
    scenario: Scenario,
    q_ref: float = 0.0,
    theta_hat: np.ndarray | None = None,
    friction_width: float | None = None,
    eps: float = 1e-6,
) -> ct.StateSpace:
    """Linearise ``blocks.closed_loop`` at its regulation equilibrium (see module docstring).

    Parameters
    ----------
    scenario : Scenario
        Any scenario; it is turned into regulation to ``q_ref`` by
        :func:`regulation_scenario`.
    q_ref : float
        Set point [rad].
    theta_hat : array_like, optional
        Estimate at the operating point (default: the true Theta).
    friction_width : float, optional
        Width w of the plant's tanh(v / w) friction (default 1 / beta_3).
    eps : float
        Step of python-control's one-sided differences (its default 1e-6). At q' = 0
        the steepest term, tanh(1000 q'), is odd, so its one-sided difference is
        accurate to (1000 eps)^2 / 3.

    Returns
    -------
    control.StateSpace
        A, B, C, D with the closed loop's state, input and output names: inputs ``q_ref``
        [rad] and ``Td`` [N m] (:data:`LOOP_INPUTS`), so that python-control's own
        functions apply: ``ct.bode_plot(lin["q", "q_ref"])``,
        ``ct.step_response(lin["q", "Td"])``. ``lin["u", "Td"]`` is a closed-loop map:
        for margins break the loop at the plant input first, ``L = ct.feedback(K1 *
        ct.frd(lin["u", "Td"], w), -1)`` with K1 = KT/Ra, then ``ct.stability_margins(L)``
        (docs/analysis.md).
        The operating point and the residual there are :func:`linearization` 's.
    """
    return linearization(scenario, q_ref, theta_hat, friction_width, eps).system


def linearization(
    scenario: Scenario,
    q_ref: float = 0.0,
    theta_hat: np.ndarray | None = None,
    friction_width: float | None = None,
    eps: float = 1e-6,
) -> Linearization:
    """:func:`linearize` with the operating point, as a :class:`Linearization`."""
    sc, sys, op, residual = operating_point(scenario, q_ref, theta_hat, friction_width)
    lin = sys.linearize(op, eps=eps, copy_names=True)
    return Linearization(scenario=sc, system=lin, states=np.asarray(op.states), residual=residual)


def predicted_spectrum(
    scenario: Scenario, q_ref: float = 0.0, friction_width: float | None = None
) -> dict[str, np.ndarray]:
    """Analytic eigenvalues of the linearised regulation loop, by group.

    Groups: ``'tracking'`` (-Lambda), ``'filters'`` (-1/k, p + 1 times), ``'P1/Q1'``
    (-l, p^2 + p times), ``'control+estimator'`` (the pair of the module docstring) and
    ``'null'`` (p - 1 zeros: the equilibrium manifold). Also ``'(29)'``: the spectrum of
    -Gamma M alone (for the proposed law -kappa Gamma P1*, (29) with s frozen), for
    comparison; it is not part of the closed-loop spectrum.

    Valid for the reduced plant with the model (4) exact near q' = 0 (the default
    friction width 1 / beta_3) and the laws in ``ANALYTIC_LAWS`` with the controls (10)
    or (30) (the latter with sat(s / width): k1 becomes k1 + k2 / width).
    """
    sc = regulation_scenario(scenario, q_ref, friction_width)
    if sc.law not in ANALYTIC_LAWS:
        raise NotImplementedError(
            f"no analytic spectrum for law {sc.law!r}: its equilibrium is not at "
            f"Theta_hat = Theta; laws with one: {list(ANALYTIC_LAWS)}"
        )
    if sc.controller_name == "pid" or sc.has_armature:
        raise NotImplementedError("analytic spectrum: controls (10)/(30), reduced plant only")
    p = sc.n_params
    psi = _equilibrium_guess(sc, sc.true_theta())[3 : 3 + p]
    G = sc.gamma_matrix
    g = float(psi @ G @ psi)
    k1 = sc.k1
    if sc.controller_name == "finite-time":
        if sc.switch_width <= 0:
            raise NotImplementedError("(30) with sgn(s) is not differentiable at s = 0")
        k1 = k1 + sc.k2 / sc.switch_width
    if sc.law == "proposed":
        mu = sc.kappa / sc.l
    elif sc.law == "finite-time":
        if sc.ft_delta <= 0:
            raise NotImplementedError("(31) with ft_delta = 0 is not differentiable at H1 = 0")
        mu = sc.kappa * float(psi @ psi) / (sc.ft_delta * sc.l**2)
    elif sc.law == "composite":
        mu = sc.kappa / (1.0 + float(psi @ psi))
    else:  # gradient: no leakage; drem: P1 has rank one, DREM's mixing is switched off
        mu = 0.0
    if sc.law in ("drem", "drem-ft"):
        g_eff = 0.0  # no Psi s term either: Theta_hat is frozen near the equilibrium
        pair = np.array([-k1, 0.0])
    else:
        g_eff = g
        pair = np.roots([1.0, k1 + mu * g_eff, g_eff * (1.0 + k1 * mu)])
    m29 = -mu * G @ np.outer(psi, psi)
    return {
        "tracking": np.array([-sc.Lambda]),
        "filters": np.full(p + 1, -1.0 / sc.k),
        "P1/Q1": np.full(p * p + p, -sc.l),
        "control+estimator": np.sort_complex(pair.astype(complex)),
        "null": np.zeros(p - 1),
        "(29)": np.sort_complex(np.linalg.eigvals(m29).astype(complex)),
    }


def compare_spectrum(
    numeric: np.ndarray, predicted: dict[str, np.ndarray]
) -> list[dict[str, object]]:
    """Match numeric eigenvalues to the predicted groups (optimal one-to-one assignment).

    Returns one row per group: ``group``, ``count``, ``predicted`` (the distinct values),
    ``max_error`` (largest |numeric - predicted| of the group) and ``mean_error``
    (|mean numeric - mean predicted|: a repeated, defective eigenvalue spreads into a
    small cloud whose centre is far better determined than its members).
    """
    names = [k for k in predicted if k != "(29)"]
    values = np.concatenate([predicted[k] for k in names]).astype(complex)
    owner = np.concatenate([[k] * len(predicted[k]) for k in names])
    numeric = np.asarray(numeric, dtype=complex)
    if numeric.size != values.size:
        raise ValueError(f"{numeric.size} numeric eigenvalues, {values.size} predicted")
    cost = np.abs(numeric[:, None] - values[None, :])
    rows, cols = linear_sum_assignment(cost)
    rows_out = []
    for k in names:
        sel = cols[owner[cols] == k]
        num = numeric[rows[owner[cols] == k]]
        pred = values[sel]
        rows_out.append(
            {
                "group": k,
                "count": int(sel.size),
                "predicted": np.unique(np.round(pred, 6)),
                "max_error": float(np.max(np.abs(num - pred))) if sel.size else 0.0,
                "mean_error": float(abs(num.mean() - pred.mean())) if sel.size else 0.0,
            }
        )
    return rows_out
