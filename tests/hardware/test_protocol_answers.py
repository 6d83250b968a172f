"""Protocol version 2: one test per observable answer of docs/protocol.md (sections 5-8,
10 and 13), on the emulator's firmware with explicit times and on the host driver."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from servolab.hardware import DeviceError, Emulator, Rig, WatchdogTripped, read_log, run
from servolab.hardware import protocol as pr
from servolab.hardware.emulated_firmware import Firmware
from servolab.hardware.virtual_port import VirtualPort

T = 0.01


def _tm(frame: bytes) -> pr.Telemetry:
    msg = pr.decode(frame[:-1])
    assert isinstance(msg, pr.Telemetry)
    return msg


def _hello(fw: Firmware, now: float = 0.0, version: int = pr.PROTOCOL_VERSION) -> pr.Info:
    (reply,) = fw.receive(pr.Hello(version).frame(), now)
    return pr.decode(reply[:-1])


def _armed(watchdog_ms: int = 0, **kw) -> Firmware:
    fw = Firmware(period=T, **kw)
    _hello(fw)
    fw.receive(pr.Arm(watchdog_ms).frame(), 0.0)
    assert fw.armed
    return fw


# -- section 1 / 5: telemetry from power-on, seq never reset by a session ---------------
def test_telemetry_streams_before_any_hello():
    fw = Firmware(period=T, seq_start=7)
    m = _tm(fw.tick(0.0, 3))
    assert (m.seq, m.flags, m.cmd_seq, m.count) == (7, 0, 0, 3)  # no HANDSHAKE yet


def test_the_emulator_streams_to_a_host_that_sent_nothing():
    with Emulator() as emu, socket.create_connection(emu.address, timeout=2.0) as sock:
        data = b""
        while data.count(b"\x00") < 3:
            data += sock.recv(4096)
        frames = [f for f in data.split(b"\x00")[:-1] if f]
        msgs = [pr.decode(f) for f in frames[1:]]  # the first may be cut (none here, but)
        assert all(isinstance(m, pr.Telemetry) and m.flags == 0 for m in msgs)


def test_the_driver_sets_tcp_nodelay():
    with Emulator() as emu, Rig(emu.url) as rig:
        assert rig._port._socket.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY)


def test_seq_and_time_run_through_hello_arm_disarm_and_a_trip():
    fw = Firmware(period=T, seq_start=100)
    seqs = [_tm(fw.tick(0.0, 0)).seq]
    _hello(fw, 0.001)
    seqs.append(_tm(fw.tick(T, 0)).seq)
    fw.receive(pr.Arm().frame(), 0.011)
    seqs.append(_tm(fw.tick(2 * T, 0)).seq)
    for k in range(3, 10):  # no command: the watchdog trips
        seqs.append(_tm(fw.tick(k * T, 0)).seq)
    assert fw.tripped
    fw.receive(pr.Disarm().frame(), 0.095)
    m = _tm(fw.tick(10 * T, 0))
    assert seqs + [m.seq] == list(range(100, 111))
    assert m.time_us == 100_000


def test_seq_wraps_and_0xffffffff_is_an_ordinary_cmd_seq():
    fw = _armed(seq_start=pr.SEQ_MOD - 1)
    m0 = _tm(fw.tick(0.0, 0))
    assert m0.seq == 0xFFFFFFFF and not m0.flags & pr.FLAG_COMMAND
    fw.receive(pr.Command(m0.seq, 700).frame(), 0.001)
    m1 = _tm(fw.tick(T, 0))
    assert (m1.seq, m1.cmd_seq, m1.applied_mv) == (0, 0xFFFFFFFF, 700)
    assert m1.flags & pr.FLAG_COMMAND


# -- section 6: what HELLO, ARM, DISARM and a trip change ---------------------------------
def test_hello_restores_the_default_watchdog_and_info_reports_it():
    fw = Firmware(period=T, watchdog_ms=50)
    _hello(fw)
    fw.receive(pr.Arm(300).frame(), 0.0)
    assert fw.watchdog_ms == 300
    info = _hello(fw, 0.001)  # a new session
    assert info.watchdog_ms == 50 and fw.watchdog_ms == 50
    fw.receive(pr.Arm(0).frame(), 0.002)  # "default": not the previous session's 300
    assert fw.armed and fw.watchdog_ms == 50
    fw.receive(pr.Arm(300).frame(), 0.003)
    assert fw.info().watchdog_ms == 50  # INFO's value is the default, whatever is armed


def test_hello_clears_a_trip_and_disarm_does_not():
    fw = _armed()
    for k in range(1, 8):
        fw.tick(k * T, 0)
    assert fw.tripped
    fw.receive(pr.Disarm().frame(), 0.075)
    m = _tm(fw.tick(8 * T, 0))
    assert m.flags & pr.FLAG_WATCHDOG_TRIPPED and not m.flags & pr.FLAG_ARMED
    _hello(fw, 0.085)
    assert not _tm(fw.tick(9 * T, 0)).flags & pr.FLAG_WATCHDOG_TRIPPED


def test_hello_zeroes_the_counters_and_bad_frames_before_it_are_not_counted():
    fw = Firmware(period=T)
    garbage = b"\xff\x13\x37\x00" + pr.encode_frame(b"\x42\x00")
    fw.receive(garbage, 0.0)
    assert _tm(fw.tick(0.0, 0)).bad_cobs == 1
    fw.receive(garbage + pr.Hello().frame() + garbage[:4], 0.001)  # before and after
    m = _tm(fw.tick(T, 0))
    assert (m.bad_cobs, m.bad_crc, m.bad_type) == (1, 0, 0)  # only the one after HELLO


def test_arm_while_armed_restarts_from_zero_with_no_command():
    fw = _armed()
    m0 = _tm(fw.tick(0.0, 0))
    fw.receive(pr.Command(m0.seq, 700).frame(), 0.001)
    m1 = _tm(fw.tick(T, 0))
    assert m1.applied_mv == 700 and m1.flags & pr.FLAG_COMMAND
    fw.receive(pr.Command(m1.seq, 900).frame() + pr.Arm().frame(), 0.011)  # ARM after it
    m2 = _tm(fw.tick(2 * T, 0))
    assert (m2.applied_mv, m2.cmd_seq) == (0, 0) and m2.flags & pr.FLAG_ARMED
    assert not m2.flags & pr.FLAG_COMMAND  # the pending 900 mV was discarded
    fw.receive(pr.Command(m2.seq, 500).frame(), 0.021)
    assert _tm(fw.tick(3 * T, 0)).applied_mv == 500


def test_saturated_persists_while_held_and_clears_with_the_output():
    fw = _armed(watchdog_ms=200)
    fw.receive(pr.Command(0, 20000).frame(), 0.001)
    held = [_tm(fw.tick(k * T, 0)) for k in (1, 2, 3)]  # one clamped command, held
    assert all(m.flags & pr.FLAG_SATURATED and m.applied_mv == 10000 for m in held)
    fw.receive(pr.Command(3, 9000).frame(), 0.031)
    m = _tm(fw.tick(4 * T, 0))
    assert m.applied_mv == 9000 and not m.flags & pr.FLAG_SATURATED
    fw.receive(pr.Command(4, -12000).frame(), 0.041)
    assert _tm(fw.tick(5 * T, 0)).flags & pr.FLAG_SATURATED
    fw.receive(pr.Disarm().frame(), 0.051)
    m = _tm(fw.tick(6 * T, 0))
    assert m.flags & (pr.FLAG_SATURATED | pr.FLAG_COMMAND) == 0 and m.applied_mv == 0


def test_commands_while_disarmed_do_not_become_pending():
    fw = Firmware(period=T)
    _hello(fw)
    fw.receive(pr.Command(0, 3000).frame(), 0.0)
    fw.receive(pr.Arm().frame(), 0.001)
    assert _tm(fw.tick(T, 0)).applied_mv == 0


# -- section 7.2 / 13: the watchdog range and ARM_REJECTED ------------------------------
@pytest.mark.parametrize(
    "period, watchdog_ms, accepted",
    [(T, 0, True), (T, 19, False), (T, 20, True), (T, 10000, True), (T, 10001, False),
     (0.02, 39, False), (0.02, 40, True), (0.001, 20, True)],
)  # fmt: skip
def test_arm_accepts_the_documented_watchdog_range(period, watchdog_ms, accepted):
    fw = Firmware(period=period, watchdog_ms=max(50, pr.watchdog_range(period * 1e6)[0]))
    _hello(fw)
    fw.receive(pr.Arm(watchdog_ms).frame(), 0.0)
    m = _tm(fw.tick(0.0, 0))
    assert bool(m.flags & pr.FLAG_ARMED) == accepted
    assert bool(m.flags & pr.FLAG_ARM_REJECTED) == (not accepted)


def test_arm_rejected_is_cleared_by_an_accepted_arm_and_by_hello():
    fw = Firmware(period=T)
    fw.receive(pr.Arm().frame(), 0.0)  # no handshake
    assert _tm(fw.tick(0.0, 0)).flags == pr.FLAG_ARM_REJECTED
    _hello(fw)
    assert _tm(fw.tick(T, 0)).flags == pr.FLAG_HANDSHAKE
    fw.receive(pr.Arm(5).frame(), 0.011)
    assert _tm(fw.tick(2 * T, 0)).flags & pr.FLAG_ARM_REJECTED
    fw.receive(pr.Arm(50).frame(), 0.021)
    m = _tm(fw.tick(3 * T, 0))
    assert m.flags & pr.FLAG_ARMED and not m.flags & pr.FLAG_ARM_REJECTED


def test_the_default_watchdog_must_be_in_range_too():
    for bad in (1, 19, 10001):
        with pytest.raises(ValueError, match=r"watchdog_ms=.*20\.\.10000"):
            Firmware(period=T, watchdog_ms=bad)
    with pytest.raises(ValueError, match=r"200\.\.10000"):
        Firmware(period=0.1, watchdog_ms=50)  # two periods of 100 ms


def test_the_smallest_watchdog_tolerates_one_late_answer_and_trips_at_two():
    for missing, trips in ((1, False), (2, True)):
        fw = _armed(watchdog_ms=20)
        tripped = False
        for k in range(10):
            m = _tm(fw.tick(k * T, 0))
            tripped |= bool(m.flags & pr.FLAG_WATCHDOG_TRIPPED)
            if not 3 <= k < 3 + missing:  # the answers to samples 3.. are missing
                fw.receive(pr.Command(m.seq, 100).frame(), k * T + 0.001)
        assert tripped == trips


def test_a_16_character_name_is_sent_without_terminator():
    fw = Firmware(period=T, name="0123456789abcdef")
    info = _hello(fw)
    assert info.name == b"0123456789abcdef" and info.device_name == "0123456789abcdef"


# -- section 10: what the host does -------------------------------------------------------
def _virtual_rig(**kw) -> Rig:
    emu = Emulator(**kw)
    return Rig("virtual", port=VirtualPort(emu)).open()


def test_the_host_unwraps_seq_and_cmd_seq_across_the_wrap():
    with _virtual_rig(seq_start=pr.SEQ_MOD - 5) as rig:
        s = rig.arm()
        seqs, cmds = [], []
        for _ in range(10):
            rig.write(0.1, s.seq)
            s = rig.read()
            seqs.append(s.seq)
            cmds.append(s.cmd_seq)
        assert seqs[-1] > pr.SEQ_MOD  # the wrap is behind us
        assert all(b - a == 1 for a, b in zip(seqs, seqs[1:], strict=False))
        assert cmds == [x - 1 for x in seqs]  # every answer on time, unwrapped
        assert rig.counters()["missed"] == 0


def test_the_host_drops_a_duplicate_or_older_sample():
    with _virtual_rig() as rig:
        s1 = rig.read()
        again = pr.Telemetry(seq=s1.seq % pr.SEQ_MOD, flags=pr.FLAG_HANDSHAKE).frame()
        rig._port._rx[:0] = again  # the same sample once more, before the next one
        s2 = rig.read(latest=False)
        assert s2.seq == s1.seq + 1 and rig.counters()["missed"] == 0


def test_an_unsolicited_info_stops_the_host():
    with _virtual_rig() as rig:
        rig.arm()
        rig._port.write(pr.Hello().frame())  # another HELLO reached the device
        with pytest.raises(DeviceError, match="unsolicited INFO"):
            rig.read()


def test_the_host_stops_on_arm_rejected_naming_the_range():
    with _virtual_rig(watchdog_ms=50) as rig:
        assert rig.watchdog_range == (20, 10000)
        with pytest.raises(ValueError, match=r"watchdog_ms=5 must be in 20\.\.10000"):
            rig.arm(5)  # the driver checks first
        rig._send(pr.Arm(5).frame())  # a host that does not: the device says no
        rig.check_watchdog = lambda w: w
        t0 = time.perf_counter()
        with pytest.raises(DeviceError, match="rejected ARM with watchdog_ms=5"):
            rig.arm(5)
        assert time.perf_counter() - t0 < 0.5  # at once, not after the arm timeout


def test_on_a_trip_the_host_raises_and_does_not_rearm():
    with _virtual_rig() as rig:
        rig.arm(20)
        with pytest.raises(WatchdogTripped):
            for _ in range(5):
                rig.read()  # never answered
        assert not rig.armed and rig._port.emulator.firmware.tripped
        rig.read()
        assert rig._port.emulator.firmware.tripped  # nobody re-armed it


def test_the_host_resends_arm_after_a_sample_that_shows_neither_armed_nor_rejected():
    emu = Emulator()
    port = VirtualPort(emu)
    real_write, dropped = port.write, []

    def lossy(data: bytes) -> int:  # the link loses the first ARM
        if data.startswith(pr.Arm(0).frame()[:2]) and not dropped:
            dropped.append(data)
            return len(data)
        return real_write(data)

    port.write = lossy
    with Rig("virtual", port=port).open() as rig:
        s = rig.arm()
        assert dropped and s.armed and emu.firmware.arms == 1
        assert not emu.firmware.arm_rejected


def test_the_host_does_not_count_bad_frames_from_before_the_info():
    emu = Emulator()
    port = VirtualPort(emu)
    real_write = port.write

    def noisy(data: bytes) -> int:  # garbage on the line between HELLO and INFO
        n = real_write(data)
        if pr.Hello().frame() in data:
            port._rx[:0] = b"\xff\x13\x37\x00" + pr.encode_frame(b"\x42\x00")
        return n

    port.write = noisy
    with Rig("virtual", port=port).open() as rig:
        assert rig.reader.frames >= 1  # the INFO came after the garbage
        assert rig.counters()["bad_cobs"] == rig.counters()["bad_type"] == 0
        port._rx += b"\xff\x13\x37\x00"  # after the INFO: counted
        rig.read()
        assert rig.counters()["bad_cobs"] == 1


# -- the answers of issue 23 (docs/protocol.md, the questions left open) ---------------
class _SlowFirstInfo(VirtualPort):
    """A device whose answer to the first HELLO is late: it comes with the second's."""

    def __init__(self, emu):
        super().__init__(emu)
        self.held: bytes | None = None
        self.hellos = 0

    def write(self, data: bytes) -> int:
        if pr.Hello().frame() in data:
            self.hellos += 1
            before = len(self._rx)
            n = super().write(data)
            if self.hellos == 1:  # hold the INFO back
                self.held = bytes(self._rx[before:])
                del self._rx[before:]
            elif self.held is not None:
                self._rx[before:before] = self.held
                self.held = None
            return n
        return super().write(data)


