"""Exceptions raised by servolab."""

from __future__ import annotations


class ScenarioError(ValueError):
    """A scenario field has a value that is not allowed; the message names both."""


def divergence_reason(status: int, bound: float) -> str:
    """What a compiled engine's ``status`` means: 1 non-finite, 2 beyond ``bound``."""
    return "became non-finite" if status == 1 else f"exceeded divergence_bound={bound:g}"


class SimulationDiverged(ArithmeticError):
    """A simulation produced a non-finite or exploding signal.

    Attributes
    ----------
    time : float
        Simulation time [s] at which the problem was detected.
    signal : str
        Name of the first offending signal (e.g. ``'theta_hat[5]'``).
    value : float
        Its value there.
    """

    def __init__(self, time: float, signal: str, value: float, reason: str):
        self.time = float(time)
        self.signal = signal
        self.value = float(value)
        super().__init__(
            f"simulation diverged at t = {time:.6g} s: {signal} = {value:.6g} ({reason})"
        )
