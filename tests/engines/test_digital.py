"""The digital controller: each filter's discretisation, the differentiator, the sampled blocks."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import servolab as sl
from servolab.blocks import sampled_loop as sampled_blocks
from servolab.engines import digital
from servolab.engines.sampled import simulate_sampled
from servolab.kernels import differentiator as dk
from servolab.kernels import filters as fk

T = 0.01


# -- the discretisation of each filter ------------------------------------------------
@pytest.mark.parametrize("k", [0.1, 0.001, 3.0])
def test_lowpass_step_is_the_zoh_equivalent(k):
    """x2f, Psi_f of (13): v + g(1/k, T) v' is python-control's ZOH of 1/(k s + 1)."""
    d = ct.c2d(ct.tf([1.0], [k, 1.0]), T, method="zoh")
    a_zoh = -d.den[0][0][1]  # v[n+1] = a v[n] + b x[n]
    b_zoh = d.num[0][0][-1]
    g = digital.exp_euler_gain(1.0 / k, T)
    v, x = 0.3, -1.7
    stepped = v + g * fk.lowpass_rate(x, v, k)
    assert stepped == pytest.approx(a_zoh * v + b_zoh * x, rel=1e-12, abs=1e-12)


def test_lowpass_step_is_exact_for_held_inputs():
    """Against the closed-form solution of k v' + v = x for x held on each sample."""
    k = 0.1
    rng = np.random.default_rng(1)
    xs = rng.uniform(-1, 1, 50)
    v = v_exact = 0.0
    for x in xs:
        v += digital.exp_euler_gain(1.0 / k, T) * fk.lowpass_rate(x, v, k)
        v_exact = x + (v_exact - x) * math.exp(-T / k)
    assert v == pytest.approx(v_exact, abs=1e-13)


def test_exp_euler_gain_limits():
    assert digital.exp_euler_gain(0.0, T) == T  # no pole: forward Euler
    assert digital.exp_euler_gain(1e-12, T) == pytest.approx(T)
    assert digital.exp_euler_gain(1e4, T) == pytest.approx(1e-4)  # fast pole: 1/a


def test_pq_step_is_exact_for_held_regressor():
    """P1, Q1 of (14): exact when Psi_f and (x2 - x2f)/k are held over the sample."""
    p, l, k = 5, 10.0, 0.1  # noqa: E741 - the paper's symbol
    rng = np.random.default_rng(2)
    psif, P1, Q1 = rng.normal(size=p), np.zeros((p, p)), np.zeros(p)
    x2, x2f = 0.7, 0.2
    dP1, dQ1 = np.empty((p, p)), np.empty(p)
    n = 37
    for _ in range(n):
        fk.pq_rates(fk.Filters(psif, P1, Q1), x2, x2f, k, l, fk.Filters(psif, dP1, dQ1))
        g = digital.exp_euler_gain(l, T)
        P1 += g * dP1
        Q1 += g * dQ1
    decay = 1.0 - math.exp(-l * n * T)
    np.testing.assert_allclose(P1, np.outer(psif, psif) * decay / l, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(Q1, psif * (x2 - x2f) / k * decay / l, rtol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.lists(st.floats(-20, 20), min_size=5, max_size=5), min_size=1, max_size=30))
def test_pq_step_keeps_p1_symmetric_psd(rows):
    """The step is a positive combination of P1 and Psi_f Psi_f^T: Lemma 2's test stays valid."""
    p, l = 5, 10.0  # noqa: E741 - the paper's symbol
    P1, Q1 = np.zeros((p, p)), np.zeros(p)
    dP1, dQ1 = np.empty((p, p)), np.empty(p)
    for r in rows:
        psif = np.array(r)
        fk.pq_rates(fk.Filters(psif, P1, Q1), 0.0, 0.0, 0.1, l, fk.Filters(psif, dP1, dQ1))
        P1 += digital.exp_euler_gain(l, T) * dP1
    np.testing.assert_allclose(P1, P1.T, atol=0)
    assert np.linalg.eigvalsh(P1)[0] >= -1e-9 * max(1.0, np.abs(P1).max())


