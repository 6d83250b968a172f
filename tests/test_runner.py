"""The real-time runner and the command line against the emulator: the issue's targets
(exp-1, proposed better than PID, every sample logged) and its faults (a device that
stops talking, a host that stops commanding, the emulator killed mid-run, a restart,
Ctrl-C). Emulators and runners run as separate processes where the fault needs it."""

from __future__ import annotations

import argparse
import csv
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hardware_timing import CALM_WATCHDOG_MS, MARGIN

from servolab import hardware
from servolab.digital import DiscreteController
from servolab.hardware import (
    DeviceError,
    Emulator,
    LinkLost,
    Rig,
    WatchdogTripped,
    commands,
    read_log,
    run,
)
from servolab.hardware.emulator import VirtualPort
from servolab.hardware.runner import LOG_COLUMNS, resolve_scenario

ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def _cli(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "servolab.hardware", *args],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def _emulator(port: int = 0, *extra: str) -> tuple[subprocess.Popen, str]:
    """``servolab emulate --listen 127.0.0.1:PORT`` in a process; returns it and its URL."""
    proc = _cli("emulate", "--listen", f"127.0.0.1:{port}", *extra)
    line = proc.stdout.readline()
    m = re.search(r"device URL (socket://\S+)", line)
    assert m, (line, proc.poll())
    return proc, m.group(1)


def _rows(path: Path) -> int:
    try:
        with open(path) as fh:
            return max(0, sum(1 for _ in fh) - 1)
    except FileNotFoundError:
        return 0


def _wait_rows(
    path: Path, n: int, timeout: float = 30.0, proc: subprocess.Popen | None = None
) -> None:
    t0 = time.perf_counter()
    while _rows(path) < n:
        assert time.perf_counter() - t0 < timeout, f"{path} has {_rows(path)} rows"
        assert proc is None or proc.poll() is None, proc.communicate()
        time.sleep(0.02)


def _wait_armed(emu: Emulator, timeout: float = 120.0) -> None:
    """Until the host armed the emulator (it compiles before it connects)."""
    t0 = time.perf_counter()
    while not emu.firmware.armed:
        assert time.perf_counter() - t0 < timeout, "never armed"
        time.sleep(0.002)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


# -- the paper's claim on the emulated rig --------------------------------------------
def test_exp1_proposed_tracks_better_than_pid_on_the_emulator(tmp_path):
    """8 s at 100 Hz each, both laws at once against two emulator processes. The
    watchdog is armed at 500 ms and the link timeout is 1 s here: this test is about
    tracking, and a host process descheduled for more than 50 ms (or 200 ms: seen once)
    on a busy CI machine would trip the defaults (both have their own tests)."""
    emus = [_emulator() for _ in range(2)]
    results, errors = {}, []
    for law in ("proposed", "pid"):  # compile here, not in one thread while the other runs
        DiscreteController(resolve_scenario("exp-1", law)).warm_up()

    def one(law, url):
        try:
            results[law] = run(
                "exp-1",
                law,
                url,
                8.0,
                tmp_path / f"{law}.csv",
                watchdog_ms=CALM_WATCHDOG_MS,
                link_timeout=1.0,
            )
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    try:
        threads = [
            threading.Thread(target=one, args=(law, url))
            for law, (_, url) in zip(("proposed", "pid"), emus, strict=True)
        ]
        for th in threads:
            th.start()
        for th in threads:
            th.join(60)
    finally:
        for proc, _ in emus:
            _stop(proc)
    assert not errors, errors
    rms = {}
    for law, stats in results.items():
        log = read_log(tmp_path / f"{law}.csv")
        assert list(log.columns[: len(LOG_COLUMNS) - 1]) == list(LOG_COLUMNS[1:])
        assert len(log) == stats.samples == 801  # every sample of 8 s at 100 Hz, logged
        np.testing.assert_array_equal(np.diff(log["seq"]), 1)
        np.testing.assert_allclose(np.diff(log.index), 0.01, atol=1e-6)  # device clock
        assert {"theta_hat[theta]", "e1", "u", "q_ref", "q"} <= set(log.columns)
        tail = log[log.index >= 5.0 - 1e-6]
        rms[law] = float(np.sqrt(np.mean(tail["e1"] ** 2)))
        assert rms[law] == pytest.approx(stats.rms_e1_last_3s, rel=1e-6)
        assert stats.error is None and stats.missed_samples == 0
    assert rms["proposed"] < rms["pid"], rms
    assert rms["proposed"] < 0.25 * rms["pid"], rms  # the sampled-data simulation: ~0.1


