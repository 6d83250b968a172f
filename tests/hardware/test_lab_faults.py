"""The lab's fourth round (issue 41): a device that restarts mid-run, a board that resets
when its port is opened, a live view that never delays a command, and the smaller
defects of ``servolab run`` and ``servolab monitor`` (each test names its item)."""

from __future__ import annotations

import json
import math
import os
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
from servolab.hardware import Emulator, Rig, commands, read_log, run
from servolab.hardware import protocol as pr
from servolab.hardware.lab_errors import DeviceError, LinkLost, RunStopped
from servolab.hardware.signal_stop import SignalStop

ROOT = Path(__file__).resolve().parents[2]
HANDSHAKE, ARMED = pr.FLAG_HANDSHAKE, pr.FLAG_ARMED


def _wait_armed_samples(emu: Emulator, n: int, timeout: float = 60.0) -> None:
    t0 = time.perf_counter()
    while not emu.firmware.armed:
        assert time.perf_counter() - t0 < timeout, "never armed"
        time.sleep(0.002)
    armed_at = emu.firmware.seq
    while (emu.firmware.seq - armed_at) % pr.SEQ_MOD < n:
        time.sleep(0.002)


# -- item 1: a device that restarts mid-run -------------------------------------------
def test_a_device_that_restarts_mid_run_is_detected_within_two_periods(tmp_path):
    """A brown-out at sample 50 (seq back to 0, disarmed, no handshake; the link stays
    up): the run ends with DeviceRestarted (exit 8) within two periods, after the safe
    stop, every sample received before it logged (issue 41: no command and no log row
    for 16 s, then exit 5)."""
    from servolab.hardware.lab_errors import DeviceRestarted

    log = tmp_path / "restart.csv"
    restarted_at = []
    with Emulator() as emu:

        def brown_out():
            _wait_armed_samples(emu, 50)
            emu.restart()
            restarted_at.append(time.perf_counter())

        timer = threading.Thread(target=brown_out)
        timer.start()
        # a Rig of the test's: the run's safe stop does not close it (a socket's close
        # sleeps 0.3 s), so that the time measured is the detection
        with Rig(emu.url) as rig, pytest.raises(DeviceRestarted, match="its sample has no HAND"):
            try:
                run("exp-1", "pid", rig, 10.0, log, watchdog_ms=CALM_WATCHDOG_MS)
            finally:
                ended = time.perf_counter()
                timer.join()
        assert emu.restarts == 1 and not emu.firmware.armed and emu.firmware.output_mv == 0
    assert ended - restarted_at[0] < 2 * 0.01 + MARGIN
    exc_stats = read_log(log)
    assert 45 <= len(exc_stats) <= 60 and (exc_stats["flags"] & HANDSHAKE).all()
    np.testing.assert_array_equal(np.diff(exc_stats["seq"]), 1)
    assert commands.exit_code(DeviceRestarted("x")) == commands.EXIT_RESTARTED == 8


class _FakeDevice:
    """A pyserial-like port of a device that answers HELLO and ARM, then, after
    ``good`` armed samples, sends only copies of its last sample (duplicates: the
    issue's dropped frames that kept the link alive); it closes after ``life`` s."""

    def __init__(self, good: int = 5, life: float = 4.0, seq_back: bool = False):
        self.url = "fake://duplicates"
        self.good, self.life, self.seq_back = good, life, seq_back
        self.rx = bytearray()
        self.seq, self.flags, self.armed_samples = 100, 0, 0
        self.t0 = time.perf_counter()
        self.next = self.t0
        self.reader = pr.FrameReader(pr.HOST_TO_DEVICE)

    def _telemetry(self) -> bytes:
        return pr.Telemetry(self.seq, self.seq * 10_000, 0, 0, 0, self.flags).frame()

    def read(self, size: int = 1) -> bytes:
        now = time.perf_counter()
        if now - self.t0 > self.life:
            raise OSError("the fake device went away")
        if not self.rx and now >= self.next:
            self.next += 0.01
            if self.armed_samples < self.good or not self.flags & ARMED:
                self.seq += 1
                self.armed_samples += bool(self.flags & ARMED)
            elif self.seq_back:
                self.seq -= 1
            self.rx += self._telemetry()
        out = bytes(self.rx[:size])
        del self.rx[:size]
        return out

    def write(self, data: bytes) -> int:
        for msg in self.reader.feed(bytes(data)):
            if isinstance(msg, pr.Hello):
                self.flags = HANDSHAKE
                self.rx += pr.Info().frame()
            elif isinstance(msg, pr.Arm):
                self.flags = HANDSHAKE | ARMED
            elif isinstance(msg, pr.Disarm):
                self.flags = HANDSHAKE
        return len(data)

    def reset_input_buffer(self) -> None:
        self.rx.clear()

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


