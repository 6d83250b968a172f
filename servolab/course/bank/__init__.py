"""The exercise bank: the exercises of the eight notebooks, one module per notebook.

A practice check never holds the answer in clear: a number, a letter, a count or a SymPy
expression is compared with a salted digest of its value (each module's ``KEYS``, made by
:func:`servolab.course.checkers.make_key` from the instructor's values, which stay in the
instructor's notebooks and the tests); a function is called on inputs the notebook does not
show and checked for properties that any right answer has (``plausible``), or against
servolab's own implementation of the paper where the exercise is to use it. No check says
whether a number is too large or too small, and the hints name a likely mistake, never the
formula. What is graded is decided by the hidden tests of the instructor's notebooks
(:mod:`servolab.course.grading`).

Each module lists its exercises in ``EXERCISES``; :data:`EXERCISES` here gathers them, in
order. Nothing is registered as a side effect of an import.
"""

from __future__ import annotations

from servolab.course.bank import (
    nb01_servo_and_friction,
    nb02_adaptive_laws,
    nb03_robustness,
    nb04_finite_time,
    nb05_excitation_identifiability,
    nb06_linearised_analysis,
    nb07_checking_the_proofs,
    nb08_turntable_lab,
)
from servolab.course.checkers import CourseError, Exercise

#: the modules of the notebooks' exercises, in the notebooks' order
MODULES = (
    nb01_servo_and_friction,
    nb02_adaptive_laws,
    nb03_robustness,
    nb04_finite_time,
    nb05_excitation_identifiability,
    nb06_linearised_analysis,
    nb07_checking_the_proofs,
    nb08_turntable_lab,
)


def _gather(modules: tuple) -> tuple[Exercise, ...]:
    """The exercises of ``modules``, in order; :class:`CourseError` for an id defined twice."""
    found: dict[str, Exercise] = {}
    for module in modules:
        for ex in module.EXERCISES:
            if ex.id in found:
                raise CourseError(f"exercise {ex.id!r} is defined twice")
            found[ex.id] = ex
    return tuple(sorted(found.values(), key=lambda e: tuple(int(x) for x in e.id.split("."))))


#: every exercise of the course, in order
EXERCISES = _gather(MODULES)
