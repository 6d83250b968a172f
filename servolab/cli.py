"""The ``servolab`` command line: reproduce, simulate, emulate, run."""

from __future__ import annotations

import argparse
import ast
import json
import sys
from collections.abc import Sequence

from servolab import scenarios
from servolab.errors import ScenarioError, SimulationDiverged


def _parse_set(items: Sequence[str]) -> dict:
    """``FIELD=VALUE`` pairs; values are Python literals (numbers, tuples, strings)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ScenarioError(f"--set {item!r}: expected FIELD=VALUE")
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key] = value
    return out


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from servolab.reproduce import reproduce

    reproduce(
        args.out, engine=args.engine, progress=not args.quiet, experiments=not args.no_experiments
    )
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from servolab.simulate import simulate

    overrides = _parse_set(args.set)
    for field in ("law", "seed", "t_final", "controller"):
        value = getattr(args, field)
        if value is not None:
            overrides[field] = value
    sc = scenarios.get(args.name, **overrides)
    res = simulate(sc, engine=args.engine)
    summary = res.summary()
    if args.csv:
        res.to_pandas().to_csv(args.csv)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(summary, fh, indent=2)
    if not args.json or args.csv:
        print(json.dumps(summary, indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``servolab`` command."""
    parser = argparse.ArgumentParser(
        prog="servolab",
        description="Adaptive NN servo control after Na et al. (2020).",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("reproduce", help="every paper figure as PNG plus summary.json")
    p.add_argument("--out", default="figures", help="output directory (default ./figures)")
    p.add_argument("--engine", default="fast", choices=["fast", "blocks"])
    p.add_argument("--no-experiments", action="store_true", help="skip section VI")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser("simulate", help="one run of a scenario; prints its summary")
    p.add_argument("name", help=f"scenario, one of {scenarios.names()}")
    p.add_argument("--law", help="adaptive law (gradient, sigma, emod, proposed, finite-time...)")
    p.add_argument("--controller", help="adaptive, finite-time or pid")
    p.add_argument("--engine", default="fast", choices=["fast", "blocks"])
    p.add_argument("--seed", type=int)
    p.add_argument("--t-final", dest="t_final", type=float)
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override any scenario field, e.g. --set kappa=5 (repeatable)",
    )
    p.add_argument("--csv", help="write every sample to this CSV file")
    p.add_argument("--json", help="write the summary to this JSON file")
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
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ScenarioError, SimulationDiverged) as exc:
        print(f"servolab: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("servolab: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
