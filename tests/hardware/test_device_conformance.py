"""Protocol version 2 conformance of every device: the Python emulator, the C firmware
core on the host (over TCP and over a pty), and the ATmega2560 binary in simavr
(``tests/support/firmware_devices.py``).

The tests speak raw frames (``servolab.hardware.protocol`` encodes them) and judge the
devices by their TELEMETRY only, in device time (``time_us``), since this machine
deschedules the test process for tens of milliseconds at times: what a test cannot
control (a late answer of its own) it detects and retries, never lets pass unchecked.
"""

from __future__ import annotations

import socket
import time

import pytest
import serial
from tests.support.firmware_devices import DEVICES, RATE_DEVICES, TCP_DEVICES, start
from tests.support.hardware_timing import CALM_WATCHDOG_MS

from servolab.hardware import protocol as pr

VERSION = 2
ARMED, TRIPPED, SATURATED, HANDSHAKE, COMMAND, ARM_REJECTED = 1, 2, 4, 8, 16, 32
PERIOD_US, WATCHDOG_MS, U_LIMIT_MV = 10000, 50, 10000


class Link:
    """A raw host: frames out, decoded device frames in."""

    def __init__(self, url: str):
        self.port = serial.serial_for_url(url, baudrate=1_000_000, timeout=0)
        sock = getattr(self.port, "_socket", None)
        if sock is not None:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.reader = pr.FrameReader(pr.DEVICE_TO_HOST)
        self.reader.resync()
        self.infos: list[pr.Info] = []
        self.queue: list[pr.Telemetry] = []

    def close(self) -> None:
        self.port.close()

    def send(self, data: bytes) -> None:
        self.port.write(data)

    def pump(self, wait: float = 0.02) -> None:
        """Read what arrived (waiting up to ``wait`` for something)."""
        deadline = time.monotonic() + wait
        while True:
            data = self.port.read(4096)
            if data:
                for m in self.reader.feed(data):
                    (self.infos if isinstance(m, pr.Info) else self.queue).append(m)
                return
            if time.monotonic() >= deadline:
                return
            time.sleep(0.0005)

    def next(self, timeout: float = 2.0) -> pr.Telemetry:
        """The oldest unread TELEMETRY."""
        deadline = time.monotonic() + timeout
        while not self.queue:
            assert time.monotonic() < deadline, "no TELEMETRY"
            self.pump()
        return self.queue.pop(0)

    def newest(self, timeout: float = 2.0) -> pr.Telemetry:
        """The newest TELEMETRY after draining what is waiting."""
        t = self.next(timeout)
        self.pump(0.0)
        if self.queue:
            t = self.queue[-1]
            self.queue.clear()
        return t

    def hello(self, version: int = VERSION, timeout: float = 2.0) -> pr.Info:
        self.infos.clear()
        self.send(b"\x00" + pr.Hello(version).frame())
        deadline = time.monotonic() + timeout
        while not self.infos:
            assert time.monotonic() < deadline, "no INFO answer to HELLO"
            self.pump()
        self.queue.clear()  # telemetry from before the answer
        return self.infos[-1]

    def arm(self, watchdog_ms: int = CALM_WATCHDOG_MS) -> pr.Telemetry:
        """ARM and wait for the first sample that shows it accepted: armed, no rejection,
        no command yet (samples sent before the device read the ARM may show otherwise)."""
        self.send(pr.Arm(watchdog_ms).frame())
        for _ in range(100):
            t = self.next()
            if t.flags & (ARMED | ARM_REJECTED | COMMAND) == ARMED:
                return t
        raise AssertionError(f"the device did not accept ARM {watchdog_ms} (flags {t.flags:#x})")

    def command(self, seq: int, mv: int) -> None:
        self.send(pr.Command(seq & 0xFFFFFFFF, mv).frame())

    def answer(self, mv: int, tries: int = 20) -> tuple[pr.Telemetry, pr.Telemetry]:
        """Answer the newest sample with ``mv``; return it and the sample that applied the
        answer on time (the next one). A late answer (the test was descheduled) retries."""
        t = self.newest()
        for _ in range(tries):
            self.command(t.seq, mv)
            n = self.next()
            if n.seq == (t.seq + 1) & 0xFFFFFFFF and n.flags & COMMAND and n.cmd_seq == t.seq:
                return t, n
            t = self.newest() if self.queue else n
        raise AssertionError(f"{tries} answers in a row were late")


