"""Mutation tests: each check must stop reporting success when a definition is wrong.

Every test passes mutated definitions (a flipped sign, a dropped term) to a check and
asserts that the verdict is no longer the one the correct definitions give.  Small
dimensions keep them fast; the unmutated verdict is asserted alongside as a control.
"""

from __future__ import annotations

import pytest
import sympy as sp
from tests.support.verdict_flips import flips

from derivations import error_dynamics as ed
from derivations import filtered_regression as fr
from derivations import laws, lemma1, lemma2, report, steps, theorem1, theorem2
from derivations.core import CORRECTED, EXAMPLE, FALSIFIED, GAP, VERIFIED, t

OK = (VERIFIED, CORRECTED)
#: random samples of a control run (the paper's definitions, expected to hold): fewer than a
#: mutation's search needs, since a control that holds finds nothing whatever the count
CONTROL_SAMPLES = 50


def _status(rows, equation):
    return next(r.status for r in rows if r.equation == equation)


# ---------------------------------------------------------------------------------------
# (6), (9), (11), (12), (32)
# ---------------------------------------------------------------------------------------


@flips("(6) line 1", "(6) line 2")
def test_eq6_detects_wrong_error_definition():
    d = ed.default_defs(1, 1)
    assert _status(ed.check_eq6(d), "(6) line 2") == VERIFIED
    bad = ed.mutate(d, s=-d.Lam * d.e1 + d.e2)  # flipped sign of Lambda e1 in (5)
    rows = ed.check_eq6(bad)
    assert _status(rows, "(6) line 1") == FALSIFIED
    assert _status(rows, "(6) line 2") == FALSIFIED


@flips("(9)")
def test_eq9_detects_wrong_friction_sign():
    d = ed.default_defs(1, 1)
    assert _status(ed.check_eq9(d), "(9)") == VERIFIED
    bad = ed.mutate(d, x2dot=(d.K1 * d.u - d.K2 * d.x2 - d.f - d.Tl - d.Td + d.Tf) / d.J)
    assert _status(ed.check_eq9(bad), "(9)") == FALSIFIED


@flips("(11) line 2", "(11) line 3")
def test_eq11_detects_wrong_control_sign():
    d = ed.default_defs(2, 3)
    assert _status(ed.check_eq11(d), "(11) line 3") == VERIFIED
    bracket = d.control * d.thh
    bad = ed.mutate(d, control=(bracket + 2 * d.k1 * d.s) / d.thh)  # +k1 s instead of -k1 s
    rows = ed.check_eq11(bad)
    assert _status(rows, "(11) line 3") == FALSIFIED
    assert _status(rows, "(11) line 2") == FALSIFIED


@flips("(11) line 1")
def test_eq11_line1_detects_a_wrong_plant():
    d = ed.default_defs(1, 1)
    assert _status(ed.check_eq11(d), "(11) line 1") == VERIFIED
    bad = ed.mutate(d, x2dot=(d.K1 * d.u - d.K2 * d.x2 - d.f - d.Tl - d.Td + d.Tf) / d.J)
    assert _status(ed.check_eq11(bad), "(11) line 1") == FALSIFIED


def test_eq11_detects_dropped_friction_compensation():
    d = ed.default_defs(1, 1)
    bracket = d.control * d.thh - (d.W2h.T * d.phi2)[0, 0]  # drop +W2^'phi2 from (10)
    bad = ed.mutate(d, control=bracket / d.thh)
    assert _status(ed.check_eq11(bad), "(11) line 3") == FALSIFIED


@flips("(12)")
def test_eq12_detects_wrong_regressor_sign():
    d = ed.default_defs(1, 1)
    assert _status(ed.check_eq12(d), "(12)") == VERIFIED
    bad = ed.mutate(d, friction=-(d.W2.T * d.phi2)[0, 0])
    assert _status(ed.check_eq12(bad), "(12)") == FALSIFIED


