"""The estimators beyond the paper: DREM (and its finite-time form) and composite adaptation."""

from __future__ import annotations

import numpy as np
import pytest

import servolab as sl
from servolab.data.scenario import LAWS
from servolab.kernels import filters as fk
from servolab.kernels import laws as lk

NEW_LAWS = ("drem", "drem-ft", "composite")


def _regression(seed: int = 0, p: int = 5, n: int = 40):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(p, n))
    theta = rng.normal(size=p)
    P = A @ A.T
    return A, P, P @ theta, theta


def test_new_laws_are_selectable_everywhere():
    for law in NEW_LAWS:
        assert law in LAWS
        assert sl.scenarios.get("sim-a", law=law).controller_name == "adaptive"
    assert len(set(lk.CODES.values())) == len(lk.CODES)


def test_drem_mixing_gives_the_parameters_and_one_minus_r_squared():
    _, P, Q, theta = _regression()
    S, y = np.empty(5), np.empty(5)
    lk.drem_mixing(P, Q, lk.MIX_FLOOR, S, y)
    d = np.sqrt(np.diag(P))
    C = P / np.outer(d, d)
    np.testing.assert_allclose(S, 1.0 / np.diag(np.linalg.inv(C)), rtol=1e-10)
    np.testing.assert_allclose(y / S, theta, rtol=1e-9, atol=1e-12)
    assert np.all((S > 0) & (S <= 1))


def test_drem_mixing_is_silent_when_the_extension_is_singular():
    A, _, _, theta = _regression(p=4)
    A = np.vstack([A, A[0] + A[1]])  # fifth column a combination of two others
    P = A @ A.T
    S, y = np.full(5, 7.0), np.full(5, 7.0)
    lk.drem_mixing(P, P @ np.r_[theta, 1.0], lk.MIX_FLOOR, S, y)
    assert np.all(S == 0.0) and np.all(y == 0.0)


def test_collinear_groups_merges_identical_columns_only():
    A, _, _, _ = _regression(p=4)
    A6 = np.vstack([A[:3], A[0], 2.0 * A[1], A[3]])  # col 3 = col 0; col 4 = 2 col 1
    P = A6 @ A6.T
    psi = A6[:, -1].copy()
    rep = np.empty(6, dtype=np.int64)
    n = lk.collinear_groups(P, psi, psi, lk.COLLINEAR_TOL, lk.ACTIVE_TOL, rep)
    assert n == 5
    assert rep.tolist() == [0, 1, 2, 0, 4, 5]  # proportional columns are not merged
    # a rank-one P1 (the first steps of a run) makes every column collinear, but the
    # current regressor values differ: nothing is merged
    v = np.array([1.0, -2.0, 0.5, 3.0, 1.5, -1.0])
    lk.collinear_groups(np.outer(v, v), v, v, lk.COLLINEAR_TOL, lk.ACTIVE_TOL, rep)
    assert rep.tolist() == list(range(6))


def test_drem_law_splits_a_merged_sum_in_the_proportion_of_gamma():
    A, _, _, theta = _regression(p=5)
    A6 = np.vstack([A[:4], A[0], A[4]])
    P = A6 @ A6.T
    theta6 = np.r_[theta[:4], 0.3, theta[4]]
    gamma = np.diag([25.0, 5.0, 5.0, 5.0, 10.0, 5.0])
    psi = A6[:, -1].copy()
    out = np.empty(6)
    lk.drem_law(gamma, psi, fk.Filters(psi, P, P @ theta6), np.zeros(6), 0.02, False, out)
    assert out[0] / out[4] == pytest.approx(25.0 / 10.0, rel=1e-12)
    # the identifiable sum moves towards theta_0 + theta_4 at rate gamma_0 + gamma_4
    S = np.empty(5)
    lk.drem_mixing(
        P[np.ix_([0, 1, 2, 3, 5], [0, 1, 2, 3, 5])],
        (P @ theta6)[[0, 1, 2, 3, 5]],
        lk.MIX_FLOOR,
        S,
        np.empty(5),
    )
    expected = 35.0 * S[0] ** 2 / (S[0] ** 2 + 0.02**2) * (theta6[0] + theta6[4])
    assert out[0] + out[4] == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("err", [1e-3, 0.5, 20.0])
