"""The teacher's two commands.

``python -m servolab.course release OUT [--source DIR] [--force]``: the student notebooks.

``python -m servolab.course grade SUBMISSIONS --csv FILE [--source DIR]``: run nbgrader's
autograde on ``SUBMISSIONS/<student>/*.ipynb`` with the instructor's hidden tests and write
``student, exercise, score, max_score``.
"""

from __future__ import annotations

import argparse
import sys

from servolab.course.checkers import CourseError


def main(argv: list[str] | None = None) -> int:
    """Run the command line; 0 on success, 2 for a bad argument (one line on stderr)."""
    parser = argparse.ArgumentParser(
        prog="python -m servolab.course",
        description="The course: release the student notebooks, grade the submissions.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    rel = sub.add_parser("release", help="write the student notebooks to OUT")
    rel.add_argument("out", metavar="OUT", help="folder to write (created)")
    rel.add_argument(
        "--source",
        metavar="DIR",
        help="the instructor's notebooks (default: the checkout's notebooks/, else the "
        "released notebooks shipped with servolab)",
    )
    rel.add_argument("--force", action="store_true", help="overwrite notebooks in OUT")
    grd = sub.add_parser("grade", help="grade SUBMISSIONS/<student>/*.ipynb")
    grd.add_argument("submissions", metavar="SUBMISSIONS", help="a folder per student")
    grd.add_argument("--csv", required=True, metavar="FILE", help="the scores file to write")
    grd.add_argument(
        "--source", metavar="DIR", help="the instructor's notebooks (default: the checkout's)"
    )
    args = parser.parse_args(argv)
    from servolab.course import grading

    try:
        if args.command == "release":
            written = grading.release(args.out, args.source, force=args.force)
            print(f"wrote {len(written)} student notebooks (no solutions) to {args.out}")
        else:
            rows = grading.grade(args.submissions, args.csv, args.source)
            students = len({r.student for r in rows})
            print(f"wrote {len(rows)} scores of {students} students to {args.csv}")
    except CourseError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
