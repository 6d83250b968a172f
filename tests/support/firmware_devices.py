"""The three turntable devices of the conformance tests, as their users start them.

* ``python``: the Python emulator, ``servolab emulate --listen 127.0.0.1:0``;
* ``c-host``: the C firmware core over the same plant, ``firmware/build/servolab-device``
  on TCP, and ``c-host-pty``, the same on a pty;
* ``avr-sim``: the ATmega2560 binary itself in simavr, ``firmware/build/servolab-sim``,
  its UART on a pty.

Each runs as a separate process and prints its URL ("... device URL <url>"). A tool that
is missing (gcc, make, avr-gcc, simavr's headers) skips the test on a workstation and
fails it in CI (``CI`` set), where ``.ci/run`` installs them.
"""

from __future__ import annotations

import os
import re
import select
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware"
BUILD = FIRMWARE / "build"
DEVICE = BUILD / "servolab-device"
SIM = BUILD / "servolab-sim"
ELF = BUILD / "servolab-avr.elf"
SIMAVR_HEADER = Path("/usr/include/simavr/sim_avr.h")
#: Every tool a firmware target needs: (what, how to find it).
TOOLS = {
    "test": ["make", "gcc"],
    "host": ["make", "gcc"],
    "avr": ["make", "avr-gcc", "avr-objcopy", "avr-size"],
    "sim": ["make", "gcc", "avr-gcc", "avr-objcopy", "simavr-headers"],
}
DEVICES = ("python", "c-host", "c-host-pty", "avr-sim")
#: The devices served over TCP (a connection is a session).
TCP_DEVICES = ("python", "c-host")
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def missing(what: str) -> None:
    """Skip (workstation) or fail (CI) because ``what`` is not installed."""
    message = (
        f"{what} is not installed: apt-get install gcc make gcc-avr avr-libc simavr "
        "libsimavr-dev libsimavrparts1 (.ci/run does)"
    )
    if os.environ.get("CI"):
        pytest.fail(message)
    pytest.skip(message)


def require(target: str) -> None:
    """Check the tools of a firmware make target; see :func:`missing`."""
    for tool in TOOLS[target]:
        found = SIMAVR_HEADER.exists() if tool == "simavr-headers" else shutil.which(tool)
        if not found:
            missing("libsimavr-dev" if tool == "simavr-headers" else tool)


def make(target: str, timeout: float = 240.0) -> str:
    """``make -C firmware <target>``; returns its output, fails the test with it on error."""
    require(target)
    r = subprocess.run(
        ["make", "-C", str(FIRMWARE), target],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    out = r.stdout + r.stderr
    if r.returncode != 0:
        pytest.fail(f"make -C firmware {target} failed ({r.returncode}):\n{out[-3000:]}")
    return out


class Device:
    """A device process and the URL it serves."""

    def __init__(self, name: str, argv: list[str], timeout: float = 90.0):
        self.name = name
        self.argv = argv
        self.proc = subprocess.Popen(
            argv,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=ENV,
            cwd=ROOT,
            start_new_session=True,
        )
        self.url = self._read_url(timeout)
        self.exit_report = ""

    def _read_url(self, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        fd = self.proc.stdout.fileno()
        seen = b""
        while time.monotonic() < deadline:
            ready, _, _ = select.select([fd], [], [], 0.2)
            if ready:
                chunk = os.read(fd, 4096)  # not readline: its buffer hides lines from select
                if not chunk:
                    break
                seen += chunk
                m = re.search(rb"device URL (\S+)\n", seen)
                if m:
                    return m.group(1).decode()
            elif self.proc.poll() is not None:
                break
        self.stop()
        pytest.fail(f"{self.argv} printed no device URL: {seen.decode()}{self.exit_report}")

    def stop(self) -> str:
        """Stop it (SIGINT, then SIGKILL); returns what it printed on stderr at exit."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        try:
            self.exit_report = self.proc.stderr.read()
        except ValueError:
            pass
        for f in (self.proc.stdout, self.proc.stderr):
            f.close()
        return self.exit_report


#: The devices whose rate and default watchdog are set at start (``--rate-hz``,
#: ``--watchdog-ms``); the AVR build's period is a compile-time constant.
RATE_DEVICES = ("python", "c-host")


def start(name: str, seq_start: int | None = None, extra: tuple[str, ...] = ()) -> Device:
    """Start device ``name`` (one of :data:`DEVICES`), optionally at ``seq_start``, with
    ``extra`` arguments (``RATE_DEVICES``: ``--rate-hz``, ``--watchdog-ms``)."""
    seq = [] if seq_start is None else ["--seq-start", str(seq_start)]
    seq += list(extra)
    if name == "python":
        from servolab.hardware import protocol

        if protocol.PROTOCOL_VERSION < 2:  # this branch before issue 13's host and emulator
            pytest.skip("servolab's emulator still speaks protocol 1 (issue 13 not merged)")
        argv = [sys.executable, "-m", "servolab.hardware", "emulate", "--listen", "127.0.0.1:0"]
        return Device(name, argv + seq)
    if name == "c-host":
        make("host")
        return Device(name, [str(DEVICE), "--listen", "127.0.0.1:0", *seq])
    if name == "c-host-pty":
        make("host")
        return Device(name, [str(DEVICE), "--pty", *seq])
    if name == "avr-sim":
        make("sim")
        return Device(name, [str(SIM), "--firmware", str(ELF), *seq])
    raise ValueError(f"device {name!r}; one of {DEVICES}")
