"""The emulated turntable: firmware logic (explicit times), the plant, the transports."""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq
from tests.support.hardware_timing import CALM_WATCHDOG_MS

import servolab as sl
from servolab.hardware import Emulator, Rig
from servolab.hardware import protocol as pr
from servolab.hardware.emulated_firmware import Firmware
from servolab.hardware.emulated_plant import EmulatedPlant

T = 0.01


def _telemetry(frame: bytes) -> pr.Telemetry:
    msg = pr.decode(frame[:-1])
    assert isinstance(msg, pr.Telemetry)
    return msg


def _wait_for(condition, timeout: float = 2.0) -> None:
    t0 = time.perf_counter()
    while not condition():
        assert time.perf_counter() - t0 < timeout, "condition not reached"
        time.sleep(0.005)


def _armed_firmware(watchdog_ms: int = 50) -> Firmware:
    fw = Firmware(period=T, watchdog_ms=watchdog_ms)
    (info,) = fw.receive(pr.Hello().frame(), 0.0)
    assert pr.decode(info[:-1]) == fw.info()
    fw.receive(pr.Arm().frame(), 0.0)
    assert fw.armed
    return fw


# -- firmware -------------------------------------------------------------------------
def test_hello_info_and_handshake():
    fw = Firmware(period=0.004, counts_per_rev=4096, u_limit=12.0, watchdog_ms=80)
    (reply,) = fw.receive(b"\x00" + pr.Hello().frame(), 0.0)
    info = pr.decode(reply[:-1])
    assert info == pr.Info(
        pr.PROTOCOL_VERSION, 4000, 4096, 12000, 80, b"servolab-emu".ljust(16, b"\0")
    )
    assert info.device_name == "servolab-emu"
    assert fw.handshake and not fw.armed
    m = _telemetry(fw.tick(0.0, 5))
    assert m.flags == pr.FLAG_HANDSHAKE and m.count == 5 and m.cmd_seq == 0


def test_arm_needs_a_handshake_with_the_same_version():
    fw = Firmware()
    fw.receive(pr.Arm().frame(), 0.0)
    assert not fw.armed
    (reply,) = fw.receive(pr.Hello(version=pr.PROTOCOL_VERSION + 1).frame(), 0.0)
    assert pr.decode(reply[:-1]).version == pr.PROTOCOL_VERSION  # the device says its own
    fw.receive(pr.Arm().frame(), 0.0)
    assert not fw.armed and not fw.handshake
    assert _telemetry(fw.tick(0.0, 0)).flags == pr.FLAG_ARM_REJECTED


def test_command_is_applied_at_the_next_tick_and_clamped():
    fw = _armed_firmware()
    m0 = _telemetry(fw.tick(0.0, 0))
    assert m0.flags & pr.FLAG_ARMED and m0.applied_mv == 0
    fw.receive(pr.Command(m0.seq, 2500).frame(), 0.002)
    assert fw.output == 0.0  # not before the tick
    m1 = _telemetry(fw.tick(T, 0))
    assert (m1.applied_mv, m1.cmd_seq, m1.seq) == (2500, m0.seq, m0.seq + 1)
    assert m1.flags & pr.FLAG_COMMAND and not m0.flags & pr.FLAG_COMMAND
    m2 = _telemetry(fw.tick(2 * T, 0))  # no new command: hold
    assert (m2.applied_mv, m2.cmd_seq) == (2500, m0.seq)
    fw.receive(pr.Command(m2.seq, -25000).frame(), 2 * T + 0.001)
    m3 = _telemetry(fw.tick(3 * T, 0))
    assert m3.applied_mv == -10000 and m3.flags & pr.FLAG_SATURATED
    fw.receive(pr.Command(m3.seq, 1).frame() + pr.Command(m3.seq, 7).frame(), 3 * T + 0.001)
    assert _telemetry(fw.tick(4 * T, 0)).applied_mv == 7  # the latest wins


