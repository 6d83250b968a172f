"""The data every layer shares: what a run is, how the loop lays it out, what a run gives.

* :mod:`.scenario` — :class:`~servolab.data.scenario.Scenario`, one frozen, validated
  dataclass holding everything a run needs (the presets: :mod:`servolab.scenarios`).
* :mod:`.layout` — the closed loop's state layouts, the packed scenario compiled code
  reads, initial states and noise.
* :mod:`.signal_names` — the one table of signal and state names.
* :mod:`.result` — :class:`~servolab.data.result.Result`, one run, the same for every engine.
"""
