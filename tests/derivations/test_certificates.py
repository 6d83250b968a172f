"""The certificate rows (derivations.certificates) and the scope rows (derivations.scope).

Each row's verdict is checked with the paper's definitions and moved by one mutation
(``@flips``, read by the audit in ``test_derivations.py``); a solver that cannot be imported
gives an ``unverifiable`` row with the reason, never an exception. With ``CI`` set the
solvers must be installed (the ``proofs`` extra is part of ``test``): nothing skips.
"""

from __future__ import annotations

import sys
from fractions import Fraction

import pytest
import sympy as sp
from tests.support.verdict_flips import flips

from derivations import certificates as cert
from derivations import scope
from derivations.core import CORRECTED, EXAMPLE, FALSIFIED, GAP, UNVERIFIABLE, VERIFIED, t

#: one instance of (24) keeps the LMI mutations cheap
ONE = cert.INSTANCES_24[:1]


def _weaker_24(s, n2, k1, kappa, sigma1, eta1, eN, eNf):
    """(24) line 1 with its eps_N constant halved: false at Young's tight point."""
    return (
        -(k1 - 1 / (2 * eta1)) * s**2
        - kappa * (sigma1 - 1 / (2 * eta1)) * n2
        + eta1 / 4 * eN**2
        + kappa * eta1 / 2 * eNf**2
    )


def test_exact_ldl_decides_semidefiniteness_exactly():
    q = Fraction
    assert cert.exact_ldl([[q(1), q(1)], [q(1), q(1)]])[0]  # singular PSD
    assert not cert.exact_ldl([[q(1), q(1)], [q(1), q(1) - q(1, 10**12)]])[0]
    assert not cert.exact_ldl([[q(0), q(1)], [q(1), q(5)]])[0]  # zero pivot, entry below
    assert not cert.exact_ldl([[q(1), q(2)], [q(3), q(1)]])[0]  # not symmetric


@flips("(24) S-procedure LMI")
def test_lmi_certificate_of_24_and_its_mutation():
    row = cert.check_lmi_24(instances=ONE)[0]
    assert row.status == VERIFIED and "tau = (1/2, 10, 5)" in row.note
    assert "D = (1/2, 0, 5, 5, 0, 0, 0)" in row.note  # docs/derivations.md quotes it
    bad = cert.check_lmi_24(_weaker_24, instances=ONE)[0]
    assert bad.status == FALSIFIED and "infeasible" in bad.note and "V' = " in bad.note


@pytest.mark.parametrize(
    "module, check",
    [
        ("cvxpy", lambda: cert.check_lmi_24(instances=ONE)),
        ("z3", cert.check_eq36_smt),
        ("flint", cert.check_kappa_arb),
    ],
)
def test_a_missing_solver_gives_an_unverifiable_row_with_the_reason(monkeypatch, module, check):
    monkeypatch.setitem(sys.modules, module, None)  # import raises ImportError
    (row,) = check()
    assert row.status == UNVERIFIABLE and f"{module} is not importable" in row.note
    assert "servolab[proofs]" in row.note


def _raise(*args, **kwargs):
    raise RuntimeError("solver crashed")


@pytest.mark.parametrize(
    "module, attr, check, reason",
    [
        ("cvxpy", "Problem.solve", lambda: cert.check_lmi_24(instances=ONE), "Clarabel failed"),
        ("z3", "Solver.check", cert.check_eq36_smt, "z3 failed"),
        ("flint", "arb.union", cert.check_kappa_arb, "python-flint failed"),
    ],
)
def test_a_failing_solver_gives_an_unverifiable_row(monkeypatch, module, attr, check, reason):
    owner, name = attr.split(".")
    monkeypatch.setattr(getattr(__import__(module), owner), name, _raise)
    (row,) = check()
    assert row.status == UNVERIFIABLE and reason in row.note and "solver crashed" in row.note


@flips("Thm 1, Psi-free bound (Gram)")
def test_psi_free_bound_certificate_and_a_smaller_constant_refuted():
    row = cert.check_psi_free_bound()[0]
    assert row.status == VERIFIED and "M >= 0: w'Mw" in row.note
    c, g = cert.psi_free_bounds()
    assert cert.check_psi_free_bound(bound=c / 2)[0].status == FALSIFIED
    bad = cert.check_psi_free_bound(gamma_pe=g / 2)[0]
    assert bad.status == FALSIFIED and "PE: certificate fails" in bad.note


@flips("Thm 1: Psi bounded")
def test_theorem1_psi_circle_is_closed_only_by_a_psi_free_constant():
    assert cert.check_thm1_psi_bounded()[0].status == CORRECTED
    old = sp.Symbol("PsifN", positive=True) * sp.Symbol("eps_N", positive=True)  # eps_Nf-like
    assert cert.check_thm1_psi_bounded(old)[0].status == GAP


@flips("(36) constant, SMT")
def test_smt_refutes_the_printed_constant_and_not_the_corrected_one():
    row = cert.check_eq36_smt()[0]
    assert row.status == CORRECTED and "corrected: unsat" in row.note
    assert "printed: sat, witness" in row.note and ": True" in row.note
    bad = cert.check_eq36_smt(corrected=cert.mu1_squared_printed)[0]
    assert bad.status == FALSIFIED


@flips("Thm 2, Delta* closed form")
def test_delta_star_closed_form_and_a_sign_flip():
    assert cert.check_delta_star_form()[0].status == VERIFIED
    assert cert.check_delta_star_form(sign=-1)[0].status == FALSIFIED


@flips("Thm 2, kappa condition (arb)")
def test_kappa_condition_proved_above_the_closed_form_sup_and_refuted_below():
    row = cert.check_kappa_arb()[0]
    assert row.status == VERIFIED and "each of 44 boxes" in row.note
    bad = cert.check_kappa_arb(kappa_factor=0.95)[0]
    assert bad.status == FALSIFIED and "(1, 7/10, 1, 1/10)" in bad.note
    assert abs(cert.kappa_closed_form_sup() - 291.3594) < 1e-3  # 1/sigma1^2 scaling


@flips("Thm 2, finite-time scope")
def test_finite_time_scope_and_a_loop_where_everything_is_finite_time():
    row = scope.check_finite_time_scope()[0]
    assert row.status == CORRECTED and "= oo" in row.note and "1/l" in row.note
    everything = scope.check_finite_time_scope(
        e1_rate=sp.sqrt, Delta=sp.zeros(2, 1), psi_f=sp.Integer(1) + 0 * t
    )[0]
    assert everything.status == VERIFIED


@flips("PE of the closed-loop Psi")
def test_closed_loop_pe_is_a_gap_for_a_vector_regressor():
    assert scope.check_closed_loop_pe()[0].status == GAP
    assert scope.check_closed_loop_pe(n=1)[0].status == EXAMPLE


@flips("Remark 3, online PE test")
def test_online_test_passes_at_every_t_for_a_decaying_regressor():
    assert scope.check_online_test()[0].status == GAP
    assert scope.check_online_test(sp.Integer(1) + 0 * t)[0].status == EXAMPLE