def test_commands_are_ignored_unless_armed():
    fw = Firmware()
    fw.receive(pr.Hello().frame(), 0.0)
    fw.receive(pr.Command(0, 3000).frame(), 0.001)
    m = _telemetry(fw.tick(T, 0))
    assert m.applied_mv == 0 and m.cmd_seq == 0 and not m.flags & pr.FLAG_COMMAND
    assert (m.bad_cobs, m.bad_crc, m.bad_type) == (0, 0, 0)  # not an error either


def test_watchdog_trips_and_stays_safe_until_rearmed():
    fw = _armed_firmware(watchdog_ms=50)
    fw.receive(pr.Command(0, 4000).frame(), 0.005)  # last command at 5 ms
    ticks = {}
    for k in range(1, 10):
        ticks[k] = _telemetry(fw.tick(k * T, 0))
    tripped = [k for k, m in ticks.items() if m.flags & pr.FLAG_WATCHDOG_TRIPPED]
    assert tripped[0] == 6  # 60 ms - 5 ms = 55 ms > 50 ms; at 50 ms it was 45 ms
    assert all(ticks[k].applied_mv == 4000 for k in range(1, 6))
    assert all(ticks[k].applied_mv == 0 and not ticks[k].flags & pr.FLAG_ARMED for k in tripped)
    fw.receive(pr.Command(9, 4000).frame(), 0.095)  # a late command does not re-arm
    m = _telemetry(fw.tick(0.1, 0))
    assert m.applied_mv == 0 and m.flags & pr.FLAG_WATCHDOG_TRIPPED
    fw.receive(pr.Arm(30).frame(), 0.101)
    m = _telemetry(fw.tick(0.11, 0))
    assert m.flags & pr.FLAG_ARMED and not m.flags & pr.FLAG_WATCHDOG_TRIPPED
    assert fw.watchdog_ms == 30
    fw.receive(pr.Command(m.seq, 1000).frame(), 0.112)
    assert _telemetry(fw.tick(0.12, 0)).applied_mv == 1000


@settings(max_examples=60, deadline=None)
@given(st.integers(20, 200), st.lists(st.floats(0.0, 0.03), min_size=1, max_size=20))
def test_watchdog_bound(watchdog_ms, gaps):
    """The output is zero at most watchdog + one period after the last valid command, and
    never while commands keep arriving faster than the watchdog."""
    fw = _armed_firmware(watchdog_ms)
    now, k, last_cmd = 0.0, 0, 0.0
    for gap in gaps:  # commands at arbitrary times, ticks every T in between
        target = now + gap
        while (k + 1) * T <= target:
            k += 1
            m = _telemetry(fw.tick(k * T, 0))
            assert bool(m.flags & pr.FLAG_WATCHDOG_TRIPPED) == (
                k * T - last_cmd > watchdog_ms / 1000
            )
            if m.flags & pr.FLAG_WATCHDOG_TRIPPED:
                return
        now = target
        fw.receive(pr.Command(k, 100).frame(), now)
        last_cmd = now
    trip = None
    while trip is None:
        k += 1
        if _telemetry(fw.tick(k * T, 0)).flags & pr.FLAG_WATCHDOG_TRIPPED:
            trip = k * T
    assert watchdog_ms / 1000 < trip - last_cmd <= watchdog_ms / 1000 + T + 1e-12


def test_bad_frames_are_counted_and_never_acted_on():
    fw = _armed_firmware()
    good = pr.Command(0, 1500)
    fw.receive(good.frame(), 0.001)
    assert _telemetry(fw.tick(T, 0)).applied_mv == 1500
    payload = pr.Command(1, -9000).payload()
    bad_crc = pr.cobs_encode(payload + ((pr.crc16(payload) ^ 0x0100).to_bytes(2, "big")))
    stream = (
        bad_crc
        + b"\x00"  # CRC error
        + pr.Command(1, -9000).frame()[:5]
        + b"\x00"  # truncated: COBS error
        + b"\xff\x13\x37\x00"  # garbage: COBS error
        + pr.encode_frame(b"\x42\x00\x00")  # unknown type: type error
        + pr.Telemetry().frame()  # device-to-host type
        + pr.encode_frame(pr.Disarm().payload() + b"\x01")
    )  # wrong length
    fw.receive(stream, 0.012)
    m = _telemetry(fw.tick(2 * T, 0))
    assert m.applied_mv == 1500 and m.flags & pr.FLAG_ARMED  # nothing of it applied
    assert (m.bad_cobs, m.bad_crc, m.bad_type) == (2, 1, 3)


