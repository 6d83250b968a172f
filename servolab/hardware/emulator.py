"""The emulated turntable in real time: :class:`Emulator` serves a device over TCP or a pty.

The emulated turntable is built in layers, each usable alone:

* :class:`~servolab.hardware.emulated_firmware.Firmware`, the device's protocol state machine
  with explicit times (no clock, no I/O);
* :class:`~servolab.hardware.emulated_plant.EmulatedPlant`, a scenario's plant behind
  the output stage and the encoder;
* :class:`~servolab.hardware.fault_injection.FaultInjector`, faults on the telemetry;
* :class:`~servolab.hardware.emulated_device.EmulatedDevice`, the three together;
* :class:`Emulator` (this module) serves that device in real time over a TCP socket (one
  host at a time; it outlives hosts that disconnect) or a pseudo-terminal, and
  :class:`~servolab.hardware.virtual_port.VirtualPort` in device time, in-process.

``servolab emulate --listen HOST:PORT`` and ``--pty`` run :class:`Emulator`.
"""

from __future__ import annotations

import errno
import math
import os
import select
import socket
import threading
import time
from collections import deque

import numpy as np

from servolab import scenarios
from servolab.data.scenario import Scenario
from servolab.hardware import arg_checks
from servolab.hardware.emulated_device import EmulatedDevice
from servolab.hardware.emulated_firmware import Firmware
from servolab.hardware.emulated_plant import EmulatedPlant
from servolab.hardware.fault_injection import Faults

#: Samples an emulator that fell behind its clock sends late rather than skips.
MAX_CATCH_UP = 50
#: A tick more than this many periods overdue means the emulator itself was descheduled:
#: it then catches up paced by the host (see ``Emulator._tick_due``).
CATCH_UP_SLACK = 0.25
#: While catching up, a sample waits at most this many periods for the host's answer to
#: the previous one.
CATCH_UP_GATE = 0.5
#: Time one pass of the emulator's loop may take working (a tick, a read) [s].
LOOP_WORK = 1e-3
#: Lost time above this is a stall of the emulator, not counted by the watchdog [s].
STALL_NOTED = 1e-3
#: A modelled bootloader (``boot_s``) stays silent this long after the last byte it
#: received [s] (an stk500v2 bootloader waits longer while bytes arrive).
BOOT_BYTE_WAIT_S = 0.5


def _alive(sock: socket.socket) -> bool:
    """A connected socket whose peer has not closed it (no data is consumed)."""
    try:
        return sock.recv(1, socket.MSG_PEEK) != b""
    except BlockingIOError:
        return True
    except OSError:
        return False


