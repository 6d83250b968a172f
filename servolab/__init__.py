"""servolab: adaptive neural-network control of servo systems after Na et al. (2020).

Quick use::

    import servolab as sl
    sc = sl.scenarios.get("sim-a", law="proposed")
    res = sl.simulate(sc)   # engine="fast" (compiled), "blocks" (python-control), "sampled"
    res.theta_hat[-1], res.pe_margin[-1]
"""

import importlib

from servolab import kernels, scenarios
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

#: Submodules loaded on first use: ``blocks`` imports python-control, which imports
#: scipy.signal and matplotlib (1.2 s of the 1.4 s an eager ``import servolab`` took).
_LAZY = (
    "blocks",
    "analysis",
    "digital",
    "engine",
    "experiments",
    "hardware",
    "iosys",
    "model",
    "plots",
    "reproduce",
    "sampled",
    "sampled_blocks",
)


def __getattr__(name: str):
    if name in _LAZY:
        return importlib.import_module(f"servolab.{name}")
    raise AttributeError(f"module 'servolab' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