@pytest.fixture(scope="module", params=DEVICES)
def device(request):
    d = start(request.param)
    probe = Link(d.url)
    version = probe.hello().version
    probe.close()
    if version != VERSION:
        d.stop()
        pytest.fail(f"{request.param} speaks protocol {version}; these are version-{VERSION} tests")
    yield d
    d.stop()


@pytest.fixture
def link(device):
    lk = Link(device.url)
    yield lk
    try:
        lk.send(b"\x00" + pr.Command(0, 0).frame() + pr.Disarm().frame())
    finally:
        lk.close()


def test_telemetry_streams_in_every_state_at_the_period(link):
    ts = [link.next() for _ in range(10)]  # before any HELLO
    info = link.hello()
    ts += [link.next() for _ in range(5)]
    link.arm()
    ts += [link.next() for _ in range(5)]
    for a, b in zip(ts, ts[1:], strict=False):
        if (b.seq - a.seq) & 0xFFFFFFFF == 1:
            assert abs(((b.time_us - a.time_us) & 0xFFFFFFFF) - info.period_us) <= 1000
    steps = {(b.seq - a.seq) & 0xFFFFFFFF for a, b in zip(ts[:10], ts[1:10], strict=False)}
    assert steps == {1}
    assert all(t.flags & 0xC0 == 0 for t in ts)


def test_hello_answers_info(link):
    info = link.hello()
    assert info.version == VERSION
    assert (info.period_us, info.counts_per_rev) == (PERIOD_US, 10000)
    assert (info.u_limit_mv, info.watchdog_ms) == (U_LIMIT_MV, WATCHDOG_MS)
    name = info.name.split(b"\x00", 1)
    assert name[0] and all(0x20 <= c <= 0x7E for c in name[0])
    assert len(name) == 1 or set(name[1]) <= {0}
    t = link.next()
    assert t.flags == HANDSHAKE and t.cmd_seq == 0 and t.applied_mv == 0


def test_version_and_handshake(link):
    assert link.hello(version=1).version == VERSION  # the device's own version
    t = link.next()
    assert not t.flags & HANDSHAKE
    link.send(pr.Arm(0).frame())  # without a handshake: rejected, nothing else
    for _ in range(3):
        t = link.next()
    assert t.flags == ARM_REJECTED and t.applied_mv == 0
    link.hello()  # clears the rejection
    assert link.next().flags == HANDSHAKE


def test_arm_range(link):
    link.hello()
    for bad in (1, 19, 10001, 65535):
        link.send(pr.Arm(bad).frame())
        for _ in range(3):
            t = link.next()
        assert t.flags == HANDSHAKE | ARM_REJECTED, bad
    link.arm(20)
    link.arm(10000)
    link.send(pr.Arm(10001).frame())  # rejected while armed: still armed
    for _ in range(3):
        t = link.next()
    assert t.flags & (ARMED | ARM_REJECTED) == ARMED | ARM_REJECTED
    link.arm(0)  # accepted: clears the rejection
    assert link.next().flags & ARM_REJECTED == 0


