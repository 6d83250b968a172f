"""A safe first run (issue 13): the host on an EMPTY numba cache, in a subprocess, against
the emulator (started near the 32-bit wrap of seq), while a CPU-bound helper loads the
machine. The run must not trip the watchdog and must answer fresh samples only."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import numpy as np
import pandas as pd

from servolab.hardware import protocol as pr
from servolab.hardware.run_log import read_log

SEQ_START = pr.SEQ_MOD - 150  # the wrap comes 1.5 s into the armed run


def test_first_run_on_an_empty_cache_under_load_does_not_trip(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env |= {"PYTHONUNBUFFERED": "1", "XDG_CACHE_HOME": str(tmp_path / "cache")}
    hw = [sys.executable, "-m", "servolab.hardware"]
    emu = subprocess.Popen(
        [*hw, "emulate", "--listen", "127.0.0.1:0", "--seq-start", str(SEQ_START)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    load = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        m = re.search(r"device URL (socket://\S+)", emu.stdout.readline())
        assert m, emu.poll()
        log, summary = tmp_path / "first.csv", tmp_path / "first.json"
        runner = subprocess.run(
            [*hw, "run", "exp-1", "--law", "pid", "--device", m.group(1), "--duration", "4"]
            + ["--log", str(log), "--json", str(summary), "--quiet"],
            capture_output=True,
            text=True,
            env=env,
            timeout=240,
        )
    finally:
        load.kill()
        emu.terminate()
        emu.communicate(timeout=10)
    assert os.listdir(tmp_path / "cache"), "the run did not use the empty cache"
    assert runner.returncode == 0, (runner.stdout, runner.stderr)  # 4: watchdog tripped
    stats = json.loads(summary.read_text())
    frame = read_log(log)
    assert stats["samples"] == len(frame) == 401 and stats["error"] is None
    # the log starts at the first armed sample (no command applied yet: a flag, not a seq)
    assert frame.index[0] == 0.0 and frame["flags"].iloc[0] & pr.FLAG_ARMED
    assert pd.isna(frame["cmd_seq"].iloc[0]) and not frame["flags"].iloc[0] & pr.FLAG_COMMAND
    # fresh samples answered: a loop started from a backlog (the old failure: up to 5 000
    # waiting samples) is late at every sample; a CPU hog costs a few late commands
    assert stats["late_commands"] <= 0.1 * stats["samples"], stats
    # seq went through the wrap, unwrapped, as integers; every on-time row names its
    # predecessor; the late count is the log's
    seq = frame["seq"].to_numpy()
    assert frame["seq"].dtype == np.int64 and seq[0] < pr.SEQ_MOD < seq[-1]
    on_time = frame["late"].to_numpy()[1:] == 0
    np.testing.assert_array_equal(frame["cmd_seq"].to_numpy()[1:][on_time], seq[:-1][on_time])
    assert stats["late_commands"] == int(frame["late"].sum())
    assert int(frame["answered"].sum()) + stats["unanswered_samples"] == len(frame)