def test_duplicate_samples_do_not_keep_the_link_alive():
    """Only copies of the last sample arrive: LinkLost after the link timeout (they used
    to reset the link timer: the host waited as long as they came)."""
    dev = _FakeDevice()
    with Rig(dev.url, port=dev, link_timeout=0.1) as rig:
        rig.arm()
        for _ in range(3):
            rig.write(0.0, rig.read().seq)
        t0 = time.perf_counter()
        with pytest.raises(LinkLost, match="no new telemetry") as info:
            while True:
                rig.write(0.0, rig.read().seq)
        waited = time.perf_counter() - t0
    assert "duplicate or older samples dropped" in str(info.value)
    assert waited < 0.1 + 0.01 + MARGIN


def test_two_older_samples_in_a_row_are_a_restart():
    """seq going back while HANDSHAKE stays set (a device that restarted and was given a
    HELLO by someone else, or a bridge that replays): the second older sample in a row
    ends the read (docs/protocol.md section 10)."""
    from servolab.hardware.lab_errors import DeviceRestarted

    dev = _FakeDevice(seq_back=True)
    with Rig(dev.url, port=dev, link_timeout=5.0) as rig:
        rig.arm()
        t0 = time.perf_counter()
        with pytest.raises(DeviceRestarted, match="seq went back"):
            while True:
                rig.write(0.0, rig.read().seq)
        assert time.perf_counter() - t0 < 10 * 0.01 + MARGIN


def test_a_signal_takes_effect_within_a_period_whatever_the_link_does(tmp_path):
    """SIGINT while only duplicates arrive (a long link timeout): RunStopped within a
    period (it waited until the link gave up), every received sample logged."""
    dev = _FakeDevice(good=30, life=6.0)
    rig = Rig(dev.url, port=dev, link_timeout=30.0)
    log = tmp_path / "sig.csv"
    sent = []

    def interrupt():
        t0 = time.perf_counter()
        while dev.armed_samples < dev.good and time.perf_counter() - t0 < 5.0:
            time.sleep(0.005)
        time.sleep(0.1)  # duplicates only, by now
        sent.append(time.perf_counter())
        os.kill(os.getpid(), signal.SIGINT)

    with rig.open(), SignalStop() as stop:
        timer = threading.Thread(target=interrupt)
        timer.start()
        with pytest.raises(RunStopped, match="SIGINT") as info:
            try:
                run("exp-1", "pid", rig, 20.0, log, stop=stop)
            finally:
                ended = time.perf_counter()
                timer.join()
    assert ended - sent[0] < 0.01 + MARGIN
    assert len(read_log(log)) == info.value.stats.samples >= 20


# -- item 2: a board that resets on open ----------------------------------------------
def test_a_board_that_resets_on_open_is_waited_for(tmp_path):
    """The emulator as an Arduino Mega: each connection resets it and its bootloader is
    silent for 1.8 s (longer while bytes arrive). Without a boot wait the HELLOs keep
    it in its bootloader ("no INFO answer", naming --boot-wait); with one the host
    listens quietly until the first frame, then handshakes and runs."""
    from servolab.hardware.serial_link import SERIAL_BOOT_WAIT_S, default_boot_wait

    assert default_boot_wait("/dev/ttyACM0") == SERIAL_BOOT_WAIT_S >= 2.5
    assert default_boot_wait("/dev/pts/3") == default_boot_wait("socket://h:1") == 0.0
    with Emulator(boot_s=1.8) as emu:
        with pytest.raises(DeviceError, match="no INFO answer .*--boot-wait"):
            Rig(emu.url, hello_timeout=1.0).open()
        t0 = time.perf_counter()
        with Rig(emu.url, boot_wait=5.0) as rig:
            took = time.perf_counter() - t0
            stats = run("exp-1", "pid", rig, 0.3, tmp_path / "boot.csv")
        code = commands.main(
            ["run", "exp-1", "--device", emu.url, "--duration", "0.2", "--boot-wait", "5",
             "--quiet"]
        )  # fmt: skip
    assert stats.samples == 31 and stats.error is None and code == 0
    assert 1.8 <= took < 5.0  # the boot, then at once: not the whole boot wait


