"""Kernels checked against their equations through properties, not stored numbers."""

from __future__ import annotations

import numpy as np

import servolab as sl
from servolab.kernels import controllers, excitation, filters, friction, laws, regressor


def _psi(sc, x1, x2, u):
    out = np.empty(sc.n_params)
    regressor.regressor(
        x1,
        x2,
        u,
        regressor.CODES[sc.basis],
        np.asarray(sc.beta),
        np.asarray(sc.rbf_centers).reshape(-1, 2),
        np.asarray(sc.rbf_widths),
        out,
    )
    return out


def test_regressor_reproduces_the_plant_exactly_when_friction_is_model_4():
    """(12): with the smooth friction (4) in the plant, x2' = Theta^T Psi with eps = 0."""
    sc = sl.scenarios.get("sim-a", friction="smooth", plant_alpha=(0.02, 0.07, 0.08))
    rng = np.random.default_rng(1)
    from servolab.kernels import plant

    for x1, x2, u in rng.uniform(-2, 2, size=(50, 3)):
        dx = np.empty(2)
        plant.plant_rate(np.array([x1, x2]), u, sc.plant_array(), 1, sc.friction_array(), dx)
        assert abs(dx[1] - sc.true_theta() @ _psi(sc, x1, x2, u)) < 1e-12


def test_reduced_basis_drops_the_duplicate_column():
    a, r = sl.scenarios.get("sim-a"), sl.scenarios.get("exp-1")
    pa, pr = _psi(a, 0.3, -0.7, 1.5), _psi(r, 0.3, -0.7, 1.5)
    assert pa[0] == pa[4] == 0.7  # section V: -x2 twice (x2 = -0.7)
    np.testing.assert_array_equal(pr, pa[[0, 1, 2, 3, 5]])


def test_smooth_friction_tends_to_coulomb_viscous():
    for v in (-0.5, -0.01, 0.02, 0.3):
        smooth = friction.smooth_friction(v, 0.0, 0.07, 0.08, 100.0, 1.0, 1e5)
        assert abs(smooth - friction.coulomb_viscous(v, 0.07, 0.08, 0.0)) < 1e-9


def test_stribeck_peaks_at_the_static_level():
    assert abs(friction.stribeck(1e-9, 0.07, 0.1, 0.05, 0.08, 0.0) - 0.1) < 1e-9
    assert abs(friction.stribeck(1.0, 0.07, 0.1, 0.05, 0.08, 0.0) - (0.07 + 0.08)) < 1e-9


def test_control_10_cancels_the_estimated_dynamics():
    """With Theta_hat = Theta the closed loop obeys s' = -k1 s (eq. 11 with zero error)."""
    sc = sl.scenarios.get("sim-a", friction="smooth", plant_alpha=(0.02, 0.07, 0.08))
    theta = sc.true_theta()
    x1, x2, xd, xd_dot, xd_ddot = 0.05, 0.4, 0.02, 0.1, -1.0
    e1, e2, s = filters.control_error(x1, x2, xd, xd_dot, sc.Lambda)
    gains = controllers.Gains(k1=sc.k1, lam=sc.Lambda, k2=0.0, width=0.0, floor=1e-3)
    u = controllers.adaptive_control(s, e2, xd_ddot, _psi(sc, x1, x2, 0.0), theta, gains, 0.0)
    x2dot = theta @ _psi(sc, x1, x2, u)
    s_dot = sc.Lambda * e2 + x2dot - xd_ddot
    assert abs(s_dot + sc.k1 * s) < 1e-9


def test_leakage_and_pe_margin():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(4, 4))
    P1 = A @ A.T
    th, Q1 = rng.normal(size=4), rng.normal(size=4)
    H1 = np.empty(4)
    filters.leakage(P1, Q1, th, H1)
    np.testing.assert_allclose(H1, P1 @ th - Q1)
    assert abs(excitation.pe_margin(P1) - np.linalg.eigvalsh(P1)[0]) < 1e-12


