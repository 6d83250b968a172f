"""The proofs' gaps (derivations.gaps): each row's status, and mutations that change it.

The symbolic verdicts are checked with the paper's definitions and with one mutated
definition each (the verdict must move); the numerical probes are checked on the numbers
they quote.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from tests.support.verdict_flips import flips

from derivations import error_dynamics as ed
from derivations import filtered_regression as fr
from derivations import gaps, report, theorem2
from derivations.core import (
    CORRECTED,
    EXAMPLE,
    FALSIFIED,
    GAP,
    STATUSES,
    UNVERIFIABLE,
    VERIFIED,
    t,
)

EXPECTED = {
    "Lemma 1, Thm 2: Psi bounded": GAP,
    "(7)-(8), NN compact set (V)": VERIFIED,
    "Thm 1-2, semiglobal": GAP,
    "Thm 2, gain conditions": GAP,
    "Thm 2, solutions of (30)/(31)": VERIFIED,
    "(29) BIBO, P1 only PSD": FALSIFIED,
    "(29) in section V, null direction": VERIFIED,
    "Thm 2, V(0) and T_d": CORRECTED,
}


@pytest.fixture(scope="module")
def rows():
    """The gap section's symbolic rows, from the run ``test_derivations.py`` shares."""
    (name,) = [n for n, func in report.SECTIONS if func is gaps.checks]
    return list(report.cached_sections(False, only=[name])[name])


def test_gap_is_a_status_and_every_gap_has_a_row(rows):
    assert GAP in STATUSES
    assert {r.equation: r.status for r in rows} == EXPECTED
    assert all(r.note.strip() for r in rows)


def test_the_report_runs_the_gap_rows():
    names = [name for name, _ in report.SECTIONS]
    assert any("gaps" in name for name in names)


@flips("Lemma 1, Thm 2: Psi bounded")
def test_circular_boundedness_names_u_and_closes_for_a_bounded_regressor(rows):
    row = next(r for r in rows if r.equation == "Lemma 1, Thm 2: Psi bounded")
    assert "Psi_6 = u" in row.note and "small-gain" in row.note
    assert "closed for Theorem 1" in row.note and "Theorem 2 stays circular" in row.note
    x2 = ed.default_defs(1, 1).x2
    bounded = sp.Matrix([-1, -sp.tanh(1000 * x2)])
    assert gaps.check_circular(bounded, numeric=False)[0].status == VERIFIED


def test_compact_set_is_needed_when_the_friction_error_grows():
    x2 = sp.Symbol("x2", real=True)
    Tc, B = sp.Symbol("T_c", positive=True), sp.Symbol("B", positive=True)
    cubic = Tc * sp.sign(x2) + B * x2 + x2**3  # a term the regressor cannot represent
    assert gaps.check_compact_set(cubic, numeric=False)[0].status == FALSIFIED


@flips("(7)-(8), NN compact set (V)")
def test_compact_set_bound_is_computed_from_eps(rows):
    row = next(r for r in rows if r.equation == "(7)-(8), NN compact set (V)")
    assert "sup |eps| over R^2 = T_c/J" in row.note
    x2 = sp.Symbol("x2", real=True)
    Tc, B = sp.Symbol("T_c", positive=True), sp.Symbol("B", positive=True)
    wavy = gaps.check_compact_set(Tc * sp.sign(x2) + B * x2 + Tc * sp.sin(x2), numeric=False)[0]
    assert wavy.status == GAP  # bounded, but not monotone: no sup computed, no verdict


@flips("Thm 1-2, semiglobal")
def test_semiglobal_question_vanishes_for_a_global_basis(rows):  # rows: the report's verdict
    x2 = sp.Symbol("x2", real=True)
    row = gaps.check_semiglobal(sp.Matrix([-x2, -1]))[0]
    assert row.status == VERIFIED


@flips("Thm 2, gain conditions")
def test_gain_conditions_are_explicit_without_k2_in_the_regressor(rows):
    row = next(r for r in rows if r.equation == "Thm 2, gain conditions")
    assert "|b| < 1" in row.note and "sgn" in row.note.replace("sign", "sgn")
    row10 = gaps.check_gain_conditions(lambda d: d.Psi(d.control), numeric=False)[0]
    assert row10.status == CORRECTED


@flips("Thm 2, solutions of (30)/(31)")
def test_filippov_argument_fails_if_the_switch_acts_where_it_does_not_vanish():
    d, sigma, b = gaps.filippov_defs(1)
    assert gaps.check_filippov((d, sigma, b), numeric=False)[0].status == VERIFIED
    bad = theorem2.mutate(d, law=d.law - d.Gamma * d.Psi * d.k2 * sigma)  # sgn(s) in the law
    assert gaps.check_filippov((bad, sigma, b), numeric=False)[0].status == FALSIFIED
    bad_b = theorem2.mutate(d, sdot=d.sdot + b[0])  # unit vector also in s'
    assert gaps.check_filippov((bad_b, sigma, b), numeric=False)[0].status == FALSIFIED


