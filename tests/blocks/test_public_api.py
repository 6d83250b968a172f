"""Issue 39: the blocks on python-control's public API; each numbered case of the issue."""

from __future__ import annotations

import multiprocessing
import pathlib
import pickle
import re
import warnings

import control as ct
import numpy as np
import pytest

import servolab as sl
from servolab import blocks
from servolab.errors import ScenarioError

TIGHT = {"rtol": 1e-8, "atol": 1e-10, "max_step": 1e-3}
SMOOTH = {"friction_width": 1e-3}
PRIVATE = re.compile(
    r"def _rhs|def _out\b|def _update_params|def _compute_static_io|_current_params|_getframe"
    r"|__class__ ="
)


def test_no_private_attribute_of_python_control_in_servolab():
    """No override of python-control's private methods, no read of its private state, no
    frame inspection, no class swap in the package."""
    root = pathlib.Path(sl.__file__).parent
    hits = [
        f"{path.relative_to(root)}:{i}: {line.strip()}"
        for path in sorted(root.rglob("*.py"))
        for i, line in enumerate(path.read_text().splitlines(), 1)
        if PRIVATE.search(line)
    ]
    assert not hits, hits


def _friction_torque(t, x, u, params):
    """A neighbour's friction torque, Fc tanh(qdot / 1e-3) [N m] (module level: it pickles)."""
    return np.array([-params["Fc"] * np.tanh(u[0] / 1e-3)])


def test_case1_a_loop_composes_beside_a_block_with_params_of_its_own():
    """python-control hands the merged params to every subsystem: the servolab loop
    ignores the neighbour's Fc (it raised 'unknown parameter(s) ['Fc']' before), and the
    neighbour gets it."""
    sc = sl.scenarios.get("sim-a", t_final=0.05)
    fr = ct.nlsys(None, _friction_torque, inputs=["qdot"], outputs=["Td"], params={"Fc": 0.02},
                  name="fr")  # fmt: skip
    loop = blocks.closed_loop(sc, inputs=["Td"])
    both = ct.interconnect([loop, fr], inplist=[], outlist=["q", "qdot"], check_unused=False)
    t = np.linspace(0.0, 0.05, 51)
    x0 = blocks.initial_state(sc)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        a = ct.input_output_response(both, t, 0.0, x0, solve_ivp_kwargs=TIGHT)
        b = ct.input_output_response(both, t, 0.0, x0, params={"Fc": 0.5}, solve_ivp_kwargs=TIGHT)
    assert np.max(np.abs(a.outputs[1] - b.outputs[1])) > 1e-3  # Fc reached the neighbour


def test_case2_operating_point_is_a_true_equilibrium_or_names_the_residual():
    # the PID set point: qdot was -0.0775, max |dx/dt| 0.39 (e_int not solved)
    pid = blocks.closed_loop(sl.scenarios.get("sim-a", controller="pid", ref_amplitude=0.0,
                                              **SMOOTH), inputs=["q_ref"])  # fmt: skip
    op = blocks.operating_point(pid, q=0.2)
    assert np.max(np.abs(pid.dynamics(0.0, op.states, op.inputs))) < 1e-9
    # the disturbance: (10) with (21) cannot hold q = 0.3 against Td (max 25 before)
    loop = blocks.closed_loop(sl.scenarios.get("sim-a", **SMOOTH), inputs=["q_ref", "Td"])
    with pytest.raises(ScenarioError, match=r"dtheta_hat\[\d\]/dt = .*largest residual"):
        blocks.operating_point(loop, q=0.3, inputs=[0.3, 0.05])
    # a PID integral held away from its set point has no equilibrium either
    with pytest.raises(ScenarioError, match=r"d\S+/dt = \S+ \(largest residual"):
        blocks.operating_point(pid, q=0.2, inputs=[0.0])
    # the composite law takes up Td with an estimate moved from the true Theta
    sc = sl.scenarios.get("sim-a", law="composite", **SMOOTH)
    loop = blocks.closed_loop(sc, inputs=["q_ref", "Td"])
    op = blocks.operating_point(loop, q=0.3, inputs=[0.3, 0.05])
    assert np.max(np.abs(loop.dynamics(0.0, op.states, op.inputs))) < 1e-9
    x = dict(zip(loop.state_labels, op.states, strict=True))
    assert x["q"] == 0.3 and x["theta_hat[1]"] != sc.true_theta()[1]


def _simulate_pickled(blob: bytes) -> np.ndarray:
    """A pickled block or loop, simulated for 20 ms (run in a spawned worker)."""
    sys_ = pickle.loads(blob)
    t = np.linspace(0.0, 0.02, 21)
    x0 = np.array([0.0, 0.0]) if sys_.nstates == 2 else blocks.initial_state()
    u = 1.0 if sys_.ninputs else 0.0
    return np.array(ct.input_output_response(sys_, t, u, x0, solve_ivp_kwargs=TIGHT).outputs)