# -- item 3 and 9: the live view beside a 100 Hz run ----------------------------------
def _png_complete(data: bytes) -> bool:
    return data.startswith(b"\x89PNG\r\n\x1a\n") and data[-12:-4] == b"\x00\x00\x00\x00IEND"


def test_drawing_at_full_rate_beside_a_100_hz_run_delays_no_command(tmp_path):
    """``servolab monitor --interval 0`` redraws a PNG as fast as it can, in its own
    process (at SCHED_IDLE, on the last CPU), beside a 100 Hz real-time run against the
    C device, pinned to another CPU as docs/lab.md advises: no late command (three
    attempts on a loaded machine; in the run's process, drawing took 0.4-1.3 s a
    redraw and made 94 of 401 commands late), and every copy of the PNG read meanwhile
    is a whole PNG (it is replaced atomically; 2 of 6 copies were empty)."""
    from tests.support.firmware_devices import start

    cpus = os.sched_getaffinity(0)
    if (os.cpu_count() or 1) < 2:
        pytest.skip("one CPU: the run and the drawing cannot be apart")
    dev = start("c-host")
    os.sched_setaffinity(0, {0})  # the run's CPU; the monitor takes the last one
    late, copies, redraws = [], [], set()
    try:
        for attempt in range(3):
            log, png = tmp_path / f"live{attempt}.csv", tmp_path / f"live{attempt}.png"
            mon = subprocess.Popen(
                [sys.executable, "-m", "servolab.hardware", "monitor", str(log), "--png",
                 str(png), "--interval", "0", "--until-eof"],
                stdin=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            )  # fmt: skip
            done = threading.Event()

            def watch(png=png, done=done):
                while not done.is_set():
                    try:
                        copies.append(png.read_bytes())
                        redraws.add(png.stat().st_mtime_ns)
                    except FileNotFoundError:
                        pass
                    time.sleep(0.05)

            t0 = time.perf_counter()
            while not png.exists():  # drawing (a figure of no data yet) before the run
                assert time.perf_counter() - t0 < 60 and mon.poll() is None, mon.stderr.read()
                time.sleep(0.05)
            watcher = threading.Thread(target=watch)
            watcher.start()
            try:
                stats = run("exp-1", "pid", dev.url, 3.0, log, watchdog_ms=CALM_WATCHDOG_MS)
            finally:
                done.set()
                watcher.join()
                mon.stdin.close()
                mon.wait(30)
            assert mon.returncode == 0, mon.stderr.read()
            late.append(stats.late_commands)
            if stats.late_commands == 0:
                break
    finally:
        os.sched_setaffinity(0, cpus)
        dev.stop()
    assert late[-1] == 0, late
    assert len(redraws) >= 2 and copies  # it drew meanwhile (as fast as this machine let it)
    assert all(_png_complete(c) for c in copies), sum(not _png_complete(c) for c in copies)


def test_notebook_08_draws_outside_the_control_loop():
    """The live cell runs the loop in its own process (``servolab run``) and only reads
    the log (it used to run it in a thread of the kernel that draws)."""
    nb = json.loads((ROOT / "notebooks" / "08_turntable_lab.ipynb").read_text())
    (cell,) = [c for c in nb["cells"] if c.get("id") == "08-live-code"]
    src = "".join(cell["source"])
    assert "threading" not in src and "hardware.run(" not in src
    assert '"run", "exp-1"' in src and "subprocess.Popen" in src and "LogTail" in src


def test_a_png_is_replaced_atomically(tmp_path):
    """A reader polling the file while it is redrawn 20 times sees only whole PNGs."""
    from servolab.hardware.monitor import LivePlot, save_png

    png, view, seen, done = tmp_path / "x.png", LivePlot(), [], threading.Event()

    def poll():
        while not done.is_set():
            try:
                seen.append(png.read_bytes())
            except FileNotFoundError:
                pass
            time.sleep(0.001)

    reader = threading.Thread(target=poll)
    reader.start()
    try:
        for _ in range(8):
            save_png(view.fig, png)
    finally:
        done.set()
        reader.join()
    import matplotlib.pyplot as plt

    plt.close(view.fig)
    assert seen and all(_png_complete(c) for c in seen)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.png"]  # no temporary left


