"""The closed loop of servolab's blocks, and its equilibria.

:func:`closed_loop` joins the five blocks of :mod:`servolab.blocks.subsystems` (or your
own in their place) by signal name with ``ct.interconnect``; :func:`operating_point` finds
an equilibrium of such a loop as python-control's ``ct.OperatingPoint``, to linearise it
(:mod:`servolab.analysis.linear`).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from functools import partial

import control as ct
import numpy as np
from scipy.optimize import least_squares

from servolab.blocks.iosys import (
    ServoLoop,
    block_data,
    known_params,
    no_state_rate,
    one_pass,
    unknown_params_message,
)
from servolab.blocks.subsystems import (
    LOOP_INPUTS,
    SUBSYSTEMS,
    _default,
    controller,
    estimator,
    filters,
    plant,
    reference,
)
from servolab.data import layout as md
from servolab.data.scenario import Scenario
from servolab.data.signal_names import vector as _vec
from servolab.errors import ScenarioError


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
        ``sc.replace(friction_width=blocks.BLOCK_FRICTION_WIDTH)`` (see
        :func:`~servolab.blocks.subsystems.plant`).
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