def test_a_retried_hello_brings_two_infos_and_the_second_is_not_a_restart():
    """Section 7.1: up to one INFO per HELLO sent may arrive before the first ARMED
    sample; they are answers, not a restart. After ARMED any INFO stops the run."""
    port = _SlowFirstInfo(Emulator())
    with Rig("virtual", port=port).open() as rig:
        assert port.hellos == 2
        s = rig.arm()
        for _ in range(3):
            rig.write(0.0, s.seq)
            s = rig.read()
        assert s.armed
        port.write(pr.Hello().frame())  # now a HELLO from elsewhere: a restart
        with pytest.raises(DeviceError, match="unsolicited INFO"):
            rig.read()


def test_the_first_command_answers_the_newest_armed_sample_of_a_backlog():
    """Section 7.2 item 8: the host drains what is waiting (a read that does not block)
    and answers the newest armed sample; the older ones are dropped, not answered."""
    emu = Emulator()
    port = VirtualPort(emu)
    with Rig("virtual", port=port).open() as rig:
        real_write = port.write

        def arm_then_backlog(data: bytes) -> int:
            n = real_write(data)
            if any(isinstance(m, pr.Arm) for m in pr.FrameReader(pr.HOST_TO_DEVICE).feed(data)):
                for _ in range(7):  # seven samples pile up while the host is away
                    port._tick()
            return n

        port.write = arm_then_backlog
        s = rig.arm(500)
        assert s.seq == port._k - 1 and s.armed  # the newest of the seven
        assert rig.counters()["skipped"] >= 6