def test_command_applied_at_the_next_sample_clamped_and_held(link):
    link.hello()
    t = link.arm()
    assert t.applied_mv == 0 and not t.flags & COMMAND and t.cmd_seq == 0
    k, n = link.answer(2500)
    assert n.applied_mv == 2500 and n.flags == ARMED | HANDSHAKE | COMMAND
    k, n = link.answer(20000)
    assert n.applied_mv == U_LIMIT_MV and n.flags & SATURATED
    h = link.next()  # no new command: output, cmd_seq and SATURATED held
    assert (h.applied_mv, h.cmd_seq, h.flags) == (n.applied_mv, n.cmd_seq, n.flags)
    k, n = link.answer(-32768)
    assert n.applied_mv == -U_LIMIT_MV and n.flags & SATURATED
    k, n = link.answer(-U_LIMIT_MV)  # the limit itself is not clamped
    assert n.applied_mv == -U_LIMIT_MV and not n.flags & SATURATED
    link.arm()  # ARM while armed: zero, no command, until the next command
    t = link.next()
    assert t.applied_mv == 0 and t.flags == ARMED | HANDSHAKE and t.cmd_seq == 0
    link.send(pr.Disarm().frame())
    for _ in range(3):
        t = link.next()
    assert t.flags == HANDSHAKE and t.applied_mv == 0
    link.command(t.seq, 3000)  # ignored unless armed, and not kept for later
    link.next()
    t = link.arm()
    for _ in range(3):
        t = link.next()
    assert t.applied_mv == 0 and not t.flags & COMMAND


def test_frames_split_across_writes_and_joined_in_one(link):
    """A receiver collects bytes up to the delimiter, however they arrive: a COMMAND
    written a byte at a time across a tick is applied; ARM, COMMAND in one write both act."""
    link.hello()
    link.send(pr.Arm(CALM_WATCHDOG_MS).frame() + pr.Command(0, 0).frame())
    t = link.next()
    while not t.flags & ARMED:
        t = link.next()
    for attempt in range(5):
        t = link.newest()
        for b in pr.Command(t.seq, 1234 + attempt).frame():
            link.send(bytes([b]))
            time.sleep(0.0015)  # 11 bytes over about 17 ms: across a tick
        for _ in range(5):
            n = link.next()
            if n.flags & COMMAND and n.cmd_seq == t.seq:
                assert n.applied_mv == 1234 + attempt
                return
    pytest.fail("a byte-by-byte COMMAND was never applied")


def _corruptions() -> list[tuple[str, bytes]]:
    """One frame of each corruption class; every payload would change the device's state
    if it were acted on (5 V, DISARM, HELLO)."""
    cmd = pr.Command(0, 5000).frame()
    flipped = bytearray(cmd)
    flipped[5] ^= 0x04  # a bit of the voltage
    bad_crc = bytearray(pr.Disarm().frame())
    bad_crc[-2] ^= 0xFF
    return [
        ("bit flip", bytes(flipped)),
        ("bad CRC", bytes(bad_crc)),
        ("truncated", cmd[:6] + b"\x00"),
        ("overlong", b"\x41" * 100 + b"\x00"),
        ("code past the end", b"\x09\x03\x01\x02\x00"),
        ("code 0xFF", b"\xff\x03\x01\x00"),
        ("under 3 bytes", b"\x03\x03\x04\x00"),
        ("unknown type", pr.encode_frame(b"\x7e\x01\x02")),
        ("device-to-host type", pr.Info().frame()),
        ("wrong length", pr.encode_frame(pr.Command(0, 5000).payload() + b"\x01")),
        ("HELLO too short", pr.encode_frame(b"\x01")),
        ("run together", cmd[:-1] + pr.Hello(VERSION).frame()),
        ("garbage", b"\x55\xaa\x13\x00"),
    ]


def _expected_counts(wire: bytes) -> tuple[int, int, int]:
    """What the reference receiver (``protocol.FrameReader``) counts for these bytes."""
    r = pr.FrameReader(pr.HOST_TO_DEVICE)
    assert r.feed(wire) == []
    return r.errors["cobs"], r.errors["crc"], r.errors["type"]


@pytest.mark.parametrize("kind,wire", _corruptions(), ids=[c[0] for c in _corruptions()])
def test_corrupted_frames_are_counted_and_never_acted_on(link, kind, wire):
    expected = _expected_counts(b"\x00" + wire + b"\x00")
    assert sum(expected) == 1
    link.hello()
    link.arm()
    k, n = link.answer(1500)
    before = (n.bad_cobs, n.bad_crc, n.bad_type)
    link.send(b"\x00" + wire + b"\x00")
    link.infos.clear()
    deadline = time.monotonic() + 0.15
    seen = []
    while time.monotonic() < deadline:  # held output, same flags, no INFO, as commanded
        seen.append(link.next())
    for t in seen:
        assert t.applied_mv == 1500 and t.flags == ARMED | HANDSHAKE | COMMAND, t
    assert not link.infos
    last = seen[-1]
    now = (last.bad_cobs, last.bad_crc, last.bad_type)
    got = tuple((a - b) & 0xFFFF for a, b in zip(now, before, strict=True))
    assert got == expected


