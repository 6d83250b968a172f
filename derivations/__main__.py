"""``python -m derivations [--json FILE] [--markdown FILE] [--latex FILE] [--no-numeric]``.

Prints the table of checks; exits 1 if a check raised an exception, 0 otherwise (a
``falsified`` or ``gap`` row about the paper is a finding, not an error).
"""

from __future__ import annotations

import argparse
import os
import sys

from . import pool


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(prog=f"python -m {__package__}", description=__doc__)
    parser.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    parser.add_argument("--markdown", metavar="FILE", help="write a Markdown table")
    parser.add_argument("--latex", metavar="FILE", help="write a LaTeX longtable")
    parser.add_argument("--no-numeric", action="store_true",
                        help="skip the cross-checks and probes that simulate with servolab")
    parser.add_argument("--timings", action="store_true",
                        help="print wall-clock and CPU seconds per section")
    args = parser.parse_args(argv)
    if (os.cpu_count() or 1) >= 2:
        pool.start()  # its server imports the checks while this process does
    from .report import has_errors, run_all, to_text, write

    timings: dict[str, float] = {}
    cpu: dict[str, float] = {}
    rows = run_all(include_numeric=not args.no_numeric, timings=timings, cpu=cpu)
    print(to_text(rows))
    if args.timings:
        print("   wall      CPU  section (CPU of the process that computed it)")
        for name, sec in timings.items():
            used = f"{cpu[name]:7.2f} s" if name in cpu else "   (read)"
            print(f"{sec:7.2f} s {used}  {name}")
        print(f"{'':9} {sum(cpu.values()):7.2f} s  total CPU of the sections")
    for fmt in ("json", "markdown", "latex"):
        path = getattr(args, fmt)
        if path:
            write(rows, path, fmt)
    return 1 if has_errors(rows) else 0


if __name__ == "__main__":
    sys.exit(main())
