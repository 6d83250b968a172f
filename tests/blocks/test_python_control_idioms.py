"""The blocks as a python-control user drives them: named params, inputs, solvers, results."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import warnings

import control as ct
import numpy as np
import pytest

import servolab as sl
from servolab import blocks
from servolab.blocks import subsystems
from servolab.errors import ScenarioError

T = np.linspace(0.0, 0.5, 501)
TIGHT = {"rtol": 1e-8, "atol": 1e-10, "max_step": 1e-3}


def _step_response(sys_, **kw):
    return ct.input_output_response(sys_, T, 1.0, [0.0, 0.0], solve_ivp_kwargs=TIGHT, **kw)


def test_a_named_override_changes_the_plant_response_as_the_physics_says():
    """J doubled: the table accelerates half as fast from rest (K1 u - Tl - Tc = 0.83 N m)."""
    sc = sl.scenarios.get("sim-a")
    base = _step_response(blocks.plant(sc))
    heavy = _step_response(blocks.plant(sc), params={"J": 0.2})
    # early on, before the viscous and back-emf terms matter, qdot ~ (K1 u - Tl - Tc) t / J
    i = 10  # t = 0.01 s
    ratio = heavy.outputs[1][i] / base.outputs[1][i]
    assert ratio == pytest.approx(0.5, rel=0.02)
    # and an override through the interconnection does the same as one through the call
    loop = ct.interconnect([blocks.plant(sc, measured=False)], inplist=["u"],
                           outlist=["q", "qdot"], params={"J": 0.2})  # fmt: skip
    via_interconnect = _step_response(loop)
    np.testing.assert_allclose(via_interconnect.outputs, heavy.outputs[:2], rtol=1e-9, atol=1e-12)


def test_each_block_lists_its_params_under_the_scenarios_names():
    sc = sl.scenarios.get("sim-a")
    for name in blocks.SUBSYSTEMS:
        block = getattr(blocks, name)(sc)
        assert set(block.params) == set(blocks.PARAMS[name])
        for key, value in block.params.items():
            # a plant you build is smooth (case 2 of issue 22); the rest is the scenario's
            want = blocks.BLOCK_FRICTION_WIDTH if key == "friction_width" else getattr(sc, key)
            assert value == want, key


def test_an_override_of_the_closed_loop_reaches_the_estimator():
    sc = sl.scenarios.get("sim-a", t_final=0.05)
    loop = blocks.closed_loop(sc)
    x0 = blocks.initial_state(sc)
    t = np.linspace(0, 0.05, 51)  # doubling Gamma[0] moves theta_hat[0] from 1.2 to 2.0
    a = ct.input_output_response(loop, t, 0, x0, solve_ivp_kwargs=TIGHT)
    b = ct.input_output_response(loop, t, 0, x0, params={"gamma": [50, 5, 5, 5, 10, 5]},
                                 solve_ivp_kwargs=TIGHT)  # fmt: skip
    k = loop.output_labels.index("theta_hat[0]")
    assert abs(b.outputs[k][-1] - a.outputs[k][-1]) > 1e-3 * abs(a.outputs[k][-1])


@pytest.mark.parametrize("make", [blocks.plant, blocks.closed_loop])
def test_an_unknown_param_is_refused_and_named_where_servolab_is_called(make):
    """python-control hands every block the keys of all: a block ignores those it does
    not know (issue 39); check_params and closed_loop(params=) name a misspelt one."""
    sc = sl.scenarios.get("sim-a", t_final=0.1)
    sys_ = make(sc)
    with pytest.raises(ScenarioError, match=r"unknown parameter\(s\) \['Jay'\].*'J'"):
        blocks.check_params(sys_, {"Jay": 0.2})
    with pytest.raises(ScenarioError, match=r"unknown parameter\(s\) \['Jay'\].*'J'"):
        blocks.closed_loop(sc, params={"Jay": 0.2})
    x0 = blocks.initial_state(sc) if sys_.ninputs == 0 else np.zeros(sys_.nstates)
    kw = {"solve_ivp_kwargs": TIGHT}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ignored = ct.input_output_response(sys_, T[:10], 0.0, x0, params={"Jay": 0.2}, **kw)
    plain = ct.input_output_response(sys_, T[:10], 0.0, x0, **kw)
    np.testing.assert_array_equal(ignored.outputs, plain.outputs)


def test_a_size_setting_cannot_be_changed_through_params():
    with pytest.raises(ScenarioError, match="'basis' is fixed when a block is built"):
        blocks.check_params(blocks.filters(), {"basis": "rbf"})


def test_a_bad_override_value_is_refused_like_a_scenario_field():
    with pytest.raises(ScenarioError, match="J=-1"):
        _step_response(blocks.plant(), params={"J": -1.0})


def test_the_sticking_band_of_sim_a():
    assert blocks.sticking_band() == pytest.approx((0.03, 0.17))


def test_a_torque_step_through_the_td_input_moves_the_table():
    sc = sl.scenarios.get("sim-a", t_final=0.12)
    loop = blocks.closed_loop(sc, inputs=["Td"])
    assert loop.input_labels == ["Td"]
    t = np.linspace(0, 0.12, 121)  # the kick moves q by 1.5e-3 rad within 0.06 s
    x0 = blocks.initial_state(sc)
    quiet = ct.input_output_response(loop, t, 0.0, x0, solve_ivp_kwargs=TIGHT)
    kicked = ct.input_output_response(loop, t, np.where(t >= 0.06, 0.5, 0.0), x0,
                                      solve_ivp_kwargs=TIGHT)  # fmt: skip
    q = loop.output_labels.index("q")
    before = t < 0.06
    np.testing.assert_allclose(kicked.outputs[q][before], quiet.outputs[q][before], atol=1e-9)
    assert np.max(np.abs(kicked.outputs[q] - quiet.outputs[q])) > 1e-4


def test_a_set_point_through_the_reference_input_is_tracked():
    # at the set point the table rests: a smooth friction, as closed_loop's docstring says
    sc = sl.scenarios.get("sim-a", q0=0.0, friction_width=blocks.BLOCK_FRICTION_WIDTH)
    loop = blocks.closed_loop(sc, inputs=["q_ref"])
    assert [s.name for s in loop.syslist][0] == "reference"
    t = np.linspace(0, 1.0, 1001)
    r = ct.input_output_response(loop, t, 0.2, blocks.initial_state(sc), solve_ivp_kwargs=TIGHT)
    assert r.outputs[loop.output_labels.index("q_ref")][-1] == pytest.approx(0.2)
    assert r.outputs[loop.output_labels.index("q")][-1] == pytest.approx(0.2, abs=2e-3)


def test_reference_stands_for_the_three_reference_signals():
    loop = blocks.closed_loop(inputs=["reference", "Td", "noise"])
    assert loop.input_labels == ["q_ref", "qd_ref", "qdd_ref", "Td", "noise"]
    assert "reference" not in [s.name for s in loop.syslist]


def test_loop_inputs_are_checked():
    with pytest.raises(ScenarioError, match="'torque'"):
        blocks.closed_loop(inputs=["torque"])


def test_the_noise_input_adds_to_the_measured_position():
    plant = blocks.plant(inputs=["u", "noise"])
    r = ct.input_output_response(plant, T[:50], [np.zeros(50), np.full(50, 0.01)], [0.1, 0.0])
    assert r.outputs["q_meas"][0] == pytest.approx(0.11)
    assert r.outputs["q"][0] == pytest.approx(0.1)  # the true position


def test_linearising_across_the_exact_sgn_warns_and_says_what_to_do():
    exact = blocks.plant(friction_width=0.0)
    with pytest.warns(RuntimeWarning, match="friction_width"):
        lin = ct.linearize(exact, [0.0, 0.0], [0.0])
    assert abs(lin.A[1, 1]) > 1e5  # the difference across the jump the warning is about
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        smooth = ct.linearize(blocks.plant(), [0.0, 0.0], [0.0])  # friction_width 1e-3
        ct.linearize(exact, [0.0, 0.5], [0.0])  # away from rest: no warning
    # tanh(v / w): slope -(K2 + B + Tc / w) / J at rest, K2 = KT KE / Ra = 0.2
    assert smooth.A[1, 1] == pytest.approx(-(0.2 + 0.08 + 0.07 / 1e-3) / 0.1, rel=1e-4)


def test_linearising_the_paper_closed_loop_at_rest_warns():
    sc = sl.scenarios.get("sim-a", ref_amplitude=0.0, q0=0.0)
    loop = blocks.closed_loop(sc)
    with pytest.warns(RuntimeWarning, match="sgn"):
        ct.linearize(loop, blocks.initial_state(sc), [])


def test_why_the_paper_loop_keeps_the_exact_sgn(cached_run):
    """The plant docstring: a 1e-4 width moves Theta_hat(15) of sim-a (proposed) by about
    1.6e-4, a 1e-3 width by up to 1e-2: beyond the engines' 1.8e-5 agreement."""
    exact = cached_run("sim-a", law="proposed").theta_hat[-1]
    moved = {
        w: np.max(np.abs(sl.simulate(sl.scenarios.get("sim-a", friction_width=w)).theta_hat[-1]
                         - exact))
        for w in (1e-4, 1e-3)
    }  # fmt: skip
    assert 1.2e-4 < moved[1e-4] < 2e-4
    assert 5e-3 < moved[1e-3] <= 1e-2


