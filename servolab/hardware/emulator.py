"""The emulated turntable: the firmware of ``docs/protocol.md`` over a realistic plant.

Three layers, each usable alone:

* :class:`Firmware`, the device's protocol state machine with explicit times (no clock,
  no I/O): frames in, INFO replies and TELEMETRY frames out, the watchdog.
* :class:`EmulatedPlant`, the section V servo with Stribeck friction, a position
  ripple, the voltage limit and an incremental encoder (a scenario's plant, by default
  exp-1's), integrated over each sample with the command held
  (:func:`servolab.kernels.plant.zoh_step`).
* :class:`Emulator`, both in real time over a TCP socket (one host at a time; it
  outlives hosts that disconnect) or a pseudo-terminal, with fault injection for tests.

``servolab emulate --listen HOST:PORT`` and ``--pty`` run :class:`Emulator`.
"""

from __future__ import annotations

import errno
import math
import os
import random
import select
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from servolab import scenarios
from servolab.data import layout as md
from servolab.data.scenario import Scenario
from servolab.hardware import checks
from servolab.hardware import protocol as pr
from servolab.kernels import controllers, rk4
from servolab.kernels import plant as pkern

#: Name the emulator reports in INFO.
DEVICE_NAME = "servolab-emu"
#: Largest voltage the protocol's millivolt field can carry [V].
MAX_VOLTS = 32.767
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
#: The default watchdog time [ms] at rates where two periods are shorter.
DEFAULT_WATCHDOG_MS = 50
#: A modelled bootloader (``boot_s``) stays silent this long after the last byte it
#: received [s] (an stk500v2 bootloader waits longer while bytes arrive).
BOOT_BYTE_WAIT_S = 0.5


def default_watchdog_ms(period_us: int) -> int:
    """The default watchdog of a device of this period [ms]: 50, or two periods rounded
    up where that is longer (30 Hz: 67 ms; ``docs/protocol.md`` section 13)."""
    return max(DEFAULT_WATCHDOG_MS, pr.watchdog_range(period_us)[0])


def _alive(sock: socket.socket) -> bool:
    """A connected socket whose peer has not closed it (no data is consumed)."""
    try:
        return sock.recv(1, socket.MSG_PEEK) != b""
    except BlockingIOError:
        return True
    except OSError:
        return False


