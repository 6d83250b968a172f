"""Samples that never arrived: the one place where a gap in ``seq`` is filled in.

The speed differentiator (driver) and the controller's integrators (runner) need a value
at every sample; a sample the device sent but the host never received intact is filled
in by linear interpolation between its received neighbours.
"""

from __future__ import annotations

from collections.abc import Sequence

#: Longest gap filled in [samples]; beyond it the missing samples are skipped.
MAX_FILL = 1000


def fill_gap(
    before: Sequence[float], after: Sequence[float], gap: int, limit: int = MAX_FILL
) -> list[tuple[float, ...]]:
    """The ``gap - 1`` samples between two received ones, linearly interpolated.

    Parameters
    ----------
    before, after : sequence of float
        The values (any number of signals) at the received samples ``k`` and ``k + gap``.
    gap : int
        Difference of their sample numbers (1: neighbours, nothing to fill).
    limit : int
        At most ``limit - 1`` samples are returned (a longer gap is not filled in full).

    Returns
    -------
    list of tuple
        One tuple per missing sample ``k + j``, ``j = 1 .. min(gap, limit) - 1``.
    """
    return [
        tuple(b + (a - b) * j / gap for b, a in zip(before, after, strict=True))
        for j in range(1, min(gap, limit))
    ]