# -- issue 22: each case as a python-control user writes it -----------------------------
SMOOTH = {"friction_width": 1e-3}


def test_case1_linearize_takes_an_operating_point():
    plant = sl.blocks.plant(sl.scenarios.get("sim-a"))
    op = ct.find_operating_point(plant, [0.0, 0.0], [0.1])
    lin = ct.linearize(plant, op)
    np.testing.assert_allclose(lin.A, ct.linearize(plant, op.states, op.inputs).A)
    assert lin.output_labels == ["q", "qdot", "q_meas"]  # the names survive linearising
    loop = sl.blocks.closed_loop(sl.scenarios.get("sim-a", **SMOOTH), inputs=["q_ref"])
    op = sl.blocks.operating_point(loop, q=0.3)
    assert ct.linearize(loop, op).B.shape == (loop.nstates, 1)


CASE2 = textwrap.dedent(
    """
    import sys, time
    import control as ct, numpy as np
    import servolab as sl
    plant = sl.blocks.plant(sl.scenarios.get("sim-a"), measured=False)  # reads q, not q_meas
    pd = ct.ss([], [], [], [[20.0, -20.0, -2.0]], inputs=["r", "q", "qdot"], outputs=["u"],
               name="pd")
    loop = ct.interconnect([plant, pd], inplist=["r"], inputs=["r"], outlist=["q", "qdot"])
    t = np.linspace(0, 2, 201)
    for method in ("RK45", "LSODA"):
        r = ct.input_output_response(loop, t, 0.5, [0, 0], solve_ivp_method=method)
        print(method, r.outputs[0][-1], r.outputs[1][-1])
    """
)