@flips("(32)")
def test_eq32_detects_dropped_sliding_term():
    d = ed.default_defs(1, 1)
    assert _status(ed.check_eq32(d), "(32)") == VERIFIED
    bad = ed.mutate(d, control_ft=d.control)
    assert _status(ed.check_eq32(bad), "(32)") == FALSIFIED


# ---------------------------------------------------------------------------------------
# (16), (17), Lemma 1
# ---------------------------------------------------------------------------------------


@flips("(17)")
def test_eq17_exact_when_filter_starts_at_x2():
    d = fr.default_defs(2)
    assert _status(fr.check_eq17(d), "(17)") == CORRECTED
    good = fr.mutate(d, x2f0=d.x20)
    assert _status(fr.check_eq17(good), "(17)") == VERIFIED


def test_eq17_detects_wrong_filter():
    d = fr.default_defs(2)
    bad = fr.mutate(d, Psif_dot=(d.Psi + d.Psif) / d.k)
    assert _status(fr.check_eq17(bad), "(17)") == FALSIFIED


@flips("(16)")
def test_eq16_detects_wrong_forgetting_sign():
    d = fr.default_defs(1)
    assert _status(fr.check_eq16(d), "(16)") == VERIFIED
    bad = fr.mutate(d, P1_dot=d.ell * d.P1 + d.Psif * d.Psif.T)
    assert _status(fr.check_eq16(bad), "(16)") == FALSIFIED


@flips("P1 symmetry")
def test_p1_symmetry_detects_nonsymmetric_forcing():
    d = fr.default_defs(2)
    assert _status(fr.check_eq16(d), "P1 symmetry") == VERIFIED
    bad = fr.mutate(d, P1_dot=-d.ell * d.P1 + d.Psif * d.Psi.T)
    assert _status(fr.check_eq16(bad), "P1 symmetry") == FALSIFIED


@flips("Lemma 1 (18)")
def test_lemma1_verified_when_exact_and_detects_mutations():
    d = lemma1.default_defs(2)
    assert _status(lemma1.check_lemma1(d), "Lemma 1 (18)") == CORRECTED
    exact = lemma1.mutate(d, filt=fr.mutate(d.filt, x2f0=d.filt.x20))
    assert _status(lemma1.check_lemma1(exact), "Lemma 1 (18)") == VERIFIED
    flipped = lemma1.mutate(exact, Delta_integrand=-d.Delta_integrand)
    assert _status(lemma1.check_lemma1(flipped), "Lemma 1 (18)") == FALSIFIED
    wrong_h1 = lemma1.mutate(exact, H1=d.filt.P1 * d.Theta_hat + d.filt.Q1)
    assert _status(lemma1.check_lemma1(wrong_h1), "Lemma 1 (18)") == FALSIFIED
    no_l = lemma1.mutate(
        exact,
        filt=fr.mutate(
            exact.filt, Q1_dot=exact.filt.Psif * (exact.filt.x2 - exact.filt.x2f) / exact.filt.k
        ),
    )
    assert _status(lemma1.check_lemma1(no_l), "Lemma 1 (18)") == FALSIFIED


# ---------------------------------------------------------------------------------------
# Theorem 1
# ---------------------------------------------------------------------------------------


@flips("(23) line 1", "(23) line 2")
def test_eq23_detects_wrong_law_sign_and_nonsymmetric_gamma():
    d = theorem1.default_defs(2)
    assert _status(theorem1.check_eq23(d), "(23) line 2") == VERIFIED
    bad = theorem1.mutate(d, law=d.Gamma * (-d.Psi * d.s - d.kappa * d.H1))
    assert _status(theorem1.check_eq23(bad), "(23) line 1") == FALSIFIED
    ns = theorem1.default_defs(2, "nonsymmetric")
    assert _status(theorem1.check_eq23(ns), "(23) line 2") == FALSIFIED


