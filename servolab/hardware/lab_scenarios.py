"""Which scenarios run on the rig, and whether the rig runs them as built.

A lab scenario has a sampled-data controller and a finite voltage limit (section VI's
exp-1..3); the device must sample at the period its controller was built for.
"""

from __future__ import annotations

import math

from servolab import scenarios
from servolab.data import scenario as params
from servolab.data.scenario import Scenario
from servolab.engines import digital
from servolab.hardware import arg_checks
from servolab.hardware.driver import Rig
from servolab.hardware.lab_errors import DeviceError


def resolve_scenario(scenario: str | Scenario, law: str | None) -> Scenario:
    """The scenario with ``law`` applied (``"pid"``: the PID controller)."""
    sc = scenarios.get(scenario) if isinstance(scenario, str) else scenario
    if not isinstance(sc, Scenario):
        raise TypeError(f"scenario must be a name or a Scenario, not {type(sc).__name__}")
    return sc.replace(**params.law_overrides(arg_checks.law(law))) if law else sc


def check_period(rig: Rig, ctl: digital.DiscreteController, sc: Scenario) -> None:
    """The device must sample at the period the controller was built for."""
    if abs(rig.period - ctl.period) > 0.5e-6:
        raise DeviceError(
            f"device samples every {rig.period * 1e3:g} ms; scenario {sc.name} is built for "
            f"{ctl.period * 1e3:g} ms (its gains and discretisation are for that period)"
        )


def is_lab_scenario(sc: Scenario) -> bool:
    """A scenario built for the rig: a sampled-data controller (``sample_period > 0``)
    and a finite voltage limit (section VI's exp-1..3; section V's sim-a and sim-b are
    continuous-time simulations)."""
    return sc.sample_period > 0 and math.isfinite(sc.u_limit)


def check_lab_scenario(sc: Scenario, allow_simulation: bool) -> None:
    """Refuse (``ValueError``, one line) a scenario that is not a lab scenario unless
    ``allow_simulation``."""
    if allow_simulation or is_lab_scenario(sc):
        return
    labs = [n for n in scenarios.names() if is_lab_scenario(scenarios.get(n))]
    raise ValueError(
        f"scenario {sc.name!r} is not a lab scenario (it has no sampled-data controller "
        f"and voltage limit: a section V simulation); lab scenarios: {', '.join(labs)} "
        "(--allow-simulation-scenario runs it anyway, under the runaway guard)"
    )
