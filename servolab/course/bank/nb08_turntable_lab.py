"""The exercises of notebook 08 (the turntable lab) and their practice checks.

See :mod:`servolab.course.bank` for what a practice check may and may not hold.
"""

from __future__ import annotations

import math

import numpy as np

from servolab.course.checkers import (
    as_float,
    as_letter,
    call,
    exercise,
    plausible,
    right,
    wrong,
)

#: the bound of 08.2 [rad]: the hand-written PD of section 2 tracks exp-2's reference with
#: about 1.5e-2 rad RMS; with the feedforward of the nominal model about 5e-4 rad
FEEDFORWARD_RMS = 3e-3

#: the emulated rig's voltage limit [V]
_U_LIMIT = 10.0


def _resolution(answer):
    base = as_float(call(answer, 2 * math.pi / 4096, 0.01), "the resolution")
    if base <= 0:
        return wrong("a resolution is a positive speed.", "")
    finer = as_float(call(answer, math.pi / 4096, 0.01), "the resolution")
    if not finer < base:
        return wrong(
            "a finer encoder (more counts a turn) should resolve a finer step of speed.", ""
        )
    return plausible("positive, and finer with a finer encoder.")


def _own_controller(answer):
    from servolab import hardware
    from servolab.course.lab import track

    call(answer, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # NotYet before a rig is opened
    amplitude = 0.6
    with hardware.setup(connected=False, speedup=math.inf) as rig:
        run = track(answer, rig, amplitude=amplitude, omega=0.4 * math.pi, duration=6.0)
    rms = run.rms_error(last=3.0)
    if rms <= FEEDFORWARD_RMS:
        return right(f"RMS error {rms:.1e} rad on a reference you did not try.")
    if rms > 0.5 * amplitude or np.max(np.abs(run.u)) >= 0.999 * _U_LIMIT:
        return wrong(
            f"on a reference you did not try the loop does not track (RMS error {rms:.1e} rad,"
            f" the voltage up to {np.max(np.abs(run.u)):.1f} V).",
            "check the sign of the feedback: u must push q towards xd.",
        )
    return wrong(
        f"on a reference you did not try the RMS error is {rms:.1e} rad.",
        "feedback alone needs an error to make the torque the motion needs: what could supply"
        " it ahead of time?",
    )


def _rig_forgetting(answer):
    if not isinstance(answer, tuple | list) or len(answer) != 2:
        raise TypeError("the answer should be a pair (your measured ratio, a letter)")
    ratio = as_float(answer[0], "the ratio")
    letter = as_letter(answer[1], "abc")
    if ratio <= 0:
        return wrong("a ratio of two RMS errors is positive.", "")
    band = "a" if ratio < 0.8 else ("b" if ratio <= 1.25 else "c")
    if letter != band:
        return wrong(f"({letter}) is not what your measured ratio {ratio:.2f} says.", "")
    return right("the letter says what your rig measured.")


#: the exercises of notebook 08, in order
EXERCISES = (
    exercise(
        "08.1",
        "the speed resolution of a backward difference",
        "function",
        "goal 1",
        "section VI: the speed is estimated from a quantised position at 100 Hz",
        "answer_08_1",
        '''
def speed_resolution(rad_per_count, period):
    """The smallest non-zero |speed| [rad/s] a backward difference of encoder counts shows."""
    return ...   # your code here

answer_08_1 = speed_resolution
''',
        checker=_resolution,
    ),
    exercise(
        "08.2",
        "your own controller on the rig",
        "rig",
        "goal 2",
        "section VI: model-based feedforward against the PID of Fig. 4-6",
        "answer_08_2",
        '''
def my_controller(t, q, qdot, xd, xd_dot, xd_ddot):
    """The voltage [V] for one sample: position q, speed qdot, reference and its derivatives."""
    return ...   # your code here

answer_08_2 = my_controller
''',
        checker=_own_controller,
    ),
    exercise(
        "08.3",
        "forgetting on the rig",
        "parameter",
        "goal 4",
        "Fig. 4(c) and Lemma 2: section VI forgets with l = 10",
        "answer_08_3",
        """
# On the rig, exp-1 with the proposed law and l = 1 instead of 10 tracks
#   (a) clearly better (RMS error below 0.8 x)  (b) about as well (0.8 x to 1.25 x)
#   (c) clearly worse (above 1.25 x)
answer_08_3 = (..., ...)   # (the RMS ratio you measured, "a", "b" or "c")
""",
        checker=_rig_forgetting,
    ),
)
