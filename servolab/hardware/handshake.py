"""The start of a session (``docs/protocol.md`` section 7.1): HELLO until the INFO comes.

:func:`exchange_hello` waits out a board's bootloader (quiet until its first valid frame),
sends HELLO every :data:`HELLO_RETRY_S` and returns the first INFO; :func:`check_info`
refuses a device of another protocol version or with impossible facts. A handshake that
gets no INFO fails with one line saying what was heard (nothing, bytes that do not parse:
the baud rate, frames but no INFO).
"""

from __future__ import annotations

import time

from servolab.hardware import protocol as pr
from servolab.hardware.lab_errors import DeviceError, LinkLost
from servolab.hardware.serial_link import SerialLink

#: HELLO is resent this often while no INFO came [s] (``docs/protocol.md`` section 7.1).
HELLO_RETRY_S = 0.25


def exchange_hello(
    link: SerialLink, reader: pr.FrameReader, *, boot_wait: float, hello_timeout: float
) -> tuple[pr.Info, list[pr.Message], int]:
    """Boot wait (quiet until the first valid frame), then HELLO every
    :data:`HELLO_RETRY_S` until an INFO or ``hello_timeout`` [s] after the boot wait.

    Returns
    -------
    info : protocol.Info
        The first INFO (not checked: :func:`check_info`).
    rest : list of protocol.Message
        The messages that came after it in the same read.
    hellos : int
        HELLOs sent (each may be answered by an INFO).

    Raises
    ------
    DeviceError
        No INFO in time (the line says what was heard), or the link closed.
    """
    start = time.perf_counter()
    frames0, bytes0 = reader.frames, link.rx_bytes
    quiet_until = start + boot_wait  # a bootloader: send nothing yet
    deadline = quiet_until + hello_timeout
    next_hello = quiet_until
    hellos = 0
    while True:
        now = time.perf_counter()
        if now >= next_hello and now < deadline:
            # a leading 0x00 ends any partial frame the device may hold
            link.send(b"\x00" + pr.Hello().frame())
            hellos += 1
            next_hello = now + HELLO_RETRY_S
        if now >= deadline:
            raise DeviceError(
                _no_info(link, reader, hellos, link.rx_bytes - bytes0, boot_wait, hello_timeout)
            )
        try:
            data = link.receive(min(deadline, next_hello) - time.perf_counter())
        except LinkLost as exc:
            raise DeviceError(
                f"{link.url!r} closed the connection during the handshake (is another "
                f"host connected to it?): {exc}"
            ) from exc
        msgs = reader.feed(data) if data else []
        if hellos == 0 and reader.frames > frames0:  # the firmware runs: HELLO now
            next_hello = time.perf_counter()
            deadline = next_hello + hello_timeout
        for i, msg in enumerate(msgs):
            if isinstance(msg, pr.Info) and hellos > 0:
                return msg, msgs[i + 1 :], hellos


def _no_info(
    link: SerialLink,
    reader: pr.FrameReader,
    hellos: int,
    got: int,
    boot_wait: float,
    hello_timeout: float,
) -> str:
    """The one line of a handshake that got no INFO, with what was heard."""
    waited = boot_wait + hello_timeout
    what = (
        f"no INFO answer from {link.url!r} within {waited:g} s ({hellos} HELLO sent"
        + (f" after a boot wait of {boot_wait:g} s" if boot_wait else "")
        + ")"
    )
    if got and not reader.frames:
        return (
            f"{what}: {got} bytes arrived but none parsed as a frame; wrong baud rate? "
            f"(this host: {link.baudrate} baud, --baud; the firmware's SL_BAUD)"
        )
    if reader.frames:
        return (
            f"{what}, although it sends frames: is it a servolab turntable of protocol "
            f"version {pr.PROTOCOL_VERSION}, still booting (--boot-wait), or deaf?"
        )
    return (
        f"{what}: nothing arrived; is it a servolab turntable (protocol version "
        f"{pr.PROTOCOL_VERSION}), powered, not in use by another host, and booted? "
        "(a board that resets on open: --boot-wait SECONDS)"
    )


def check_info(msg: pr.Info, url: str) -> None:
    """:class:`DeviceError` (one line) for a device of another protocol version, or one
    whose period or encoder the protocol does not allow."""
    if msg.version != pr.PROTOCOL_VERSION:
        raise DeviceError(
            f"{url!r}: device speaks protocol {msg.version}, this host speaks "
            f"{pr.PROTOCOL_VERSION} (update the device's firmware or use a servolab "
            "of its version)"
        )
    if not 1000 <= msg.period_us <= 1_000_000 or msg.counts_per_rev < 1:
        raise DeviceError(
            f"{url!r} reports period_us={msg.period_us}, counts_per_rev="
            f"{msg.counts_per_rev}; protocol 2 allows 1000..1000000 us and >= 1 count"
        )
