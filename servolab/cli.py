"""The ``servolab`` command line: reproduce, simulate, emulate, run.

Every bad input ends the command with exit status 2 and one line on stderr that names the
value and what is allowed, before any long work: output paths are checked first, then
the scenario, then the simulation runs. Options that set the same scenario field to
different values (``--law pid --controller adaptive``, ``--seed 4 --set seed=5``) are such
a bad input: the line names both. Ctrl-C ends the command with ``servolab: interrupted``
and exit status 130, also while numba and the kernels load: this module imports only the
standard library and :mod:`servolab.errors` at its top (``import servolab`` is light too),
the rest inside :func:`main`, under its handler.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import json
import os
import shlex
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, NoReturn

from servolab.errors import ScenarioError, SimulationDiverged  # no imports of its own

ENGINES = ("fast", "blocks")
#: Engines of ``servolab simulate`` (the sampled-data loop too).
SIMULATE_ENGINES = ("fast", "blocks", "sampled")
_WORDS = {"true": True, "false": False, "none": None, "inf": float("inf")}


class UsageError(Exception):
    """A bad command-line value; the message names it and what is allowed."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (and exit status 2).

    ``commands``: the sub-commands' parsers by name (set by :func:`build_parser`).
    """

    commands: dict[str, argparse.ArgumentParser] = {}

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


@contextlib.contextmanager
def _compile_notices(on: bool) -> Iterator[None]:
    """With ``on`` False, servolab's compile notices are silenced while the command runs.

    Sets the variable that servolab reads before each notice
    (``servolab._jit.NOTICE_VARIABLE``, ``SERVOLAB_COMPILE_NOTICE=0``), and restores it.
    """
    if on:
        yield
        return
    from servolab._jit import NOTICE_VARIABLE

    before = os.environ.get(NOTICE_VARIABLE)
    os.environ[NOTICE_VARIABLE] = "0"
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(NOTICE_VARIABLE, None)
        else:
            os.environ[NOTICE_VARIABLE] = before


def _cmd_reproduce(args: argparse.Namespace) -> int:
    check_output_dir("--out", args.out)
    with _compile_notices(not args.quiet):
        from servolab.reproduction.reproduce import reproduce

        reproduce(
            args.out,
            engine=args.engine,
            progress=not args.quiet,
            experiments=not args.no_experiments,
            command=args.command_line,
        )
    return 0


def simulate_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The scenario overrides of ``servolab simulate``'s options, refused where they conflict.

    ``--set`` pairs first, then ``--law`` (``pid``: ``controller=pid``), ``--controller``,
    ``--seed`` and ``--t-final``. Two options that set one field to different values are
    a :class:`UsageError` naming both (no precedence applies), and so is an adaptive law
    (``--law``, ``--set law=``) beside the PID controller, which runs none.
    """
    from servolab.data.scenario import law_overrides

    overrides = parse_set(args.set)
    given = {item.partition("=")[0].strip(): f"--set {item}" for item in args.set}
    flags: list[tuple[str, Any, str]] = []
    if args.law is not None:
        ((field, value),) = law_overrides(args.law).items()
        flags.append((field, value, f"--law {args.law}"))
    flags += [
        (field, getattr(args, field), f"{option} {getattr(args, field)}")
        for field, option in (
            ("controller", "--controller"),
            ("seed", "--seed"),
            ("t_final", "--t-final"),
        )
        if getattr(args, field) is not None
    ]
    for field, value, option in flags:
        if field in overrides and overrides[field] != value:
            raise UsageError(
                f"{given[field]} and {option} conflict: they set {field} to "
                f"{overrides[field]!r} and {value!r}; give one of them"
            )
        overrides[field] = value
        given.setdefault(field, option)
    if overrides.get("controller") == "pid" and "law" in overrides:
        raise UsageError(
            f"{given['law']} and {given['controller']} conflict: the PID controller runs no "
            "adaptive law (--law pid selects it); give one of them"
        )
    return overrides


#: Significant digits of the numbers in ``simulate --csv``: every digit a run's signals
#: carry, none of the float noise of the time grid (0.7000000000000001 is written 0.7).
CSV_DIGITS = 12