# -- faults ---------------------------------------------------------------------------
def test_emulator_killed_mid_run_then_restarted(tmp_path):
    emu, url = _emulator()
    port = int(url.rsplit(":", 1)[1])
    log = tmp_path / "killed.csv"
    runner = _cli(
        "run",
        "exp-1",
        "--law",
        "proposed",
        "--device",
        url,
        "--duration",
        "30",
        "--log",
        str(log),
        "--watchdog-ms",
        str(CALM_WATCHDOG_MS),  # the subject is the lost link
        "--quiet",
    )
    try:
        _wait_rows(log, 100)
        emu.kill()  # SIGKILL: no goodbye on the link
        killed = time.perf_counter()
        out, err = runner.communicate(timeout=10)
        exited = time.perf_counter() - killed
    finally:
        _stop(runner)
        _stop(emu)
    assert runner.returncode == commands.EXIT_LINK_LOST, (out, err)
    assert "link lost" in err and "closed the connection" in err
    assert exited < 2.0  # the bound; the link breaks at once, pyserial closes in 0.3 s
    assert "samples" in out and "late commands" in out  # loop statistics printed
    rows = list(csv.reader(open(log)))
    assert rows[0][: len(LOG_COLUMNS)] == list(LOG_COLUMNS) and len(rows) > 100
    assert all(len(r) == len(rows[0]) for r in rows)  # nothing half-written
    # the emulator comes back on the same port; the same command works again
    emu2, url2 = _emulator(port)
    try:
        assert url2 == url
        stats = run("exp-1", "pid", url2, 0.5, tmp_path / "again.csv")
        assert stats.samples == 51 and stats.error is None
    finally:
        _stop(emu2)


def test_device_stops_talking(tmp_path):
    log = tmp_path / "mute.csv"
    muted_at = []

    def mute_a_second_after_arming(emu):  # 100 samples of device time
        _wait_armed(emu)
        armed_at = emu.firmware.seq
        while emu.firmware.seq - armed_at < 100:
            time.sleep(0.001)
        emu.faults.mute = True
        muted_at.append(time.perf_counter())

    with Emulator() as emu:
        timer = threading.Thread(target=mute_a_second_after_arming, args=(emu,))
        timer.start()
        with pytest.raises(LinkLost, match="no telemetry") as info:
            run("exp-1", "proposed", emu.url, 10.0, log, watchdog_ms=CALM_WATCHDOG_MS)
        muted = time.perf_counter() - muted_at[0]
        timer.join()
    stats = info.value.stats
    assert stats.error.startswith("link lost") and stats.samples == _rows(log)
    assert 95 <= stats.samples <= 105
    assert muted < 0.2 + 0.3 + MARGIN  # link timeout 20 periods, pyserial close 0.3 s


class _StopsCommanding(Rig):
    """A host that stops answering after ``after`` samples (and says when it did)."""

    def __init__(self, url: str, after: int):
        super().__init__(url)
        self.after, self.n, self.stopped = after, 0, None

    def write(self, volts: float, seq: int | None = None) -> float:
        self.n += 1
        if self.n <= self.after:
            return super().write(volts, seq)
        if self.stopped is None:
            self.stopped = time.perf_counter()
        return volts


