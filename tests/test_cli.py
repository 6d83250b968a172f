"""The command line: simulate (json/csv), reproduce, and clear errors on bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd

from servolab import cli
from servolab.reproduce import reproduce


def test_simulate_json_has_the_documented_keys(tmp_path):
    out = tmp_path / "run.json"
    assert (
        cli.main(["simulate", "sim-a", "--law", "gradient", "--t-final", "2", "--json", str(out)])
        == 0
    )
    data = json.loads(out.read_text())
    for key in (
        "scenario",
        "law",
        "engine",
        "param_names",
        "theta_hat_final",
        "theta_true_final",
        "t_final",
        "e1_rms",
        "samples",
    ):
        assert key in data
    assert data["law"] == "gradient" and data["t_final"] == 2.0 and data["samples"] == 2001
    assert data["theta_true_final"][-1] == 10.0
    assert abs(data["theta_hat_final"][-1] - 10.0) > 1.0  # the gradient law is inaccurate


def test_simulate_csv_and_set(tmp_path):
    out = tmp_path / "run.csv"
    assert (
        cli.main(
            [
                "simulate",
                "sim-b",
                "--seed",
                "4",
                "--t-final",
                "1",
                "--set",
                "kappa=5",
                "--csv",
                str(out),
            ]
        )
        == 0
    )
    table = pd.read_csv(out, index_col="t")
    assert len(table) == 1001 and "theta_hat[theta]" in table and "e1" in table
    assert np.all(np.isfinite(table.to_numpy()))


def test_bad_input_exits_2_with_a_message():
    for args, words in (
        (["simulate", "sim-q"], "sim-a"),
        (["simulate", "sim-a", "--law", "lms"], "proposed"),
        (["simulate", "sim-a", "--set", "k1=-2"], "k1=-2"),
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "servolab.cli", *args], capture_output=True, text=True
        )
        assert proc.returncode == 2, proc.stderr
        assert words in proc.stderr


def test_reproduce_writes_every_section_v_panel_and_a_summary(tmp_path):
    summary = reproduce(tmp_path, progress=False, experiments=False)
    names = {p.name for p in tmp_path.glob("*.png")}
    assert names == {f"fig{i}{c}.png" for i in (1, 2) for c in "abc"}
    data = json.loads((tmp_path / "summary.json").read_text())
    assert data == json.loads(json.dumps(summary))
    laws = [(r["figure"], r["scenario"], r["law"]) for r in data["runs"]]
    assert laws == [
        ("fig1", "sim-a", "proposed"),
        ("fig1", "sim-a", "finite-time"),
        ("fig1", "sim-a", "gradient"),
        ("fig2", "sim-b", "proposed"),
        ("fig2", "sim-b", "sigma"),
    ]
    proposed = data["runs"][0]
    assert abs(proposed["theta_hat_final"][-1] - 10.0) < 0.01
