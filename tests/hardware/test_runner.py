"""The real-time runner and the command line against the emulator: the issue's targets
(exp-1, proposed better than PID, every sample logged) and its faults (a device that
stops talking, a host that stops commanding, the emulator killed mid-run, a restart,
Ctrl-C). Emulators and runners run as separate processes where the fault needs it."""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from tests.support.hardware_timing import CALM_WATCHDOG_MS, MARGIN

from servolab import hardware
from servolab.cli import main as cli_main
from servolab.engines.digital import DiscreteController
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
from servolab.hardware import protocol as pr
from servolab.hardware.guard import Guard, Limits
from servolab.hardware.lab_errors import ControllerFailed, RunawayTripped, RunStopped
from servolab.hardware.lab_scenarios import resolve_scenario
from servolab.hardware.run_log import LOG_COLUMNS
from servolab.hardware.virtual_port import VirtualPort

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
    """8 s at 100 Hz each, on the emulated rig in device time (``speedup=inf``: the same
    samples as the real-time emulator, tests/hardware/test_emulated_speedup.py): this test is about
    tracking; the real-time link, its watchdog and its faults have their own tests."""
    results = {}
    for law in ("proposed", "pid"):
        with hardware.setup(connected=False, speedup=math.inf) as rig:
            results[law] = run("exp-1", law, rig, 8.0, tmp_path / f"{law}.csv")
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


class _DecodingProxy:
    """A TCP proxy between a host and a device that decodes what passes: the host's
    frames (``to_device``) and the device's TELEMETRY (``to_host``), in order."""

    def __init__(self, device_url: str):
        host, port = device_url.removeprefix("socket://").rsplit(":", 1)
        self._device = (host, int(port))
        self._ls = socket.socket()
        self._ls.bind(("127.0.0.1", 0))
        self._ls.listen(1)
        self.url = f"socket://127.0.0.1:{self._ls.getsockname()[1]}"
        self.to_device: list[pr.Message] = []
        self.to_host: list[pr.Telemetry] = []
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        host, _ = self._ls.accept()
        dev = socket.create_connection(self._device)
        for sk in (host, dev):
            sk.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        up, down = pr.FrameReader(pr.HOST_TO_DEVICE), pr.FrameReader(pr.DEVICE_TO_HOST)
        try:
            while True:
                ready, _, _ = select.select([host, dev], [], [], 0.5)
                for sk in ready:
                    data = sk.recv(65536)
                    if not data:
                        return
                    if sk is host:
                        self.to_device += up.feed(data)
                        dev.sendall(data)
                    else:
                        self.to_host += [m for m in down.feed(data) if _is_tm(m)]
                        host.sendall(data)
        except OSError:
            return
        finally:
            host.close()
            dev.close()
            self._ls.close()

    def join(self, timeout: float = 10.0) -> None:
        self._thread.join(timeout)


def _is_tm(m) -> bool:
    return isinstance(m, pr.Telemetry)


def _background(*args: str) -> subprocess.Popen:
    """``servolab ARGS`` started as a non-interactive shell starts ``cmd &``: SIGINT
    ignored (issue 23: the run then ignored Ctrl-C style stops)."""
    return _cli(*args, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))


STOPS = {  # how each run is ended: the signal, and the exit status it must give
    "SIGINT": (signal.SIGINT, 130),
    "SIGTERM": (signal.SIGTERM, 143),
    "SIGHUP": (signal.SIGHUP, 129),
    "SIGSTOP 300 ms": (signal.SIGSTOP, commands.EXIT_WATCHDOG),
}