# -- firmware ---------------------------------------------------------------------------
class Firmware:
    """The device side of protocol version 2, driven by explicit times ``now`` [s].

    Section 6 of ``docs/protocol.md`` (what power-on, HELLO, ARM, DISARM and a trip
    change) is :meth:`power_on`, :meth:`receive` and :meth:`tick`.

    Parameters
    ----------
    period : float
        Sampling period [s] (the device is the clock: one TELEMETRY per :meth:`tick`).
    counts_per_rev : int
        Encoder counts per revolution.
    u_limit : float
        Output voltage limit [V]; commands are clamped to it.
    watchdog_ms : int, optional
        Default watchdog time [ms] (HELLO restores it; an ARM may set another); default
        :func:`default_watchdog_ms` of the period.
    name : str
        Reported in INFO (at most 16 ASCII bytes).
    seq_start : int
        ``seq`` of the first tick after power-on (any u32; tests start near the wrap).
    """

    def __init__(
        self,
        period: float = 0.01,
        counts_per_rev: int = 10000,
        u_limit: float = 10.0,
        watchdog_ms: int | None = None,
        name: str = DEVICE_NAME,
        seq_start: int = 0,
    ):
        if not (math.isfinite(period) and 1e-3 <= period <= 1.0):
            raise ValueError(f"period={period!r} s must be in 0.001..1 (1..1000 Hz)")
        self.period = float(period)
        self.period_us = int(round(self.period * 1e6))
        if watchdog_ms is None:
            watchdog_ms = default_watchdog_ms(self.period_us)
        lo, hi = pr.watchdog_range(self.period_us)
        if not (isinstance(watchdog_ms, int) and lo <= watchdog_ms <= hi):
            raise ValueError(
                f"watchdog_ms={watchdog_ms!r} must be an integer in {lo}..{hi} "
                f"(at least 20 ms and two periods of {self.period * 1e3:g} ms)"
            )
        if not (isinstance(seq_start, int) and 0 <= seq_start < pr.SEQ_MOD):
            raise ValueError(f"seq_start={seq_start!r} must be an integer in 0..{pr.SEQ_MOD - 1}")
        self.counts_per_rev = int(counts_per_rev)
        self.u_limit_mv = int(round(min(u_limit, MAX_VOLTS) * 1000))
        self.default_watchdog_ms = int(watchdog_ms)
        self.name = name.encode("ascii")[:16].ljust(16, b"\x00")
        self.seq_start = int(seq_start)
        self.on_hello = None  # called on every HELLO (the emulator homes its plant)
        self.arms = 0  # ARMs accepted since this object was made (tests)
        self.power_on()

    def power_on(self) -> None:
        """Power-on state: disarmed, zero output, no handshake, counters zero,
        ``seq`` at ``seq_start``."""
        self.reader = pr.FrameReader(pr.HOST_TO_DEVICE)
        self.seq = self.seq_start
        self.handshake = False
        self.tripped = False
        self.arm_rejected = False
        self.watchdog_ms = self.default_watchdog_ms
        self._zero()
        self.last_command = -math.inf
        self.trip_time: float | None = None
        self._reset_counts()

    def _reset_counts(self) -> None:
        """COUNTERS since this power-on or HELLO (the emulator adds its own: bytes it
        could not send, ticks it ran more than a period late)."""
        self.counts = dict.fromkeys(
            ("encoder_errors", "rx_dropped", "tx_dropped", "tick_overruns", "watchdog_trips"), 0
        )

    @property
    def output(self) -> float:
        """The output voltage applied now [V]."""
        return self.output_mv / 1000.0

    @property
    def has_command(self) -> bool:
        """A command is being applied (``cmd_seq`` names it)."""
        return self.cmd_seq is not None

    def info(self) -> pr.Info:
        """The INFO message this device sends in answer to HELLO."""
        return pr.Info(
            pr.PROTOCOL_VERSION,
            self.period_us,
            self.counts_per_rev,
            self.u_limit_mv,
            self.default_watchdog_ms,
            self.name,
        )

    def _zero(self) -> None:
        """Disarmed, zero output, no command, nothing pending, not saturated."""
        self.armed = False
        self.output_mv = 0
        self.cmd_seq: int | None = None
        self.saturated = False
        self.pending: tuple[int, int] | None = None

    def _hello(self, msg: pr.Hello) -> bytes:
        self._zero()
        self._reset_counts()
        self.tripped = self.arm_rejected = False
        self.watchdog_ms = self.default_watchdog_ms
        self.handshake = msg.version == pr.PROTOCOL_VERSION
        if self.on_hello is not None:
            self.on_hello()
        return self.info().frame()

    def _arm(self, msg: pr.Arm, now: float) -> None:
        lo, hi = pr.watchdog_range(self.period_us)
        w = msg.watchdog_ms
        if not self.handshake or (w != 0 and not lo <= w <= hi):
            self.arm_rejected = True
            return
        self._zero()
        self.watchdog_ms = w or self.default_watchdog_ms
        self.armed, self.tripped, self.arm_rejected, self.trip_time = True, False, False, None
        self.last_command = now
        self.arms += 1

    def _messages(self, data: bytes):
        """The valid messages of ``data``, one frame at a time (so that the counters a
        HELLO resets count exactly the frames after it)."""
        parts = data.split(b"\x00")
        for i, part in enumerate(parts):
            yield from self.reader.feed(part if i == len(parts) - 1 else part + b"\x00")

    def receive(self, data: bytes, now: float) -> list[bytes]:
        """Bytes from the host at time ``now``; returns frames to send back at once (INFO)."""
        replies = []
        for msg in self._messages(data):
            if isinstance(msg, pr.Hello):
                replies.append(self._hello(msg))
                self.reader.errors = dict.fromkeys(self.reader.errors, 0)  # counted per session
            elif isinstance(msg, pr.Arm):
                self._arm(msg, now)
            elif isinstance(msg, pr.Command):
                if self.armed:
                    self.pending = (msg.seq, msg.millivolts)
                    self.last_command = now
            elif isinstance(msg, pr.Disarm):
                self._zero()  # a trip stays visible
            elif isinstance(msg, pr.Status):
                replies.append(
                    pr.Counters(**{k: v & 0xFFFF for k, v in self.counts.items()}).frame()
                )
        return replies

    def flags(self) -> int:
        """The TELEMETRY flags of the present state."""
        return (
            (pr.FLAG_ARMED if self.armed else 0)
            | (pr.FLAG_WATCHDOG_TRIPPED if self.tripped else 0)
            | (pr.FLAG_SATURATED if self.saturated else 0)
            | (pr.FLAG_HANDSHAKE if self.handshake else 0)
            | (pr.FLAG_COMMAND if self.cmd_seq is not None else 0)
            | (pr.FLAG_ARM_REJECTED if self.arm_rejected else 0)
        )

    def tick(self, now: float, count: int, watchdog_now: float | None = None) -> bytes:
        """Sample at time ``now``: watchdog, apply the latest command, TELEMETRY frame.

        ``watchdog_now`` is the time on the clock :meth:`receive` was given (default
        ``now``; on a real device both are the one clock).
        """
        wd_now = now if watchdog_now is None else watchdog_now
        if self.armed and (wd_now - self.last_command) * 1000.0 > self.watchdog_ms:
            self._zero()
            self.tripped = True
            self.trip_time = now
            self.counts["watchdog_trips"] += 1
        if self.armed and self.pending is not None:
            seq, mv = self.pending
            self.pending = None
            limit = self.u_limit_mv
            self.output_mv = int(controllers.saturate(float(mv), float(limit)))
            self.saturated = self.output_mv != mv
            self.cmd_seq = seq
        e = self.reader.errors
        frame = pr.Telemetry(
            self.seq,
            int(round(now * 1e6)) % pr.SEQ_MOD,
            int(count),
            self.output_mv,
            0 if self.cmd_seq is None else self.cmd_seq,
            self.flags(),
            e["cobs"] & 0xFFFF,
            e["crc"] & 0xFFFF,
            e["type"] & 0xFFFF,
        ).frame()
        self.seq = (self.seq + 1) % pr.SEQ_MOD
        return frame


