"""The ``servolab emulate`` and ``servolab run`` sub-commands.

:func:`register` adds them to the ``servolab`` parser (``servolab/cli.py`` calls it);
:func:`main` runs them on their own (``python -m servolab.hardware emulate ...``).

Exit codes of ``run``: 0 done, 3 link lost, 4 watchdog tripped, 5 other device error
(cannot open, no handshake, version), 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from collections.abc import Sequence

from servolab.errors import ScenarioError
from servolab.hardware.errors import DeviceError, HardwareError, LinkLost, WatchdogTripped

EXIT_LINK_LOST = 3
EXIT_WATCHDOG = 4
EXIT_DEVICE = 5
EXIT_INTERRUPTED = 130


def parse_listen(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``PORT`` 0: any free port) -> ``(host, port)``."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(
            f"--listen {text!r}: expected HOST:PORT, e.g. 127.0.0.1:5555"
        )
    return host.strip("[]"), int(port)


def cmd_emulate(args: argparse.Namespace) -> int:
    """``servolab emulate``: serve the emulated turntable until interrupted."""
    from servolab.hardware.emulator import Emulator

    emu = Emulator(args.scenario, rate_hz=args.rate_hz, watchdog_ms=args.watchdog_ms)
    what = (
        f"{emu.scenario.name} plant, {args.rate_hz:g} Hz, watchdog {args.watchdog_ms} ms, "
        f"{emu.plant.counts_per_rev} counts/rev"
    )
    if args.pty:
        path = emu.open_pty()
        print(
            f"servolab emulate: device at {path} ({what}); open it with "
            f"`servolab run NAME --device {path} ...`",
            flush=True,
        )
    else:
        host, port = args.listen
        try:
            emu.listen(host, port)
        except OSError as exc:
            print(
                f"servolab emulate: error: cannot listen on {host}:{port}: {exc}", file=sys.stderr
            )
            return 2
        h, p = emu.address
        print(f"servolab emulate: listening on {h}:{p} ({what}); device URL {emu.url}", flush=True)

    def _terminate(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        emu.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(f"servolab emulate: stopped after {emu.sessions} session(s); {emu.timing()}", flush=True)
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    """``servolab run``: the scenario's controller on a device; prints loop statistics."""
    from servolab.hardware.runner import run

    code = 0
    try:
        stats = run(
            args.name,
            args.law,
            args.device,
            args.duration,
            args.log,
            progress=not args.quiet,
            watchdog_ms=args.watchdog_ms,
            link_timeout=args.link_timeout,
        )
    except (LinkLost, WatchdogTripped, DeviceError, HardwareError, KeyboardInterrupt) as exc:
        stats = getattr(exc, "stats", None)
        code = (
            EXIT_LINK_LOST
            if isinstance(exc, LinkLost)
            else EXIT_WATCHDOG
            if isinstance(exc, WatchdogTripped)
            else EXIT_INTERRUPTED
            if isinstance(exc, KeyboardInterrupt)
            else EXIT_DEVICE
        )
        message = "interrupted (Ctrl-C)" if isinstance(exc, KeyboardInterrupt) else str(exc)
        if stats is not None:
            print(stats.report(), flush=True)
        print(f"servolab run: error: {message}", file=sys.stderr, flush=True)
    else:
        print(stats.report(), flush=True)
    if args.json and stats is not None:
        with open(args.json, "w") as fh:
            json.dump(stats.summary(), fh, indent=2)
    return code


def register(subparsers) -> None:
    """Add ``emulate`` and ``run`` to an ``argparse`` sub-parsers object."""
    p = subparsers.add_parser(
        "emulate",
        help="the virtual turntable (device side of docs/protocol.md)",
        description="Run the turntable's firmware over an emulated plant in real time "
        "(section V plant, Stribeck friction, position ripple, encoder, voltage limit). "
        "Serves one host at a time and keeps running when a host disconnects.",
    )
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument(
        "--listen",
        type=parse_listen,
        metavar="HOST:PORT",
        help="TCP address (port 0: any free port; the address is printed)",
    )
    where.add_argument(
        "--pty", action="store_true", help="create a pseudo-terminal and print its device path"
    )
    p.add_argument("--watchdog-ms", type=int, default=50, help="watchdog time [ms] (default 50)")
    p.add_argument("--rate-hz", type=float, default=100.0, help="sampling rate [Hz] (default 100)")
    p.add_argument("--scenario", default="exp-1", help="plant preset (default exp-1)")
    p.set_defaults(func=cmd_emulate)

    p = subparsers.add_parser(
        "run",
        help="run a scenario's controller on a (real or emulated) turntable",
        description="The discrete controller of scenario NAME in real time, paced by the "
        "device's telemetry; every sample is logged. Exit codes: 0 done, 3 link lost, "
        "4 watchdog tripped, 5 device error, 130 interrupted.",
    )
    p.add_argument("name", help="scenario, e.g. exp-1")
    p.add_argument("--law", help="proposed, sigma, gradient, emod, finite-time, or pid")
    p.add_argument(
        "--device", required=True, help="pyserial URL: /dev/ttyUSB0, socket://HOST:PORT, a pty path"
    )
    p.add_argument("--duration", type=float, help="seconds (default: the scenario's t_final)")
    p.add_argument("--log", help="CSV log, one row a sample (flushed as it goes)")
    p.add_argument("--json", help="write the loop statistics to this JSON file")
    p.add_argument("--watchdog-ms", type=int, help="arm the device with this watchdog [ms]")
    p.add_argument(
        "--link-timeout",
        type=float,
        help="seconds without telemetry before giving up (default 20 periods)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_run)


def build_parser() -> argparse.ArgumentParser:
    """A parser with just the hardware sub-commands."""
    parser = argparse.ArgumentParser(prog="servolab")
    register(parser.add_subparsers(dest="command", required=True))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``emulate`` or ``run``; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ScenarioError as exc:
        print(f"servolab: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
