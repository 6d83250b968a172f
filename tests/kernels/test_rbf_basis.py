"""The "neural network" of the title: Gaussian RBF nodes as phi_1 (eq. 7)."""

from __future__ import annotations

import itertools

import numpy as np

import servolab as sl

CENTERS = tuple(itertools.product((-0.1, 0.0, 0.1), (-0.7, 0.0, 0.7)))


def _scenario(law: str):
    n = len(CENTERS)
    return sl.scenarios.get(
        "sim-a",
        law=law,
        basis="rbf",
        rbf_centers=CENTERS,
        rbf_widths=(0.1, 0.7),
        gamma=(5.0,) * n + (5.0, 5.0, 10.0, 5.0),
        theta0=(0.0,) * (n + 3) + (5.0,),
    )


def test_rbf_network_learns_theta_and_tracks():
    """With 9 nodes for K2 x2 + Tl the proposed law still learns theta = K1/J."""
    res = sl.simulate(_scenario("proposed"))
    assert res.param_names[:2] == ["w1", "w2"] and res.param_names[-1] == "theta"
    assert np.all(np.isnan(res.theta_true[0, :9]))  # NN weights have no true value
    assert abs(res.theta_hat[-1, -1] - 10.0) < 0.1
    assert np.max(np.abs(res.e1[res.t > 0.5])) < 1e-3
    gradient = sl.simulate(_scenario("gradient"))
    assert res.e1_rms() < 0.1 * gradient.e1_rms()
