"""Exceptions of the hardware layer; each message says what happened and what to do."""

from __future__ import annotations


class HardwareError(RuntimeError):
    """Base class of every error of :mod:`servolab.hardware`."""


class ProtocolError(HardwareError):
    """A frame or message that does not follow ``docs/protocol.md``.

    Attributes
    ----------
    kind : str
        ``"cobs"`` (framing: bad COBS, empty or overlong frame), ``"crc"`` (the CRC does
        not match) or ``"type"`` (unknown message type, or a body of the wrong length).
    """

    KINDS = ("cobs", "crc", "type")

    def __init__(self, kind: str, message: str):
        if kind not in self.KINDS:
            raise ValueError(f"unknown protocol error kind {kind!r}")
        self.kind = kind
        super().__init__(f"{kind} error: {message}")


class DeviceError(HardwareError):
    """The device could not be opened, did not answer HELLO, or speaks another version."""


class DeviceRestarted(DeviceError):
    """The device restarted during the session (a brown-out, a reset, its own watchdog):
    a TELEMETRY without ``HANDSHAKE``, two samples in a row older than the last one, or
    an INFO nobody asked for (``docs/protocol.md`` section 10). It is disarmed at 0 V.
    """


class PortBusy(DeviceError):
    """The serial port is locked by another process (another ``servolab run``)."""


class LinkLost(HardwareError):
    """No telemetry for longer than the link timeout, or the device closed the link."""


class WatchdogTripped(HardwareError):
    """The device reports that its watchdog tripped: it dropped its output to zero.

    It saw no valid command for longer than its watchdog time; it stays at zero output
    until re-armed (:meth:`servolab.hardware.Rig.arm`).
    """


class RunStopped(HardwareError):
    """The run was stopped by a signal (SIGINT, SIGTERM, SIGHUP) after its safe stop.

    Attributes
    ----------
    signum : int
        The signal's number (``servolab run`` exits with 128 + it).
    """

    def __init__(self, signum: int, message: str):
        self.signum = int(signum)
        super().__init__(message)


class RunawayTripped(HardwareError):
    """The runaway guard stopped the run: a signal left its bound (or was not finite).

    Attributes
    ----------
    limit : str
        The guard's name of the limit (``e1``, ``qdot``, ``theta_hat``, ``u``,
        ``saturated``).
    """

    def __init__(self, limit: str, message: str):
        self.limit = limit
        super().__init__(message)


class ControllerFailed(HardwareError):
    """The controller raised an exception while the device was armed (after the safe
    stop; the original exception is its ``__cause__``)."""