def test_every_signal_and_a_stalled_host_stop_safely_with_every_sample_logged(tmp_path):
    """Four runs at once, each through a decoding proxy to its own emulator, started as
    background jobs: SIGINT, SIGTERM and SIGHUP each end theirs with 128 + the signal
    after the safe stop: the last frames the host sent are a 0 V COMMAND answering the
    newest sample it received, then DISARM, the device is left disarmed at 0 V (not
    by its watchdog), the statistics printed, and the log holds every sample received,
    whole. The fourth is stalled (SIGSTOP for 300 ms, its 100 ms watchdog trips): exit 4,
    and its log goes on to the TRIPPED sample (it used to end before the batch that
    held it). The SIGTERM run also draws its live view to a PNG (``--plot``)."""
    emus = {name: Emulator().start() for name in STOPS}
    proxies = {name: _DecodingProxy(e.url) for name, e in emus.items()}
    runs = {}
    try:
        for name, proxy in proxies.items():
            # the stalled one at 100 ms: four runs share this machine
            wd = 100 if name.startswith("SIGSTOP") else CALM_WATCHDOG_MS
            extra = ["--watchdog-ms", str(wd)]
            if name == "SIGTERM":
                extra += ["--plot", str(tmp_path / "live.png")]
            runs[name] = _background(
                "run", "exp-1", "--law", "proposed", "--device", proxy.url,
                "--duration", "30", "--log", str(tmp_path / f"{name}.csv"),
                "--json", str(tmp_path / f"{name}.json"), "--quiet", "--link-timeout", "2",
                *extra,
            )  # fmt: skip
        for name, proc in runs.items():
            stall = STOPS[name][0] == signal.SIGSTOP  # it may trip by itself: as good
            try:
                _wait_rows(
                    tmp_path / f"{name}.csv", 60, timeout=180.0, proc=None if stall else proc
                )
            except AssertionError as exc:
                px = proxies[name]
                proc.kill()
                raise AssertionError(
                    f"{name}: {exc}; proxy {len(px.to_device)} frames in, "
                    f"{len(px.to_host)} out; {proc.communicate()}"
                ) from None
        for name, proc in runs.items():
            sig, _ = STOPS[name]
            if proc.poll() is None:
                proc.send_signal(sig)
            if sig == signal.SIGSTOP:
                time.sleep(0.3)
                proc.send_signal(signal.SIGCONT)
        results = {name: proc.communicate(timeout=60) for name, proc in runs.items()}
        for proxy in proxies.values():
            proxy.join()
        ends = {}
        for name, e in emus.items():
            t0 = time.perf_counter()
            while e.session_end is None:  # the emulator notices the closed connection
                assert time.perf_counter() - t0 < 10.0, name
                time.sleep(0.01)
            ends[name] = e.session_end
    finally:
        for proc in runs.values():
            _stop(proc)
        for e in emus.values():
            e.stop()
    for name, (out, err) in results.items():
        _, code = STOPS[name]
        proc, proxy = runs[name], proxies[name]
        assert proc.returncode == code, (name, out, err)
        assert "samples" in out and "late commands" in out, (name, out)  # statistics
        (line,) = err.strip().splitlines()  # one line, no traceback
        assert f"exit {code}" in line, line
        summary = json.loads((tmp_path / f"{name}.json").read_text())
        assert summary["exit_code"] == code
        log = read_log(tmp_path / f"{name}.csv")
        rows = list(csv.reader(open(tmp_path / f"{name}.csv")))
        assert all(len(r) == len(rows[0]) for r in rows)  # every row whole
        assert len(log) == summary["samples"] > 60
        # the host's last frames: 0 V answering the newest sample it received, DISARM
        *_, last_cmd, disarm = proxy.to_device
        assert isinstance(disarm, pr.Disarm) and isinstance(last_cmd, pr.Command), name
        assert last_cmd.millivolts == 0 and last_cmd.seq == log["seq"].iloc[-1] % pr.SEQ_MOD
        # every sample the proxy passed from the armed start up to the last logged (an
        # emulator sharing this busy process may skip some: seq gaps, never log gaps)
        sent = [t.seq for t in proxy.to_host]
        first = sent.index(log["seq"].iloc[0] % pr.SEQ_MOD)
        assert sent[first : first + len(log)] == list(log["seq"] % pr.SEQ_MOD)
        if code == commands.EXIT_WATCHDOG:
            assert "watchdog tripped" in line
            tripped = (log["flags"] & pr.FLAG_WATCHDOG_TRIPPED).to_numpy() != 0
            assert tripped[-1]  # the batch that showed the trip, logged to its end
            k = int(np.argmax(tripped))  # the first TRIPPED sample ...
            assert tripped[k:].all() and (log["flags"].iloc[:k] & pr.FLAG_ARMED).all()
            assert ends[name] == {"armed": False, "tripped": True, "output_mv": 0}
        else:
            assert f"stopped by {name}" in line
            assert ends[name] == {"armed": False, "tripped": False, "output_mv": 0}, name
    png = tmp_path / "live.png"
    assert png.stat().st_size > 10_000  # the live view, drawn to the end of the run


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
    from servolab.hardware.lab_errors import DeviceError, DeviceRestarted, PortBusy

    assert (
        commands.main(["run", "exp-1", "--device", "/dev/nonexistent-servolab", "--quiet"])
        == commands.EXIT_DEVICE
    )
    assert commands.main(["run", "no-such-scenario", "--device", "x", "--quiet"]) == 2
    p = _parser()
    args = p.parse_args(["run", "exp-1", "--device", "socket://x:1", "--quiet"])
    capsys.readouterr()
    for exc, code in (
        (WatchdogTripped("watchdog tripped: test"), commands.EXIT_WATCHDOG),
        (LinkLost("link lost: test"), commands.EXIT_LINK_LOST),
        (DeviceError("cannot open: test"), commands.EXIT_DEVICE),
        (RunawayTripped("e1", "runaway guard: test"), 6),
        (ControllerFailed("the controller raised: test"), 7),
        (DeviceRestarted("device restarted: test"), 8),
        (PortBusy("/dev/x is in use: test"), 9),
        (RunStopped(signal.SIGTERM, "stopped by SIGTERM"), 143),
        (RunStopped(signal.SIGHUP, "stopped by SIGHUP"), 129),
        (KeyboardInterrupt(), 130),
    ):
        monkeypatch.setattr(runner, "run", lambda *a, exc=exc, **k: (_ for _ in ()).throw(exc))
        assert args.func(args) == code
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert str(exc) in line and f"exit {code}: {commands.EXIT_CODES[code]}" in line


