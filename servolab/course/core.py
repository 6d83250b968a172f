"""Exercises, verdicts and the checks a student calls: ``check("02.3", answer)``.

An exercise's checker takes the student's answer and returns a :class:`Verdict`: ``right``,
``wrong`` (what is wrong and a hint) or ``not yet`` (the answer is still the student
edition's stub, ``...``). A verdict never contains the expected answer. A checker that meets
an answer it cannot use (a wrong type, a function that raises) says so as ``wrong``; it
never raises.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

#: the three verdicts, in the order a progress table lists them
STATUSES = ("right", "wrong", "not yet")


class CourseError(ValueError):
    """A course name that does not exist (an exercise id, a notebook number)."""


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
        mark = {"right": "✔", "wrong": "✘", "not yet": "…"}[self.status]
        text = f"{mark} {self.exercise} {self.status}"
        return f"{text}: {self.message}" if self.message else text + "."


def right(message: str = "") -> tuple[str, str]:
    """A checker's result: right (with an optional remark)."""
    return "right", message


def wrong(what: str, hint: str = "") -> tuple[str, str]:
    """A checker's result: wrong, what is wrong and a hint."""
    return "wrong", f"{what} Hint: {hint}" if hint else what


def not_yet(message: str = "") -> tuple[str, str]:
    """A checker's result: the stub is still there."""
    return "not yet", message


@dataclass(frozen=True)
class Exercise:
    """One exercise of a notebook.

    Attributes
    ----------
    id : str
        ``"NN.k"``: notebook NN, exercise k.
    title : str
        A few words.
    kind : str
        ``predict``, ``parameter``, ``function``, ``block``, ``proof`` or ``rig``.
    goal : str
        The learning goal of the notebook it serves (e.g. ``"goal 3"``).
    paper : str
        What of the paper it is about (an equation, a figure, a claim).
    name : str
        The variable the solution defines and the check reads.
    stub : str
        The code of the student edition in place of the solution.
    checker : callable
        ``checker(answer) -> (status, message)``.
    """

    id: str
    title: str
    kind: str
    goal: str
    paper: str
    name: str
    stub: str
    checker: Callable[[object], tuple[str, str]] = field(repr=False)

    @property
    def notebook(self) -> str:
        """The notebook number, ``"02"``."""
        return self.id.split(".")[0]


_REGISTRY: dict[str, Exercise] = {}
#: the last verdict of each exercise in this kernel (for :func:`progress`)
_LAST: dict[str, Verdict] = {}


def exercise(
    id: str, title: str, kind: str, goal: str, paper: str, name: str, stub: str
) -> Callable:
    """Register the decorated checker as exercise ``id``."""

    def register(checker: Callable[[object], tuple[str, str]]) -> Callable:
        if id in _REGISTRY:
            raise CourseError(f"exercise {id!r} is registered twice")
        _REGISTRY[id] = Exercise(id, title, kind, goal, paper, name, stub.strip() + "\n", checker)
        return checker

    return register


def exercises(notebook: str | None = None) -> list[Exercise]:
    """Every exercise, or those of one notebook (``"02"``), in order."""
    from servolab.course import bank  # noqa: F401  (registers the exercises)

    found = sorted(_REGISTRY.values(), key=lambda e: tuple(int(x) for x in e.id.split(".")))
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


def is_stub(answer: object) -> bool:
    """True for the student edition's placeholder: ``...``, None, or a pair holding ``...``."""
    if isinstance(answer, tuple | list):
        return any(x is Ellipsis for x in answer)
    return answer is Ellipsis or answer is None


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
        except Exception as err:  # a checker meets an answer it cannot use: never a traceback
            status, message = wrong(
                f"the answer could not be checked ({type(err).__name__}: {err}).",
                f"`{ex.name}` should be what the exercise asks for.",
            )
    result = Verdict(ex.id, status, message)
    _LAST[ex.id] = result
    return result


def check(exercise_id: str, answer: object) -> None:
    """Print whether ``answer`` is right, or what is wrong and a hint (never the answer)."""
    print(verdict(exercise_id, answer))


def progress(notebook: str) -> None:
    """Print the last verdict of each exercise of ``notebook`` in this kernel."""
    for ex in exercises(notebook):
        seen = _LAST.get(ex.id)
        status = seen.status if seen else "not checked"
        print(f"{ex.id}  {status:11s}  {ex.title} ({ex.paper})")


class NotYet(Exception):
    """Raised inside a checker when a function answer is still the stub."""


# ---------------------------------------------------------------- building blocks of checkers


def as_float(answer: object, what: str) -> float:
    """``answer`` as a finite float; ``TypeError``/``ValueError`` naming ``what`` otherwise."""
    if (
        isinstance(answer, bool)
        or not isinstance(answer, int | float)
        and not hasattr(answer, "__float__")
    ):
        raise TypeError(f"{what} should be a number, not {type(answer).__name__}")
    x = float(answer)
    if not math.isfinite(x):
        raise ValueError(f"{what} is {x}")
    return x


def close(x: float, y: float, rtol: float, atol: float = 0.0) -> bool:
    """|x - y| <= atol + rtol |y|."""
    return abs(x - y) <= atol + rtol * abs(y)


def number(
    answer: object,
    expected: float,
    rtol: float,
    atol: float = 0.0,
    what: str = "the number",
    traps: Iterable[tuple[float, str]] = (),
    hint: str = "",
) -> tuple[str, str]:
    """Check a number against ``expected`` (tolerance from the physics of the exercise).

    ``traps`` are (value, message) pairs for known wrong answers, each with its own hint.
    """
    x = as_float(answer, what)
    if close(x, expected, rtol, atol):
        return right()
    for value, message in traps:
        if close(x, value, rtol, atol):
            return wrong(f"{what} is off.", message)
    direction = "too large" if x > expected else "too small"
    return wrong(f"{what} is {direction}.", hint)


def choice(answer: object, key: str, options: dict[str, str]) -> tuple[str, str]:
    """Check a multiple-choice answer (a letter); a wrong letter gets that option's hint."""
    if not isinstance(answer, str) or answer.strip().lower() not in options:
        raise TypeError(f"the answer should be one of the letters {sorted(options)}")
    letter = answer.strip().lower()
    if letter == key:
        return right()
    return wrong(f"({letter}) is not it.", options[letter])


def call(fn: object, *args, **kwargs):
    """Call a student's function; :class:`NotYet` if it is still the stub.

    The stub's body is ``...``: it returns None. ``NotImplementedError`` also counts as
    not yet. Any other exception propagates (the verdict says which).
    """
    if not callable(fn):
        raise TypeError(f"the answer should be a function, not {type(fn).__name__}")
    try:
        out = fn(*args, **kwargs)
    except NotImplementedError as err:
        raise NotYet("the function is not written yet.") from err
    if is_stub(out):
        raise NotYet("the function still returns nothing: write its body.")
    return out


def same_arrays(got: object, want: Sequence[float], rtol: float, atol: float) -> bool:
    """True when ``got`` has the shape of ``want`` and agrees within the tolerance."""
    import numpy as np

    g = np.asarray(got, dtype=float)
    w = np.asarray(want, dtype=float)
    return g.shape == w.shape and bool(np.allclose(g, w, rtol=rtol, atol=atol))