def test_discrete_loop_converges_to_the_continuous_engine_first_order():
    """Exact speed, no encoder, no delay: the sampled loop tends to the fast engine as T -> 0,
    the estimates with an error halving with T (forward Euler of the law: first order)."""
    sc = sl.scenarios.get("exp-1", t_final=4.0, encoder_resolution=0.0, delay_samples=0)
    ref = sl.simulate(sc)
    errs = []
    for period in (4e-3, 2e-3, 1e-3):
        res = simulate_sampled(sc, period=period, velocity="exact", substeps=int(period / 1e-4))
        errs.append(np.abs(res.theta_hat[-1] - ref.theta_hat[-1]).max())
        assert res.e1_rms(1.0) == pytest.approx(ref.e1_rms(1.0), rel=0.03)
    assert errs[2] < 2e-3
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(1.6 < r < 2.5 for r in ratios), (errs, ratios)


def test_projection_holds_theta_in_the_discrete_step():
    sc = sl.scenarios.get("exp-1", theta0=(0, 0, 0, 0, 0.15), gamma=(2, 1, 1, 2, 400.0))
    res = simulate_sampled(sc, t_final=3.0)
    assert res.theta_hat[:, -1].min() >= sc.theta_min


# -- the step function, the delay line and the python-control blocks ------------------
def test_block_loop_equals_the_compiled_sampled_loop():
    """ct.interconnect of the dt blocks and the compiled loop are the same computation."""
    sc = sl.scenarios.get("exp-1", t_final=1.5)
    res = simulate_sampled(sc)
    sys = sampled_blocks.sampled_closed_loop(sc)
    assert sys.dt == pytest.approx(T)
    resp = ct.input_output_response(sys, res.t, 0, sampled_blocks.sampled_initial_state(sc))
    out = {name: resp.outputs[i] for i, name in enumerate(resp.output_labels)}
    np.testing.assert_allclose(out["u"], res.u, atol=1e-12)
    np.testing.assert_allclose(out["q"], res.q, atol=1e-12)
    np.testing.assert_allclose(out["qdot_hat"], res.extra["qdot_hat"], atol=1e-12)
    np.testing.assert_allclose(out["theta_hat[4]"], res.theta_hat[:, 4], atol=1e-12)
    assert np.abs(res.u).max() > 0.5  # something happened


def test_step_function_reproduces_the_sampled_loop():
    """DiscreteController.step fed with the loop's measurements gives the loop's commands,
    both with its own delay line and with the applied command given explicitly."""
    sc = sl.scenarios.get("exp-2", law="sigma", t_final=2.0)
    res = simulate_sampled(sc)
    own, told = digital.DiscreteController(sc), digital.DiscreteController(sc)
    u_own = [
        own.step(t, q, w) for t, q, w in zip(res.t, res.q_meas, res.extra["qdot_hat"], strict=True)
    ]
    u_told = [
        told.step(t, q, w, ua)
        for t, q, w, ua in zip(
            res.t, res.q_meas, res.extra["qdot_hat"], res.extra["u_applied"], strict=True
        )
    ]
    np.testing.assert_allclose(u_own, res.u, atol=1e-12)
    np.testing.assert_allclose(u_told, res.u, atol=1e-12)
    np.testing.assert_allclose(own.theta_hat, told.theta_hat, atol=1e-12)
    assert own.last()["u"] == pytest.approx(u_own[-1])


#: DiscreteController.step run as plain Python (numba disabled): the commands of a few
#: samples, printed as JSON.
PLAIN_STEPS = """
import json, math
import servolab as sl
from servolab.engines import digital
ctl = digital.DiscreteController(sl.scenarios.get("exp-1"))
print(json.dumps([ctl.step(0.01 * k, 0.2 * math.sin(k / 7), 0.3 * math.cos(k / 7))
                  for k in range(40)] + ctl.P1.ravel().tolist()))
print(json.dumps(sl.simulate(sl.scenarios.get("exp-1", t_final=0.2), "sampled").u.tolist()))
"""