def test_eq23_detects_dropped_delta():
    d = theorem1.default_defs(1)
    h1 = -d.P1 * d.Theta_t  # Lemma 1 without Delta, used consistently in (21)
    bad = theorem1.mutate(d, H1=h1, law=d.Gamma * (d.Psi * d.s - d.kappa * h1))
    assert _status(theorem1.check_eq23(bad), "(23) line 2") == FALSIFIED


@flips("(24) line 1", "(24) line 2")
def test_eq24_detects_wrong_law_sign():
    d = theorem1.default_defs(1)
    assert {r.status for r in theorem1.check_eq24(d, n_random=CONTROL_SAMPLES)} == {VERIFIED}
    bad = theorem1.mutate(d, law=d.Gamma * (-d.Psi * d.s - d.kappa * d.H1))
    rows = theorem1.check_eq24(bad, n_random=300)
    assert _status(rows, "(24) line 1") == FALSIFIED
    assert _status(rows, "(24) line 2") == FALSIFIED


def test_eq24_detects_missing_half_in_v():
    d = theorem1.default_defs(1)
    bad = theorem1.mutate(d, V=d.s**2 + (d.Theta_t.T * d.Gamma.inv() * d.Theta_t)[0, 0])
    rows = theorem1.check_eq24(bad, n_random=300)
    assert _status(rows, "(24) line 1") not in OK


@flips("Theorem 1, eps = 0")
def test_ideal_case_detects_wrong_sign():
    d = theorem1.default_defs(1)
    assert _status(theorem1.check_ideal(d), "Theorem 1, eps = 0") == VERIFIED
    bad = theorem1.mutate(d, sdot=d.k1 * d.s + (d.Theta_t.T * d.Psi)[0, 0] + d.eps)
    assert _status(theorem1.check_ideal(bad), "Theorem 1, eps = 0") == FALSIFIED


# ---------------------------------------------------------------------------------------
# laws
# ---------------------------------------------------------------------------------------


@flips("(26)", "(28)", "(29)")
def test_laws_detect_mutations():
    d = laws.default_defs(2)
    assert all(r.status == VERIFIED for r in laws.check_laws(d))
    bad = laws.mutate(
        d,
        sigma=d.Gamma * (d.Psi * d.s + d.kappa * d.Theta_hat),
        proposed=d.Gamma * d.Psi * d.s,
        gradient=-d.Gamma * d.Psi * d.s,
    )
    assert all(r.status == FALSIFIED for r in laws.check_laws(bad))


# ---------------------------------------------------------------------------------------
# Theorem 2
# ---------------------------------------------------------------------------------------


@flips("(33)")
def test_eq33_detects_wrong_sign():
    d = theorem2.default_defs(1)
    assert theorem2.check_eq33(d)[0].status == VERIFIED

    class Flipped(theorem2.Thm2Defs):
        @property
        def Delta_star(self):  # sign of the P1' term flipped
            Pi = self.P1.inv()
            return Pi * sp.diff(self.P1, t) * Pi * self.Delta + Pi * sp.diff(self.Delta, t)

    bad = Flipped(**{f: getattr(d, f) for f in d.__dataclass_fields__})
    assert theorem2.check_eq33(bad)[0].status == FALSIFIED


@flips("(35) line 2")
def test_eq35_detects_law_without_p1_transpose():
    d = theorem2.default_defs(2)
    rows = theorem2.check_eq35(d)
    assert all(r.status == VERIFIED for r in rows)
    bad = theorem2.mutate(d, law=d.Gamma * (d.Psi * d.s - d.kappa * d.H1 / d.normH1))
    assert _status(theorem2.check_eq35(bad), "(35) line 2") == FALSIFIED


