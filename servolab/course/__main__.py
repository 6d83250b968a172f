"""``python -m servolab.course student OUT [--notebooks DIR]``: write the student edition."""

from __future__ import annotations

import argparse
import sys

from servolab.course.core import CourseError
from servolab.course.edition import NOTEBOOKS, student_edition


def main(argv: list[str] | None = None) -> int:
    """Run the command line; 0 on success, 2 for a bad argument (one line on stderr)."""
    parser = argparse.ArgumentParser(
        prog="python -m servolab.course",
        description="The course's student edition: the notebooks without solutions.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    student = sub.add_parser("student", help="write the student edition to OUT")
    student.add_argument("out", metavar="OUT", help="folder to write (created)")
    student.add_argument("--notebooks", default=str(NOTEBOOKS), help="instructor notebooks")
    args = parser.parse_args(argv)
    try:
        written = student_edition(args.out, args.notebooks)
    except CourseError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {len(written)} notebooks (no solutions) to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