# -- plant ----------------------------------------------------------------------------
class EmulatedPlant:
    """A scenario's plant behind the device's output stage and encoder.

    Parameters
    ----------
    scenario : Scenario
        Plant (section V values, ``friction``, ``ripple_*``, ``u_limit``, ``La``),
        ``encoder_resolution`` [rad/count] (0: 2^20 counts/rev) and ``q0``, ``qdot0``.
    substeps : int
        RK4 sub-steps per sample.
    """

    def __init__(self, scenario: Scenario, substeps: int = 10):
        self.scenario = scenario
        res = scenario.encoder_resolution or 2 * math.pi / 2**20
        self.counts_per_rev = int(round(2 * math.pi / res))
        self.resolution = 2 * math.pi / self.counts_per_rev
        m = md.pack(scenario)
        self._pp, self._fp, self._fcode = m.pp0, m.fp0, int(m.ints[md.I_FRICTION])
        self.substeps = int(substeps)
        n = md.n_plant(scenario)
        self._work = rk4.Stages(np.empty((4, n)), np.empty(n))
        self.x = np.zeros(n)
        self.step(0.0, 1e-3)  # compile (or load) the kernels now, not in the first tick
        self.reset()
        self.count()

    def reset(self) -> None:
        """Home the table: back to the scenario's initial state."""
        self.x[:] = md.initial_plant_state(self.scenario)

    def count(self) -> int:
        """The encoder count now (nearest count, :func:`servolab.kernels.plant.encoder_count`)."""
        return int(pkern.encoder_count(float(self.x[0]), self.resolution))

    def step(self, volts: float, period: float) -> None:
        """Integrate over ``period`` with ``volts`` held (the plant sees at most u_limit)."""
        u = controllers.saturate(float(volts), float(self.scenario.u_limit))
        pkern.zoh_step(
            self.x, u, period, self.substeps, self._pp, self._fcode, self._fp, self._work
        )


