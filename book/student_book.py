"""Build the student book: the same Jupyter Book, from the released notebooks.

    python book/student_book.py OUT [--cache DIR] [--strict]

The book's sources are copied into ``OUT/source`` with ``notebooks/`` replaced by the release
(``python -m servolab.course release``: the stubs, no solution, no hidden test, no model
answer) and built into ``OUT/_build/html``. The released notebooks are not executed (a
student runs them); the book's Markdown pages that execute code (the derivations report) are
executed as in the instructor book, or taken from the jupyter-cache folder ``--cache`` (the
instructor book's, where they already are). ``--strict``: warnings are errors, as for the
instructor book (``-W -n --keep-going``).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

BOOK = Path(__file__).resolve().parent
ROOT = BOOK.parent


def stage(out: Path, cache: Path | None, released: Path | None = None) -> Path:
    """Copy the book into ``out / "source"`` with the released notebooks (made from the
    instructor's notebooks, or copied from ``released``); return it."""
    import yaml

    from servolab.course import grading

    src = out / "source"
    if src.exists():
        shutil.rmtree(src)
    ignore = shutil.ignore_patterns("_build", "notebooks", "docs", "student_book.py")
    shutil.copytree(BOOK, src, ignore=ignore)
    (src / "docs").symlink_to(ROOT / "docs", target_is_directory=True)
    if released is None:
        grading.release(src / "notebooks", source=ROOT / "notebooks")
    else:
        shutil.copytree(released, src / "notebooks")
    config = yaml.safe_load((BOOK / "_config.yml").read_text())
    config["title"] = config["title"] + " (student edition)"
    execute = config.setdefault("execute", {})
    execute["exclude_patterns"] = ["notebooks/*"]  # the students run them
    if cache is not None:
        execute["cache"] = str(cache)
    (src / "_config.yml").write_text(yaml.safe_dump(config, sort_keys=False))
    return src


def build(
    out: str | Path,
    cache: str | Path | None = None,
    strict: bool = False,
    released: str | Path | None = None,
):
    """Stage and build the student book into ``out``; the finished process. ``released``: a
    folder of released notebooks to use instead of releasing the instructor's anew."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    src = stage(
        out, None if cache is None else Path(cache), None if released is None else Path(released)
    )
    jb = shutil.which("jupyter-book")
    if jb is None:
        raise SystemExit("jupyter-book is not installed (the docs extra)")
    cmd = [jb, "build", str(src), "--path-output", str(out)]
    if strict:
        cmd += ["-W", "-n", "--keep-going"]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", metavar="OUT", help="folder for the staged sources and the HTML")
    parser.add_argument("--cache", metavar="DIR", help="a jupyter-cache folder to reuse")
    parser.add_argument("--strict", action="store_true", help="warnings are errors")
    args = parser.parse_args(argv)
    proc = build(args.out, args.cache, args.strict)
    sys.stdout.write(proc.stdout[-3000:])
    sys.stderr.write(proc.stderr[-3000:])
    if proc.returncode == 0:
        print(f"student book: {Path(args.out) / '_build' / 'html' / 'index.html'}")
    return proc.returncode


if __name__ == "__main__":
    sys.exit(main())