# -- item 4: a non-finite command without the guard -----------------------------------
def test_a_non_finite_command_without_the_guard_is_exit_7_with_statistics(
    tmp_path, monkeypatch, capsys
):
    from servolab.engines.digital import DiscreteController

    calls, real = [], DiscreteController.step

    def nan_at_40(self, *a, **k):
        calls.append(1)
        return math.nan if len(calls) == 40 else real(self, *a, **k)

    monkeypatch.setattr(DiscreteController, "step", nan_at_40)
    log, js = tmp_path / "nan.csv", tmp_path / "nan.json"
    with Emulator() as emu:
        code = commands.main(
            ["run", "exp-1", "--law", "pid", "--device", emu.url, "--duration", "5",
             "--log", str(log), "--json", str(js), "--no-guard", "--quiet",
             "--watchdog-ms", str(CALM_WATCHDOG_MS)]
        )  # fmt: skip
        assert not emu.firmware.armed and emu.firmware.output_mv == 0
    out, err = capsys.readouterr()
    assert code == commands.EXIT_CONTROLLER == 7, err
    (line,) = err.strip().splitlines()
    assert "non-finite command u = nan" in line and "exit 7" in line
    assert "samples" in out and "late commands" in out  # the statistics
    summary = json.loads(js.read_text())
    frame = read_log(log)
    assert summary["exit_code"] == 7 and summary["samples"] == len(frame)
    assert frame["answered"].iloc[-1] == 0 and np.isnan(frame["u"].iloc[-1])
    assert np.isfinite(frame["q_ref"].iloc[-1])  # the failing sample, logged whole


# -- item 5: the watchdog cap ---------------------------------------------------------
def test_a_device_default_watchdog_over_the_cap_needs_the_flag(tmp_path):
    """A device whose default watchdog is 5 s (``kill -9`` of the host left -88 mV on the
    motor for 9.97 s with 10 s) is refused before arming unless allowed."""
    with Emulator(watchdog_ms=5000) as emu:
        with pytest.raises(ValueError, match="device default watchdog=5000: at most 1000 ms"):
            run("exp-1", "pid", emu.url, 0.2)
        assert emu.firmware.arms == 0
        stats = run("exp-1", "pid", emu.url, 0.2, allow_long_watchdog=True)
    assert stats.samples == 21 and emu.firmware.arms == 1


# -- item 6: one run per serial port --------------------------------------------------
def test_a_second_run_on_the_same_port_is_refused(tmp_path, capsys):
    from servolab.hardware.lab_errors import PortBusy

    emu = Emulator()
    emu.open_pty()
    emu.start()
    try:
        with Rig(emu.url) as first:
            with pytest.raises(PortBusy, match="is in use"):
                Rig(emu.url).open()
            code = commands.main(["run", "exp-1", "--device", emu.url, "--quiet"])
            (line,) = capsys.readouterr().err.strip().splitlines()
            assert first.read().seq >= 0  # the first host still has the device
    finally:
        emu.stop()
    assert code == commands.EXIT_PORT_BUSY == 9 and "exit 9: port in use" in line


# -- item 7: a failed connect keeps the earlier log -----------------------------------
def test_a_failed_connect_keeps_an_earlier_log(tmp_path, capsys):
    log = tmp_path / "earlier.csv"
    log.write_text("t,seq\n0.0,1\n")
    ls = socket.socket()
    ls.bind(("127.0.0.1", 0))
    port = ls.getsockname()[1]
    ls.close()  # nobody listens there
    code = commands.main(
        ["run", "exp-1", "--device", f"socket://127.0.0.1:{port}", "--log", str(log), "--quiet"]
    )
    assert code == commands.EXIT_DEVICE and log.read_text() == "t,seq\n0.0,1\n"


# -- item 8: the baud rate, and a board that sends garbage ----------------------------
def test_baud_option_and_a_hint_when_bytes_come_but_none_parse(capsys):
    from servolab.hardware import driver

    a = commands.build_parser().parse_args(["run", "exp-1", "--device", "x", "--baud", "115200"])
    assert a.baud == 115200 and driver.DEFAULT_BAUDRATE == 1_000_000
    assert commands.main(["run", "exp-1", "--device", "x", "--baud", "7"]) == 2
    assert "baud='7'" in capsys.readouterr().err
    ls = socket.socket()
    ls.bind(("127.0.0.1", 0))
    ls.listen(1)
    done = threading.Event()

    def garbage():  # what a wrong baud rate makes of frames: bytes, no valid frame
        conn, _ = ls.accept()
        rng = np.random.default_rng(1)
        while not done.is_set():
            try:
                conn.sendall(bytes(rng.integers(1, 256, 30, dtype=np.uint8)) + b"\x00")
            except OSError:
                break
            time.sleep(0.01)
        conn.close()

    th = threading.Thread(target=garbage)
    th.start()
    try:
        with pytest.raises(DeviceError, match="bytes arrived but none parsed .*baud"):
            Rig(f"socket://127.0.0.1:{ls.getsockname()[1]}", hello_timeout=0.5).open()
    finally:
        done.set()
        th.join()
        ls.close()