def test_emulate_over_a_pty_from_the_command_line(tmp_path):
    """Started as a background job (SIGINT ignored), it still stops on SIGINT."""
    proc = _background("emulate", "--pty", "--watchdog-ms", "80")
    try:
        line = proc.stdout.readline()
        m = re.search(r"device at (/dev/\S+)", line)
        assert m, line
        with Rig(m.group(1)) as rig:
            assert rig.period == pytest.approx(0.01) and rig.watchdog_ms == 80
            stats = run("exp-1", "proposed", rig, 0.5, tmp_path / "pty.csv")
            assert stats.samples == 51  # 0.5 s at 100 Hz
        proc.send_signal(signal.SIGINT)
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


# -- one safe stop for every end (issue 23), in device time ---------------------------
class _StallsFor(hardware.EmulatedRig):
    """A faster-than-real-time rig whose host is descheduled once for ``ticks`` periods
    at its ``at``-th read: the device goes on ticking (and its watchdog trips)."""

    def __init__(self, ticks: int, at: int = 50, **kw):
        emu = Emulator()
        super().__init__(emu, VirtualPort(emu), **kw)
        self.ticks, self.at, self.reads = ticks, at, 0

    def read_all(self):
        self.reads += 1
        if self.reads == self.at:
            for _ in range(self.ticks):
                self.virtual._tick()
        return super().read_all()


def _session_end(rig) -> tuple[bool, int]:
    fw = rig.emulator.firmware
    return fw.armed, fw.output_mv


def test_a_trip_logs_the_batch_that_showed_it(tmp_path):
    """A host stalled for 10 periods (its 50 ms watchdog trips meanwhile) finds 10
    samples waiting, the TRIPPED ones last: all are logged, none answered, and the run
    raises WatchdogTripped after the safe stop (issue 23, defect 2: the log ended before
    that batch, without the TRIPPED row)."""
    with _StallsFor(10).open() as rig:
        with pytest.raises(WatchdogTripped) as info:
            run("exp-1", "pid", rig, 5.0, tmp_path / "trip.csv")
        assert _session_end(rig) == (False, 0)
    log = read_log(tmp_path / "trip.csv")
    stats = info.value.stats
    assert len(log) == stats.samples > 50 and stats.unanswered == 10
    np.testing.assert_array_equal(np.diff(log["seq"]), 1)
    tripped = (log["flags"] & pr.FLAG_WATCHDOG_TRIPPED).to_numpy() != 0
    assert tripped[-1] and 4 <= tripped.sum() <= 6  # after 50 ms and one period
    assert (log["answered"].iloc[-10:] == 0).all() and log["u"].iloc[-10:].isna().all()


