"""The driver against the emulator: units, limits, safe stop, and the faults of the issue.

The emulator runs in a background thread here (fault injection needs its internals);
``test_runner.py`` runs it as a separate process, as a user would.
"""

from __future__ import annotations

import math
import socket
import time

import pytest
from tests.support.hardware_timing import CALM_WATCHDOG_MS, MARGIN

from servolab import hardware
from servolab.hardware import DeviceError, Emulator, Faults, LinkLost, Rig, WatchdogTripped
from servolab.hardware import protocol as pr
from servolab.hardware.virtual_port import VirtualPort


def _wait_for(condition, timeout: float = 2.0) -> None:
    t0 = time.perf_counter()
    while not condition():
        assert time.perf_counter() - t0 < timeout, "condition not reached"
        time.sleep(0.005)


@pytest.fixture
def emu():
    e = Emulator().start()
    yield e
    e.stop()


def test_units_limits_and_flags():
    """On the faster-than-real-time rig: both commands of a sample reach the device
    before its next tick (in real time a loaded machine could split them across one)."""
    with hardware.setup(connected=False, speedup=math.inf) as rig:
        assert "10000 counts/rev" in rig.describe() and "50 ms" in rig.describe()
        assert rig.rad_per_count == pytest.approx(2 * math.pi / 10000)
        assert rig.u_limit == 10.0 and rig.period == pytest.approx(0.01)
        rig.arm(watchdog_ms=CALM_WATCHDOG_MS)
        s = rig.read()
        assert rig.write(50.0, s.seq) == 10.0  # clamped by the host
        rig._send(pr.Command(s.seq, 20000).frame())  # and by the device, whatever it gets
        s = rig.read()
        assert s.u_applied == 10.0 and s.saturated and s.armed
        assert rig.write(-1.2345, s.seq) == pytest.approx(-1.2345, abs=5e-4)  # 1 mV steps
        for _ in range(20):
            s = rig.read()
            rig.write(3.0, s.seq)
        assert s.q == pytest.approx(s.count * rig.rad_per_count)
        assert s.q > 0.01 and s.qdot > 0.5  # it turns, and the speed says so
        with pytest.raises(ValueError, match="finite"):
            rig.write(math.nan)


def test_safe_stop_on_exception_and_ctrl_c(emu):
    for exc in (RuntimeError("boom"), KeyboardInterrupt()):
        with pytest.raises(type(exc)), Rig(emu.url) as rig:
            rig.arm(watchdog_ms=CALM_WATCHDOG_MS)
            for _ in range(5):
                rig.write(4.0, rig.read().seq)
            _wait_for(lambda: emu.firmware.output == 4.0)
            raise exc
        assert not rig.is_open
        _wait_for(lambda: not emu.firmware.armed and emu.firmware.output == 0.0)
        assert not emu.firmware.tripped  # a clean disarm, not the watchdog


def test_link_lost_when_the_device_stops_talking(emu):
    with Rig(emu.url) as rig:
        rig.arm(watchdog_ms=CALM_WATCHDOG_MS)
        for _ in range(10):
            rig.write(0.5, rig.read().seq)
        emu.faults.mute = True
        t0 = time.perf_counter()
        with pytest.raises(LinkLost, match="no telemetry") as info:
            while True:
                rig.write(0.5, rig.read().seq)
        waited = time.perf_counter() - t0
        assert "200 ms" in str(info.value)  # it says what the timeout is
        assert rig.link_timeout <= waited < rig.link_timeout + rig.period + MARGIN


def test_corrupted_truncated_and_garbage_telemetry_is_dropped():
    """On the faster-than-real-time rig (the same firmware and fault injection; in real
    time a loaded machine adds samples the emulator skipped to the gaps)."""
    faults = Faults(corrupt=0.08, truncate=0.05, garbage=0.05, seed=3)
    emu = Emulator(faults=faults, record=True)
    with hardware.EmulatedRig(emu, VirtualPort(emu)).open() as rig:
        # a command answers each sample that arrives; five lost in a row (p ~ 2e-4 per
        # sample here) would trip the 50 ms watchdog, which has tests of its own
        rig.arm(watchdog_ms=CALM_WATCHDOG_MS)
        got = []
        for _ in range(250):
            s = rig.read(latest=False)
            rig.write(1.0, s.seq)
            got.append(s)
        meant = {m.seq: m for m in emu.sent}
        for s in got:  # whatever the host accepted is exactly what the device meant
            m = meant[s.seq]
            assert (s.count, s.flags, round(s.u_applied * 1000)) == (m.count, m.flags, m.applied_mv)
        c = rig.counters()
        injected = sum(emu.injected.values())
        assert injected > 20 and min(emu.injected.values()) > 0
        assert c["bad_cobs"] + c["bad_crc"] > 10 and c["bad_crc"] > 0 and c["bad_cobs"] > 0
        # each damaged frame is a gap, never data (a garbage prefix that happens to end in
        # 0x00, or two faults on one frame, cost fewer samples than faults)
        assert 0.7 * injected <= c["missed"] <= injected


