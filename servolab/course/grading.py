"""Release and grade the course with nbgrader: hidden tests, restored at grading.

The instructor's notebooks (the repository's ``notebooks/``) are nbgrader *source*
notebooks. In each exercise:

* the answer cell (nbgrader ``solution``) holds the stub the student starts from, then the
  solution between ``### BEGIN SOLUTION`` and ``### END SOLUTION``;
* the graded test cell (nbgrader ``grade``, ``locked``, 1 point) holds the tests between
  ``### BEGIN HIDDEN TESTS`` and ``### END HIDDEN TESTS``;
* the explanation cell (a Markdown nbgrader ``grade`` and ``solution`` cell, 2 points) is
  graded by hand with the rubric it shows.

:func:`release` runs nbgrader's ``generate_assignment`` on the source: the student notebooks
have the stubs, no solution, no hidden test, no output. :func:`grade` runs
``generate_assignment`` again (the gradebook keeps the full source of every graded cell) and
``autograde`` on each student's folder: nbgrader puts the instructor's copy of every locked
cell back before it executes the notebook, so a submission that edits a test cell, deletes it,
types verdict lines or redefines :func:`servolab.course.check` gains nothing. Scores come from
nbgrader's gradebook (:class:`nbgrader.api.Gradebook`), one row per student and exercise.

nbgrader is the ``course`` extra (``pip install "servolab[course]"``); only these two
functions need it. Without a source, :func:`release` copies the released notebooks shipped
in the package (``servolab/course/released``, made by :func:`release` from the repository).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import logging
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from servolab.course.checkers import CourseError

#: the repository's instructor notebooks, in a source checkout
CHECKOUT_SOURCE = Path(__file__).resolve().parents[2] / "notebooks"
#: the released notebooks shipped in the package
PACKAGED_RELEASE = Path(__file__).resolve().parent / "released"
#: nbgrader's assignment name for the course (all notebooks in one assignment)
ASSIGNMENT = "servolab"
#: the text a released explanation cell starts from (nbgrader's ``text_stub``)
EXPLANATION_STUB = (
    "**Your explanation** (graded by hand, 0–2 points): in two or three sentences, why is "
    "the answer what it is?\n\n*Rubric:* 0 = no mechanism, or the result restated; "
    "1 = the mechanism named; 2 = the mechanism named and tied to the equation or claim "
    "of the paper that the exercise names.\n\nYOUR ANSWER HERE"
)
#: seconds a cell may run when a submission is graded
CELL_TIMEOUT = 300


@dataclass(frozen=True)
class Score:
    """One row of the scores file."""

    student: str
    exercise: str
    score: float | None
    max_score: float


def default_source() -> Path | None:
    """The instructor's notebooks of a checkout: the package's repository, else ``./notebooks``."""
    for candidate in (CHECKOUT_SOURCE, Path.cwd() / "notebooks"):
        if is_instructor_source(candidate):
            return candidate
    return None


def is_instructor_source(folder: Path) -> bool:
    """True when ``folder`` holds notebooks with nbgrader hidden tests."""
    if not folder.is_dir():
        return False
    return any("BEGIN HIDDEN TESTS" in p.read_text("utf-8") for p in folder.glob("*.ipynb"))


def _source_notebooks(source: str | Path) -> list[Path]:
    src = Path(source)
    paths = sorted(src.glob("*.ipynb")) if src.is_dir() else []
    if not paths:
        raise CourseError(f"--source {str(src)!r} has no notebooks (*.ipynb)")
    if not is_instructor_source(src):
        raise CourseError(
            f"--source {str(src)!r} has no hidden tests: give the instructor's notebooks"
        )
    return paths


def _nbgrader():
    try:
        from nbgrader.apps import NbGraderAPI
        from traitlets.config import Config
    except ImportError:
        raise CourseError("nbgrader is not installed: pip install 'servolab[course]'") from None
    return NbGraderAPI, Config


def _api(root: Path):
    NbGraderAPI, Config = _nbgrader()
    config = Config()
    config.CourseDirectory.root = str(root)
    config.CourseDirectory.course_id = ASSIGNMENT
    config.ClearSolutions.code_stub = {"python": ""}
    config.ClearSolutions.text_stub = EXPLANATION_STUB
    config.Execute.timeout = CELL_TIMEOUT
    config.Execute.allow_errors = True  # a raising cell costs only what depends on it
    config.OverwriteCells.add_missing_cells = True  # a deleted test cell comes back
    config.Autograde.create_student = True
    config.Exchange.root = str(root / "exchange")  # nbgrader's default is a system folder
    return NbGraderAPI(config=config)


def _run(what: str, result: dict) -> None:
    if not result.get("success"):
        tail = (result.get("error") or result.get("log") or "").strip().splitlines()
        raise CourseError(f"nbgrader {what} failed: {tail[-1] if tail else 'no message'}")


@contextlib.contextmanager
def _quiet():
    """nbgrader logs every step to stderr: keep it out of the teacher's terminal."""
    sink = io.StringIO()
    with contextlib.redirect_stderr(sink), contextlib.redirect_stdout(sink):
        logging.disable(logging.WARNING)
        try:
            yield
        finally:
            logging.disable(logging.NOTSET)


