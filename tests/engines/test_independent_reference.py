"""Both engines against an independent reference that shares no code with them.

``tests/support/reference_sim.py`` integrates sim-a and sim-b from the paper's equations with
DOP853, restarted at every velocity reversal, every kink of sat(s/w), every noise hold and
the jump (it imports nothing from servolab). The engines call the same kernels, so a wrong
kernel would be wrong in both; the reference would see it.

Horizons: sim-a over the paper's 15 s for the fast engine and 2 s for the blocks engine
(about 5 s a law; 15 s takes ~20 s a law); sim-b over 3.5 s (the jump at 3 s and half a
second after it) for the fast engine, 0.6 s for the gradient law (where theta_hat slides on
its projection bound from ~0.3 s on). The blocks engine is not checked on sim-b here: its
RK45 restarts every millisecond at the noise holds and takes over a minute a second
(tests/engines/test_engines_agree.py compares it with the fast engine there).

The reference is computed once per session at rtol = atol = 1e-11; its convergence is shown
against a run at 1e-10 (ten times looser), which moves nothing at the digits tested.
"""

from __future__ import annotations

import ast
import functools
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from tests.support import reference_sim as rs

import servolab as sl

TOL = 1e-11
LOOSE = 1e-10
#: sample times [s]; 2.0 is where the blocks engine's horizon ends
T_A = (0.25, 1.0, 2.0, 3.0, 7.5, 15.0)
T_B = (0.5, 2.0, 3.0, 3.25, 3.5)
T_B_GRADIENT = (0.2, 0.4, 0.6)
BLOCKS_HORIZON = 2.0


def _case(name: str, law: str, t_final: float) -> rs.Case:
    return replace(rs.SIM_A if name == "sim-a" else rs.SIM_B, law=law, t_final=t_final)


def _horizon(name: str, law: str) -> tuple[float, tuple[float, ...]]:
    if name == "sim-a":
        return 15.0, T_A
    return (0.6, T_B_GRADIENT) if law == "gradient" else (3.5, T_B)


@functools.cache
def reference(name: str, law: str, tol: float = TOL) -> rs.RefResult:
    """The reference run of preset ``name`` (cached for the session)."""
    t_final, times = _horizon(name, law)
    return rs.simulate(_case(name, law, t_final), np.array(times), rtol=tol, atol=tol)


@functools.cache
def engine_run(name: str, law: str, engine: str = "fast", **overrides) -> sl.Result:
    t_final, _ = _horizon(name, law)
    if engine == "blocks":
        t_final = BLOCKS_HORIZON
    sc = sl.scenarios.get(name, law=law, t_final=t_final, **overrides)
    return sl.simulate(sc, engine=engine)


def differences(res, ref: rs.RefResult, times) -> dict[str, float]:
    """Largest differences at ``times``: absolute for q, qdot, theta_hat; relative to
    1 + |u| for u; relative to the largest entry for P1 and Q1."""
    idx = [res.at(t) for t in times]
    sel = [list(ref.t).index(t) for t in times]
    r = {k: getattr(ref, k)[sel] for k in ("q", "qdot", "theta_hat", "P1", "Q1", "u")}
    P1_scale = np.abs(r["P1"]).max(axis=(1, 2))
    Q1_scale = np.abs(r["Q1"]).max(axis=1)
    return {
        "q": float(np.max(np.abs(res.q[idx] - r["q"]))),
        "qdot": float(np.max(np.abs(res.qdot[idx] - r["qdot"]))),
        "theta_hat": float(np.max(np.abs(res.theta_hat[idx] - r["theta_hat"]))),
        "u": float(np.max(np.abs(res.u[idx] - r["u"]) / (1 + np.abs(r["u"])))),
        "P1": float(np.max(np.abs(res.P1[idx] - r["P1"]).max(axis=(1, 2)) / P1_scale)),
        "Q1": float(np.max(np.abs(res.Q1[idx] - r["Q1"]).max(axis=1) / Q1_scale)),
    }


def assert_within(diff: dict[str, float], tol: dict[str, float]) -> None:
    bad = {k: (diff[k], tol[k]) for k in tol if not diff[k] <= tol[k]}
    assert not bad, f"(difference, tolerance) beyond tolerance: {bad}; all: {diff}"


# measured (rtol 1e-11 reference, default scenario settings): sim-a fast theta_hat <= 1.8e-5,
# q <= 4e-9, qdot <= 1e-6 (at 0.25 s, gradient), u <= 3e-5 relative, P1, Q1 <= 1e-5 relative
FAST_A = {"theta_hat": 5e-5, "q": 2e-8, "qdot": 5e-6, "u": 1e-4, "P1": 5e-5, "Q1": 5e-5}
# sim-a blocks over 2 s: theta_hat <= 7e-7, q <= 5e-10, qdot <= 2e-8, u <= 6e-7, P1/Q1 <= 1.2e-7
BLOCKS_A = {"theta_hat": 5e-6, "q": 5e-9, "qdot": 2e-7, "u": 5e-6, "P1": 1e-6, "Q1": 1e-6}
# sim-b fast at the default step: theta_hat <= 5e-5, u <= 1.7e-4 relative (theta_hat on its
# bound, u ~ 500 V), P1/Q1 <= 1e-4 relative; the fast engine's own step error (the noise
# jumps u by ~5 V every millisecond): at half the step they fall ten-fold (next test)
FAST_B = {"theta_hat": 1e-4, "q": 5e-8, "qdot": 1e-4, "u": 5e-4, "P1": 3e-4, "Q1": 3e-4}
FAST_B_HALF = {"theta_hat": 1e-5, "q": 1e-8, "qdot": 1e-5, "u": 1e-4, "P1": 3e-5, "Q1": 3e-5}


