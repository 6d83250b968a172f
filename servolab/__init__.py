"""servolab: adaptive neural-network control of servo systems after Na et al. (2020).

Quick use::

    import servolab as sl
    sc = sl.scenarios.get("sim-a", law="proposed")
    res = sl.simulate(sc)            # engine="fast" (compiled) or "blocks" (python-control)
    res.theta_hat[-1], res.pe_margin[-1]
"""

from servolab import blocks, kernels, scenarios
from servolab.errors import ScenarioError, SimulationDiverged
from servolab.params import Scenario
from servolab.result import Result
from servolab.simulate import simulate
from servolab.sweep import sweep

__version__ = "0.1.0"
__all__ = [
    "Result",
    "Scenario",
    "ScenarioError",
    "SimulationDiverged",
    "blocks",
    "kernels",
    "scenarios",
    "simulate",
    "sweep",
]
