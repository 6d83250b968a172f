"""The ``servolab`` command line: reproduce, simulate, emulate, run.

Every bad input ends the command with exit status 2 and one line on stderr that names the
value and what is allowed, before any long work: output paths are checked first, then
the scenario, then the simulation runs.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from servolab import scenarios
from servolab.errors import ScenarioError, SimulationDiverged
from servolab.params import CONTROLLERS, LAW_CHOICES, law_overrides

ENGINES = ("fast", "blocks")
#: Engines of ``servolab simulate`` (the sampled-data loop too).
SIMULATE_ENGINES = ("fast", "blocks", "sampled")
_WORDS = {"true": True, "false": False, "none": None, "inf": float("inf")}


class UsageError(Exception):
    """A bad command-line value; the message names it and what is allowed."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (and exit status 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _value(text: str) -> Any:
    """A ``--set`` value: true/false/none/inf (any case), a Python literal, else the text."""
    word = text.strip().lower()
    if word in _WORDS:
        return _WORDS[word]
    if word in ("-inf", "nan"):
        return float(word)
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        return text


def parse_set(items: Sequence[str]) -> dict[str, Any]:
    """``FIELD=VALUE`` pairs of ``--set`` as scenario overrides.

    Values are read as ``true``/``false`` (booleans), ``none``, ``inf``, Python literals
    (numbers, tuples such as ``(0, 0, 0, 0, 0, 5)``, dicts such as ``{'J': 0.125}``) or,
    failing those, strings.
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UsageError(
                f"--set {item!r}: expected FIELD=VALUE with a field name, e.g. --set kappa=5"
            )
        if key in out:
            raise UsageError(f"--set {item!r}: field {key!r} is set twice")
        out[key] = _value(value)
    return out


def check_output_file(option: str, path: str) -> Path:
    """Refuse (:class:`UsageError`) an output file that cannot be written, before any run.

    An existing file is opened for appending (not truncated); a new one is created and
    removed again.
    """
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{option} {path!r} is a directory; give a file name")
    parent = p.parent
    if not parent.is_dir():
        raise UsageError(f"{option} {path!r}: directory {str(parent)!r} does not exist")
    try:
        if p.exists():
            with open(p, "a"):
                pass
        else:
            with open(p, "x"):
                pass
            os.remove(p)
    except OSError as exc:
        raise UsageError(f"{option} {path!r} cannot be written: {exc.strerror}") from None
    return p


def check_output_dir(option: str, path: str) -> Path:
    """Create the output directory and check that a file can be written in it."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{option} {path!r} is a file; give a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
        probe = p / ".servolab-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise UsageError(
            f"{option} {path!r}: cannot create or write the directory: {exc.strerror}"
        ) from None
    return p


def _cmd_reproduce(args: argparse.Namespace) -> int:
    check_output_dir("--out", args.out)
    from servolab.reproduce import reproduce

    reproduce(
        args.out,
        engine=args.engine,
        progress=not args.quiet,
        experiments=not args.no_experiments,
        command=args.command_line,
    )
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    for option, path in (("--csv", args.csv), ("--json", args.json)):
        if path:
            check_output_file(option, path)
    if args.csv and args.json and Path(args.csv).resolve() == Path(args.json).resolve():
        raise UsageError(f"--csv and --json name the same file {args.csv!r}")
    overrides = parse_set(args.set)
    if args.law is not None:
        overrides.update(law_overrides(args.law))
    for field in ("seed", "t_final", "controller"):
        value = getattr(args, field)
        if value is not None:
            overrides[field] = value
    sc = scenarios.get(args.name, **overrides)

    from servolab import provenance
    from servolab.simulate import simulate

    compile_s = provenance.warm_up(
        provenance.compiled_kind(args.engine, sc),
        lambda: simulate(provenance.short(sc), engine=args.engine),
    )
    t0 = time.perf_counter()
    res = simulate(sc, engine=args.engine)
    run_s = time.perf_counter() - t0
    summary = res.summary() | {
        "units": provenance.UNITS,
        "null_means": provenance.NULL_MEANS,
        "run": provenance.run_info(args.command_line),
        "seconds": {
            "compile": round(compile_s, 2),
            "run": round(run_s, 3),
            "note": "compile: the first short call (numba compile or cache load); run: this run",
        },
        "versions": provenance.versions(),
        "overrides": provenance.overrides(sc),
        "settings": provenance.scenario_fields(sc),
    }
    if args.csv:
        res.to_pandas().to_csv(args.csv)
    text = json.dumps(provenance.finite_json(summary), indent=2, allow_nan=False)
    if args.json:
        Path(args.json).write_text(text + "\n")
    print(text)
    return 0


def _version() -> str:
    from servolab import __version__

    return f"servolab {__version__}"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``servolab`` command."""
    parser = Parser(
        prog="servolab",
        description="Adaptive NN servo control after Na et al. (2020).",
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "reproduce",
        help="every paper figure as PNG plus summary.json",
        description="Run the paper's simulations (section V) and sampled-data experiments "
        "(section VI); write every figure as PNG, with its caption, and summary.json.",
    )
    p.add_argument("--out", default="figures", help="output directory (default ./figures)")
    p.add_argument(
        "--engine",
        default="fast",
        choices=ENGINES,
        help="engine of the section V runs: fast (compiled, default) or blocks (python-control)",
    )
    p.add_argument("--no-experiments", action="store_true", help="skip section VI (Fig. 4-6)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser(
        "simulate",
        help="one run of a scenario; prints its summary",
        description="Simulate one scenario and print its summary as JSON (also written to "
        "--json F); --csv F writes every sample.",
    )
    p.add_argument("name", help=f"scenario, one of {', '.join(scenarios.names())}")
    p.add_argument(
        "--law",
        choices=LAW_CHOICES,
        metavar="LAW",
        help=f"adaptive law, one of {', '.join(LAW_CHOICES)} (pid: the PID controller)",
    )
    p.add_argument(
        "--controller",
        choices=CONTROLLERS,
        metavar="CONTROLLER",
        help=f"{', '.join(CONTROLLERS)} (default: the law's, (30) for finite-time, else (10))",
    )
    p.add_argument(
        "--engine",
        default="fast",
        choices=SIMULATE_ENGINES,
        help="fast (compiled, default), blocks (python-control, slow: a progress line per "
        "simulated second on stderr) or sampled (the 100 Hz digital controller and a ZOH)",
    )
    p.add_argument(
        "--seed", type=int, help="seed of the measurement noise, an integer >= 0 (default 0)"
    )
    p.add_argument(
        "--t-final",
        dest="t_final",
        type=float,
        metavar="SECONDS",
        help="duration [s] (default: the scenario's, 15 s for sim-a and sim-b)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override any scenario field, e.g. --set kappa=5, --set projection=false, "
        "--set theta0='(0,0,0,0,0,5)' (repeatable; fields in docs/scenarios.md)",
    )
    p.add_argument("--csv", metavar="FILE", help="write every sample to this CSV file")
    p.add_argument(
        "--json", metavar="FILE", help="write the printed summary also to this JSON file"
    )
    p.set_defaults(func=_cmd_simulate)

    try:
        from servolab.hardware import commands
    except ImportError:  # the hardware layer is optional at import time
        commands = None
    if commands is not None:
        commands.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``servolab`` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.command_line = shlex.join(["servolab", *argv])  # for the summaries' provenance
    try:
        return int(args.func(args) or 0)
    except (ScenarioError, SimulationDiverged, UsageError) as exc:
        print(f"servolab {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("servolab: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away (`servolab simulate ... | head`)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