def test_drem_injections_where_the_regressor_is_large(err):
    S, delta = 0.8, 1e-4
    # gradient: h = (phi - phi_hat); finite time: h = sig(phi - phi_hat)^(1/2)
    assert lk.drem_gradient(S, S * err, delta) == pytest.approx(err, rel=1e-6)
    assert lk.drem_power(S, S * err, delta) == pytest.approx(np.sqrt(err), rel=1e-6)
    assert lk.drem_power(S, -S * err, delta) == pytest.approx(-np.sqrt(err), rel=1e-6)
    # a column that is not excited does not move
    assert abs(lk.drem_gradient(1e-6, 1e-6 * err, 0.05)) < 1e-3 * err


def test_composite_law_is_tracking_plus_normalised_prediction_error():
    rng = np.random.default_rng(1)
    psi, psif, th = rng.normal(size=6), rng.normal(size=6), rng.normal(size=6)
    gamma = np.diag(rng.uniform(1, 5, size=6))
    s, kappa, yf = 0.3, 10.0, -0.7
    out = np.empty(6)
    lk.composite_law(gamma, psi, s, kappa, th, psif, yf, out)
    eps = psif @ th - yf
    expected = gamma @ (psi * s - kappa * psif * eps / (1 + psif @ psif))
    np.testing.assert_allclose(out, expected, rtol=1e-12)


def test_fast_engine_dispatches_to_drem_not_to_a_stale_kernel(cached_run):
    """DREM waits for excitation, the finite-time law does not: theta_hat(0.05) differs.

    Guards against numba's cache=True, which recompiles a function only when its own
    file changes: a stale compiled engine sends the new codes to the ``else`` branch.
    """
    drem, ft = cached_run("sim-a", law="drem"), cached_run("sim-a", law="finite-time")
    i = drem.at(0.05)
    assert drem.theta_hat[i, 5] == pytest.approx(5.0, abs=1e-9)  # DREM still gated
    assert abs(ft.theta_hat[i, 5] - 5.0) > 1.0


@pytest.mark.parametrize("law", ["drem", "drem-ft"])
def test_drem_on_sim_a_learns_theta_and_load_within_one_percent_by_5s(cached_run, law):
    res = cached_run("sim-a", law=law)
    i = res.at(5.0)
    th = res.theta_hat[i]
    assert abs(th[5] / 10.0 - 1.0) < 0.01
    assert abs(th[1] / 1.0 - 1.0) < 0.01
    # only the sum of the duplicated -x2 weights is identifiable; it is learnt too
    assert abs((th[0] + th[4]) / 2.8 - 1.0) < 0.02
    assert res.scenario.theta0 == sl.scenarios.get("sim-a").theta0  # preset untouched


def test_drem_on_sim_b_follows_the_jump(cached_run):
    res = cached_run("sim-b", law="drem")
    th = res.theta_hat[-1]
    assert abs(th[5] / 8.0 - 1.0) < 0.01
    assert abs(th[1] / 1.5 - 1.0) < 0.01


def test_composite_on_sim_a_reaches_theta(cached_run):
    assert cached_run("sim-a", law="composite").theta_hat[-1, 5] == pytest.approx(10.0, rel=0.01)


@pytest.mark.parametrize("law", NEW_LAWS)
def test_blocks_engine_agrees_with_fast_engine_on_the_new_laws(law):
    sc = sl.scenarios.get("sim-a", law=law, t_final=0.3)
    fast, blocks = sl.simulate(sc, "fast"), sl.simulate(sc, "blocks")
    assert np.max(np.abs(fast.theta_hat[-1] - sc.theta0)) > 0.1  # the law has acted
    assert np.max(np.abs(fast.theta_hat - blocks.theta_hat)) < 1e-3