def test_case2_a_users_set_point_loop_around_a_scenarios_plant_finishes():
    """It ground for 134 s (RK45) with the exact sgn; a plant you build is smooth now."""
    proc = subprocess.run([sys.executable, "-c", CASE2], capture_output=True, text=True,
                          timeout=90)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "Unused output" not in proc.stderr  # measured=False: no q_meas output
    lo, hi = blocks.sticking_band()
    for line in proc.stdout.splitlines():
        _, q_end, qdot_end = line.split()
        # at rest 20 (0.5 - q) is a voltage the friction holds (the band [0.03, 0.17] V)
        assert abs(float(qdot_end)) < 5e-3
        assert lo - 0.01 <= 20 * (0.5 - float(q_end)) <= hi + 0.01
    sc = sl.scenarios.get("sim-a")
    assert blocks.plant(sc, friction_width=0).params["friction_width"] == 0.0  # exact sgn
    loop = blocks.closed_loop(sc)  # the paper's loop keeps the exact sgn
    assert loop.syslist[blocks.SUBSYSTEMS.index("plant")].params["friction_width"] == 0.0


def test_case3_one_naming_for_blocks_loop_result_and_timeresponse(cached_run):
    from servolab.data.signal_names import SIGNALS

    def base(name):
        return name.split("[")[0] + ("[i,j]" if "," in name else "[i]" if "[" in name else "")

    sc = sl.scenarios.get("sim-a")
    loop = blocks.closed_loop(sc)
    names = {*loop.output_labels, *loop.state_labels}
    for b in loop.syslist:
        names |= {*b.input_labels, *b.output_labels, *b.state_labels}
    tr = cached_run("sim-a", t_final=0.2).to_timeresponse("all")
    names |= {*tr.output_labels, *tr.state_labels}
    assert {base(n) for n in names} <= set(SIGNALS)
    assert set(loop.output_labels) <= set(tr.output_labels)
    assert list(loop.state_labels) == list(tr.state_labels)  # no e_int: not a PID
    res = cached_run("sim-a", t_final=0.2)
    np.testing.assert_array_equal(tr.outputs["q"], res.q)  # q is the true position everywhere
    np.testing.assert_array_equal(tr.outputs["q_meas"], res.q_meas)
    np.testing.assert_array_equal(tr.states[f"P1[{1 * res.P1.shape[1] + 2}]"], res.P1[:, 1, 2])
    np.testing.assert_array_equal(tr.outputs["theta_hat[5]"], res.theta_hat[:, 5])