def test_pe_margins_along_a_stack_are_lapacks_to_the_certified_tolerance():
    """Warm-started and certified lambda_min (kernels.excitation.warm_margins) against
    eigvalsh: a slowly turning PD stack, an exactly singular one (two equal columns, as
    sim-a's Psi), a cluster, a zero matrix, an indefinite one and a NaN."""
    rng = np.random.default_rng(3)
    p, n = 6, 400
    Q, _ = np.linalg.qr(rng.normal(size=(p, p)))
    lam = np.array([1e-4, 2e-3, 0.1, 0.5, 1.0, 3.0])
    stack = []
    for i in range(n):  # eigenvectors turn and lambda_min crosses lambda_2 on the way
        c, s = np.cos(0.01 * i), np.sin(0.01 * i)
        R = np.eye(p)
        R[:2, :2] = [[c, -s], [s, c]]
        V = Q @ R
        w = lam.copy()
        w[0] = 1e-4 + 4e-3 * i / n
        stack.append(V @ np.diag(w) @ V.T)
    B = rng.normal(size=(p, 3))
    B[:, 0] = B[:, 2]
    stack.append(B @ B.T)  # rank 2 (two of its three columns are equal)
    X = rng.normal(size=(10, p))
    X[:, 4] = X[:, 0]
    stack.append(X.T @ X)  # exactly singular: e0 - e4 is a null vector
    stack.append(np.diag([1.0, 1.0 + 1e-13, 2.0, 3.0, 4.0, 5.0]))
    stack.append(np.zeros((p, p)))
    stack.append(np.diag([-1.0, 1.0, 2.0, 3.0, 4.0, 5.0]))
    bad = np.eye(p)
    bad[2, 3] = np.nan
    stack.append(bad)
    P = np.array(stack)
    out = excitation.pe_margins(P)
    ref = np.linalg.eigvalsh(0.5 * (P[:-1] + np.swapaxes(P[:-1], 1, 2)))[:, 0]
    scale = np.maximum(np.abs(np.trace(P[:-1], axis1=1, axis2=2)), 1.0)
    assert np.all(np.abs(out[:-1] - ref) <= 2 * excitation.CERTIFY * scale)
    assert abs(out[n + 1]) < 1e-15 and out[-3] == 0.0 and out[-2] == -1.0
    assert np.isnan(out[-1])
    # along a run, the warm start certifies nearly every sample without LAPACK
    run = sl.simulate(sl.scenarios.get("sim-b", t_final=3.0))
    margins, ok = np.empty(run.t.size), np.zeros(run.t.size, dtype=bool)
    by_lapack = excitation.warm_margins(np.ascontiguousarray(run.P1), margins, ok)
    assert ok.all() and by_lapack < 0.01 * run.t.size


def test_finite_time_law_is_31_for_large_h1_and_bounded():
    rng = np.random.default_rng(2)
    p = 6
    gamma = np.diag(rng.uniform(1, 5, p))
    P1 = np.eye(p) * 2.0
    H1 = rng.normal(size=p) * 100.0
    psi, s, kappa = rng.normal(size=p), 0.3, 10.0
    out = np.empty(p)
    laws.finite_time_law(gamma, psi, s, kappa, P1, H1, 0.02, out)
    exact = gamma @ (psi * s - kappa * P1.T @ H1 / np.linalg.norm(H1))
    np.testing.assert_allclose(out, exact, rtol=1e-7)
    small = H1 * 1e-9  # ||H1|| << delta: the regularised law is linear, -kappa Gamma P1 H1/delta
    laws.finite_time_law(gamma, psi, 0.0, kappa, P1, small, 0.02, out)
    np.testing.assert_allclose(out, -kappa * gamma @ P1 @ small / 0.02, rtol=1e-6)


def test_projection_stops_theta_at_the_bound_only_when_moving_down():
    th = np.array([1.0, 0.1])
    rate = np.array([-1.0, -2.0])
    laws.project_lower(th, rate, 1, 0.1)
    np.testing.assert_array_equal(rate, [-1.0, 0.0])
    rate = np.array([-1.0, 2.0])
    laws.project_lower(th, rate, 1, 0.1)
    assert rate[1] == 2.0


def test_guard_keeps_the_division_finite():
    assert controllers.safe_divisor(0.0, 1e-3) == 1e-3
    assert controllers.safe_divisor(-1e-9, 1e-3) == -1e-3
    assert controllers.safe_divisor(5.0, 1e-3) == 5.0
