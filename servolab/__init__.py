"""servolab: adaptive neural-network control of servo systems after Na et al. (2020).

Quick use::

    import servolab as sl
    sc = sl.scenarios.get("sim-a", law="proposed")
    res = sl.simulate(sc)   # engine="fast" (compiled), "blocks" (python-control), "sampled"
    res.theta_hat[-1], res.pe_margin[-1]

``import servolab`` loads nothing but this file: every name below is imported on first use
(numba, numpy and the kernels take most of a second), so that the ``servolab`` command can
take Ctrl-C from its first line on (``servolab.cli.main``).
"""

import importlib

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

#: Names of the package that are objects of a submodule: name -> (module, attribute).
_OBJECTS = {
    "Result": ("servolab.data.result", "Result"),
    "Scenario": ("servolab.data.scenario", "Scenario"),
    "ScenarioError": ("servolab.errors", "ScenarioError"),
    "SimulationDiverged": ("servolab.errors", "SimulationDiverged"),
    "simulate": ("servolab.simulation", "simulate"),
    "sweep": ("servolab.sweeps", "sweep"),
}
#: Submodules loaded on first use, name -> module: ``blocks`` imports python-control,
#: which imports scipy.signal and matplotlib; ``kernels`` numba. The short names of the
#: modules that moved into the package's folders (``sl.engine``, ``sl.model``, ...) stay.
_LAZY = {
    "analysis": "servolab.analysis",
    "blocks": "servolab.blocks",
    "digital": "servolab.engines.digital",
    "engine": "servolab.engines.fast",
    "experiments": "servolab.reproduction.experiments",
    "hardware": "servolab.hardware",
    "iosys": "servolab.blocks.iosys",
    "kernels": "servolab.kernels",
    "model": "servolab.data.layout",
    "plots": "servolab.reproduction.plots",
    "reproduce": "servolab.reproduction.reproduce",
    "sampled": "servolab.engines.sampled",
    "sampled_blocks": "servolab.blocks.sampled_loop",
    "scenarios": "servolab.scenarios",
}


def __getattr__(name: str):
    if name in _OBJECTS:
        module, attribute = _OBJECTS[name]
        value = getattr(importlib.import_module(module), attribute)
        globals()[name] = value
        return value
    if name in _LAZY:
        return importlib.import_module(_LAZY[name])
    raise AttributeError(f"module 'servolab' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY) | set(_OBJECTS))
