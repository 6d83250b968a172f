"""The course: exercises with checks and solutions, and the student edition.

In a notebook::

    from servolab import course
    course.check("02.3", answer_02_3)   # right, or what is wrong and a hint
    course.progress("02")               # the last verdict of each exercise of notebook 2

``python -m servolab.course student OUT`` writes the student edition (no solutions).
"""

from servolab.course.core import (
    STATUSES,
    CourseError,
    Exercise,
    Verdict,
    check,
    exercises,
    get,
    progress,
    verdict,
)
from servolab.course.edition import student_edition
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
    "progress",
    "student_edition",
    "track",
    "verdict",
]
