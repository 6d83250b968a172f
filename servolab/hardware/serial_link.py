"""The byte link to the turntable: a pyserial port opened from a URL, or one given.

:class:`SerialLink` opens any pyserial URL (``/dev/ttyUSB0``, ``socket://host:port``, a
pty path) with ``serial.serial_for_url`` (a device path locked against a second host),
writes bytes and waits for them; every failure of the port is a
:class:`~servolab.hardware.lab_errors.LinkLost` (or, on open, a
:class:`~servolab.hardware.lab_errors.DeviceError`). The protocol is
:class:`~servolab.hardware.driver.Rig`'s.
"""

from __future__ import annotations

import select
import socket
import time

import serial

from servolab.hardware.lab_errors import DeviceError, LinkLost, PortBusy

#: Baud rate for real serial ports (ignored by sockets and ptys); the firmware's SL_BAUD.
DEFAULT_BAUDRATE = 1_000_000
#: Boot wait of a board that resets when its port is opened [s] (an Arduino Mega: DTR
#: resets it and its bootloader is silent for 1-2 s, longer while bytes arrive).
SERIAL_BOOT_WAIT_S = 3.0


def default_boot_wait(url: str) -> float:
    """The boot wait of the device at ``url`` [s]: :data:`SERIAL_BOOT_WAIT_S` for a serial
    port (a path such as ``/dev/ttyACM0``: the board may reset on open), 0 for a pty
    (``/dev/pts/N``: the emulators) and every ``scheme://`` URL (TCP devices do not)."""
    if "://" in url or url.startswith("/dev/pts/"):
        return 0.0
    return SERIAL_BOOT_WAIT_S


def _no_delay(port) -> None:
    """Switch Nagle's algorithm off on a ``socket://`` port.

    pyserial leaves it on. With it, a command written while the previous one is not yet
    acknowledged waits for the acknowledgement, which rides on the next telemetry frame:
    after a single hiccup every command would then arrive one sample late.
    """
    sock = getattr(port, "_socket", None)  # pyserial's socket:// handler keeps it here
    if sock is not None:
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except OSError:
            pass


class SerialLink:
    """The port of the device at ``url``.

    Parameters
    ----------
    url : str
        Anything ``serial.serial_for_url`` opens.
    baudrate : int
        For real serial ports.
    port : object, optional
        An already made pyserial-like port to use instead of opening ``url`` (e.g.
        :class:`servolab.hardware.virtual_port.VirtualPort`).

    Attributes
    ----------
    port : object or None
        The open port (None: closed).
    rx_bytes : int
        Bytes received since the port was opened.
    """

    def __init__(self, url: str, baudrate: int = DEFAULT_BAUDRATE, port=None):
        self.url = url
        self.baudrate = baudrate
        self._given_port = port
        self.port: serial.SerialBase | None = None
        self.rx_bytes = 0

    @property
    def is_open(self) -> bool:
        """The port is open."""
        return self.port is not None

    def open(self) -> None:
        """Open the port (a device path locked: :class:`PortBusy` if another holds it)."""
        # a device path is locked (flock) against a second servolab on the same port
        lock = {} if "://" in self.url else {"exclusive": True}
        try:
            port = self._given_port or serial.serial_for_url(
                self.url, baudrate=self.baudrate, timeout=0, write_timeout=0.5, **lock
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            if lock and "exclusively lock" in str(exc):
                raise PortBusy(
                    f"{self.url} is in use: another process (another servolab run?) holds "
                    "its lock; stop it first"
                ) from exc
            raise DeviceError(f"cannot open {self.url!r}: {exc}") from exc
        self.port = port
        _no_delay(port)

    def close(self) -> None:
        """Close the port (safe to call twice; never raises)."""
        port, self.port = self.port, None
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError):
                pass

    def discard_input(self) -> None:
        """Drop what arrived and was not read yet (never raises)."""
        try:
            self.port.reset_input_buffer()
        except (serial.SerialException, OSError):
            pass

    def flush(self) -> None:
        """Wait until what was written is sent."""
        self.port.flush()

    def send(self, data: bytes) -> None:
        """Write ``data``; :class:`LinkLost` if the port is closed or the write fails."""
        if self.port is None:
            raise LinkLost(f"link lost: {self.url} is closed")
        try:
            self.port.write(data)
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(f"link lost: cannot write to {self.url}: {exc}") from exc

    def receive(self, timeout: float, drain: bool = False) -> bytes:
        """Wait up to ``timeout`` [s] for bytes; the bytes that came (maybe none).

        ``drain``: also read everything else already waiting.
        """
        port = self.port
        if port is None:
            raise LinkLost(f"link lost: {self.url} is closed")
        try:
            data = port.read(4096)
            if not data and timeout > 0:
                try:
                    fd = port.fileno()
                except (AttributeError, OSError, serial.SerialException):
                    fd = None  # URL handlers without a file descriptor: poll
                if fd is None:
                    time.sleep(min(timeout, 0.0005))
                else:
                    select.select([fd], [], [], timeout)
                data = port.read(4096)
            while drain and data and getattr(port, "in_waiting", 0):
                data += port.read(65536)
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(
                f"link lost: the device at {self.url} closed the connection ({exc})"
            ) from exc
        self.rx_bytes += len(data)
        return data