def test_telemetry_clock_and_sequence():
    fw = _armed_firmware()
    msgs = [_telemetry(fw.tick(k * T + 5.0, k)) for k in range(5)]
    assert [m.seq for m in msgs] == list(range(5))
    assert [m.time_us for m in msgs] == [int(round((k * T + 5.0) * 1e6)) for k in range(5)]
    assert [m.count for m in msgs] == list(range(5))


# -- plant ----------------------------------------------------------------------------
def test_plant_encoder_counts():
    sc = sl.scenarios.get("exp-1")
    plant = EmulatedPlant(sc)
    assert plant.counts_per_rev == 10000
    plant.x[0] = 1.0
    assert plant.count() == round(1.0 / (2 * math.pi / 10000))
    plant.x[0] = -0.5 * plant.resolution + 1e-12
    assert plant.count() == 0
    plant.reset()
    assert plant.count() == 0 and plant.x[1] == 0.0


def test_plant_steady_speed_matches_the_model():
    """Constant 3 V (no ripple): the speed settles where K1 u = K2 v + Tl + Tf(v)."""
    sc = sl.scenarios.get("exp-1", ripple_amplitude=0.0)
    plant = EmulatedPlant(sc)
    for _ in range(1500):  # 15 s, 40 time constants J / (K2 + B)
        plant.step(3.0, T)
    k1, k2 = sc.KT / sc.Ra, sc.KT * sc.KE / sc.Ra

    def balance(v):
        tf = (sc.Tc + (sc.Ts - sc.Tc) * math.exp(-((v / sc.vs) ** 2))) + sc.B * v
        return k1 * 3.0 - k2 * v - sc.Tl - tf

    assert plant.x[1] == pytest.approx(brentq(balance, 0.01, 100.0), rel=1e-6)


def test_plant_ripple_and_voltage_limit():
    sc = sl.scenarios.get("exp-1")
    a, b = EmulatedPlant(sc), EmulatedPlant(sc.replace(ripple_amplitude=0.0))
    c = EmulatedPlant(sc)
    for _ in range(100):
        a.step(2.0, T)
        b.step(2.0, T)
        c.step(200.0, T)
    assert a.x[0] != pytest.approx(b.x[0], rel=1e-6)  # the ripple torque acts
    d = EmulatedPlant(sc)
    for _ in range(100):
        d.step(sc.u_limit, T)
    np.testing.assert_allclose(c.x, d.x)  # the plant never sees more than u_limit


# -- the real-time emulator -----------------------------------------------------------
def test_emulator_streams_at_its_rate_and_serves_one_host_at_a_time():
    with Emulator(rate_hz=200.0) as emu, Rig(emu.url) as rig:
        assert rig.period == pytest.approx(0.005)
        samples = [rig.read(latest=False) for _ in range(40)]
        dts = np.diff([s.t for s in samples])
        np.testing.assert_allclose(dts, 0.005, atol=1e-6)  # device time, not host time
        np.testing.assert_array_equal(np.diff([s.seq for s in samples]), 1)
        other = socket.create_connection(emu.address, timeout=2.0)
        other.settimeout(2.0)
        assert other.recv(100) == b""  # closed at once: busy
        other.close()
        rig.read()
        assert emu.rejected == 1


