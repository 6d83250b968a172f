"""servolab.analysis: linearisation against theory, margins, describing function, PE,
identifiability, and the law-comparison figures of merit."""

from __future__ import annotations

import math
import re

import control as ct
import numpy as np
import pytest

import servolab as sl
from servolab import analysis as an
from servolab.analysis import comparison as cmp
from servolab.analysis import linear as la

REDUCED = {"basis": "reduced", "gamma": (25.0, 5.0, 5.0, 5.0, 5.0), "theta0": (0, 0, 0, 0, 5.0)}


@pytest.fixture(scope="module")
def sim_a_lin():
    sc = sl.scenarios.get("sim-a")
    return sc, an.linearization(sc)


# -- linearisation --------------------------------------------------------------------
def test_operating_point_found_by_python_control_is_the_analytic_equilibrium(sim_a_lin):
    sc, lin = sim_a_lin
    assert lin.residual < 1e-12
    np.testing.assert_allclose(lin.states, an.analytic_equilibrium(sc), atol=1e-10)
    p = sc.n_params
    P1 = lin.states[3 + p : 3 + p + p * p].reshape(p, p)
    assert np.linalg.matrix_rank(P1, tol=1e-9) == 1  # at rest P1 = Psi* Psi*^T / l
    assert isinstance(an.linearize(sc), ct.StateSpace)