def _generate(source: Path, root: Path):
    """Copy the source notebooks into an nbgrader course at ``root`` and generate the release."""
    target = root / "source" / ASSIGNMENT
    target.mkdir(parents=True)
    for path in _source_notebooks(source):
        shutil.copy2(path, target / path.name)
    api = _api(root)
    with _quiet():
        _run("generate_assignment", api.generate_assignment(ASSIGNMENT))
    return api


def _tidy_release(path: Path) -> None:
    """The released notebook as a student sees it: no book-only tags, no trailing blanks."""
    nb = json.loads(path.read_text("utf-8"))
    for cell in nb["cells"]:
        tags = cell.get("metadata", {}).get("tags")
        if tags is not None:
            tags = ["answer" if t == "solution" else t for t in tags if t != "hide-cell"]
            cell["metadata"]["tags"] = tags
        text = "".join(cell["source"]).rstrip()
        parts = text.split("\n")
        cell["source"] = [p + "\n" for p in parts[:-1]] + [parts[-1]]
    path.write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n", "utf-8")


def _check_out(out: str | Path, force: bool) -> Path:
    if not str(out).strip():
        raise CourseError("OUT is empty: give the folder to write the student notebooks to")
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise CourseError(f"OUT {str(path)!r} is a file; give a folder (it is created)")
    if path.is_dir() and any(path.glob("*.ipynb")) and not force:
        raise CourseError(f"OUT {str(path)!r} already holds notebooks; add --force to overwrite")
    if path.exists() and CHECKOUT_SOURCE.exists() and path.resolve() == CHECKOUT_SOURCE.resolve():
        raise CourseError(f"OUT {str(path)!r} is the instructor's folder; give another one")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise CourseError(f"OUT {str(path)!r} cannot be made ({err.strerror})") from None
    if not os.access(path, os.W_OK):
        raise CourseError(f"OUT {str(path)!r} is not writable")
    return path


def release(out: str | Path, source: str | Path | None = None, force: bool = False) -> list[Path]:
    """Write the student notebooks to ``out``; return their paths.

    Parameters
    ----------
    out : path
        The folder to write (created). One that already holds notebooks is refused unless
        ``force``.
    source : path, optional
        The instructor's notebooks; default: the checkout's ``notebooks/`` if there is one,
        else the released notebooks shipped in the package are copied.
    force : bool
        Overwrite notebooks already in ``out``.

    Raises
    ------
    CourseError
        One line, before anything is written: a bad ``out`` or ``source``.
    """
    if source is None:
        source = default_source()
    if source is not None:
        _source_notebooks(source)
        if str(out).strip() and Path(out).resolve() == Path(source).resolve():
            raise CourseError(f"OUT {str(out)!r} is the instructor's folder; give another one")
        _nbgrader()
    dest = _check_out(out, force)
    written = []
    if source is None:
        for path in sorted(PACKAGED_RELEASE.glob("*.ipynb")):
            shutil.copy2(path, dest / path.name)
            written.append(dest / path.name)
        return written
    with tempfile.TemporaryDirectory(prefix="servolab-release-") as tmp:
        _generate(Path(source), Path(tmp))
        for path in sorted((Path(tmp) / "release" / ASSIGNMENT).glob("*.ipynb")):
            _tidy_release(path)
            shutil.copy2(path, dest / path.name)
            written.append(dest / path.name)
    return written


def exercise_name(grade_id: str) -> str:
    """The scores file's name of an nbgrader grade cell: ``test_02_3`` -> ``02.3``,
    ``why_02_3`` -> ``02.3 explanation``."""
    kind, nn, k = grade_id.split("_")
    return f"{nn}.{k}" if kind == "test" else f"{nn}.{k} explanation"