def write_csv(res, path: str | Path) -> None:
    """Every sample of ``res`` as CSV: a header with each column's unit, ``t [s]`` first.

    Columns: :meth:`~servolab.data.result.Result.to_pandas`'s, each named ``NAME [UNIT]``
    (units of :data:`servolab.data.signal_names.SIGNALS` and, for the estimates,
    :func:`servolab.reproduction.provenance.param_unit`); numbers with :data:`CSV_DIGITS`
    significant digits.
    """
    from servolab.data.signal_names import SIGNALS
    from servolab.reproduction.provenance import param_unit

    frame = res.to_pandas()
    units = {name: unit for name, (unit, _) in SIGNALS.items()} | {"pe_margin": "1"}
    columns = []
    for name in frame.columns:
        base, _, entry = name.partition("[")
        unit = param_unit(entry.rstrip("]")) if entry else units[name]
        columns.append(f"{name} [{unit}]")
    frame.columns = columns
    frame.index.name = "t [s]"
    frame.to_csv(path, float_format=f"%.{CSV_DIGITS}g")


def _cmd_simulate(args: argparse.Namespace) -> int:
    for option, path in (("--csv", args.csv), ("--json", args.json)):
        if path:
            check_output_file(option, path)
    if args.csv and args.json and Path(args.csv).resolve() == Path(args.json).resolve():
        raise UsageError(f"--csv and --json name the same file {args.csv!r}")
    from servolab import scenarios

    sc = scenarios.get(args.name, **simulate_overrides(args))

    from servolab.reproduction import provenance
    from servolab.simulation import simulate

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
        write_csv(res, args.csv)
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
    from servolab import scenarios
    from servolab.data.scenario import CONTROLLERS, LAW_CHOICES

    parser = Parser(
        prog="servolab",
        description="Adaptive NN servo control after Na et al. (2020).",
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    parser.commands = sub.choices  # name -> its parser (for the errors of _parse)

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
    p.add_argument(
        "--quiet",
        action="store_true",
        help="no progress lines and no compile notices (sets SERVOLAB_COMPILE_NOTICE=0)",
    )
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
        help=f"adaptive law, one of {', '.join(LAW_CHOICES)} (pid: the PID controller, "
        "the same as --controller pid). Options that disagree (--law pid --controller "
        "adaptive, --law gradient --controller pid, --law sigma --set law=emod) stop with "
        "exit status 2 naming both: none takes precedence",
    )
    p.add_argument(
        "--controller",
        choices=CONTROLLERS,
        metavar="CONTROLLER",
        help=f"{', '.join(CONTROLLERS)} (default: the law's, (30) for finite-time, else (10); "
        "pid runs no adaptive law, so it takes no --law but pid)",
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
    p.add_argument(
        "--csv",
        metavar="FILE",
        help="write every sample to this CSV file (header: each column with its unit, "
        "t [s] first; numbers with 12 significant digits)",
    )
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


def _parse(argv: list[str]) -> argparse.Namespace:
    """Parse ``argv``; an unknown option is reported by the sub-command it was given to."""
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:
        command = parser.commands.get(args.command)
        before = argv.index(args.command) if args.command in argv else len(argv)
        blamed = parser if command is None or argv.index(extra[0]) < before else command
        blamed.error(f"unrecognized arguments: {' '.join(extra)}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``servolab`` console script; returns the exit status.

    Everything but the standard library is imported in here, inside the handler of
    Ctrl-C: an interrupt while numba or the kernels load is the same clean
    ``servolab: interrupted`` (exit status 130) as one during a run.
    """
    command = "servolab"
    try:
        argv = list(sys.argv[1:] if argv is None else argv)
        args = _parse(argv)
        command = f"servolab {args.command}"
        args.command_line = shlex.join(["servolab", *argv])  # for the summaries' provenance
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("servolab: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away (`servolab simulate ... | head`)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except (UsageError, ScenarioError, SimulationDiverged) as exc:
        print(f"{command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