# -- item 10: 30 Hz devices start, their default watchdog is two periods rounded up ---
def test_30_hz_devices_start_with_a_67_ms_default_watchdog():
    from tests.support.firmware_devices import start

    emu = Emulator(rate_hz=30)
    assert emu.firmware.default_watchdog_ms == 67
    assert Emulator().firmware.default_watchdog_ms == 50  # 100 Hz: the 50 ms default
    dev = start("c-host", extra=("--rate-hz", "30"))
    try:
        with Rig(dev.url) as rig:
            assert rig.info.watchdog_ms == 67 and rig.info.period_us == 33333
    finally:
        dev.stop()


# -- item 11: every received sample in the log, at a normal end too ------------------
def test_a_normal_end_logs_every_sample_received(tmp_path):
    got = []
    with hardware.setup(connected=False, speedup=math.inf) as rig:
        real = rig.read_all

        def recording():
            batch = real()
            got.extend(s.seq for s in batch)
            return batch

        rig.read_all = recording
        stats = run("exp-1", "pid", rig, 1.0, tmp_path / "end.csv")
    log = read_log(tmp_path / "end.csv")
    first = got.index(log["seq"].iloc[0])
    assert list(log["seq"]) == got[first:]  # the samples read after the first armed one
    assert stats.samples == len(log) == 101 and log.index[-1] == pytest.approx(1.0)


# -- item 12: servolab monitor checks what it is given --------------------------------
@pytest.mark.parametrize(
    "kind, expect",
    [
        ("folder", "is a directory"),
        ("json", "not a servolab run log"),
        ("dead-pid", "--pid 999999: no such process"),
    ],
)
def test_monitor_refuses_bad_input_in_one_line(tmp_path, kind, expect, capsys):
    (tmp_path / "x.json").write_text(json.dumps({"samples": 3}))
    argv = {
        "folder": [str(tmp_path)],
        "json": [str(tmp_path / "x.json")],
        "dead-pid": [str(tmp_path / "missing.csv"), "--pid", "999999"],
    }[kind]
    assert commands.main(["monitor", *argv, "--png", str(tmp_path / "m.png")]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert expect in line


def test_monitor_without_pid_does_not_wait_forever(tmp_path):
    """A log that never appears: exit 2 after --idle; a finished log: drawn, exit 0 once
    it stopped growing (it used to wait for ever)."""
    done = tmp_path / "done.csv"
    with hardware.setup(connected=False, speedup=math.inf) as rig:
        run("exp-1", "pid", rig, 0.2, done)
    cli = [sys.executable, "-m", "servolab.hardware", "monitor", "--idle", "0.5"]
    missing = subprocess.run(
        [*cli, str(tmp_path / "none.csv")], capture_output=True, text=True, timeout=120
    )
    assert missing.returncode == 2 and "no run log" in missing.stderr
    png = tmp_path / "done.png"
    drawn = subprocess.run(
        [*cli, str(done), "--png", str(png)], capture_output=True, text=True, timeout=120
    )
    assert drawn.returncode == 0, drawn.stderr
    assert _png_complete(png.read_bytes())


# -- item 13: the device's error counters in the run's statistics ---------------------
def test_the_run_prints_the_device_counters(tmp_path):
    """After the safe stop ``servolab run`` asks STATUS and prints COUNTERS (lost encoder
    steps, dropped bytes, tick overruns, trips); a device without STATUS (optional in
    version 2): "not reported", the run unaffected."""
    with hardware.setup(connected=False, speedup=math.inf) as rig:
        real = rig.read_all

        def losing_steps():  # in the session (a HELLO starts the counts): 7 lost steps
            rig.emulator.firmware.counts["encoder_errors"] = 7
            return real()

        rig.read_all = losing_steps
        stats = run("exp-1", "pid", rig, 0.2)
    assert stats.device_counters == {
        "encoder_errors": 7, "rx_dropped": 0, "tx_dropped": 0, "tick_overruns": 0,
        "watchdog_trips": 0,
    }  # fmt: skip
    assert "lost encoder steps 7" in stats.report()
    assert stats.summary()["device_counters"]["encoder_errors"] == 7
    dev = _FakeDevice(good=100)
    with Rig(dev.url, port=dev) as rig:
        stats = run("exp-1", "pid", rig, 0.2)
    assert stats.device_counters is None and "not reported" in stats.report()