def test_emulator_outlives_a_host_that_disconnects():
    with Emulator() as emu:
        for _ in range(3):
            with Rig(emu.url) as rig:
                rig.arm(watchdog_ms=CALM_WATCHDOG_MS)
                s = rig.read()
                rig.write(1.0, s.seq)
                assert rig.read().u_applied == pytest.approx(1.0)
            sock = socket.socket()  # a host that vanishes without a word
            sock.connect(emu.address)
            sock.close()
        with Rig(emu.url) as rig:
            s = rig.read()
            assert not s.armed and s.u_applied == 0.0
        assert emu.sessions == 7


def test_emulator_over_a_pty():
    emu = Emulator()
    path = emu.open_pty()
    assert path.startswith("/dev/")
    emu.start()
    try:
        for _ in range(2):  # a second host on the same device after the first closed it
            with Rig(path) as rig:
                assert rig.url == path
                rig.arm(watchdog_ms=CALM_WATCHDOG_MS)
                s = rig.read()
                rig.write(-0.5, s.seq)
                t0 = time.perf_counter()
                while rig.read().u_applied != -0.5:
                    assert time.perf_counter() - t0 < 1.0
                assert rig.counters()["bad_crc"] == 0
            _wait_for(lambda: not emu.firmware.armed)  # the safe stop reached the device
    finally:
        emu.stop()


def test_emulator_homes_the_table_on_hello():
    with Emulator() as emu, Rig(emu.url) as rig:
        rig.arm(watchdog_ms=CALM_WATCHDOG_MS)
        for _ in range(30):
            s = rig.read()
            rig.write(5.0, s.seq)
        assert abs(rig.read().q) > 0.05
        rig.handshake()
        assert abs(rig.read().q) < 0.01


def test_emulator_validates_its_rate():
    for bad in (0.0, -1.0, math.nan, 1001.0):
        with pytest.raises(ValueError, match=r"rate_hz=.*1\.\.1000"):
            Emulator(rate_hz=bad)


# -- catching up after the emulator's own stall (explicit times, no I/O) ---------------
def _paced_emulator() -> Emulator:
    emu = Emulator(rate_hz=1 / T)
    emu.firmware.receive(pr.Hello().frame(), 0.0)
    emu.firmware.receive(pr.Arm().frame(), 0.0)
    return emu


def _tick_at(emu: Emulator, now: float) -> pr.Telemetry:
    assert emu._tick_due(now, now)
    return _telemetry(emu.firmware.tick(now, 0))


def test_on_schedule_an_unanswered_tick_runs_at_its_time():
    emu = _paced_emulator()
    _tick_at(emu, 0.0)
    # a period later, no command yet: the host is late, the device does not wait for it
    assert emu._tick_due(T, T + 0.1 * T)
    m1 = _telemetry(emu.firmware.tick(T, 0))
    assert not m1.flags & pr.FLAG_COMMAND


def test_after_a_stall_the_next_tick_waits_for_the_answer_then_the_gate():
    from servolab.hardware.emulator import CATCH_UP_GATE

    emu = _paced_emulator()
    m0 = _tick_at(emu, 0.0)
    now = T + 3 * T  # the emulator was descheduled for three periods
    assert not emu._tick_due(T, now)  # sample 0 is not answered: wait
    assert 0 < emu._wait(T, now) <= CATCH_UP_GATE * T
    emu.firmware.receive(pr.Command(m0.seq, 1500).frame(), now + 1e-4)
    assert emu._tick_due(T, now + 2e-4)  # answered: go at once
    m1 = _telemetry(emu.firmware.tick(T, 0))
    assert (m1.cmd_seq, m1.applied_mv) == (m0.seq, 1500)  # not late
    # the next overdue tick comes right after: it waits again, but no longer than the gate
    t = now + 3e-4
    assert not emu._tick_due(2 * T, t)
    assert not emu._tick_due(2 * T, t + 0.9 * CATCH_UP_GATE * T)
    assert emu._tick_due(2 * T, t + 1.01 * CATCH_UP_GATE * T)  # a host that never answers


