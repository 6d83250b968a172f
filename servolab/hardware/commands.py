"""The ``servolab emulate``, ``servolab run`` and ``servolab monitor`` sub-commands.

:func:`register` adds them to the ``servolab`` parser (``servolab/cli.py`` calls it);
:func:`main` runs them on their own (``python -m servolab.hardware emulate ...``).

Exit codes of ``run`` (:data:`EXIT_CODES`; every one after the safe stop: 0 V, DISARM,
every received sample logged, the statistics printed when the device was armed):
0 done, 2 bad argument (one line, before anything is armed), 3 link lost, 4 watchdog
tripped, 5 other device error (cannot open, no handshake, version, period, ARM
rejected, disarmed by someone else), 6 runaway guard, 7 the controller raised or
returned a non-finite command, 8 the device restarted (no HANDSHAKE, seq went back,
unsolicited INFO), 9 the serial port is locked by another process, 128 + N stopped by
signal N (129 SIGHUP, 130 SIGINT, 143 SIGTERM).
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import signal
import subprocess
import sys
from collections.abc import Sequence

from servolab.data.scenario import LAW_CHOICES
from servolab.errors import ScenarioError
from servolab.hardware import arg_checks
from servolab.hardware.lab_errors import (
    ControllerFailed,
    DeviceRestarted,
    HardwareError,
    LinkLost,
    PortBusy,
    RunawayTripped,
    RunStopped,
    WatchdogTripped,
)
from servolab.hardware.signal_stop import STOP_SIGNALS, SignalStop

#: The laws ``run`` takes, ``pid`` included: servolab's one list (``params.LAW_CHOICES``).
LAWS = LAW_CHOICES

EXIT_USAGE = 2
EXIT_LINK_LOST = 3
EXIT_WATCHDOG = 4
EXIT_DEVICE = 5
EXIT_RUNAWAY = 6
EXIT_CONTROLLER = 7
EXIT_RESTARTED = 8
EXIT_PORT_BUSY = 9
EXIT_INTERRUPTED = 128 + signal.SIGINT
EXIT_SIGNAL_BASE = 128

#: What each exit status of ``servolab run`` means (``docs/lab.md`` has the table).
EXIT_CODES = {
    0: "done",
    EXIT_USAGE: "bad argument",
    EXIT_LINK_LOST: "link lost",
    EXIT_WATCHDOG: "watchdog tripped",
    EXIT_DEVICE: "device error",
    EXIT_RUNAWAY: "runaway guard",
    EXIT_CONTROLLER: "controller raised",
    EXIT_RESTARTED: "device restarted",
    EXIT_PORT_BUSY: "port in use",
    **{EXIT_SIGNAL_BASE + int(s): f"stopped by {s.name}" for s in STOP_SIGNALS},
}


def exit_code(exc: BaseException) -> int:
    """The exit status of ``servolab run`` for the exception that ended the run."""
    if isinstance(exc, RunStopped):
        return EXIT_SIGNAL_BASE + exc.signum
    if isinstance(exc, KeyboardInterrupt):
        return EXIT_INTERRUPTED
    for kind, code in (
        (LinkLost, EXIT_LINK_LOST),
        (WatchdogTripped, EXIT_WATCHDOG),
        (RunawayTripped, EXIT_RUNAWAY),
        (ControllerFailed, EXIT_CONTROLLER),
        (DeviceRestarted, EXIT_RESTARTED),
        (PortBusy, EXIT_PORT_BUSY),
    ):
        if isinstance(exc, kind):
            return code
    return EXIT_DEVICE


def parse_listen(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``PORT`` 0: any free port) -> ``(host, port)``."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise argparse.ArgumentTypeError(
            f"--listen {text!r}: expected HOST:PORT, e.g. 127.0.0.1:5555"
        )
    if not 0 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(
            f"--listen {text!r}: port {int(port)} is out of range; it must be 0..65535 "
            "(0: any free port)"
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
            boot_s=args.boot_s,
        )
    except ValueError as exc:  # e.g. a watchdog shorter than two periods of this rate
        print(f"servolab emulate: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    what = (
        f"{emu.scenario.name} plant, {args.rate_hz:g} Hz, "
        f"watchdog {emu.firmware.default_watchdog_ms} ms, "
        f"{emu.plant.counts_per_rev} counts/rev"
    )
    # SIGINT, SIGTERM and SIGHUP stop it, however it was started (a background start
    # inherits SIGINT ignored); installed before the line that says where it listens, which
    # is when a caller may send them
    with SignalStop():
        try:
            if not _open(emu, args, what):
                return EXIT_USAGE
            emu.serve_forever()
        except (KeyboardInterrupt, RunStopped):
            pass
    print(f"servolab emulate: stopped after {emu.sessions} session(s); {emu.timing()}", flush=True)
    return 0


def _open(emu, args: argparse.Namespace, what: str) -> bool:
    """Open the emulator's pty or socket and say where; False (and a line) if it cannot."""
    if args.pty:
        path = emu.open_pty()
        print(
            f"servolab emulate: device at {path} ({what}); open it with "
            f"`servolab run NAME --device {path} ...`",
            flush=True,
        )
        return True
    host, port = args.listen
    try:
        emu.listen(host, port)
    except OSError as exc:
        print(f"servolab emulate: error: cannot listen on {host}:{port}: {exc}", file=sys.stderr)
        return False
    h, p = emu.address
    print(f"servolab emulate: listening on {h}:{p} ({what}); device URL {emu.url}", flush=True)
    return True


