"""The smoke set of the lowest-versions venv (``.ci/run``: every runtime dependency at the
lower bound pyproject.toml declares, ``.ci/lower_bounds.py``): one run of each engine, the
blocks loop through python-control, one derivations section and the emulator loop for
about a second. Run as ``python -m pytest -o addopts= .ci/smoke_lowest.py`` (no plugins
of the full suite needed)."""

from __future__ import annotations

import importlib.metadata as md
import re
import tomllib
from pathlib import Path

import numpy as np

import servolab as sl

ROOT = Path(__file__).resolve().parents[1]


def _release(version: str) -> tuple[int, ...]:
    """``version``'s release numbers without trailing zeros: 2.0 and 2.0.0 are one."""
    parts = [int(p) for p in re.match(r"[\d.]+", version).group(0).strip(".").split(".")]
    while parts and parts[-1] == 0:
        parts.pop()
    return tuple(parts)


def test_the_venv_has_the_declared_lower_bounds():
    """What this file tests is the lower bounds: each installed version is the bound."""
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    for dep in deps:
        name = re.match(r"\s*([A-Za-z0-9_.\-]+)", dep).group(1)
        lower = re.search(r">=\s*([\w.]+)", dep).group(1)
        have = md.version(name)
        assert _release(have) == _release(lower), (name, have, lower)


def test_each_engine_runs():
    sc = sl.scenarios.get("sim-a", t_final=0.3)
    fast = sl.simulate(sc)
    blocks = sl.simulate(sc, "blocks")
    sampled = sl.simulate(sl.scenarios.get("exp-1", t_final=0.3), "sampled")
    for res in (fast, blocks, sampled):
        assert np.all(np.isfinite(res.theta_hat)) and np.ptp(res.u) > 0.0
    # the blocks (RK45) and the fast engine (RK4) integrate the same loop
    assert np.max(np.abs(fast.theta_hat[-1] - blocks.theta_hat[-1])) < 1e-3


def test_the_blocks_loop_through_python_control():
    import control as ct

    sc = sl.scenarios.get("sim-a", t_final=0.05)
    loop = sl.blocks.closed_loop(sc)
    t = np.linspace(0.0, sc.t_final, 11)
    resp = ct.input_output_response(loop, t, 0.0, sl.blocks.initial_state(sc))
    assert resp.outputs.shape[1] == t.size and np.all(np.isfinite(resp.outputs))


def test_one_derivations_section():
    # this set runs against the installed copy, where derivations/ is servolab_derivations
    from servolab_derivations import report

    rows = report.run_all(only=["Lemma 1 (18)"], workers=1)
    assert rows and all(r.status != "error" for r in rows), rows


def test_the_emulator_loop_for_a_second():
    from servolab import hardware

    with hardware.setup(connected=False) as rig:
        stats = hardware.run("exp-1", "proposed", rig, duration=1.0)
    assert stats.samples >= 50  # 100 Hz for a second, on a loaded machine too
