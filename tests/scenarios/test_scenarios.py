"""Scenario presets and validation: bad input is refused with a message naming it."""

from __future__ import annotations

import math

import numpy as np
import pytest

import servolab as sl
from servolab.errors import ScenarioError


def test_names_and_presets():
    assert sl.scenarios.names()[:5] == ["sim-a", "sim-b", "exp-1", "exp-2", "exp-3"]
    sc = sl.scenarios.get("sim-a", law="gradient", seed=3)
    assert (sc.law, sc.seed, sc.name) == ("gradient", 3, "sim-a")
    assert sc.param_names == ["K2/J", "Tl/J", "a1/J", "a2/J", "a3/J", "theta"]


def test_sim_a_true_parameters_follow_from_the_physical_plant():
    # section V: K1 = KT/Ra, K2 = KT KE / Ra, W2 = [0, Tc, B] / J
    np.testing.assert_allclose(sl.scenarios.get("sim-a").true_theta(), [2, 1, 0, 0.7, 0.8, 10])


def test_sim_b_jump_reading_gives_the_papers_values():
    sc = sl.scenarios.get("sim-b")
    np.testing.assert_allclose(sc.true_theta(after_jump=True), [2, 1.5, 0, 0.5, 0.8, 8])
    assert sc.jump_time == 3.0 and sc.noise_amplitude == 0.01


def test_reduced_basis_has_five_parameters():
    sc = sl.scenarios.get("exp-1")
    assert sc.n_params == 5 and len(sc.gamma) == 5
    np.testing.assert_allclose(sc.true_theta()[[0, 1, 4]], [2.8, 1.0, 10.0])


@pytest.mark.parametrize(
    ("call", "words"),
    [
        (lambda: sl.scenarios.get("sim-z"), ["sim-z", "sim-a", "exp-3"]),
        (lambda: sl.scenarios.get("sim-a", law="lms"), ["lms", "proposed", "finite-time"]),
        (lambda: sl.scenarios.get("sim-a", basis="poly"), ["poly", "linear", "rbf"]),
        (lambda: sl.scenarios.get("sim-a", k1=0.0), ["k1=0.0", "> 0"]),
        (lambda: sl.scenarios.get("sim-a", Lambda=-5), ["Lambda=-5"]),
        (lambda: sl.scenarios.get("sim-a", kappa=math.nan), ["kappa=nan"]),
        (lambda: sl.scenarios.get("sim-a", gamma=(25, 5, 5, -5, 10, 5)), ["gamma", "positive"]),
        (lambda: sl.scenarios.get("sim-a", gamma=(1, 2, 3)), ["gamma", "6"]),
        (lambda: sl.scenarios.get("sim-a", theta0=(0, 0, 0, 0, 0, 0)), ["theta0[-1]=0"]),
        (lambda: sl.scenarios.get("sim-a", t_final=-1.0), ["t_final=-1.0"]),
        (lambda: sl.scenarios.get("sim-a", jump_time=-3.0), ["jump_time=-3.0"]),
        (lambda: sl.scenarios.get("sim-a", sample_dt=0.0), ["sample_dt=0.0"]),
        (lambda: sl.scenarios.get("sim-a", rk4_tol=0.0), ["rk4_tol=0.0", "> 0"]),
        (
            lambda: sl.scenarios.get("sim-b", rk4_step=4e-4, sample_dt=2e-3),
            ["noise_dt=0.001", "rk4_step=0.0004"],
        ),
        (lambda: sl.scenarios.get("sim-b", jump_time=3.0001), ["jump_time=3.0001", "held"]),
        (lambda: sl.scenarios.get("sim-a", stiffness=1.0), ["stiffness", "known fields"]),
        (lambda: sl.scenarios.get("sim-a", jump={"mass": 2.0}), ["mass", "J"]),
        (lambda: sl.scenarios.get("sim-a", gamma=5), ["gamma=5 is a scalar", "6x6"]),
        (lambda: sl.scenarios.get("sim-a", theta0=5), ["theta0=5 is a scalar", "6 numbers"]),
        (lambda: sl.scenarios.get("sim-a", beta=100), ["beta=100 is a scalar", "three"]),
        (lambda: sl.scenarios.get("sim-a", jump=1), ["jump=1 is a scalar", "pairs"]),
        (lambda: sl.scenarios.get("sim-a", rbf_centers=1), ["rbf_centers=1 is a scalar"]),
        (lambda: sl.scenarios.get("sim-a", projection=2), ["projection=2", "true or false"]),
        (lambda: sl.scenarios.get("sim-a", projection="false"), ["projection='false'"]),
        (lambda: sl.scenarios.get("sim-a", seed=-1), ["seed=-1", "integer >= 0"]),
        (lambda: sl.scenarios.get("sim-a", q0=math.nan), ["q0=nan", "finite"]),
        (lambda: sl.scenarios.get("sim-a", k1="5"), ["k1='5'", "number"]),
        (lambda: sl.scenarios.get("sim-a", law=None), ["law=None", "string"]),
        (lambda: sl.scenarios.get("sim-a", kappa=-1.0), ["kappa=-1.0", ">= 0"]),
        (lambda: sl.scenarios.get("sim-a", gammma=1.0), ["'gammma'", "did you mean 'gamma'"]),
    ],
)
def test_bad_input_is_refused_with_a_message_naming_it(call, words):
    with pytest.raises(ScenarioError) as info:
        call()
    for word in words:
        assert word in str(info.value)


def test_full_gamma_matrix_is_accepted_and_checked():
    g = np.diag([25.0, 5, 5, 5, 10, 5])
    g[0, 4] = g[4, 0] = 1.0
    sc = sl.scenarios.get("sim-a", gamma=g)
    np.testing.assert_allclose(sc.gamma_matrix, g)
    g[0, 4] = 2.0  # not symmetric
    with pytest.raises(ScenarioError, match="symmetric positive definite"):
        sl.scenarios.get("sim-a", gamma=g)


def test_unknown_engine_is_refused():
    with pytest.raises(ScenarioError, match="engine='turbo'.*fast"):
        sl.simulate(sl.scenarios.get("sim-a", t_final=0.01), engine="turbo")


def test_kappa_zero_gives_the_gradient_law():
    """The paper: with kappa = 0 the leakage term vanishes and (21), (27), (31) are (25)."""
    grad = sl.simulate(sl.scenarios.get("sim-a", law="gradient", t_final=1.0))
    for law in ("proposed", "sigma", "finite-time"):
        sc = sl.scenarios.get("sim-a", law=law, kappa=0, controller="adaptive", t_final=1.0)
        assert sc.kappa == 0.0
        np.testing.assert_allclose(sl.simulate(sc).theta_hat, grad.theta_hat, rtol=0, atol=1e-9)


def test_name_override_renames_and_fields_are_stored_as_floats():
    sc = sl.scenarios.get("sim-b", name="mine", Lambda=40, theta0=np.array([0, 0, 0, 0, 0, 5]))
    assert sc.name == "mine" and sc.jump_time == 3.0
    assert type(sc.Lambda) is float and all(type(v) is float for v in sc.theta0)
    assert sl.scenarios.overrides_of(sl.scenarios.get("sim-b", seed=2)) == ("sim-b", {"seed": 2})