def test_corrupted_truncated_and_garbage_commands_are_dropped(emu):
    with Rig(emu.url) as rig:
        rig.arm(watchdog_ms=CALM_WATCHDOG_MS)
        s = rig.read()
        rig.write(2.0, s.seq)
        _wait_for(lambda: emu.firmware.output == 2.0)
        payload = pr.Command(s.seq, -7000).payload()
        bad_crc = pr.cobs_encode(payload + (pr.crc16(payload) ^ 0x8000).to_bytes(2, "big"))
        rig._send(bad_crc + b"\x00")  # CRC error
        rig._send(pr.Command(s.seq, -7000).frame()[:4] + b"\x00")  # truncated
        rig._send(b"\x13\x37\xfe\xed\x00")  # garbage
        rig._send(pr.encode_frame(b"\x66\x01\x02"))  # unknown type
        for _ in range(5):
            s = rig.read()
        assert emu.firmware.output == 2.0 and s.u_applied == 2.0 and s.armed
        # the truncation ends on a COBS block boundary: it decodes, and fails the CRC
        assert s.device_errors == {"cobs": 1, "crc": 2, "type": 1}
        rig.write(-1.0, s.seq)  # the link still works
        _wait_for(lambda: emu.firmware.output == -1.0)


def test_watchdog_trips_when_the_host_stops_commanding(emu):
    with Rig(emu.url) as rig:
        rig.arm()
        for _ in range(20):
            last = rig.read()
            rig.write(1.5, last.seq)
        stopped = time.perf_counter()
        with pytest.raises(WatchdogTripped, match="no valid command for more than 50 ms") as info:
            while True:
                trip = rig.read()
        reported = time.perf_counter() - stopped
        s = rig.last
        assert s.tripped and not s.armed and s.u_applied == 0.0
        assert "zero" in str(info.value)
        # Device time: the last command arrived after sample `last` (within a period),
        # the trip is at the first tick more than 50 ms after it.
        dt = s.t - last.t
        assert 0.050 < dt <= 0.050 + 2 * rig.period + 1e-6 + MARGIN / 3
        assert reported <= 0.050 + rig.period + MARGIN
        assert trip.seq < s.seq  # samples before the trip were still delivered
        # it stays safe until re-armed, then works again
        s = rig.read()
        assert s.tripped and s.u_applied == 0.0
        rig.arm()
        s = rig.read()
        rig.write(0.7, s.seq)
        s = rig.read()
        assert s.armed and not s.tripped and s.u_applied == pytest.approx(0.7)


def test_a_version_1_device_is_refused_with_both_versions_named(emu):
    """A v1 device answers a v2 HELLO with a v1 INFO (same layout): the host stops."""
    info = emu.firmware.info()
    emu.firmware.info = lambda: pr.Info(1, *list(info.__dict__.values())[1:])
    with pytest.raises(DeviceError, match="device speaks protocol 1, this host speaks 2"):
        Rig(emu.url).open()
    assert not emu.firmware.armed


def test_no_device_there():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(DeviceError, match="cannot open"):
        Rig(f"socket://127.0.0.1:{port}").open()
    with pytest.raises(DeviceError, match="cannot open"):
        Rig("/dev/does-not-exist-servolab").open()


def test_a_device_that_never_answers_hello(emu):
    emu.faults.deaf = True
    t0 = time.perf_counter()
    with pytest.raises(DeviceError, match="no INFO answer"):
        Rig(emu.url, hello_timeout=0.3).open()
    assert time.perf_counter() - t0 < 0.3 + 0.3 + MARGIN  # pyserial's socket close sleeps 0.3 s


def test_setup_emulated_and_connected():
    with hardware.setup(connected=False) as rig:
        assert isinstance(rig, hardware.EmulatedRig) and rig.is_open
        assert rig.read().seq >= 0
        emu = rig.emulator
    assert not rig.is_open
    _wait_for(lambda: not emu._thread.is_alive())
    with pytest.raises(DeviceError, match="url"):
        hardware.setup(connected=True)
    with Emulator() as other, hardware.setup(connected=True, url=other.url) as rig:
        assert type(rig) is Rig and rig.read().seq >= 0
