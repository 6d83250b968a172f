"""The runaway guard of ``servolab run``: bounds a diverging loop before it does harm.

The device keeps itself safe from a silent host (its watchdog) and from too large a
voltage (its clamp), not from a host that commands a loop that diverges within the
voltage limit. :class:`Guard` checks every sample the runner steps: ``|e1|``,
``|qdot|`` and every ``|theta_hat|`` finite and within their bounds, the command
finite, and the share of the last second's samples the device reports ``SATURATED``.
The first limit crossed ends the run (:class:`~servolab.hardware.lab_errors.RunawayTripped`,
``servolab run`` exit 6) through the safe stop.

The bounds come from the scenario (:meth:`Limits.for_scenario`: a few times the
reference, far outside any run that tracks) and each can be overridden
(``servolab run --max-e1 ...``).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

from servolab.data.scenario import Scenario
from servolab.hardware.lab_errors import RunawayTripped

#: Window of the saturation share [s].
SATURATION_WINDOW_S = 1.0


@dataclass(frozen=True)
class Limits:
    """Bounds of the runaway guard (``math.inf``: that bound is off; finiteness is
    always checked).

    Attributes
    ----------
    e1 : float
        Largest ``|e1|`` [rad].
    qdot : float
        Largest ``|qdot|`` [rad/s].
    theta_hat : float
        Largest ``|theta_hat_i|`` of any estimate.
    saturated : float
        Largest share (0..1) of the samples of the last ``SATURATION_WINDOW_S`` that the
        device reports ``SATURATED``; judged once the window is full.
    """

    e1: float
    qdot: float
    theta_hat: float
    saturated: float

    @classmethod
    def for_scenario(cls, sc: Scenario) -> Limits:
        """The default bounds of a scenario.

        ``|e1| <= max(1, 5 (|ref_offset| + ref_amplitude))`` rad, ``|qdot| <= max(5, 10
        ref_amplitude ref_omega)`` rad/s (ten times the reference's top speed),
        ``|theta_hat_i| <= 100 max(1, max |theta0|)`` and at most half of the last
        second's samples saturated. For exp-1 (0.4 sin(0.5 pi t), theta0 up to 6): 2 rad,
        6.3 rad/s, 600, 0.5; its runs stay below 0.1 rad, 1 rad/s and 10.
        """
        amplitude = abs(sc.ref_offset) + abs(sc.ref_amplitude)
        theta0 = max((abs(x) for x in sc.theta0), default=1.0)
        return cls(
            e1=max(1.0, 5.0 * amplitude),
            qdot=max(5.0, 10.0 * abs(sc.ref_amplitude * sc.ref_omega)),
            theta_hat=100.0 * max(1.0, theta0),
            saturated=0.5,
        )

    def override(self, **values: float | None) -> Limits:
        """These limits with the given ones replaced (None: kept); each must be a number
        > 0 (``saturated``: in (0, 1]) or ``inf``; ``ValueError`` naming it otherwise."""
        given = {k: v for k, v in values.items() if v is not None}
        for name, v in given.items():
            check_limit(name, v)
        return replace(self, **given)

    def describe(self) -> str:
        """One line: the bounds in force."""
        return (
            f"|e1| <= {self.e1:g} rad, |qdot| <= {self.qdot:g} rad/s, "
            f"|theta_hat| <= {self.theta_hat:g}, saturated <= {self.saturated:.0%} of "
            f"{SATURATION_WINDOW_S:g} s"
        )


def check_limit(name: str, value) -> float:
    """A guard bound: a number > 0 or ``inf`` (``saturated``: in (0, 1])."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    x = float(value) if ok else math.nan
    if name == "saturated":
        if not (0.0 < x <= 1.0):
            raise ValueError(f"max_saturated={value!r}: a share in (0, 1], e.g. 0.5")
    elif name not in ("e1", "qdot", "theta_hat"):
        raise ValueError(f"guard limit {name!r}: one of e1, qdot, theta_hat, saturated")
    elif not x > 0:
        raise ValueError(f"max_{name}={value!r}: a number > 0 (inf: no bound)")
    return x


class Guard:
    """Checks each stepped sample against :class:`Limits`; raises on the first crossing.

    Parameters
    ----------
    limits : Limits
        The bounds.
    period : float
        The device's period [s] (sets the saturation window in samples).
    """

    def __init__(self, limits: Limits, period: float):
        self.limits = limits
        self.window = max(1, int(round(SATURATION_WINDOW_S / period)))
        self._saturated: deque[bool] = deque(maxlen=self.window)
        self._count = 0

    def check(self, t: float, e1: float, qdot: float, theta_hat, u: float, saturated: bool) -> None:
        """One sample at device time ``t``: raise :class:`RunawayTripped` (naming the
        limit, its value and the time) if it is outside the limits."""
        lim = self.limits

        def trip(name: str, what: str) -> None:
            raise RunawayTripped(name, f"runaway guard: {what} at t = {t:.2f} s")

        if not (math.isfinite(e1) and abs(e1) <= lim.e1):
            trip("e1", f"|e1| = {abs(e1):.3g} rad exceeds the limit {lim.e1:g} rad (--max-e1)")
        if not (math.isfinite(qdot) and abs(qdot) <= lim.qdot):
            trip(
                "qdot",
                f"|qdot| = {abs(qdot):.3g} rad/s exceeds the limit {lim.qdot:g} rad/s (--max-qdot)",
            )
        for i, x in enumerate(theta_hat):
            if not (math.isfinite(x) and abs(x) <= lim.theta_hat):
                trip(
                    "theta_hat",
                    f"|theta_hat[{i}]| = {abs(x):.3g} exceeds the limit {lim.theta_hat:g} "
                    "(--max-theta-hat)",
                )
        if not math.isfinite(u):
            trip("u", f"the command u = {u!r} V is not finite")
        if len(self._saturated) == self.window and self._saturated[0]:
            self._count -= 1
        self._saturated.append(bool(saturated))
        self._count += bool(saturated)
        if len(self._saturated) == self.window and self._count > lim.saturated * self.window:
            trip(
                "saturated",
                f"{self._count} of the last {self.window} samples saturated "
                f"({self._count / self.window:.0%}), more than the limit "
                f"{lim.saturated:.0%} (--max-saturated)",
            )
