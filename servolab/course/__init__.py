"""The course: exercises with practice checks, hidden graded tests, release and grading.

In a notebook::

    from servolab import course
    course.check("02.3", answer_02_3)   # practice: right, not yet, or what is malformed
    course.progress("02")               # the last verdict of each exercise of notebook 2

The teacher's commands (nbgrader, the ``course`` extra)::

    python -m servolab.course release OUT [--source DIR] [--force]
    python -m servolab.course grade SUBMISSIONS --csv FILE [--source DIR]

The practice checks hold no answer in clear (:mod:`servolab.course.bank`); what is graded is
decided by the hidden tests of the instructor's notebooks (:mod:`servolab.course.grading`).
"""

from servolab.course.checkers import CourseError, Exercise
from servolab.course.core import (
    STATUSES,
    Verdict,
    check,
    exercises,
    get,
    progress,
    verdict,
)
from servolab.course.grading import grade, release
from servolab.course.lab import Track, track

__all__ = [
    "STATUSES",
    "Track",
    "CourseError",
    "Exercise",
    "Verdict",
    "check",
    "exercises",
    "get",
    "grade",
    "progress",
    "release",
    "track",
    "verdict",
]