def test_hello_resets_the_counters(link):
    link.hello()
    link.send(b"\x55\x00" + pr.encode_frame(b"\x7e"))
    for _ in range(3):
        t = link.next()
    assert t.bad_cobs >= 1 and t.bad_type >= 1
    link.hello()
    t = link.next()
    assert (t.bad_cobs, t.bad_crc, t.bad_type) == (0, 0, 0)


def _counters(link) -> pr.Counters:
    """STATUS, then the COUNTERS answer (the TELEMETRY around it stays queued)."""
    link.send(pr.Status().frame())
    deadline = time.monotonic() + 2.0
    while True:
        found = [m for m in link.queue if isinstance(m, pr.Counters)]
        if found:
            link.queue = [m for m in link.queue if not isinstance(m, pr.Counters)]
            return found[-1]
        assert time.monotonic() < deadline, "no COUNTERS answer to STATUS"
        link.pump()


def test_status_reports_the_counters_since_the_hello(link):
    """STATUS (0x05; issue 41, optional in version 2) is answered at once by COUNTERS:
    the device's error counts since the HELLO. A trip is counted (the firmware kept its
    counts of lost encoder steps, dropped bytes and tick overruns but never reported
    them); STATUS changes nothing else; a HELLO starts the counts again."""
    link.hello()
    c = _counters(link)
    assert (c.encoder_errors, c.rx_dropped, c.watchdog_trips) == (0, 0, 0), c
    link.arm(100)  # and no command: a trip 100 ms on
    t = link.next()
    while not t.flags & TRIPPED:
        t = link.next()
    c = _counters(link)
    assert c.watchdog_trips == 1 and c.encoder_errors == 0 and c.rx_dropped == 0, c
    for _ in range(3):
        t = link.next()
    assert t.flags == HANDSHAKE | TRIPPED and t.bad_type == 0  # nothing else changed
    link.hello()
    assert _counters(link).watchdog_trips == 0


def _answered_then_silent(link, watchdog_ms: int, mv: int, *, answers: int, most: int):
    """Arm with ``watchdog_ms``, answer ``answers`` samples with ``mv`` [mV], then stay
    silent until the device trips: ``(k, seen)``, the last answered sample and every
    sample after it, the trip last (at most ``most``). None if an answer came late (this
    test process was descheduled: the device rightly tripped)."""
    link.arm(watchdog_ms)
    try:
        for _ in range(answers):
            k, n = link.answer(mv)
    except AssertionError:
        return None
    seen = [n]
    while not seen[-1].flags & TRIPPED:
        seen.append(link.next())
        assert len(seen) < most, "no trip"
    return k, seen


def test_watchdog_trips_within_its_time_and_one_period_and_rearms(link):
    """The first tick more than 50 ms after the last command trips: with the last answer
    on time (it arrived between its sample k and k+1), that is sample k + 6, 60 ms on."""
    link.hello()
    for _attempt in range(5):
        run = _answered_then_silent(link, 0, 800, answers=10, most=100)  # 0: the default
        if run is None:
            continue
        k, seen = run
        trip = seen[-1]
        since = (trip.time_us - k.time_us) & 0xFFFFFFFF
        assert WATCHDOG_MS * 1000 < since <= WATCHDOG_MS * 1000 + PERIOD_US + 1000
        assert all(t.applied_mv == 800 and t.flags & ARMED for t in seen[:-1])
        assert trip.applied_mv == 0 and trip.flags == HANDSHAKE | TRIPPED and trip.cmd_seq == 0
        break
    else:
        pytest.fail("5 attempts in a row had late answers")
    link.command(trip.seq, 3000)  # stays at zero
    link.send(pr.Disarm().frame())  # DISARM keeps the trip visible
    for _ in range(3):
        t = link.next()
    assert t.applied_mv == 0 and t.flags == HANDSHAKE | TRIPPED
    t = link.arm()  # re-arm: clears it, zero until the first command
    assert t.flags == ARMED | HANDSHAKE and t.applied_mv == 0
    k, n = link.answer(-700)
    assert n.applied_mv == -700