# -- the real-time emulator -----------------------------------------------------------
@dataclass
class Faults:
    """Fault injection on the emulator's side of the link (all off by default).

    ``mute``: stop sending telemetry (the link stays open). ``corrupt``, ``truncate``,
    ``garbage``: probability per TELEMETRY frame of flipping one bit of it, cutting it
    short, or sending random bytes before it. ``deaf``: ignore every received byte.
    """

    mute: bool = False
    deaf: bool = False
    corrupt: float = 0.0
    truncate: float = 0.0
    garbage: float = 0.0
    seed: int = 0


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
        rate_hz = checks.rate_hz(rate_hz)
        self.scenario = sc
        self.period = 1.0 / rate_hz
        self.firmware = Firmware(
            self.period, 1, sc.u_limit, watchdog_ms, seq_start=seq_start
        )  # checks the arguments before the plant compiles
        self.plant = EmulatedPlant(sc, substeps)
        self.firmware.counts_per_rev = self.plant.counts_per_rev
        self.firmware.on_hello = self._on_hello
        self._hold = True
        self.faults = faults or Faults()
        self._rng = random.Random(self.faults.seed)
        self.record = record
        self.sent: deque[pr.Telemetry] = deque(maxlen=100_000)  # telemetry as meant
        self.lateness: deque[float] = deque(maxlen=100_000)  # tick run time - schedule [s]
        self.injected = {"corrupt": 0, "truncate": 0, "garbage": 0}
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

    def _on_hello(self) -> None:
        self.plant.reset()  # every session starts from the scenario's initial state ...
        self._hold = True  # ... and stays there until armed (see _step_plant)

    def _step_plant(self) -> None:
        """One period of the plant with the device's output held.

        After a HELLO the table is held at the scenario's initial state until the device
        is first armed (a brake, as it were): with the load torque it would otherwise
        creep by an amount that depends on how long the host took to arm, and every
        run would start differently.
        """
        if self.firmware.armed:
            self._hold = False
        if not self._hold:
            self.plant.step(self.firmware.output, self.period)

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

    def _outgoing(self, frame: bytes) -> bytes:
        """The bytes that go on the wire for a TELEMETRY frame, after fault injection.

        With ``record``, ``sent`` keeps every TELEMETRY as the firmware meant it (for
        tests: whatever the host accepts must be one of these); ``injected`` counts the
        faults by kind.
        """
        f, rng = self.faults, self._rng
        if self.record:
            self.sent.append(pr.decode(frame[:-1]))
        out = frame
        if f.corrupt and rng.random() < f.corrupt:
            b = bytearray(frame)
            b[rng.randrange(len(b) - 1)] ^= 1 << rng.randrange(8)
            out = bytes(b)
            self.injected["corrupt"] += 1
        if f.truncate and rng.random() < f.truncate:
            out = out[: rng.randrange(1, len(out) - 1)] + b"\x00"
            self.injected["truncate"] += 1
        if f.garbage and rng.random() < f.garbage:
            out = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 12))) + out
            self.injected["garbage"] += 1
        return out

    def _tick(self, now: float) -> bytes:
        """The sample due at ``now`` [s since the session's start], judged by the watchdog
        at that time on its clock (:meth:`_watchdog_clock`), however late this process runs
        it: a device's tick runs on its timer, so a tick run late must not see the host's
        silence as longer than it was at the tick's time (a trip a sample early)."""
        frame = self.firmware.tick(now, self.plant.count(), now - self._stalled_for)
        self._step_plant()
        return frame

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
            self._step_plant()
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
                    self.firmware.power_on()
                    self._on_hello()  # homed and held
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
                    client = self._send(client, self._outgoing(frame))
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
                    self._write_pty(self._outgoing(frame))

    def _write_pty(self, data: bytes) -> None:
        try:
            os.write(self._master, data)
        except OSError as exc:  # nobody reading: the bytes are lost, as on a UART
            if exc.errno not in (errno.EAGAIN, errno.EIO):
                raise