@flips("(29) BIBO, P1 only PSD")
def test_bibo_counterexample_is_certified_not_read_from_growth_per_decade(rows):
    """Psi = 1/(1+t) grows like log t (less than 2x per decade: the old test said 'verified');
    the certificate |Theta~| >= e^-1 log(1+t) makes it a counterexample, below the run's
    values; a regressor without a certificate is an example or unverifiable, never verified."""
    row = next(r for r in rows if r.equation == "(29) BIBO, P1 only PSD")
    assert row.status == FALSIFIED and "exp(-1)*log(t + 1)" in row.note
    assert "3.67, 5.92, 8.22 at t = 1e2, 1e3, 1e4" in row.note
    vals = gaps.bibo_run(lambda t: 1 / (1 + t), (1e2, 1e3, 1e4))
    assert all(
        np.exp(-1) * np.log1p(T) <= abs(v) for T, v in zip((1e2, 1e3, 1e4), vals, strict=True)
    )
    assert max(abs(vals[i + 1] / vals[i]) for i in range(2)) < 2  # the old heuristic's 'bounded'
    assert gaps.check_bibo(sp.Integer(1) + 0 * t)[0].status == EXAMPLE
    assert gaps.check_bibo((1 + t) ** sp.Rational(-1, 2))[0].status == UNVERIFIABLE


@flips("(29) in section V, null direction")
def test_null_direction_is_conserved_only_for_identical_columns(rows):
    assert gaps.check_null_direction(identical=False, numeric=False)[0].status == FALSIFIED


@flips("Thm 2, V(0) and T_d")
def test_v0_row_follows_p1_at_zero_and_the_printed_name():
    d = fr.default_defs(2)
    pd = fr.mutate(d, P10=sp.eye(2))
    renamed = ed.PRINTED_SETTLING.replace("T_d=", "T_s=")
    assert gaps.check_v0_and_td(pd, renamed, numeric=False)[0].status == VERIFIED
    only_name = gaps.check_v0_and_td(pd, numeric=False)[0]
    assert only_name.status == CORRECTED and "P1(0)" not in only_name.note
    assert "T_d also names" in only_name.note and "T_s" in only_name.note
    # the clash is read from the printed plant: without T_d there, no clash
    plant = tuple(eq.replace("T_d", "T_w") for eq in ed.PRINTED_PLANT)
    assert ed.settling_name_clash(plant) == set() and ed.settling_name_clash() == {"T_d"}


# ---------------------------------------------------------------------------------------
# the numerical probes (servolab, fast engine, a few seconds)
# ---------------------------------------------------------------------------------------

probes = pytest.importorskip("derivations.probes")
pytest.importorskip("servolab.simulation")


def test_pole_probe_finds_theta_crossing_zero_with_a_nonzero_bracket():
    p = probes.pole_probe()
    assert p["crossed_0"] == 1.0 and p["crossed_1"] == 1.0
    assert abs(p["t_cross_0"] - p["t_cross_1"]) <= 2e-5  # the crossing is resolved
    assert min(abs(p["bracket_0"]), abs(p["bracket_1"])) > 100.0  # so u has a pole there
    assert p["max_u_before_1"] > p["max_u_before_0"]  # and grows with refinement
    # with q(0) of sim-a the estimate never comes near zero
    assert probes.pole_probe(q0=0.1)["crossed_0"] == 0.0


def test_paper_runs_stay_bounded_and_the_gradient_sits_on_its_bound():
    runs = probes.paper_runs()
    for key, v in runs.items():
        if key != "sim-b/gradient":
            assert v["max_u"] < 50.0 and v["min_theta"] > 2.0, key
    assert runs["sim-b/gradient"]["min_theta"] == runs["sim-b/gradient"]["theta_min"]
    assert runs["sim-b/gradient"]["max_u"] > 400.0


def test_gain_probe_shows_the_papers_kappa_below_its_threshold():
    g = probes.gain_thresholds()
    assert g["min_lambda_P1"] > 0  # the reduced basis is excited: P1^-1 exists
    assert g["sup_k2_star"] < g["k2"] < g["sup_kappa_star"]
    assert g["sup_kappa_star"] > 100 * g["kappa"] and 0 < g["share_kappa_violated"] < 0.1


def test_null_direction_probe_is_conserved_and_moves_with_gamma():
    p = probes.null_direction_probe()
    for law in ("proposed", "gradient", "finite-time"):
        assert abs(p[f"{law}_start"]) < 1e-12 and p[f"{law}_drift"] < 1e-12
    other = probes.null_direction_probe(gamma=(25, 5, 5, 5, 5, 5))
    assert np.isclose(other["proposed_start"], 2 / 25 - 0.8 / 5)
    assert other["proposed_drift"] < 1e-12  # conserved, at the wrong split


def test_numeric_rows_quote_their_probes():
    for row in (
        gaps.check_circular()[0],
        gaps.check_gain_conditions()[0],
        gaps.check_v0_and_td()[0],
    ):
        assert "Probe" in row.note and "skipped" not in row.note, row.equation


def test_run_all_runs_only_the_named_sections(monkeypatch):
    from derivations.core import Row

    calls = []
    fake = tuple(
        (f"s{i}", lambda i=i: calls.append(i) or [Row(f"({i})", "c", VERIFIED, "n")])
        for i in range(3)
    )
    monkeypatch.setattr(report, "SECTIONS", fake)
    rows = report.run_all(only=["s0", "s2"])
    assert calls == [0, 2] and [r.equation for r in rows] == ["(0)", "(2)"]
    with pytest.raises(ValueError, match="s9"):
        report.run_all(only=["s9"])


def test_k2_dependence_of_vdot_carries_the_control_in_the_regressor():
    for u_in_psi, expected in ((True, True), (False, False)):
        d, sigma, _ = gaps.filippov_defs(1, u_in_psi=u_in_psi)
        dk2 = sp.diff(theorem2.vdot(d), d.k2).xreplace({sigma: sp.sign(d.s)})
        assert gaps.is_zero_sn_k2(dk2, d) is expected