def test_case3_blocks_and_loops_pickle_and_go_to_a_spawned_process_pool():
    systems = [blocks.plant(), blocks.closed_loop()]
    blobs = [pickle.dumps(s) for s in systems]
    for s, blob in zip(systems, blobs, strict=True):
        again = pickle.loads(blob)
        assert list(again.state_labels) == list(s.state_labels)
        assert type(again) is type(s)
    here = [_simulate_pickled(b) for b in blobs]
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        there = pool.map(_simulate_pickled, blobs)
    for a, b in zip(here, there, strict=True):
        np.testing.assert_array_equal(a, b)


def test_case4_a_users_interconnect_as_a_block_gets_no_false_warning():
    sc = sl.scenarios.get("sim-a", t_final=0.02)
    gp = ct.interconnect([blocks.plant(sc, friction_width=0.0)], inplist=["u"], inputs=["u"],
                         outlist=["q", "qdot", "q_meas"], outputs=["q", "qdot", "q_meas"],
                         name="plant")  # fmt: skip
    loop = blocks.closed_loop(sc, plant=gp)
    blocks.check_params(loop, {"Lambda": 40.0, "J": 0.1})  # known, in gp too: no error
    t = np.linspace(0.0, 0.02, 21)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mine = ct.input_output_response(loop, t, 0.0, blocks.initial_state(sc),
                                        params={"Lambda": 40.0, "J": 0.1},
                                        solve_ivp_kwargs=TIGHT)  # fmt: skip
    ours = ct.input_output_response(blocks.closed_loop(sc), t, 0.0, blocks.initial_state(sc),
                                    params={"Lambda": 40.0}, solve_ivp_kwargs=TIGHT)  # fmt: skip
    np.testing.assert_allclose(mine.outputs, ours.outputs, rtol=1e-6, atol=1e-9)


def test_case5_a_pid_runs_timeresponse_has_closed_loops_states(cached_run):
    sc = sl.scenarios.get("sim-a", controller="pid", t_final=0.2)
    tr = cached_run("sim-a", controller="pid", t_final=0.2).to_timeresponse("all")
    loop = blocks.closed_loop(sc)
    assert list(tr.state_labels) == list(loop.state_labels)  # e_int too
    np.testing.assert_array_equal(tr.states[:, 0], blocks.initial_state(sc))  # an X0


def test_case7_vector_and_matrix_signals_connect_by_base_name():
    """``psi`` and ``P1`` connect by their base names in a user's interconnect: P1's
    entries are named as python-control names a vector's (``P1[k]``, row major); with
    ``P1[i,j]`` python-control answered "couldn't find input signal"."""
    import control as ct

    sc = sl.scenarios.get("sim-a")
    p = len(sc.param_names)
    f, e = blocks.filters(sc), blocks.estimator(sc)
    sys = ct.interconnect(
        [f, e],
        connections=[["estimator.P1", "filters.P1"], ["estimator.psi", "filters.psi"]],
        inplist=["filters.qdot"], outlist=["estimator.theta_hat"],
    )  # fmt: skip
    # each entry of the estimator's P1 input is fed by the filters' entry of the same index
    # (rows: the subsystems' inputs in order; columns: their outputs)
    i_in = [e.input_labels.index(f"P1[{k}]") for k in range(p * p)]
    o_f = [f.output_labels.index(f"P1[{k}]") for k in range(p * p)]
    for k in range(p * p):
        row = sys.connect_map[f.ninputs + i_in[k]]
        assert row[o_f[k]] == 1 and row.sum() == 1, k


def test_case6_loop_transfer_and_friction_loop_name_their_signals():
    from servolab.analysis.describing import friction_loop
    from servolab.analysis.margins import loop_transfer

    sc = sl.scenarios.get("sim-a")
    L, H = loop_transfer(sc), friction_loop(sc)
    assert (L.name, L.input_labels, L.output_labels) == ("loop_transfer[sim-a]", ["u"],
                                                         ["u_return"])  # fmt: skip
    assert (H.name, H.input_labels, H.output_labels) == ("friction_loop[sim-a]", ["T_f"],
                                                         ["qdot"])  # fmt: skip


def test_case8_the_linearize_docstring_recommends_no_closed_loop_margin():
    from servolab.analysis import linear

    assert 'stability_margins(lin["u", "Td"])' not in linear.linearize.__doc__


def test_params_are_checked_where_servolab_is_called():
    with pytest.raises(ScenarioError, match=r"\['kapa'\] \(did you mean 'kappa'\?\)"):
        blocks.closed_loop(params={"kapa": 5.0})
    with pytest.raises(ScenarioError, match="J=-1"):
        blocks.closed_loop(params={"J": -1.0})  # a bad value, before any simulation
