"""What an exercise is, and the building blocks of its checker.

An :class:`Exercise`'s checker takes the student's answer and returns ``(status,
message)``: :func:`right`, :func:`plausible` (a function passes the practice checks of its
properties; the graded test decides), :func:`wrong` (what is malformed or not right yet, and
a hint) or :func:`not_yet`; inside it, :class:`NotYet` and :class:`Malformed` say the same
by raising. A checker never holds an answer in clear: a number, a letter or a count is
compared with a salted digest of its value on a grid as fine as the exercise's tolerance
(:func:`key_digest`, :func:`keyed`; :func:`make_key` is the instructor's side).
:mod:`servolab.course.core` turns a checker's result into a
:class:`~servolab.course.core.Verdict`.
"""

from __future__ import annotations

import hashlib
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np


class CourseError(ValueError):
    """A course name that does not exist (an exercise id, a notebook number)."""


def right(message: str = "") -> tuple[str, str]:
    """A checker's result: right (with an optional remark)."""
    return "right", message


def plausible(message: str) -> tuple[str, str]:
    """A checker's result: a function passes the practice checks of its properties."""
    return "plausible", message + " The graded test calls it on inputs you have not seen."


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
        The code the released notebook has in place of the solution.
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


def is_stub(answer: object) -> bool:
    """True for the release's placeholder: ``...``, or a pair holding ``...`` (not None:
    None is an answer, and a wrong one)."""
    if isinstance(answer, tuple | list):
        return any(x is Ellipsis for x in answer)
    return answer is Ellipsis


class NotYet(Exception):
    """Raised inside a checker when a function answer is still the stub."""


class Malformed(Exception):
    """Raised inside a checker for an answer of the wrong form: what is wrong, and a hint."""

    def __init__(self, what: str, hint: str = ""):
        super().__init__(what)
        self.hint = hint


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


#: the salt of the practice checks' digests
SALT = "servolab-course-2020"


def _cell(x: object, rtol: float, atol: float) -> list[str]:
    """The grid cells of tolerance ``rtol`` around ``x`` (three of them), as text.

    A number is a cell of a log grid of step log(1 + rtol) with its sign (``"0"`` within
    ``atol`` of zero); an int or a letter is itself.
    """
    if rtol == 0 and isinstance(x, str):
        return [x.strip().lower()]
    v = as_float(x, "the number")
    if rtol == 0:
        return [str(int(v))] if v.is_integer() else ["not an integer"]
    if abs(v) <= atol:
        return ["0"]
    b = math.floor(math.log(abs(v)) / math.log1p(rtol))
    sign = "-" if v < 0 else "+"
    return [f"{sign}{b + d}" for d in (-1, 0, 1)]


def key_digest(exercise_id: str, cells: Sequence[str]) -> str:
    """The salted digest of one grid cell per element of an answer (the stored key)."""
    text = f"{SALT}:{exercise_id}:" + "|".join(cells)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def make_key(
    exercise_id: str, values: Sequence[object], rtols: Sequence[float], atol: float = 0.0
) -> str:
    """The key of an answer ``values`` (the instructor's side of :func:`keyed`)."""
    cells = []
    for v, r in zip(values, rtols, strict=True):
        grid = _cell(v, r, atol)
        cells.append(grid[len(grid) // 2])
    return key_digest(exercise_id, cells)


def keyed(
    exercise_id: str,
    answer: Sequence[object],
    key: str,
    rtols: Sequence[float],
    atol: float = 0.0,
    hint: str = "",
) -> tuple[str, str]:
    """Right when ``answer`` (a sequence) falls in the grid cells of ``key``, within the
    tolerances ``rtols`` (one per element; 0 for an exact int or letter); otherwise
    *not right yet*, with no direction."""
    if len(answer) != len(rtols):
        raise TypeError(f"the answer should have {len(rtols)} elements, not {len(answer)}")
    grids = [_cell(a, r, atol) for a, r in zip(answer, rtols, strict=True)]
    if any(key_digest(exercise_id, combo) == key for combo in itertools.product(*grids)):
        return right()
    return wrong("not right yet.", hint)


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

    The stub's body is ``return ...``. ``NotImplementedError`` also counts as not yet. A
    function that returns None is :class:`Malformed` (a ``return`` is missing). Any other
    exception propagates (the verdict says which, and on which line).
    """
    if not callable(fn):
        raise TypeError(f"the answer should be a function, not {type(fn).__name__}")
    try:
        out = fn(*args, **kwargs)
    except NotImplementedError as err:
        raise NotYet("the function is not written yet.") from err
    if is_stub(out):
        raise NotYet("the function still returns the stub `...`: write its body.")
    if out is None:
        raise Malformed("the function returned None.", "is a `return` missing?")
    return out


def same_arrays(got: object, want: Sequence[float], rtol: float, atol: float) -> bool:
    """True when ``got`` has the shape of ``want`` and agrees within the tolerance."""
    import numpy as np

    g = np.asarray(got, dtype=float)
    w = np.asarray(want, dtype=float)
    return g.shape == w.shape and bool(np.allclose(g, w, rtol=rtol, atol=atol))


def exercise(
    id: str,
    title: str,
    kind: str,
    goal: str,
    paper: str,
    name: str,
    stub: str,
    checker: Callable[[object], tuple[str, str]],
) -> Exercise:
    """An :class:`Exercise` (its ``stub`` stripped, ending with one newline)."""
    return Exercise(id, title, kind, goal, paper, name, stub.strip() + "\n", checker)


#: the seed of the practice inputs: fixed, so a verdict is reproducible
PRACTICE_SEED = 20200913


def practice_rng() -> np.random.Generator:
    """A fresh generator of the practice inputs (:data:`PRACTICE_SEED`)."""
    return np.random.default_rng(PRACTICE_SEED)


def as_pair(answer: object, what: str) -> tuple[float, float]:
    """``answer`` as a pair of finite floats; ``TypeError`` naming ``what`` otherwise."""
    if not isinstance(answer, tuple | list) or len(answer) != 2:
        raise TypeError(f"{what} should be a pair (a, b)")
    return as_float(answer[0], "the first number"), as_float(answer[1], "the second number")


def as_letter(answer: object, letters: str) -> str:
    """``answer`` as one of ``letters`` (lower case); ``TypeError`` naming them otherwise."""
    if not isinstance(answer, str) or answer.strip().lower() not in letters:
        raise TypeError(f"the answer should be one of the letters {list(letters)}")
    return answer.strip().lower()
