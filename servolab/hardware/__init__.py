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

from servolab.hardware.driver import Rig, Sample
from servolab.hardware.emulator import Emulator, Faults
from servolab.hardware.errors import (
    DeviceError,
    HardwareError,
    LinkLost,
    ProtocolError,
    WatchdogTripped,
)
from servolab.hardware.runner import LoopStats, read_log, run

__all__ = [
    "DeviceError",
    "Emulator",
    "Faults",
    "HardwareError",
    "LinkLost",
    "LoopStats",
    "ProtocolError",
    "Rig",
    "Sample",
    "WatchdogTripped",
    "read_log",
    "run",
    "setup",
]


class EmulatedRig(Rig):
    """A :class:`Rig` connected to an :class:`Emulator` it owns (stopped on close)."""

    def __init__(self, emulator: Emulator, **kwargs):
        super().__init__(emulator.url, **kwargs)
        self.emulator = emulator

    def close(self) -> None:
        """Close the link and stop the emulator."""
        super().close()
        self.emulator.stop()


def setup(
    connected: bool = False, url: str | None = None, scenario: str = "exp-1", **kwargs
) -> Rig:
    """An open rig: the physical turntable at ``url``, or an emulated one.

    Parameters
    ----------
    connected : bool
        True: the device at ``url``. False: start :class:`Emulator` (plant of
        ``scenario``) in a background thread on a free local port and connect to it.
    url : str, optional
        pyserial URL of the rig (``connected=True`` only).
    scenario : str
        Plant of the emulated rig.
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
        return Rig(url, **kwargs).open()
    emu = Emulator(scenario).start()
    try:
        return EmulatedRig(emu, **kwargs).open()
    except BaseException:
        emu.stop()
        raise