def test_case4_a_result_unpacks_like_a_python_control_response(cached_run):
    sc = sl.scenarios.get("sim-a", t_final=0.2)
    tr = cached_run("sim-a", t_final=0.2).to_timeresponse()
    t, y = tr
    assert y.shape == (len(tr.output_labels), t.size)
    assert tr.params["J"] == sc.J and tr.params["kappa"] == sc.kappa
    loop = blocks.closed_loop(sc)
    # the params are the loop's: they go straight back into a simulation of it
    ct.input_output_response(loop, T[:3], 0.0, blocks.initial_state(sc), params=tr.params)


def test_case6_operating_point_of_a_set_point_loop():
    loop = sl.blocks.closed_loop(sl.scenarios.get("sim-a", **SMOOTH), inputs=["q_ref"])
    op = sl.blocks.operating_point(loop, q=0.3)
    assert isinstance(op, ct.OperatingPoint) and op.inputs.tolist() == [0.3]
    x = dict(zip(loop.state_labels, op.states, strict=True))
    assert x["q"] == 0.3 and x["theta_hat[5]"] == 10.0 and abs(x["qdot"]) < 1e-12
    assert np.max(np.abs(loop.dynamics(0.0, op.states, op.inputs))) < 1e-9
    exact = sl.blocks.closed_loop(sl.scenarios.get("sim-a"), inputs=["q_ref"])
    with pytest.raises(ScenarioError, match="friction_width=1e-3"):
        sl.blocks.operating_point(exact, q=0.3)


def test_case7_update_and_output_functions_take_the_public_params():
    plant = sl.blocks.plant(sl.scenarios.get("sim-a"))
    x, u = [0.0, 0.5], [1.0]
    np.testing.assert_allclose(plant.updfcn(0.0, x, u, plant.params), plant.dynamics(0.0, x, u))
    heavy = plant.updfcn(0.0, x, u, {**plant.params, "J": 0.2})
    assert heavy[1] == pytest.approx(plant.dynamics(0.0, x, u)[1] / 2)
    np.testing.assert_allclose(plant.outfcn(0.0, x, u, plant.params), [0.0, 0.5, 0.0])
    assert not [k for k in plant.params if k.startswith("_")]


def test_case8_a_diverging_sampled_loop_says_why():
    from servolab.blocks import sampled_loop as sb
    from servolab.errors import SimulationDiverged

    sc = sl.scenarios.get("sim-a")
    loop = sb.sampled_closed_loop(sc)
    with pytest.raises(SimulationDiverged, match="exp-"):
        ct.input_output_response(loop, np.arange(40) * loop.dt, 0, sb.sampled_initial_state(sc))


def test_case9_a_readable_default_plot_and_chosen_signals(cached_run):
    import matplotlib.pyplot as plt

    res = cached_run("sim-a", t_final=0.2)
    cp = ct.time_response_plot(res.to_timeresponse())
    assert cp.axes.shape == (4, 1)  # q, q_ref, e1, u: not 13 stacked panels
    plt.close(cp.figure)
    tr = res.to_timeresponse(["u", "theta_hat"])
    assert tr.output_labels == ["u"] + [f"theta_hat[{i}]" for i in range(6)]
    cp = res.plot(["e1", "s"])
    assert cp.axes.shape == (2, 1)
    plt.close(cp.figure)
    with pytest.raises(ScenarioError, match=r"\['theta'\] not known; choose from"):
        res.to_timeresponse(["theta"])


def test_case10_a_misspelt_key_in_your_own_interconnect_is_caught():
    pd = ct.nlsys(None, lambda t, x, u, p: [-20 * u[0] - 2 * u[1]], inputs=["q", "qdot"],
                  outputs=["u"], name="pd")  # fmt: skip
    loop = ct.interconnect([blocks.plant(measured=False), pd], inplist=[], outlist=["q"])
    with pytest.raises(ScenarioError, match="did you mean 'kappa'"):
        blocks.check_params(loop, {"kapa": 5})
    blocks.check_params(loop, {"J": 0.2})  # a key the plant knows passes