def test_host_stops_commanding(tmp_path):
    log = tmp_path / "silent.csv"
    with Emulator() as emu, _StopsCommanding(emu.url, after=60) as rig:
        with pytest.raises(WatchdogTripped, match="50 ms") as info:
            run("exp-1", "proposed", rig, 10.0, log)
        reported = time.perf_counter() - rig.stopped
        assert emu.firmware.tripped and emu.firmware.output == 0.0
    assert reported < 0.050 + 0.010 + MARGIN  # the watchdog bound, then one read
    stats = info.value.stats
    assert "watchdog tripped" in stats.error
    logged = read_log(log)
    assert len(logged) == stats.samples >= 60
    assert (logged["flags"].iloc[:60] & 1).all()  # armed while commanded


def test_ctrl_c_stops_safely_and_keeps_the_log(tmp_path):
    log = tmp_path / "ctrlc.csv"
    with Emulator() as emu:
        runner = _cli(
            "run",
            "exp-1",
            "--law",
            "sigma",
            "--device",
            emu.url,
            "--duration",
            "30",
            "--log",
            str(log),
            "--watchdog-ms",
            str(CALM_WATCHDOG_MS),  # the subject is Ctrl-C
            "--quiet",
        )
        try:
            # generous deadlines (a loaded machine; the runner compiles before it
            # connects), but a runner that died fails at once
            _wait_rows(log, 50, timeout=180.0, proc=runner)
            assert emu.firmware.armed
            runner.send_signal(signal.SIGINT)
            out, err = runner.communicate(timeout=60)
        finally:
            _stop(runner)
        assert runner.returncode == commands.EXIT_INTERRUPTED, (out, err)
        assert "interrupted" in err and "samples" in out
        t0 = time.perf_counter()
        while emu.session_end is None:  # the emulator notices the closed connection
            assert time.perf_counter() - t0 < 10.0
            time.sleep(0.01)
        # how the host left the device: its safe stop (0 V, DISARM), not the watchdog,
        # and not a connection that merely closed while armed
        assert emu.session_end == {"armed": False, "tripped": False, "output_mv": 0}
        assert not emu.firmware.armed and emu.firmware.output == 0.0
    rows = list(csv.reader(open(log)))
    assert len(rows) > 50 and rows[0][: len(LOG_COLUMNS)] == list(LOG_COLUMNS)
    assert all(len(r) == len(rows[0]) for r in rows)  # the log is kept, every row whole


# -- the command line -----------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="servolab")
    commands.register(p.add_subparsers(dest="command", required=True))
    return p


def test_register_adds_emulate_and_run():
    p = _parser()
    a = p.parse_args(["emulate", "--listen", "0.0.0.0:5555", "--watchdog-ms", "80"])
    assert a.listen == ("0.0.0.0", 5555) and a.watchdog_ms == 80 and a.rate_hz == 100.0
    assert a.scenario == "exp-1" and a.func is commands.cmd_emulate
    a = p.parse_args(["emulate", "--pty"])
    assert a.pty and a.listen is None
    a = p.parse_args(
        [
            "run",
            "exp-2",
            "--law",
            "pid",
            "--device",
            "socket://h:1",
            "--duration",
            "3",
            "--log",
            "x.csv",
        ]
    )
    assert (a.name, a.law, a.device, a.duration, a.log) == (
        "exp-2",
        "pid",
        "socket://h:1",
        3.0,
        Path("x.csv"),
    )
    assert a.func is commands.cmd_run
    for bad in (
        ["emulate"],
        ["emulate", "--listen", "nowhere"],
        ["run", "exp-1"],
        ["emulate", "--pty", "--listen", "h:1"],
    ):
        with pytest.raises(SystemExit):
            p.parse_args(bad)


