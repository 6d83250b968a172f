"""(30)/(31) as printed (sgn(s), ||H1||) against Theorem 2 and against servolab's regularised law.

``tests/support/sliding_reference.py`` integrates sim-a's finite-time loop with the discontinuity
kept (event s = 0, Filippov's equivalent control on the surface). The window is 0.35 s: it
holds the reaching of s = 0 (0.174 s, after a transversal crossing at 0.090 s), a velocity
reversal on the surface (0.25 s), and ends before the law's own sliding mode on H1 = 0
(about 0.37 s, which the reference does not integrate: it stops there,
``sliding_reference.H1_FLOOR``). One reference run (about a second) serves every test but one,
which runs k2 = 0.5 to see the loop leave the surface where the sliding condition fails.

Theorem 2's bound. T_d = 2 sqrt(V(0))/mu~1 with V of (34) and mu~1 of (36) is not finite
for sim-a: P1(0) = 0 leaves V(0) undefined, and the regressor's first and fifth columns are
both -x2, so lambda_min(P1) = 0 at every t (sigma1 = 0, mu~1 <= 0). What the printed
reading (the argument started at t = 0) gives: V(0) >= s(0)^2/2 (the H1 term is >= 0 wherever
it exists) and mu~1 <= (k2 - eps_N) sqrt(2) (the other terms only lower it), so
T_d >= |s(0)|/(k2 - eps_N), with eps_N = sup|eps| = Tc/J (eps = (Tc/J)(tanh(b3 x2) - sgn x2)
comes arbitrarily close to Tc/J at each reversal, and the run reverses): 0.174 s against
14.6 s. That is not so for every reading: under the corrected one (row 'Thm 2, V(0) and
T_d': T = t0 + 2 sqrt(V(t0))/mu~1, started where P1 is invertible) the same bound is
t0 + |s(t0)|/(k2 - eps_N), 0.122 s for t0 = 0.1 s, below the reaching time: the reference
does not test that reading. And T is where V = 0, which needs H1 = 0 as well: the
reference stops at 0.35 s, before H1 slides, so it measures the reaching of s = 0 only.
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np
import pytest
from tests.support import reference_sim as rs
from tests.support import sliding_reference as sr

import servolab as sl

T = 0.35
TIMES = np.round(np.arange(0.0, T + 1e-9, 0.01), 6)
W = rs.SIM_A.switch_width  # servolab's sat(s/w) of (30): w = 0.01
#: sliding on the surface: s is not reset, so |s| is the integration's drift (atol 1e-12 on q
#: and x2, Lambda = 50: ~1e-10 would already be a hundred times what DOP853 leaves)
S_DRIFT = 1e-9


@functools.cache
def reference() -> sr.SlidingRun:
    return sr.simulate(replace(rs.SIM_A, law="finite-time", t_final=T), TIMES)


@functools.cache
def engine(**overrides) -> sl.Result:
    sc = sl.scenarios.get("sim-a", law="finite-time", t_final=T, **overrides)
    return sl.simulate(sc)


def _at(res: sl.Result, key: str) -> np.ndarray:
    return getattr(res, key)[[res.at(t) for t in TIMES]]


def test_sliding_reference_imports_nothing_of_servolab():
    import ast
    from pathlib import Path

    tree = ast.parse(Path(sr.__file__).read_text(encoding="utf-8"))
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert "tests.support.reference_sim" in names
    assert not [m for m in names if m.startswith("servolab")]


def test_reaching_time_is_within_the_printed_reading_of_theorem_2_bound():
    ref = reference()
    c, s0 = rs.SIM_A, abs(ref.s[0])  # s(0) = Lambda e1(0) + e2(0)
    eps_n = c.plant.Tc / c.plant.J
    t_d_min = s0 / (c.k2 - eps_n)  # the smallest T_d of (36) for any V(0), mu~1 (docstring)
    assert ref.reversals >= 1  # so sup|eps| = Tc/J is the run's own eps_N
    assert math.isclose(s0, 5.0 - 0.2 * math.pi) and math.isclose(t_d_min, 14.5723, rel_tol=1e-4)
    assert 0.0 < ref.t_reach <= t_d_min, (ref.t_reach, t_d_min)
    assert ref.t_reach == pytest.approx(0.1742, abs=1e-3)  # measured; printed in the docs
    # the printed T_d itself is infinite here: lambda_min(P1) = 0 (columns 1 and 5 agree)
    P1 = ref.x[-1, rs.IP1].reshape(rs.P, rs.P)
    eig = np.linalg.eigvalsh(P1)
    assert eig[0] <= 1e-12 * eig[-1] and np.allclose(P1[:, 0], P1[:, 4], rtol=0, atol=1e-14)
    # the corrected reading, started at t0 = 0.1 s: its lower bound is below the reaching time
    t0 = 0.1
    late = t0 + abs(np.interp(t0, ref.t, ref.s)) / (c.k2 - eps_n)
    assert late == pytest.approx(0.122, abs=2e-3) and late < ref.t_reach


def test_on_the_surface_s_stays_zero_while_the_sliding_condition_holds():
    ref = reference()
    # one stay, from the reaching to the end of the window (the condition never fails here)
    assert ref.intervals == [(ref.t_reach, T)] and ref.crossings == 1
    lo, hi = ref.sigma_on_surface
    assert -1.0 < lo < hi < 1.0  # |u_eq - u0| < k2/theta^ at every sample on the surface
    assert ref.max_s_sliding <= S_DRIFT
    after = ref.t > ref.t_reach
    assert np.max(np.abs(ref.s[after])) <= S_DRIFT and abs(ref.s[0]) > 0.1
    assert ref.min_norm_h1 > sr.H1_FLOOR  # the law's ||H1|| stays away from 0 in the window


def test_the_loop_leaves_the_surface_where_the_sliding_condition_fails():
    """With k2 = 0.5 < eps_N = Tc/J the switching term cannot absorb the Coulomb jump at the
    reversal (0.25 s): sigma_eq reaches -1 just before it, the loop leaves the surface,
    and comes back twice (with the paper's k2 = 1, sigma_eq only comes to -0.95 there)."""
    weak = sr.simulate(replace(rs.SIM_A, law="finite-time", t_final=T, k2=0.5), TIMES)
    stays = weak.intervals
    assert len(stays) >= 2 and stays[0][1] < 0.25 < stays[1][0], stays
    ends, starts = [b for _, b in stays[:-1]], [a for a, _ in stays[1:]]
    assert all(e < a for e, a in zip(ends, starts, strict=True)), stays  # off in between
    assert weak.sigma_on_surface[0] == pytest.approx(-1.0, abs=1e-9)  # left at sigma_eq = -1
    assert weak.sigma_on_surface[1] < 1.0 and weak.max_s_sliding <= S_DRIFT
    between = (weak.t > stays[1][1]) & (weak.t < stays[2][0])
    assert np.all(np.abs(weak.s[between]) > 10 * S_DRIFT)  # off the surface s is not 0


def test_regularised_engine_stays_within_the_boundary_layer_of_the_sliding_reference():
    """servolab's sim-a as it runs (sat(s/0.01), delta = 0.05): after the reaching its s stays
    in the layer |s| <= w, and its position within w/Lambda of the sliding solution
    (e1' = s - Lambda e1 with |s_reg - s| <= w)."""
    ref, res = reference(), engine()
    s_reg = _at(res, "s")
    assert np.max(np.abs(s_reg[TIMES > ref.t_reach + 0.01])) <= W
    assert np.max(np.abs(_at(res, "q") - ref.q)) <= W / rs.SIM_A.Lambda


def test_estimates_converge_to_the_sliding_reference_as_the_layer_shrinks():
    """With delta of (31) made negligible (1e-6, against ||H1|| >= 3e-3 here) and a step fine
    enough (5e-5 s) that the engine's own error is below the layer's effect, theta^_i
    differs from the sliding solution by what the layer adds to the term Gamma Psi s of (31)
    (|s| <= w against s = 0) from the first touch of s = 0 on: at most
    Gamma_i sup|Psi_i| w (T - t_touch), Psi_i read off the reference (0.010-0.026 here).
    Measured 1.3e-3 up to 0.25 s, and it falls at least five-fold from w = 0.01 to 0.001
    (9e-5; q: 6e-5 -> 7e-6). With servolab's default delta = 0.05 theta^ differs by up to
    0.3 (at 0.35 s), beyond that bound: ||H1|| is 0.01-0.15 here, so that delta is not small
    and the default law is not (31) as printed."""
    ref = reference()
    early = TIMES <= 0.25  # before ||H1|| becomes small and the engine's step error shows
    diff = {}
    for w in (W, W / 10):
        res = engine(switch_width=w, ft_delta=1e-6, rk4_step=5e-5)
        diff[w] = (
            np.max(np.abs(_at(res, "theta_hat") - ref.theta_hat)[early], axis=0),
            np.max(np.abs(_at(res, "q") - ref.q)),
        )
    x2 = np.abs(ref.x[:, rs.IV])
    psi = np.c_[x2, np.ones_like(x2), np.ones_like(x2), np.ones_like(x2), x2, np.abs(ref.u)]
    touched = ref.t >= ref.t_touch
    tol = np.array(rs.SIM_A.gamma) * psi[touched].max(axis=0) * W * (T - ref.t_touch)
    assert np.all(diff[W][0] <= tol), (diff, tol)
    assert np.all(diff[W / 10][0] <= 0.2 * diff[W][0].max()), diff
    assert diff[W / 10][1] <= 0.2 * diff[W][1], diff
    default = np.max(np.abs(_at(engine(), "theta_hat") - ref.theta_hat), axis=0)
    assert np.any(default > tol), (default, tol)  # servolab's delta = 0.05 matters


def test_after_the_reaching_e1_decays_exponentially_not_in_finite_time():
    """Finite time covers s (and H1), not e1: on s = 0, e1' = -Lambda e1, so e1 = e1(t_r)
    e^(-Lambda (t - t_r)), -3.4e-5 at the reaching and -5.2e-9 at 0.35 s (row 'Thm 2,
    finite-time scope')."""
    ref, c = reference(), rs.SIM_A
    prm = rs.numbers(c, rs.Mode(c.plant, sign=1.0, noise=0.0, clamped=False))
    e1 = np.array([q - rs.desired(prm, tk)[0] for q, tk in zip(ref.q, ref.t, strict=True)])
    after = ref.t > ref.t_reach
    at_reach = e1[after][0] * math.exp(c.Lambda * (ref.t[after][0] - ref.t_reach))
    expected = at_reach * np.exp(-c.Lambda * (ref.t[after] - ref.t_reach))
    assert np.allclose(e1[after], expected, rtol=1e-6, atol=0)
    assert at_reach == pytest.approx(-3.4e-5, rel=0.02)
    assert e1[-1] == pytest.approx(-5.2e-9, rel=0.01)
