"""The turntable lab: protocol, driver, emulator and the real-time runner.

Notebook use (TCLab style: the same code runs on the emulator and on the rig)::

    from servolab import hardware
    with hardware.setup(connected=False) as rig:          # connected=True, url=... for the rig
        stats = hardware.run("exp-1", "proposed", rig, duration=8.0, log="exp1.csv")
    print(stats.report())

See ``docs/protocol.md`` (the wire protocol, enough to write the firmware) and
``docs/lab.md`` (how to run the lab).
"""

from __future__ import annotations

from servolab.hardware.driver import Rig
from servolab.hardware.emulator import Emulator
from servolab.hardware.fault_injection import Faults
from servolab.hardware.lab_errors import (
    ControllerFailed,
    DeviceError,
    HardwareError,
    LinkLost,
    ProtocolError,
    RunawayTripped,
    RunStopped,
    WatchdogTripped,
)
from servolab.hardware.loop_stats import LoopStats
from servolab.hardware.run_log import read_log
from servolab.hardware.runner import run
from servolab.hardware.telemetry import Sample
from servolab.hardware.virtual_port import VirtualPort, check_speedup

__all__ = [
    "ControllerFailed",
    "DeviceError",
    "Emulator",
    "Faults",
    "HardwareError",
    "LinkLost",
    "LoopStats",
    "ProtocolError",
    "Rig",
    "RunStopped",
    "RunawayTripped",
    "Sample",
    "VirtualPort",
    "WatchdogTripped",
    "read_log",
    "run",
    "setup",
]


class EmulatedRig(Rig):
    """A :class:`Rig` connected to an :class:`Emulator` it owns (stopped on close).

    With a :class:`~servolab.hardware.virtual_port.VirtualPort` (``setup(speedup=N)``) the
    emulator does not serve: the port steps it in device time, in this thread.
    """

    def __init__(self, emulator: Emulator, port=None, **kwargs):
        super().__init__(emulator.url if port is None else port.url, port=port, **kwargs)
        self.emulator = emulator
        self.virtual = port

    def close(self) -> None:
        """Close the link and stop the emulator."""
        super().close()
        self.emulator.stop()

    @property
    def device_time(self) -> float | None:
        """Device time of the latest tick [s] (faster-than-real-time rigs only)."""
        return None if self.virtual is None else self.virtual.device_time


def setup(
    connected: bool = False,
    url: str | None = None,
    scenario: str = "exp-1",
    *,
    speedup: float | None = None,
    seq_start: int = 0,
    **kwargs,
) -> Rig:
    """An open rig: the physical turntable at ``url``, or an emulated one.

    Parameters
    ----------
    connected : bool
        True: the device at ``url``. False: an emulated rig (plant of ``scenario``).
    url : str, optional
        pyserial URL of the rig (``connected=True`` only).
    scenario : str
        Plant of the emulated rig.
    speedup : float, optional
        None: the emulator runs in real time in a background thread on a free local port
        (the host's timing is tried as on the rig). A number >= 1 (``math.inf``: as fast
        as possible): the same firmware and plant are stepped in device time in this
        process, at most ``speedup`` times real time, every command on time (TCLab's
        name); a 15 s exp-1 takes about a second.
        :func:`~servolab.hardware.runner.run` takes either rig.
    seq_start : int
        The emulated device's first ``seq`` (near 2^32 to try the wrap).
    **kwargs
        Passed to :class:`Rig` (``link_timeout``, ``diff_gain``, ...).

    Returns
    -------
    Rig
        Open and handshaken; a context manager (safe stop on exit).
    """
    if connected:
        if url is None:
            raise DeviceError(
                "setup(connected=True) needs the rig's url, e.g. "
                "url='/dev/ttyUSB0' or url='socket://192.168.1.20:5555'"
            )
        if speedup is not None:
            raise ValueError(f"speedup={speedup!r}: a physical rig runs in real time only")
        return Rig(url, **kwargs).open()
    if speedup is not None:
        check_speedup(speedup)
    emu = Emulator(scenario, seq_start=seq_start)
    if speedup is not None:
        return EmulatedRig(emu, VirtualPort(emu, speedup), **kwargs).open()
    emu.start()
    try:
        return EmulatedRig(emu, **kwargs).open()
    except BaseException:
        emu.stop()
        raise