# -- faster than real time ------------------------------------------------------------
class VirtualPort:
    """The emulated device behind a pyserial-like port, stepped in device time in-process.

    No thread and no socket: a :meth:`read` that finds nothing waiting runs the next tick
    of the emulator's firmware and plant (as :class:`Emulator` does in real time), and a
    :meth:`write` reaches the firmware at the device time of the latest tick, so every
    command is on time. The samples are those of the real-time emulator for the same
    scenario and faults when no command there is late. Device time runs at most
    ``speedup`` times faster than wall time (``math.inf``: as fast as the host goes).

    Parameters
    ----------
    emulator : Emulator
        Its firmware, plant and faults are used (it must not be serving).
    speedup : float
        Device seconds per wall second, at most (>= 1, or ``math.inf``).
    """

    def __init__(self, emulator: Emulator, speedup: float = math.inf):
        check_speedup(speedup)
        self.emulator = emulator
        self.speedup = float(speedup)
        self.url = f"virtual://{emulator.scenario.name}?speedup={speedup:g}"
        self.is_open = True
        self._rx = bytearray()
        self._k = 0  # ticks since power-on
        self._now = 0.0  # device time of the latest tick [s]
        self._wall0: float | None = None
        emulator.firmware.power_on()
        emulator._on_hello()  # homed and held
        emulator.sessions = 1

    @property
    def device_time(self) -> float:
        """Device time of the latest tick [s]."""
        return self._now

    def _tick(self) -> None:
        emu = self.emulator
        now = self._k * emu.period
        if self._wall0 is None:
            self._wall0 = time.perf_counter()
        elif math.isfinite(self.speedup):
            ahead = now / self.speedup - (time.perf_counter() - self._wall0)
            if ahead > 0:
                time.sleep(ahead)
        frame = emu.firmware.tick(now, emu.plant.count())
        emu._step_plant()
        self._now = now
        self._k += 1
        if not emu.faults.mute:
            self._rx += emu._outgoing(frame)

    # pyserial's interface, as far as Rig uses it
    def read(self, size: int = 1) -> bytes:
        """Waiting bytes (the next tick's telemetry if none), at most ``size``."""
        if not self.is_open:
            raise OSError("virtual port is closed")
        if not self._rx:
            self._tick()
        out = bytes(self._rx[:size])
        del self._rx[:size]
        return out

    def write(self, data: bytes) -> int:
        """Bytes to the firmware, at the device time of the latest tick."""
        if not self.is_open:
            raise OSError("virtual port is closed")
        if not self.emulator.faults.deaf:
            for reply in self.emulator.firmware.receive(bytes(data), self._now):
                self._rx += reply
        return len(data)

    def reset_input_buffer(self) -> None:
        """Drop what the device sent and the host did not read."""
        self._rx.clear()

    def flush(self) -> None:
        """Nothing to flush: a write reaches the firmware at once."""

    def close(self) -> None:
        """Close: the device disarms (as the emulator does when a host disconnects)."""
        if self.is_open:
            self.is_open = False
            self.emulator.firmware.power_on()


def check_speedup(speedup: float) -> None:
    """``speedup`` must be a number >= 1 (``math.inf``: unpaced); ``ValueError`` otherwise."""
    ok = isinstance(speedup, (int, float)) and not isinstance(speedup, bool)
    if not (ok and speedup >= 1 and not math.isnan(speedup)):
        raise ValueError(
            f"speedup={speedup!r} must be a number >= 1 (device seconds per wall second; "
            "math.inf: as fast as possible)"
        )