def test_reference_imports_nothing_of_servolab():
    tree = ast.parse(Path(rs.__file__).read_text(encoding="utf-8"))
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert names and not [m for m in names if m.split(".")[0] == "servolab"], names


@pytest.mark.slow
@pytest.mark.parametrize("law", rs.LAWS)
def test_fast_engine_matches_reference_on_sim_a(law):
    ref, res = reference("sim-a", law), engine_run("sim-a", law)
    assert_within(differences(res, ref, T_A), FAST_A)
    # the reference restarts at every reversal the engine's samples show (31 in sim-a)
    assert ref.reversals == np.count_nonzero(np.diff(np.sign(res.qdot[1:])))


@pytest.mark.slow
@pytest.mark.parametrize("law", rs.LAWS)
def test_blocks_engine_matches_reference_on_sim_a(law):
    times = [t for t in T_A if t <= BLOCKS_HORIZON]
    res = engine_run("sim-a", law, "blocks")
    assert_within(differences(res, reference("sim-a", law), times), BLOCKS_A)


@pytest.mark.slow
@pytest.mark.parametrize("law", rs.LAWS)
def test_fast_engine_matches_reference_on_sim_b(law):
    ref = reference("sim-b", law)
    _, times = _horizon("sim-b", law)
    sc = sl.scenarios.get("sim-b")
    coarse = differences(engine_run("sim-b", law), ref, times)
    fine = differences(engine_run("sim-b", law, rk4_step=sc.rk4_step / 2), ref, times)
    assert_within(coarse, FAST_B)
    assert_within(fine, FAST_B_HALF)
    # the remaining difference is the engine's step error: it falls with the step
    assert fine["P1"] < 0.25 * coarse["P1"] and fine["Q1"] < 0.25 * coarse["Q1"]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "law"),
    [("sim-a", "proposed"), ("sim-a", "finite-time"), ("sim-b", "proposed"), ("sim-b", "gradient")],
)
def test_reference_is_converged(name, law):
    """Ten times looser tolerances move the reference by < 1e-9 (tested digits: >= 5e-6)."""
    tight, loose = reference(name, law), reference(name, law, LOOSE)
    scale = {
        "q": 1.0,
        "qdot": 1.0,
        "theta_hat": 1.0,
        "u": 1 + np.abs(tight.u)[:, None],
        "P1": np.abs(tight.P1).max(),
        "Q1": np.abs(tight.Q1).max(),
    }
    for key, sc in scale.items():
        a, b = getattr(tight, key), getattr(loose, key)
        change = np.max(np.abs(a - b).reshape(a.shape[0], -1) / np.reshape(sc, (-1, 1)))
        assert change < 1e-9, (key, change)
    assert tight.reversals == loose.reversals and tight.segments == loose.segments


def test_reference_sees_a_wrong_friction_and_a_wrong_noise_sequence():
    """The comparison could fail: a reference without Coulomb friction, or with sim-b's
    noise from another seed, is far outside the tolerances (0.5 s runs)."""
    times = np.array([0.25, 0.5])
    res_a = engine_run("sim-a", "proposed")
    no_coulomb = replace(_case("sim-a", "proposed", 0.5), plant=replace(rs.SIM_A.plant, Tc=0.0))
    wrong = rs.simulate(no_coulomb, times, rtol=1e-9, atol=1e-9)
    right = rs.simulate(_case("sim-a", "proposed", 0.5), times, rtol=1e-9, atol=1e-9)
    assert differences(res_a, right, times)["theta_hat"] < FAST_A["theta_hat"]
    assert differences(res_a, wrong, times)["theta_hat"] > 10 * FAST_A["theta_hat"]
    res_b = sl.simulate(sl.scenarios.get("sim-b", t_final=0.5))
    other_seed = rs.simulate(
        replace(_case("sim-b", "proposed", 0.5), seed=1), times, rtol=1e-9, atol=1e-9
    )
    assert differences(res_b, other_seed, times)["theta_hat"] > 10 * FAST_B["theta_hat"]


def test_reference_refuses_a_sticking_table():
    """A reversal where the table would stick (Filippov sliding on x2 = 0) is reported, not
    integrated through: with Tc = 1 N m the controller's torque at the first reversal
    (about 0.06 s) is below the Coulomb level; with Tc = 50 N m it cannot start at all."""
    for tc, where in ((1.0, "would stick at t = 0.0"), (50.0, "sticks at t = 0")):
        stuck = replace(rs.SIM_A, t_final=0.5, plant=replace(rs.SIM_A.plant, Tc=tc))
        with pytest.raises(rs.Sticking, match=where):
            rs.simulate(stuck, np.array([0.5]), rtol=1e-8, atol=1e-8)