def test_a_missed_sample_is_not_a_late_command(tmp_path):
    """Section 10: when sample k+1 never arrives, the answer to k is judged at the next
    sample received: on time if it names k (the device applied it at k+1 and held it)."""
    emu = Emulator()
    port = VirtualPort(emu)
    real_tick, ticks = port._tick, []

    def lossy_tick():
        real_tick()
        ticks.append(1)
        if len(ticks) == 40:  # this TELEMETRY is lost on the line
            port._rx.clear()
            real_tick()

    port._tick = lossy_tick
    with Rig("virtual", port=port).open() as rig:
        stats = run("exp-1", "pid", rig, 0.5, tmp_path / "m.csv")
    log = read_log(tmp_path / "m.csv")
    gap = int(np.flatnonzero(np.diff(log["seq"]) == 2)[0]) + 1
    assert stats.missed_samples == 1 and stats.late_commands == 0
    assert log["cmd_seq"].iloc[gap] == log["seq"].iloc[gap - 1] and log["late"].iloc[gap] == 0


def test_the_safe_stop_command_answers_the_newest_sample():
    """Section 7.3 item 10: the 0 V COMMAND of a safe stop carries the seq of the newest
    sample received (the device applies any seq; it is an ordinary answer)."""
    emu = Emulator(seq_start=pr.SEQ_MOD - 3)
    port = VirtualPort(emu)
    sent: list[bytes] = []
    real_write = port.write
    port.write = lambda data: (sent.append(bytes(data)), real_write(data))[1]
    rig = Rig("virtual", port=port).open()
    s = rig.arm()
    for _ in range(6):  # through the wrap
        rig.write(1.0, s.seq)
        s = rig.read()
    rig.stop()
    msgs = pr.FrameReader(pr.HOST_TO_DEVICE).feed(b"".join(sent))
    *_, cmd, disarm = msgs
    assert isinstance(disarm, pr.Disarm) and isinstance(cmd, pr.Command)
    assert (cmd.seq, cmd.millivolts) == (s.seq % pr.SEQ_MOD, 0) and s.seq > pr.SEQ_MOD


