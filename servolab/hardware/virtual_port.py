"""The emulated turntable faster than real time: a pyserial-like port stepped in device time.

``hardware.setup(connected=False, speedup=N)`` connects a :class:`~servolab.hardware.Rig`
to a :class:`VirtualPort`: the same firmware and plant as the real-time
:class:`~servolab.hardware.emulator.Emulator`, in this process, every command on time.
"""

from __future__ import annotations

import math
import time

from servolab.hardware.emulator import Emulator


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
        self.device = emulator.device
        self.device.start_session()  # powered on, homed and held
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
        frame = self.device.tick(now)
        self._now = now
        self._k += 1
        if not self.device.faults.mute:
            self._rx += self.device.outgoing(frame)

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
        if not self.device.faults.deaf:
            for reply in self.device.firmware.receive(bytes(data), self._now):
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
            self.device.firmware.power_on()


def check_speedup(speedup: float) -> None:
    """``speedup`` must be a number >= 1 (``math.inf``: unpaced); ``ValueError`` otherwise."""
    ok = isinstance(speedup, (int, float)) and not isinstance(speedup, bool)
    if not (ok and speedup >= 1 and not math.isnan(speedup)):
        raise ValueError(
            f"speedup={speedup!r} must be a number >= 1 (device seconds per wall second; "
            "math.inf: as fast as possible)"
        )