def cmd_run(args: argparse.Namespace) -> int:
    """``servolab run``: the scenario's controller on a device; prints loop statistics."""
    with SignalStop() as stop:  # first: a signal while importing or compiling stops too
        try:
            return _run(args, stop)
        except RunStopped as exc:  # before the run started (nothing armed)
            print(f"servolab run: error: {exc}", file=sys.stderr, flush=True)
            return exit_code(exc)


def _run(args: argparse.Namespace, stop: SignalStop) -> int:
    from servolab.hardware import guard, lab_scenarios, runner

    code = 0
    try:
        arg_checks.log_path(args.json)
        sc = lab_scenarios.resolve_scenario(args.name, args.law)
        lab_scenarios.check_lab_scenario(sc, args.allow_simulation_scenario)
        limits = guard.Limits.for_scenario(sc).override(
            e1=args.max_e1,
            qdot=args.max_qdot,
            theta_hat=args.max_theta_hat,
            saturated=args.max_saturated,
        )
        monitor_argv = _monitor_argv(args) if args.plot is not None else None
    except ValueError as exc:
        print(f"servolab run: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    monitor = None
    try:
        if monitor_argv is not None:
            monitor = subprocess.Popen(monitor_argv, stdin=subprocess.PIPE, start_new_session=True)
        stats = runner.run(
            sc,
            None,
            args.device,
            args.duration,
            args.log,
            progress=not args.quiet,
            watchdog_ms=args.watchdog_ms,
            link_timeout=args.link_timeout,
            limits=limits,
            guard=not args.no_guard,
            allow_simulation_scenario=True,  # checked above
            stop=stop,
            allow_long_watchdog=args.allow_long_watchdog,
            baudrate=args.baud,
            boot_wait=args.boot_wait,
        )
    except ValueError as exc:  # e.g. a link timeout shorter than two device periods
        print(f"servolab run: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (HardwareError, KeyboardInterrupt) as exc:
        stats = getattr(exc, "stats", None)
        code = exit_code(exc)
        message = "stopped by SIGINT (Ctrl-C)" if isinstance(exc, KeyboardInterrupt) else exc
        if stats is not None and stats.samples:  # nothing armed: no statistics to show
            print(stats.report(error=False), flush=True)
        print(
            f"servolab run: error: {message} (exit {code}: {EXIT_CODES.get(code, '?')})",
            file=sys.stderr,
            flush=True,
        )
    else:
        print(stats.report(), flush=True)
    finally:
        if monitor is not None:
            _end_monitor(monitor)
    if args.json and stats is not None:
        with open(args.json, "w") as fh:
            json.dump(stats.summary() | {"exit_code": code}, fh, indent=2)
    _exit_promptly()
    return code


def _monitor_argv(args: argparse.Namespace) -> list[str]:
    """The live view's command (``servolab monitor``), checked before anything connects:
    it needs ``--log`` (it draws from the log) and a display or a PNG file."""
    if args.log is None:
        raise ValueError("--plot draws from the log: give --log FILE too")
    from servolab.hardware import monitor  # run as a script: no compiled kernels to load

    argv = [sys.executable, monitor.__file__, str(args.log)]
    argv += ["--pid", str(os.getpid()), "--until-eof"]
    if args.plot:
        arg_checks.log_path(args.plot)
        if not args.plot.endswith(".png"):
            raise ValueError(f"--plot {args.plot!r}: a .png file (or --plot alone: a window)")
        return argv + ["--png", args.plot]
    if not _has_display():
        raise ValueError(
            "--plot opens a window and no display is set (DISPLAY, WAYLAND_DISPLAY); "
            "give --plot FILE.png for a picture redrawn about every second or two"
        )
    return argv


def _has_display() -> bool:
    if sys.platform in ("win32", "darwin"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _end_monitor(proc: subprocess.Popen) -> None:
    """Tell the monitor the run is over (its stdin closes): it draws the whole log once
    more; a window then stays open until closed, a PNG monitor ends and is waited for,
    so that its file shows the whole run when ``servolab run`` returns."""
    try:
        proc.stdin.close()
    except OSError:
        pass
    if "--png" not in proc.args:
        return
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()


def _exit_promptly() -> None:
    """Let the process end at once after a run.

    The interpreter's final garbage collections over the compiled kernels took 1.5-1.7 s
    here (a dead link must be reported and the process gone within 2 s); objects moved to
    the permanent generation are not traversed at exit.
    """
    gc.freeze()


def cmd_monitor(args: argparse.Namespace) -> int:
    """``servolab monitor``: the live view of a run log."""
    from servolab.hardware import monitor

    return monitor.main_loop(args.log, png=args.png, pid=args.pid, interval=args.interval,
                             window=args.window, until_eof=args.until_eof,
                             idle=args.idle)  # fmt: skip


def _limit(name: str):
    from servolab.hardware.guard import check_limit

    def check(text: str) -> float:
        try:
            return check_limit(name, float(text))
        except ValueError as exc:  # named as typed, like every other argument
            reason = str(exc).split(": ", 1)[-1]
            raise ValueError(f"max_{name}={text!r}: {reason}") from None

    check.__name__ = f"max_{name}"
    return check


def _arg(check):
    """An argparse ``type`` from a check of :mod:`servolab.hardware.arg_checks`."""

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
    """Add ``emulate``, ``run`` and ``monitor`` to an ``argparse`` sub-parsers object."""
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
        type=_arg(arg_checks.watchdog_ms),
        help="default watchdog time [ms], 20..10000 and at least two periods (default 50, "
        "or two periods rounded up where longer: 67 at 30 Hz)",
    )
    p.add_argument(
        "--rate-hz", type=_arg(arg_checks.rate_hz), default=100.0, help="sampling rate, 1..1000 Hz"
    )
    p.add_argument(
        "--seq-start",
        type=_arg(arg_checks.seq_start),
        default=0,
        help="seq of the first sample of each connection, 0..4294967295 (try the wrap)",
    )
    p.add_argument(
        "--scenario", type=_arg(arg_checks.scenario), default="exp-1", help="plant preset (exp-1)"
    )
    p.add_argument(
        "--boot-s",
        type=_arg(arg_checks.boot_wait),
        default=0.0,
        metavar="S",
        help="model a board that resets on open: silent for S seconds after each connection "
        "(a pty: after the start), longer while bytes arrive (default 0)",
    )
    p.set_defaults(func=cmd_emulate)

    p = subparsers.add_parser(
        "run",
        help="run a scenario's controller on a (real or emulated) turntable",
        description="The discrete controller of scenario NAME in real time, paced by the "
        "device's telemetry; every sample is logged. Every exit goes through the safe "
        "stop (0 V, DISARM, log complete). Exit codes: 0 done, 2 bad argument, 3 link "
        "lost, 4 watchdog tripped, 5 device error, 6 runaway guard, 7 controller raised "
        "or returned a non-finite command, 8 device restarted, 9 port in use (locked by "
        "another process), 129 SIGHUP, 130 SIGINT, 143 SIGTERM.",
    )
    _one_line_errors(p)
    p.add_argument("name", type=_arg(arg_checks.scenario), help="scenario, e.g. exp-1")
    p.add_argument("--law", type=_arg(arg_checks.law), help=f"one of {', '.join(LAWS)}")
    p.add_argument(
        "--device",
        required=True,
        type=_arg(arg_checks.device_url),
        help="pyserial URL: /dev/ttyUSB0, socket://HOST:PORT, a pty path",
    )
    p.add_argument(
        "--duration",
        type=_arg(arg_checks.duration),
        help="seconds (default: the scenario's t_final)",
    )
    p.add_argument(
        "--log",
        type=_arg(arg_checks.log_path),
        help="CSV log, one row a sample (flushed as it goes)",
    )
    p.add_argument("--json", help="write the loop statistics to this JSON file")
    p.add_argument(
        "--watchdog-ms",
        type=_arg(arg_checks.watchdog_ms),
        help=f"arm the device with this watchdog, 20..{arg_checks.WATCHDOG_CAP_MS} ms (default: "
        f"the device's; up to 10000 with --allow-long-watchdog)",
    )
    p.add_argument(
        "--allow-long-watchdog",
        action="store_true",
        help=f"allow a watchdog over {arg_checks.WATCHDOG_CAP_MS} ms (also the device's "
        f"default); the risk: {arg_checks.WATCHDOG_RISK}",
    )
    p.add_argument(
        "--baud",
        type=_arg(arg_checks.baud),
        help="baud rate of a serial port (default 1000000, the firmware's SL_BAUD)",
    )
    p.add_argument(
        "--boot-wait",
        type=_arg(arg_checks.boot_wait),
        metavar="S",
        help="seconds to wait, sending nothing, for a board that resets when its port is "
        "opened (an Arduino's DTR) until its first frame (default 3 for a serial port, 0 "
        "for a pty or socket://)",
    )
    p.add_argument(
        "--link-timeout",
        type=_arg(arg_checks.link_timeout),
        help="seconds without telemetry before giving up (default 20 periods)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument(
        "--allow-simulation-scenario",
        action="store_true",
        help="run a scenario that is not a lab scenario (sim-a, sim-b: no sampled-data "
        "controller, no voltage limit)",
    )
    g = p.add_argument_group(
        "runaway guard",
        "on by default; the bounds come from the scenario (docs/lab.md), any one can be "
        "set here (inf: that bound off; finiteness is always checked)",
    )
    for name, unit in (("e1", "rad"), ("qdot", "rad/s"), ("theta-hat", "")):
        g.add_argument(
            f"--max-{name}",
            dest=f"max_{name.replace('-', '_')}",
            type=_arg(_limit(name.replace("-", "_"))),
            metavar="X",
            help=f"largest |{name.replace('-', '_')}|{' [' + unit + ']' if unit else ''}",
        )
    g.add_argument(
        "--max-saturated",
        type=_arg(_limit("saturated")),
        metavar="SHARE",
        help="largest share (0..1] of the last second's samples at the voltage limit",
    )
    g.add_argument("--no-guard", action="store_true", help="no runaway guard")
    p.add_argument(
        "--plot",
        nargs="?",
        const="",
        metavar="PNG",
        help="live view of q, q_ref, e1, u from the log (needs --log), in its own process: "
        "a window, or a PNG file replaced atomically at each redraw (every second plus the "
        "drawing time: 1-3 s behind the run on a loaded machine)",
    )
    p.set_defaults(func=cmd_run)

    p = subparsers.add_parser(
        "monitor",
        help="live view of a run log (q, q_ref, e1, u) while servolab run writes it",
        description="Draw a run log as it grows, in its own process: a window, or --png "
        "FILE replaced atomically at each redraw (every --interval seconds plus the drawing "
        "time, 0.1-1 s on a loaded machine). Reads the log only; the run never waits for "
        "it. It stops when --pid ends, when stdin closes (--until-eof), or, with neither, "
        "when the log has not grown for --idle seconds. A folder, a file that is not a "
        "run log, a dead --pid or a log that never appears: one line, exit 2.",
    )
    _one_line_errors(p)
    p.add_argument("log", help="the CSV log of servolab run --log")
    p.add_argument("--png", help="write the figure to this PNG file instead of a window")
    p.add_argument("--pid", type=int, help="stop reading when this process (the run) has ended")
    p.add_argument("--until-eof", action="store_true", help="stop reading when stdin is closed")
    p.add_argument(
        "--interval", type=float, default=1.0, help="seconds between redraws (default 1)"
    )
    p.add_argument(
        "--window", type=float, default=10.0, help="seconds of the log shown (default 10)"
    )
    p.add_argument(
        "--idle",
        type=float,
        default=10.0,
        help="without --pid or --until-eof: stop when the log has not grown for this long "
        "(default 10 s)",
    )
    p.set_defaults(func=cmd_monitor)


def build_parser() -> argparse.ArgumentParser:
    """A parser with just the hardware sub-commands."""
    parser = argparse.ArgumentParser(prog="servolab")
    register(parser.add_subparsers(dest="command", required=True))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``emulate``, ``run`` or ``monitor``; returns the exit code."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # a bad argument (exit 2, one line) or --help (exit 0)
        return int(exc.code or 0)
    try:
        return int(args.func(args) or 0)
    except ScenarioError as exc:
        print(f"servolab: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