def test_an_info_name_is_read_up_to_its_first_nul():
    """Section 5: bytes after the first 0x00 of the name MUST be 0x00; a host that gets
    others reads the name up to the first 0x00 and ignores the rest."""
    info = pr.Info(name=b"rig-7\x00junk\x00\x00\x00\x00\x00\x00\x00")
    again = pr.decode(info.frame()[:-1])
    assert again.device_name == "rig-7"


def test_a_cmd_seq_after_seq_unwraps_after_it():
    """Section 10: cmd_seq unwraps by the signed difference: a cmd_seq after seq (a host
    that answered a sample it never received) is after it, not 2^32 samples before."""
    with _virtual_rig() as rig:
        s = rig.arm()
        rig.write(0.5, s.seq + 5)  # a future seq: the device applies it anyway
        n = rig.read()
        assert n.cmd_seq == s.seq + 5 and n.u_applied == 0.5


def test_arm_rejected_while_armed_leaves_the_run_going():
    """Section 6: a rejected ARM while armed changes nothing but ARM_REJECTED, which
    stays set until an accepted ARM or HELLO; the run goes on, and a new arm() waits
    for a sample that shows the accepted ARM (ARMED, not rejected, no command)."""
    with _virtual_rig() as rig:
        s = rig.arm()
        rig.write(1.0, s.seq)
        rig._send(pr.Arm(5).frame())  # out of range: rejected
        for _ in range(3):
            s = rig.read()
            rig.write(1.0, s.seq)
        assert s.armed and s.arm_rejected and s.u_applied == 1.0
        s = rig.arm()
        assert s.armed and not s.arm_rejected and s.cmd_seq is None
