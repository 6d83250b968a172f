"""Arguments of ``run`` and ``emulate``, checked before anything connects.

Each check returns the value it accepts or raises ``ValueError`` with one line that names
the bad value and what is allowed; ``servolab run|emulate`` turn that into exit 2, the
API (:func:`servolab.hardware.run`, :class:`~servolab.hardware.Emulator`) raises it.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from urllib.parse import urlsplit

from servolab import scenarios
from servolab.data.scenario import LAW_CHOICES
from servolab.hardware import protocol as pr

#: Sampling rates the emulator runs at [Hz] (``period_us`` 1000..1000000).
MIN_RATE_HZ, MAX_RATE_HZ = 1.0, 1000.0
#: Link timeouts a host may set [s] (after the handshake also: at least two periods).
MIN_LINK_TIMEOUT_S, MAX_LINK_TIMEOUT_S = 0.002, 3600.0
#: URL schemes ``serial.serial_for_url`` opens (anything without ``://`` is a device path).
URL_SCHEMES = ("socket", "rfc2217", "loop", "spy", "alt", "hwgrep", "cp2110")


def _number(name: str, value) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name}={value!r} is not a number")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} is not a number") from None


def duration(value) -> float:
    """Seconds of device time: a finite number > 0."""
    x = _number("duration", value)
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"duration={value!r}: seconds, a finite number > 0")
    return x


def link_timeout(value) -> float:
    """Seconds without telemetry before giving up: in ``MIN_LINK_TIMEOUT_S`` ..
    ``MAX_LINK_TIMEOUT_S`` (two periods of the fastest device the protocol allows up to
    an hour; :func:`servolab.hardware.run` also asks two of the device's periods)."""
    x = _number("link_timeout", value)
    lo, hi = MIN_LINK_TIMEOUT_S, MAX_LINK_TIMEOUT_S
    if not (math.isfinite(x) and lo <= x <= hi):
        raise ValueError(
            f"link_timeout={value!r}: seconds, a finite number > 0 in {lo:g}..{hi:g} "
            "(and at least two periods of the device)"
        )
    return x


def watchdog_ms(value, allow_long: bool = True) -> int:
    """An ARM's watchdog time [ms]: an integer in 20..10000 (the device may ask more:
    at least two of its periods); with ``allow_long`` False at most
    :data:`WATCHDOG_CAP_MS` (see :func:`watchdog_cap`)."""
    lo, hi = pr.WATCHDOG_MIN_MS, pr.WATCHDOG_MAX_MS
    x = _number("watchdog_ms", value)
    if not (math.isfinite(x) and x == int(x) and lo <= x <= hi):
        raise ValueError(f"watchdog_ms={value!r}: an integer number of ms in {lo}..{hi}")
    if not allow_long:
        watchdog_cap(int(x), None)
    return int(x)


#: The longest watchdog ``servolab run`` arms with unless told (``--allow-long-watchdog``)
#: [ms]: after a host crash (``kill -9``, a frozen machine) the device keeps driving the
#: motor at its last command for the whole watchdog time.
WATCHDOG_CAP_MS = 1000
#: The risk, named where the cap is refused and in ``--help``.
WATCHDOG_RISK = (
    "after a host crash the device drives the motor at its last command for the whole watchdog time"
)


def watchdog_cap(watchdog: int, period_us: int | None, what: str = "watchdog_ms") -> int:
    """Refuse (``ValueError``) a watchdog time over the cap: :data:`WATCHDOG_CAP_MS`, or
    the device's smallest (two periods) where that is longer."""
    cap = (
        WATCHDOG_CAP_MS
        if period_us is None
        else max(WATCHDOG_CAP_MS, pr.watchdog_range(period_us)[0])
    )
    if watchdog > cap:
        raise ValueError(
            f"{what}={watchdog}: at most {cap} ms unless --allow-long-watchdog "
            f"(allow_long_watchdog=True): {WATCHDOG_RISK}"
        )
    return watchdog


def baud(value) -> int:
    """A serial baud rate: an integer in 300..4000000 (the firmware's SL_BAUD)."""
    x = _number("baud", value)
    if not (math.isfinite(x) and x == int(x) and 300 <= x <= 4_000_000):
        raise ValueError(f"baud={value!r}: an integer in 300..4000000, e.g. 1000000 or 115200")
    return int(x)


def boot_wait(value) -> float:
    """Seconds to wait for a board that resets on open: a finite number in 0..60."""
    x = _number("boot_wait", value)
    if not (math.isfinite(x) and 0.0 <= x <= 60.0):
        raise ValueError(f"boot_wait={value!r}: seconds in 0..60")
    return x


def rate_hz(value) -> float:
    """The emulator's sampling rate [Hz], in 1..1000."""
    x = _number("rate_hz", value)
    if not (math.isfinite(x) and MIN_RATE_HZ <= x <= MAX_RATE_HZ):
        raise ValueError(f"rate_hz={value!r}: Hz, in {MIN_RATE_HZ:g}..{MAX_RATE_HZ:g}")
    return x


def seq_start(value) -> int:
    """The emulator's first ``seq``: an integer in 0..2^32-1."""
    x = _number("seq_start", value)
    if not (math.isfinite(x) and x == int(x) and 0 <= x < pr.SEQ_MOD):
        raise ValueError(f"seq_start={value!r}: an integer in 0..{pr.SEQ_MOD - 1}")
    return int(x)


def law(value: str | None) -> str | None:
    """A law name (``params.LAW_CHOICES``: the adaptive laws and ``pid``), or None."""
    if value is not None and value not in LAW_CHOICES:
        raise ValueError(f"law={value!r}: one of {', '.join(LAW_CHOICES)}")
    return value


def scenario(value: str) -> str:
    """A preset scenario name."""
    if value not in scenarios.names():
        raise ValueError(f"scenario {value!r}: one of {', '.join(scenarios.names())}")
    return value


def log_path(value) -> Path | None:
    """A CSV file to write: its directory exists and it is not a directory itself."""
    if value is None:
        return None
    path = Path(value)
    if path.is_dir():
        raise ValueError(f"log {str(value)!r} is a directory; give a file name, e.g. run.csv")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"log {str(value)!r}: directory {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise ValueError(f"log {str(value)!r}: not writable")
    return path


def device_url(value: str) -> str:
    """A pyserial URL; ``socket://HOST:PORT`` needs a host and a port in 1..65535."""
    if not isinstance(value, str) or not value:
        raise ValueError(
            f"device {value!r}: a pyserial URL, e.g. /dev/ttyUSB0 or socket://HOST:PORT"
        )
    scheme, sep, _ = value.partition("://")
    if sep and scheme not in URL_SCHEMES:
        raise ValueError(
            f"device {value!r}: {scheme}:// is not a pyserial URL; give a device path "
            f"(/dev/ttyUSB0, a pty) or one of {', '.join(s + '://' for s in URL_SCHEMES)}"
        )
    if value.startswith("socket://"):
        try:
            parts = urlsplit(value)
            port = parts.port
        except ValueError:
            port = None
            parts = None
        if parts is None or not parts.hostname or port is None or not 1 <= port <= 65535:
            raise ValueError(
                f"device {value!r}: socket:// needs a host and a port in 1..65535, "
                "e.g. socket://127.0.0.1:5555"
            )
    return value
