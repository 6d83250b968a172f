"""The command line: simulate (json/csv), reproduce, and clear errors on bad input."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import servolab as sl
from servolab import cli
from servolab.data.scenario import LAW_CHOICES, LAWS, law_overrides
from servolab.errors import ScenarioError


def test_simulate_json_has_the_documented_keys(tmp_path, capsys):
    out = tmp_path / "run.json"
    args = ["simulate", "sim-a", "--law", "gradient", "--t-final", "2", "--json", str(out)]
    assert cli.main(args) == 0
    data = json.loads(out.read_text())
    assert json.loads(capsys.readouterr().out) == data  # --json F also prints the summary
    for key in (
        "scenario",
        "law",
        "engine",
        "param_names",
        "theta_hat_final",
        "theta_true_final",
        "t_final",
        "e1_rms_after_1s",
        "samples",
    ):
        assert key in data
    assert data["law"] == "gradient" and data["t_final"] == 2.0 and data["samples"] == 2001
    assert data["theta_true_final"] == [2.0, 1.0, 0.0, 0.7, 0.8, 10.0]  # no float noise
    assert abs(data["theta_hat_final"][-1] - 10.0) > 1.0  # the gradient law is inaccurate


def test_simulate_summary_stands_alone(tmp_path, capsys):
    """Versions, every scenario field, the overrides, compile time apart from run time."""
    args = ["simulate", "sim-b", "--law", "proposed", "--seed", "4", "--t-final", "1.5"]
    assert cli.main([*args, "--set", "projection=false", "--set", "kappa=5"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["versions"]["servolab"] == sl.__version__
    assert {"numpy", "numba", "control", "scipy"} <= set(data["versions"])
    fields = {f.name for f in dataclasses.fields(sl.Scenario)}
    assert set(data["settings"]) == fields
    assert data["settings"]["jump_time"] == 3.0 and data["settings"]["u_limit"] is None
    assert "infinite" in data["null_means"]
    assert data["overrides"] == {
        "base": "sim-b",
        "fields": {"seed": 4, "t_final": 1.5, "projection": False, "kappa": 5.0},
    }
    # the same run from the settings alone
    settings = {k: v for k, v in data["settings"].items()}
    for k in ("u_limit", "jump_time"):  # null: infinite (JSON has no infinity)
        settings[k] = math.inf if settings[k] is None else float(settings[k])
    settings["jump"] = tuple(tuple(p) for p in settings["jump"])
    again = sl.simulate(sl.Scenario(**settings))
    assert again.theta_hat[-1].round(4).tolist() == [round(v, 4) for v in data["theta_hat_final"]]
    secs = data["seconds"]
    assert secs["run"] > 0 and secs["compile"] >= 0
    for key in ("e1_rms_after_1s", "e1_max_abs_after_1s", "u_max_abs", "u_max_abs_after_1s"):
        value = data[key]
        assert value == float(f"{value:.4g}"), key  # rounded to 4 significant digits


def test_pid_summary_has_no_adaptive_fields(capsys):
    assert cli.main(["simulate", "sim-a", "--law", "pid", "--t-final", "1"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["controller"] == "pid" and data["law"] is None
    for key in ("theta_hat_final", "param_names", "lambda_min_P1_final", "theta_true_final"):
        assert key not in data


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"servolab {sl.__version__}"


def test_every_option_has_help():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name in ("reproduce", "simulate"):
        for action in sub.choices[name]._actions:
            assert action.help, (name, action.dest)
    law = next(a for a in sub.choices["simulate"]._actions if a.dest == "law")
    for choice in LAW_CHOICES:
        assert choice in law.help


def test_one_list_of_laws_for_every_command():
    assert LAW_CHOICES == (*LAWS, "pid")
    assert law_overrides("pid") == {"controller": "pid"}
    assert law_overrides("drem") == {"law": "drem"}
    with pytest.raises(ScenarioError, match="'lms'.*composite.*pid"):
        law_overrides("lms")


def _bad_inputs(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("")
    sim = ["simulate", "sim-a"]
    return [
        (["simulate", "sim-q"], "'sim-q'"),
        ([*sim, "--law", "lms"], "'lms'"),
        ([*sim, "--controller", "lqr"], "'lqr'"),
        ([*sim, "--engine", "turbo"], "'turbo'"),
        ([*sim, "--set", "gamma=5"], "gamma=5 is a scalar"),
        ([*sim, "--set", "theta0=5"], "theta0=5 is a scalar"),
        ([*sim, "--set", "beta=100"], "beta=100 is a scalar"),
        ([*sim, "--set", "jump=1"], "jump=1 is a scalar"),
        ([*sim, "--set", "rbf_centers=1"], "rbf_centers=1 is a scalar"),
        ([*sim, "--set", "projection=2"], "projection=2"),
        ([*sim, "--set", "projection=yes"], "projection='yes'"),
        ([*sim, "--set", "=5"], "'=5'"),
        ([*sim, "--set", "kappa"], "'kappa'"),
        ([*sim, "--set", "k1=-2"], "k1=-2"),
        ([*sim, "--set", "gammma=3"], "'gammma'"),
        ([*sim, "--set", "law=lms"], "'lms'"),
        ([*sim, "--set", "theta0=(0,0,0,0,0,0)"], "theta0[-1]=0"),
        ([*sim, "--set", "theta0=(1,2)"], "theta0=(1.0, 2.0) has 2 entries"),
        ([*sim, "--set", "seed=1.5"], "seed=1.5"),
        ([*sim, "--set", "jump={'mass': 2}"], "'mass'"),
        ([*sim, "--set", "q0=abc"], "q0='abc'"),
        ([*sim, "--set", "gamma=(1,2,3)"], "gamma"),
        ([*sim, "--set", "sigma_target=one"], "'one'"),
        ([*sim, "--set", "delay_samples=-1"], "delay_samples=-1"),
        ([*sim, "--set", "u_limit=-3"], "u_limit=-3"),
        ([*sim, "--set", "kappa=1", "--set", "kappa=2"], "'kappa'"),
        (["simulate", "sim-b", "--seed", "-1"], "seed=-1"),
        ([*sim, "--seed", "x"], "'x'"),
        ([*sim, "--t-final", "-1"], "t_final=-1"),
        ([*sim, "--t-final", "nan"], "t_final=nan"),
        ([*sim, "--t-final", "1e9"], "t_final=1e+09"),
        ([*sim, "--json", "/nonexistent/dir/out.json"], "/nonexistent/dir/out.json"),
        ([*sim, "--csv", "."], "'.'"),
        ([*sim, "--csv", str(afile / "run.csv")], "afile"),
        (["reproduce", "--out", "/proc/figs"], "/proc/figs"),
        (["reproduce", "--out", str(afile / "figs")], "afile"),
        (["reproduce", "--out", str(afile)], "afile"),
        (["reproduce", "--engine", "turbo"], "'turbo'"),
        (["reproduce", "--nonsense"], "--nonsense (see servolab reproduce --help)"),
        ([*sim, "--nonsense"], "--nonsense (see servolab simulate --help)"),
        (["--nonsense", "simulate", "sim-a"], "--nonsense (see servolab --help)"),
        (["frobnicate"], "'frobnicate'"),
        (
            ["emulate", "--listen", "127.0.0.1:99999"],
            "port 99999 is out of range; it must be 0..65535",
        ),
        (["emulate", "--listen", "5555"], "expected HOST:PORT"),
        # options that disagree: both named, no precedence (issue 43)
        ([*sim, "--law", "pid", "--controller", "adaptive"], "--law pid and --controller adaptive"),
        ([*sim, "--law", "gradient", "--controller", "pid"], "--law gradient and --controller pid"),
        ([*sim, "--set", "law=emod", "--law", "sigma"], "--set law=emod and --law sigma"),
        ([*sim, "--set", "controller=pid", "--law", "drem"], "--law drem and --set controller=pid"),
        ([*sim, "--set", "seed=3", "--seed", "4"], "--set seed=3 and --seed 4"),
        ([*sim, "--set", "t_final=2", "--t-final", "3"], "--set t_final=2 and --t-final 3.0"),
    ]


def test_bad_input_exits_2_with_one_line_naming_it(tmp_path, capsys, monkeypatch):
    """Each bad value: exit 2, one line naming it, and no simulation started."""
    import importlib

    def no_run(*args, **kwargs):
        raise AssertionError("a simulation started before the input was checked")

    for module, name in (
        ("servolab.simulation", "simulate"),
        ("servolab.reproduction.reproduce", "reproduce"),
    ):
        monkeypatch.setattr(importlib.import_module(module), name, no_run)
    cases = _bad_inputs(tmp_path)
    assert len(cases) >= 25
    for args, named in cases:
        try:
            code = cli.main(args)
        except SystemExit as exc:  # argparse's own checks
            code = exc.code
        err = capsys.readouterr().err
        assert code == 2, (args, err)
        assert named in err, (args, err)
        assert err.count("\n") == 1 and "Traceback" not in err, (args, err)


def test_options_that_agree_run_and_say_what_ran(capsys, monkeypatch):
    """Issue 43: --law pid with --controller pid (or --set of the same value) is no conflict,
    and the summary of a PID run says what ran: no law, controller pid."""
    parser = cli.build_parser()
    args = parser.parse_args(["simulate", "sim-a", "--law", "pid", "--controller", "pid"])
    assert cli.simulate_overrides(args) == {"controller": "pid"}
    args = parser.parse_args(["simulate", "sim-a", "--set", "seed=4", "--seed", "4"])
    assert cli.simulate_overrides(args) == {"seed": 4}
    args = parser.parse_args(["simulate", "sim-a", "--law", "sigma", "--controller", "adaptive"])
    assert cli.simulate_overrides(args) == {"law": "sigma", "controller": "adaptive"}


def test_reproduce_quiet_silences_the_compile_notices(tmp_path, monkeypatch, capsys):
    """Issue 43: --quiet sets the variable servolab reads before each compile notice, for
    the command only; without --quiet it is left as it was."""
    import servolab.reproduction.reproduce
    from servolab._jit import NOTICE_VARIABLE

    seen = []
    monkeypatch.setattr(
        servolab.reproduction.reproduce,
        "reproduce",
        lambda *a, **k: seen.append(os.environ.get(NOTICE_VARIABLE)),
    )
    monkeypatch.delenv(NOTICE_VARIABLE, raising=False)
    assert cli.main(["reproduce", "--out", str(tmp_path), "--quiet"]) == 0
    assert cli.main(["reproduce", "--out", str(tmp_path)]) == 0
    assert seen == ["0", None] and NOTICE_VARIABLE not in os.environ
    monkeypatch.setenv(NOTICE_VARIABLE, "1")
    assert cli.main(["reproduce", "--out", str(tmp_path), "--quiet"]) == 0
    assert seen[-1] == "0" and os.environ[NOTICE_VARIABLE] == "1"


#: the console script that pip writes for ``servolab = "servolab.cli:main"``
CONSOLE_SCRIPT = "import sys; from servolab.cli import main; sys.exit(main())"


@pytest.mark.parametrize("command", [["simulate", "sim-a"], ["reproduce", "--out", "{tmp}"]])
def test_ctrl_c_while_servolab_imports_is_a_clean_exit_130(command, tmp_path):
    """Issue 43: SIGINT while numba and the kernels load (the first second of any command)
    gives one line and exit status 130, never a traceback. The interrupt is sent when the
    first module that main imports has loaded (-X importtime prints a line as each import
    ends: the first one after servolab.cli's), with numba still loading."""
    proc = subprocess.Popen(
        [sys.executable, "-X", "importtime", "-c", CONSOLE_SCRIPT]
        + [word.format(tmp=tmp_path) for word in command],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if len(lines) > 1 and lines[-2].rstrip().endswith("| servolab.cli"):
            proc.send_signal(signal.SIGINT)
            break
    err = "".join(lines) + proc.stderr.read()
    out, code = proc.stdout.read(), proc.wait(timeout=60)
    assert not any(ln.rstrip().endswith("| numba") for ln in lines), "numba loaded already"
    assert code == 130, err[-2000:]
    assert "Traceback" not in err and err.splitlines()[-1] == "servolab: interrupted"
    assert out == ""


def test_bad_input_from_a_shell_has_no_traceback():
    for args, words in ((["simulate", "sim-a", "--set", "gamma=5"], "gamma=5 is a scalar"),):
        proc = subprocess.run(
            [sys.executable, "-m", "servolab.cli", *args], capture_output=True, text=True
        )
        assert proc.returncode == 2, proc.stderr
        assert words in proc.stderr and "Traceback" not in proc.stderr
        assert proc.stderr.count("\n") == 1 and proc.stdout == ""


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
    table = pd.read_csv(out, index_col="t [s]")
    assert len(table) == 1001 and "e1 [rad]" in table and "u [V]" in table
    assert "theta_hat[theta] [rad/(V s²)]" in table and "theta_hat[Tl/J] [rad/s²]" in table
    assert np.all(np.isfinite(table.to_numpy()))
    # issue 43: 12 significant digits, none of the time grid's float noise
    # (0.7000000000000001), and every digit of the run: the samples agree to 1e-11
    rows = out.read_text().splitlines()[1:]
    times = [row.split(",", 1)[0] for row in rows]
    assert times[700] == "0.7" and times == [f"{k / 1000:.12g}" for k in range(1001)]
    assert max(len(v.lstrip("-").replace(".", "").split("e")[0].lstrip("0")) for row in rows
               for v in row.split(",")) <= cli.CSV_DIGITS  # fmt: skip
    res = sl.simulate(sl.scenarios.get("sim-b", seed=4, t_final=1.0, kappa=5.0))
    np.testing.assert_allclose(table["u [V]"], res.u, rtol=1e-11, atol=1e-13)


def test_simulate_summary_says_units_and_who_made_it(capsys):
    """Issue 22: units, the command, a timestamp and the commit; finite numbers or null."""
    args = ["simulate", "sim-a", "--t-final", "0.2"]
    assert cli.main(args) == 0
    text = capsys.readouterr().out
    assert '"inf"' not in text and "Infinity" not in text and "NaN" not in text
    data = json.loads(text)
    assert data["units"]["e1_rms_after_1s"] == "rad" and data["units"]["u_max_abs"] == "V"
    run = data["run"]
    assert run["command"] == "servolab simulate sim-a --t-final 0.2"
    assert run["timestamp"].endswith("+00:00") and run["timestamp"][:2] == "20"
    assert run["commit"] is None or len(run["commit"]) == 40
    # issue 43: the code is named without git too (tests/reproduction/test_provenance.py
    # installs a copy)
    from servolab.reproduction import provenance

    assert run["version"] == sl.__version__
    assert (run["source_sha256"], run["source_files"]) == provenance.source_hash()


def test_simulate_runs_the_sampled_engine(capsys, monkeypatch):
    monkeypatch.setenv("SERVOLAB_COMPILE_NOTICE", "0")  # a first use's compile line apart
    assert cli.main(["simulate", "exp-1", "--engine", "sampled", "--t-final", "0.3"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["engine"] == "sampled" and data["samples"] == 31  # 100 Hz
    # sim-a's gains do not suit the sampled loop: one line that says so, exit 2
    assert cli.main(["simulate", "sim-a", "--engine", "sampled", "--t-final", "0.3"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "diverged" in err and "exp-* presets" in err
