"""The engines agree, their default solver settings are converged, blocks can be swapped."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

import servolab as sl

LAWS = ["gradient", "sigma", "emod", "proposed", "finite-time"]


#: the laws that tests/engines/test_independent_reference.py does not check on the blocks
#: engine (it checks proposed, gradient and finite-time, both engines, against the
#: independent reference)
BLOCKS_ONLY_HERE = [law for law in LAWS if law not in ("proposed", "gradient", "finite-time")]


@pytest.mark.slow
@pytest.mark.parametrize("law", BLOCKS_ONLY_HERE)
def test_blocks_and_fast_engines_agree_on_sim_a(law):
    sc = sl.scenarios.get("sim-a", law=law, t_final=1.0)
    fast, blocks = sl.simulate(sc, "fast"), sl.simulate(sc, "blocks")
    assert fast.t.shape == blocks.t.shape
    assert np.max(np.abs(fast.theta_hat - blocks.theta_hat)) < 1e-3
    assert np.max(np.abs(fast.q - blocks.q)) < 1e-5
    np.testing.assert_allclose(fast.pe_margin, blocks.pe_margin, atol=1e-6)


@pytest.mark.slow
def test_blocks_and_fast_engines_agree_across_the_jump_with_noise():
    # sim-b's jump moved to 0.15 s: held noise makes RK45 restart every millisecond, so the
    # window is short (0.3 s). A blocks engine that missed the jump would be off by 0.07
    # in theta_hat (the fast engine without the jump), 70 times the tolerance.
    sc = sl.scenarios.get("sim-b", law="proposed", jump_time=0.15, t_final=0.3)
    fast, blocks = sl.simulate(sc, "fast"), sl.simulate(sc, "blocks")
    np.testing.assert_allclose(fast.q_meas - fast.q, blocks.q_meas - blocks.q, atol=1e-15)
    assert np.max(np.abs(fast.theta_hat - blocks.theta_hat)) < 1e-3


@pytest.mark.slow
def test_blocks_and_fast_engines_agree_where_theta_hat_slides_on_its_bound():
    """sim-b's gradient law with theta_min = 2: theta_hat reaches it at about 0.17 s and
    slides on it to the end of the window (0.3 s; with the default theta_min = 0.1 it comes
    at 0.32 s). Without the projection theta_hat would end 1.7 below the bound."""
    sc = sl.scenarios.get("sim-b", law="gradient", theta_min=2.0, t_final=0.3)
    fast, blocks = sl.simulate(sc, "fast"), sl.simulate(sc, "blocks")
    assert fast.theta_hat[:, -1].min() == sc.theta_min  # the window covers the bound
    assert np.max(np.abs(fast.theta_hat - blocks.theta_hat)) < 1e-3


@pytest.mark.parametrize(
    ("name", "law"), [("sim-a", "proposed"), ("sim-a", "finite-time"), ("sim-b", "proposed")]
)
def test_default_rk4_step_is_converged(cached_run, name, law):
    """Halving the default step moves Theta_hat(15) by less than 1e-4."""
    sc = sl.scenarios.get(name, law=law)
    coarse = cached_run(name, law=law)
    fine = cached_run(name, law=law, rk4_step=sc.rk4_step / 2)
    assert np.max(np.abs(coarse.theta_hat[-1] - fine.theta_hat[-1])) < 1e-4


def test_substeps_at_velocity_reversals_matter(cached_run):
    """Without the refinement at q_dot = 0 the same step is visibly less accurate."""
    ref = cached_run("sim-a", law="proposed", rk4_step=5e-5)
    plain = cached_run("sim-a", law="proposed", refine_substeps=1)
    refined = cached_run("sim-a", law="proposed")
    err_plain = np.max(np.abs(plain.theta_hat[-1] - ref.theta_hat[-1]))
    err_refined = np.max(np.abs(refined.theta_hat[-1] - ref.theta_hat[-1]))
    assert err_refined < 0.1 * err_plain


def test_theta_offset_matches_the_state_layout():
    for n_plant, p in ((2, 6), (3, 5), (2, 13)):
        start = sl.model.state_layout(n_plant, p)["theta_hat"].start
        assert sl.model.theta_offset(n_plant, p) == start


def test_error_estimate_of_a_step_falls_as_h_cubed():
    """h/6 (k1 - 4 k2 + 2 k3 + k4) is the local error of the midpoint rule: O(h^3)."""
    sc = sl.scenarios.get("sim-a")
    model = sl.model.pack(sc)
    x = sl.model.initial_state(sc)
    h = sc.rk4_step
    xn = np.empty(x.size)
    for step in range(2500):  # to t = 0.5 s, away from the friction jump at rest
        sl.engine.rk4_step(step * h, x, h, xn, model)
        x[:] = xn
    errs = [sl.engine.rk4_step(0.5, x, s, xn, model) for s in (8e-4, 4e-4, 2e-4, 1e-4)]
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios > 7) & (ratios < 9)), ratios


def test_steps_stop_at_the_projection_bound(cached_run):
    """sim-b's gradient law drives theta_hat onto theta_min: it must never go below it."""
    r = cached_run("sim-b", law="gradient")
    assert r.theta_hat[:, -1].min() >= r.scenario.theta_min
    on_it = r.theta_hat[:, -1] == r.scenario.theta_min
    near_it = r.theta_hat[:, -1] < 1.01 * r.scenario.theta_min
    assert np.mean(on_it) > 0.05 and np.mean(near_it) > 0.5  # it does slide along it