def test_seq_runs_through_sessions(link):
    a = link.next()
    link.hello()
    link.arm()
    link.send(pr.Disarm().frame())
    link.hello()
    b = link.next()
    d = (b.seq - a.seq) & 0xFFFFFFFF
    assert 1 <= d < 1000
    assert abs(((b.time_us - a.time_us) & 0xFFFFFFFF) - d * PERIOD_US) <= 1000 * d


@pytest.mark.parametrize("name", DEVICES)
def test_seq_wraps(name):
    """From 2^32 - 30, every sample answered: seq steps from 0xFFFFFFFF to 0, and every
    applied command is named by cmd_seq (with the COMMAND flag) on both sides of the wrap,
    0xFFFFFFFF being a seq like any other."""
    d = start(name, seq_start=2**32 - 30)
    lk = Link(d.url)
    sent: dict[int, int] = {}
    seen: list[pr.Telemetry] = []
    try:
        lk.hello()
        lk.arm()
        while len(seen) < 60:
            t = lk.next()
            seen.append(t)
            sent[t.seq] = 1 + t.seq % 3001
            lk.command(t.seq, sent[t.seq])
    finally:
        lk.close()
        d.stop()
    assert any(a.seq == 0xFFFFFFFF and b.seq == 0 for a, b in zip(seen, seen[1:], strict=False))
    applied = [t for t in seen if t.flags & COMMAND]
    for t in applied:
        assert sent[t.cmd_seq] == t.applied_mv
        assert 1 <= (t.seq - t.cmd_seq) & 0xFFFFFFFF <= 10
    assert 0xFFFFFFFF in {t.cmd_seq for t in applied} or any(
        2**32 - 10 <= t.cmd_seq for t in applied
    )
    assert any(t.cmd_seq < 20 for t in applied)
    assert all(t.cmd_seq == 0 for t in seen if not t.flags & COMMAND)


@pytest.fixture(scope="module", params=TCP_DEVICES)
def tcp_device(request):
    """The devices served over TCP (over a serial line a device cannot see a host come
    and go, section 7)."""
    d = start(request.param)
    yield d
    d.stop()


def test_one_host_at_a_time_and_a_disconnection_disarms(tcp_device):
    device = tcp_device
    first = Link(device.url)
    first.hello()
    first.arm()
    first.answer(900)
    second = Link(device.url)
    time.sleep(0.1)
    with pytest.raises(serial.SerialException):  # closed at once by the device
        for _ in range(50):
            second.pump(0.02)
            assert not second.queue
    second.close()
    first.close()
    third = Link(device.url)
    try:
        third.hello()
        t = third.next()
        assert t.flags == HANDSHAKE and t.applied_mv == 0
    finally:
        third.close()


def _session(url: str, first_telemetry: bool) -> pr.Telemetry | None:
    """One fast session on a plain socket (pyserial's close sleeps 0.3 s): connect, HELLO,
    wait for INFO, DISARM, close. Returns the connection's first TELEMETRY if asked
    (read before the HELLO)."""
    host, port = url.removeprefix("socket://").rsplit(":", 1)
    reader = pr.FrameReader(pr.DEVICE_TO_HOST)
    first = None
    with socket.create_connection((host, int(port)), timeout=2.0) as sock:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sent = False
        deadline = time.monotonic() + 2.0
        while True:
            if not sent and (first is not None or not first_telemetry):
                sock.sendall(b"\x00" + pr.Hello().frame())
                sent = True
            data = sock.recv(4096)
            assert data, "the device closed the connection"
            for m in reader.feed(data):
                if isinstance(m, pr.Telemetry) and first is None and first_telemetry:
                    first = m
                if isinstance(m, pr.Info) and sent:
                    assert m.version == VERSION
                    sock.sendall(pr.Disarm().frame())
                    return first
            assert time.monotonic() < deadline, "no INFO"