@flips("(35) line 3")
def test_eq35_line3_detects_a_wrong_norm():
    d = theorem2.default_defs(1)

    class HalfNorm(theorem2.Thm2Defs):
        @property
        def normH1(self):  # ||H1||/2: the Cauchy-Schwarz slack of line 3 turns negative
            return sp.sqrt((self.H1.T * self.H1)[0, 0]) / 2

    assert _status(theorem2.check_eq35(d), "(35) line 3") == VERIFIED
    bad = HalfNorm(**{f: getattr(d, f) for f in d.__dataclass_fields__})
    assert _status(theorem2.check_eq35(bad), "(35) line 3") == FALSIFIED


@flips("(35) line 1")
def test_eq35_detects_dropped_sliding_term():
    d = theorem2.default_defs(1)
    assert _status(theorem2.check_eq35(d), "(35) line 1") == VERIFIED
    bad = theorem2.mutate(d, sdot=-d.k1 * d.s + (d.Theta_t.T * d.Psi)[0, 0] + d.eps)
    rows = theorem2.check_eq35(bad)
    assert _status(rows, "(35) line 1") == FALSIFIED
    assert _status(rows, "(35) line 2") == FALSIFIED


@flips("(36)")
def test_eq36_detects_doubled_lyapunov_function():
    d = theorem2.default_defs(2)
    assert theorem2.check_eq36(d)[0].status == CORRECTED
    bad = theorem2.mutate(d, V=2 * d.V)
    assert theorem2.check_eq36(bad)[0].status == FALSIFIED


# ---------------------------------------------------------------------------------------
# Lemma 2
# ---------------------------------------------------------------------------------------


@flips("(19)", "(20)")
def test_eq19_and_eq20_detect_dropped_head_term():
    control = lemma2.check_eq19_20(n_random=CONTROL_SAMPLES)
    assert _status(control, "(19)") == VERIFIED and _status(control, "(20)") == VERIFIED
    rows = lemma2.check_eq19_20(n_random=200, head_weight=0.0)
    assert _status(rows, "(19)") == FALSIFIED
    assert _status(rows, "(20)") == FALSIFIED


@flips("Lemma 2 / Thm 1-2")
def test_p1_at_zero_depends_on_initial_value():
    d = fr.default_defs(2)
    assert lemma2.check_p1_at_zero(d)[0].status == CORRECTED
    pd = fr.mutate(d, P10=sp.eye(2))
    assert lemma2.check_p1_at_zero(pd)[0].status == VERIFIED


@flips("Lemma 2 proof, (19), (20)")
def test_integrand_check_detects_wrong_filter():
    d = fr.default_defs(2)
    assert lemma2.check_integrand(d)[0].status == CORRECTED
    bad = fr.mutate(d, P1_dot=-d.ell * d.P1 + 2 * d.Psif * d.Psif.T)
    assert lemma2.check_integrand(bad)[0].status == FALSIFIED


@flips("V (sim-a regressor)")
def test_sim_regressor_with_distinct_columns_is_not_flagged():
    psi = lemma2.section5_regressor()
    assert lemma2.check_sim_regressor(psi)[0].status == FALSIFIED
    fixed = psi.copy()
    fixed[4] = psi[4] ** 3  # a distinct fifth column
    assert lemma2.check_sim_regressor(fixed)[0].status != FALSIFIED


# ---------------------------------------------------------------------------------------
# rows of the third review round (issue 25): each verdict flips under a mutation
# ---------------------------------------------------------------------------------------


@flips("Lemma 2, second part")
def test_lemma2_second_part_is_corrected_and_one_input_is_only_an_example():
    row = lemma2.check_second_part()[0]
    assert row.status == CORRECTED and "log((T + t + 1)/(t + 1))" in row.note
    assert lemma2.check_second_part(sp.Integer(1) + 0 * t)[0].status == EXAMPLE
    unbounded = lemma2.check_second_part(sp.sqrt(1 + t))[0]  # 'verified' before: one input
    assert unbounded.status == EXAMPLE and "unbounded" in unbounded.note


