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
    loop = ct.interconnect([blocks.plant(sc)], inplist=["u"], outlist=["q", "qdot"],
                           params={"J": 0.2})  # fmt: skip
    via_interconnect = _step_response(loop)
    np.testing.assert_allclose(via_interconnect.outputs, heavy.outputs, rtol=1e-9, atol=1e-12)


def test_each_block_lists_its_params_under_the_scenarios_names():
    sc = sl.scenarios.get("sim-a")
    for name in blocks.SUBSYSTEMS:
        block = getattr(blocks, name)(sc)
        assert set(block.params) == set(blocks.PARAMS[name])
        for key, value in block.params.items():
            assert value == getattr(sc, key)


def test_an_override_of_the_closed_loop_reaches_the_estimator():
    sc = sl.scenarios.get("sim-a", t_final=0.2)
    loop = blocks.closed_loop(sc)
    x0 = blocks.initial_state(sc)
    t = np.linspace(0, 0.2, 201)
    a = ct.input_output_response(loop, t, 0, x0, solve_ivp_kwargs=TIGHT)
    b = ct.input_output_response(loop, t, 0, x0, params={"gamma": [50, 5, 5, 5, 10, 5]},
                                 solve_ivp_kwargs=TIGHT)  # fmt: skip
    k = loop.output_labels.index("theta_hat[0]")
    assert abs(b.outputs[k][-1] - a.outputs[k][-1]) > 1e-3 * abs(a.outputs[k][-1])


@pytest.mark.parametrize("make", [blocks.plant, blocks.closed_loop])
def test_an_unknown_param_is_refused_and_named(make):
    sys_ = make(sl.scenarios.get("sim-a", t_final=0.1))
    x0 = np.zeros(sys_.nstates)
    with pytest.raises(ScenarioError, match=r"unknown parameter\(s\) \['Jay'\].*'J'"):
        ct.input_output_response(sys_, T[:10], 0.0, x0, params={"Jay": 0.2})


def test_a_size_setting_cannot_be_changed_through_params():
    with pytest.raises(ScenarioError, match="basis"):
        ct.input_output_response(blocks.filters(), T[:10], 0.0, 0.0, params={"basis": "rbf"})


def test_a_bad_override_value_is_refused_like_a_scenario_field():
    with pytest.raises(ScenarioError, match="J=-1"):
        _step_response(blocks.plant(), params={"J": -1.0})


PD_LOOP = textwrap.dedent(
    """
    import sys, time
    import control as ct, numpy as np
    import servolab as sl
    plant = sl.blocks.plant()
    pd = ct.nlsys(None, lambda t, x, u, p: [20 * (0.2 - u[0]) - 2 * u[1]],
                  inputs=["q", "qdot"], outputs=["u"], name="pd")
    loop = ct.interconnect([plant, pd], inplist=[], outlist=["q", "qdot", "u"])
    t = np.linspace(0, 3, 301)
    start = time.perf_counter()
    r = ct.input_output_response(loop, t, 0, [0, 0], solve_ivp_method=sys.argv[1])
    print(time.perf_counter() - start, r.outputs[0][-1], r.outputs[1][-1])
    """
)


@pytest.mark.parametrize("method", ["RK45", "LSODA"])
def test_a_users_sticking_pd_loop_around_the_default_plant_finishes(method):
    """The table comes to rest inside the friction band: the solver must not grind there."""
    proc = subprocess.run([sys.executable, "-c", PD_LOOP, method], capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    seconds, q_end, qdot_end = map(float, proc.stdout.split())
    lo, hi = blocks.sticking_band()
    # at rest, 20 (0.2 - q) is a voltage the friction holds (the band [0.03, 0.17] V)
    assert abs(qdot_end) < 5e-3
    assert lo - 0.01 <= 20 * (0.2 - q_end) <= hi + 0.01
    assert seconds < 60  # it used to run for more than 10 minutes


def test_the_default_plant_is_smooth_and_a_scenarios_plant_is_exact():
    assert blocks.plant().params["friction_width"] == blocks.BLOCK_FRICTION_WIDTH
    assert blocks.plant(sl.scenarios.get("sim-a")).params["friction_width"] == 0.0
    loop = blocks.closed_loop(sl.scenarios.get("sim-a"))
    assert loop.syslist[1].params["friction_width"] == 0.0


def test_the_sticking_band_of_sim_a():
    assert blocks.sticking_band() == pytest.approx((0.03, 0.17))


def test_a_torque_step_through_the_td_input_moves_the_table():
    sc = sl.scenarios.get("sim-a", t_final=0.3)
    loop = blocks.closed_loop(sc, inputs=["Td"])
    assert loop.input_labels == ["Td"]
    t = np.linspace(0, 0.3, 301)
    x0 = blocks.initial_state(sc)
    quiet = ct.input_output_response(loop, t, 0.0, x0, solve_ivp_kwargs=TIGHT)
    kicked = ct.input_output_response(loop, t, np.where(t >= 0.1, 0.5, 0.0), x0,
                                      solve_ivp_kwargs=TIGHT)  # fmt: skip
    q = loop.output_labels.index("q")
    before = t < 0.1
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
    assert r.outputs[0][0] == pytest.approx(0.11)


def test_to_timeresponse_round_trips_and_plots():
    import matplotlib

    matplotlib.use("Agg")
    res = sl.simulate(sl.scenarios.get("sim-a", t_final=0.2))
    tr = res.to_timeresponse()
    assert isinstance(tr, ct.TimeResponseData)
    np.testing.assert_array_equal(tr.time, res.t)
    np.testing.assert_array_equal(tr.outputs["q"], res.q)
    np.testing.assert_array_equal(tr.outputs["theta_hat[theta]"], res.theta_hat[:, -1])
    np.testing.assert_array_equal(tr.inputs["q_ref"], res.q_ref)
    np.testing.assert_array_equal(tr.states["P1[1,1]"], res.P1[:, 1, 1])
    df = tr.to_pandas()
    assert len(df) == res.t.size
    assert set(df.columns) == {"time", "q_ref", *tr.output_labels, *tr.state_labels}
    plot = ct.time_response_plot(tr)
    assert plot.lines.size > 0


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