def test_the_runaway_guard_stops_a_diverging_loop(tmp_path, capsys):
    """sim-a is not a lab scenario: refused (exit 2) unless allowed; allowed, its
    proposed law diverges on the rig (theta_hat reached 1e124 in 2 s, issue 23): the
    guard stops it at its first crossing, with one line naming the limit, after the
    safe stop, every sample logged."""
    assert cli_main(["run", "sim-a", "--law", "proposed", "--device", "x", "--quiet"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "'sim-a' is not a lab scenario" in line and "--allow-simulation-scenario" in line
    with hardware.setup(connected=False, speedup=math.inf) as rig:
        with pytest.raises(RunawayTripped) as info:
            run("sim-a", "proposed", rig, 5.0, tmp_path / "g.csv", allow_simulation_scenario=True)
        assert _session_end(rig) == (False, 0)
    exc, log = info.value, read_log(tmp_path / "g.csv")
    assert exc.limit == "theta_hat" and "--max-theta-hat" in str(exc)
    assert len(log) == exc.stats.samples and log["answered"].iloc[-1] == 0
    th = log.filter(like="theta_hat[").to_numpy()
    assert np.isfinite(th).all() and np.abs(th[:-1]).max() <= 500 < np.abs(th[-1]).max()
    # an override: a bound of 1 mrad on e1 ends exp-1 at once, by its own exit code
    sc = resolve_scenario("exp-1", "pid")
    tight = Limits.for_scenario(sc).override(e1=1e-3)
    with hardware.setup(connected=False, speedup=math.inf) as rig:
        with pytest.raises(RunawayTripped, match=r"\|e1\| = .* exceeds the limit 0.001 rad"):
            run(sc, None, rig, 2.0, limits=tight)
    assert commands.exit_code(exc) == commands.EXIT_RUNAWAY == 6


def test_the_guard_counts_saturated_samples_over_a_second():
    g = Guard(Limits(e1=1.0, qdot=1.0, theta_hat=1.0, saturated=0.5), period=0.01)
    for k in range(100):  # exactly half saturated over the window: allowed
        g.check(k * 0.01, 0.0, 0.0, [0.0], 0.0, k % 2 == 0)
    g.check(1.0, 0.0, 0.0, [0.0], 0.0, True)  # the oldest (saturated) leaves: 50 %
    with pytest.raises(RunawayTripped, match="51 of the last 100 samples saturated") as info:
        g.check(1.01, 0.0, 0.0, [0.0], 0.0, True)  # 51 %
    assert info.value.limit == "saturated"
    for bad in (math.nan, math.inf):
        with pytest.raises(RunawayTripped, match="not finite|exceeds"):
            Guard(g.limits, 0.01).check(0.0, 0.0, 0.0, [bad], 0.0, False)
    with pytest.raises(ValueError, match="max_saturated=2"):
        g.limits.override(saturated=2)


def test_an_exception_in_the_controller_stops_safely(tmp_path, monkeypatch):
    calls = []
    real = DiscreteController.step

    def failing(self, *a, **k):
        calls.append(1)
        if len(calls) == 40:
            raise FloatingPointError("boom")
        return real(self, *a, **k)

    monkeypatch.setattr(DiscreteController, "step", failing)
    with hardware.setup(connected=False, speedup=math.inf) as rig:
        with pytest.raises(ControllerFailed, match="FloatingPointError at t = .*: boom") as info:
            run("exp-1", "pid", rig, 2.0, tmp_path / "c.csv")
        assert _session_end(rig) == (False, 0)
    log = read_log(tmp_path / "c.csv")
    assert len(log) == info.value.stats.samples and np.isnan(log["q_ref"].iloc[-1])
    assert isinstance(info.value.__cause__, FloatingPointError)
    assert commands.exit_code(info.value) == commands.EXIT_CONTROLLER == 7


def test_the_wall_time_starts_at_the_armed_start(monkeypatch):
    """A slow compile of the driver's kernels is not in the run's wall time (issue 23,
    defect 6: 15.62 s wall for 8 s of device time on a cold cache)."""
    real = Rig.warm_up
    monkeypatch.setattr(Rig, "warm_up", lambda self: (time.sleep(0.5), real(self)))
    with hardware.setup(connected=False, speedup=20) as rig:
        stats = run("exp-1", "pid", rig, 1.0)
    assert stats.compile_time >= 0.5 > stats.wall_time - 1.0 / 20
    assert stats.summary()["compile_s"] == stats.compile_time


def test_the_live_view_reads_only_complete_rows(tmp_path):
    """The monitor's reader of a growing log: a row still being written waits for the
    next call; every complete row is read once, in order."""
    from servolab.hardware.monitor import LivePlot, LogTail

    path = tmp_path / "growing.csv"
    tail = LogTail(path)
    assert tail.poll() == {}  # no file yet
    path.write_text("t,seq,q,u\n0.00,0,0.1,\n0.01,1,0.2,1.5\n0.0")
    rows = tail.poll()
    np.testing.assert_array_equal(rows["q"], [0.1, 0.2])
    assert np.isnan(rows["u"][0]) and rows["u"][1] == 1.5  # empty cell: not answered
    with open(path, "a") as fh:
        fh.write("2,2,0.3,2.5\n")
    rows = tail.poll()
    assert list(rows["t"]) == [0.02] and tail.rows == 3
    view = LivePlot(window=10.0)
    assert view.add(rows) == 1
    view.draw()
    assert "t = 0.02 s" in view.title.get_text()
    import matplotlib.pyplot as plt

    plt.close(view.fig)