def test_the_adaptive_loop_margins_the_docs_quote(sim_a_lin):
    """docs/analysis.md: the input loop of the linearised adaptive sim-a has one gain
    crossover (8.56 rad/s, PM +24.4 deg), GM 1.164 at 54.5 rad/s; dcgain prints 1.00093
    where the frequency response is 1; the closed-loop map's own margins are 1.11, -1.17."""
    import pathlib
    import warnings

    sc, lin = sim_a_lin
    sys_ = lin.system
    w = np.logspace(-3, 4, 4000)
    L = ct.feedback(sc.KT / sc.Ra * ct.frd(sys_["u", "Td"], w), -1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        gm, pm, _, wpc, wgc, _ = ct.stability_margins(L, returnall=True)
        closed = ct.stability_margins(sys_["u", "Td"])
    mag = np.abs(L.eval(w)).ravel()
    assert np.count_nonzero(np.diff(np.sign(mag - 1.0))) == 1  # one gain crossover
    assert (wgc.size, wpc.size) == (1, 1)
    doc = pathlib.Path(__file__).parents[2].joinpath("docs", "analysis.md").read_text()
    quoted = {"8.56 rad/s": wgc[0], "+24.4°": pm[0], "54.5 rad/s": wpc[0], "1.164": gm[0],
              "1.00093": ct.dcgain(sys_["q", "q_ref"]), "gm 1.11": closed[0],
              "pm -1.17°": closed[1]}  # fmt: skip
    for text, value in quoted.items():
        assert text in doc, text
        number = float(re.search(r"[-+]?\d+\.\d+", text).group())
        digits = len(text.split(".")[1].rstrip("°").split()[0].rstrip(" rad/s"))
        assert round(float(value), digits) == number, (text, value)
    assert abs(sys_["q", "q_ref"](1e-4j)) == pytest.approx(1.0, abs=1e-7)
    assert np.count_nonzero(np.abs(np.linalg.eigvals(sys_.A)) < 1e-8) == 5


def test_linearised_sim_a_has_the_predicted_eigenvalue_groups(sim_a_lin):
    sc, lin = sim_a_lin
    pred = an.predicted_spectrum(sc)
    rows = {r["group"]: r for r in an.compare_spectrum(lin.eigenvalues, pred)}
    assert [
        rows[g]["count"] for g in ("tracking", "filters", "P1/Q1", "control+estimator", "null")
    ] == [1, 7, 42, 2, 5]
    # the pair: lambda^2 + (k1 + kappa g/l) lambda + g (1 + k1 kappa/l), g = Psi*^T Gamma Psi*
    g = 5.0 * 1.0 + 5.0 * 0.1**2
    np.testing.assert_allclose(
        np.sort_complex(pred["control+estimator"]),
        np.sort_complex(np.roots([1, 50 + 10 * g, g * (1 + 500)])),
    )
    # (29) alone: -kappa Gamma P1* has one eigenvalue -kappa g / l and p - 1 zeros
    np.testing.assert_allclose(np.sort(pred["(29)"].real), [-10 * g, 0, 0, 0, 0, 0], atol=1e-9)
    # python-control's one-sided differences (eps 1e-6): error O(eps) times the
    # sensitivity of the close cluster -Lambda, -50.25 +- 2.23j
    assert rows["tracking"]["max_error"] < 5e-3
    assert rows["control+estimator"]["max_error"] < 5e-3
    assert rows["filters"]["max_error"] < 1e-4
    assert rows["P1/Q1"]["max_error"] < 1e-5
    assert rows["null"]["max_error"] < 1e-8


def test_zero_eigenvalues_are_the_estimates_that_do_not_change_u(sim_a_lin):
    sc, lin = sim_a_lin
    w, V = np.linalg.eig(lin.system.A)
    null = V[:, np.abs(w) < 1e-8].real
    p = sc.n_params
    psi = lin.states[3 : 3 + p]
    th = slice(lin.states.size - p, lin.states.size)
    assert null.shape[1] == p - 1
    # the null space lives in the Theta_hat states and is orthogonal to Psi*
    assert np.max(np.abs(np.delete(null, np.r_[th], axis=0))) < 1e-6
    assert np.max(np.abs(psi @ null[th])) < 1e-6


@pytest.mark.parametrize(
    ("law", "overrides"),
    [
        ("proposed", {"Lambda": 20.0, "k1": 60.0}),
        ("finite-time", {}),
        ("gradient", {"Lambda": 20.0}),
        ("composite", {"Lambda": 20.0}),
    ],
)
def test_linearisation_matches_theory_for_other_laws_and_gains(law, overrides):
    sc = sl.scenarios.get("sim-a", law=law, **overrides)
    lin = an.linearization(sc, q_ref=0.3)
    for row in an.compare_spectrum(lin.eigenvalues, an.predicted_spectrum(sc, q_ref=0.3)):
        assert row["max_error"] < 1e-4 * max(1.0, np.max(np.abs(row["predicted"]))), row


def test_central_differences_remove_the_one_sided_error(sim_a_lin):
    sc, lin = sim_a_lin
    sys = sl.blocks.closed_loop(lin.scenario)
    x, n, eps = lin.states, lin.states.size, 1e-4
    A = np.empty((n, n))
    for j in range(n):
        d = np.zeros(n)
        d[j] = eps
        A[:, j] = (sys.dynamics(0, x + d, []) - sys.dynamics(0, x - d, [])) / (2 * eps)
    rows = an.compare_spectrum(np.linalg.eigvals(A), an.predicted_spectrum(sc))
    assert max(r["max_error"] for r in rows) < 1e-5


def test_predicted_spectrum_refuses_laws_without_a_theta_equilibrium():
    with pytest.raises(NotImplementedError):
        an.predicted_spectrum(sl.scenarios.get("sim-a", law="sigma"))


# -- frozen-estimate loop ---------------------------------------------------------------
def test_frozen_loop_of_sim_a_is_the_closed_form():
    sc = sl.scenarios.get("sim-a")
    L = an.loop_transfer(sc)
    num, den = (np.squeeze(c) for c in ct.tfdata(L))
    # L = [k1 Lambda + (k1 + Lambda - a) s] / (s (s + a)), a = (K2 + B)/J = 2.8
    np.testing.assert_allclose(num / den[0], [97.2, 2500.0], rtol=1e-6)
    np.testing.assert_allclose(den / den[0], [1.0, 2.8, 0.0], atol=1e-6)
    np.testing.assert_allclose(np.sort(ct.poles(ct.feedback(L, 1)).real), [-50, -50], atol=1e-3)
    m = an.margins(L)
    assert m["stable"] and m["nyquist_Z"] == 0
    assert m["pm"] == pytest.approx(77.2, abs=0.1) and math.isinf(m["gm"])


def test_sampling_and_delay_cost_sim_a_its_margins_but_not_section_vi():
    rows = {r["case"]: r for r in an.margin_table(sl.scenarios.get("sim-a"))}
    cont = rows["continuous"]["pm"]
    assert rows["speed through 1/(0.001s+1)"]["pm"] < cont
    assert rows["speed through 1/(0.1s+1)"]["pm"] < 10.0
    assert rows["ZOH T=0.01 s, delay 0"]["stable"]
    assert rows["ZOH T=0.01 s, delay 0"]["pm"] < cont - 20.0  # ZOH lag ~ omega T / 2
    assert not rows["ZOH T=0.01 s, delay 1"]["stable"]
    assert rows["ZOH T=0.01 s, delay 1"]["pm"] < 0.0
    for name, kw in (("exp-1", {}), ("exp-1", {"controller": "pid"})):
        for r in an.margin_table(sl.scenarios.get(name, **kw)):
            assert r["stable"] and r["pm"] > 20.0, (name, kw, r)


# -- describing function --------------------------------------------------------------
def test_coulomb_describing_function_matches_python_control_numerics():
    F = an.CoulombFriction(0.07)
    for A in (1e-3, 0.1, 2.0):
        numeric = ct.describing_function(lambda v: F(v), A, try_method=False)
        assert F.describing_function(A) == pytest.approx(np.real(numeric), rel=1e-2)
    S = an.StribeckFriction(0.07, 0.1, 0.05)
    assert np.real(S.describing_function(1e-3)) == pytest.approx(4 * 0.1 / (np.pi * 1e-3), rel=0.01)
    assert np.real(S.describing_function(20.0)) == pytest.approx(4 * 0.07 / (np.pi * 20), rel=0.01)


@pytest.mark.parametrize("delay", [0.0, None, 0.05])
@pytest.mark.parametrize("kind", ["coulomb", "stribeck"])
def test_describing_function_predicts_no_friction_limit_cycle_in_the_pid_loop(kind, delay):
    sc = sl.scenarios.get("exp-1", controller="pid")
    assert an.limit_cycles(sc, kind, delay=delay) == []
    H = an.friction_loop(sc, 0.015 if delay is None else delay)
    assert an.negative_real_crossings(H) == []
    w = np.array([1e3, 3e3])  # H -> 1/(J s) at high frequency: phase -90 deg, never -180
    np.testing.assert_allclose(H(1j * w), 1 / (sc.J * 1j * w), rtol=0.05)


# -- excitation and identifiability -----------------------------------------------------
def test_pe_test_on_sim_a_fails_for_p1_and_passes_for_its_identifiable_part(cached_run):
    pe = an.pe_test(cached_run("sim-a"), sigma1=1e-4, every=20)
    assert not np.any(pe.verdict) and pe.pe_from is None
    assert np.all(np.abs(pe.margin) < 1e-12)  # -x2 twice: P1 exactly singular
    assert pe.groups == [[0, 4], [1], [2], [3], [5]]
    assert pe.merged_pe_from is not None and pe.merged_pe_from < 1.0
    assert "not PE" in pe.summary() and "PE from" in pe.summary()


def test_identifiability_of_sim_a_names_the_duplicate_and_the_friction_pair(cached_run):
    idt = an.identifiability(cached_run("sim-a"))
    ev0, v0 = idt.null_directions[0]
    assert abs(ev0) < 1e-12 * idt.eigenvalues[-1]
    np.testing.assert_allclose(np.abs(v0), [2**-0.5, 0, 0, 0, 2**-0.5, 0], atol=1e-9)
    assert v0[0] * v0[4] < 0  # theta_0 - theta_4 is the unlearnt direction
    assert "K2/J and a3/J columns are the same signal" in idt.reading[0]
    assert "only their sum K2/J + a3/J is learnt" in idt.reading[0]
    ev1, v1 = idt.null_directions[1]
    assert set(np.argsort(-np.abs(v1))[:2]) == {2, 3}  # a1/J and a2/J dominate
    assert "a1/J and a2/J columns are nearly collinear" in idt.reading[1]
    assert idt.correlation[2, 3] == pytest.approx(0.97, abs=0.02)
    assert idt.share[0] == 0.0 and idt.share[4] == 0.0 and idt.share[5] > 0.3


def test_reduced_basis_removes_the_exact_null_direction(cached_run):
    full = an.identifiability(cached_run("sim-a"))
    red = an.identifiability(cached_run("sim-a", **REDUCED))
    assert red.eigenvalues[0] > 1e-5 * red.eigenvalues[-1]
    assert len(red.null_directions) == len(full.null_directions) - 1
    assert not any("same signal" in line for line in red.reading)
    assert "a1/J and a2/J" in red.reading[0]
    assert an.pe_test(cached_run("sim-a", **REDUCED), 1e-4, every=50).pe_from < 1.0


def test_parameter_excitation_is_zero_for_duplicates_and_one_for_orthogonal_columns():
    share, exc = an.parameter_excitation(np.diag([4.0, 1.0, 9.0]))
    np.testing.assert_allclose(share, 1.0)
    np.testing.assert_allclose(exc, [4.0, 1.0, 9.0])
    v = np.array([[1.0, 2.0, 0.5], [1.0, 2.0, 0.5], [0.3, -1.0, 2.0]])
    share, _ = an.parameter_excitation(v @ v.T)
    assert share[0] == 0.0 and share[1] == 0.0 and share[2] > 0.0


def test_excitation_study_slow_small_references_separate_the_friction_columns():
    sc = sl.scenarios.get("sim-a")
    rows = an.excitation_study(
        sc, amplitudes=(0.01, 0.1), omegas=(0.5 * np.pi, 2 * np.pi), t_final=4.0, average_over=1.0
    )
    by = {(r["amplitude"], round(r["omega"], 3)): r for r in rows}
    slow_small = by[(0.01, round(0.5 * np.pi, 3))]["share"]
    paper = by[(0.1, round(2 * np.pi, 3))]["share"]
    assert slow_small["a1/J"] > 5 * paper["a1/J"]
    assert slow_small["K2/J+a3/J"] > 5 * paper["K2/J+a3/J"]
    assert all(r["lambda_min"] > 0 for r in rows)


# -- comparison helpers ------------------------------------------------------------------
def test_settling_time_is_the_last_entry_into_the_band():
    t = np.linspace(0, 10, 1001)
    x = np.where(t < 2, 0.0, 1.0)
    x[t > 7.0] = 1.01  # still inside a 2 % band
    assert cmp.settling_time(t, x, 1.0) == pytest.approx(2.0)
    assert cmp.settling_time(t, x, 1.0, start=5.0) == pytest.approx(0.0)
    assert math.isnan(cmp.settling_time(t, x, 2.0))
    assert cmp.settling_time(t, 0.01 * np.ones_like(t), 0.0) == 0.0  # absolute band at 0


def test_regulation_scenario_makes_the_model_exact():
    sc = la.regulation_scenario(sl.scenarios.get("sim-b"), q_ref=0.2)
    assert sc.ref_amplitude == 0 and sc.noise_amplitude == 0 and math.isinf(sc.jump_time)
    assert sc.friction_width == pytest.approx(1 / sc.beta[2])


def test_describing_function_with_a_long_delay_finds_a_limit_cycle():
    """A delayed PID loop crosses the friction's -1/N locus (the positive-delay code path)."""
    from servolab.analysis import describing

    sc = sl.scenarios.get("exp-1", controller="pid")
    assert describing.limit_cycles(sc, delay=0.05) == []
    cycles = describing.limit_cycles(sc, delay=0.2)
    assert len(cycles) == 1 and 0.1 < cycles[0]["frequency_hz"] < 2.0


def test_case5_the_linearised_loop_keeps_q_ref_and_td_as_inputs(sim_a_lin):
    """Issue 22 case 5: Bode, DC gain and margins from q_ref and Td with python-control."""
    import importlib

    sc, lin = sim_a_lin
    sys_ = lin.system
    assert sys_.input_labels == ["q_ref", "Td"]
    assert ct.dcgain(sys_["q", "q_ref"]) == pytest.approx(1.0, abs=2e-3)  # tracks a set point
    w = np.logspace(0, 3, 40)
    resp = ct.frequency_response(sys_["q", "q_ref"], w)
    assert resp.magnitude.shape == w.shape and resp.magnitude[0] == pytest.approx(1.0, abs=0.01)
    # the loop broken at the plant input, L = G / (1 - G) with G = K1 (Td -> u): with the
    # estimates frozen (tiny Gamma) it is the frozen-estimate loop of analysis.margins
    mg = importlib.import_module("servolab.analysis.margins")
    frozen = sl.scenarios.get("sim-a", gamma=(1e-9,) * 6)
    G = frozen.KT / frozen.Ra * ct.frd(an.linearize(frozen)["u", "Td"], w)
    L = ct.feedback(G, -1)
    expected = mg.loop_transfer(la.regulation_scenario(frozen), qdot0=0.0)(1j * w)
    np.testing.assert_allclose(L.frdata.ravel(), expected, rtol=1e-3)
    gm, pm, sm, *_ = ct.stability_margins(L)
    assert 0 < sm < 1