def test_a_select_that_wakes_late_counts_as_a_stall(monkeypatch):
    import select

    from servolab.hardware import emulator as em
    from servolab.hardware.emulator import CATCH_UP_SLACK

    emu = _paced_emulator()
    _tick_at(emu, 0.0)
    real = select.select
    # the emulator's clock, moved by the select below only: a loaded machine that wakes
    # a real sleep late cannot make the prompt wake-up look like a stall
    clock = {"now": 1000.0}
    oversleep = {"s": 0.1 * CATCH_UP_SLACK * T}  # late, but within the slack

    def descheduled(r, w, x, timeout):
        clock["now"] += timeout + oversleep["s"]
        return real(r, w, x, 0)

    monkeypatch.setattr(em.time, "perf_counter", lambda: clock["now"])
    monkeypatch.setattr(select, "select", descheduled)
    next_tick = clock["now"] + 0.2 * T
    emu._select([], next_tick)  # woke in time
    assert not emu._stalled and emu._stalled_for == 0.0
    oversleep["s"] = 2 * CATCH_UP_SLACK * T
    emu._select([], clock["now"] + 0.2 * T)
    assert emu._stalled  # so the next tick waits for the answer, even if on time
    assert not emu._tick_due(next_tick, next_tick)


def test_the_watchdog_does_not_count_the_emulators_own_stall(monkeypatch):
    """The watchdog's clock is wall time less the emulator's stalls: a host that answers
    promptly once both run again is not tripped, one that stays silent is."""
    import select

    emu = _paced_emulator()
    real = select.select

    def descheduled(r, w, x, timeout):  # the emulator oversleeps by 80 ms (> 50 ms)
        time.sleep(timeout + 0.08)
        return real(r, w, x, 0)

    t0 = time.perf_counter()
    emu.firmware.receive(pr.Arm().frame(), emu._watchdog_clock(t0))
    emu._tick(0.0)
    monkeypatch.setattr(select, "select", descheduled)
    emu._select([], time.perf_counter())
    monkeypatch.setattr(select, "select", real)
    wall = time.perf_counter() - t0
    assert 0.08 <= emu._stalled_for < wall
    assert emu._watchdog_clock(t0) < wall - 0.075
    emu.firmware.receive(pr.Command(0, 900).frame(), emu._watchdog_clock(t0))
    m1 = _telemetry(emu._tick(time.perf_counter() - t0))  # a tick due now
    assert m1.applied_mv == 900 and not m1.flags & pr.FLAG_WATCHDOG_TRIPPED
    time.sleep(0.06)  # now the host is silent while the emulator runs: that counts
    m2 = _telemetry(emu._tick(time.perf_counter() - t0))
    assert m2.flags & pr.FLAG_WATCHDOG_TRIPPED


def test_a_tick_run_late_is_judged_by_the_watchdog_at_its_own_time():
    """A tick due less than 50 ms after the last command does not trip, however late the
    emulator runs it (a device's tick runs on its timer); the next, due more than 50 ms
    after, does. Judged at the time it ran, the first tripped: the conformance test's trip
    a sample early on a loaded machine."""
    emu = _paced_emulator()
    t0 = time.perf_counter() - 1.0
    emu.firmware.receive(pr.Arm().frame(), emu._watchdog_clock(t0))
    emu._tick(emu._watchdog_clock(t0))  # sample 0, on time
    stamp = emu._watchdog_clock(t0)
    emu.firmware.receive(pr.Command(0, 900).frame(), stamp)  # 5 ms after sample 0, say
    due = stamp + 0.045  # sample 5: 45 ms after the command
    time.sleep(0.06)  # this process runs it 15 ms late (no stall noted)
    late = _telemetry(emu._tick(due))
    assert late.applied_mv == 900 and not late.flags & pr.FLAG_WATCHDOG_TRIPPED
    assert _telemetry(emu._tick(due + T)).flags & pr.FLAG_WATCHDOG_TRIPPED