def test_error_control_keeps_a_stiff_run_converged(cached_run):
    """On the bound the control is ~500 V and the loop has modes at ~1e4 rad/s.

    The default step, redone where its error estimate asks, is within 1e-3 of a run at a
    quarter of the step; without the error control the same step diverges.
    """
    coarse = cached_run("sim-b", law="gradient")
    fine = cached_run("sim-b", law="gradient", rk4_step=coarse.scenario.rk4_step / 4)
    assert coarse.extra["steps_redone"] > 0
    assert np.max(np.abs(coarse.theta_hat[-1] - fine.theta_hat[-1])) < 1e-3
    with pytest.raises(sl.SimulationDiverged):
        cached_run("sim-b", law="gradient", rk4_tol=math.inf)


def test_error_control_leaves_the_papers_runs_alone(cached_run):
    """Where the fixed step is already converged, (almost) no step is redone."""
    for name in ("sim-a", "sim-b"):
        r = cached_run(name, law="proposed")
        n_steps = round(r.scenario.t_final / r.scenario.rk4_step)
        assert r.extra["steps_redone"] < 1e-3 * n_steps


@pytest.mark.slow
def test_default_blocks_tolerances_are_converged():
    sc = sl.scenarios.get("sim-a", law="proposed", t_final=1.0)
    base = sl.simulate(sc, "blocks")
    tight = sl.simulate(sc.replace(rtol=sc.rtol / 10, atol=sc.atol / 10), "blocks")
    assert np.max(np.abs(base.theta_hat[-1] - tight.theta_hat[-1])) < 1e-4


def test_python_control_default_solver_is_not_accurate_enough():
    """The DESIGN trap: RK45 at its default tolerances is off in the slow directions.

    The friction weights are weakly excited (near-collinear columns); after 2 s the
    default-tolerance answer is off by more than 1e-3 (the converged engines agree to 1e-5).
    """
    sc = sl.scenarios.get("sim-a", law="proposed", t_final=2.0)
    sys = sl.blocks.closed_loop(sc)
    t = np.linspace(0, 2.0, 2001)
    resp = ct.input_output_response(sys, t, 0.0, sl.blocks.initial_state(sc))
    naive = resp.outputs[-6:, -1]
    assert np.max(np.abs(naive - sl.simulate(sc).theta_hat[-1])) > 1e-3


def test_closed_loop_names_its_subsystems():
    sys = sl.blocks.closed_loop(sl.scenarios.get("sim-a"))
    assert [s.name for s in sys.syslist] == list(sl.blocks.SUBSYSTEMS)
    assert sys.nstates == 2 + 1 + 6 + 36 + 6 + 6


def test_plant_block_can_be_driven_by_a_users_own_controller():
    """Swap the whole adaptive loop for a PD controller built by the user."""
    sc = sl.scenarios.get("sim-a", friction_width=1e-3)  # smooth sgn: RK45 crawls at stiction
    pd = ct.nlsys(
        None,
        lambda t, x, u, p: [p["kp"] * (u[2] - u[0]) - p["kd"] * u[1]],
        inputs=["q", "qdot", "q_ref"],
        outputs=["u"],
        name="pd",
        params={"kp": 20.0, "kd": 1.0},
    )
    loop = ct.interconnect(
        [
            sl.blocks.reference(sc.replace(ref_amplitude=0.0, ref_offset=0.5)),
            sl.blocks.plant(sc),
            pd,
        ],
        inplist=[],
        outlist=["q", "u"],
        ignore_outputs=["reference.qd_ref", "reference.qdd_ref"],  # a PD needs only q_ref
    )
    resp = ct.input_output_response(loop, np.linspace(0, 3, 301), 0.0, [0.0, 0.0])
    q_end = resp.outputs[0][-1]
    # static balance of the PD against the load: K1 * 20 (0.5 - q) = Tl (friction is
    # zero at rest with the smoothed sgn), K1 = KT/Ra = 1
    assert abs(q_end - (0.5 - 0.1 / 20.0)) < 1e-3


def test_closed_loop_accepts_a_replacement_block():
    sc = sl.scenarios.get("sim-a", t_final=0.3)
    loop = sl.blocks.closed_loop(sc, controller=sl.blocks.controller(sc.replace(k1=80.0)))
    assert loop.syslist[4].params["k1"] == 80.0
    with pytest.raises(ValueError, match="unknown block"):
        sl.blocks.closed_loop(sc, motor=sl.blocks.plant(sc))


@pytest.mark.parametrize("engine", ["fast", "blocks"])
def test_a_destabilised_loop_raises_with_time_and_signal(engine):
    """theta_hat(0) of the wrong sign, frozen estimates: the loop is unstable. (The law
    is (27) as printed, whose configuration other tests compile too: frozen, any law is.)"""
    sc = sl.scenarios.get(
        "sim-a",
        law="sigma",
        sigma_target="zero",
        gamma=(1e-9,) * 6,
        projection=False,
        theta0=(0, 0, 0, 0, 0, -5.0),
        t_final=2.0,
    )
    with pytest.raises(sl.SimulationDiverged, match=r"diverged at t = [0-9.]+ s: \w+") as info:
        sl.simulate(sc, engine)
    assert 0 < info.value.time < 2.0


def test_armature_model_approaches_the_reduced_one():
    """Model (1) with a small La tends to the reduced model (2)."""
    red = sl.simulate(sl.scenarios.get("sim-a", t_final=1.0))
    full = sl.simulate(sl.scenarios.get("sim-a", t_final=1.0, La=1e-4, rk4_step=2e-5))
    assert "i_a" in full.extra
    assert np.max(np.abs(red.q - full.q)) < 1e-3
    assert abs(red.theta_hat[-1, -1] - full.theta_hat[-1, -1]) < 0.05
