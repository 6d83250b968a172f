"""The ``servolab emulate`` and ``servolab run`` sub-commands.

:func:`register` adds them to the ``servolab`` parser (``servolab/cli.py`` calls it);
:func:`main` runs them on their own (``python -m servolab.hardware emulate ...``).

Exit codes of ``run``: 0 done, 2 bad argument (one line, before anything connects),
3 link lost, 4 watchdog tripped, 5 other device error (cannot open, no handshake,
version, period), 130 interrupted.
"""

from __future__ import annotations

import argparse
import gc
import json
import signal
import sys
from collections.abc import Sequence

from servolab.errors import ScenarioError
from servolab.hardware import checks
from servolab.hardware.errors import DeviceError, HardwareError, LinkLost, WatchdogTripped
from servolab.params import LAW_CHOICES

#: The laws ``run`` takes, ``pid`` included: servolab's one list (``params.LAW_CHOICES``).
LAWS = LAW_CHOICES

EXIT_USAGE = 2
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

    try:
        emu = Emulator(
            args.scenario,
            rate_hz=args.rate_hz,
            watchdog_ms=args.watchdog_ms,
            seq_start=args.seq_start,
        )
    except ValueError as exc:  # e.g. a watchdog shorter than two periods of this rate
        print(f"servolab emulate: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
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
        checks.log_path(args.json)
    except ValueError as exc:
        print(f"servolab run: error: --json: {exc}", file=sys.stderr)
        return EXIT_USAGE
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
    except ValueError as exc:  # an argument the parser could not check (none expected)
        print(f"servolab run: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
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
    _exit_promptly()
    return code


def _exit_promptly() -> None:
    """Let the process end at once after a run.

    The interpreter's final garbage collections over the compiled kernels took 1.5-1.7 s
    here (a dead link must be reported and the process gone within 2 s); objects moved to
    the permanent generation are not traversed at exit.
    """
    gc.freeze()


def _arg(check):
    """An argparse ``type`` from a check of :mod:`servolab.hardware.checks`."""

    def convert(text: str):
        try:
            return check(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    convert.__name__ = check.__name__  # argparse names the type in its message
    return convert


def _one_line_errors(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Argument errors as one line on stderr and exit 2 (no usage block)."""

    def error(message: str):
        parser.exit(EXIT_USAGE, f"{parser.prog}: error: {message}\n")

    parser.error = error
    return parser


def register(subparsers) -> None:
    """Add ``emulate`` and ``run`` to an ``argparse`` sub-parsers object."""
    p = subparsers.add_parser(
        "emulate",
        help="the virtual turntable (device side of docs/protocol.md)",
        description="Run the turntable's firmware over an emulated plant in real time "
        "(section V plant, Stribeck friction, position ripple, encoder, voltage limit). "
        "Serves one host at a time and keeps running when a host disconnects.",
    )
    _one_line_errors(p)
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
    p.add_argument(
        "--watchdog-ms",
        type=_arg(checks.watchdog_ms),
        default=50,
        help="default watchdog time [ms], 20..10000 and at least two periods (default 50)",
    )
    p.add_argument(
        "--rate-hz", type=_arg(checks.rate_hz), default=100.0, help="sampling rate, 1..1000 Hz"
    )
    p.add_argument(
        "--seq-start",
        type=_arg(checks.seq_start),
        default=0,
        help="seq of the first sample of each connection, 0..4294967295 (try the wrap)",
    )
    p.add_argument(
        "--scenario", type=_arg(checks.scenario), default="exp-1", help="plant preset (exp-1)"
    )
    p.set_defaults(func=cmd_emulate)

    p = subparsers.add_parser(
        "run",
        help="run a scenario's controller on a (real or emulated) turntable",
        description="The discrete controller of scenario NAME in real time, paced by the "
        "device's telemetry; every sample is logged. Exit codes: 0 done, 2 bad argument, "
        "3 link lost, 4 watchdog tripped, 5 device error, 130 interrupted.",
    )
    _one_line_errors(p)
    p.add_argument("name", type=_arg(checks.scenario), help="scenario, e.g. exp-1")
    p.add_argument("--law", type=_arg(checks.law), help=f"one of {', '.join(LAWS)}")
    p.add_argument(
        "--device",
        required=True,
        type=_arg(checks.device_url),
        help="pyserial URL: /dev/ttyUSB0, socket://HOST:PORT, a pty path",
    )
    p.add_argument(
        "--duration", type=_arg(checks.duration), help="seconds (default: the scenario's t_final)"
    )
    p.add_argument(
        "--log", type=_arg(checks.log_path), help="CSV log, one row a sample (flushed as it goes)"
    )
    p.add_argument("--json", help="write the loop statistics to this JSON file")
    p.add_argument(
        "--watchdog-ms",
        type=_arg(checks.watchdog_ms),
        help="arm the device with this watchdog, 20..10000 ms (default: the device's)",
    )
    p.add_argument(
        "--link-timeout",
        type=_arg(checks.link_timeout),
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
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # a bad argument (exit 2, one line) or --help (exit 0)
        return int(exc.code or 0)
    try:
        return int(args.func(args) or 0)
    except ScenarioError as exc:
        print(f"servolab: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