def test_step_runs_as_plain_python_with_numba_disabled():
    """``NUMBA_DISABLE_JIT=1`` (the debugging mode ``servolab._jit`` documents) runs the
    same step as plain Python, its views of P1 NumPy's (``reshape``): the commands and
    P1 of the compiled step, to rounding; and the sampled-data engine, whose commands are
    the compiled engine's (no helper process, nothing compiled ahead)."""
    import json
    import os
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    proc = subprocess.run([sys.executable, "-c", PLAIN_STEPS], env=env, capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    plain, plain_loop = (json.loads(line) for line in proc.stdout.splitlines()[-2:])
    ctl = digital.DiscreteController(sl.scenarios.get("exp-1"))
    steps = [ctl.step(0.01 * k, 0.2 * math.sin(k / 7), 0.3 * math.cos(k / 7)) for k in range(40)]
    compiled = steps + ctl.P1.ravel().tolist()
    assert np.ptp(steps) > 0.1  # the commands move
    np.testing.assert_allclose(plain, compiled, rtol=1e-12, atol=1e-12)
    loop = simulate_sampled(sl.scenarios.get("exp-1", t_final=0.2)).u
    assert np.ptp(loop) > 0.1 and len(plain_loop) == len(loop) == 21
    np.testing.assert_allclose(plain_loop, loop, rtol=1e-12, atol=1e-12)


def test_delay_line_shifts_the_applied_command():
    sc = sl.scenarios.get("exp-1", delay_samples=2)
    res = simulate_sampled(sc, t_final=0.5)
    np.testing.assert_array_equal(res.extra["u_applied"][2:], res.u[:-2])
    assert res.extra["u_applied"][0] == res.extra["u_applied"][1] == 0.0
    no_delay = simulate_sampled(sc.replace(delay_samples=0), t_final=0.5)
    np.testing.assert_array_equal(no_delay.extra["u_applied"], no_delay.u)


def test_regressor_holds_the_applied_command():
    res = simulate_sampled(sl.scenarios.get("exp-1"), t_final=0.5)
    np.testing.assert_array_equal(res.psi[:, -1], res.extra["u_applied"])
    assert not np.array_equal(res.psi[:, -1], res.u)


def test_controller_state_names_match_the_layout():
    sc = sl.scenarios.get("exp-1")
    names = sl.model.controller_state_names(sc)
    x = sl.model.initial_controller_state(sc)
    assert len(names) == x.size
    lay = sl.model.controller_layout(sc)
    assert [names[i] for i in range(*lay["theta_hat"].indices(x.size))][-1] == "theta_hat[4]"
    assert names[-1] == "u_delay[1]"
    np.testing.assert_array_equal(x[lay["theta_hat"]], sc.theta0)


def test_period_must_be_positive():
    with pytest.raises(ValueError, match="period"):
        digital.DiscreteController(sl.scenarios.get("exp-1"), period=0.0)


# -- Levant's differentiator ----------------------------------------------------------
def _run_diff(signal, n, period=T, **kw):
    d = digital.Differentiator(period, **kw)
    return np.array([d.update(signal(k * period)) for k in range(n)])


def test_implicit_differentiator_is_exact_on_a_ramp_without_chattering():
    est = _run_diff(lambda t: 0.3 + 0.5 * t, 300)
    np.testing.assert_allclose(est[50:], 0.5, atol=1e-12)
    explicit = _run_diff(lambda t: 0.3 + 0.5 * t, 300, implicit=False)
    chatter = explicit[150:].max() - explicit[150:].min()
    lam0, gain = dk.LAMBDAS[1][0], digital.DEFAULT_DIFF_GAIN
    assert chatter == pytest.approx(2 * lam0 * gain * T, rel=0.05)  # lam0 L tau each way


def test_implicit_differentiator_on_a_parabola_within_its_bound():
    """|f''| = 3 <= L = 20: after the finite-time transient the estimate is f' half a sample
    back, exactly (the O(tau) accuracy of a sampled first-order differentiator)."""
    est = _run_diff(lambda t: 1.5 * t * t - t, 400)
    t = np.arange(400) * T
    np.testing.assert_allclose(est[100:], (3 * (t - T / 2) - 1)[100:], atol=1e-9)


def test_implicit_differentiator_limits_the_speed_change_per_sample():
    """Beyond its bound (an encoder glitch of 50 counts), z1 moves at most lam0 L tau per
    sample, where a difference quotient would jump by 50 counts / tau."""
    res = 2 * math.pi / 10000
    signal = lambda t: 50 * res if abs(t - 1.0) < 1e-9 else 0.0  # noqa: E731
    est = _run_diff(signal, 200)
    lam0, gain = dk.LAMBDAS[1][0], digital.DEFAULT_DIFF_GAIN
    assert np.abs(np.diff(est)).max() <= lam0 * gain * T + 1e-12
    assert np.abs(est).max() < 0.5 * 50 * res / T


def test_second_order_differentiator_accuracy_is_order_tau_squared():
    """Livne-Levant discretisation of n = 2: speed error O(L tau^2) on a smooth signal."""
    errs = []
    for period in (1e-2, 1e-3):
        n = int(8 / period)
        est = _run_diff(
            lambda t: 0.4 * math.sin(0.5 * math.pi * t),
            n,
            period,
            gain=10.0,
            order=2,
            implicit=False,
        )
        t = np.arange(n) * period
        errs.append(np.abs(est - 0.2 * math.pi * np.cos(0.5 * math.pi * t))[n // 2 :].max())
    assert errs[1] < errs[0] / 50  # (10x smaller step) -> ~100x smaller error


def test_continuous_differentiator_converges_in_finite_time():
    """The equations themselves (levant_rates, fine Euler steps): exact after a while."""
    lam = np.array(dk.LAMBDAS[1])
    z, rate = np.array([1.0, -2.0, 0.0]), np.empty(3)
    h, L = 1e-5, 5.0
    for i in range(int(3.0 / h)):
        t = i * h
        dk.levant_rates(z, math.sin(t), L, lam, rate)  # |f''| <= 1 <= L
        z[:2] += h * rate[:2]
    assert abs(z[1] - math.cos(3.0)) < 2e-3


def test_differentiator_under_quantisation_is_as_good_as_the_quantiser_allows():
    res = 2 * math.pi / 10000
    n = 2000
    t = np.arange(n) * T
    est = _run_diff(lambda tt: math.floor(0.4 * math.sin(0.5 * math.pi * tt) / res + 0.5) * res, n)
    err = est - 0.2 * math.pi * np.cos(0.5 * math.pi * t)
    assert np.abs(err[200:]).max() < 2 * res / T  # two counts per sample at most
    assert np.std(err[200:]) < 0.6 * res / T


def test_differentiator_validates_its_order():
    with pytest.raises(ValueError, match="order"):
        digital.Differentiator(T, order=3)


def test_second_order_differentiator_destabilises_the_sampled_loop():
    """The finding behind the default (``kernels/differentiator.py``): a ZOH makes q''' jump,
    the order-2 acceleration estimate lags, and the 100 Hz loop with (10)+(21) fails;
    the first-order implicit one keeps the continuous engine's accuracy."""
    sc = sl.scenarios.get("exp-1", t_final=8.0)
    good = simulate_sampled(sc)
    bad = simulate_sampled(sc, diff_order=2, diff_implicit=False, diff_gain=30.0)
    rms = lambda r: r.e1_rms(5.0)  # noqa: E731
    assert rms(good) < 0.01
    assert rms(bad) > 20 * rms(good)


def test_speed_sources():
    sc = sl.scenarios.get("exp-1", t_final=2.0)
    lev = simulate_sampled(sc)
    exact = simulate_sampled(sc, velocity="exact")
    diff = simulate_sampled(sc, velocity="difference")
    np.testing.assert_array_equal(exact.extra["qdot_hat"], exact.qdot)
    q = diff.q_meas
    np.testing.assert_allclose(diff.extra["qdot_hat"][1:], np.diff(q) / T, atol=1e-12)
    assert np.std(lev.extra["qdot_hat"][50:] - lev.qdot[50:]) < 0.05
    with pytest.raises(ValueError, match="velocity"):
        simulate_sampled(sc, velocity="magic")


def test_packed_scenario_is_what_the_step_sees():
    """The step uses model.pack: a law change reaches the digital controller."""
    a = digital.DiscreteController(sl.scenarios.get("exp-1", law="proposed"))
    b = digital.DiscreteController(sl.scenarios.get("exp-1", law="gradient"))
    assert a._model.ints[sl.model.I_LAW] != b._model.ints[sl.model.I_LAW]
    for ctl in (a, b):
        for k in range(50):
            ctl.step(k * T, 0.01 * k * T, 0.01)
    assert not np.allclose(a.theta_hat, b.theta_hat)
