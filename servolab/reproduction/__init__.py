"""The paper reproduced: its figures, its tables, the experiments of section VI.

* :mod:`.reproduce` — ``servolab reproduce``: every figure as PNG plus ``summary.json``.
* :mod:`.plots` — the figures, in one style.
* :mod:`.experiments` — section VI's turntable experiments as sampled-data runs.
* :mod:`.report` — ``docs/reproduction.md``, computed
  (``python -m servolab.reproduction.report``).
* :mod:`.provenance` — what a summary needs to stand alone: versions, the full scenario,
  timing, rounding.
"""