def test_case11_one_pass_asks_each_output_once_per_right_hand_side():
    """python-control settles the loop's outputs in four passes; blocks.one_pass (the
    blocks engine's) evaluates each block once, and the filters' two functions share
    one regressor."""
    sc = sl.scenarios.get("sim-a")
    loop = blocks.closed_loop(sc)
    calls = {}
    for b in loop.syslist:
        for kind in ("outfcn", "updfcn"):
            f = getattr(b, kind)
            if f is not None:

                def counted(*a, _f=f, _k=(b.name, kind)):
                    calls[_k] = calls.get(_k, 0) + 1
                    return _f(*a)

                setattr(b, kind, counted)
    regressors = []
    real = subsystems._regressor_kernel
    subsystems._regressor_kernel = lambda *a: regressors.append(1) or real(*a)
    try:
        blocks.one_pass(loop).dynamics(0.01, blocks.initial_state(sc), np.zeros(0))
    finally:
        subsystems._regressor_kernel = real
    assert {k: v for k, v in calls.items() if k[1] == "outfcn"} == {
        (n, "outfcn"): 1 for n in ("reference", "plant", "filters", "controller")
    }
    assert len(regressors) == 1  # the update reuses the output's


def test_case11_the_blocks_engine_reports_progress(monkeypatch, capsys):
    import importlib

    sim = importlib.import_module("servolab.simulation")
    monkeypatch.setattr(sim, "PROGRESS_AFTER", 0.0)
    monkeypatch.setattr(sim, "PROGRESS_EVERY", 0.05)
    monkeypatch.delenv(sim.NOTICE_VARIABLE, raising=False)
    sc = sl.scenarios.get("sim-a", t_final=0.12, sample_dt=0.01)
    sl.simulate(sc, engine="blocks")
    lines = capsys.readouterr().err.splitlines()
    assert [ln for ln in lines if "blocks engine at t = 0.05 s of 0.12 s" in ln]
    sl.simulate(sc, engine="blocks", progress=False)
    assert "blocks engine at" not in capsys.readouterr().err
    monkeypatch.setenv(sim.NOTICE_VARIABLE, "0")  # as the book build sets it
    sl.simulate(sc, engine="blocks")
    assert "blocks engine at" not in capsys.readouterr().err


def _one_pass_pairs(loop, sc, n=12, seed=3):
    """(one_pass's, python-control's) rates and outputs of ``loop`` at random states,
    inputs and times."""
    flat = blocks.one_pass(loop)
    rng = np.random.default_rng(seed)
    x0 = blocks.initial_state(sc)
    for _ in range(n):
        x = x0 + 0.1 * rng.standard_normal(x0.shape)
        u = rng.standard_normal(loop.ninputs)
        t = float(rng.uniform(0.0, 15.0))
        yield (flat.dynamics(t, x, u), loop.dynamics(t, x, u))
        yield (flat.output(t, x, u), loop.output(t, x, u))


@pytest.mark.parametrize("replace", [False, True])
def test_one_pass_gives_python_controls_values_bit_for_bit(replace):
    """one_pass evaluates each block once, in an order where its inputs are known: bit
    for bit what python-control's repeated passes settle to (with the reference block
    replaced by a user's own ``ct.nlsys`` too, which is taken to read its inputs)."""
    from servolab.blocks.iosys import evaluation_order

    sc = sl.scenarios.get("sim-b")
    refs = ["q_ref", "qd_ref", "qdd_ref"]
    mine = ct.nlsys(None, _wave, inputs=[], outputs=refs, name="reference")
    loop = blocks.closed_loop(sc, inputs=["Td"], **({"reference": mine} if replace else {}))
    names = [loop.syslist[k].name for k in evaluation_order(loop)]
    assert names.index("controller") > max(names.index(b) for b in ("plant", "estimator"))
    assert names.index("filters") > names.index("controller")  # psi holds the applied u
    for a, b in _one_pass_pairs(loop, sc):
        assert np.array_equal(a, b)


def _wave(t, x, u, params):
    return np.array([0.3 * np.sin(t), 0.3 * np.cos(t), 0.0])


def test_a_loop_whose_feedthrough_closes_stays_python_controls():
    """With a noise input the plant's output reads its inputs: no order exists."""
    loop = blocks.closed_loop(sl.scenarios.get("sim-a"), inputs=["noise"])
    assert blocks.one_pass(loop) is loop
