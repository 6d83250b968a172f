"""Exercises, verdicts and the practice checks a student calls: ``check("02.3", answer)``.

An exercise's checker takes the student's answer and returns a :class:`Verdict`: ``right``,
``plausible`` (a function passes the practice checks of its properties; the graded test
decides), ``wrong`` (what is malformed or not right yet, and a hint) or ``not yet`` (the
answer is still the release's stub, ``...``). A verdict never contains the expected answer
and never says whether a number is too large or too small. A checker that meets an answer
it cannot use (a wrong type, a function that raises) says so as ``wrong``; it never raises.

The practice checks hold no answer in clear: a number, a letter or a count is compared with
a salted digest of its value on a grid as fine as the exercise's tolerance
(:func:`~servolab.course.checkers.key_digest`, :func:`~servolab.course.checkers.keyed`).
What is graded is decided by the hidden tests of the
instructor's notebooks (:mod:`servolab.course.grading`), not by these checks.
"""

from __future__ import annotations

import traceback
from dataclasses import dataclass
from pathlib import Path

from servolab.course.bank import EXERCISES
from servolab.course.checkers import (
    CourseError,
    Exercise,
    Malformed,
    NotYet,
    is_stub,
    not_yet,
    wrong,
)

#: the verdicts, in the order a progress table lists them
STATUSES = ("right", "plausible", "wrong", "not yet")


@dataclass(frozen=True)
class Verdict:
    """What a check says about an answer.

    Attributes
    ----------
    exercise : str
        The exercise id, e.g. ``"02.3"``.
    status : str
        ``"right"``, ``"wrong"`` or ``"not yet"``.
    message : str
        One or two sentences: what is wrong, a hint; never the expected answer.
    """

    exercise: str
    status: str
    message: str = ""

    @property
    def passed(self) -> bool:
        """True for ``right``."""
        return self.status == "right"

    def __str__(self) -> str:
        mark = {"right": "✔", "plausible": "~", "wrong": "✘", "not yet": "…"}[self.status]
        text = f"{mark} {self.exercise} {self.status}"
        return f"{text}: {self.message}" if self.message else text + "."


#: the last verdict of each exercise in this kernel (for :func:`progress`)
_LAST: dict[str, Verdict] = {}


def exercises(notebook: str | None = None) -> list[Exercise]:
    """Every exercise, or those of one notebook (``"02"``), in order."""
    found = list(EXERCISES)
    if notebook is None:
        return found
    chosen = [e for e in found if e.notebook == notebook]
    if not chosen:
        known = sorted({e.notebook for e in found})
        raise CourseError(f"no exercises for notebook {notebook!r}; notebooks: {known}")
    return chosen


def get(exercise_id: str) -> Exercise:
    """The exercise ``exercise_id``; :class:`CourseError` naming the known ids otherwise."""
    by_id = {e.id: e for e in exercises()}
    if exercise_id not in by_id:
        raise CourseError(f"no exercise {exercise_id!r}; exercises: {', '.join(by_id)}")
    return by_id[exercise_id]


def where_it_raised(err: BaseException) -> str:
    """`` (line N of your code)``: the last line of the traceback outside servolab, or ''."""
    import servolab

    package = str(Path(servolab.__file__).resolve().parent)
    frames = [
        f for f in traceback.extract_tb(err.__traceback__) if not f.filename.startswith(package)
    ]
    return f" (line {frames[-1].lineno} of your code)" if frames else ""


def verdict(exercise_id: str, answer: object) -> Verdict:
    """The verdict on ``answer`` (nothing printed); it is also what :func:`progress` shows."""
    ex = get(exercise_id)
    if is_stub(answer):
        status, message = not_yet(f"`{ex.name}` is still the stub `...`: replace it.")
    else:
        try:
            status, message = ex.checker(answer)
        except NotYet as stop:
            status, message = not_yet(str(stop))
        except Malformed as bad:
            status, message = wrong(str(bad), bad.hint)
        except Exception as err:  # a checker meets an answer it cannot use: never a traceback
            status, message = wrong(
                f"the answer could not be checked ({type(err).__name__}: {err})"
                f"{where_it_raised(err)}.",
                f"`{ex.name}` should be what the exercise asks for.",
            )
    result = Verdict(ex.id, status, message)
    _LAST[ex.id] = result
    return result


def check(exercise_id: str, answer: object) -> None:
    """Print whether ``answer`` is right, or what is wrong and a hint (never the answer)."""
    print(verdict(exercise_id, answer))


def progress(notebook: str) -> None:
    """Print the last verdict of each exercise of ``notebook`` in this kernel (its title
    only: no formula before an attempt)."""
    for ex in exercises(notebook):
        seen = _LAST.get(ex.id)
        status = seen.status if seen else "not checked"
        print(f"{ex.id}  {status:11s}  {ex.title}")