def test_a_fast_reconnect_is_served_every_time(tcp_device):
    """Connect, HELLO, DISARM, close, at once again, 200 times (issue 23, defect 4: the C
    device read the old host's last bytes without noticing its end of connection and
    closed 7 newcomers of 60 as second hosts). Every connection is a power-on (section
    7.3): its first TELEMETRY has seq and time_us near their start (every 25th time)."""
    for i in range(200):
        try:
            first = _session(tcp_device.url, first_telemetry=i % 25 == 0)
        except (AssertionError, OSError) as exc:
            raise AssertionError(f"connection {i + 1} of 200 was not served: {exc}") from exc
        if first is not None:  # seq and time_us count from this connection
            assert first.seq < 100 and first.time_us < 1_000_000, (i, first)
            assert first.flags == 0, (i, first)


def _rated(name: str, rate_hz: int, watchdog_ms: int):
    return start(name, extra=("--rate-hz", str(rate_hz), "--watchdog-ms", str(watchdog_ms)))


def test_a_default_watchdog_under_two_periods_rounded_up_is_refused():
    """At 30 Hz two periods are 66.666 ms: the smallest watchdog is 67 (issue 23,
    defect 3: the C device accepted 66, and one late sample then tripped it). The
    emulator's start-up check: ``tests/hardware/test_bad_arguments.py`` (in-process)."""
    import subprocess

    from tests.support.firmware_devices import DEVICE, ROOT, make

    make("host")
    argv = [str(DEVICE), "--listen", "127.0.0.1:0", "--rate-hz", "30", "--watchdog-ms"]
    r = subprocess.run([*argv, "66"], capture_output=True, text=True, timeout=10, cwd=ROOT)
    assert r.returncode == 2, (r.stdout, r.stderr)
    (line,) = r.stderr.strip().splitlines()
    assert "66" in line and "67..10000" in line, line


@pytest.mark.parametrize("name", RATE_DEVICES)
@pytest.mark.parametrize("rate_hz, smallest", [(30, 67), (1000, 20)])
def test_watchdog_range_and_trip_where_the_period_is_not_a_whole_ms(name, rate_hz, smallest):
    """Section 13 at 30 Hz (33 333 us: two periods 66.666 ms, rounded up to 67) and at
    1000 Hz (two periods 2 ms: the 20 ms floor): one below the smallest is rejected, the
    smallest accepted; with it one unanswered sample is tolerated, and after the last
    answer the trip comes within the watchdog and one period (section 8), in device
    time."""
    d = _rated(name, rate_hz, smallest)
    lk = Link(d.url)
    try:
        info = lk.hello()
        period = info.period_us
        assert period == round(1e6 / rate_hz) and info.watchdog_ms == smallest
        lk.send(pr.Arm(smallest - 1).frame())
        for _ in range(3):
            t = lk.next()
        assert t.flags == HANDSHAKE | ARM_REJECTED
        late: list[int] = []
        for _attempt in range(5):
            run = _answered_then_silent(lk, smallest, 400, answers=3, most=1000)
            if run is None:
                continue
            k, seen = run
            trip = seen[-1]
            since = (trip.time_us - k.time_us) & 0xFFFFFFFF
            assert smallest * 1000 < since, since  # never early
            # two periods of silence fit in the smallest watchdog: the first two samples
            # after the answer's one are never the trip
            assert all(t.flags & ARMED for t in seen[:2]) and len(seen) >= 3
            if since > smallest * 1000 + period + 1000:
                # late in time_us: the Python emulator does not count its own stalls
                # against the host, and time_us includes them (docs/protocol.md section
                # 12); the C device holds its clock. Retried, never let pass.
                late.append(since)
                continue
            break
        else:
            pytest.fail(f"5 attempts in a row had late answers or late trips ({late} us)")
    finally:
        lk.close()
        d.stop()