def test_run_exit_codes(monkeypatch, capsys):
    from servolab.hardware import runner
    from servolab.hardware.errors import DeviceError

    assert (
        commands.main(["run", "exp-1", "--device", "/dev/nonexistent-servolab", "--quiet"])
        == commands.EXIT_DEVICE
    )
    assert commands.main(["run", "no-such-scenario", "--device", "x", "--quiet"]) == 2
    p = _parser()
    args = p.parse_args(["run", "exp-1", "--device", "socket://x:1", "--quiet"])
    for exc, code in (
        (WatchdogTripped("watchdog tripped: test"), commands.EXIT_WATCHDOG),
        (LinkLost("link lost: test"), commands.EXIT_LINK_LOST),
        (DeviceError("cannot open: test"), commands.EXIT_DEVICE),
    ):
        monkeypatch.setattr(runner, "run", lambda *a, exc=exc, **k: (_ for _ in ()).throw(exc))
        assert args.func(args) == code
        assert str(exc) in capsys.readouterr().err


def test_emulate_over_a_pty_from_the_command_line(tmp_path):
    proc = _cli("emulate", "--pty", "--watchdog-ms", "80")
    try:
        line = proc.stdout.readline()
        m = re.search(r"device at (/dev/\S+)", line)
        assert m, line
        with Rig(m.group(1)) as rig:
            assert rig.period == pytest.approx(0.01) and rig.watchdog_ms == 80
            stats = run("exp-1", "proposed", rig, 0.5, tmp_path / "pty.csv")
            assert stats.samples == 51  # 0.5 s at 100 Hz
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=10)
        assert proc.returncode == 0 and "stopped" in out
    finally:
        _stop(proc)


def test_loop_stats_report(tmp_path):
    with Emulator() as emu:
        stats = run("exp-1", "proposed", emu.url, 0.3, tmp_path / "s.csv")
    text = stats.report()
    for word in ("samples 31", "late commands", "median", "worst", "log:"):
        assert word in text, text
    s = stats.summary()
    assert s["samples"] == 31 and s["median_latency_ms"] > 0 and len(s["theta_hat_final"]) == 5
    assert stats.worst_latency >= stats.p99_latency >= stats.median_latency > 0


def test_a_device_period_the_scenario_was_not_built_for(capsys):
    """exp-1's controller is built for 10 ms: a 20 ms device is refused before arming
    (it used to run silently at 20 ms)."""
    with Emulator(rate_hz=50.0) as emu:
        with pytest.raises(DeviceError, match="device samples every 20 ms; scenario exp-1 is "):
            run("exp-1", "pid", emu.url, 1.0)
        assert emu.firmware.arms == 0 and emu.sessions == 1  # no ARM was accepted
        code = commands.main(["run", "exp-1", "--device", emu.url, "--quiet"])
    assert code == commands.EXIT_DEVICE
    assert "built for 10 ms" in capsys.readouterr().err


class _StallsOnce(hardware.EmulatedRig):
    """A host descheduled once for three periods: three samples wait when it reads again
    (a faster-than-real-time rig, so it is exact)."""

    def __init__(self):
        emu = Emulator()
        super().__init__(emu, VirtualPort(emu))
        self.reads = 0

    def read_all(self):
        self.reads += 1
        if self.reads == 50:
            for _ in range(3):
                self.virtual._tick()
        return super().read_all()


def test_after_a_stall_every_sample_is_stepped_and_only_the_newest_answered(tmp_path):
    with _StallsOnce().open() as rig:
        stats = run("exp-1", "pid", rig, 1.0, tmp_path / "stall.csv")
    log = read_log(tmp_path / "stall.csv")
    np.testing.assert_array_equal(np.diff(log["seq"]), 1)  # every sample stepped
    stale = np.flatnonzero(log["answered"].to_numpy() == 0)
    assert stale.size == 2 == stats.unanswered  # the two older of the batch of three
    newest = stale[-1] + 1
    assert log["u"].iloc[stale].isna().all() and log["latency_ms"].iloc[stale].isna().all()
    assert log["cmd_seq"].iloc[newest + 1] == log["seq"].iloc[newest]  # answered in time
    # late: the second and third of the batch (the answer before the stall was applied at
    # the first, then held)
    assert stats.late_commands == int(log["late"].sum()) == 2
    assert list(log["late"].iloc[stale[0] : newest + 2]) == [0, 1, 1, 0]