def grade(
    submissions: str | Path, csv_path: str | Path, source: str | Path | None = None
) -> list[Score]:
    """Grade every student's folder of ``submissions`` and write the scores to ``csv_path``.

    ``submissions/<student>/`` holds that student's notebooks under their released names
    (any subset: a missing notebook scores 0). Each notebook is executed by nbgrader's
    ``autograde`` with the instructor's test cells put back. The CSV has one row per student
    and exercise: ``student, exercise, score, max_score``; an explanation that a student wrote
    has an empty score until it is graded by hand (one left as released scores 0).

    Raises
    ------
    CourseError
        One line, before any notebook runs: a bad folder, file or source.
    """
    subs = Path(submissions)
    if not subs.is_dir():
        raise CourseError(f"SUBMISSIONS {str(subs)!r} is not a folder")
    students = sorted(p for p in subs.iterdir() if p.is_dir() and not p.name.startswith("."))
    if not students:
        raise CourseError(f"SUBMISSIONS {str(subs)!r} has no student folders")
    if source is None:
        source = default_source()
        if source is None:
            raise CourseError(
                "grading needs the instructor's notebooks (the hidden tests): --source DIR"
            )
    names = {p.name for p in _source_notebooks(source)}
    csv_file = Path(csv_path)
    if not str(csv_path).strip() or csv_file.is_dir():
        raise CourseError(f"--csv {str(csv_path)!r} is not a file name")
    if not csv_file.parent.is_dir():
        raise CourseError(f"--csv {str(csv_path)!r}: its folder does not exist")
    for student in students:
        if not any(student.glob("*.ipynb")):
            continue
        unknown = sorted(p.name for p in student.glob("*.ipynb") if p.name not in names)
        if unknown:
            raise CourseError(
                f"{student.name}/{unknown[0]} is not a course notebook; names: {sorted(names)}"
            )
    _nbgrader()
    from nbgrader.api import Gradebook

    rows: list[Score] = []
    with tempfile.TemporaryDirectory(prefix="servolab-grade-") as tmp:
        root = Path(tmp)
        api = _generate(Path(source), root)
        graded = []
        for student in students:
            if not any(student.glob("*.ipynb")):
                continue  # nothing submitted: zeros below, no run
            dest = root / "submitted" / student.name / ASSIGNMENT
            dest.mkdir(parents=True)
            for path in student.glob("*.ipynb"):
                shutil.copy2(path, dest / path.name)
            with _quiet(), _no_compile_notice():
                _run(f"autograde of {student.name}", api.autograde(ASSIGNMENT, student.name))
            graded.append(student.name)
        with _quiet(), Gradebook(api.coursedir.db_url, ASSIGNMENT) as gb:
            for student in students:
                if student.name not in graded:
                    for notebook in sorted(
                        gb.find_assignment(ASSIGNMENT).notebooks, key=lambda n: n.name
                    ):
                        for cell in sorted(notebook.grade_cells, key=lambda c: _order(c.name)):
                            rows.append(
                                Score(student.name, exercise_name(cell.name), 0.0, cell.max_score)
                            )
                    continue
                sub = gb.find_submission(ASSIGNMENT, student.name)
                for notebook in sorted(sub.notebooks, key=lambda n: n.name):
                    for g in sorted(notebook.grades, key=lambda g: _order(g.name)):
                        pending = g.needs_manual_grade and g.manual_score is None
                        rows.append(
                            Score(
                                student.name,
                                exercise_name(g.name),
                                None if pending else float(g.score),
                                float(g.max_score),
                            )
                        )
    with open(csv_file, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["student", "exercise", "score", "max_score"])
        for r in rows:
            score = "" if r.score is None else f"{r.score:g}"
            writer.writerow([r.student, r.exercise, score, f"{r.max_score:g}"])
    return rows


def _order(grade_id: str) -> tuple[int, int, int]:
    kind, nn, k = grade_id.split("_")
    return int(nn), int(k), 0 if kind == "test" else 1


@contextlib.contextmanager
def _no_compile_notice():
    """The graded kernels inherit this: no compile notices in the graded notebooks."""
    old = os.environ.get("SERVOLAB_COMPILE_NOTICE")
    os.environ["SERVOLAB_COMPILE_NOTICE"] = "0"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("SERVOLAB_COMPILE_NOTICE", None)
        else:
            os.environ["SERVOLAB_COMPILE_NOTICE"] = old
