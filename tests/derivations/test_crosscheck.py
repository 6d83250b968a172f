"""Numerical cross-checks along sim-a (skipped only when servolab is not importable)."""

from __future__ import annotations

import numpy as np
import pytest
from tests.support.verdict_flips import flips

from derivations import crosscheck as cc
from derivations.core import FALSIFIED, UNVERIFIABLE, VERIFIED

pytest.importorskip("servolab.simulation")


@pytest.fixture(scope="module")
def trajectories():
    return tuple(cc.load_trajectory(h) for h in cc.PERIODS)


@pytest.fixture(scope="module")
def lemma1_runs():
    return cc.lemma1_trajectories()


@flips("Lemma 1 (numeric)")
def test_lemma1_numeric_holds_and_detects_wrong_sign(lemma1_runs):
    row = cc.check_lemma1_numeric(lemma1_runs)[0]
    assert row.status == VERIFIED, row.note
    fine = cc.lemma1_exact_residuals(lemma1_runs[1])
    assert fine["residual"] < 0.1 * min(fine["Delta"], fine["D"])  # both terms resolved
    bad = tuple(cc.mutate(tr, theta_true=2 * tr.theta_hat - tr.theta_true) for tr in lemma1_runs)
    assert cc.check_lemma1_numeric(bad)[0].status == FALSIFIED


def test_lemma1_numeric_needs_the_x20_term_and_delta(lemma1_runs):
    no_d = tuple(cc.mutate(tr, qdot0=0.0) for tr in lemma1_runs)  # the uncorrected lemma
    assert cc.check_lemma1_numeric(no_d)[0].status == FALSIFIED
    no_delta = tuple(cc.mutate(tr, eps=0.0 * tr.eps) for tr in lemma1_runs)
    assert cc.check_lemma1_numeric(no_delta)[0].status == FALSIFIED


def test_lemma1_numeric_detects_wrong_forgetting_factor(lemma1_runs):
    bad = tuple(cc.mutate(tr, P1=tr.P1 * 1.05) for tr in lemma1_runs)
    assert cc.check_lemma1_numeric(bad)[0].status == FALSIFIED


@flips("(23) (numeric)")
def test_eq23_numeric_holds_and_detects_wrong_gain(trajectories):
    row = cc.check_eq23_numeric(trajectories)[0]
    assert row.status == VERIFIED, row.note
    bad = tuple(cc.mutate(tr, kappa=0.9 * tr.kappa) for tr in trajectories)
    assert cc.check_eq23_numeric(bad)[0].status == FALSIFIED
    bad_g = tuple(
        cc.mutate(tr, Gamma=np.diag(np.diag(tr.Gamma))[::-1, ::-1]) for tr in trajectories
    )
    assert cc.check_eq23_numeric(bad_g)[0].status == FALSIFIED


def test_discrete_filter_and_integral_are_exact_on_known_inputs():
    h, k, ell = 1e-3, 0.01, 2.0
    tt = np.arange(0, 1 + h / 2, h)
    y = cc.first_order_filter(tt.copy(), h, k)  # ramp through k y' + y = t
    exact = tt - k * (1 - np.exp(-tt / k))
    assert np.max(np.abs(y - exact)) < 1e-12
    g = np.ones((tt.size, 1))
    integ = cc.forgetting_integral(g, h, ell)[:, 0]
    assert np.max(np.abs(integ - (1 - np.exp(-ell * tt)) / ell)) < 1e-6


def test_unavailable_servolab_gives_unverifiable(monkeypatch):
    monkeypatch.setattr(cc, "servolab_available", lambda: False)
    rows = cc.checks()
    assert all(r.status == UNVERIFIABLE and r.note == "servolab not available" for r in rows)


@flips("V (numeric PE)")
def test_excitation_numeric_finds_null_direction(trajectories):
    row = cc.check_excitation_numeric(trajectories[0])[0]
    assert row.status == FALSIFIED, row.note
    # with a well-excited (identity-shifted) P1 the same check passes
    tr = trajectories[0]
    shifted = cc.mutate(tr, P1=tr.P1 + np.eye(tr.P1.shape[1])[None])
    assert cc.check_excitation_numeric(shifted)[0].status == VERIFIED
