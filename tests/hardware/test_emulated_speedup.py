"""``hardware.setup(connected=False, speedup=N)``: the emulated rig in device time,
in-process, with the samples of the real-time emulator."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from tests.support.hardware_timing import CALM_WATCHDOG_MS

from servolab import hardware
from servolab.hardware import protocol as pr

COMPARED = ["seq", "q", "qdot", "q_ref", "e1", "u", "u_applied", "flags", "theta_hat[theta]"]


def _on_time_prefix(log) -> int:
    """Rows before the first late command (or unanswered sample) of a run log."""
    bad = np.flatnonzero((log["late"].to_numpy() != 0) | (log["answered"].to_numpy() == 0))
    return int(bad[0]) if bad.size else len(log)


def test_same_samples_as_the_real_time_emulator(tmp_path):
    """Until a command is late in the real-time run (this machine may deschedule the
    host), both logs agree to the last bit; the virtual run has no late command."""
    with hardware.setup(connected=False, speedup=math.inf) as rig:
        fast = hardware.run("exp-1", "proposed", rig, 2.0, tmp_path / "fast.csv")
    a = hardware.read_log(tmp_path / "fast.csv")
    assert fast.late_commands == 0 and len(a) == 201
    best = None
    for attempt in range(2):  # a second try if the first was late too early
        log = tmp_path / f"real{attempt}.csv"
        # the emulator thread shares this process: calm watchdog and link timeout
        with hardware.setup(connected=False, link_timeout=2.0) as rig:
            hardware.run("exp-1", "proposed", rig, 2.0, log, watchdog_ms=CALM_WATCHDOG_MS)
        b = hardware.read_log(log)
        n = _on_time_prefix(b)
        if best is None or n > best[0]:
            best = (n, b)
        if n == len(b):
            break
    n, b = best
    assert n >= 50, f"the real-time run was late at sample {n}"
    a0, b0 = a.iloc[:n], b.iloc[:n]
    np.testing.assert_array_equal(a0.index.to_numpy(), b0.index.to_numpy())  # device time
    for col in COMPARED:
        if col == "seq":  # where the armed run starts depends on the real-time handshake
            np.testing.assert_array_equal(np.diff(a0[col]), np.diff(b0[col]))
        else:
            np.testing.assert_array_equal(a0[col].to_numpy(), b0[col].to_numpy(), err_msg=col)


def test_fifteen_seconds_in_a_fraction_of_real_time(tmp_path):
    with hardware.setup(connected=False, speedup=math.inf) as rig:
        t0 = time.perf_counter()
        stats = hardware.run("exp-1", "proposed", rig, 15.0)
        wall = time.perf_counter() - t0
    assert stats.samples == 1501 and stats.late_commands == 0 and stats.missed_samples == 0
    assert wall < 15.0 / 3  # about a second here; a loaded machine gets a factor 3


def test_speedup_paces_device_time():
    with hardware.setup(connected=False, speedup=20) as rig:
        rig.arm()
        t0 = time.perf_counter()
        for _ in range(100):  # 1 s of device time
            rig.write(0.0)
            rig.read()
        assert time.perf_counter() - t0 >= 1.0 / 20 - 0.01
        assert rig.device_time == pytest.approx(rig.last.t, abs=0.02)


def test_a_virtual_rig_near_the_wrap(tmp_path):
    start = pr.SEQ_MOD - 100
    with hardware.setup(connected=False, speedup=math.inf, seq_start=start) as rig:
        stats = hardware.run("exp-1", "pid", rig, 3.0, tmp_path / "wrap.csv")
    log = hardware.read_log(tmp_path / "wrap.csv")
    assert stats.late_commands == 0 and len(log) == 301
    assert log["seq"].dtype == np.int64 and log["seq"].iloc[-1] > pr.SEQ_MOD
    # the raw device clock as an integer column (docs/protocol.md section 10)
    assert log["time_us"].dtype == np.int64
    np.testing.assert_array_equal(np.diff(log["time_us"]), 10_000)
    t_us = np.round(log.index.to_numpy() * 1e6)
    np.testing.assert_array_equal(log["time_us"] - log["time_us"].iloc[0], t_us)
    np.testing.assert_array_equal(np.diff(log["seq"]), 1)
    np.testing.assert_array_equal(log["cmd_seq"].iloc[1:], log["seq"].iloc[:-1])


@pytest.mark.parametrize("bad", [0, 0.5, -1, math.nan, "fast", True])
def test_bad_speedup(bad):
    with pytest.raises(ValueError, match="speedup=.*>= 1"):
        hardware.setup(connected=False, speedup=bad)
