"""The paper's scenarios as presets: ``names()`` and ``get(name, **overrides)``."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

from servolab.data.scenario import Scenario
from servolab.errors import ScenarioError

#: Section V-B parameter jump at t = 3 s, read physically: the inertia grows from 0.1 to
#: 0.125 kg m^2 (a load is added; the paper says the change includes the inertia), the
#: back-emf constant from 0.2 to 0.25 V s/rad, the load torque from 0.1 to 0.1875 N m, the
#: Coulomb friction from 0.07 to 0.0625 N m and the viscous friction from 0.08 to
#: 0.1 N m s/rad. Then Theta = [K2/J, Tl/J, a1/J, a2/J, a3/J, K1/J] jumps from
#: [2, 1, 0, 0.7, 0.8, 10] to [2, 1.5, 0, 0.5, 0.8, 8], exactly the paper's values.
SIM_B_JUMP = (("B", 0.1), ("J", 0.125), ("KE", 0.25), ("Tc", 0.0625), ("Tl", 0.1875))


def _sim_a() -> Scenario:
    return Scenario(
        name="sim-a",
        description="Section V-A: constant parameters, no disturbance (Fig. 1).",
    )


def _sim_b() -> Scenario:
    return _sim_a().replace(
        name="sim-b",
        jump_time=3.0,
        jump=SIM_B_JUMP,
        noise_amplitude=0.01,
        description="Section V-B: parameter jump at 3 s and uniform noise of amplitude 0.01 "
        "on the measured position (Fig. 2).",
    )


def _experiment(name: str, amplitude: float, omega: float, figure: str) -> Callable[[], Scenario]:
    def make() -> Scenario:
        return Scenario(
            name=name,
            description=f"Section VI: turntable, x_d = {amplitude} sin({omega / math.pi:g} pi t) "
            f"({figure}), 100 Hz controller.",
            friction="stribeck",
            Tc=0.07,
            Ts=0.1,
            vs=0.05,
            ripple_amplitude=0.01,
            ripple_periods=8.0,
            u_limit=10.0,
            ref_amplitude=amplitude,
            ref_omega=omega,
            q0=0.0,
            Lambda=5.0,
            k1=12.0,
            k2=1.0,
            k=0.1,
            l=10.0,
            kappa=2.0,
            basis="reduced",
            # The paper prints Gamma = diag([2 1 1 2]) for five parameters; we read the
            # four printed entries as the gains of the four weights and give theta the
            # gain 1 (documented in docs/scenarios.md).
            gamma=(2.0, 1.0, 1.0, 2.0, 1.0),
            theta0=(0.0, 0.0, 0.0, 0.0, 6.0),
            kp=4.0,
            ki=1.0,
            kd=0.1,
            t_final=20.0,
            sample_period=0.01,
            encoder_resolution=2 * math.pi / 10000,
            delay_samples=1,
        )

    return make


_PRESETS: dict[str, Callable[[], Scenario]] = {
    "sim-a": _sim_a,
    "sim-b": _sim_b,
    "exp-1": _experiment("exp-1", 0.4, 0.5 * math.pi, "Fig. 4"),
    "exp-2": _experiment("exp-2", 0.6, 0.4 * math.pi, "Fig. 5"),
    "exp-3": _experiment("exp-3", 0.8, 0.36 * math.pi, "Fig. 6"),
}


def names() -> list[str]:
    """Names of the preset scenarios."""
    return list(_PRESETS)


def get(name: str, /, **overrides) -> Scenario:
    """The preset ``name`` with keyword overrides of any :class:`Scenario` field.

    ``name`` is positional, so ``get("sim-a", name="mine")`` renames the copy.

    Raises
    ------
    ScenarioError
        For an unknown preset, an unknown field, or a value the field does not take (a
        scalar for a vector field, a string for a number, ``2`` for a boolean, ...); the
        one-line message names the value and what is allowed.

    Examples
    --------
    >>> sc = get("sim-a", law="gradient", seed=3)
    >>> sc.law, sc.t_final
    ('gradient', 15.0)
    """
    try:
        make = _PRESETS[name]
    except (KeyError, TypeError):
        raise ScenarioError(f"unknown scenario {name!r}; choose one of {names()}") from None
    return make().replace(**overrides) if overrides else make()


def overrides_of(scenario: Scenario) -> tuple[str, dict[str, Any]]:
    """What ``scenario`` changes against its preset: ``(base, {field: value})``.

    ``base`` is the preset of the same name, or ``"Scenario()"`` (the defaults, which are
    sim-a's) for a scenario of another name. ``name`` and ``description`` are not counted.
    """
    if scenario.name in _PRESETS:
        base_name, base = scenario.name, _PRESETS[scenario.name]()
    else:
        base_name, base = "Scenario()", Scenario()
    changed = {
        f.name: getattr(scenario, f.name)
        for f in dataclasses.fields(scenario)
        if f.name not in ("name", "description")
        and getattr(scenario, f.name) != getattr(base, f.name)
    }
    return base_name, changed