@pytest.fixture(scope="module")
def lemma2_rows():
    """Lemma 2's rows from the report's run that the test session shares."""
    (name,) = [n for n, func in report.SECTIONS if func is lemma2.checks]
    return list(report.cached_sections(False, only=[name])[name])


@flips("Lemma 2, first part")
def test_lemma2_first_part_needs_a_bound_on_the_regressors_derivative(lemma2_rows):
    # cos(t^2): PE, |Psi'| unbounded, filtered P1 -> 0 (the report's row: its SymPy window
    # integral is Fresnel's, 2 s)
    row = next(r for r in lemma2_rows if r.equation == "Lemma 2, first part")
    assert row.status == CORRECTED and "T/2" in row.note and "k sup|Psi'|" in row.note
    assert "P1 = 0.122, 0.0325, 0.0145 at t = 10, 20, 30" in row.note
    assert lemma2.check_first_part(sp.cos(t))[0].status == EXAMPLE


@flips("(21) Gamma-metric projection")
def test_gamma_metric_projection_needs_no_diagonal_gain():
    row = steps.check_gamma_projection()[0]
    assert row.status == VERIFIED and "-b*c/(L21**2 + L22**2)" in row.note
    assert steps.check_gamma_projection("clamp")[0].status == FALSIFIED


@flips("text after (19)")
def test_text_after_19_is_verified_when_the_printed_bound_is_the_kernel():
    assert lemma2.check_text_after_19()[0].status == CORRECTED
    tt = sp.Symbol("t", positive=True)
    kernel = sp.exp(-lemma2.l_ * (tt - lemma2.tau))
    assert lemma2.check_text_after_19(kernel)[0].status == VERIFIED


@flips("Lemma 2, last step")
def test_filter_pe_detects_wrong_filter():
    d = fr.default_defs(2)
    assert lemma2.check_filter_pe(d)[0].status == VERIFIED
    bad = fr.mutate(d, Psif_dot=(d.Psi + d.Psif) / d.k)
    assert lemma2.check_filter_pe(bad)[0].status == FALSIFIED


@flips("Lemma 1 bound")
def test_delta_bound_detects_slower_kernel():
    assert lemma1.check_delta_bound()[0].status == VERIFIED
    assert lemma1.check_delta_bound(rate_scale=sp.Rational(1, 2))[0].status == FALSIFIED


@flips("Theorem 1, Omega")
def test_omega_detects_wrong_comparison_constant():
    assert theorem1.check_omega()[0].status == VERIFIED
    assert theorem1.check_omega(gamma_scale=2)[0].status == FALSIFIED


def test_settling_time_needs_the_square_root():
    assert theorem2.check_settling()[0].status == CORRECTED
    assert theorem2.check_settling(power=sp.Integer(1))[0].status not in OK


@flips("(36) settling time")
def test_settling_time_is_verified_with_a_free_name_and_an_invertible_start():
    renamed = ed.PRINTED_SETTLING.replace("T_d=", "T_s=")
    row = theorem2.check_settling(settling=renamed, P10=sp.eye(1))[0]
    assert row.status == VERIFIED and "Corrections" not in row.note
    only_p1 = theorem2.check_settling(settling=renamed)[0]  # P1(0) = 0 of (14) remains
    assert only_p1.status == CORRECTED and "T_d" not in only_p1.note.split("Corrections")[1]


@flips("III-C (27)")
def test_sigma_target_is_verified_without_the_leak():
    d = laws.default_defs(1)
    assert laws.check_sigma_target(d)[0].status == CORRECTED
    no_leak = laws.mutate(d, sigma=d.Gamma * d.Psi * d.s)
    assert laws.check_sigma_target(no_leak)[0].status == VERIFIED


@flips("III-C (29) scalar")
def test_scalar_transfer_is_exact_for_a_constant_p1():
    assert laws.check_scalar_transfer()[0].status == CORRECTED
    constant = sp.Symbol("P1c", positive=True)
    assert laws.check_scalar_transfer(P=constant)[0].status == VERIFIED