# -- the real-time emulator -----------------------------------------------------------
class Emulator:
    """The firmware and plant in real time over TCP (``listen``) or a pseudo-terminal.

    Parameters
    ----------
    scenario : str or Scenario
        The plant (default ``"exp-1"``).
    rate_hz : float
        Sampling rate of the device [Hz].
    watchdog_ms : int, optional
        Default watchdog time [ms] (default: 50, or two periods rounded up if longer).
    substeps : int
        RK4 sub-steps of the plant per sample.
    faults : Faults, optional
        Fault injection (tests).
    record : bool
        Keep every TELEMETRY sent in ``sent`` (tests).
    seq_start : int
        ``seq`` of the first sample of each power-on (each TCP connection); near 2^32
        to try a host on the wrap.
    boot_s : float
        A board that resets when its port is opened (an Arduino Mega's DTR): after each
        TCP connection (over a pty: after the start) the device is a silent bootloader
        for ``boot_s`` seconds, and for :data:`BOOT_BYTE_WAIT_S` after any byte it
        receives meanwhile (which it drops); then the firmware powers on.

    Notes
    -----
    A TCP connection is a power-on: the firmware starts afresh (disarmed, ``seq`` at
    ``seq_start``) and the plant is homed. A second host that connects while one is
    served is disconnected at once. Over a pty there is one session. Every HELLO homes
    the plant (the emulated table goes back to the scenario's initial state, as if the
    rig had been homed). If the process is descheduled (a busy desktop, or a virtual
    machine paused by its host), it catches up without outrunning the host: each overdue
    sample is sent as soon as the host has answered the previous one (or after
    ``CATCH_UP_GATE`` periods), each with its own device time, so the device-clocked
    sequence of samples and commands is what a real device would have seen. Beyond
    ``MAX_CATCH_UP`` samples behind, samples are skipped. The stall is not counted
    against the watchdog.
    """

    def __init__(
        self,
        scenario: str | Scenario = "exp-1",
        rate_hz: float = 100.0,
        watchdog_ms: int | None = None,
        *,
        substeps: int = 10,
        faults: Faults | None = None,
        record: bool = False,
        seq_start: int = 0,
        boot_s: float = 0.0,
    ):
        sc = scenarios.get(scenario) if isinstance(scenario, str) else scenario
        rate_hz = arg_checks.rate_hz(rate_hz)
        self.scenario = sc
        self.period = 1.0 / rate_hz
        self.device = EmulatedDevice(
            sc, self.period, watchdog_ms, substeps=substeps, faults=faults,
            record=record, seq_start=seq_start,
        )  # fmt: skip
        self.record = record
        self.lateness: deque[float] = deque(maxlen=100_000)  # tick run time - schedule [s]
        if not (isinstance(boot_s, (int, float)) and 0.0 <= boot_s <= 60.0):
            raise ValueError(f"boot_s={boot_s!r}: seconds in 0..60")
        self.boot_s = float(boot_s)
        self._booting_until = -math.inf  # perf_counter time the modelled bootloader ends
        self._restart = threading.Event()
        self.restarts = 0
        self.sessions = 0
        #: How the last host left the device (``armed``, ``tripped``, ``output_mv`` when
        #: its connection closed): a safe stop leaves it disarmed, untripped, at 0 mV.
        self.session_end: dict | None = None
        self.rejected = 0
        self.stalls = 0
        self._stalled_for = 0.0  # this session's stalls in all [s]
        self._selected: float | None = None  # when the last select returned
        self._gate_since: float | None = None
        self._stalled = False  # the process was descheduled since the last tick
        self._last_tick_at = -math.inf  # when the last tick ran [perf_counter s]
        self.address: tuple[str, int] | None = None
        self.device_path: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._listener: socket.socket | None = None

    # -- public -------------------------------------------------------------------
    @property
    def firmware(self) -> Firmware:
        """The device's firmware (``device``)."""
        return self.device.firmware

    @property
    def plant(self) -> EmulatedPlant:
        """The device's plant (``device``)."""
        return self.device.plant

    @property
    def faults(self) -> Faults:
        """The faults injected (change them on the fly)."""
        return self.device.faults

    @property
    def sent(self) -> deque:
        """Every TELEMETRY as the firmware meant it (with ``record``)."""
        return self.device.injector.sent

    @property
    def injected(self) -> dict[str, int]:
        """Faults injected so far, by kind."""
        return self.device.injector.injected

    @property
    def url(self) -> str:
        """The pyserial URL a host opens (``socket://host:port`` or the pty path)."""
        if self.device_path is not None:
            return self.device_path
        if self.address is None:
            raise RuntimeError("the emulator is not listening yet")
        return f"socket://{self.address[0]}:{self.address[1]}"

    def listen(self, host: str = "127.0.0.1", port: int = 0) -> str:
        """Bind the TCP listener (port 0: any free port); returns :attr:`url`."""
        ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        ls.bind((host, port))
        ls.listen(2)
        ls.setblocking(False)
        self._listener = ls
        self.address = ls.getsockname()[:2]
        return self.url

    def open_pty(self) -> str:
        """Create a pseudo-terminal; returns the device path a host opens."""
        import tty

        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.device_path = os.ttyname(slave)
        return self.device_path

    def serve_forever(self) -> None:
        """Run until :meth:`stop` (or KeyboardInterrupt); call :meth:`listen` or
        :meth:`open_pty` first."""
        try:
            if self.device_path is not None:
                self._run_pty()
            else:
                if self._listener is None:
                    self.listen()
                self._run_socket()
        finally:
            self._close()

    def start(self) -> Emulator:
        """Serve in a background thread (listening on a free local port unless bound)."""
        if self._listener is None and self.device_path is None:
            self.listen()
        self._thread = threading.Thread(
            target=self.serve_forever, name="servolab-emulator", daemon=True
        )
        self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        """Stop serving (and join the background thread)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    def restart(self) -> None:
        """Restart the device mid-session, as a brown-out would (tests): at its next
        tick the firmware powers on again (disarmed, no handshake, ``seq`` back at
        ``seq_start``, counters zero), the connection stays up."""
        self._restart.set()

    def _power_cycle_if_asked(self) -> None:
        if self._restart.is_set():
            self._restart.clear()
            self.firmware.power_on()
            self.restarts += 1

    def _booting(self, now: float, received: bool) -> bool:
        """Whether the modelled bootloader is still running at ``now`` (perf_counter);
        ``received``: bytes came, which it drops and which keep it waiting."""
        if now >= self._booting_until:
            return False
        if received:
            self._booting_until = max(self._booting_until, now + BOOT_BYTE_WAIT_S)
        return True

    def __enter__(self) -> Emulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- internals ----------------------------------------------------------------
    def timing(self) -> str:
        """How late the ticks ran (the emulator is not a real-time system)."""
        if not self.lateness:
            return "no ticks"
        x = np.asarray(self.lateness) * 1e3
        q = np.percentile(x, [50, 99])
        return (
            f"tick lateness median {q[0]:.3f} ms, p99 {q[1]:.3f} ms, max {x.max():.3f} ms "
            f"over {x.size} ticks; {self.stalls} stall(s) longer than a period"
        )

    def _close(self) -> None:
        if self._listener is not None:
            self._listener.close()
            self._listener = None
        if self.device_path is not None:
            for fd in (self._master, self._slave):
                try:
                    os.close(fd)
                except OSError:
                    pass

    def _tick(self, now: float) -> bytes:
        """The sample due at ``now`` [s since the session's start], judged by the watchdog
        at that time on its clock (:meth:`_watchdog_clock`), however late this process runs
        it: a device's tick runs on its timer, so a tick run late must not see the host's
        silence as longer than it was at the tick's time (a trip a sample early)."""
        return self.device.tick(now, now - self._stalled_for)

    def _watchdog_clock(self, t0: float) -> float:
        """The watchdog's clock [s]: wall time since ``t0`` less this process's stalls.

        The host's commands are stamped with it and each tick is judged at its own time on
        it (:meth:`_tick`), so a stall of the emulator (noted by :meth:`_select`) is not
        counted against the host, and a silence of the host while the emulator runs,
        catching up or not, is.
        """
        return time.perf_counter() - t0 - self._stalled_for

    def _answered(self) -> bool:
        """The host has answered the latest TELEMETRY (or there is nothing to answer)."""
        fw = self.firmware
        if not fw.armed or self.faults.mute:
            return True
        return fw.pending is not None and fw.pending[0] == (fw.seq - 1) & 0xFFFFFFFF

    def _tick_due(self, next_tick: float, now: float) -> bool:
        """Whether the tick scheduled at ``next_tick`` runs at ``now``.

        On schedule a tick runs at its time, answered or not (a late command is the
        host's). After a stall of this process (a tick more than ``CATCH_UP_SLACK``
        periods overdue, or a ``select`` that woke that late), the host was probably
        stalled too (a paused virtual machine stops every process): the tick then waits
        until the host has answered the previous sample, at most ``CATCH_UP_GATE``
        periods, so that catching up does not turn the emulator's stall into late
        commands. So does a tick that would come less than ``1 - CATCH_UP_SLACK``
        periods after the previous one ran (catching up): a real device leaves the host
        a full period.
        """
        if now < next_tick:
            return False
        slack = CATCH_UP_SLACK * self.period
        behind = (
            self._stalled
            or now - next_tick > slack
            or now - self._last_tick_at < self.period - slack  # the host had less than a period
        )
        if behind and not self._answered():
            if self._gate_since is None:
                self._gate_since = now
            if now - self._gate_since < CATCH_UP_GATE * self.period:
                return False
        self._gate_since = None
        self._stalled = False
        self._last_tick_at = now
        return True

    def _select(self, rlist: list, next_tick: float) -> list:
        """``select`` for reading until the next tick (or the catch-up gate); notes a
        wake-up more than ``CATCH_UP_SLACK`` periods late as a stall of this process."""
        t = time.perf_counter()
        wait = self._wait(next_tick, t)
        readable, _, _ = select.select(rlist, [], [], wait)
        done = time.perf_counter()
        # not running when it should have been: woke late, or the loop's work took long
        lost = max(0.0, done - t - wait) + max(0.0, t - (self._selected or t) - LOOP_WORK)
        self._selected = done
        if lost > STALL_NOTED:
            self._stalled_for += lost
        if lost > CATCH_UP_SLACK * self.period:
            self._stalled = True
        if lost > self.period:
            self.stalls += 1
            self.firmware.counts["tick_overruns"] += 1
        return readable

    def _wait(self, next_tick: float, now: float) -> float:
        """How long a ``select`` at ``now`` may block [s]."""
        if self._gate_since is not None:  # waiting for the host's answer
            return max(0.0, self._gate_since + CATCH_UP_GATE * self.period - now)
        return max(0.0, min(next_tick - now, 0.05))

    def _schedule(self, next_tick: float) -> float:
        """The tick to run now, skipping samples more than ``MAX_CATCH_UP`` behind.

        Up to ``MAX_CATCH_UP`` missed samples are caught up, paced by the host
        (:meth:`_tick_due`), each with its own device time, so the host still sees every
        sample. Longer stalls skip the samples (the host sees a gap in ``seq``). The
        stall is not counted against the watchdog (:meth:`_watchdog_clock`).
        """
        n = int((time.perf_counter() - next_tick) / self.period) - MAX_CATCH_UP
        if n <= 0:
            return next_tick
        for _ in range(n):  # the physics goes on; these samples are lost
            self.device.step_plant()
        self.firmware.seq = (self.firmware.seq + n) & 0xFFFFFFFF
        return next_tick + n * self.period

    def _run_socket(self) -> None:
        ls = self._listener
        client: socket.socket | None = None
        t0 = next_tick = time.perf_counter()
        while not self._stop.is_set():
            readable = self._select([ls] if client is None else [ls, client], next_tick)
            if client is not None and client in readable:
                try:
                    data = client.recv(4096)
                except OSError:
                    data = b""
                if not data:  # the host went away: safe state, wait for the next one
                    client = self._drop(client)
                elif self._booting(time.perf_counter(), True):
                    pass  # a bootloader: the bytes are lost
                elif not self.faults.deaf:
                    for reply in self.firmware.receive(data, self._watchdog_clock(t0)):
                        client = self._send(client, reply)
            if ls in readable:
                try:
                    conn, _ = ls.accept()
                except OSError:
                    conn = None
                if conn is not None and client is not None and not _alive(client):
                    client = self._drop(client)  # it left without our noticing yet
                if conn is not None and client is None:
                    conn.setblocking(False)
                    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    client = conn
                    self.device.start_session()  # powered on, homed and held
                    self.sessions += 1
                    t0 = next_tick = time.perf_counter()
                    self._stalled_for = 0.0
                    if self.boot_s:  # the board resets on open: bootloader first
                        self._booting_until = t0 + self.boot_s
                elif conn is not None:  # one host at a time
                    self.rejected += 1
                    conn.close()
            if self._booting(time.perf_counter(), False):
                t0 = next_tick = self._booting_until  # the firmware starts after it
                continue
            if self._tick_due(next_tick, time.perf_counter()):
                self._power_cycle_if_asked()
                next_tick = self._schedule(next_tick)
                self.lateness.append(time.perf_counter() - next_tick)
                frame = self._tick(next_tick - t0)
                next_tick += self.period
                if client is not None and not self.faults.mute:
                    client = self._send(client, self.device.outgoing(frame))
        if client is not None:
            client.close()

    def _drop(self, client: socket.socket) -> None:
        client.close()
        self._end_session()
        return None

    def _end_session(self) -> None:
        """The host is gone: note how it left the device, then power off (disarmed)."""
        fw = self.firmware
        self.session_end = {"armed": fw.armed, "tripped": fw.tripped, "output_mv": fw.output_mv}
        fw.power_on()

    def _send(self, client: socket.socket | None, data: bytes) -> socket.socket | None:
        if client is None:
            return None
        try:
            client.send(data)  # a full buffer drops the frame, as a UART would
        except BlockingIOError:
            self.firmware.counts["tx_dropped"] += len(data)
        except OSError:
            client.close()
            self._end_session()
            return None
        return client

    def _run_pty(self) -> None:
        master = self._master
        self.sessions = 1
        t0 = next_tick = time.perf_counter()
        if self.boot_s:  # powered on with the pty: the bootloader first
            self._booting_until = t0 + self.boot_s
        while not self._stop.is_set():
            readable = self._select([master], next_tick)
            if readable:
                try:
                    data = os.read(master, 4096)
                except OSError as exc:
                    if exc.errno not in (errno.EAGAIN, errno.EIO):
                        raise
                    data = b""
                if data and self._booting(time.perf_counter(), True):
                    data = b""  # a bootloader: the bytes are lost
                if data and not self.faults.deaf:
                    for reply in self.firmware.receive(data, self._watchdog_clock(t0)):
                        self._write_pty(reply)
            if self._booting(time.perf_counter(), False):
                t0 = next_tick = self._booting_until  # the firmware starts after it
                continue
            if self._tick_due(next_tick, time.perf_counter()):
                self._power_cycle_if_asked()
                next_tick = self._schedule(next_tick)
                self.lateness.append(time.perf_counter() - next_tick)
                frame = self._tick(next_tick - t0)
                next_tick += self.period
                if not self.faults.mute:
                    self._write_pty(self.device.outgoing(frame))

    def _write_pty(self, data: bytes) -> None:
        try:
            os.write(self._master, data)
        except OSError as exc:  # nobody reading: the bytes are lost, as on a UART
            if exc.errno not in (errno.EAGAIN, errno.EIO):
                raise
