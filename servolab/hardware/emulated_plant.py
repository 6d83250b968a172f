"""The emulated turntable's plant: a scenario's servo behind the output stage and encoder.

The section V servo with Stribeck friction, a position ripple, the voltage limit and an
incremental encoder (a scenario's plant, by default exp-1's), integrated over each sample
with the command held (:func:`servolab.kernels.plant.zoh_step`).
"""

from __future__ import annotations

import math

import numpy as np

from servolab.data import layout as md
from servolab.data.scenario import Scenario
from servolab.kernels import controllers, rk4
from servolab.kernels import plant as pkern


class EmulatedPlant:
    """A scenario's plant behind the device's output stage and encoder.

    Parameters
    ----------
    scenario : Scenario
        Plant (section V values, ``friction``, ``ripple_*``, ``u_limit``, ``La``),
        ``encoder_resolution`` [rad/count] (0: 2^20 counts/rev) and ``q0``, ``qdot0``.
    substeps : int
        RK4 sub-steps per sample.
    """

    def __init__(self, scenario: Scenario, substeps: int = 10):
        self.scenario = scenario
        res = scenario.encoder_resolution or 2 * math.pi / 2**20
        self.counts_per_rev = int(round(2 * math.pi / res))
        self.resolution = 2 * math.pi / self.counts_per_rev
        m = md.pack(scenario)
        self._pp, self._fp, self._fcode = m.pp0, m.fp0, int(m.ints[md.I_FRICTION])
        self.substeps = int(substeps)
        n = md.n_plant(scenario)
        self._work = rk4.Stages(np.empty((4, n)), np.empty(n))
        self.x = np.zeros(n)
        self.step(0.0, 1e-3)  # compile (or load) the kernels now, not in the first tick
        self.reset()
        self.count()

    def reset(self) -> None:
        """Home the table: back to the scenario's initial state."""
        self.x[:] = md.initial_plant_state(self.scenario)

    def count(self) -> int:
        """The encoder count now (nearest count, :func:`servolab.kernels.plant.encoder_count`)."""
        return int(pkern.encoder_count(float(self.x[0]), self.resolution))

    def step(self, volts: float, period: float) -> None:
        """Integrate over ``period`` with ``volts`` held (the plant sees at most u_limit)."""
        u = controllers.saturate(float(volts), float(self.scenario.u_limit))
        pkern.zoh_step(
            self.x, u, period, self.substeps, self._pp, self._fcode, self._fp, self._work
        )
