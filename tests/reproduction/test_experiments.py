"""Section VI as sampled-data simulations: the Result, the paper's claims, the figures."""

from __future__ import annotations

import functools

import numpy as np
import pytest

import servolab as sl
from servolab.errors import SimulationDiverged
from servolab.reproduction import experiments as ex


@functools.cache
def _runs(name: str) -> dict:
    return ex.run_experiment(name)


def test_result_of_a_sampled_run():
    sc = sl.scenarios.get("exp-1", t_final=3.0)
    res = ex.simulate_sampled(sc)
    assert res.engine == "sampled"
    n = res.t.size
    assert n == 301
    np.testing.assert_allclose(np.diff(res.t), 0.01)
    p = sc.n_params
    for name in ("q", "qdot", "q_ref", "q_meas", "u", "s", "x2f"):
        assert getattr(res, name).shape == (n,), name
    for name in ("theta_hat", "psi", "psi_f", "Q1"):
        assert getattr(res, name).shape == (n, p), name
    assert res.P1.shape == (n, p, p)
    np.testing.assert_array_equal(res.theta_hat[0], sc.theta0)
    np.testing.assert_array_equal(res.P1[0], 0.0)  # the paper's P1(0) = 0
    np.testing.assert_allclose(res.P1, np.transpose(res.P1, (0, 2, 1)), atol=1e-12)
    assert res.pe_margin[-1] >= -1e-9
    assert np.abs(res.u).max() <= sc.u_limit
    # the encoder: readings on the count grid, within half a count of the truth
    counts = res.q_meas / sc.encoder_resolution
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    assert np.abs(res.q_meas - res.q).max() <= sc.encoder_resolution / 2 + 1e-12
    assert {"qdot_hat", "u_applied", "period"} <= set(res.extra)
    summary = res.summary()
    assert summary["engine"] == "sampled" and summary["samples"] == n


def test_voltage_limit_is_applied_to_the_plant():
    sc = sl.scenarios.get("exp-1", u_limit=0.5, t_final=2.0)
    res = ex.simulate_sampled(sc)
    assert np.abs(res.extra["u_applied"]).max() == pytest.approx(0.5)
    assert np.abs(res.u).max() == pytest.approx(0.5)


@pytest.mark.parametrize("name", ["exp-1", "exp-2", "exp-3"])
def test_paper_claims_in_the_sampled_loop(name):
    """Section VI: PID has the largest error; (21) beats the sigma-modification (27)."""
    runs = _runs(name)
    rms = {label: ex.rms_last(r) for label, r in runs.items()}
    assert rms["proposed (21)"] < rms["sigma-mod (27)"] < rms["PID"], rms
    assert rms["proposed (21)"] < 0.5 * rms["sigma-mod (27)"], rms
    for r in runs.values():
        assert r.t[-1] == pytest.approx(r.scenario.t_final)


@pytest.mark.parametrize("name", ["exp-1", "exp-2", "exp-3"])
def test_what_the_estimates_learn(name):
    """Lemma 1: H1 = P1 Theta_hat - Q1 carries the estimation error. (21) drives it to a
    fraction of its value at Theta_hat(0); (27) (leaking to Theta_hat(0)) leaves most of it.
    The section VI regressor is not PE (Lemma 2: lambda_min(P1) ~ 0; its columns -x2,
    tanh(b1 x2) - tanh(b2 x2), tanh(b3 x2) are nearly collinear on these slow sines), so
    Theta_hat cannot converge to Theta in every direction; that is a property of the
    experiment, reported in docs/lab.md."""
    runs = _runs(name)
    ratio = {}
    for label in ("sigma-mod (27)", "proposed (21)"):
        r = runs[label]
        at_start = r.P1[-1] @ np.asarray(r.scenario.theta0) - r.Q1[-1]
        ratio[label] = np.linalg.norm(r.H1[-1]) / np.linalg.norm(at_start)
        assert r.pe_margin[-1] < 1e-5 * np.linalg.eigvalsh(r.P1[-1])[-1]
    assert ratio["proposed (21)"] < 0.2 < 0.8 < ratio["sigma-mod (27)"], ratio
    sig = runs["sigma-mod (27)"]
    assert np.abs(sig.theta_hat[-1] - np.asarray(sig.scenario.theta0)).max() < 0.5


def test_plant_substeps_are_converged():
    """10 RK4 sub-steps a sample (1 ms) against 40: the same errors to 2 %."""
    sc = sl.scenarios.get("exp-3", t_final=8.0)
    a, b = ex.simulate_sampled(sc, substeps=10), ex.simulate_sampled(sc, substeps=40)
    assert ex.rms_last(a) == pytest.approx(ex.rms_last(b), rel=0.02)
    np.testing.assert_allclose(a.theta_hat[-1], b.theta_hat[-1], rtol=0.02, atol=0.02)


def test_divergence_is_reported():
    sc = sl.scenarios.get("exp-1", k1=5000.0, u_limit=float("inf"), t_final=2.0)
    with pytest.raises(SimulationDiverged, match="sampled"):
        ex.simulate_sampled(sc)


def test_bad_arguments():
    sc = sl.scenarios.get("exp-1")
    with pytest.raises(TypeError):
        ex.simulate_sampled("exp-1")
    with pytest.raises(ValueError, match="substeps"):
        ex.simulate_sampled(sc, substeps=0)