# ---------------------------------------------------------------------------------------
# steps without a row before (derivations.steps): each verdict flips under a mutation
# ---------------------------------------------------------------------------------------


@flips("Thm 2, Barbalat step")
def test_barbalat_needs_a_bounded_derivative_and_no_slack():
    assert steps.check_barbalat()[0].status == CORRECTED
    slack = steps.check_barbalat(slack=sp.Symbol("gamma", positive=True))[0]
    assert slack.status == FALSIFIED  # Theorem 1's V' <= -k1 s^2 + gamma: s need not -> 0
    d = ed.default_defs(1, 1)
    in_states = ed.sdot_eq9(d).xreplace({d.u: d.control_ft})  # u = [.]/theta^ written out
    row = steps.check_barbalat(sdot=in_states)[0]
    assert row.status == GAP and "thetah" in row.note


@flips("Lemma 1 term in Thm 1-2")
def test_x20_term_vanishes_when_the_filter_starts_at_x2():
    f = fr.default_defs(1)
    row = steps.check_x20_carried(f)[0]
    assert row.status == CORRECTED and "(-x2_0/k) Psi_f e^(-t/k)" in row.note
    assert steps.check_x20_carried(fr.mutate(f, x2f0=f.x20))[0].status == VERIFIED


@flips("(21) with projection, Thm 1", "(31) with projection, Thm 2")
def test_projection_needs_theta_inside_and_a_diagonal_gain():
    assert [r.status for r in steps.check_projection()] == [CORRECTED, CORRECTED]
    full = steps.check_projection(gamma="full")
    assert full[0].status == FALSIFIED  # the componentwise projection raises V' of (22)
    outside = steps.check_projection(theta_inside=False)
    assert [r.status for r in outside] == [FALSIFIED, FALSIFIED]


@flips("Thm 1 on [0, T)")
def test_before_window_bound_fails_for_a_law_with_cubic_growth():
    d = theorem1.default_defs(1)
    assert steps.check_before_window(d)[0].status == VERIFIED
    Tt = d.Theta_t
    cubic = d.Gamma * (d.Psi * d.s - d.kappa * d.H1 - Tt * (Tt.T * Tt)[0, 0])
    assert steps.check_before_window(theorem1.mutate(d, law=cubic))[0].status == GAP


@flips("(36) mu~1 uniform in t")
def test_uniform_rate_counterexample_needs_an_integrable_rate():
    assert steps.check_uniform_rate()[0].status == CORRECTED
    assert steps.check_uniform_rate(1 / (1 + t))[0].status == VERIFIED


@flips("III-C (28) BIBO")
def test_sigma_bibo_fails_for_an_indefinite_gain():
    assert steps.check_sigma_bibo()[0].status == CORRECTED
    assert steps.check_sigma_bibo(sp.Matrix([[1, 2], [2, 1]]))[0].status == FALSIFIED


@flips("III-C (29) ultimate bound")
def test_ultimate_bound_of_sigma_mod_depends_on_theta():
    row = steps.check_ultimate_29()[0]
    assert row.status == CORRECTED and "D/P" in row.note
    assert steps.check_ultimate_29("sigma")[0].status == FALSIFIED


@flips("(5) e1, e2 from s")
def test_tracking_errors_unbounded_for_a_wrong_sign_of_lambda():
    d = ed.default_defs(1, 1)
    assert steps.check_tracking_errors(d)[0].status == VERIFIED
    bad = ed.mutate(d, s=-d.Lam * d.e1 + d.e2)
    assert steps.check_tracking_errors(bad)[0].status == FALSIFIED


@flips("(1) -> (2), L_a dropped")
def test_inductance_reduction_detects_a_wrong_back_emf():
    assert steps.check_inductance()[0].status == CORRECTED
    assert steps.check_inductance(back_emf_sign=-1)[0].status == FALSIFIED
