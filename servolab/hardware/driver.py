"""The host side of ``docs/protocol.md``: a thin driver for the turntable.

``Rig(url)`` opens any pyserial URL (``/dev/ttyUSB0``, ``socket://host:port``, a pty
path) with ``serial.serial_for_url``, exchanges HELLO/INFO and then reads the device's
telemetry in SI units (radians, rad/s from Levant's differentiator) and writes volts
(clamped to the device's limit). As a context manager it stops safely (zero command,
disarm, close) on exit, on an exception and on Ctrl-C.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import serial

from servolab.engines import digital
from servolab.hardware import protocol as pr
from servolab.hardware.handshake import check_info, exchange_hello
from servolab.hardware.lab_errors import (
    DeviceError,
    DeviceRestarted,
    LinkLost,
    WatchdogTripped,
)
from servolab.hardware.serial_link import DEFAULT_BAUDRATE, SerialLink, default_boot_wait
from servolab.hardware.telemetry import Sample, TelemetryStream
from servolab.kernels import controllers

#: Default link timeout in sampling periods ("a few periods"; see ``docs/lab.md``).
LINK_TIMEOUT_PERIODS = 20


def _is_tm(msg: pr.Message) -> bool:
    return isinstance(msg, pr.Telemetry)


class Rig:
    """The turntable (or its emulator) behind a pyserial URL.

    Parameters
    ----------
    url : str
        Anything ``serial.serial_for_url`` opens: ``/dev/ttyUSB0``, ``socket://host:port``,
        a pty path.
    baudrate : int
        For real serial ports.
    link_timeout : float, optional
        Raise :class:`LinkLost` when no telemetry arrived for this long [s]; default
        ``LINK_TIMEOUT_PERIODS`` device periods.
    hello_timeout : float
        How long to wait for the device's INFO on connect [s], after the boot wait.
    boot_wait : float, optional
        For a board that resets when the port is opened: listen without sending for up
        to this long [s], until its first valid frame shows the firmware runs (bytes
        sent to a bootloader keep it waiting), then HELLO. Default
        :func:`~servolab.hardware.serial_link.default_boot_wait` (3 s for a serial port,
        0 for ptys and sockets).
    diff_gain : float
        L of the speed differentiator [rad/s^2].
    port : object, optional
        An already made pyserial-like port to use instead of opening ``url`` (e.g.
        :class:`servolab.hardware.virtual_port.VirtualPort`).

    Examples
    --------
    >>> with Rig("socket://127.0.0.1:7777") as rig:        # doctest: +SKIP
    ...     rig.arm()
    ...     for _ in range(100):
    ...         s = rig.read()
    ...         rig.write(-2.0 * s.q - 0.5 * s.qdot, s.seq)
    """

    def __init__(
        self,
        url: str,
        *,
        baudrate: int = DEFAULT_BAUDRATE,
        link_timeout: float | None = None,
        hello_timeout: float = 2.0,
        boot_wait: float | None = None,
        diff_gain: float = digital.DEFAULT_DIFF_GAIN,
        port=None,
    ):
        self.url = url
        self.link = SerialLink(url, baudrate, port)
        self.hello_timeout = float(hello_timeout)
        self.boot_wait = default_boot_wait(url) if boot_wait is None else float(boot_wait)
        #: Called (no argument) after every wait for telemetry that brought none, at
        #: least once a period: the runner's signal check (it raises to stop the read).
        self.interrupt: Callable[[], None] | None = None
        self.last_counters: dict[str, int] | None = None  # the last COUNTERS received
        self.diff_gain = float(diff_gain)
        self._link_timeout = link_timeout
        self.info: pr.Info | None = None
        self.reader = pr.FrameReader(pr.DEVICE_TO_HOST)
        self._armed = False
        self._arm_acked = False
        self._extra_infos = 0
        self._watchdog_ms: int | None = None
        self._queue: list[tuple[pr.Telemetry, float]] = []
        self._reset_counters()

    def _reset_counters(self) -> None:
        self.samples = 0  # telemetry frames received
        self.skipped = 0  # samples not returned by read(latest=True): a newer one was there
        self._last_rx = time.perf_counter()  # when the last NEW sample was accepted
        self._last_sample: Sample | None = None
        self._stream: TelemetryStream | None = None  # made when the INFO comes

    # -- connection ---------------------------------------------------------------
    def open(self) -> Rig:
        """Open the port, handshake (HELLO -> INFO, version check); returns ``self``."""
        if self.link.is_open:
            return self
        self.warm_up()
        self.link.open()
        try:
            self.handshake()
        except BaseException:
            self.close()
            raise
        return self

    def warm_up(self) -> None:
        """Compile (or load: 10-20 ms each) the kernels of read and write; :meth:`open`
        calls it before connecting."""
        digital.Differentiator(0.01, self.diff_gain).update(0.0)
        controllers.saturate(0.0, 1.0)

    def handshake(self) -> None:
        """(Re)start the session: HELLO, wait for INFO, check the version.

        The device answers disarmed (and the emulator homes its table); the sample
        counters, the bad-frame counters and the speed differentiator start afresh.
        Telemetry and bad frames from before the INFO are not counted.
        """
        if not self.link.is_open:
            raise DeviceError(f"{self.url!r} is not open: call open() or use `with Rig(...)`")
        self._armed = False
        self._watchdog_ms = None
        self.link.discard_input()
        self.reader.resync()
        self._reset_counters()
        self._queue.clear()
        self.info = None
        self._handshake_loop()

    def _handshake_loop(self) -> None:
        """:func:`~servolab.hardware.handshake.exchange_hello`, then the INFO accepted and
        the telemetry that came with it queued."""
        info, rest, hellos = exchange_hello(
            self.link, self.reader, boot_wait=self.boot_wait, hello_timeout=self.hello_timeout
        )
        self._accept_info(info)
        # the answers to the other HELLOs may follow (section 7.1): up to hellos - 1
        # INFOs before the first ARMED sample are not a restart
        self._extra_infos = hellos - 1 - sum(isinstance(m, pr.Info) for m in rest)
        self._queue = [(m, self._last_rx) for m in rest if _is_tm(m)]

    def _accept_info(self, msg: pr.Info) -> None:
        check_info(msg, self.url)
        self.info = msg
        diff = digital.Differentiator(self.period, self.diff_gain)
        diff.update(0.0)  # compile (or load) it now, then start afresh
        diff.reset()
        self._stream = TelemetryStream(self.rad_per_count, diff, self.url)
        self.reader.errors = dict.fromkeys(self.reader.errors, 0)  # counted from here
        self._last_rx = time.perf_counter()

    def close(self) -> None:
        """Close the port (no safe stop: see :meth:`stop`)."""
        self._armed = False
        self.link.close()

    @property
    def is_open(self) -> bool:
        """The port is open."""
        return self.link.is_open

    @property
    def missed(self) -> int:
        """Gaps in ``seq`` this session: samples the device sent that never arrived intact."""
        return 0 if self._stream is None else self._stream.missed

    @property
    def duplicates(self) -> int:
        """Samples dropped this session as a duplicate or older than the last one."""
        return 0 if self._stream is None else self._stream.duplicates

    @property
    def _port(self):
        """The open port (None: closed)."""
        return self.link.port

    @property
    def baudrate(self) -> int:
        """Of a real serial port."""
        return self.link.baudrate

    @property
    def rx_bytes(self) -> int:
        """Bytes received since the port was opened."""
        return self.link.rx_bytes

    def __enter__(self) -> Rig:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- device facts -------------------------------------------------------------
    def _need_info(self) -> pr.Info:
        if self.info is None:
            raise DeviceError(f"{self.url!r} is not open: call open() or use `with Rig(...)`")
        return self.info

    @property
    def period(self) -> float:
        """The device's sampling period [s]."""
        return self._need_info().period_us * 1e-6

    @property
    def rad_per_count(self) -> float:
        """Encoder resolution [rad/count]."""
        return 2 * math.pi / self._need_info().counts_per_rev

    @property
    def u_limit(self) -> float:
        """The device's voltage limit [V]."""
        return self._need_info().u_limit_mv / 1000.0

    @property
    def watchdog_ms(self) -> int:
        """The watchdog time in force [ms]: set by :meth:`arm`, else the device's default."""
        info = self._need_info()
        return self._watchdog_ms or info.watchdog_ms

    @property
    def watchdog_range(self) -> tuple[int, int]:
        """Smallest and largest watchdog time [ms] an ARM may set on this device."""
        return pr.watchdog_range(self._need_info().period_us)

    @property
    def link_timeout(self) -> float:
        """No telemetry for this long raises :class:`LinkLost` [s]."""
        if self._link_timeout is not None:
            return float(self._link_timeout)
        return LINK_TIMEOUT_PERIODS * self.period

    def describe(self) -> str:
        """One line about the connected device."""
        i = self._need_info()
        return (
            f"{i.device_name} at {self.url}: protocol v{i.version}, "
            f"{1 / self.period:g} Hz, {i.counts_per_rev} counts/rev, "
            f"|u| <= {self.u_limit:g} V, watchdog {i.watchdog_ms} ms"
        )

    # -- I/O ----------------------------------------------------------------------
    def _send(self, data: bytes) -> None:
        self.link.send(data)

    def _receive(self, timeout: float, drain: bool = False) -> list[pr.Message]:
        """Wait up to ``timeout`` for bytes; return the messages they complete.

        ``drain``: also read everything else already waiting (the newest sample is then
        among the messages).
        """
        data = self.link.receive(timeout, drain)
        return self.reader.feed(data) if data else []

    def _sample(self, m: pr.Telemetry, received: float) -> Sample | None:
        """The sample of a TELEMETRY
        (:meth:`~servolab.hardware.telemetry.TelemetryStream.sample`); a restart disarms
        this host's view of the device."""
        try:
            return self._stream.sample(m, received)
        except DeviceRestarted:
            self._armed = False
            raise

    def _wait_for_telemetry(self, drain: bool, since: float) -> None:
        """Fill the queue with at least one TELEMETRY (all that is waiting if ``drain``).

        The link timeout runs from ``since``: the last NEW sample or the caller's start,
        whichever is later (a host that was busy between two reads does not blame the
        link for its own absence; duplicates and older samples do not keep it alive).
        Each wait is at most a period; after one that brought nothing,
        :attr:`interrupt` is called.
        """
        while True:
            left = since + self.link_timeout - time.perf_counter()
            # what is waiting counts, even late; a wait is at most a period
            msgs = self._receive(max(0.0, min(left, self.period)), drain=drain)
            now = time.perf_counter()
            for msg in msgs:
                if isinstance(msg, pr.Telemetry):
                    self._queue.append((msg, now))
                elif isinstance(msg, pr.Counters):  # a late answer to STATUS
                    self.last_counters = msg.as_dict()
                elif isinstance(msg, pr.Info):  # only HELLO is answered by INFO
                    if self._extra_infos > 0 and not self._arm_acked:
                        self._extra_infos -= 1  # the answer to a retried HELLO
                        continue
                    self._armed = False
                    raise DeviceRestarted(
                        f"device restarted: unsolicited INFO from {self.url} (it was reset, "
                        "or another HELLO reached it); it is disarmed at 0 V"
                    )
            if self._queue:
                return
            if self.interrupt is not None:
                self.interrupt()
            if left <= 0:
                raise self._link_lost(now)

    def _link_lost(self, now: float) -> LinkLost:
        gap = now - self._last_rx
        self._armed = False
        old = f"; {self.duplicates} duplicate or older samples dropped" if self.duplicates else ""
        return LinkLost(
            f"link lost: no {'new ' if old else ''}telemetry from {self.url} for "
            f"{gap * 1e3:.0f} ms (the "
            f"device sends a sample every {self.period * 1e3:g} ms; link timeout "
            f"{self.link_timeout * 1e3:.0f} ms{old})"
        )

    def read_all(self) -> list[Sample]:
        """Every new sample waiting, in order (blocks until there is one).

        Reads everything the link holds, so the last sample is the newest the device
        sent. Duplicates and older samples are dropped.

        Raises
        ------
        LinkLost
            No telemetry for :attr:`link_timeout`, or the link closed.
        WatchdogTripped
            The device reports its watchdog tripped while this host had it armed.
        DeviceError
            The device is no longer armed (reset, or another host), or sent an INFO.
            Both carry the samples received with the fault in ``samples`` (the one that
            showed it last), so that a caller's log loses none.
        """
        self._need_info()
        samples: list[Sample] = []
        since = max(self._last_rx, time.perf_counter())
        try:
            while not samples:
                if not self._queue:
                    try:
                        self._wait_for_telemetry(drain=True, since=since)
                    except DeviceError:  # an unsolicited INFO: the samples before it
                        self._take_queue(samples)
                        raise
                self._take_queue(samples)
                if not samples:  # only duplicates or older samples came: not a live link
                    now = time.perf_counter()
                    if now > since + self.link_timeout:
                        raise self._link_lost(now)
                    if self.interrupt is not None:
                        self.interrupt()
        except DeviceError as exc:  # a restart: the samples received before it
            self.samples += len(samples)
            exc.samples = samples
            raise
        self._last_rx = time.perf_counter()
        self.samples += len(samples)
        try:
            self._check(samples[-1])
        except (WatchdogTripped, DeviceError) as exc:
            exc.samples = samples  # the batch that showed it, for the caller's log
            raise
        return samples

    def _take_queue(self, samples: list[Sample]) -> None:
        """Move the queued TELEMETRY into ``samples`` (the new ones, in order)."""
        while self._queue:
            m, rx = self._queue.pop(0)
            s = self._sample(m, rx)
            if s is not None:
                samples.append(s)

    def read(self, latest: bool = True) -> Sample:
        """The next telemetry sample (blocks until it arrives).

        Parameters
        ----------
        latest : bool
            If several samples are waiting, return the newest (the older ones still
            feed the differentiator and are counted in ``skipped``); False: the oldest
            not yet returned.

        Raises
        ------
        LinkLost
            No telemetry for :attr:`link_timeout`, or the link closed.
        WatchdogTripped
            The device reports its watchdog tripped while this host had it armed.
        DeviceError
            The device is no longer armed (reset, or another host), or sent an INFO.
        """
        self._need_info()
        if latest:
            samples = self.read_all()
            self.skipped += len(samples) - 1
            return samples[-1]
        since = max(self._last_rx, time.perf_counter())
        while True:
            if not self._queue:
                self._wait_for_telemetry(drain=False, since=since)
            m, rx = self._queue.pop(0)
            s = self._sample(m, rx)
            if s is None and time.perf_counter() > since + self.link_timeout:
                raise self._link_lost(time.perf_counter())
            if s is not None:
                self._last_rx = time.perf_counter()
                self.samples += 1
                self._check(s)
                return s

    def _check(self, s: Sample) -> None:
        """Remember ``s`` as the last sample; raise on a trip or a lost arm."""
        self._last_sample = s
        if self._armed and s.tripped:
            self._armed = False
            raise WatchdogTripped(
                f"watchdog tripped: the device at {self.url} received no valid command for "
                f"more than {self.watchdog_ms} ms and set its output to zero (sample {s.seq}, "
                f"device time {s.t:.3f} s); it stays at zero until re-armed"
            )
        if self._armed and not s.armed and self._arm_acked:
            self._armed = False
            raise DeviceError(
                f"the device at {self.url} is no longer armed (another host disarmed it?)"
            )
        if s.armed:
            self._arm_acked = True

    @property
    def last(self) -> Sample | None:
        """The last sample :meth:`read` returned."""
        return self._last_sample

    def write(self, volts: float, seq: int | None = None) -> float:
        """Send the command ``volts`` [V] answering sample ``seq`` (default: the last read).

        The value is clamped to the device's limit and rounded to the protocol's 1 mV;
        returns the voltage sent. Raises ``ValueError`` for a non-finite value (nothing
        is sent: the device holds its output until its watchdog trips).
        """
        info = self._need_info()
        v = float(volts)
        if not math.isfinite(v):
            raise ValueError(f"command {volts!r} V is not a finite number")
        mv = int(round(controllers.saturate(v * 1000.0, float(info.u_limit_mv))))
        if seq is None:
            seq = self._last_sample.seq if self._last_sample is not None else 0
        self._send(pr.Command(seq % pr.SEQ_MOD, mv).frame())
        return mv / 1000.0

    def check_watchdog(self, watchdog_ms: int | None) -> int:
        """The ARM field for ``watchdog_ms`` (None: 0, the device's default); raises
        ``ValueError`` naming the allowed range (``docs/protocol.md`` section 13)."""
        if watchdog_ms is None:
            return 0
        lo, hi = self.watchdog_range
        if isinstance(watchdog_ms, bool) or not isinstance(watchdog_ms, int):
            raise ValueError(f"watchdog_ms={watchdog_ms!r} must be an integer in {lo}..{hi} ms")
        if not lo <= watchdog_ms <= hi:
            raise ValueError(
                f"watchdog_ms={watchdog_ms} must be in {lo}..{hi} ms on this device "
                f"(at least 20 ms and two periods of {self.period * 1e3:g} ms)"
            )
        return watchdog_ms

    def arm(self, watchdog_ms: int | None = None, timeout: float | None = None) -> Sample:
        """Enable the output (clears a trip) and wait until the telemetry shows it armed.

        ``watchdog_ms`` sets the device's watchdog (default: the device's default, INFO's
        ``watchdog_ms``). ARM is resent after every sample that shows neither ``ARMED``
        nor ``ARM_REJECTED``, for at most ``timeout`` (default max(0.5 s, 20 periods)).
        Returns the newest armed sample: everything older was read and dropped, so the
        first command answers a fresh sample.
        """
        wd = self.check_watchdog(watchdog_ms)
        self._send(pr.Arm(wd).frame())
        self._armed, self._arm_acked = False, False
        deadline = time.perf_counter() + (
            timeout if timeout is not None else max(0.5, 20 * self.period)
        )
        while True:
            s = self.read()
            # accepted: ARMED, no rejection and no command yet (section 7.2); a sample
            # sent before the device read this ARM may show an earlier arm's state
            if s.armed and not s.arm_rejected and s.cmd_seq is None:
                self._watchdog_ms = wd or None
                self._armed = self._arm_acked = True
                return s
            if s.arm_rejected and not (s.armed and s.cmd_seq is not None):
                lo, hi = self.watchdog_range
                raise DeviceError(
                    f"the device at {self.url} rejected ARM with watchdog_ms={wd} "
                    f"(0 = default, or {lo}..{hi} ms; and it needs a handshake first)"
                )
            if time.perf_counter() > deadline:
                raise DeviceError(f"the device at {self.url} did not arm (flags 0x{s.flags:02X})")
            # keep the arm alive if the device missed it (e.g. a corrupted frame)
            self._send(pr.Arm(wd).frame())

    def disarm(self) -> None:
        """Zero output, disarmed (not a fault)."""
        self._armed = False
        self._send(pr.Disarm().frame())

    @property
    def armed(self) -> bool:
        """This host has armed the device (and no trip or loss has been seen since)."""
        return self._armed

    def stop(self) -> None:
        """Safe stop: zero command, disarm, close. Never raises; safe to call twice."""
        if self.link.is_open and self.info is not None:
            last = self._last_sample
            seq = 0 if last is None else last.seq % pr.SEQ_MOD  # answers the newest sample
            try:
                self._send(b"\x00" + pr.Command(seq, 0).frame() + pr.Disarm().frame())
                self.link.flush()
            except Exception:  # noqa: BLE001 - the link may be gone; closing is what matters
                pass
        self.close()

    def device_counters(self, timeout: float | None = None) -> dict[str, int] | None:
        """The device's error counts since the HELLO (STATUS -> COUNTERS): lost encoder
        steps, received and sent bytes dropped, tick overruns, watchdog trips; None if
        no answer came within ``timeout`` (default max(50 ms, 5 periods)): a device
        without STATUS (it is optional in version 2), or a lost link. Never raises.
        Telemetry read meanwhile is kept for :meth:`read`."""
        if not self.link.is_open or self.info is None:
            return None
        wait = max(0.05, 5 * self.period) if timeout is None else float(timeout)
        deadline = time.perf_counter() + wait
        try:
            self._send(pr.Status().frame())
            while time.perf_counter() < deadline:
                for msg in self._receive(min(deadline - time.perf_counter(), self.period)):
                    if isinstance(msg, pr.Counters):
                        self.last_counters = msg.as_dict()
                        return self.last_counters
                    if isinstance(msg, pr.Telemetry):
                        self._queue.append((msg, time.perf_counter()))
        except (LinkLost, OSError, serial.SerialException):
            return None
        return None

    def counters(self) -> dict[str, int]:
        """Host-side link counters: samples, missed, skipped, bad frames by kind."""
        return {
            "samples": self.samples,
            "missed": self.missed,
            "skipped": self.skipped,
            "dropped_old": self.duplicates,
            **{f"bad_{k}": v for k, v in self.reader.errors.items()},
        }
